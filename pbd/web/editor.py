"""The PbD+A editor's server side (issue 15; contract `/work/wt/EDITOR_API.md`, API.md "Editor").

A local user opens any demonstration of the log (a seed, a crowd fix, an earlier adaptation) as a
new demonstration (`DemonstrationStarted`, provider `adaptation`, `parent_demo_id` the source) in
its recorded scene or another one, whose landmarks are matched to the source's
(`robots.executor.register`: the one-to-one matching of `pbd_model.landmarks` with its threshold,
identical boxes told apart by displacement), and adapts it with the paper's operations. Each
operation is one gesture: the domain edit of `pbd_model.adaptation` computes the result, the edit
events of that gesture (one `gesture_id`) are appended with the version the page last saw, and
the demonstration is folded again by the one fold (`pbd_model.projection.DemonstrationFold`) and
resolved and checked for reachability (`pbd.web.reach.StepChecker`) in its scene.

`EditorWrites` is mixed into `pbd.web.state.WebState` (its lock, `_append`, `seen`, `versions`);
`_editor_apply` is called by `WebState._apply` for every event of the log (at load and after each
append), so a restarted server rebuilds the same editor state, undo / redo stacks included.

Decisions:
- Undo / redo are events: `EditReverted` (kind undo | redo) plus the edit events that put the
  demonstration back as it was before the gesture (or again after it), all with the undo's own
  gesture id. They are computed as the difference of two states (`diff_events`): deleted steps
  come back as `StepRecorded` (same id, frame, pose, gripper, joints), copies are deleted, arms
  reordered, frames and poses set. An undo is one MOD gesture (`assets.people` counts a
  `StepRecorded` of an undo batch as part of it, not as a DEMO).
- A step id that is not (or no longer) in the demonstration is refused (409, the id named) before
  the version is compared, so a tab whose step another tab deleted learns which one.
- Timing: `DemonstrationStarted` is written when the demonstration is opened (the user's first
  click), so `adaptation_effort`'s seconds run from the open to the last event; the view also
  reports the first and last gesture.
"""

from __future__ import annotations

import contextlib
import functools
import json
import re
import threading
import time
import uuid
from collections.abc import Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import datetime
from types import SimpleNamespace
from typing import Any, Final

import numpy as np

from pbd.web.errors import ApiError
from pbd.web.model import ID_RE, pose_body
from pbd.web.shared import StateFields
from pbd_model import geometry
from pbd_model.action import Arm, Demonstration, FrameKind, FrameRef, Gripper, Scenario, record_step
from pbd_model.adaptation import (
    ChangeFrame,
    Delete,
    Duplicate,
    Group,
    MoveGroup,
    Reorder,
    fresh_step_ids,
)
from pbd_model.edit_events import FrameFields
from pbd_model.errors import ValidationError
from pbd_model.events import (
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    EditReverted,
    Event,
    ExecutionFinished,
    LandmarkPose,
    LandmarksObserved,
    Outcome,
    PoseFields,
    Provider,
    RecordedEvent,
    ScenarioSampled,
    StepDeleted,
    StepFrameChanged,
    StepMoved,
    StepRecorded,
    StepsReordered,
    pose_fields,
)
from pbd_model.landmarks import Landmark, UnmatchedLandmark, match_landmarks
from pbd_model.projection import DemonstrationFold, event_row, landmark_of

__all__ = [
    "EDITOR_ID_RE",
    "OPS",
    "EditorRt",
    "EditorWrites",
    "diff_events",
    "op_phases",
    "shutdown_executor",
    "warm_editor",
]

EDITOR_ID_RE: Final = re.compile(r"^[A-Za-z0-9_.\-/]{1,120}$")
OPS: Final = (
    "duplicate",
    "delete",
    "reorder",
    "change_frame",
    "group",
    "move",
    "record",
    "undo",
    "redo",
    "finish",
)
_OPEN_SUFFIX: Final = ":e-open"  # the event id suffix of an editor's DemonstrationStarted
_PBDA_SCENE: Final = re.compile(r"(?:^|/)pbda/s([1-4])/(source|target)$")
_ROUND: Final = 6
_DELTA_KEYS: Final = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")
_SNAPSHOT_FIELDS: Final = (
    "demo_id",
    "action_id",
    "robot",
    "provider",
    "parent_demo_id",
    "scene_id",
    "study_id",
    "user",
    "started_at",
    "first_gesture_at",
    "last_gesture_at",
    "completed",
)


def _r(a) -> list[float]:
    return [round(float(v), _ROUND) for v in a]


def _pose(a) -> PoseFields:
    return pose_fields(a)


def _frame_fields(frame: FrameRef) -> FrameFields:
    return {
        "frame": frame.kind,
        "frame_landmark_id": frame.target if frame.kind is FrameKind.LANDMARK else None,
        "frame_step_id": frame.target if frame.kind is FrameKind.STEP else None,
    }


# ---------------------------------------------------------------------------------------- diff


def diff_events(
    demo_id: str,
    current: Demonstration,
    target: Demonstration,
    gesture_id: str,
    landmarks: tuple[Landmark, ...] | None,
) -> list:
    """Edit events that turn `current` into `target` (the same landmarks): steps only in target
    are recorded again (frames first), steps only in current deleted, arms reordered, then
    frames and poses set. Verified by folding them (`DemonstrationFold`).

    Raises:
        ValidationError: the events do not reproduce `target` (a bug: nothing is appended).
    """
    fold = DemonstrationFold(demo_id, current.steps, landmarks)
    out: list = []

    def emit(ev) -> None:
        fold.apply(ev.view_name, event_row(ev))
        out.append(ev)

    have = set(current.step_ids)
    todo = [s for s in target.all_steps if s.id not in have]
    placed = set(have)
    while todo:  # record in an order where every step frame's target exists
        ready = [s for s in todo if s.frame.kind is not FrameKind.STEP or s.frame.target in placed]
        if not ready:
            raise ValidationError(f"undo of {demo_id!r}: cannot restore steps {[s.id for s in todo]}")
        for s in ready:
            emit(
                StepRecorded(
                    demo_id=demo_id,
                    step_id=s.id,
                    arm=s.arm,
                    gripper=s.gripper,
                    joint_angles=s.joints,
                    **_frame_fields(s.frame),
                    **_pose(s.pose_array()),
                )
            )
            placed.add(s.id)
        todo = [s for s in todo if s.id not in placed]
    keep = set(target.step_ids)
    for s in current.all_steps:
        if s.id not in keep:
            emit(StepDeleted(demo_id=demo_id, step_id=s.id, gesture_id=gesture_id))
    for arm, steps in target.steps.items():
        order = tuple(s.id for s in steps)
        if tuple(s.id for s in fold.steps[arm]) != order:
            emit(StepsReordered(demo_id=demo_id, arm=arm, step_ids=order, gesture_id=gesture_id))
    for s in target.all_steps:
        arm, i = fold.find(s.id)
        now = fold.steps[arm][i]
        if now.frame != s.frame:
            emit(
                StepFrameChanged(
                    demo_id=demo_id,
                    step_id=s.id,
                    gesture_id=gesture_id,
                    **_frame_fields(s.frame),
                    **_pose(s.pose_array()),
                )
            )
        elif not np.array_equal(now.pose_array(), s.pose_array()):
            emit(StepMoved(demo_id=demo_id, step_id=s.id, gesture_id=gesture_id, **_pose(s.pose_array())))
    fold.flush()
    got = fold.build()
    if not got.is_close(target, 1e-12, 1e-7):
        raise ValidationError(f"undo of {demo_id!r}: the events do not reproduce the state")
    return out


# ---------------------------------------------------------------------------------------- state


@dataclass
class Undoable:
    gesture_id: str
    before: Demonstration | None
    after: Demonstration | None


@dataclass
class EditorRt:
    """An adaptation opened in the editor, as the server holds it (rebuilt from the log)."""

    demo_id: str
    action_id: str
    robot: str
    provider: str
    parent_demo_id: str | None
    scene_id: str | None
    study_id: str | None
    user: str
    started_at: datetime
    fold: DemonstrationFold
    events: list[RecordedEvent] = field(default_factory=list)
    undo: list[Undoable] = field(default_factory=list)
    redo: list[Undoable] = field(default_factory=list)
    current: tuple[str, str, str | None, Demonstration | None] | None = None
    first_gesture_at: datetime | None = None
    last_gesture_at: datetime | None = None
    completed: bool = False
    executions: list[dict[str, Any]] = field(default_factory=list)
    revert_records: set[str] = field(default_factory=set)  # event ids of StepRecorded in undo batches
    scene_cache: tuple | None = None  # (referenced landmark ids, EditorWrites._register_scene)
    view_cache: tuple | None = None  # (state key, EDITOR without `op` and `last_execution`)
    row_cache: dict[str, tuple] = field(default_factory=dict)  # step id -> a row's parts: `_rows`
    reach_memo: dict[str, list[tuple]] = field(default_factory=dict)  # step id -> recent answers: `_reach`
    # `programming_effort`'s inputs, one entry per event, kept as the events come (`_effort`)
    effort_in: tuple[list[str], list[str], list[float]] = field(default_factory=lambda: ([], [], []))
    recorded_ids: set[str] = field(default_factory=set)  # every step id a StepRecorded used
    _undo_at: dict[datetime, str] = field(default_factory=dict)  # EditReverted time -> its gesture
    _recorded_at: dict[datetime, list[int]] = field(default_factory=dict)  # -> effort_in rows
    _demo: Demonstration | None = None
    _dirty: bool = True

    def demo(self) -> Demonstration | None:
        """The demonstration as folded so far (None before its first step)."""
        if self._dirty:
            self.fold.flush()
            self._demo = self.fold.build() if self.fold.has_steps() else None
            self._dirty = False
        return self._demo

    def apply(self, rec: RecordedEvent) -> None:
        e = rec.event
        self.events.append(rec)
        self._effort_row(rec)
        if isinstance(e, DemonstrationCompleted):
            self.fold.apply(e.view_name, event_row(e))
            self.completed = True
            return
        if isinstance(e, EditReverted):
            self._gesture(rec, e.gesture_id, e.kind, e.reverted_gesture_id)
            return
        if isinstance(e, StepRecorded):
            if (
                self.current is not None
                and self.current[1] in ("undo", "redo")
                and rec.event_id.rsplit(":", 1)[0] == self._batch
            ):
                key = self.current[0]
                self.revert_records.add(rec.event_id)
            else:
                key = "rec:" + rec.event_id.rsplit(":", 1)[0]
        else:
            key = getattr(e, "gesture_id", None) or rec.event_id
        self._gesture(rec, key, "edit", None)
        self.fold.apply(e.view_name, event_row(e))
        self._dirty = True

    _batch: str = ""

    def _effort_row(self, rec: RecordedEvent) -> None:
        """The event's (kind, gesture, time) as `assets.people.build_adaptation_effort` makes
        them: a StepRecorded at the time of an EditReverted (its batch) is part of that MOD
        gesture, other StepRecorded are DEMO, edit events MOD by their gesture id."""
        e = rec.event
        kinds, gestures, times = self.effort_in
        t = rec.occurred_at
        if isinstance(e, StepRecorded):
            g = self._undo_at.get(t)
            self._recorded_at.setdefault(t, []).append(len(kinds))
            self.recorded_ids.add(e.step_id)
            kind, gesture = ("mod", g) if g else ("demo", "")
        elif isinstance(e, EditReverted):
            self._undo_at[t] = e.gesture_id
            for i in self._recorded_at.get(t, ()):  # (recorded before it at the same time)
                kinds[i], gestures[i] = "mod", e.gesture_id
            kind, gesture = "mod", e.gesture_id
        elif isinstance(e, DemonstrationStarted | DemonstrationCompleted):
            kind, gesture = "other", ""
        else:
            kind, gesture = "mod", getattr(e, "gesture_id", None) or ""  # an edit event
        kinds.append(kind)
        gestures.append(gesture)
        times.append(t.timestamp())

    def _gesture(self, rec: RecordedEvent, key: str, kind: str, reverted: str | None) -> None:
        when = rec.occurred_at
        self.first_gesture_at = self.first_gesture_at or when
        self.last_gesture_at = when
        self._batch = rec.event_id.rsplit(":", 1)[0]
        if self.current is not None and self.current[0] == key:
            return
        self.close()
        if kind == "edit" and self.undo and self.undo[-1].gesture_id == key:
            top = self.undo.pop()  # the same gesture goes on (a drag's next update)
            self.current = (key, kind, None, top.before)
            return
        self.current = (key, kind, reverted, self.demo())

    def close(self) -> None:
        """End the gesture in progress: push it on the undo stack (or move an undone one)."""
        if self.current is None:
            return
        key, kind, reverted, before = self.current
        self.current = None
        after = self.demo()
        if kind == "edit":
            self.undo.append(Undoable(key, before, after))
            self.redo.clear()
        elif kind == "undo" and self.undo and self.undo[-1].gesture_id == reverted:
            self.redo.append(self.undo.pop())
        elif kind == "redo" and self.redo and self.redo[-1].gesture_id == reverted:
            self.undo.append(self.redo.pop())


_phases = threading.local()  # this thread's last `editor_op`: seconds waiting for the lock, committing


def op_phases() -> tuple[float, float]:
    """(waiting for the state lock, the store's commit + applying) [s] of this thread's last
    `EditorWrites.editor_op` (the `Server-Timing` of `POST /api/e/ops`)."""
    return getattr(_phases, "wait", 0.0), getattr(_phases, "append", 0.0)


class EditorWrites(StateFields):
    """Mixed into `pbd.web.state.WebState` (module docstring)."""

    # ------------------------------------------------------------------ folding (from _apply)

    def _editor_reset(self) -> None:
        self.editor_demos: dict[str, EditorRt] = {}
        self.editor_scenes: dict[str, tuple[Landmark, ...]] = {}
        self.editor_goals: dict[str, str] = {}  # scene / scenario id -> goal record JSON
        self.editor_executions: dict[str, str] = {}  # execution id -> recording path

    def _editor_apply(self, rec: RecordedEvent) -> None:
        e = rec.event
        if isinstance(e, LandmarksObserved):
            self.editor_scenes[e.scene_id] = tuple(landmark_of(lm) for lm in e.landmarks)
        elif isinstance(e, ScenarioSampled):
            if '"goal"' in e.sampler_settings_json:
                goal = json.loads(e.sampler_settings_json).get("goal")
                if goal:
                    self.editor_goals[e.scenario_id] = json.dumps(goal)
        elif isinstance(e, DemonstrationStarted):
            if rec.event_id.endswith(_OPEN_SUFFIX):
                self._editor_start(rec, e)
        elif isinstance(e, ExecutionFinished):
            rt = self.editor_demos.get(e.demo_id or "")
            if rt is not None and not any(x["execution_id"] == e.execution_id for x in rt.executions):
                rt.executions.append(self._execution_json(e, None))
        else:
            rt = self.editor_demos.get(rec.stream_id)
            if rt is not None and getattr(e, "demo_id", None) == rt.demo_id:
                rt.apply(rec)

    def _execution_json(self, e: ExecutionFinished, detail: str | None) -> dict[str, Any]:
        """EXECUTION of the contract (`detail` is not in the event: None after a restart)."""
        from pathlib import Path

        from assets.recordings_build import RECORDINGS_DIR, recording_file_name

        root = getattr(self.store, "root", None)
        if not isinstance(root, str | Path):  # none, or an object store: no local file to serve
            root = None
        path = None if root is None else (Path(root) / RECORDINGS_DIR / recording_file_name(e.execution_id))
        if path is not None and path.is_file():
            path = path.resolve()
            self.editor_executions[e.execution_id] = str(path)
            rec = {
                "path": str(path),
                "url": f"/api/e/recording?execution_id={e.execution_id}",
                "open": f"rerun {path}",
            }
        else:
            rec = None
        return {
            "execution_id": e.execution_id,
            "outcome": e.outcome,
            "success": e.outcome == "success",
            "failure_reason": e.failure_reason,
            "detail": detail,
            "source": e.source,
            "scene_id": e.scenario_id,
            "recording": rec,
        }

    def _source_demo(self, demo_id: str) -> Demonstration | None:
        rt = self.editor_demos.get(demo_id)
        if rt is not None:
            return rt.demo()
        st = self.proj.demonstrations.get(demo_id)
        if st is not None and st.demonstration is not None:
            return st.demonstration
        tid = self.fix_task.get(demo_id)
        if tid is not None and self.tasks[tid].events:
            return self.demo_of(self.tasks[tid])
        return None

    def _scene_landmarks(self, scene_id: str | None) -> tuple[Landmark, ...] | None:
        if scene_id is None:
            return None
        hit = self.editor_scenes.get(scene_id)
        return hit if hit is not None else self.proj.scenes.get(scene_id)

    def _editor_start(self, rec: RecordedEvent, e: DemonstrationStarted) -> None:
        parent = self._source_demo(e.parent_demo_id) if e.parent_demo_id else None
        scene = self._scene_landmarks(e.scene_id) or ()
        inherited = parent.landmarks if parent is not None else ()
        known = {lm.id for lm in inherited}
        lms = tuple(inherited) + tuple(lm for lm in scene if lm.id not in known)
        fold = DemonstrationFold(e.demo_id, parent.steps if parent is not None else None, lms)
        self.editor_demos[e.demo_id] = EditorRt(
            e.demo_id,
            e.action_id,
            e.robot,
            e.provider,
            e.parent_demo_id,
            e.scene_id,
            e.study_id,
            rec.actor_id,
            rec.occurred_at,
            fold,
        )
        self.editor_demos[e.demo_id].events.append(rec)
        self.editor_demos[e.demo_id]._effort_row(rec)

    # ------------------------------------------------------------------ reads

    def editor_rt(self, demo_id: object) -> EditorRt:
        rt = self.editor_demos.get(demo_id) if isinstance(demo_id, str) else None
        if rt is None:
            raise ApiError(404, "demo_id", demo_id, "no demonstration opened in the editor with this id")
        return rt

    def editor_checker(self, robot: str):
        from pbd.web.reach import StepChecker

        checkers = self.__dict__.setdefault("_editor_checkers", {"pr2": self.checker})
        if robot not in checkers:
            checkers[robot] = StepChecker(robot)
        return checkers[robot]

    def editor_catalog(self) -> dict[str, Any]:
        demos = []
        seen: set[str] = set()
        for st in sorted(self.proj.demonstrations.values(), key=lambda s: s.started_seq):
            if st.demonstration is None:
                continue
            seen.add(st.demo_id)
            demos.append(
                self._catalog_row(
                    st.demo_id,
                    st.action_id,
                    st.robot,
                    st.provider,
                    st.parent_demo_id,
                    st.scene_id,
                    st.study_id,
                    len(st.demonstration.step_ids),
                    st.completed,
                )
            )
        for rt in self.editor_demos.values():
            d = rt.demo()
            if rt.demo_id in seen or d is None:
                continue
            demos.append(
                self._catalog_row(
                    rt.demo_id,
                    rt.action_id,
                    rt.robot,
                    rt.provider,
                    rt.parent_demo_id,
                    rt.scene_id,
                    rt.study_id,
                    len(d.step_ids),
                    rt.completed,
                )
            )
        scenes = {**self.proj.scenes, **self.editor_scenes}
        robots_of = {st.scene_id: st.robot for st in self.proj.demonstrations.values() if st.scene_id}
        return {
            "demonstrations": demos,
            "scenes": [
                {
                    "scene_id": sid,
                    "robot": robots_of.get(sid) or ("fetch" if _PBDA_SCENE.search(sid) else "pr2"),
                    "has_goal": self._exec_scene(sid) is not None,
                    "landmarks": [_landmark_json(lm) for lm in lms],
                }
                for sid, lms in scenes.items()
            ],
        }

    @staticmethod
    def _catalog_row(demo_id, action_id, robot, provider, parent, scene_id, study_id, n, completed):
        return {
            "demo_id": demo_id,
            "action_id": action_id,
            "robot": robot,
            "provider": provider,
            "parent_demo_id": parent,
            "scene_id": scene_id,
            "study_id": study_id,
            "steps": n,
            "completed": bool(completed),
        }

    def _current_scene(self, rt: EditorRt, demo: Demonstration | None):
        """(scenario for resolving, current landmarks under the demo's ids, matching rows,
        the scene's objects as (landmark id, object)), cached per demonstration state (the
        registration only changes with the landmarks its frames reference)."""
        refs = None if demo is None else demo.referenced_landmark_ids
        hit = rt.scene_cache
        if hit is not None and hit[0] == refs:
            return hit[1]
        out = self._register_scene(rt, demo)
        rt.scene_cache = (refs, out)
        return out

    def _register_scene(self, rt: EditorRt, demo: Demonstration | None):
        observed = self._scene_landmarks(rt.scene_id)
        lms = rt.fold.landmarks or ()
        if observed is None:  # no scene: the demonstration's own landmarks where they were recorded
            poses = {lm.id: lm.pose_array() for lm in lms}
            return Scenario(f"{rt.demo_id}/recorded", poses), tuple(lms), [], [(lm.id, lm) for lm in lms]
        from robots.executor import register

        assignment = register(demo, observed) if demo is not None else {}
        by_obs = {v: k for k, v in assignment.items()}
        demo_ids = {lm.id for lm in lms}
        current: list[Landmark] = []
        objects = []
        for o in observed:
            ref = by_obs.get(o.id)
            if ref is None and o.id in demo_ids and o.id not in assignment:
                ref = o.id
            if ref is None:
                continue
            current.append(Landmark(ref, o.dims, o.pose_array()))
            objects.append((ref, o))
        poses = {lm.id: lm.pose_array() for lm in lms}
        poses.update({lm.id: lm.pose_array() for lm in current})
        matching = []
        if demo is not None:
            refs = demo.referenced_landmarks()
            if refs:
                m = match_landmarks(
                    refs, observed, threshold_l1_m=demo.match_threshold_l1_m, order=demo.dimension_order
                )
                for r in refs:
                    matching.append(
                        {
                            "landmark_id": r.id,
                            "matched_to": assignment.get(r.id),
                            "l1_m": round(float(m.distances.get(r.id, 0.0)), 6),
                            "closest": assignment.get(r.id),
                        }
                    )
        return Scenario(f"{rt.scene_id}/registered", poses), tuple(current), matching, objects

    def editor_view(self, rt: EditorRt, op: dict[str, Any] | None = None) -> dict[str, Any]:
        """EDITOR of the contract: the list view's rows, reachability, undo state, effort
        (computed once per state of the demonstration; `op` says what the request did)."""
        with self.lock:
            rt.close()
            version = self.versions.get(rt.demo_id, 0)
            # an execution changes only `last_execution`: set below, not part of the cached state
            last = rt.executions[-1] if rt.executions else None
            key = (version, len(rt.undo), len(rt.redo), rt.completed)
            if rt.view_cache is not None and rt.view_cache[0] == key:
                return {**rt.view_cache[1], "last_execution": last, "op": op}
            # a consistent snapshot under the lock; resolving and reachability outside it
            demo = rt.demo()
            scene = self._current_scene(rt, demo)
            snap = SimpleNamespace(
                **{f: getattr(rt, f) for f in _SNAPSHOT_FIELDS},
                undo=bool(rt.undo),
                redo=bool(rt.redo),
                effort_in=tuple(list(x) for x in rt.effort_in),
                row_cache=rt.row_cache,
                reach_memo=rt.reach_memo,
            )
        out = self._view(snap, version, demo, scene)
        with self.lock:
            if rt.view_cache is None or rt.view_cache[0] != key:
                current = (self.versions.get(rt.demo_id, 0), len(rt.undo), len(rt.redo), rt.completed)
                if current == key:
                    rt.view_cache = (key, out)
        return {**out, "last_execution": last, "op": op}

    def _view(self, rt, version: int, demo: Demonstration | None, scene) -> dict[str, Any]:
        scenario, _, matching, objects = scene
        rows: list[dict[str, Any]] = []
        unreachable = 0
        if demo is not None:
            resolved = demo.resolve(scenario)
            steps = demo.all_steps
            answers = _reach(self.editor_checker(rt.robot), steps, resolved, rt.reach_memo)
            rows = _rows(demo, steps, resolved, answers, rt.row_cache)
            unreachable = sum(not a.reachable for a in answers)
        return {
            "demo_id": rt.demo_id,
            "version": version,
            "action_id": rt.action_id,
            "robot": rt.robot,
            "provider": rt.provider,
            "parent_demo_id": rt.parent_demo_id,
            "scene_id": rt.scene_id,
            "user": rt.user,
            "completed": rt.completed,
            "scene": _scene_json(rt.robot, objects),
            "matching": matching,
            "steps": rows,
            "unreachable": unreachable,
            "can_undo": rt.undo,
            "can_redo": rt.redo,
            "effort": self._effort(rt),
            "timing": {
                "started_at": rt.started_at.isoformat(),
                "first_gesture_at": None if rt.first_gesture_at is None else rt.first_gesture_at.isoformat(),
                "last_gesture_at": None if rt.last_gesture_at is None else rt.last_gesture_at.isoformat(),
                "seconds_first_to_last": None
                if rt.first_gesture_at is None
                else round((rt.last_gesture_at - rt.first_gesture_at).total_seconds(), 3),
            },
        }

    @staticmethod
    def _effort(rt) -> dict[str, Any]:
        """What `assets.people.build_adaptation_effort` counts for this demonstration, by the
        same function (`programming_effort`) over its events' (kind, gesture, time), which
        `EditorRt._effort_row` keeps as the events come."""
        from pbd_model.analysis import programming_effort

        kinds, gestures, times = rt.effort_in
        eff = programming_effort([rt.demo_id] * len(kinds), kinds, gestures, times)
        return {
            "demo_gestures": int(eff.demo_gestures[0]),
            "mod_gestures": int(eff.mod_gestures[0]),
            "seconds": round(float(eff.seconds[0]), 3),
        }

    # ------------------------------------------------------------------ writes: open

    def editor_open(self, body: Mapping[str, Any], user: str | None) -> EditorRt:
        cid = self._cid(body)
        src = body.get("source_demo_id")
        if src is not None and not isinstance(src, str):
            raise ApiError(
                400, "source_demo_id", src, "must be a demonstration id or null (start from scratch)"
            )
        user = body.get("user", user) if user is None else user
        user = "local" if user is None else user
        if not isinstance(user, str) or not ID_RE.match(user):
            raise ApiError(400, "user", user, "must be 1-64 letters, digits, '_', '-' or '.'")
        demo_id = body.get("demo_id") or f"edit/{uuid.UUID(hex=cid).hex[:12]}"
        if not isinstance(demo_id, str) or not EDITOR_ID_RE.match(demo_id):
            raise ApiError(400, "demo_id", demo_id, "must be 1-120 letters, digits, '_', '-', '.' or '/'")
        observed = body.get("observed")
        scene_id = body.get("scene_id")
        if scene_id is not None and (not isinstance(scene_id, str) or not EDITOR_ID_RE.match(scene_id)):
            raise ApiError(400, "scene_id", scene_id, "must be 1-120 letters, digits, '_', '-', '.' or '/'")
        new_scene = _observed_body(observed) if observed is not None else None
        if new_scene is not None and scene_id is None:
            raise ApiError(400, "scene_id", None, "name the new scene the observed landmarks belong to")
        with self.lock:
            if cid in self.seen:
                for rt in self.editor_demos.values():
                    if rt.events and rt.events[0].event_id == f"web:c:{cid}{_OPEN_SUFFIX}":
                        return rt
            source = None
            meta = None
            if src is not None:
                source = self._source_demo(src)
                if source is None:
                    raise ApiError(404, "source_demo_id", src, "no demonstration with steps has this id")
                meta = self._demo_meta(src)
            if demo_id in self.versions or demo_id in self.editor_demos:
                raise ApiError(409, "demo_id", demo_id, "a stream with this id exists: choose another id")
            if scene_id is None:
                scene_id = meta["scene_id"] if meta else None
            if new_scene is not None:
                if self._scene_landmarks(scene_id) is not None:
                    raise ApiError(409, "scene_id", scene_id, "a scene with this id was observed already")
                observed_lms = new_scene
            else:
                observed_lms = self._scene_landmarks(scene_id)
                if scene_id is not None and observed_lms is None:
                    raise ApiError(404, "scene_id", scene_id, "no scene (LandmarksObserved) with this id")
            action_id = body.get("action_id") or (meta["action_id"] if meta else None)
            if not isinstance(action_id, str) or not EDITOR_ID_RE.match(action_id):
                raise ApiError(400, "action_id", action_id, "required without a source: the action's id")
            robot = body.get("robot") or (meta["robot"] if meta else None)
            if robot not in ("pr2", "fetch"):
                raise ApiError(400, "robot", robot, "must be pr2 or fetch")
            provider = body.get("provider") or ("adaptation" if src is not None else "local_user")
            if provider not in ("adaptation", "local_user"):
                raise ApiError(400, "provider", provider, "must be adaptation or local_user")
            if source is not None and observed_lms is not None:
                from robots.executor import register

                try:
                    register(source, observed_lms)
                except UnmatchedLandmark as err:
                    first = next(iter(err.unmatched))
                    raise ApiError(
                        422,
                        f"landmarks.{first}",
                        first,
                        str(err),
                        matching=[
                            {
                                "landmark_id": k,
                                "matched_to": None,
                                "closest": c,
                                "l1_m": None if not np.isfinite(d) else round(d, 6),
                            }
                            for k, (c, d) in err.unmatched.items()
                        ],
                    ) from None
            items = []
            who = (ActorKind.LOCAL_USER, user)
            if new_scene is not None:
                assert scene_id is not None  # refused above (400) for observed landmarks without one
                items.append(
                    (
                        LandmarksObserved(
                            scene_id=scene_id,
                            landmarks=tuple(
                                LandmarkPose(lm.id, *map(float, lm.dims), *map(float, lm.pose_array()))
                                for lm in new_scene
                            ),
                        ),
                        f"web:c:{cid}:scene",
                        *who,
                        None,
                    )
                )
            items.append(
                (
                    DemonstrationStarted(
                        demo_id=demo_id,
                        action_id=action_id,
                        robot=robot,
                        provider=Provider(provider),
                        parent_demo_id=src,
                        scene_id=scene_id,
                        study_id=meta["study_id"] if meta else None,
                    ),
                    f"web:c:{cid}{_OPEN_SUFFIX}",
                    *who,
                    self._worker_clock(body),
                )
            )
            self._append(items, {demo_id: 0})
            return self.editor_demos[demo_id]

    def _demo_meta(self, demo_id: str) -> dict[str, Any]:
        rt = self.editor_demos.get(demo_id)
        if rt is not None:
            return {
                "scene_id": rt.scene_id,
                "action_id": rt.action_id,
                "robot": rt.robot,
                "study_id": rt.study_id,
            }
        st = self.proj.demonstrations.get(demo_id)
        if st is not None:
            return {
                "scene_id": st.scene_id,
                "action_id": st.action_id,
                "robot": st.robot,
                "study_id": st.study_id,
            }
        t = self.tasks[self.fix_task[demo_id]]
        seed = self.proj.demonstrations[self.studies[t.study_id].seed_ids[t.action - 1]]
        return {
            "scene_id": seed.scene_id,
            "action_id": seed.action_id,
            "robot": seed.robot,
            "study_id": t.study_id,
        }

    # ------------------------------------------------------------------ writes: operations

    def editor_op(self, body: Mapping[str, Any]) -> tuple[EditorRt, dict[str, Any]]:
        """Apply one operation (contract "Operations"); returns the demo and the `op` answer."""
        _phases.wait = _phases.append = 0.0
        cid = self._cid(body)
        rt = self.editor_rt(body.get("demo_id"))
        op = body.get("op")
        if op not in OPS:
            raise ApiError(400, "op", op, f"must be one of {list(OPS)}")
        if cid in self.seen:
            return rt, {"op": op, "repeated": True}
        v = body.get("expected_version")
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ApiError(
                400, "expected_version", v, "must be the demonstration's version (an integer >= 0)"
            )
        gesture = body.get("gesture_id")
        if gesture is not None and (not isinstance(gesture, str) or not ID_RE.match(gesture)):
            raise ApiError(400, "gesture_id", gesture, "must be 1-64 letters, digits, '_', '-' or '.'")
        when = self._worker_clock(body)
        t = time.perf_counter()
        with self.lock:
            _phases.wait = time.perf_counter() - t
            if cid in self.seen:
                return rt, {"op": op, "repeated": True}
            rt = self.editor_demos[rt.demo_id]
            rt.close()
            version = self.versions.get(rt.demo_id, 0)
            gid = f"{rt.demo_id}/{gesture or 'g-' + cid[:16]}"
            who = (ActorKind.LOCAL_USER, rt.user)
            demo = rt.demo()
            answer: dict[str, Any] = {"op": op, "gesture_id": gid, "created_step_ids": []}
            if op in ("undo", "redo"):
                events = self._revert_events(rt, demo, op, gid, v, version)
            elif op == "finish":
                self._version(rt, v, version)
                events = [DemonstrationCompleted(demo_id=rt.demo_id)]
                answer["gesture_id"] = None
            elif op == "record":
                events = [self._record_event(rt, demo, body, answer, v, version)]
            else:
                if demo is None:
                    raise ApiError(409, "op", op, "the demonstration has no step yet: record one first")
                edit = self._edit(rt, demo, op, body, gid, answer, v, version)
                from pbd_model.edit_events import edit_events  # the one edit -> events mapping

                # one edit, or the edits of one gesture (a change of frame of several steps),
                # applied in turn: their events go in ONE append below (all or nothing)
                events, cur = [], demo
                for e in edit if isinstance(edit, list) else [edit]:
                    try:
                        after = e.apply(cur)
                    except ValidationError as err:
                        raise _edit_error(err, op) from None
                    events += edit_events(rt.demo_id, cur, e, after)
                    cur = after
            if not events:
                answer["changed"] = False
                return rt, answer
            items: list[tuple[Event, str, ActorKind, str, datetime | None]] = [
                (ev, f"web:c:{cid}:{k}", *who, when) for k, ev in enumerate(events)
            ]
            # queued under the lock (the log's order), made durable and applied without it, so
            # concurrent operations share the store's group commit (`WebState._settle`)
            pending = self._submit(items, {rt.demo_id: version})
        t = time.perf_counter()
        try:
            self._settle(pending)
        except ApiError as err:
            if err.status == 409:
                err.extra["current_version"] = self.versions.get(rt.demo_id, 0)
            raise
        finally:
            _phases.append = time.perf_counter() - t
        answer["changed"] = True
        return self.editor_demos[rt.demo_id], answer

    def _version(self, rt: EditorRt, v: int, version: int) -> None:
        if v != version:
            raise ApiError(
                409,
                "expected_version",
                v,
                f"the demonstration is at version {version}: reload it",
                current_version=version,
            )

    def _steps(
        self, rt: EditorRt, demo: Demonstration, body: Mapping[str, Any], name: str, min_len: int = 1
    ) -> tuple[str, ...]:
        raw = body.get(name)
        ids = (raw,) if name == "step_id" else raw
        if isinstance(ids, str) or not isinstance(ids, list | tuple) or len(ids) < min_len:
            what = "a step id" if name == "step_id" else f"a list of at least {min_len} step id(s)"
            raise ApiError(400, name, raw, f"must be {what}")
        known = set(demo.step_ids)
        for k, sid in enumerate(ids):
            field_name = name if name == "step_id" else f"{name}[{k}]"
            if not isinstance(sid, str):
                raise ApiError(400, field_name, sid, "must be a step id (a string)")
            if sid not in known:
                raise ApiError(
                    409,
                    field_name,
                    sid,
                    f"no step {sid!r} in demonstration {rt.demo_id!r} (deleted in another tab?): reload it",
                    current_version=self.versions.get(rt.demo_id, 0),
                )
        if len(set(ids)) != len(ids):
            raise ApiError(400, name, list(ids), "a step id is repeated")
        return tuple(sid for sid in ids if isinstance(sid, str))  # all of them (checked above)

    def _edit(self, rt, demo, op, body, gid, answer, v, version):
        if op == "reorder":
            arm = body.get("arm")
            if arm not in [a.value for a in demo.arms]:
                raise ApiError(
                    400, "arm", arm, f"must be an arm of the demonstration: {[a.value for a in demo.arms]}"
                )
            order = self._steps(rt, demo, body, "order")
            self._version(rt, v, version)
            return Reorder(Arm(arm), order, gid)
        if op == "change_frame":
            return self._change_frames(rt, demo, body, gid, v, version)
        ids = self._steps(rt, demo, body, "step_ids", 2 if op == "group" else 1)
        self._version(rt, v, version)
        if op == "duplicate":
            new = fresh_step_ids(demo, ids)
            answer["created_step_ids"] = list(new)
            return Duplicate(ids, new, gid)
        if op == "delete":
            return Delete(ids, gid)
        scenario = self._current_scene(rt, demo)[0]
        if op == "group":
            return Group(ids, gid, scenario)
        # move
        if (body.get("pose_base") is None) == (body.get("delta") is None):
            raise ApiError(400, "pose_base", body.get("pose_base"), "give either pose_base or delta")
        if body.get("delta") is not None:
            d = body["delta"]
            if not isinstance(d, dict) or set(d) - set(_DELTA_KEYS):
                raise ApiError(400, "delta", d, f"must be an object with keys among {list(_DELTA_KEYS)}")
            vals = []
            for k in _DELTA_KEYS:
                x = d.get(k, 0.0)
                if isinstance(x, bool) or not isinstance(x, int | float) or not np.isfinite(x) or abs(x) > 10:
                    raise ApiError(400, f"delta.{k}", x, "must be a finite number (m or rad), |x| <= 10")
                vals.append(float(x))
            return MoveGroup(ids, *vals, gesture_id=gid, scenario=scenario)
        target = pose_body(body.get("pose_base"))
        old = demo.resolve(scenario)[demo.index_of(ids[0])]
        rot = geometry.quat_multiply(target[3:], geometry.quat_conjugate(old[3:]))
        rpy = geometry.quat_to_rpy(rot / np.linalg.norm(rot))
        dx, dy, dz = (target[:3] - old[:3]).tolist()
        return MoveGroup(ids, dx, dy, dz, *map(float, rpy), gesture_id=gid, scenario=scenario)

    def _change_frames(self, rt, demo, body, gid, v, version) -> list[ChangeFrame]:
        """One change of frame of one step (`step_id`) or several (`step_ids`): one ChangeFrame
        per step, all with the gesture id, each checked against the demonstration as the ones
        before it leave it (a frame `previous` is each step's own predecessor)."""
        if ("step_id" in body) == ("step_ids" in body):
            raise ApiError(400, "step_ids", body.get("step_ids"), "give either step_id or step_ids")
        ids = self._steps(rt, demo, body, "step_id" if "step_id" in body else "step_ids")
        self._version(rt, v, version)
        scenario = self._current_scene(rt, demo)[0]
        edits, cur = [], demo
        for sid in ids:
            edit = ChangeFrame(sid, self._frame(rt, cur, sid, body.get("frame"), demo), gid, scenario)
            try:
                cur = edit.apply(cur)
            except ValidationError as err:
                raise _edit_error(err, "change_frame") from None
            edits.append(edit)
        return edits

    def _frame(
        self, rt: EditorRt, demo: Demonstration, sid: str, f: object, scene_demo: Demonstration | None = None
    ) -> FrameRef:
        """The frame `f` of the body for step `sid` of `demo`; landmarks are those of the scene as
        registered for `scene_demo` (default `demo`: the demonstration the page sees)."""
        if not isinstance(f, dict):
            raise ApiError(
                400, "frame", f, 'must be {"kind": "base" | "landmark" | "previous" | "step", ...}'
            )
        kind = f.get("kind")
        if kind == "base":
            return FrameRef.base()
        if kind == "landmark":
            lid = f.get("landmark_id")
            current = {lm.id for lm in self._current_scene(rt, scene_demo or demo)[1]}
            if not isinstance(lid, str) or lid not in current:  # a list or an object is unhashable
                raise ApiError(
                    400, "frame.landmark_id", lid, f"not a landmark of this scene: {sorted(current)}"
                )
            return FrameRef.landmark(lid)
        if kind == "previous":
            prev = demo.predecessor(sid)
            if prev is None:
                raise ApiError(
                    400, "frame.kind", kind, f"step {sid!r} is the first of its arm: no previous step"
                )
            return FrameRef.step(prev.id)
        if kind == "step":
            target = f.get("step_id")
            if not isinstance(target, str) or target not in demo.step_ids:
                raise ApiError(
                    409 if isinstance(target, str) else 400,
                    "frame.step_id",
                    target,
                    f"no step {target!r} in demonstration {rt.demo_id!r}",
                    current_version=self.versions.get(rt.demo_id, 0),
                )
            if target == sid:
                raise ApiError(400, "frame.step_id", target, "a step cannot be relative to itself")
            if demo.step(target).arm is not demo.step(sid).arm:
                raise ApiError(400, "frame.step_id", target, "must be a step of the same arm")
            if target in demo.descendants(sid):
                raise ApiError(
                    400,
                    "frame.step_id",
                    target,
                    f"step {target!r} is relative to {sid!r}: that would form a cycle",
                )
            return FrameRef.step(target)
        raise ApiError(400, "frame.kind", kind, "must be base, landmark, previous or step")

    def _record_event(self, rt, demo, body, answer, v, version) -> StepRecorded:
        pose = pose_body(body.get("pose_base"))
        gripper = body.get("gripper")
        if gripper not in ("open", "closed"):
            raise ApiError(400, "gripper", gripper, "must be open or closed")
        import robots

        arm_names = list(robots.load_robot(rt.robot).arms)
        arm = body.get("arm", arm_names[0])
        if arm not in arm_names:
            raise ApiError(400, "arm", arm, f"must be an arm of {rt.robot}: {arm_names}")
        self._version(rt, v, version)
        used = set(demo.step_ids) if demo is not None else set()
        used |= rt.recorded_ids
        n = len(used) + 1
        while f"s{n}" in used:
            n += 1
        sid = f"s{n}"
        current = self._current_scene(rt, demo)[1]
        step = record_step(sid, arm, pose, Gripper(gripper), current)
        answer["created_step_ids"] = [sid]
        return StepRecorded(
            demo_id=rt.demo_id,
            step_id=sid,
            arm=step.arm,
            gripper=step.gripper,
            **_frame_fields(step.frame),
            **_pose(step.pose_array()),
        )

    def _revert_events(self, rt, demo, kind, gid, v, version) -> list:
        stack = rt.undo if kind == "undo" else rt.redo
        if not stack:
            raise ApiError(409, kind, None, f"nothing to {kind}")
        self._version(rt, v, version)
        g = stack[-1]
        target = g.before if kind == "undo" else g.after
        if target is None or demo is None:
            raise ApiError(
                409,
                kind,
                g.gesture_id,
                f"cannot {kind} gesture {g.gesture_id!r}: a demonstration keeps at least one step",
            )
        try:
            edits = diff_events(rt.demo_id, demo, target, gid, rt.fold.landmarks)
        except ValidationError as err:
            raise ApiError(409, kind, g.gesture_id, str(err)) from None
        return [
            EditReverted(demo_id=rt.demo_id, gesture_id=gid, reverted_gesture_id=g.gesture_id, kind=kind),
            *edits,
        ]

    # ------------------------------------------------------------------ execute

    def _exec_scene(self, scene_id: str | None):
        """(robots.scenes.Scene, Goal) of a scene the executor can run in, else None."""
        if scene_id is None:
            return None
        goal = self.editor_goals.get(scene_id)
        m = _PBDA_SCENE.search(scene_id)
        if goal is None or m is None:
            return None
        from robots import pbda
        from robots.executor import Goal

        phase = m.group(2)
        assert phase in ("source", "target")  # the only words _PBDA_SCENE's second group matches
        return pbda.start_scene(int(m.group(1)), phase), Goal.from_record(json.loads(goal))

    def editor_execute(self, body: Mapping[str, Any], data_dir) -> tuple[EditorRt, dict[str, Any]]:
        cid = self._cid(body)
        rt = self.editor_rt(body.get("demo_id"))
        eid = f"{rt.demo_id}/exec/{cid[:12]}"

        def known() -> dict[str, Any] | None:
            return next((x for x in rt.executions if x["execution_id"] == eid), None)

        with self.lock:
            hit = known()
            if hit is not None:
                return rt, hit
            demo = rt.demo()
            if demo is None:
                raise ApiError(409, "demo_id", rt.demo_id, "the demonstration has no step yet")
            found = self._exec_scene(rt.scene_id)
            if found is None:
                raise ApiError(
                    409,
                    "scene_id",
                    rt.scene_id,
                    "no goal is recorded for this scene: the geometric success check needs one "
                    "(the PbD+A study's scenes have theirs)",
                )
            scene, goal = found
            scenario = self._current_scene(rt, demo)[0]
        # outside the lock, and in the execution process: hundreds of milliseconds of Python
        # that would otherwise hold this process's GIL while other users' operations wait
        outcome, failure, detail = _run_execution(data_dir, eid, demo, scene, goal, scenario, rt.robot)
        event = ExecutionFinished(
            execution_id=eid,
            demo_id=rt.demo_id,
            scenario_id=rt.scene_id,
            action_id=rt.action_id,
            outcome=outcome,
            score="manual",
            failure_reason=failure,
            source="simulated",
            study_id=rt.study_id,
        )
        # queued under the lock, made durable without it (as an operation's append): the other
        # users' operations do not wait behind this append's fsync
        with self.lock:
            pending = None
            if known() is None:
                pending = self._submit(
                    [(event, f"web:c:{cid}:exec", ActorKind.ROBOT, f"{rt.robot}-simulated", None)]
                )
        if pending is not None:
            self._settle(pending)
        with self.lock:
            ex = known()
            if ex is None:  # appended by another process (the log was folded again)
                rt = self.editor_demos[rt.demo_id]
                ex = next(
                    (x for x in rt.executions if x["execution_id"] == eid), None
                ) or self._execution_json(event, None)
            ex["detail"] = detail
        return rt, ex


# ---------------------------------------------------------------------------------------- executions

_POOL: ProcessPoolExecutor | None = None
_READY: Future | None = None  # the execution process's start (its pid once it can take a job)
_POOL_LOCK: Final = threading.Lock()


def _pool() -> ProcessPoolExecutor | None:
    """The process that runs simulated executions (one, spawned once per server process, its
    modules imported at start), or None where processes cannot be made (then in-process).
    The process is started by the first call (`_READY` says when it can take a job)."""
    global _POOL, _READY
    with _POOL_LOCK:
        if _POOL is None:
            import multiprocessing
            import os

            try:
                ctx = multiprocessing.get_context("spawn")  # not fork: the server has threads
                pool = ProcessPoolExecutor(
                    max_workers=1, mp_context=ctx, initializer=_start_executor, initargs=(os.getpid(),)
                )
                _READY = pool.submit(os.getpid)  # spawns the process now, not at the first execution
            except (OSError, ValueError):
                return None
            _POOL = pool
        return _POOL


def _watch_parent(parent: int) -> None:
    """In the execution process: exit as soon as the server that made it is gone (killed, so no
    shutdown reached this process): it never outlives the server."""
    import os
    import time

    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


EXECUTOR_NICE: Final = 10  # the execution process's niceness at start (added to the server's)
EXECUTOR_STARVED_S: Final = 2.0  # [s] an execution not done by then runs at EXECUTOR_NICE instead


def _threads(pid: int | None = None) -> list[int]:
    """The thread ids of process `pid` (default this one; Linux), or [] where not listed."""
    import os

    try:
        return sorted(int(t) for t in os.listdir(f"/proc/{pid or 'self'}/task"))
    except (OSError, ValueError):
        return []


def _set_idle(pid: int | None = None) -> bool:
    """Every thread of process `pid` (default this one) to SCHED_IDLE: it runs only on a CPU that
    nothing else wants (nice +19 still takes ~1.5 % of a CPU from a busy nice-0 thread, +10 ~10 %;
    an idle thread ~0.3 %). Per thread: Linux schedules threads, and numpy's BLAS threads exist
    before the initializer runs. False where the policy is not available."""
    import os

    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_IDLE"):
        return False
    ok = False
    for tid in _threads(pid) or ([0] if pid is None else []):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
            ok = True
    return ok


def _set_normal(pid: int, nice: int) -> bool:
    """Every thread of process `pid` back to SCHED_OTHER at niceness `nice` (`_run_execution`
    when an execution starved); False where not permitted (leaving SCHED_IDLE needs
    CAP_SYS_NICE or an RLIMIT_NICE that allows `nice`)."""
    import os

    ok = False
    for tid in _threads(pid):
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            ok = True
        except OSError:
            continue
    return ok


def _start_executor(parent: int) -> None:
    """The execution process's initializer: the parent watch, the imports (at the server's
    priority: the server waits for them before it serves), then niceness `EXECUTOR_NICE` and
    SCHED_IDLE for every thread. A simulated execution and its recording cost ~0.3 s of CPU in
    the background; on a 2-core machine at the server's priority they delayed other users'
    editor operations (operations overlapping an execution had p99 117 ms against 52 ms for the
    others), and niceness +10 alone changed nothing measurable."""
    import os

    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watch", daemon=True).start()
    _warm_executor()
    for tid in _threads() or [0]:
        with contextlib.suppress(OSError):
            nice = min(19, os.getpriority(os.PRIO_PROCESS, tid) + EXECUTOR_NICE)
            os.setpriority(os.PRIO_PROCESS, tid, nice)
    _set_idle()


def _warm_executor() -> None:
    """In the execution process: import what an execution needs before the first one."""
    import assets.recordings_build  # noqa: F401
    import dashboards.recordings  # noqa: F401
    import robots.executor  # noqa: F401


def shutdown_executor() -> None:
    """Stop the execution process (the server's shutdown, `pbd.web.app`'s lifespan)."""
    global _POOL, _READY
    with _POOL_LOCK:
        pool, _POOL, _READY = _POOL, None, None
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


def _execution_job(data_dir, eid, demo, scene, goal, scenario, robot) -> tuple[Outcome, str | None, str]:
    """One simulated execution and its rerun recording: (outcome, failure reason, detail).
    `demo`, `goal`, `scenario` may come as `_portable` parts (from another process)."""
    from robots.executor import Goal, execute

    if isinstance(demo, tuple):
        demo_id, steps, landmarks, thr, order = demo
        demo = Demonstration(demo_id, steps, landmarks, thr, order)
        goal = Goal.from_record(goal)
        scenario = Scenario(scenario[0], scenario[1])
    res = execute(demo, scene, goal, robot)
    _write_recording(data_dir, eid, demo, scenario, robot, res)
    return res.outcome, None if res.failure_reason is None else res.failure_reason.value, res.detail


def _run_execution(data_dir, eid, demo, scene, goal, scenario, robot) -> tuple[Outcome, str | None, str]:
    """`_execution_job` in the execution process (the same function: the same answer), or here
    when that process is unavailable or broke. An execution still running after
    `EXECUTOR_STARVED_S` (its process gets no CPU: the machine is busy) finishes at niceness
    `EXECUTOR_NICE` instead of SCHED_IDLE where the server may raise it, then the process is
    idle again."""
    pool = _pool()
    if pool is not None:
        # the domain objects hold read-only mappings (not picklable): their parts go, the job
        # rebuilds them with the same constructors (poses as the same `Pose` objects)
        parts = (
            (demo.id, demo.all_steps, demo.landmarks, demo.match_threshold_l1_m, demo.dimension_order),
            goal.to_record(),
            (scenario.id, dict(scenario.landmark_poses)),
        )
        try:
            job = pool.submit(_execution_job, data_dir, eid, parts[0], scene, parts[1], parts[2], robot)
            try:
                return job.result(timeout=EXECUTOR_STARVED_S)
            except FuturesTimeout:
                pass
            ready = _READY
            pid = ready.result() if ready is not None and ready.done() and not ready.exception() else None
            import os

            nice = min(19, os.getpriority(os.PRIO_PROCESS, 0) + EXECUTOR_NICE)
            raised = pid is not None and _set_normal(pid, nice)
            try:
                return job.result()
            finally:
                if raised:
                    _set_idle(pid)
        except BrokenProcessPool:
            global _POOL
            with _POOL_LOCK:
                _POOL = None
    return _execution_job(data_dir, eid, demo, scene, goal, scenario, robot)


_READY_WAIT_S: Final = 15.0  # [s] at most the server's start waits for the execution process (~3 s quiet)


def warm_editor(state: EditorWrites, *, executor: bool = True) -> None:
    """Work the first editor requests would otherwise do, done at server start before it accepts
    connections (`pbd.web.app`'s lifespan): the execution process started first (when the log
    has a scene the executor can run in, and `executor`), its imports running while this process
    does the rest; the editor's lazy imports, the reachability checkers of both robots with the
    engine's first solve per arm (about a second, once per process: it was the first `open`'s
    tail), and the reachability of the PbD+A study's source demonstrations in their scenarios'
    scenes (`_warm_opens`); then it waits (at most `_READY_WAIT_S`) until the execution process
    can take a job, so the first execution does not wait for it to start. (`pbd serve` then moves
    what the server holds to the collector's permanent generation: `create_app(freeze_heap=True)`;
    a test process, which goes on with other tests, does not.)"""
    import robots.executor  # noqa: F401  (register: opening in a scene)
    from pbd_model.analysis import programming_effort  # noqa: F401

    runs = executor and any(state._exec_scene(sid) for sid in list(state.editor_goals))
    pool = _pool() if runs else None
    for robot in ("fetch", "pr2"):
        checker = state.editor_checker(robot)
        for arm in checker.robot.arms:  # a pose ahead of the base (its answer is cached, correct)
            checker.check([arm], np.array([[0.6, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0]]))
    _warm_opens(state)
    ready = _READY
    if pool is not None and ready is not None:
        # else the first execution waits for it (or runs in process: `_run_execution`)
        with contextlib.suppress(FuturesTimeout, BrokenProcessPool):
            ready.result(timeout=_READY_WAIT_S)


_WARM_OPENS_S: Final = 3.0  # [s CPU] at most spent on `_warm_opens` at start


def _warm_opens(state: EditorWrites) -> None:
    """The reachability of each PbD+A study demonstration in each scene of its scenario (source
    and target), as an open of it there answers it: the checker's cache then holds the poses,
    and the first open of a (demonstration, scene) does not wait for the engine (tens of ms,
    the open's p99). Bounded by `_WARM_OPENS_S` of CPU; the answers are the same either way."""
    import time

    t0 = time.process_time()
    scenes: dict[str, list[str]] = {}
    for sid in list(state.editor_goals):
        m = _PBDA_SCENE.search(sid)
        if m is not None and state._scene_landmarks(sid) is not None:
            scenes.setdefault(m.group(1), []).append(sid)
    for st in list(state.proj.demonstrations.values()):
        m = _PBDA_SCENE.search(st.scene_id or "")
        demo = st.demonstration
        if m is None or m.group(2) != "source" or demo is None or st.robot not in ("fetch", "pr2"):
            continue
        checker = state.editor_checker(st.robot)
        for sid in scenes.get(m.group(1), ()):
            if time.process_time() - t0 > _WARM_OPENS_S:
                return
            scene = state._scene_landmarks(sid) or ()
            known = {lm.id for lm in demo.landmarks}
            lms = tuple(demo.landmarks) + tuple(lm for lm in scene if lm.id not in known)
            rt = SimpleNamespace(demo_id=st.demo_id, scene_id=sid, fold=SimpleNamespace(landmarks=lms))
            try:
                scenario = state._register_scene(rt, demo)[0]  # type: ignore[arg-type]  # its fields
            except (UnmatchedLandmark, ValidationError):
                continue  # an open there is refused (422): nothing to warm
            steps = demo.all_steps
            checker.check([s.arm.value for s in steps], demo.resolve(scenario), [s.joints for s in steps])


# ---------------------------------------------------------------------------------------- helpers


_SCENE_JSON: Final[dict[tuple[str, int], tuple[Any, dict[str, Any]]]] = {}


def _scene_json(robot: str, objects) -> dict[str, Any]:
    """SCENE of the view: the robot, its table and the scene's objects under the demonstration's
    landmark ids. The same for every view of one registration (`objects` is the object that
    `_current_scene` keeps while the registration holds), so built once per registration."""
    key = (robot, id(objects))
    hit = _SCENE_JSON.get(key)
    if hit is not None and hit[0] is objects:
        return hit[1]
    out = {
        "robot": robot,
        "urdf": f"/robot/{robot}/robot.urdf",
        **_robot_table(robot),
        "landmarks": [
            {
                "landmark_id": ref,
                "object_id": o.id,
                "label": o.id if o.id == ref else f"{o.id} (as {ref})",
                "dims": _r(o.dims),
                "pose_base": _r(o.pose_array()),
            }
            for ref, o in objects
        ],
    }
    if len(_SCENE_JSON) > 1024:
        _SCENE_JSON.clear()
    _SCENE_JSON[key] = (objects, out)  # the object kept: its id is not reused while cached
    return out


@functools.cache
def _robot_table(robot: str) -> dict[str, Any]:
    """SCENE's `table` (and PR2 `joints`) as the crowd task page's (`pbd.web.views.scene`): the
    table of the robot's study, `robots.scenes.pbda_table` for Fetch (the PbD+A setup), the 2014
    tabletop's for the PR2."""
    from robots import PR2_TORSO_LIFT_M
    from robots.scenes import pbda_table, tabletop_2014

    if robot == "fetch":
        t = pbda_table()
        return {"table": {"x": list(t.x_m), "y": list(t.y_m), "height": t.height_m}}
    t = tabletop_2014().surfaces[0]
    return {
        "joints": {"torso_lift_joint": PR2_TORSO_LIFT_M},
        "table": {"x": list(t.x_m), "y": list(t.y_m), "height": t.height_m},
    }


def _landmark_json(lm: Landmark) -> dict[str, Any]:
    return {"landmark_id": lm.id, "label": lm.id, "dims": _r(lm.dims), "pose_base": _r(lm.pose_array())}


_SAME_POSE: Final = 1e-9  # [m, quaternion units]: a pose this close is the same pose (`_reach`)
_MEMO: Final = 4  # answers remembered per step (`_reach`)


def _reach(checker, steps, resolved: np.ndarray, memo: dict[str, list[tuple]]) -> list:
    """Every step's reachability (`checker.check`), reusing a step's recent answer (`memo`, step
    id -> [(arm, seed, pose, answer)], newest last) where its base-frame pose did not change:
    the same arm and seed and a pose within `_SAME_POSE` of the one answered. A change of frame,
    a group, an undo or a redo gives an unchanged step the same pose up to rounding (composed
    through other frames: not the same bits, so the checker's exact-pose cache would ask the
    engine again); only the steps an edit really moved reach the checker."""
    answers: list = [None] * len(steps)
    todo = []
    hist = [memo.get(s.id, []) for s in steps]
    # the newest answer of every step at once (one array operation), older ones where it differs
    last = np.array([h[-1][2] if h else np.full(7, np.inf) for h in hist]).reshape(-1, 7)
    same = np.max(np.abs(last - resolved), axis=1) <= _SAME_POSE
    for i, s in enumerate(steps):
        for k, (arm, seed, pose, a) in enumerate(reversed(hist[i])):
            if (
                arm is s.arm
                and seed == s.joints
                and (same[i] if k == 0 else np.max(np.abs(pose - resolved[i])) <= _SAME_POSE)
            ):
                answers[i] = a
                break
        else:
            todo.append(i)
    if todo:
        arms = [steps[i].arm.value for i in todo]
        got = checker.check(arms, resolved[todo], [steps[i].joints for i in todo])
        for i, a in zip(todo, got, strict=True):
            answers[i] = a
            s = steps[i]
            memo[s.id] = [*memo.get(s.id, [])[-(_MEMO - 1) :], (s.arm, s.joints, resolved[i].copy(), a)]
    return answers


def _rows(demo: Demonstration, steps, resolved: np.ndarray, answers, cache: dict[str, tuple]) -> list:
    """The list view's rows. A step's row is kept (`cache`, step id -> (step, answer, parts, row)) while its
    parts are the same: the step object (the fold keeps an unchanged step's object), its
    base-frame pose, row, index in its arm, whether its frame is the previous step, and the
    checker's answer (the same `StepReach` object for the same pose): an edit rebuilds only
    the rows of the steps it changed, as the crowd task page does (`pbd.web.views.demo`)."""
    rows = []
    arm_index: dict[str, int] = {}
    for i, (s, a) in enumerate(zip(steps, answers, strict=True)):
        k = arm_index.get(s.arm.value, 0)
        arm_index[s.arm.value] = k + 1
        prev = None
        if s.frame.kind is FrameKind.STEP:
            p = demo.predecessor(s.id)
            prev = p is not None and p.id == s.frame.target
        parts = (resolved[i].tobytes(), i, k, prev)
        hit = cache.get(s.id)
        if hit is not None and hit[0] is s and hit[1] is a and hit[2] == parts:
            rows.append(hit[3])
            continue
        row = {
            "step_id": s.id,
            "row": i,
            "index": k,
            "arm": s.arm.value,
            "frame": _frame_json(demo, s),
            "gripper": s.gripper.value,
            "pose_base": np.round(resolved[i], _ROUND).tolist(),
            "pose_in_frame": np.round(s.pose_array(), _ROUND).tolist(),
            "reachable": a.reachable,
            "joints": None if a.joints is None else [round(v, _ROUND) for v in a.joints],
            "reason": a.reason,
        }
        cache[s.id] = (s, a, parts, row)
        rows.append(row)
    return rows


def _frame_json(demo: Demonstration, s) -> dict[str, Any]:
    kind = s.frame.kind
    if kind is FrameKind.LANDMARK:
        return {"kind": "landmark", "landmark_id": s.frame.target, "step_id": None, "label": s.frame.target}
    if kind is FrameKind.STEP:
        prev = demo.predecessor(s.id)
        is_prev = prev is not None and prev.id == s.frame.target
        return {
            "kind": "previous" if is_prev else "step",
            "landmark_id": None,
            "step_id": s.frame.target,
            "label": f"previous ({s.frame.target})" if is_prev else f"step {s.frame.target}",
        }
    return {"kind": "base", "landmark_id": None, "step_id": None, "label": "base"}


def _observed_body(v: object) -> tuple[Landmark, ...]:
    if not isinstance(v, list) or not v or len(v) > 50:
        raise ApiError(400, "observed", v, "must be a list of 1-50 landmarks {landmark_id, dims, pose_base}")
    out = []
    for i, lm in enumerate(v):
        if not isinstance(lm, dict):
            raise ApiError(400, f"observed[{i}]", lm, "must be {landmark_id, dims, pose_base}")
        lid = lm.get("landmark_id")
        if not isinstance(lid, str) or not ID_RE.match(lid):
            raise ApiError(
                400, f"observed[{i}].landmark_id", lid, "must be 1-64 letters, digits, '_', '-' or '.'"
            )
        dims = lm.get("dims")
        if (
            not isinstance(dims, list)
            or len(dims) != 3
            or any(
                isinstance(x, bool) or not isinstance(x, int | float) or not np.isfinite(x) or not 0 < x < 5
                for x in dims
            )
        ):
            raise ApiError(400, f"observed[{i}].dims", dims, "must be [l, w, h], each within 0..5 m")
        try:
            pose = pose_body(lm.get("pose_base"))
        except ApiError as err:
            raise ApiError(400, f"observed[{i}].{err.field}", err.value, err.message) from None
        out.append(Landmark(lid, np.asarray(dims, float), pose))
    ids = [lm.id for lm in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ApiError(400, "observed", dup, "landmark ids must be unique")
    return tuple(out)


def _edit_error(err: ValidationError, op: str) -> ApiError:
    problems = getattr(err, "problems", None) or []
    if problems:
        f, v, why = problems[0]
        return ApiError(400, str(f), v, why)
    msg = str(err)
    m = re.search(r"(\w+)=(\[[^\]]*\]|'[^']*')", msg)
    if m:
        return ApiError(400, m.group(1), m.group(2), msg)
    return ApiError(400, "op", op, msg)


def _write_recording(data_dir, execution_id: str, demo: Demonstration, scenario: Scenario, robot: str, res):
    """The rerun recording of one execution, where `pbd replay <execution id>` writes it."""
    from pathlib import Path

    from assets.recordings_build import RECORDINGS_DIR, _robot_inputs, recording_file_name
    from dashboards.recordings import write_recording
    from dashboards.recordings.from_domain import ReachabilityJob

    job = ReachabilityJob()
    job.add(
        execution_id,
        "execution",
        f"execution {execution_id}: {demo.id} (simulated)",
        demo,
        scenario,
        simulated=True,
        outcome=res.outcome,
        notes=[n for n in ("manual", None if res.failure_reason is None else res.failure_reason.value) if n],
    )
    model, reach, dof = _robot_inputs(robot)
    job.solve(reach, dof)
    scene = job.scenes(model)[0]
    from pipelines.store.location import S3Location

    if isinstance(data_dir, S3Location):  # an object store: written locally, then one upload
        import tempfile

        obj = data_dir / RECORDINGS_DIR / recording_file_name(execution_id)
        with tempfile.TemporaryDirectory(prefix="pbd-recording-") as scratch:
            write_recording(scene, Path(scratch) / "execution.rrd")
            obj.upload(Path(scratch) / "execution.rrd")
        return obj
    path = Path(data_dir) / RECORDINGS_DIR / recording_file_name(execution_id)
    write_recording(scene, path)
    return path.resolve()
