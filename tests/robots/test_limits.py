"""The arms' limit sets: soft (safety controller) limits read from the URDF by default, the hard
ones by name, and every user of an arm's limits seeing the same set."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from robots import fk, load_robot, reachable
from robots.descriptions import UnknownRobot, describe, urdf_joint_limits
from robots.kinematics import LIMIT_TOLERANCE, pin_model, with_limits, within_limits

ARMS = [("pr2", "right"), ("pr2", "left"), ("fetch", "right")]
# issue 11: the soft limits lie 0.1-0.2 rad inside the hard ones on these PR2 joints
_PR2_SOFT_JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "wrist_flex")


def _xml_limits(urdf: str) -> dict[str, tuple[float, float, float | None, float | None]]:
    """(lower, upper, soft_lower, soft_upper) of every limited top-level joint, read here
    independently of `robots.descriptions`."""
    out = {}
    for j in ET.parse(urdf).getroot().findall("joint"):
        lim, safety = j.find("limit"), j.find("safety_controller")
        if j.get("type") not in ("revolute", "prismatic") or lim is None:
            continue
        soft = (None, None) if safety is None else (
            None if safety.get("soft_lower_limit") is None else float(safety.get("soft_lower_limit")),
            None if safety.get("soft_upper_limit") is None else float(safety.get("soft_upper_limit")))
        out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")), *soft)
    return out


@pytest.mark.parametrize("side", ["right", "left"])
def test_pr2_soft_limits_are_the_urdfs_safety_controller_limits(side: str) -> None:
    soft = load_robot("pr2").arm(side)
    hard = load_robot("pr2", limits="hard").arm(side)
    xml = _xml_limits(str(describe("pr2").urdf))
    for j, name in enumerate(soft.joint_names):
        if soft.continuous[j]:
            assert (soft.lower[j], soft.upper[j]) == (-np.pi, np.pi) == (hard.lower[j], hard.upper[j])
            continue
        lo, hi, s_lo, s_hi = xml[name]
        assert (hard.lower[j], hard.upper[j]) == (lo, hi)
        assert (soft.hard_lower[j], soft.hard_upper[j]) == (lo, hi)
        assert (soft.lower[j], soft.upper[j]) == (s_lo, s_hi)
        assert lo < s_lo < s_hi < hi
        if any(k in name for k in _PR2_SOFT_JOINTS):
            assert 0.09 <= s_lo - lo <= 0.21 or 0.09 <= hi - s_hi <= 0.21, name
    # the recorded 2014 seeds sit right at two of them (issue 11)
    assert soft.lower[soft.joint_names.index(f"{side[0]}_wrist_flex_joint")] == -1.994
    assert soft.lower[soft.joint_names.index(f"{side[0]}_shoulder_lift_joint")] == -0.3536


def test_fetch_soft_set_equals_its_hard_one_and_says_why() -> None:
    arm = load_robot("fetch").arm("right")
    np.testing.assert_array_equal(arm.lower, arm.hard_lower)
    np.testing.assert_array_equal(arm.upper, arm.hard_upper)
    for jl in urdf_joint_limits(describe("fetch").urdf, arm.joint_names):
        assert jl.soft_source == "hard"  # no safety_controller soft limits in fetch_description
    text = describe("fetch").urdf.read_text(encoding="utf-8")
    assert "safety_controller" in text and "soft set equals the hard one" in text


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_a_joint_at_its_limit_is_accepted_and_one_centiradian_beyond_is_not(robot, side) -> None:
    arm = load_robot(robot).arm(side)
    hard = with_limits(arm, "hard")
    # an interior configuration away from the wrist singularity (wrist flex 0)
    frac = np.random.default_rng(7).uniform(0.3, 0.45, arm.dof)
    mid = np.where(arm.limited, arm.lower + frac * (arm.upper - arm.lower), 0.7)
    for j in np.flatnonzero(arm.limited):
        for bound, sign in ((arm.lower[j], -1.0), (arm.upper[j], 1.0)):
            q = np.repeat(mid[None], 3, axis=0)
            q[0, j] = bound
            q[1, j] = bound + sign * LIMIT_TOLERANCE  # within the named tolerance
            q[2, j] = bound + sign * 0.01
            assert within_limits(arm, q).tolist() == [True, True, False], (arm.joint_names[j], bound)
            inside_hard = hard.lower[j] <= q[2, j] <= hard.upper[j]
            assert within_limits(hard, q[2:]).tolist() == [inside_hard]
            # the engine accepts the configuration at the limit (it is its own solution)
            ok, sol = reachable(arm, fk(arm, q[:1]), seeds=q[:1])
            assert ok[0] and within_limits(arm, sol, tol=0.0)[0]
            np.testing.assert_allclose(sol[0], q[0], atol=1e-9)


def test_soft_limits_change_what_is_reachable_and_the_engine_sees_it() -> None:
    """FK of configurations inside the hard limits but beyond a soft one: the hard arm reaches
    them all; the soft arm reaches only those another configuration inside the soft limits gives,
    and every one of its solutions is inside them."""
    soft = load_robot("pr2").arm("right")
    hard = with_limits(soft, "hard")
    rng = np.random.default_rng(3)
    q = rng.uniform(hard.lower, hard.upper, (4000, 7))
    beyond = ~within_limits(soft, q)
    assert beyond.mean() > 0.4
    poses = fk(hard, q[beyond])
    ok_h, _ = reachable(hard, poses)
    ok_s, q_s = reachable(soft, poses)
    assert ok_h.all()
    assert within_limits(soft, q_s[ok_s], tol=0.0).all()
    assert 0.05 < (~ok_s).mean() < 0.95  # the soft set really blocks some of them


def test_limit_sets_by_name_and_their_models() -> None:
    soft = load_robot("pr2")
    hard = load_robot("pr2", limits="hard")
    assert soft is load_robot("pr2", limits="soft") and soft.limits == "soft"
    assert hard is not soft and hard.limits == "hard"
    assert with_limits(soft.arm("left"), "hard") is hard.arm("left")
    assert with_limits(soft.arm("left"), "soft") is soft.arm("left")
    for robot in (soft, hard):  # Pinocchio's reduced model carries the arm's set
        arm = robot.arm("right")
        model, _, _ = pin_model(arm)
        lim = [model.idx_qs[j + 1] for j, c in enumerate(arm.continuous) if not c]
        np.testing.assert_array_equal(model.lowerPositionLimit[lim], arm.lower[arm.limited])
        np.testing.assert_array_equal(model.upperPositionLimit[lim], arm.upper[arm.limited])
    for bad in ("medium", "", None, "SOFT"):
        with pytest.raises(UnknownRobot, match="limits"):
            load_robot("pr2", limits=bad)


def test_the_2014_torso_value_lies_inside_the_torso_soft_limits() -> None:
    """The fitted torso (0.011507 m) is a fixed parameter checked against the hard limits; it
    also lies inside the soft ones (0.0115 .. 0.305 m), 7 um above the soft lower limit."""
    (jl,) = urdf_joint_limits(describe("pr2").urdf, ["torso_lift_joint"])
    torso = load_robot("pr2").torso
    assert jl.soft_source == "safety_controller"
    assert jl.soft_lower <= torso <= jl.soft_upper
