"""FK of every arm against Pinocchio's own FK, and the shape of the public API."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pbd_model import geometry
from pbd_model.errors import ValidationError
from robots import Arm, fk, load_robot
from robots.descriptions import UnknownRobot
from robots.kinematics import pin_model, to_pin_configuration, within_limits

ARMS = [("pr2", "right"), ("pr2", "left"), ("fetch", "right")]


def _pinocchio_fk(arm: Arm, q: np.ndarray) -> np.ndarray:
    model, fid, T_ub = pin_model(arm)
    data = model.createData()
    out = []
    for x in to_pin_configuration(arm, q):
        pin.framesForwardKinematics(model, data, x)
        T = T_ub.inverse() * data.oMf[fid]
        out.append(np.r_[T.translation, pin.Quaternion(T.rotation).coeffs()])
    return np.array(out)


def _random_q(arm: Arm, rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.uniform(arm.lower, arm.upper, (n, arm.dof))
    cont = np.asarray(arm.continuous)
    q[:, cont] = rng.uniform(-4 * np.pi, 4 * np.pi, (n, int(cont.sum())))  # several turns
    return q


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_fk_matches_pinocchio_fk_of_the_urdf(robot: str, side: str) -> None:
    arm = load_robot(robot).arms[side]
    q = _random_q(arm, np.random.default_rng(7), 300)
    ours = fk(arm, q)
    ref = _pinocchio_fk(arm, q)
    assert np.abs(ours[:, :3] - ref[:, :3]).max() < 1e-12
    assert geometry.angle_between(ours[:, 3:], ref[:, 3:]).max() < 1e-9


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_continuous_joints_are_two_pi_periodic(robot: str, side: str) -> None:
    arm = load_robot(robot).arms[side]
    q = _random_q(arm, np.random.default_rng(3), 50)
    q2 = q.copy()
    q2[:, np.asarray(arm.continuous)] += 2 * np.pi
    a, b = fk(arm, q), fk(arm, q2)
    assert np.abs(a[:, :3] - b[:, :3]).max() < 1e-12
    assert geometry.angle_between(a[:, 3:], b[:, 3:]).max() < 1e-9


def test_pr2_arms_are_mirror_images_in_the_base_frame() -> None:
    pr2 = load_robot("pr2")
    right, left = pr2.arms["right"], pr2.arms["left"]
    assert right.base_frame == left.base_frame == "base_link"
    assert (right.ee_frame, left.ee_frame) == ("r_wrist_roll_link", "l_wrist_roll_link")
    q = np.zeros((1, 7))
    pr, pl = fk(right, q)[0], fk(left, q)[0]
    assert pr[1] == pytest.approx(-pl[1]) and pr[1] < 0
    assert pr[[0, 2]] == pytest.approx(pl[[0, 2]])


def test_pr2_torso_is_a_parameter_and_moves_the_arm_up() -> None:
    low = load_robot("pr2", torso=0.0).arms["right"]
    high = load_robot("pr2", torso=0.2).arms["right"]
    q = np.zeros((1, 7))
    assert fk(high, q)[0, 2] - fk(low, q)[0, 2] == pytest.approx(0.2)
    with pytest.raises(ValidationError, match="torso"):
        load_robot("pr2", torso=0.5)


def test_fetch_has_one_arm_with_the_torso_as_joint_zero() -> None:
    fetch = load_robot("fetch")
    arm = fetch.arms["right"]
    assert list(fetch.arms) == ["right"]
    assert arm.dof == 8 and arm.joint_names[0] == "torso_lift_joint" and arm.torso is None
    assert arm.upper[0] == pytest.approx(0.38615)
    with pytest.raises(UnknownRobot, match="left"):
        fetch.arm("left")
    with pytest.raises(ValidationError, match="torso"):
        load_robot("fetch", torso=0.1)


def test_unknown_robot_and_bad_shapes_are_rejected() -> None:
    with pytest.raises(UnknownRobot, match="baxter"):
        load_robot("baxter")
    arm = load_robot("pr2").arms["right"]
    with pytest.raises(ValidationError, match="shape"):
        fk(arm, np.zeros((3, 6)))


def test_limits_are_those_of_the_urdf_and_continuous_joints_are_flagged() -> None:
    arm = load_robot("pr2").arms["right"]
    assert arm.continuous == (False, False, False, False, True, False, True)
    assert arm.limits == "soft"  # the safety controller's, by default
    assert arm.lower[2] == pytest.approx(-3.75) and arm.upper[2] == pytest.approx(0.65)
    assert arm.hard_lower[2] == pytest.approx(-3.9) and arm.hard_upper[2] == pytest.approx(0.8)
    hard = load_robot("pr2", limits="hard").arms["right"]
    assert hard.limits == "hard"
    assert hard.lower[2] == pytest.approx(-3.9) and hard.upper[2] == pytest.approx(0.8)
    q = 0.5 * (arm.lower + arm.upper)[None].repeat(2, axis=0)
    q[1, 3] = -0.1  # elbow beyond its soft upper limit -0.15
    q[0, 4] = 40.0  # continuous: anything goes
    assert within_limits(arm, q).tolist() == [True, False]


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_jacobian_matches_pinocchio_frame_jacobian(robot: str, side: str) -> None:
    from robots.kinematics import fk_jacobian

    arm = load_robot(robot).arms[side]
    q = _random_q(arm, np.random.default_rng(12), 20)
    _, _, J = fk_jacobian(arm, q)
    model, fid, T_ub = pin_model(arm)
    data = model.createData()
    for k, x in enumerate(to_pin_configuration(arm, q)):
        ref = pin.computeFrameJacobian(model, data, x, fid, pin.LOCAL_WORLD_ALIGNED)
        Rb = T_ub.rotation.T  # universe -> base (identity for both robots, but say it)
        ref = np.vstack([Rb @ ref[:3], Rb @ ref[3:]])
        np.testing.assert_allclose(J[k], ref, atol=1e-10)
