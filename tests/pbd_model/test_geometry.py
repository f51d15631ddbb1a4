import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pbd_model.errors import ValidationError
from pbd_model.geometry import (
    QUATERNION_NORM_TOLERANCE,
    FrameMismatch,
    Pose,
    angle_between,
    as_pose_array,
    compose,
    from_matrix,
    from_xyz_rpy,
    identity,
    invert,
    quat_from_matrix,
    quat_from_rpy,
    quat_to_matrix,
    quat_to_rpy,
    to_matrix,
    to_xyz_rpy,
)

from .conftest import pose_batches, poses, unit_quaternions
from .quat_assert import assert_poses_close


@given(pose_batches())
def test_compose_with_inverse_is_identity(a):
    assert_poses_close(compose(a, invert(a)), identity(len(a)), 1e-9, 1e-7)
    assert_poses_close(compose(invert(a), a), identity(len(a)), 1e-9, 1e-7)


@given(poses(), poses(), poses())
def test_compose_is_associative(a, b, c):
    assert_poses_close(compose(compose(a, b), c), compose(a, compose(b, c)), 1e-9, 1e-7)


@given(pose_batches())
def test_matrix_round_trip_and_matches_matrix_product(a):
    assert_poses_close(from_matrix(to_matrix(a)), a, 1e-12, 1e-7)
    b = a[::-1]
    assert np.allclose(to_matrix(compose(a, b)), to_matrix(a) @ to_matrix(b), atol=1e-12)


@given(unit_quaternions())
def test_quaternion_matrix_agrees_with_scipy(q):
    assert np.allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert angle_between(quat_from_matrix(Rotation.from_quat(q).as_matrix()), q) < 1e-7


@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_rpy_is_fixed_axis_xyz_and_round_trips(roll, pitch, yaw):
    q = quat_from_rpy(roll, pitch, yaw)
    expected = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_quat()  # lowercase = extrinsic
    assert angle_between(q, expected) < 1e-9
    assert angle_between(quat_from_rpy(*quat_to_rpy(q)), q) < 1e-7


@given(pose_batches())
def test_xyz_rpy_round_trip(a):
    assert_poses_close(from_xyz_rpy(to_xyz_rpy(a)), a, 1e-12, 1e-6)


def test_angle_between_treats_q_and_minus_q_as_one_rotation():
    q = np.array([0.1, 0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    assert angle_between(q, -q) == pytest.approx(0.0, abs=1e-12)
    assert angle_between([0, 0, 0, 1], quat_from_rpy(0, 0, 0.5)) == pytest.approx(0.5)


def test_near_unit_quaternions_are_normalised_and_others_rejected_with_row_and_norm():
    ok = as_pose_array([[0, 0, 0, 0, 0, 0, 1 + QUATERNION_NORM_TOLERANCE / 2]])
    assert np.linalg.norm(ok[0, 3:]) == pytest.approx(1.0)
    with pytest.raises(ValidationError, match=r"poses quaternion\[1\].*norm 0\.7"):
        as_pose_array([[0, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0.5, 0.5]])


def test_non_finite_values_name_row_and_column():
    with pytest.raises(ValidationError, match=r"poses\[0\]\.y.*nan"):
        as_pose_array([[0, np.nan, 0, 0, 0, 0, 1]])
    with pytest.raises(ValidationError, match=r"shape"):
        as_pose_array([[0, 0, 0]])


def test_pose_value_is_immutable_and_validated():
    p = Pose([1, 2, 3], [0, 0, 0, 1], "base", "gripper")
    with pytest.raises(ValueError):
        p.position[0] = 5.0
    with pytest.raises(ValidationError, match="position"):
        Pose([1, np.inf, 3], [0, 0, 0, 1])
    with pytest.raises(ValidationError, match="norm 2"):
        Pose([1, 2, 3], [0, 0, 0, 2])


def test_pose_composition_checks_that_frames_chain():
    t_base_box = Pose.from_xyz_rpy(1, 0, 0, 0, 0, np.pi / 2, "base", "landmark:box")
    t_box_grip = Pose([0.1, 0, 0], [0, 0, 0, 1], "landmark:box", "gripper")
    t_base_grip = t_base_box @ t_box_grip
    assert t_base_grip.frame == "base" and t_base_grip.child == "gripper"
    assert np.allclose(t_base_grip.position, [1.0, 0.1, 0.0])
    with pytest.raises(FrameMismatch, match="landmark:box"):
        t_base_box @ Pose([0, 0, 0], [0, 0, 0, 1], "base", "x")
    assert (t_base_grip.inverse() @ t_base_grip.inverse().inverse()).is_close(
        Pose.identity("gripper", "gripper"), 1e-12, 1e-7
    )


def test_the_cross_product_of_quat_rotate_is_numpys_bit_for_bit():
    """`quat_rotate` spells out `np.cross` (its axis handling cost 3x the arithmetic): the same
    products and differences, so the same bits, for every broadcast of shapes."""
    from pbd_model.geometry import _cross

    rng = np.random.default_rng(3)
    shapes = [((3,), (3,)), ((5, 3), (3,)), ((3,), (5, 3)), ((2, 1, 3), (1, 4, 3)), ((1000, 3), (1000, 3))]
    for sa, sb in shapes:
        a, b = rng.normal(size=sa), rng.normal(size=sb)
        got, want = _cross(a, b), np.cross(a, b)
        assert got.shape == want.shape and np.array_equal(got, want)
