"""Folding the event log into state as of any seq: demonstrations, tasks, scenarios, studies.

`project(events, as_of=N)` replays `RecordedEvent`s (in seq order, those with seq <= N) into the
domain's own values, so a demonstration folded from its events equals the `Demonstration` the
domain API (`pbd_model.action`, `pbd_model.adaptation`) builds from the same gestures:
- `DemonstrationStarted`: with a `parent_demo_id` it starts with the parent's steps as of that
  seq and the parent's landmarks, plus those of its own scene (`LandmarksObserved` of
  `scene_id`) whose ids the parent lacks; without a parent, its scene's landmarks. Decision on a
  landmark id both know: the parent's pose is kept, as the domain does
  (`pbda_study._Session`): the inherited steps were recorded relative to the parent's
  landmarks, and `Demonstration.landmarks` is the recorded scene. The child's own scene stays
  in `Projection.scenes[scene_id]` (resolve a fix in the scene it was made in with it).
- `StepRecorded`: a `Step` appended to its arm. Frames: base, landmark (`frame_landmark_id`),
  step (`frame_step_id`) and previous, which is bound to the step then last on that arm, as a
  `FrameRef.step` (so, as in the domain, it survives reorder).
- `StepMoved`: the step's pose in its frame (`Step.with_pose`); `StepFrameChanged`: new frame
  and the pose in it, as computed by the editor (`adaptation.ChangeFrame` computes the same);
  `StepsReordered`: `adaptation.Reorder`; `StepDeleted`: `adaptation.Delete` (dependents keep
  their absolute pose); consecutive `StepDuplicated` of one demonstration with one gesture id:
  one `adaptation.Duplicate` (copies appended, a copied group stays a group).
- Tasks: assigned, opened (count and sessions), fixed (`FixSubmitted`: fix demo, confidence).
- Scenarios: `Scenario` values with their landmarks and sampling metadata.
- Studies: the definition and the ids of the demonstrations, tasks and scenarios naming it.

Pure: no I/O; the caller reads the events (`pipelines.store.Store.read(as_of=...)`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any, Final

import numpy as np

from pbd_model.action import Action, Arm, Demonstration, FrameKind, FrameRef, Scenario, Step
from pbd_model.adaptation import Delete, Duplicate, Reorder
from pbd_model.errors import ValidationError
from pbd_model.events import (
    POSE_FIELDS,
    DemonstrationCompleted,
    DemonstrationStarted,
    FixSubmitted,
    LandmarkPose,
    LandmarksObserved,
    RecordedEvent,
    RobotName,
    ScenarioSampled,
    StepDeleted,
    StepDuplicated,
    StepFrameChanged,
    StepMoved,
    StepRecorded,
    StepsReordered,
    StudyDefined,
    TaskAssigned,
    TaskOpened,
)
from pbd_model.landmarks import Landmark

__all__ = [
    "DEMO_META_KEYS",
    "DemonstrationFold",
    "DemonstrationState",
    "Projection",
    "ProjectionError",
    "ScenarioState",
    "StudyState",
    "TaskState",
    "event_row",
    "fold_demonstration_rows",
    "landmark_of",
    "project",
]

_EDITS = (StepMoved, StepFrameChanged, StepDuplicated, StepDeleted, StepsReordered)


class ProjectionError(ValidationError):
    """An event cannot be folded into the state before it (named by seq, event and field)."""


@dataclass(frozen=True, slots=True)
class DemonstrationState:
    """A demonstration as of the projection's seq.

    `demonstration` is None until its first step (a domain `Demonstration` has at least one).
    `gestures` counts the distinct gesture ids of its edits (the adaptation paper's MOD count);
    `edits` counts its edit events.
    """

    demo_id: str
    action_id: str
    robot: RobotName
    provider: str
    parent_demo_id: str | None
    scene_id: str | None
    task_id: str | None
    study_id: str | None
    started_seq: int
    last_seq: int
    demonstration: Demonstration | None
    completed: bool = False
    edits: int = 0
    gestures: int = 0


@dataclass(frozen=True, slots=True)
class TaskState:
    """A crowd task: what was asked of whom, how often it was opened, and the fix submitted."""

    task_id: str
    scenario_id: str
    worker_id: str
    demo_id: str
    study_id: str | None
    assigned_seq: int
    opened: int = 0
    session_ids: tuple[str, ...] = ()
    fix_demo_id: str | None = None
    confidence: float | None = None
    confidence_scale: str | None = None
    submitted_seq: int | None = None


@dataclass(frozen=True, slots=True)
class ScenarioState:
    """A sampled scenario as a domain `Scenario` plus its landmarks and sampling metadata."""

    scenario_id: str
    action_id: str
    purpose: str
    scenario: Scenario
    landmarks: tuple[Landmark, ...]
    seed: int | None  # None for an imported scenario (ScenarioSampled.seed)
    seed_demo_id: str | None
    difficulty: int | None
    unreachable_step_ids: tuple[str, ...]
    study_id: str | None


@dataclass(frozen=True, slots=True)
class StudyState:
    """A study's definition and the ids of what names it (in seq order)."""

    study_id: str
    name: str
    robot: str
    source: str
    simulated: bool
    description: str
    demo_ids: tuple[str, ...] = ()
    task_ids: tuple[str, ...] = ()
    scenario_ids: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Projection:
    """Everything folded from the events with seq <= `as_of` (read-only mappings by id)."""

    as_of: int
    demonstrations: Mapping[str, DemonstrationState]
    tasks: Mapping[str, TaskState]
    scenarios: Mapping[str, ScenarioState]
    studies: Mapping[str, StudyState]
    scenes: Mapping[str, tuple[Landmark, ...]]

    def demonstration(self, demo_id: str) -> Demonstration:
        """The domain demonstration `demo_id`.

        Raises:
            ProjectionError: unknown id, or a demonstration without steps yet.
        """
        state = self.demonstrations.get(demo_id)
        if state is None or state.demonstration is None:
            why = "unknown" if state is None else "has no step yet"
            raise ProjectionError(f"projection as of seq {self.as_of}: demo_id={demo_id!r}: {why}")
        return state.demonstration

    def action(self, action_id: str) -> Action:
        """The action's demonstrations that have steps, the seed first.

        The seed is the earliest-started local-user demonstration without a parent (else the
        earliest); the others follow in the order they started.

        Raises:
            ProjectionError: no demonstration of the action has a step.
        """
        states = sorted((s for s in self.demonstrations.values()
                         if s.action_id == action_id and s.demonstration is not None),
                        key=lambda s: s.started_seq)
        if not states:
            raise ProjectionError(f"projection as of seq {self.as_of}: action_id={action_id!r}: "
                                  "no demonstration with steps")
        seeds = [s for s in states if s.provider == "local_user" and s.parent_demo_id is None]
        first = seeds[0] if seeds else states[0]
        ordered = [first] + [s for s in states if s is not first]
        return Action(action_id, tuple(s.demonstration for s in ordered if s.demonstration is not None))


def landmark_of(lm: LandmarkPose) -> Landmark:
    """The domain `Landmark` of an event's landmark pose (dims l, w, h = dim_x, dim_y, dim_z)."""
    return Landmark(lm.landmark_id, np.array([lm.dim_x, lm.dim_y, lm.dim_z]), lm.pose)


_DEMO_VIEWS: Final = ("step_recorded", "step_moved", "step_frame_changed", "step_duplicated",
                      "step_deleted", "steps_reordered", "demonstration_completed")
_EDIT_VIEWS: Final = frozenset({"step_moved", "step_frame_changed", "step_duplicated", "step_deleted",
                                "steps_reordered"})
_PLACEHOLDER_POSE: Final = np.array([0, 0, 0, 0, 0, 0, 1.0])


def _row_pose(r: Mapping[str, Any]) -> np.ndarray:
    return np.array([r[f] for f in POSE_FIELDS], dtype=np.float64)


class DemonstrationFold:
    """THE row-level fold of one demonstration's events: its steps (arm -> steps in order) as its
    events apply one at a time, by the domain's rules (`pbd_model.adaptation`'s `Duplicate`,
    `Delete`, `Reorder`; `Step.with_pose`).

    Every reader of demonstrations folds with it: `project` (events as `RecordedEvent`s), the
    `demonstrations` table (`fold_demonstration_rows`, rows of the event views) and the
    recordings' edit timelines (the states after each edit). A row is a mapping with the
    fields of the event (`step_id`, `arm`, `frame`, `frame_landmark_id`, `frame_step_id`, the
    pose columns, `gripper`, `joint_angles`, `new_step_id`, `gesture_id`, `step_ids`), keyed by
    the event's view name (`step_recorded`, ...). A `step_moved` row with `_checked` true carries
    its pose as `geometry.checked_pose_rows` made it (validated in one pass with the others):
    the moved step is built without validating it again (the same step, bit for bit).

    Rules: `previous` is bound to the step then before it on its arm (the arm's last step for a
    new one), as a `FrameRef.step`, so it survives reorder; a `previous` frame with no step before
    it is refused; `StepRecorded` keeps its joint angles; consecutive `StepDuplicated` of one
    gesture are one `Duplicate` (copies appended at the end of the arm), applied at the next
    other event (`flush`).

    Args:
        landmarks: the demonstration's landmarks (validated by `build`); None: placeholders (zero
            dims, identity pose) for the ids its frames name, which the edits never read.
    """

    __slots__ = ("completed", "demo_id", "edits", "gestures", "landmarks", "pending", "steps")

    def __init__(self, demo_id: str, steps: Mapping[Arm, Sequence[Step]] | None = None,
                 landmarks: tuple[Landmark, ...] | None = None) -> None:
        self.demo_id = demo_id
        self.landmarks = landmarks
        self.steps: dict[Arm, list[Step]] = {a: list((steps or {}).get(a, ())) for a in Arm}
        self.pending: tuple[str, list[str], list[str]] | None = None  # gesture, sources, copies
        self.edits = 0
        self.gestures: set[str] = set()
        self.completed = False

    def child(self, demo_id: str, landmarks: tuple[Landmark, ...] | None = None) -> DemonstrationFold:
        """A demonstration started from this one's steps as of now (a fix, an adaptation)."""
        self.flush()
        return DemonstrationFold(demo_id, self.steps, landmarks)

    def has_steps(self) -> bool:
        return any(self.steps.values())

    def build(self) -> Demonstration:
        """The domain demonstration of the steps so far.

        Raises:
            ValidationError: no step yet, or a frame naming a landmark it does not have.
        """
        if not self.has_steps():
            raise ValidationError(f"demonstration {self.demo_id!r} has no step to edit")
        lms = self.landmarks
        if lms is None:
            ids = sorted({s.frame.target for v in self.steps.values() for s in v
                          if s.frame.kind is FrameKind.LANDMARK})
            lms = tuple(Landmark(i, np.zeros(3), _PLACEHOLDER_POSE) for i in ids)
        return Demonstration(self.demo_id, {a: tuple(v) for a, v in self.steps.items() if v}, lms)

    def load(self, demo: Demonstration) -> None:
        self.steps = {a: list(demo.steps.get(a, ())) for a in Arm}

    def flush(self) -> None:
        """Apply the pending duplicates (one `Duplicate` per gesture)."""
        if self.pending is not None:
            gesture, sources, copies = self.pending
            self.pending = None
            self.load(Duplicate(tuple(sources), tuple(copies), gesture).apply(self.build()))

    def find(self, step_id: str) -> tuple[Arm, int]:
        """(arm, index) of a step. Raises KeyError: not a step of the demonstration."""
        for arm, steps in self.steps.items():
            for i, s in enumerate(steps):
                if s.id == step_id:
                    return arm, i
        raise KeyError(f"no step {step_id!r} in demonstration {self.demo_id!r}")

    def frame(self, arm: Arm, r: Mapping[str, Any], before: str | None) -> FrameRef:
        """The frame of a row (`before`: the step whose frame changes; None: a new step)."""
        kind = r["frame"]
        if kind == FrameKind.BASE:
            return FrameRef.base()
        if kind == FrameKind.LANDMARK:
            return FrameRef.landmark(r.get("frame_landmark_id") or "")
        if kind == FrameKind.STEP:
            return FrameRef.step(r.get("frame_step_id") or "")
        if kind != FrameKind.PREVIOUS:
            raise ValidationError(f"frame={kind!r}: expected one of {[k.value for k in FrameKind]}")
        ids = [s.id for s in self.steps[arm]]
        i = ids.index(before) if before in ids else len(ids)
        if i == 0:
            raise KeyError(f"no step precedes it on the {arm.value} arm for frame previous")
        return FrameRef.step(ids[i - 1])

    def apply(self, view: str, r: Mapping[str, Any]) -> None:
        """Fold one event (its view name and fields) into the steps.

        Raises:
            KeyError: a step id the demonstration does not have, a `previous` frame with no step
                before it.
            ValidationError: an edit the domain refuses.
        """
        if view == "step_duplicated":
            if self.pending is not None and self.pending[0] != r["gesture_id"]:
                self.flush()
            if self.pending is None:
                self.pending = (r["gesture_id"], [], [])
            self.pending[1].append(r["step_id"])
            self.pending[2].append(r["new_step_id"])
        else:
            self.flush()
        if view in _EDIT_VIEWS:
            self.edits += 1
            if r.get("gesture_id") is not None:
                self.gestures.add(r["gesture_id"])
        if view == "step_recorded":
            arm = Arm(r["arm"])
            joints = r.get("joint_angles")
            self.steps[arm].append(Step(r["step_id"], arm, _row_pose(r), self.frame(arm, r, None),
                                        r["gripper"], None if joints is None else tuple(joints)))
        elif view == "steps_reordered":
            self.load(Reorder(Arm(r["arm"]), tuple(r["step_ids"]), r["gesture_id"]).apply(self.build()))
        elif view in ("step_moved", "step_frame_changed", "step_deleted"):
            arm, i = self.find(r["step_id"])
            if view == "step_deleted":
                self.load(Delete((r["step_id"],), r["gesture_id"]).apply(self.build()))
            elif view == "step_moved":
                if r.get("_checked"):  # its pose validated with the others (`checked_pose_rows`)
                    self.steps[arm][i] = self.steps[arm][i].with_checked_pose(_row_pose(r))
                else:
                    self.steps[arm][i] = self.steps[arm][i].with_pose(_row_pose(r))
            else:  # the new frame and the pose in it, as the editor computed it
                frame = self.frame(arm, r, r["step_id"])
                self.steps[arm][i] = self.steps[arm][i].with_pose(_row_pose(r), frame)
        elif view == "demonstration_completed":
            self.completed = True


def event_row(event: Any) -> dict[str, Any]:
    """The fields of an event (a dataclass) as the row `DemonstrationFold.apply` reads."""
    return {f.name: getattr(event, f.name) for f in fields(event)}


def _message(err: Exception) -> str:
    """An error's text (a KeyError's own message, not its repr)."""
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


DEMO_META_KEYS: Final = ("action_id", "robot", "provider", "parent_demo_id", "task_id", "study_id")


def fold_demonstration_rows(
    rows: Iterable[tuple[int, str, Mapping[str, Any]]],
) -> tuple[dict[str, dict[str, Any]], dict[str, DemonstrationFold]]:
    """Fold (seq, view name, fields) rows of `demonstration_started` and the demonstration
    events, in seq order, with `DemonstrationFold` (placeholder landmarks): the demonstrations
    table's fold (`assets.projections`).

    Returns:
        (demo id -> its `DemonstrationStarted` fields `DEMO_META_KEYS`, demo id -> its state,
        flushed, for the demonstrations with at least one step).

    Raises:
        ValidationError: every event that does not apply to the state before it, listed (seq,
            view, demonstration, field and value).
    """
    meta: dict[str, dict[str, Any]] = {}
    state: dict[str, DemonstrationFold] = {}
    problems: list[tuple[str, object, str]] = []
    for seq, view, r in rows:
        demo_id = r["demo_id"]
        if view == "demonstration_started":
            parent_id = r.get("parent_demo_id")
            parent = state.get(parent_id) if parent_id else None
            if parent_id and parent is None:
                problems.append((f"seq {seq} {view}.parent_demo_id", parent_id, "unknown demonstration"))
            meta[demo_id] = {k: r.get(k) for k in DEMO_META_KEYS}
            state[demo_id] = parent.child(demo_id) if parent is not None else DemonstrationFold(demo_id)
            continue
        d = state.get(demo_id)
        if d is None:
            problems.append((f"seq {seq} {view}.demo_id", demo_id, "no such demonstration"))
            continue
        try:
            d.apply(view, r)
        except (ValidationError, ValueError, KeyError) as err:
            problems.append((f"seq {seq} {view}(demo_id={demo_id!r})", r.get("step_id"),
                             _message(err)))
    if problems:
        raise ValidationError.from_problems("demonstrations projection", problems)
    final = {}
    for demo_id, d in state.items():
        d.flush()
        if d.has_steps():
            final[demo_id] = d
    return meta, final


@dataclass(slots=True)
class _Demo:
    meta: DemonstrationState
    fold: DemonstrationFold
    last_seq: int


class _Fold:
    def __init__(self) -> None:
        self.demos: dict[str, _Demo] = {}
        self.tasks: dict[str, TaskState] = {}
        self.scenarios: dict[str, ScenarioState] = {}
        self.studies: dict[str, StudyState] = {}
        self.scenes: dict[str, tuple[Landmark, ...]] = {}

    def _study_add(self, study_id: str | None, kind: str, item: str) -> None:
        st = self.studies.get(study_id) if study_id else None
        if st is not None:
            self.studies[st.study_id] = replace(st, **{kind: (*getattr(st, kind), item)})

    def apply(self, rec: RecordedEvent) -> None:
        e = rec.event
        if isinstance(e, StudyDefined):
            self.studies[e.study_id] = StudyState(e.study_id, e.name, e.robot, e.source, e.simulated,
                                                  e.description)
        elif isinstance(e, LandmarksObserved):
            self.scenes[e.scene_id] = tuple(landmark_of(lm) for lm in e.landmarks)
        elif isinstance(e, ScenarioSampled):
            lms = tuple(landmark_of(lm) for lm in e.landmarks)
            self.scenarios[e.scenario_id] = ScenarioState(
                e.scenario_id, e.action_id, e.purpose, Scenario.from_landmarks(e.scenario_id, lms), lms,
                e.seed, e.seed_demo_id, e.difficulty, e.unreachable_step_ids, e.study_id)
            self._study_add(e.study_id, "scenario_ids", e.scenario_id)
        elif isinstance(e, TaskAssigned):
            self.tasks[e.task_id] = TaskState(e.task_id, e.scenario_id, e.worker_id, e.demo_id,
                                              e.study_id, rec.seq)
            self._study_add(e.study_id, "task_ids", e.task_id)
        elif isinstance(e, TaskOpened):
            t = self._task(rec, e.task_id)
            sessions = t.session_ids
            if e.session_id is not None and e.session_id not in sessions:
                sessions = (*sessions, e.session_id)
            self.tasks[t.task_id] = replace(t, opened=t.opened + 1, session_ids=sessions)
        elif isinstance(e, FixSubmitted):
            t = self._task(rec, e.task_id)
            self.tasks[t.task_id] = replace(t, fix_demo_id=e.demo_id, confidence=e.confidence,
                                            confidence_scale=e.confidence_scale, submitted_seq=rec.seq)
        elif isinstance(e, DemonstrationStarted):
            self._start(rec, e)
        elif isinstance(e, (StepRecorded, DemonstrationCompleted, *_EDITS)):
            d = self.demos.get(e.demo_id)
            if d is None:
                raise self._error(rec, "demo_id", e.demo_id, "no such demonstration")
            try:
                d.fold.apply(e.view_name, event_row(e))
            except (KeyError, ValidationError) as err:
                raise self._error(rec, "", "", _message(err)) from None
            d.last_seq = rec.seq

    def _task(self, rec: RecordedEvent, task_id: str) -> TaskState:
        t = self.tasks.get(task_id)
        if t is None:
            raise self._error(rec, "task_id", task_id, "no such task")
        return t

    @staticmethod
    def _error(rec: RecordedEvent, name: str, value: object, rule: str) -> ProjectionError:
        what = f"{name}={value!r}: " if name else ""
        return ProjectionError(f"seq {rec.seq} {rec.event.describe()}: {what}{rule}")

    def _start(self, rec: RecordedEvent, e: DemonstrationStarted) -> None:
        parent = self.demos.get(e.parent_demo_id) if e.parent_demo_id else None
        if e.parent_demo_id and parent is None:
            raise self._error(rec, "parent_demo_id", e.parent_demo_id, "no such demonstration")
        if e.scene_id is not None and e.scene_id not in self.scenes:
            raise self._error(rec, "scene_id", e.scene_id, "no such scene")
        scene = self.scenes[e.scene_id] if e.scene_id is not None else ()
        inherited = (parent.fold.landmarks or ()) if parent is not None else ()
        known = {lm.id for lm in inherited}
        landmarks = inherited + tuple(lm for lm in scene if lm.id not in known)
        meta = DemonstrationState(e.demo_id, e.action_id, e.robot, e.provider, e.parent_demo_id,
                                  e.scene_id, e.task_id, e.study_id, rec.seq, rec.seq, None)
        fold = (parent.fold.child(e.demo_id, landmarks) if parent is not None
                else DemonstrationFold(e.demo_id, landmarks=landmarks))
        self.demos[e.demo_id] = _Demo(meta, fold, rec.seq)
        self._study_add(e.study_id, "demo_ids", e.demo_id)

    def result(self, as_of: int) -> Projection:
        demos = {}
        for demo_id, d in self.demos.items():
            f = d.fold
            f.flush()
            demos[demo_id] = replace(d.meta, last_seq=d.last_seq,
                                     demonstration=f.build() if f.has_steps() else None,
                                     completed=f.completed, edits=f.edits, gestures=len(f.gestures))
        ro = MappingProxyType
        return Projection(as_of, ro(demos), ro(dict(self.tasks)), ro(dict(self.scenarios)),
                          ro(dict(self.studies)), ro(dict(self.scenes)))


def project(events: Iterable[RecordedEvent], *, as_of: int | None = None) -> Projection:
    """Fold events (seq order) with seq <= `as_of` (default: all) into a `Projection`.

    Raises:
        ProjectionError: an event that does not apply to the state before it (unknown id, a
            `previous` frame with no preceding step, a frame naming a landmark the demonstration
            does not have, ...), naming its seq, the event and the problem.
    """
    fold = _Fold()
    last = 0
    for rec in events:
        if as_of is not None and rec.seq > as_of:
            continue
        if rec.seq <= last:
            raise ProjectionError(f"seq {rec.seq} after seq {last}: events must come in seq order")
        fold.apply(rec)
        last = rec.seq
    return fold.result(last if as_of is None else as_of)
