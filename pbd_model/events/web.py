"""Events of the crowd task on the web (`pbd serve`): a published study, a worker's entry through
a platform link, a skipped task, an undo / redo, and a free-text answer.

The task page's edits themselves are the ordinary edit events (`StepMoved`); an undo or redo is
a `StepMoved` that puts the step back (or again) where it was, plus an `EditReverted` marker in
the same batch naming the gesture it reverts, so the log only grows and the fold needs nothing new.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.words import ConfidenceScale

__all__ = [
    "EditReverted",
    "Platform",
    "QuestionnaireTextAnswered",
    "StudyPublished",
    "TaskSkipped",
    "WebSessionEntered",
]

Platform = Literal["prolific", "mturk", "link"]

_STUDY = (EntityKind.STUDY, ("study_id",))
_SESSION = (EntityKind.SESSION, ("session_id",))


@event_type(stream="study_id", keys=("study_id",), references=(_STUDY,))
@dataclass(frozen=True, slots=True)
class StudyPublished(Event):
    """A researcher published a study on the web: its seeds, tasks per worker, confidence scale,
    platform and completion code (the study itself is a `StudyDefined` before it)."""

    study_id: Annotated[str, "the study (defined earlier)"]
    platform: Annotated[Platform, "prolific | mturk | link"]
    seed_demo_ids: Annotated[tuple[str, ...], "list<string>: the seed of each action, in task order"]
    tasks_per_action: Annotated[int, "query tasks per worker and action (the paper: 5)"]
    confidence_scale: Annotated[ConfidenceScale, "ordinal (succeed / maybe / fail) | percent (0..100)"]
    completion_code: Annotated[str, "the code a worker receives at the end (platform completion code)"]
    sampler_settings_json: Annotated[str, "JSON object: the query candidate sampler's settings per action"]
    source_study_id: Annotated[str | None, "the study the seeds come from, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        out: list[tuple[str, object, str]] = []
        if not self.seed_demo_ids:
            out.append(("seed_demo_ids", [], "a study needs at least one seed"))
        if not 1 <= self.tasks_per_action <= 50:
            out.append(("tasks_per_action", self.tasks_per_action, "must be within 1..50"))
        if not self.completion_code.strip():
            out.append(("completion_code", self.completion_code, "must not be empty"))
        return out


@event_type(stream="session_id", keys=("session_id",), references=(_SESSION,))
@dataclass(frozen=True, slots=True)
class WebSessionEntered(Event):
    """A worker entered (or re-entered) a web session through the study link; each entry gets a
    new session token, of which only the SHA-256 is recorded."""

    session_id: Annotated[str, "the worker session"]
    token_sha256: Annotated[str, "hex SHA-256 of the session token (the cookie), never the token"]
    platform: Annotated[Platform, "prolific | mturk | link"]
    platform_worker_id: Annotated[str, "PROLIFIC_PID, MTurk workerId, or the link's worker id"]
    platform_study_id: Annotated[str | None, "Prolific STUDY_ID / MTurk hitId, if given"] = None
    platform_session_id: Annotated[str | None, "Prolific SESSION_ID / MTurk assignmentId, if given"] = None
    turk_submit_to: Annotated[str | None, "MTurk turkSubmitTo (where the completion form posts)"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        t = self.token_sha256
        if len(t) != 64 or any(c not in "0123456789abcdef" for c in t):
            return [("token_sha256", t, "must be 64 lowercase hex digits")]
        return []


@event_type(stream="task_id", keys=("task_id",), references=((EntityKind.TASK, ("task_id",)),))
@dataclass(frozen=True, slots=True)
class TaskSkipped(Event):
    """The worker moved on from a task they believe cannot be fixed (no fix submitted)."""

    task_id: Annotated[str, "the task"]
    reason: Annotated[str, "the worker's reason, e.g. cannot be fixed"] = ""


@event_type(
    stream="demo_id", keys=("demo_id", "gesture_id"), references=((EntityKind.DEMONSTRATION, ("demo_id",)),)
)
@dataclass(frozen=True, slots=True)
class EditReverted(Event):
    """An undo or redo: the `StepMoved` of gesture `gesture_id` (same batch) puts the step back
    to its pose before gesture `reverted_gesture_id` (undo) or again to its pose after it (redo)."""

    demo_id: Annotated[str, "the demonstration"]
    gesture_id: Annotated[str, "the gesture of the StepMoved that does the undo / redo"]
    reverted_gesture_id: Annotated[str, "the gesture undone (undo) or redone (redo)"]
    kind: Annotated[Literal["undo", "redo"], "undo | redo"]


@event_type(
    stream="worker_id",
    keys=("worker_id", "instrument", "item"),
    references=((EntityKind.STUDY, ("study_id",)),),
)
@dataclass(frozen=True, slots=True)
class QuestionnaireTextAnswered(Event):
    """A free-text questionnaire answer (numeric answers are `QuestionnaireAnswered`)."""

    worker_id: Annotated[str, "who answered (its stream)"]
    instrument: Annotated[str, "e.g. free-text"]
    item: Annotated[str, "e.g. comments"]
    text: Annotated[str, "the answer as typed"]
    study_id: Annotated[str | None, "the study, if any"] = None
