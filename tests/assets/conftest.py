"""A small constructed study appended through the store's Python API, and a stand-in robot whose
reachable set is a ball, so every table's right answer is known by hand.

Geometry (base frame, metres): the ball robot reaches every pose within 1.0 m of the origin. The
seed of action `a1` has two right-arm steps: `s1` 0.1 m above landmark `box`, `s2` at (0.3, 0, 0)
in the base frame (always reachable). Test scenarios place the box at
t1 (1.2, 0, 0), t2 (0.5, 0, 0), t3 (0, 1.3, 0), t4 (0.95, 0.45, 0): the seed misses s1 in t1,
t3, t4 (difficulty 1) and reaches everything in t2 (difficulty 0).
Fixes move s1 relative to the box: f1 to (-0.4, 0, 0.1) -> reachable in t1, t4; f2 to
(0, -0.5, 0.1) -> reachable in t3, t4; f3 moves only s2 -> reachable in none.
Confidences: f1 100 %, f2 100 % (a tie under s_o, broken by s_d: f1 moved 0.4 m, f2 0.5 m,
both relative to a seed pose 0.1 m from its frame, so s_d(f1) = 1/4 > s_d(f2) = 1/5), f3 50 %.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from pbd_model.events import (
    DemonstrationCompleted,
    DemonstrationStarted,
    Envelope,
    ExecutionFinished,
    FixSubmitted,
    LandmarkPose,
    ScenarioSampled,
    StepMoved,
    StepRecorded,
    StudyDefined,
    TaskAssigned,
    TaskOpened,
)
from pbd_model.protocols import ReachAnswer
from pipelines.resources import RobotsResource
from pipelines.store import Store

T0 = datetime(2014, 2, 28, 12, 0, tzinfo=UTC)
BOX = {"t1": (1.2, 0.0), "t2": (0.5, 0.0), "t3": (0.0, 1.3), "t4": (0.95, 0.45), "q1": (1.2, 0.0)}
FIX_OFFSETS = {"f1": ("s1", (-0.4, 0.0, 0.1)), "f2": ("s1", (0.0, -0.5, 0.1)), "f3": ("s2", (0.2, 0.0, 0.0))}
CONFIDENCE = {"f1": 100.0, "f2": 100.0, "f3": 50.0}


class BallReach:
    """A `pbd_model.protocols.Reachability`: reachable iff the position lies within `radius_m`
    of the base origin (any orientation); no joints, the reason named."""

    def __init__(self, radius_m: float) -> None:
        self.radius_m = radius_m

    def reach(self, arm: str, poses: np.ndarray) -> ReachAnswer:
        ok = np.linalg.norm(np.asarray(poses)[:, :3], axis=1) <= self.radius_m
        reasons = tuple("" if k else f"farther than {self.radius_m} m from the base" for k in ok)
        return ReachAnswer(ok, np.zeros((len(ok), 0)), reasons)


class BallRobots(RobotsResource):
    """The test robot: every robot's reachability is a `BallReach` of `radius_m`."""

    radius_m: float = 1.0

    def reachability(self, robot: str) -> BallReach:
        return BallReach(self.radius_m)

    def reasons(self, robot: str, arm: str, poses: np.ndarray):
        d = np.linalg.norm(np.asarray(poses)[:, :3], axis=1)
        ok = d <= self.radius_m
        kind = ["reachable" if o else "reach" for o in ok]
        detail = ["" if o else f"outside the arm's reach by {x - self.radius_m:.3g} m"
                  for o, x in zip(ok, d, strict=True)]
        return ok, kind, detail, np.where(ok, np.nan, d - self.radius_m), [() for _ in ok]


def _env(event, k: int, actor="system", kind="system", minutes: float = 0.0) -> Envelope:
    return Envelope(
        event=event,
        event_id=f"e{k:04d}",
        occurred_at=T0 + timedelta(minutes=minutes),
        actor_kind=kind,
        actor_id=actor,
    )


def _lm(box: tuple[float, float]) -> LandmarkPose:
    return LandmarkPose("box", 0.1, 0.1, 0.1, box[0], box[1], 0.0, 0.0, 0.0, 0.0, 1.0)


def study_events() -> list[Envelope]:
    ev = [StudyDefined(study_id="mini", name="constructed", robot="pr2", source="test", simulated=False)]
    ev.append(
        DemonstrationStarted(
            demo_id="seed", action_id="a1", robot="pr2", provider="local_user", study_id="mini"
        )
    )
    ev.append(
        StepRecorded(
            demo_id="seed",
            step_id="s1",
            arm="right",
            frame="landmark",
            frame_landmark_id="box",
            x=0.0,
            y=0.0,
            z=0.1,
            qx=0.0,
            qy=0.0,
            qz=0.0,
            qw=1.0,
            gripper="open",
        )
    )
    ev.append(
        StepRecorded(
            demo_id="seed",
            step_id="s2",
            arm="right",
            frame="base",
            frame_landmark_id=None,
            x=0.3,
            y=0.0,
            z=0.0,
            qx=0.0,
            qy=0.0,
            qz=0.0,
            qw=1.0,
            gripper="closed",
        )
    )
    ev.append(DemonstrationCompleted(demo_id="seed"))
    for sid, box in BOX.items():
        ev.append(
            ScenarioSampled(
                scenario_id=f"test/g{sid}/{sid}" if sid != "q1" else "q1",
                action_id="a1",
                purpose="query" if sid == "q1" else "test",
                landmarks=(_lm(box),),
                sampler="constructed",
                sampler_settings_json="{}",
                seed=0,
                seed_demo_id="seed",
                study_id="mini",
            )
        )
    out = [_env(e, i) for i, e in enumerate(ev)]
    k = len(out)
    worker = {"f1": "w1", "f2": "w1", "f3": "w2"}
    for j, (fix, (step, off)) in enumerate(FIX_OFFSETS.items()):
        task = f"task-{fix}"
        out.append(
            _env(
                TaskAssigned(
                    task_id=task, scenario_id="q1", worker_id=worker[fix], demo_id="seed", study_id="mini"
                ),
                k := k + 1,
            )
        )
        out.append(
            _env(
                DemonstrationStarted(
                    demo_id=fix,
                    action_id="a1",
                    robot="pr2",
                    provider="crowd_worker",
                    parent_demo_id="seed",
                    task_id=task,
                    study_id="mini",
                ),
                k := k + 1,
                worker[fix],
                "crowd_worker",
                1 + j,
            )
        )
        out.append(
            _env(
                StepMoved(
                    demo_id=fix,
                    step_id=step,
                    x=off[0],
                    y=off[1],
                    z=off[2],
                    qx=0.0,
                    qy=0.0,
                    qz=0.0,
                    qw=1.0,
                    gesture_id=f"g-{fix}",
                ),
                k := k + 1,
                worker[fix],
                "crowd_worker",
                1 + j,
            )
        )
        out.append(
            _env(
                FixSubmitted(
                    task_id=task, demo_id=fix, confidence=CONFIDENCE[fix], confidence_scale="percent"
                ),
                k := k + 1,
                worker[fix],
                "crowd_worker",
                2 + j,
            )
        )
    # w1 opens task-f1 at 0 s, task-f2 at 100 s, task-f1 again at 160 s (open ended); w2 opens task-f3 once.
    for task, worker_id, sec in [
        ("task-f1", "w1", 0),
        ("task-f2", "w1", 100),
        ("task-f1", "w1", 160),
        ("task-f3", "w2", 30),
    ]:
        out.append(_env(TaskOpened(task_id=task), k := k + 1, worker_id, "crowd_worker", sec / 60))
    out.append(
        _env(
            ExecutionFinished(
                execution_id="x1",
                demo_id="f1",
                scenario_id="test/gt4/t4",
                outcome="success",
                score="s_o",
                rank=1,
                source="physical",
                study_id="mini",
            ),
            k := k + 1,
            "pr2",
            "robot",
            30,
        )
    )
    return out


def write_study(path):
    """Append the constructed study's events into the data directory `path`."""
    with Store(path) as store:
        store.append(study_events())
    return path


@pytest.fixture
def study_dir(tmp_path):
    """A fresh data directory holding the constructed study's events."""
    return write_study(tmp_path)


@pytest.fixture(scope="session")
def materialized_study(tmp_path_factory):
    """The constructed study with the whole graph materialized once per session (tests read it;
    one re-materializes a table, which must come out the same)."""
    from pbd.commands.materialize import materialize

    path = write_study(tmp_path_factory.mktemp("study"))
    summary = materialize(path, resources={"robots": BallRobots()})
    return path, summary


@pytest.fixture
def ball_robots() -> BallRobots:
    return BallRobots()


@pytest.fixture
def constructed_events() -> list[Envelope]:
    return study_events()
