"""The simulated PbD+A study as events: scripted programs, modelled times, simulated executions.

`pbda_events(...)` turns the scripted programs of `pbd_model.pbda_study` into the event log's
vocabulary; `write_pbda_study(store, ...)` appends them in one batch. Sessions follow the paper
(V-C): the expert programs every one of the 16 Table I rows in 3 trials, 5 novices program
scenarios 1 and 2 once; each session programs the source and then the target action. A session
is one demonstration stream `"<study>/<program demo id>/<user>/t<trial>"` with:
`DemonstrationStarted` (provider `local_user`, or `adaptation` for a PbD+A target; the target's
`parent_demo_id` is the same session's source where the paper builds on it), one `StepRecorded`
per DEMO gesture, the edit events of each MOD gesture sharing its `gesture_id`
(`StepDuplicated`, `StepFrameChanged`, `StepMoved`, `StepsReordered`, `StepDeleted`), and
`DemonstrationCompleted`. Event times come from the *modelled* operator time model
(`OperatorModel`, fitted to Table I); the study is `StudyDefined(simulated=True)`. Each
demonstration is then executed in its start scene by the simulated Fetch (`robots.executor`):
one `ExecutionFinished(source="simulated")` per session, on the scenario of its action's start
scene (`ScenarioSampled`, purpose `test`, sampler `pbda-paper`, the goal in its settings JSON).
A scenario places the action's landmarks (the ids its demonstrations reference, each at the
object it registers to: scenario 2's PbD+A target calls the bath toy `box1`, as its steps do);
`LandmarksObserved` keeps what was perceived, under the objects' own ids.

Event ids are derived from the stream and position, so writing the same study twice appends
nothing the second time.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Final, Literal

import numpy as np

from pbd_model.action import Demonstration
from pbd_model.edit_events import edit_events, frame_columns, pose_columns
from pbd_model.errors import ValidationError
from pbd_model.events import (
    DemonstrationCompleted,
    DemonstrationStarted,
    Envelope,
    ExecutionFinished,
    LandmarkPose,
    LandmarksObserved,
    ScenarioSampled,
    StepRecorded,
    StudyDefined,
)
from pbd_model.events.words import ActorKind, Provider, Purpose
from pbd_model.landmarks import Landmark
from pbd_model.pbda_study import (
    TABLE_I,
    DemoGesture,
    OperatorModel,
    Program,
    UserGroup,
    fit_operator_model,
    program_study,
)
from pbd_model.protocols import EventStore
from robots import pbda
from robots.executor import ExecutionResult, execute, register
from robots.scenes import Scene

__all__ = [
    "EXPERT_TRIALS",
    "NOVICES",
    "PbdaSession",
    "PbdaStudyReport",
    "pbda_events",
    "simulate_pbda_study",
    "write_pbda_study",
]

EXPERT_TRIALS: Final = 3
NOVICES: Final = 5
NOVICE_SCENARIOS: Final = (1, 2)
DEFAULT_T0: Final = datetime(2017, 3, 1, 9, 0, 0, tzinfo=UTC)  # a fixed, stated clock origin
_BREAK_S: Final = 60.0  # [s] modelled pause between two sessions
_GROUPS: Final[tuple[UserGroup, ...]] = ("expert", "novice")


@dataclass(frozen=True, slots=True)
class PbdaSession:
    """One programmed action of one user in one trial, and its simulated execution."""

    program: Program
    user: str
    trial: int
    demo_id: str
    seconds: float
    execution: ExecutionResult


def _landmark_poses(landmarks: Sequence[Landmark]) -> tuple[LandmarkPose, ...]:
    return tuple(LandmarkPose(lm.id, *map(float, lm.dims), *map(float, lm.pose_array())) for lm in landmarks)


def _action_landmarks(scene: Scene, programs: Sequence[Program]) -> tuple[LandmarkPose, ...]:
    """The scene in the action's landmark ids: each landmark its programs reference, placed at
    (and sized as) the perceived object it registers to (`robots.executor.register`); the
    scene's own objects under their ids as well. Scenario 2's PbD+A target references `box1`,
    which registers to the bath toy."""
    observed = scene.landmarks()
    by_id = {lm.id: lm for lm in observed}
    placed = dict(by_id)
    for prog in programs:
        for ref, obs in register(prog.demonstration, observed).items():
            placed.setdefault(ref, Landmark(ref, by_id[obs].dims, by_id[obs].pose_array()))
    return _landmark_poses(tuple(placed.values()))


def _sessions(
    programs: Sequence[Program], expert_trials: int, novices: int
) -> list[tuple[str, int, Program]]:
    out = []
    for trial in range(1, expert_trials + 1):
        out += [("expert", trial, p) for p in programs]
    for k in range(1, novices + 1):
        out += [(f"novice{k}", 1, p) for p in programs if p.scenario in NOVICE_SCENARIOS]
    return out


def pbda_events(
    *,
    study_id: str = "pbda-sim",
    seed: int = 0,
    t0: datetime = DEFAULT_T0,
    expert_trials: int = EXPERT_TRIALS,
    novices: int = NOVICES,
) -> tuple[list[Envelope], list[PbdaSession]]:
    """Every event of the simulated PbD+A study, in append order, and the sessions behind them.

    Args:
        study_id: the study's id (prefix of every stream).
        seed: seeds the operator model's noise (`numpy.random.default_rng(seed)`).
        t0: the clock origin of the first session (timezone-aware).
        expert_trials: trials of the expert per program (the paper: 3).
        novices: novice users, each programming scenarios 1 and 2 once (the paper: 5).
    """
    rng = np.random.default_rng(seed)
    programs = program_study(pbda.layout(), prefix="pbda")
    models: dict[UserGroup, OperatorModel] = {g: fit_operator_model(g) for g in _GROUPS}
    out: list[Envelope] = []
    sys_actor = (ActorKind.SYSTEM, "pbd-simulate")

    def add(event, key: str, when: datetime, actor: tuple[ActorKind, str] = sys_actor) -> None:
        out.append(Envelope(event, f"{study_id}#{key}", when, actor[0], actor[1]))

    add(
        StudyDefined(
            study_id=study_id,
            name="PbD+A study (simulated)",
            robot="fetch",
            source="simulator:pbda-v1",
            simulated=True,
            description="scripted users of the adaptation paper's four scenarios; programming "
            "times modelled (fitted to Table I); executions simulated",
        ),
        "study",
        t0,
    )
    for s in sorted({p.scenario for p in programs}):
        for phase in ("source", "target"):
            scene = pbda.start_scene(s, phase)
            lms = _landmark_poses(scene.landmarks())
            add(
                LandmarksObserved(scene_id=f"{study_id}/{scene.id}", landmarks=lms, study_id=study_id),
                f"scene/{scene.id}",
                t0,
            )
            mine = [p for p in programs if (p.scenario, p.phase) == (s, phase)]
            action_lms = _action_landmarks(scene, mine)
            add(
                ScenarioSampled(
                    scenario_id=f"{study_id}/{scene.id}",
                    action_id=f"pbda/s{s}/{phase}",
                    purpose=Purpose.TEST,
                    landmarks=action_lms,
                    sampler="pbda-paper",
                    sampler_settings_json=json.dumps({"goal": pbda.goal(s, phase).to_record()}),
                    seed=0,
                    study_id=study_id,
                ),
                f"scenario/{scene.id}",
                t0,
            )
    clock = t0 + timedelta(seconds=_BREAK_S)
    sessions: list[PbdaSession] = []
    for user, trial, prog in _sessions(programs, expert_trials, novices):
        group: UserGroup = "expert" if user == "expert" else "novice"
        actor = (ActorKind.LOCAL_USER, user)
        demo_id = f"{study_id}/{prog.demo_id}/{user}/t{trial}"
        parent = None if prog.parent is None else f"{study_id}/{prog.parent.demo_id}/{user}/t{trial}"
        scene_id = f"{study_id}/pbda/s{prog.scenario}/{prog.phase}"
        kinds: list[Literal["demo", "mod"]] = [
            "demo" if isinstance(g, DemoGesture) else "mod" for g in prog.gestures
        ]
        marks = models[group].gesture_times(kinds, rng)
        at = [clock + timedelta(seconds=float(m)) for m in marks]
        add(
            DemonstrationStarted(
                demo_id=demo_id,
                action_id=prog.action_id,
                robot="fetch",
                provider=(Provider.ADAPTATION if prog.system == "pbda" and prog.phase == "target"
                          else Provider.LOCAL_USER),
                parent_demo_id=parent,
                scene_id=scene_id,
                study_id=study_id,
            ),
            f"{demo_id}/start",
            clock,
            actor,
        )
        demo = prog.parent.demonstration if prog.parent is not None else None
        for k, gesture in enumerate(prog.gestures):
            if isinstance(gesture, DemoGesture):
                st = gesture.step
                add(
                    StepRecorded(
                        demo_id=demo_id,
                        step_id=st.id,
                        arm=st.arm,
                        gripper=st.gripper,
                        joint_angles=st.joints,
                        **frame_columns(st),
                        **pose_columns(st),
                    ),
                    f"{demo_id}/{k}",
                    at[k],
                    actor,
                )
                steps = (demo.all_steps if demo is not None else ()) + (st,)
                lms = prog.demonstration.landmarks
                demo = Demonstration(prog.demonstration.id, steps, lms)
                continue
            if demo is None:  # (a program records a step, or starts from its parent, first)
                raise ValidationError(f"program {prog.demo_id!r}: gesture {k} edits before any step")
            for j, edit in enumerate(gesture.edits):
                after = edit.apply(demo)
                for m, ev in enumerate(edit_events(demo_id, demo, edit, after)):
                    add(ev, f"{demo_id}/{k}/{j}/{m}", at[k], actor)
                demo = after
        add(DemonstrationCompleted(demo_id=demo_id), f"{demo_id}/end", at[-1], actor)
        res = execute(
            prog.demonstration,
            pbda.start_scene(prog.scenario, prog.phase),
            pbda.goal(prog.scenario, prog.phase),
            "fetch",
        )
        add(
            ExecutionFinished(
                execution_id=f"{demo_id}/exec",
                demo_id=demo_id,
                scenario_id=scene_id,
                outcome=res.outcome,
                score="manual",
                rank=None,
                failure_reason=None if res.failure_reason is None else res.failure_reason.value,
                source="simulated",
                study_id=study_id,
            ),
            f"{demo_id}/exec",
            at[-1] + timedelta(seconds=1),
            (ActorKind.ROBOT, "fetch-sim"),
        )
        sessions.append(PbdaSession(prog, user, trial, demo_id, float(marks[-1]), res))
        clock = at[-1] + timedelta(seconds=_BREAK_S)
    return out, sessions


def write_pbda_study(store: EventStore, **kwargs) -> tuple[object, list[PbdaSession]]:
    """Append the simulated PbD+A study to `store` (a `pipelines.store.Store` or `MemoryStore`)
    in one batch; keyword arguments as `pbda_events`. Returns the store's append result."""
    envelopes, sessions = pbda_events(**kwargs)
    return store.append(envelopes), sessions


@dataclass(frozen=True, slots=True)
class PbdaStudyReport:
    """What `simulate_pbda_study` wrote: counts, the Table I check and the modelled times."""

    study_id: str
    events_appended: int
    sessions: int
    executions_succeeded: int
    table_i_rows_matching: int
    operator_models: tuple[OperatorModel, ...]

    def __str__(self) -> str:
        models = "; ".join(
            f"{m.group}: {m.overhead_s:.1f} s + {m.per_demo_s:.1f} s/DEMO + {m.per_mod_s:.1f} s/MOD "
            f"(rms {m.fit_rms_s:.1f} s, sigma {m.sigma:.2f})"
            for m in self.operator_models
        )
        return (
            f"{self.study_id} (simulated): {self.events_appended} events appended, {self.sessions} "
            f"sessions, {self.executions_succeeded}/{self.sessions} simulated executions reached their "
            f"goal, Table I DEMO/MOD counts match in {self.table_i_rows_matching}/{len(TABLE_I)} rows; "
            f"modelled operator times: {models}"
        )


def simulate_pbda_study(store: EventStore, *, seed: int = 0, study_id: str = "pbda-sim") -> PbdaStudyReport:
    """`pbd study simulate --study pbda`: write the simulated PbD+A study and summarise it."""
    result, sessions = write_pbda_study(store, seed=seed, study_id=study_id)
    rows = 0
    for row in TABLE_I:
        key = (row.scenario, row.phase, row.system)
        mine = [s for s in sessions if (s.program.scenario, s.program.phase, s.program.system) == key]
        rows += bool(mine) and all(
            (s.program.demo_count, s.program.mod_count) == (row.demo, row.mod) for s in mine
        )
    return PbdaStudyReport(
        study_id,
        int(getattr(result, "appended", 0)),
        len(sessions),
        sum(s.execution.success for s in sessions),
        rows,
        tuple(fit_operator_model(g) for g in _GROUPS),
    )
