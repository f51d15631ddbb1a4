"""Turn the 2014 study's files into one validated batch of events (docs/crowd2014.md).

`build_import` reads and checks every file first and returns an `ImportPlan`: the complete,
ordered list of envelopes (every event already validated at construction) plus the report
figures. Nothing is written here; the command appends the plan as one atomic batch, so a
strict import either writes everything or nothing.

Strict by default: every problem of every file is collected and raised together in one
`StudyImportError` (each naming the file and, where there is one, line, step and field). With
`skip_bad=True` a bad file is left out with what depends on it, and listed in `plan.skipped`:
- a bad seed bag: that seed and its 155 query scenarios, tasks and fixes (its test scenarios
  stay, without `seed_demo_id`);
- a bad query scenario: its task and fix;  a bad fix bag: that fix (the task stays);
- a bad action log: that worker's `TaskOpened` events (times fall back to the bags' clock);
- a bad `user_confidences.txt`: every `FixSubmitted` (no confidence to submit);
- a bad test scenario: that scenario;  a bad success-test file: its executions.

Event ids are `crowd-pbd-2014:<EventType>:<source id>` with the source ids of
`layout` (so importing twice is a no-op), and events are ordered so that every reference
points backwards.

Times (decision): the action logs' local times under `files.LOCAL_TIME_ZONE`; the bags' UTC
stamps. A seed's events: its bag's stamp. A worker's session, tasks and query scenarios:
the first line of their log. `TaskOpened`: each log line. A fix's `DemonstrationStarted`: the
first selection of its scenario; its derived edits: the last selection (the visit that left the
final state), at most the save time; `DemonstrationCompleted` and `FixSubmitted`: the bag's save
stamp. Events with no clock in the data (test scenarios, the study itself) take the earliest
seed stamp; the physical success tests (run after the study, no time recorded) take the last
fix's save stamp.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from pbd_model import geometry
from pbd_model.errors import PbdError, ValidationError
from pbd_model.events import (
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    Envelope,
    Event,
    ExecutionFinished,
    FixSubmitted,
    LandmarkPose,
    LandmarksObserved,
    ScenarioSampled,
    StepFrameChanged,
    StepMoved,
    StepRecorded,
    StudyDefined,
    TaskAssigned,
    TaskOpened,
    WorkerSessionEnded,
    WorkerSessionStarted,
    pose_fields,
    words,
)
from pbd_model.events.words import ConfidenceScale, FrameKind, Provider, Purpose
from pipelines.importers.crowd2014 import layout as ids
from pipelines.importers.crowd2014.bags import (
    ARMS,
    BagAction,
    BagArmState,
    BagError,
    Gripper,
    RefFrame,
    check_fix_against_seed,
    check_seed_fk,
    read_action_bag,
)
from pipelines.importers.crowd2014.files import (
    ActionLogEntry,
    ScenarioFile,
    StudyFileError,
    SuccessTestRow,
    WorkerConfidences,
    read_action_log,
    read_scenario,
    read_success_tests,
    read_user_confidences,
)
from pipelines.importers.crowd2014.layout import (
    FIXES_PER_WORKER,
    N_TEST_SETS,
    SEEDS,
    STUDY_ID,
    SUCCESS_TASKS,
    WORKER_EXPERIMENTS,
    StudyLayout,
    seed_of_fix,
)
from pipelines.importers.crowd2014.physical_tests import physical_tests
from pipelines.importers.crowd2014.seed_landmarks import ArmFk, RecoveredLandmark, recover_landmarks

__all__ = ["ImportPlan", "Skipped", "StudyImportError", "build_import"]

SOURCE: Final = ("crowd-pbd-2014: public raw data of the 2014 crowd-fixes study, mbforbes/pr2_pbd "
                 "branch da, folder pr2_pbd_interaction/data")
_FRAME_KIND: Final = {RefFrame.ROBOT_BASE: FrameKind.BASE, RefFrame.PREVIOUS_TARGET: FrameKind.PREVIOUS,
                      RefFrame.OBJECT: FrameKind.LANDMARK}
# the bag's gripper state -> the vocabulary's word
_GRIPPER: Final = {Gripper.OPEN: words.Gripper.OPEN, Gripper.CLOSED: words.Gripper.CLOSED}
# A fix's step counts as moved when its pose differs from the seed's by more than this. Smaller
# differences (877 arm states, 1e-9 .. 5e-7 m) are float32 round-off of the web GUI, not edits;
# the next smallest real change is 2.6e-6 m.
MOVE_TOLERANCE_M: Final = 1e-6  # [m]
MOVE_TOLERANCE_RAD: Final = 1e-6  # [rad]
_SEED_ACTOR: Final = "seed-demonstrator"  # the paper: "provided by one of the authors"
_SYSTEM_ACTOR: Final = "crowd-pbd-2014-import"
_ROBOT_ACTOR: Final = "pr2"

Progress = Callable[[str], None]


class StudyImportError(ValidationError):
    """The study's files break the rules; `problems` hold one (file, detail, rule) per problem."""


@dataclass(frozen=True, slots=True)
class Skipped:
    """A file left out under `--skip-bad`, and why (the error message)."""

    path: str
    reason: str


@dataclass(frozen=True, slots=True)
class ImportPlan:
    """Everything the import will append, validated, and the figures of its report.

    Attributes:
        envelopes: the events in append order (references point backwards).
        skipped: files left out (only with `skip_bad`).
        not_imported: (folder, why) for folders that are reported, not imported.
        seeds, workers, fixes, query_scenarios, test_scenarios, executions: counts imported.
        landmarks: (seed, recovered landmark) for every seed landmark (the trap; see docs).
        notes: observations about the data worth a line in the report.
        move_shifts_m, move_turns_rad: per derived `StepMoved`, how far the step moved [m] and
            turned [rad] in its frame.
    """

    envelopes: tuple[Envelope, ...]
    skipped: tuple[Skipped, ...]
    not_imported: tuple[tuple[str, str], ...]
    seeds: int
    workers: int
    fixes: int
    query_scenarios: int
    test_scenarios: int
    executions: int
    landmarks: tuple[tuple[int, RecoveredLandmark], ...]
    notes: tuple[str, ...]
    move_shifts_m: tuple[float, ...] = ()
    move_turns_rad: tuple[float, ...] = ()

    def counts_by_type(self) -> dict[str, int]:
        """Events per event type, in first-appearance order."""
        return dict(Counter(e.event_type for e in self.envelopes))


def _utc(ns: int) -> dt.datetime:
    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC)


def _landmark_poses(names: tuple[str, ...], poses: np.ndarray, dims: np.ndarray
                    ) -> tuple[LandmarkPose, ...]:
    return tuple(
        LandmarkPose(name, float(d[0]), float(d[1]), float(d[2]), *(float(v) for v in p))
        for name, p, d in zip(names, poses, dims, strict=True)
    )


def _without_prefix(err: ValidationError, path: Any) -> str:
    """The error's message without its leading absolute `path: ` (the report names the file)."""
    message, prefix = str(err), f"{path}: "
    return message[len(prefix):] if message.startswith(prefix) else message


@dataclass(slots=True)
class _Builder:
    """Accumulates envelopes and problems while the files are read (one per import)."""

    study: StudyLayout
    skip_bad: bool
    progress: Progress
    envelopes: list[Envelope] = field(default_factory=list)
    problems: list[tuple[str, object, str]] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    move_shifts_m: list[float] = field(default_factory=list)
    move_turns_rad: list[float] = field(default_factory=list)
    bags: dict[Path, BagAction] = field(default_factory=dict)  # decoded ahead (`_prefetch_bags`)

    def emit(self, event: Event, source_id: str, when: dt.datetime, actor_kind: ActorKind,
             actor_id: str) -> None:
        event_id = f"{STUDY_ID}:{event.event_type}:{source_id}"
        self.envelopes.append(Envelope(event, event_id, when, actor_kind, actor_id))

    def fail(self, path_or_name: str, err: ValidationError | str) -> None:
        message = str(err)
        if self.skip_bad:
            self.skipped.append(Skipped(path_or_name, message))
        else:
            self.problems.append((path_or_name, message, "rejected"))

    def bag(self, path: Path) -> BagAction:
        """`read_action_bag(path)`, decoded ahead by `_prefetch_bags` when it could be (a bag it
        could not decode is read here again, for its error)."""
        got = self.bags.pop(path, None)
        return got if got is not None else read_action_bag(path)

    def attempt(self, path: Any, read: Callable[[], Any]) -> Any:
        """`read()`, or None after recording its `ValidationError` against `path`."""
        try:
            return read()
        except ValidationError as err:
            self.fail(self.study.relative(Path(path)), _without_prefix(err, path))
            return None


# --- seeds -----------------------------------------------------------------------------------


def _seed_events(b: _Builder, seed: int, action: BagAction, fk: ArmFk
                 ) -> tuple[RecoveredLandmark, ...]:
    fk_problems = check_seed_fk(action, fk)
    if fk_problems:
        raise BagError(action.path, "; ".join(f"{f}={v!r}: {r}" for f, v, r in fk_problems),
                       fk_problems)
    recovered = recover_landmarks(action, fk)
    when = _utc(action.saved_at_ns)
    names = tuple(lm.name for lm in recovered)
    local = (ActorKind.LOCAL_USER, _SEED_ACTOR)
    stored = action.landmarks
    events: list[tuple[Event, str]] = [
        (LandmarksObserved(
            scene_id=ids.stored_scene_id(seed),
            landmarks=_landmark_poses(tuple(lm.name for lm in stored),
                                      np.array([lm.pose for lm in stored]),
                                      np.array([lm.dims for lm in stored])),
            study_id=STUDY_ID), ids.stored_scene_id(seed)),
        (LandmarksObserved(
            scene_id=ids.scene_id(seed),
            landmarks=_landmark_poses(names, np.array([lm.pose for lm in recovered]),
                                      np.array([lm.dims for lm in recovered])),
            study_id=STUDY_ID), ids.scene_id(seed)),
        (DemonstrationStarted(
            demo_id=ids.seed_id(seed), action_id=ids.action_id(seed), robot="pr2",
            provider=Provider.LOCAL_USER, scene_id=ids.scene_id(seed), study_id=STUDY_ID),
         ids.seed_id(seed)),
    ]
    for step in action.steps:
        for arm in ARMS:
            state = step.arm(arm)
            sid = ids.step_id(arm, step.index)
            events.append((StepRecorded(
                demo_id=ids.seed_id(seed), step_id=sid, arm=arm,
                frame=_FRAME_KIND[state.ref_frame],
                frame_landmark_id=state.ref_object.name if state.ref_object else None,
                **pose_fields(state.ee_pose), gripper=_GRIPPER[state.gripper],
                joint_angles=tuple(float(v) for v in state.joint_pose)),
                f"{ids.seed_id(seed)}/{sid}"))
    events.append((DemonstrationCompleted(demo_id=ids.seed_id(seed)), ids.seed_id(seed)))
    for event, source in events:
        actor = (ActorKind.SYSTEM, _SYSTEM_ACTOR) if isinstance(event, LandmarksObserved) else local
        b.emit(event, source, when, *actor)
    return recovered


# --- fixes -----------------------------------------------------------------------------------


def _moved(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(N,) True where a pose (N, 7) changed by more than `MOVE_TOLERANCE_M` / `_RAD`."""
    shift = np.linalg.norm(after[:, :3] - before[:, :3], axis=1)
    turn = geometry.angle_between(after[:, 3:], before[:, 3:])
    return (shift > MOVE_TOLERANCE_M) | (turn > MOVE_TOLERANCE_RAD)


def _frame_of(state: BagArmState) -> tuple[FrameKind, str | None]:
    return _FRAME_KIND[state.ref_frame], state.ref_object.name if state.ref_object else None


def _fix_edits(seed_action: BagAction, fix: BagAction, scenario: ScenarioFile, demo: str,
               shifts: list[float] | None = None, turns: list[float] | None = None
               ) -> list[tuple[Event, str]]:
    """The edits that turn the seed into the fix (derived from the fix's final state).

    Per step and arm, in step order (right before left): a `StepFrameChanged` when the frame or
    its landmark changed (the pose that keeps the seed step's absolute pose in the fix's query
    scenario), then a `StepMoved` when the fix's pose differs from that by more than the move
    tolerance. The comparison is one batch over all steps of both arms.

    `shifts` / `turns`, when given, receive how far each moved step moved [m] and turned [rad]
    (in its frame, from the seed's pose or the frame-changed one).

    Raises:
        BagError: an edit the vocabulary cannot express (a changed step count or gripper, a
            frame change from or to `previous`) or a frame landmark the scenario lacks.
    """
    problems: list[tuple[str, object, str]] = check_fix_against_seed(fix, seed_action)
    if len(fix.steps) != len(seed_action.steps):
        raise BagError(fix.path, f"{len(fix.steps)} steps, the seed has "
                                 f"{len(seed_action.steps)}: added or removed steps are not "
                                 "derivable from the final state")
    lm_pose = dict(zip(scenario.landmark_names, scenario.poses, strict=True))
    source = f"{demo}.bag"  # derived_from: the fix's final bag, e.g. experiment7/Action4.bag
    pairs = [(seed_step.arm(arm), fix_step.arm(arm), arm, fix_step.index)
             for seed_step, fix_step in zip(seed_action.steps, fix.steps, strict=True)
             for arm in ARMS]
    current = np.array([old.ee_pose for old, _, _, _ in pairs])
    final = np.array([new.ee_pose for _, new, _, _ in pairs])
    frame_events: dict[int, StepFrameChanged] = {}
    for row, (old, new, arm, index) in enumerate(pairs):
        where = f"step {index} {arm} arm"
        if old.gripper != new.gripper:
            problems.append((f"{where} gripper", int(new.gripper),
                             f"changed from {int(old.gripper)}: no event expresses it"))
        old_frame, new_frame = _frame_of(old), _frame_of(new)
        if old_frame == new_frame:
            continue
        if "previous" in (old_frame[0], new_frame[0]):
            problems.append((f"{where} refFrame", new_frame[0],
                             f"changed from {old_frame[0]}: not supported"))
            continue
        missing = [n for n in (old_frame[1], new_frame[1]) if n is not None and n not in lm_pose]
        if missing:
            problems.append((f"{where} refFrameObject", missing[0],
                             f"not a landmark of {scenario.path.name}"))
            continue
        absolute = current[row] if old_frame[1] is None else geometry.compose(
            lm_pose[old_frame[1]], current[row])
        current[row] = absolute if new_frame[1] is None else geometry.relative(
            lm_pose[new_frame[1]], absolute)
        frame_events[row] = StepFrameChanged(
            demo_id=demo, step_id=ids.step_id(arm, index), frame=new_frame[0],
            frame_landmark_id=new_frame[1], **pose_fields(current[row]),
            gesture_id=f"{demo}/derived/{ids.step_id(arm, index)}/frame", derived_from=source)
    if problems:
        raise BagError(fix.path, "; ".join(f"{f}={v!r}: {r}" for f, v, r in problems), problems)
    moved = _moved(current, final)
    if shifts is not None and turns is not None:
        shifts.extend(np.linalg.norm(final[moved, :3] - current[moved, :3], axis=1).tolist())
        turns.extend(geometry.angle_between(final[moved, 3:], current[moved, 3:]).tolist())
    events: list[tuple[Event, str]] = []
    for row, (_, _, arm, index) in enumerate(pairs):
        sid = ids.step_id(arm, index)
        if row in frame_events:
            events.append((frame_events[row], f"{demo}/{sid}"))
        if moved[row]:
            events.append((StepMoved(
                demo_id=demo, step_id=sid, **pose_fields(final[row]),
                gesture_id=f"{demo}/derived/{sid}", derived_from=source), f"{demo}/{sid}"))
    return events


def _scenario_event(scenario: ScenarioFile, scenario_id: str, seed: int, purpose: Purpose,
                    relative_path: str, seed_known: bool) -> ScenarioSampled:
    settings = {"source_file": relative_path, "random_seed_known": False}
    return ScenarioSampled(
        scenario_id=scenario_id, action_id=ids.action_id(seed), purpose=purpose,
        landmarks=_landmark_poses(scenario.landmark_names, scenario.poses, scenario.dims),
        sampler="imported", sampler_settings_json=json.dumps(settings, sort_keys=True),
        seed=None,  # no random seed: the scenarios were drawn by the 2014 code
        seed_demo_id=ids.seed_id(seed) if seed_known else None, difficulty=None,
        study_id=STUDY_ID)


def _check_scenario_shape(scenario: ScenarioFile, seed_action: BagAction | None) -> None:
    if seed_action is None:
        return
    expected = len(seed_action.landmarks)
    if len(scenario.poses) != expected:
        raise ValidationError.from_problems(
            str(scenario.path), [("landmark lines", len(scenario.poses),
                                  f"expected {expected} (the seed's landmarks thing0..)")])


@dataclass(frozen=True, slots=True)
class _Fix:
    k: int
    scenario: ScenarioFile
    bag: BagAction | None


def _worker(b: _Builder, e: int, seeds: dict[int, BagAction],
            confidences: dict[int, WorkerConfidences] | None) -> tuple[int, int]:
    """Emit one worker's events; returns (fixes imported, query scenarios imported)."""
    study = b.study
    if not study.worker_dir(e).is_dir():
        b.fail(ids.worker_id(e), "worker folder missing")
        return 0, 0
    log: tuple[ActionLogEntry, ...] | None = b.attempt(
        study.action_log(e), lambda: read_action_log(study.action_log(e)))
    conf_row = None
    if confidences is not None:
        conf_row = confidences.get(e)
        if conf_row is None:
            b.fail(study.relative(study.user_confidences), f"no row for experiment {e}")
    fixes: list[_Fix] = []
    for k in range(1, FIXES_PER_WORKER + 1):
        seed = seed_of_fix(k)
        if seed not in seeds:
            continue
        spath, bpath = study.query_scenario(e, k), study.fix_bag(e, k)
        scenario = b.attempt(spath, lambda p=spath, s=seed: _read_checked(p, seeds[s]))
        if scenario is None:
            continue
        bag = b.attempt(bpath, lambda p=bpath: b.bag(p))
        fixes.append(_Fix(k, scenario, bag))
    saved = [f.bag.saved_at_ns for f in fixes if f.bag is not None]
    fallback = _utc(min(saved)) if saved else None
    start = log[0].utc if log else fallback
    if start is None:
        b.fail(ids.worker_id(e), "no readable action log or fix bag: no clock for the session")
        return 0, 0
    end_candidates = [_utc(max(saved))] if saved else []
    if log:
        end_candidates.append(log[-1].utc)
    end = max(end_candidates) if end_candidates else start
    worker = (ActorKind.CROWD_WORKER, ids.worker_id(e))
    system = (ActorKind.SYSTEM, _SYSTEM_ACTOR)
    session = ids.session_id(e)
    b.emit(WorkerSessionStarted(session_id=session, worker_id=ids.worker_id(e),
                                study_id=STUDY_ID), session, start, *worker)
    for fix in fixes:
        sid = ids.query_scenario_id(e, fix.k)
        scenario_event = _scenario_event(fix.scenario, sid, seed_of_fix(fix.k), Purpose.QUERY,
                                         study.relative(fix.scenario.path), True)
        b.emit(scenario_event, sid, start, *system)
        # the scene the worker saw and the fix keeps (its bag stores these poses and dims)
        b.emit(LandmarksObserved(scene_id=sid, landmarks=scenario_event.landmarks,
                                 study_id=STUDY_ID), sid, start, *system)
        tid = ids.task_id(e, fix.k)
        b.emit(TaskAssigned(task_id=tid, scenario_id=sid, worker_id=ids.worker_id(e),
                            demo_id=ids.seed_id(seed_of_fix(fix.k)), study_id=STUDY_ID),
               tid, start, *system)
    tasks = {fix.k for fix in fixes}
    visits: dict[int, list[dt.datetime]] = {}
    for entry in log or ():
        if entry.scenario not in tasks:
            continue
        visits.setdefault(entry.scenario, []).append(entry.utc)
        b.emit(TaskOpened(task_id=ids.task_id(e, entry.scenario), session_id=session),
               f"{ids.worker_id(e)}/actionLog.txt:{entry.line}", entry.utc, *worker)
    imported = 0
    for fix in fixes:
        if fix.bag is None:
            continue
        demo = ids.fix_id(e, fix.k)
        seed = seed_of_fix(fix.k)
        try:
            shifts: list[float] = []
            turns: list[float] = []
            edits = _fix_edits(seeds[seed], fix.bag, fix.scenario, demo, shifts, turns)
            saved_at = _utc(fix.bag.saved_at_ns)
            opened = visits.get(fix.k, [saved_at])
            edit_time = min(opened[-1], saved_at)
            events = [(DemonstrationStarted(
                demo_id=demo, action_id=ids.action_id(seed), robot="pr2",
                provider=Provider.CROWD_WORKER, parent_demo_id=ids.seed_id(seed),
                scene_id=ids.query_scenario_id(e, fix.k), task_id=ids.task_id(e, fix.k),
                study_id=STUDY_ID), demo, min(opened[0], saved_at))]
            events += [(ev, src, edit_time) for ev, src in edits]
            events.append((DemonstrationCompleted(demo_id=demo), demo, saved_at))
            if conf_row is not None:
                events.append((FixSubmitted(
                    task_id=ids.task_id(e, fix.k), demo_id=demo,
                    confidence=float(conf_row.confidences[fix.k - 1]),
                    confidence_scale=ConfidenceScale.PERCENT), demo, saved_at))
        except ValidationError as err:
            b.fail(study.relative(fix.bag.path), _without_prefix(err, fix.bag.path))
            continue
        for event, source, when in events:
            b.emit(event, source, when, *worker)
        b.move_shifts_m += shifts
        b.move_turns_rad += turns
        imported += 1
        if not edits:
            b.notes.append(f"{demo}: identical to the seed (no edit)")
        stored = {lm.name: lm.pose for lm in fix.bag.landmarks}
        lines = dict(zip(fix.scenario.landmark_names, fix.scenario.poses, strict=True))
        if any(not np.allclose(p, lines[n], atol=1e-9) for n, p in stored.items() if n in lines):
            b.notes.append(f"{demo}: the bag's stored landmark poses are not those of its "
                           "query scenario")
    b.emit(WorkerSessionEnded(session_id=session, reason="completed"), session, end, *worker)
    return imported, len(fixes)


def _read_checked(path: Any, seed_action: BagAction | None) -> ScenarioFile:
    scenario = read_scenario(path)
    _check_scenario_shape(scenario, seed_action)
    return scenario


# --- success tests ---------------------------------------------------------------------------


def _execution_events(b: _Builder, task: int, rows: tuple[SuccessTestRow, ...],
                      when: dt.datetime, scenario_of: dict[int, str] | None = None) -> int:
    """One `ExecutionFinished` (source physical) per non-empty cell of task{task}.txt.

    The files record action, score, test number and rank; the test's layout is the test scenario
    `scenario_of[test_number]` names (`physical_tests`: from the task's `notes.txt`; null when
    that file was skipped). The demonstration run is not recorded: `demo_id` stays null (the
    `success_tests` table reconstructs it from the ranking, see docs/crowd2014.md). An empty
    cell is a test not run: no event.
    """
    n = 0
    for row in rows:
        for rank, outcome in enumerate(row.outcomes, start=1):
            if outcome is None:
                continue  # an empty cell: this test was not run
            eid = ids.execution_id(task, row.score, row.test_number, rank)
            b.emit(ExecutionFinished(
                execution_id=eid, demo_id=None,
                scenario_id=(scenario_of or {}).get(row.test_number),
                action_id=ids.action_id(task), test_number=row.test_number,
                outcome="success" if outcome else "failure", score=row.score, rank=rank,
                source="physical", study_id=STUDY_ID),
                eid, when, ActorKind.ROBOT, _ROBOT_ACTOR)
            n += 1
    return n


def _physical_layouts(b: _Builder, task: int) -> dict[int, str]:
    """{test number: test scenario id} of the task's physical tests (`physical_tests`); a bad
    notes.txt or layout is a problem of that file (strict) or leaves the ids null (skip_bad)."""
    try:
        tests = physical_tests(b.study, task)
    except StudyFileError as err:  # reported against the file at fault: notes.txt or a layout
        b.fail(b.study.relative(err.path), _without_prefix(err, err.path))
        return {}
    return {t.test_number: t.scenario_id for t in tests}


# --- the whole study -------------------------------------------------------------------------


PREFETCH_MIN_BAGS: Final = 64  # fix bags from which a second process decodes half of them


def _read_bags(paths: list[Path]) -> list[BagAction | None]:
    """`read_action_bag` of each path; None for one that fails (re-read by the caller for its
    error: the bags' errors are not all picklable)."""
    out: list[BagAction | None] = []
    for p in paths:
        try:
            out.append(read_action_bag(p))
        except (PbdError, OSError, ValueError):
            out.append(None)
    return out


def _prefetch_bags(paths: list[Path]) -> dict[Path, BagAction]:
    """The fix bags decoded ahead, half of them in a spawned process while this one decodes the
    other half (decoding is most of the import's CPU and holds the GIL); {} for fewer than
    `PREFETCH_MIN_BAGS`. Each bag decodes the same in either process; the events are still made
    in the study's order by `_worker`."""
    if len(paths) < PREFETCH_MIN_BAGS or (os.cpu_count() or 1) < 2:
        return {}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    half = len(paths) // 2
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as ex:
        there = ex.submit(_read_bags, paths[half:])
        here = _read_bags(paths[:half])
        got = here + there.result()
    return {p: a for p, a in zip(paths, got, strict=True) if a is not None}


def build_import(root: Any, fk: ArmFk, *, skip_bad: bool = False,
                 progress: Progress | None = None) -> ImportPlan:
    """Read, check and convert the whole study into an `ImportPlan` (nothing is written).

    Args:
        root: the study's data folder (`pr2_pbd_interaction/data` of mbforbes/pr2_pbd, `da`).
        fk: PR2 FK per arm (recovers the seeds' demonstration-time landmarks).
        skip_bad: leave bad files out (listed in `plan.skipped`) instead of failing.
        progress: called with one line per phase.

    Raises:
        StudyImportError: strict mode, any problem in any file (all listed at once), or the
            folder is not the study.
    """
    study = StudyLayout(Path(root))
    say = progress or (lambda _line: None)
    if not study.root.is_dir():
        why = "not a folder (expected the study's pr2_pbd_interaction/data)"
        raise StudyImportError(f"{study.root}: {why}", [(str(study.root), why, "rejected")])
    b = _Builder(study, skip_bad, say)

    say("seeds: decoding seed/1/Action1..3.bag and recovering their landmarks")
    seeds: dict[int, BagAction] = {}
    for seed in SEEDS:
        action = b.attempt(study.seed_bag(seed), lambda s=seed: read_action_bag(study.seed_bag(s)))
        if action is not None:
            seeds[seed] = action
    if seeds:
        first_clock = _utc(min(a.saved_at_ns for a in seeds.values()))
    else:
        first_clock = dt.datetime(2014, 2, 27, tzinfo=dt.UTC)
    b.emit(StudyDefined(
        study_id=STUDY_ID, name="Robot PbD with crowdsourced action fixes (2014 study)",
        robot="pr2", source=SOURCE, simulated=False,
        description=("31 local crowd workers (experiment4..34) fixed three PR2 seed actions, "
                     "5 query scenarios per action each; 100 test scenario sets; physical "
                     "success tests of s_o, s_d, s_c.")),
        STUDY_ID, first_clock, ActorKind.SYSTEM, _SYSTEM_ACTOR)
    landmarks: list[tuple[int, RecoveredLandmark]] = []
    for seed, action in list(seeds.items()):
        try:
            recovered = _seed_events(b, seed, action, fk)
        except ValidationError as err:
            b.fail(study.relative(action.path), _without_prefix(err, action.path))
            del seeds[seed]
            continue
        landmarks += [(seed, lm) for lm in recovered]

    for seed in SEEDS:
        if seed not in seeds and skip_bad:
            first, last = (seed - 1) * 5 + 1, seed * 5
            b.skipped.append(Skipped(
                f"experiment{WORKER_EXPERIMENTS[0]}..{WORKER_EXPERIMENTS[-1]}/"
                f"Action{first}..{last}.bag and objects/Action{first}..{last}.txt",
                f"the fixes of seed {seed} and their query scenarios and tasks: their seed "
                f"{ids.seed_id(seed)}.bag was skipped"))

    confidences = b.attempt(study.user_confidences,
                            lambda: read_user_confidences(study.user_confidences))

    b.bags = _prefetch_bags([study.fix_bag(e, k) for e in WORKER_EXPERIMENTS
                             for k in range(1, FIXES_PER_WORKER + 1)
                             if seed_of_fix(k) in seeds and study.fix_bag(e, k).is_file()])
    workers = fixes = queries = 0
    for i, e in enumerate(WORKER_EXPERIMENTS, start=1):
        n_fix, n_query = _worker(b, e, seeds, confidences)
        workers += n_fix > 0
        fixes += n_fix
        queries += n_query
        if i % 8 == 0 or i == len(WORKER_EXPERIMENTS):
            say(f"workers: {i}/{len(WORKER_EXPERIMENTS)} read ({fixes} fixes so far)")

    tests = 0
    for t in range(1, N_TEST_SETS + 1):
        for k in range(1, FIXES_PER_WORKER + 1):
            seed = seed_of_fix(k)
            path = study.test_scenario(t, k)
            scenario = b.attempt(path, lambda p=path, s=seed: _read_checked(p, seeds.get(s)))
            if scenario is None:
                continue
            sid = ids.test_scenario_id(t, k)
            b.emit(_scenario_event(scenario, sid, seed, Purpose.TEST, study.relative(path),
                                   seed in seeds), sid, first_clock, ActorKind.SYSTEM,
                   _SYSTEM_ACTOR)
            tests += 1
        if t % 25 == 0:
            say(f"test scenarios: {t}/{N_TEST_SETS} sets read")

    saves = [ev.occurred_at for ev in b.envelopes if isinstance(ev.event, FixSubmitted)]
    test_clock = max(saves) if saves else first_clock
    executions = 0
    for task in SUCCESS_TASKS:
        path = study.success_tests(task)
        rows = b.attempt(path, lambda p=path: read_success_tests(p))
        layouts = _physical_layouts(b, task)
        if rows is not None:
            executions += _execution_events(b, task, rows, test_clock, layouts)
    say(f"success tests: {executions} executions read")

    if b.problems:
        raise StudyImportError(
            f"{study.root}: {len(b.problems)} problem(s), nothing imported: "
            + " | ".join(f"{path}: {msg}" for path, msg, _ in b.problems), b.problems)
    return ImportPlan(
        envelopes=tuple(b.envelopes), skipped=tuple(b.skipped),
        not_imported=tuple(study.other_folders()), seeds=len(seeds), workers=workers,
        fixes=fixes, query_scenarios=queries, test_scenarios=tests, executions=executions,
        landmarks=tuple(landmarks), notes=tuple(b.notes),
        move_shifts_m=tuple(b.move_shifts_m), move_turns_rad=tuple(b.move_turns_rad))


def describe_error(err: PbdError) -> str:
    """One line per problem of a `StudyImportError` (for the command's output)."""
    if isinstance(err, StudyImportError):
        return "\n".join(f"  {path}: {msg}" for path, msg, _ in err.problems)
    return f"  {err}"
