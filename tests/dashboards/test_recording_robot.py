"""The PR2 model in a recording: visual meshes once, joints moving on the step timeline."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dashboards.recordings import RobotPosture, write_recording
from dashboards.recordings import layout as L
from dashboards.recordings.readback import read_recording
from dashboards.recordings.robot import _model, joint_transforms, ros_package_root
from pbd_model.errors import ValidationError

descriptions = pytest.importorskip("robots.descriptions")


def _pr2_posture(n: int, joints=("r_shoulder_pan_joint", "r_elbow_flex_joint", "r_forearm_roll_joint")):
    urdf = descriptions.pr2_urdf_path()
    q = np.zeros((n, len(joints)))
    q[:, 0] = np.linspace(-0.5, 0.2, n)
    return RobotPosture(
        urdf_path=str(urdf),
        package_root=str(ros_package_root(urdf)),
        joint_names=joints,
        positions=q,
        gripper_joints=(("right", "r_gripper_l_finger_joint"),),
    )


def _joint_rows(rec, child_link: str) -> list[tuple[int, list[float]]]:
    """(step, quaternion) of the joint whose child is `child_link`, from /world/robot_joints."""
    children = rec.rows(L.ROBOT_JOINTS, "Transform3D:child_frame", L.TIMELINE_STEP)
    quats = rec.rows(L.ROBOT_JOINTS, "Transform3D:quaternion", L.TIMELINE_STEP)
    return [(t, q[0]) for (t, c), (_, q) in zip(children, quats, strict=True) if c == [child_link]]


def test_the_pr2_meshes_are_logged_once_and_its_joints_move_per_step(tmp_path, scene_factory):
    scene = scene_factory(robot=_pr2_posture(3))
    rec = read_recording(write_recording(scene, tmp_path / "demo-1.rrd"))
    paths = rec.entity_paths()
    meshes = [p for p in paths if p.startswith("/world/pr2/visual_geometries/")]
    # One simplified mesh per rigid body: the base (everything no driven joint separates) and a
    # body per driven joint; no raw mesh file bytes (Asset3D) and no collision geometry.
    assert "/world/pr2/visual_geometries/base_footprint" in meshes
    assert "/world/pr2/visual_geometries/r_shoulder_pan_link" in meshes
    assert "/world/pr2/visual_geometries/l_shoulder_pan_link" not in meshes  # not driven here
    assert not [p for p in paths if "collision_geometries" in p]
    assert not [p for p in meshes if rec.static(p, "Asset3D:blob") is not None]
    vertices = [rec.static(p, "Mesh3D:vertex_positions") for p in meshes]
    assert all(v for v in vertices), "the URDF meshes were not found (package:// resolution)"
    assert sum(len(v) for v in vertices) < 6000  # simplified: the files hold ~41,000 corners
    pan = _joint_rows(rec, "r_shoulder_pan_link")
    assert [t for t, _ in pan] == [0, 1, 2]  # one tick per step of each arm
    assert not np.allclose(pan[0][1], pan[-1][1])  # the joint turns from -0.5 to 0.2 rad
    # The right gripper opens and closes with the steps; its mimic finger follows.
    finger = _joint_rows(rec, "r_gripper_r_finger_link")
    assert not np.allclose(finger[0][1], finger[1][1])  # right step 1 open, step 2 closed
    # The fingertips (mimics on the moving fingers) ride on their fingers: no joint rows, no
    # body of their own.
    assert _joint_rows(rec, "r_gripper_r_finger_tip_link") == []
    assert not [p for p in meshes if "finger_tip" in p]
    assert "/world/pr2/visual_geometries/r_gripper_r_finger_link" in meshes
    mount = rec.static("/world/robot_mount", "Transform3D:parent_frame")
    assert mount == ["tf#/world"]


def test_a_joint_the_urdf_does_not_have_is_refused(tmp_path, scene_factory):
    scene = scene_factory(robot=_pr2_posture(3, joints=("r_shoulder_pan_joint", "r_tail_joint")))
    with pytest.raises(ValidationError, match="r_tail_joint"):
        write_recording(scene, tmp_path / "demo-1.rrd")
    assert not (tmp_path / "demo-1.rrd").exists()


def test_missing_meshes_are_refused_naming_the_package_root(tmp_path, scene_factory):
    posture = _pr2_posture(3)
    bad = RobotPosture(posture.urdf_path, str(tmp_path), posture.joint_names, posture.positions)
    with pytest.raises(ValidationError, match="meshes not found"):
        write_recording(scene_factory(robot=bad), tmp_path / "demo-1.rrd")


def test_numpy_joint_transforms_match_rerun_s_own_urdf_joints():
    urdf = descriptions.pr2_urdf_path()
    tree, *_ = _model(str(urdf), str(ros_package_root(urdf)))
    joints = [
        tree.get_joint_by_name(n)
        for n in (
            "torso_lift_joint",
            "r_shoulder_pan_joint",
            "r_forearm_roll_joint",
            "l_gripper_r_parallel_root_joint",
        )
    ]
    values = np.array([[0.1, -0.4, 2.5, 0.3], [0.25, 0.5, -3.0, 0.1]])
    ours = joint_transforms(joints, values)
    for i in range(values.shape[0]):
        for k, joint in enumerate(joints):
            ref = joint.compute_transform(float(values[i, k]), clamp=False)
            np.testing.assert_allclose(
                ours[i, k, :3], ref.translation.as_arrow_array().to_pylist()[0], atol=1e-6
            )
            q_ref = np.array(ref.quaternion.as_arrow_array().to_pylist()[0])
            assert min(np.abs(ours[i, k, 3:] - q_ref).max(), np.abs(ours[i, k, 3:] + q_ref).max()) < 1e-6


def test_the_motion_timeline_moves_the_arm_between_steps_and_the_gripper_on_arrival(tmp_path, scene_factory):
    from datetime import timedelta

    from dashboards.recordings.robot import MOTION_SAMPLES_PER_STEP, joint_path

    rec = read_recording(write_recording(scene_factory(robot=_pr2_posture(3)), tmp_path / "demo-1.rrd"))
    motion = rec.timeline_values(L.TIMELINE_MOTION)
    assert len(motion) == 2 * MOTION_SAMPLES_PER_STEP + 1
    assert timedelta(seconds=motion[-1].total_seconds()) == timedelta(seconds=4.0)
    urdf = descriptions.pr2_urdf_path()
    tree, *_ = _model(str(urdf), str(ros_package_root(urdf)))
    joints = [
        tree.get_joint_by_name(n)
        for n in ("r_shoulder_pan_joint", "r_forearm_roll_joint", "r_gripper_l_finger_joint")
    ]
    values = np.array([[0.0, 3.0, 0.5], [1.0, -3.0, 0.0]])
    path = joint_path(joints, values, np.array([False, False, True]))
    half = MOTION_SAMPLES_PER_STEP // 2
    assert path[half, 0] == pytest.approx(0.5)
    assert abs(path[half, 1]) == pytest.approx(np.pi, abs=1e-9)  # the short way round, through pi
    assert (path[:-1, 2] == 0.5).all() and path[-1, 2] == 0.0  # the gripper closes on arrival


def test_two_writes_of_one_scene_show_the_same_content(tmp_path, scene_factory):
    # The bytes differ (rerun's random row and chunk ids, the start time; the batcher cuts
    # chunks on a timer); what the viewer shows must not.
    first = read_recording(write_recording(scene_factory(robot=_pr2_posture(3)), tmp_path / "a.rrd"))
    again = read_recording(write_recording(scene_factory(robot=_pr2_posture(3)), tmp_path / "b.rrd"))
    assert first.content() == again.content()
    assert (L.ROBOT_JOINTS, "Transform3D:quaternion") in first.content()
    base = _pr2_posture(3)
    q = base.positions.copy()
    q[1, 1] += 0.01  # one joint of one step, by 10 mrad
    moved = dataclasses.replace(base, positions=q)
    other = read_recording(write_recording(scene_factory(robot=moved), tmp_path / "c.rrd"))
    assert other.content() != first.content()
