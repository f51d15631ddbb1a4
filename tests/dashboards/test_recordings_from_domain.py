"""Recordings from domain objects, with the real PR2 reachability engine deciding the grey steps."""

from __future__ import annotations

import numpy as np
import pytest

from dashboards.recordings import layout as L
from dashboards.recordings import write_recording
from dashboards.recordings.from_domain import ReachabilityJob, RobotModel
from dashboards.recordings.readback import read_recording
from dashboards.recordings.style import GREY_UNREACHABLE
from pbd_model.action import Demonstration, FrameRef, Scenario, Step
from pbd_model.errors import ValidationError
from pbd_model.geometry import relative
from pbd_model.landmarks import Landmark

kinematics = pytest.importorskip("robots.kinematics")
reachability = pytest.importorskip("robots.reachability")

T_BASE_BOX = np.array([0.75, -0.2, 0.75, 0, 0, 0, 1.0])


@pytest.fixture(scope="module")
def pr2():
    return kinematics.load_robot("pr2")


@pytest.fixture(scope="module")
def seed(pr2):
    arm = pr2.arm("right")
    q = np.zeros((3, 7))
    q[:, 3] = [-0.6, -0.8, -1.0]
    q[:, 5] = -0.5
    poses = kinematics.fk(arm, q)  # reachable by construction
    box = Landmark("thing0", np.array([0.1, 0.1, 0.1]), T_BASE_BOX)
    steps = [
        Step("s1", "right", relative(T_BASE_BOX, poses[0]), FrameRef.landmark("thing0")),
        Step("s2", "right", relative(T_BASE_BOX, poses[1]), FrameRef.landmark("thing0"), "closed"),
        Step("s3", "right", poses[2]),
    ]
    return Demonstration("seed-1", steps, (box,))


def _reach(pr2):
    return reachability.EngineReachability(pr2)


def _rgba(packed: int) -> tuple[int, int, int, int]:
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255, packed & 255)


def test_steps_relative_to_a_landmark_moved_out_of_reach_are_grey(tmp_path, pr2, seed):
    recorded = Scenario("recorded", {"thing0": T_BASE_BOX})
    far = Scenario("far", {"thing0": np.array([2.5, -0.2, 0.75, 0, 0, 0, 1.0])})
    job = ReachabilityJob()
    job.add("seed-1@recorded", "seed", "seed in its own scene", seed, recorded)
    job.add("seed-1@far", "seed", "seed with the box 1.75 m further", seed, far)
    job.solve(_reach(pr2))
    near_scene, far_scene = job.scenes(RobotModel.from_robot(pr2))
    assert near_scene.steps.reachable.tolist() == [True, True, True]
    assert far_scene.steps.reachable.tolist() == [False, False, True]
    rec = read_recording(write_recording(far_scene, tmp_path / "far.rrd"))
    colours = [_rgba(c) for c in rec.rows(L.step_entity("right", "markers"), "Points3D:colors", "step")[0][1]]
    assert colours[:2] == [GREY_UNREACHABLE] * 2 and colours[2] != GREY_UNREACHABLE
    assert rec.rows(L.step_entity("right", "markers"), "Points3D:labels", "step")[0][1] == ["R1", "R2", "R3"]
    # The arm holds the last reachable configuration: before step 3, that of step 3 (the first).
    children = rec.rows(L.ROBOT_JOINTS, "Transform3D:child_frame", L.TIMELINE_STEP)
    quats = rec.rows(L.ROBOT_JOINTS, "Transform3D:quaternion", L.TIMELINE_STEP)
    elbow = [(t, q[0]) for (t, c), (_, q) in zip(children, quats, strict=True) if c == ["r_elbow_flex_link"]]
    # A joint's row is logged only when it moves: one row at tick 0, held through ticks 1 and 2.
    assert [t for t, _ in elbow] == [0]
    assert rec.timeline_values(L.TIMELINE_STEP) == [0, 1, 2]


def test_a_fix_replays_its_states_with_the_engine_judging_each(tmp_path, pr2, seed):
    far = Scenario("far", {"thing0": np.array([2.5, -0.2, 0.75, 0, 0, 0, 1.0])})
    s1 = seed.all_steps[0]
    moved = s1.with_pose(
        relative(far.pose_arrays()["thing0"], seed.resolve(Scenario("r", {"thing0": T_BASE_BOX}))[0])
    )
    after = seed.with_steps([moved, *seed.all_steps[1:]])
    job = ReachabilityJob()
    job.add(
        "fix-1",
        "fix",
        "fix",
        after,
        far,
        edit_states=[seed, after],
        clock_s=[0.0, 42.0],
        descriptions=["opened", "moved R1"],
        simulated=True,
    )
    job.solve(_reach(pr2))
    (scene,) = job.scenes(None)
    assert scene.edits is not None and scene.edits.reachable.tolist() == [
        [False, False, True],
        [True, False, True],
    ]
    rec = read_recording(write_recording(scene, tmp_path / "fix-1.rrd"))
    series = rec.rows(L.UNREACHABLE_SERIES, "Scalars:scalars", L.TIMELINE_EDIT)
    assert [r[1][0] for r in series] == [2, 1]
    assert rec.timeline_values(L.TIMELINE_EDIT) == [0, 1]


def test_edit_states_with_other_steps_are_refused(pr2, seed):
    other = seed.with_steps(seed.all_steps[:2])
    with pytest.raises(ValidationError, match="edit_states"):
        ReachabilityJob().add(
            "fix-1",
            "fix",
            "fix",
            seed,
            Scenario("r", {"thing0": T_BASE_BOX}),
            edit_states=[other],
            clock_s=[0.0],
            descriptions=["opened"],
        )
