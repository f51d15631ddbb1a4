"""The read models of the web app (tasks, sessions, studies) and the words of its contract."""

from __future__ import annotations

import hashlib
import re
import secrets
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any, Final

import numpy as np

from pbd.web.errors import ApiError
from pbd.web.learner import ActionLearner
from pbd_model.action import Demonstration, Scenario
from pbd_model.events import (
    ActorKind,
    LandmarkPose,
    RecordedEvent,
    pose_fields,
)
from pbd_model.events.words import ConfidenceScale

__all__ = [
    "CLOCK_WINDOW",
    "CONFIDENCE",
    "ID_RE",
    "MAX_PREVIEWS",
    "MTURK_HOSTS",
    "PREVIEW_ASSIGNMENT",
    "UUID_RE",
    "Gesture",
    "SessionRt",
    "StudyRt",
    "TaskRt",
    "landmark_poses",
    "new_token",
    "pose_body",
    "pose_kw",
    "token_hash",
]

PREVIEW_ASSIGNMENT: Final = "ASSIGNMENT_ID_NOT_AVAILABLE"
MTURK_HOSTS: Final = ("https://www.mturk.com", "https://workersandbox.mturk.com")
CONFIDENCE: Final = {
    "ordinal": {
        "scale": "ordinal",
        "choices": [
            {"value": 2, "label": "succeed"},
            {"value": 1, "label": "maybe"},
            {"value": 0, "label": "fail"},
        ],
    },
    "percent": {"scale": "percent", "min": 0, "max": 100},
}
ID_RE: Final = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
UUID_RE: Final = re.compile(
    r"^[0-9a-fA-F]{8}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{12}$"
)
CLOCK_WINDOW: Final = timedelta(days=1)  # a worker clock further from the server's is not used
MAX_PREVIEWS: Final = 2000
_SYSTEM = (ActorKind.SYSTEM, "pbd-serve")


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    """256 random bits, URL-safe."""
    return secrets.token_urlsafe(32)


@dataclass
class Gesture:
    gesture_id: str
    step_id: str
    before: np.ndarray  # pose in the step's frame before the gesture
    after: np.ndarray


@dataclass
class TaskRt:
    """A task of a web study as the server holds it."""

    task_id: str
    study_id: str
    worker_id: str
    action: int  # 1-based in the study
    index: int  # 1-based within the action
    scenario_id: str
    scenario: Scenario
    landmarks: tuple
    candidate: int
    fix_id: str
    status: str = "open"  # open | submitted | skipped
    version: int = 0  # the fix demonstration's stream version
    events: list[RecordedEvent] = field(default_factory=list)
    undo: list[Gesture] = field(default_factory=list)
    redo: list[Gesture] = field(default_factory=list)
    open_gesture: str | None = None
    pending_revert: tuple[str, str, str] | None = None  # (gesture id, reverted gesture, kind)
    opened_by: set[str] = field(default_factory=set)
    unreachable: int | None = None
    preview: bool = False
    _demo: Demonstration | None = None
    _local: dict[str, np.ndarray] | None = None  # step id -> pose in its frame, as edited so far
    # the TASK answer's parts reused across answers (pbd.web.views.task): scene, step records
    view_cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)


@dataclass
class SessionRt:
    """A worker's session: who, from which platform, their tasks and where they are."""

    session_id: str
    worker_id: str
    study_id: str
    platform: str
    platform_worker_id: str
    task_ids: list[str] = field(default_factory=list)
    instructions_viewed: bool = False
    questionnaire_done: bool = False
    assignment_id: str | None = None
    turk_submit_to: str | None = None
    preview: bool = False
    started_at: datetime | None = None

    @property
    def phase(self) -> str:
        if self.questionnaire_done:
            return "done"
        if not self.instructions_viewed:
            return "instructions"
        return "tasks"


@dataclass
class StudyRt:
    """A published study: its settings and one learner per action."""

    study_id: str
    name: str
    platform: str
    tasks_per_action: int
    confidence_scale: ConfidenceScale
    completion_code: str
    seed_ids: tuple[str, ...]
    learners: list[ActionLearner]
    published_at: datetime
    source_study_id: str | None
    sessions: dict[str, str] = field(default_factory=dict)  # platform worker id -> session id


pose_kw = pose_fields  # an event's pose fields of a (7,) pose (`StepMoved(..., **pose_kw(p))`)


def landmark_poses(ids: tuple[str, ...], dims: np.ndarray, poses: np.ndarray) -> tuple[LandmarkPose, ...]:
    return tuple(LandmarkPose(lid, *map(float, dims[i]), *map(float, poses[i])) for i, lid in enumerate(ids))


def pose_body(v: object) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 7:
        raise ApiError(400, "pose_base", v, "must be [x, y, z, qx, qy, qz, qw] (base frame, metres)")
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not np.isfinite(x):
            raise ApiError(400, f"pose_base[{i}]", x, "must be a finite number")
    p = np.asarray(v, dtype=np.float64)
    if np.abs(p[:3]).max() > 10.0:
        raise ApiError(400, "pose_base", v, "position more than 10 m from the robot base")
    n = float(np.linalg.norm(p[3:]))
    if abs(n - 1.0) > 1e-3:
        raise ApiError(400, "pose_base[3:7]", p[3:].tolist(), f"quaternion norm {n:.6g}, expected 1")
    p[3:] /= n
    return p
