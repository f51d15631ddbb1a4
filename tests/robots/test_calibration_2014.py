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


@pytest.fixture(scope="module")
def recorded_joints(dataset_2014: Path) -> dict[str, list[tuple[str, int, np.ndarray]]]:
    """(bag, step, joint_pose) of every step of every bag (seed and all experiments), per arm."""
    from pipelines.importers.crowd2014.bags import read_action_bags

    bags = sorted(dataset_2014.glob("*/*.bag")) + sorted(dataset_2014.glob("seed/*/*.bag"))
    out: dict[str, list[tuple[str, int, np.ndarray]]] = {"right": [], "left": []}
    for action in read_action_bags(bags):
        name = action.path.relative_to(dataset_2014).as_posix()
        for side, rows in out.items():
            for i, q in enumerate(action.arm_arrays(side).joint_poses):
                rows.append((name, i, q))
    return out


def test_recorded_joints_lie_inside_the_soft_limits_up_to_the_recording_tolerance(
        recorded_joints) -> None:
    """The 2014 robot held its joints inside the soft limits (its IK accepted nothing else);
    every recorded angle beyond one is listed (bag, step, joint, value, limit) and none is beyond
    by more than RECORDED_SOFT_LIMIT_TOLERANCE_RAD, nor beyond a hard limit."""
    from robots.calibration import RECORDED_SOFT_LIMIT_TOLERANCE_RAD
    from robots.kinematics import within_limits

    beyond = []
    for side, rows in recorded_joints.items():
        arm = load_robot("pr2").arm(side)
        q = np.array([r[2] for r in rows])
        assert within_limits(load_robot("pr2", limits="hard").arm(side), q, tol=0.0).all()
        excess = np.maximum(arm.lower - q, q - arm.upper)
        excess[:, ~arm.limited] = -np.inf
        for i, j in np.argwhere(excess > 0.0):
            limit = arm.lower[j] if q[i, j] < arm.lower[j] else arm.upper[j]
            beyond.append((rows[i][0], rows[i][1], arm.joint_names[j], float(q[i, j]),
                           float(limit), float(excess[i, j])))
    distinct = sorted({(b[2], b[3], b[4]) for b in beyond})
    print(f"{len(beyond)} recorded angles beyond a soft limit, {len(distinct)} distinct:")
    for joint, value, limit in distinct:
        bags = sorted({b[0] for b in beyond if (b[2], b[3]) == (joint, value)})
        steps = sorted({b[1] for b in beyond if (b[2], b[3]) == (joint, value)})
        print(f"  {joint} = {value:.6f} (soft limit {limit}), step {steps}, {len(bags)} bags "
              f"incl. {[b for b in bags if b.startswith('seed')]}")
    assert max((b[5] for b in beyond), default=0.0) <= RECORDED_SOFT_LIMIT_TOLERANCE_RAD
    # where they are (calibration.py lists them): only seed 3's left arm and its copies
    assert {b[2] for b in beyond} <= {"l_shoulder_lift_joint", "l_wrist_flex_joint"}
    assert any(b[0] == "seed/1/Action3.bag" for b in beyond)
    assert all(b[0] != "seed/1/Action1.bag" and b[0] != "seed/1/Action2.bag" for b in beyond)


def test_fk_of_every_recorded_configuration_is_reachable_under_the_soft_limits(
        recorded_joints) -> None:
    """They were executed on the real robot: the engine with the soft limits must reach each
    one's FK (those a few mrad beyond a soft limit through another configuration inside it)."""
    from robots import reachable

    for side, rows in recorded_joints.items():
        arm = load_robot("pr2").arm(side)
        q = np.unique(np.array([r[2] for r in rows]), axis=0)
        ok, _ = reachable(arm, fk(arm, q))
        unreachable = [np.round(x, 5).tolist() for x in q[~ok]]
        assert not unreachable, f"{side}: recorded configurations not reachable: {unreachable}"
