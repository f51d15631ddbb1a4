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

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from pbd_model.action import Action, Arm, Demonstration, FrameRef, Scenario, Step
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
    "DemonstrationState",
    "Projection",
    "ProjectionError",
    "ScenarioState",
    "StudyState",
    "TaskState",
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
    robot: str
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
    seed: int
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
        return Action(action_id, tuple(s.demonstration for s in ordered))  # type: ignore[misc]


def landmark_of(lm: LandmarkPose) -> Landmark:
    """The domain `Landmark` of an event's landmark pose (dims l, w, h = dim_x, dim_y, dim_z)."""
    return Landmark(lm.landmark_id, np.array([lm.dim_x, lm.dim_y, lm.dim_z]), lm.pose)


def _pose(e: object) -> np.ndarray:
    return np.array([getattr(e, f) for f in POSE_FIELDS], dtype=np.float64)


@dataclass(slots=True)
class _Demo:
    meta: DemonstrationState
    landmarks: tuple[Landmark, ...]
    steps: dict[Arm, list[Step]] = field(default_factory=lambda: {a: [] for a in Arm})
    gestures: set[str] = field(default_factory=set)
    edits: int = 0
    completed: bool = False
    last_seq: int = 0
    pending_dup: tuple[str, list[str], list[str]] | None = None  # gesture, sources, copies

    def build(self) -> Demonstration | None:
        if not any(self.steps.values()):
            return None
        return Demonstration(self.meta.demo_id, {a: tuple(s) for a, s in self.steps.items() if s},
                             self.landmarks)

    def load(self, demo: Demonstration) -> None:
        self.steps = {a: list(demo.steps.get(a, ())) for a in Arm}

    def find(self, step_id: str) -> tuple[Arm, int]:
        for arm, steps in self.steps.items():
            for i, s in enumerate(steps):
                if s.id == step_id:
                    return arm, i
        raise KeyError(f"no step {step_id!r} in demonstration {self.meta.demo_id!r}")

    def flush(self) -> None:
        if self.pending_dup is None:
            return
        gesture, sources, copies = self.pending_dup
        self.pending_dup = None
        demo = self.build()
        assert demo is not None
        self.load(Duplicate(tuple(sources), tuple(copies), gesture).apply(demo))


def _frame(d: _Demo, arm: Arm, frame: str, landmark_id: str | None, step_id: str | None,
           before: str | None) -> FrameRef:
    if frame == "base":
        return FrameRef.base()
    if frame == "landmark":
        return FrameRef.landmark(landmark_id or "")
    if frame == "step":
        return FrameRef.step(step_id or "")
    # previous: the step before `before` on the arm (or the arm's last step for a new one)
    ids = [s.id for s in d.steps[arm]]
    i = ids.index(before) if before in ids else len(ids)
    if i == 0:
        raise KeyError(f"no step precedes it on the {arm.value} arm for frame previous")
    return FrameRef.step(ids[i - 1])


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
                self._demo_event(d, e)
            except (KeyError, ValidationError) as err:
                raise self._error(rec, "", "", str(err).strip("'\"")) from None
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
        inherited = parent.landmarks if parent is not None else ()
        known = {lm.id for lm in inherited}
        landmarks = inherited + tuple(lm for lm in scene if lm.id not in known)
        meta = DemonstrationState(e.demo_id, e.action_id, e.robot, e.provider, e.parent_demo_id,
                                  e.scene_id, e.task_id, e.study_id, rec.seq, rec.seq, None)
        d = _Demo(meta, landmarks, last_seq=rec.seq)
        if parent is not None:
            parent.flush()
            d.steps = {a: list(s) for a, s in parent.steps.items()}
        self.demos[e.demo_id] = d
        self._study_add(e.study_id, "demo_ids", e.demo_id)

    def _demo_event(self, d: _Demo, e: object) -> None:
        if isinstance(e, StepDuplicated):
            if d.pending_dup is not None and d.pending_dup[0] != e.gesture_id:
                d.flush()
            if d.pending_dup is None:
                d.pending_dup = (e.gesture_id, [], [])
            d.pending_dup[1].append(e.step_id)
            d.pending_dup[2].append(e.new_step_id)
        else:
            d.flush()
        if isinstance(e, _EDITS):
            d.edits += 1
            d.gestures.add(e.gesture_id)
        if isinstance(e, StepRecorded):
            arm = Arm(e.arm)
            frame = _frame(d, arm, e.frame, e.frame_landmark_id, e.frame_step_id, None)
            d.steps[arm].append(Step(e.step_id, arm, _pose(e), frame, e.gripper, e.joint_angles))
        elif isinstance(e, StepMoved):
            arm, i = d.find(e.step_id)
            d.steps[arm][i] = d.steps[arm][i].with_pose(_pose(e))
        elif isinstance(e, StepFrameChanged):
            arm, i = d.find(e.step_id)
            frame = _frame(d, arm, e.frame, e.frame_landmark_id, e.frame_step_id, e.step_id)
            d.steps[arm][i] = d.steps[arm][i].with_pose(_pose(e), frame)
        elif isinstance(e, StepsReordered):
            d.load(Reorder(Arm(e.arm), e.step_ids, e.gesture_id).apply(self._built(d)))
        elif isinstance(e, StepDeleted):
            d.load(Delete((e.step_id,), e.gesture_id).apply(self._built(d)))
        elif isinstance(e, DemonstrationCompleted):
            d.completed = True

    @staticmethod
    def _built(d: _Demo) -> Demonstration:
        demo = d.build()
        if demo is None:
            raise ValidationError(f"demonstration {d.meta.demo_id!r} has no step to edit")
        return demo

    def result(self, as_of: int) -> Projection:
        demos = {}
        for demo_id, d in self.demos.items():
            d.flush()
            demos[demo_id] = replace(d.meta, last_seq=d.last_seq, demonstration=d.build(),
                                     completed=d.completed, edits=d.edits, gestures=len(d.gestures))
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
