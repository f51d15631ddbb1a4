"""The 2014 study's base-relative arm states against FK of the PR2 model (real data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pbd_model import geometry
from robots import fk, load_robot
from robots.calibration import PR2_TORSO_LIFT_M, fit_torso_lift

pytestmark = [pytest.mark.realdata, pytest.mark.slow]


@pytest.fixture(scope="module")
def base_states(dataset_2014: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from pipelines.importers.crowd2014.bags import RefFrame, read_action_bags, stack_arm_states

    bags = sorted(dataset_2014.glob("*/*.bag"))
    assert len(bags) > 400, f"expected the whole study, found {len(bags)} bags"
    actions = read_action_bags(bags)
    out = {}
    for side in ("right", "left"):
        a = stack_arm_states(actions, side, RefFrame.ROBOT_BASE)
        out[side] = (a.joint_poses, a.ee_poses)
    return out


def test_fk_of_recorded_joints_reproduces_recorded_wrist_poses(base_states) -> None:
    pos, ang = [], []
    for side, (q, ee) in base_states.items():
        pred = fk(load_robot("pr2").arms[side], q)
        pos.append(np.linalg.norm(pred[:, :3] - ee[:, :3], axis=1))
        ang.append(geometry.angle_between(pred[:, 3:], ee[:, 3:]))
    pos, ang = np.concatenate(pos), np.concatenate(ang)
    assert len(pos) > 7000
    assert np.median(pos) <= 0.002
    assert np.median(ang) <= 0.01
    assert np.mean(pos <= 0.002) > 0.9  # not just the median: the frame and torso are right


def test_the_torso_constant_is_the_one_the_data_gives(base_states) -> None:
    zero = load_robot("pr2", torso=0.0)
    rec, pred = [], []
    for side, (q, ee) in base_states.items():
        rec.append(ee[:, 2])
        pred.append(fk(zero.arms[side], q)[:, 2])
    fitted = fit_torso_lift(np.concatenate(rec), np.concatenate(pred))
    assert fitted == pytest.approx(PR2_TORSO_LIFT_M, abs=1e-6)


def test_the_gripper_tool_frame_would_not_fit(base_states) -> None:
    """The test can fail: a frame 18 cm further out misses by far more than 2 mm."""
    q, ee = base_states["right"]
    arm = load_robot("pr2").arms["right"]
    R = geometry.quat_to_matrix(fk(arm, q)[:, 3:])
    tool = fk(arm, q)[:, :3] + 0.18 * R[:, :, 0]
    assert np.median(np.linalg.norm(tool - ee[:, :3], axis=1)) > 0.1


def test_every_recorded_base_pose_the_robot_held_is_reachable(base_states) -> None:
    """Each consistent record (FK of its joints within tolerance of its pose, joints within
    limits) proves its pose reachable: the engine must say so, with and without the seed."""
    from robots import reachable
    from robots.kinematics import within_limits

    for side, (q, ee) in base_states.items():
        arm = load_robot("pr2").arms[side]
        pred = fk(arm, q)
        proof = (np.linalg.norm(pred[:, :3] - ee[:, :3], axis=1) <= 1e-3)
        proof &= geometry.angle_between(pred[:, 3:], ee[:, 3:]) <= 0.01
        proof &= within_limits(arm, q, tol=0.0)
        assert proof.mean() > 0.9
        ok, _ = reachable(arm, ee)
        ok_seeded, _ = reachable(arm, ee, seeds=q)
        assert ok[proof].all() and ok_seeded[proof].all()
        assert ok.mean() > 0.99
