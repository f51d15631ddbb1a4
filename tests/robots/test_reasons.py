"""Why a pose is unreachable: outside the arm's reach by how much, or which joint limits block it."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model import geometry
from robots import fk, load_robot, reachable
from robots.kinematics import LIMIT_TOLERANCE, with_limits, within_limits
from robots.reachability.engine import POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD, pose_errors
from robots.reachability.reasons import REASON_LIMITS, REASON_REACH, REASON_REACHABLE
from robots.reachability.targets import mixed_targets

ARMS = [("pr2", "right"), ("pr2", "left"), ("fetch", "right")]


def _certified(arm, q, poses) -> np.ndarray:
    perr, rerr = pose_errors(arm, q, geometry.quat_to_matrix(poses[:, 3:]), poses[:, :3])
    return (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_every_unreachable_pose_gets_a_reason_and_the_answer_is_unchanged(robot, side) -> None:
    arm = load_robot(robot).arm(side)
    poses, _, _ = mixed_targets(arm, 1500, np.random.default_rng(31))
    ok, q = reachable(arm, poses)
    ok_r, q_r, why = reachable(arm, poses, reasons=True)
    np.testing.assert_array_equal(ok, ok_r)
    np.testing.assert_array_equal(q, q_r)
    assert len(why) == len(poses) and why.limits == "soft"
    assert ((why.kind == REASON_REACHABLE) == ok).all()
    kinds = why.kind_names()
    assert kinds.count("reach") > 0 and kinds.count("limits") > 0
    assert kinds.count("unexplained") <= 0.005 * len(poses)
    far = why.kind == REASON_REACH
    assert (why.reach_m[far] > 0).all() and np.isnan(why.reach_m[~far]).all()
    lim = why.kind == REASON_LIMITS
    # the certificate: q_nearest reaches the pose; only the named joints are beyond limits
    assert _certified(arm, why.q_nearest[lim], poses[lim]).all()
    assert (why.excess[lim].max(axis=1) > LIMIT_TOLERANCE).all()
    for i in np.flatnonzero(lim):
        names = why.blocking(i)
        others = arm.limited & np.array([n not in names for n in arm.joint_names])
        qi = why.q_nearest[i]
        assert ((qi[others] >= arm.lower[others] - LIMIT_TOLERANCE)
                & (qi[others] <= arm.upper[others] + LIMIT_TOLERANCE)).all()
        assert why.detail(i).startswith("joint limits block it: " + names[0])
    for i in np.flatnonzero(far)[:3]:
        assert why.detail(i).startswith("outside the arm's reach by ")
    assert why.detail(int(np.flatnonzero(ok)[0])) == ""
    # the batched texts (what the matrix asset stores) are the per-pose ones, every pose
    assert why.blocking_all() == [why.blocking(i) for i in range(len(why))]
    assert why.details() == [why.detail(i) for i in range(len(why))]


def test_a_pose_beyond_reach_says_by_how_many_metres() -> None:
    """Moving a pose far out along x by 10 cm adds 10 cm to its reach gap (to first order)."""
    arm = load_robot("pr2").arm("right")
    q = np.zeros((1, 7))
    q[0, [1, 3, 5]] = [0.0, -0.3, -0.5]
    base = fk(arm, q)
    poses = np.repeat(base, 3, axis=0)
    poses[:, 0] += [1.0, 1.1, 2.0]
    ok, _, why = reachable(arm, poses, reasons=True)
    assert not ok.any() and (why.kind == REASON_REACH).all()
    assert why.reach_m[1] - why.reach_m[0] == pytest.approx(0.1, abs=2e-3)
    assert why.reach_m[2] - why.reach_m[0] == pytest.approx(1.0, abs=2e-2)
    assert 0.8 < why.reach_m[0] < 1.1


def test_poses_only_the_soft_limits_block_name_those_joints() -> None:
    """FK of configurations inside the hard limits but beyond a soft one: under the soft set the
    unreachable ones are blocked by limits (never out of reach); most of them by soft limits only
    (beyond_hard False), and the hard arm reaches every one."""
    soft = load_robot("pr2").arm("right")
    hard = with_limits(soft, "hard")
    rng = np.random.default_rng(17)
    q = rng.uniform(hard.lower, hard.upper, (3000, 7))
    q = q[~within_limits(soft, q)]
    poses = fk(hard, q)
    ok, _, why = reachable(soft, poses, reasons=True)
    assert (~ok).sum() > 50
    assert (why.kind[~ok] == REASON_LIMITS).mean() >= 0.995
    lim = np.flatnonzero(why.kind == REASON_LIMITS)
    soft_only = [not why.beyond_hard[i][why.excess[i] > LIMIT_TOLERANCE].any() for i in lim]
    assert np.mean(soft_only) > 0.5
    assert "(soft)" in " ".join(why.detail(i) for i in lim)
    ok_h, _, why_h = reachable(hard, poses, reasons=True)
    assert ok_h.all() and (why_h.kind == REASON_REACHABLE).all()


def test_reasons_of_no_poses_and_of_duplicates() -> None:
    arm = load_robot("fetch").arm("right")
    ok, _, why = reachable(arm, np.zeros((0, 7)), reasons=True)
    assert len(why) == 0 and ok.shape == (0,)
    poses, _, _ = mixed_targets(arm, 200, np.random.default_rng(2))
    doubled = np.concatenate([poses, poses])
    _, _, why2 = reachable(arm, doubled, reasons=True)
    assert why2.kind_names()[:200] == why2.kind_names()[200:]
    assert why2.details()[:200] == why2.details()[200:]
