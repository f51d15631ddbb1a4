"""The PR2 model in a recording: visual meshes once, joints moving on the step timeline."""

from __future__ import annotations

import numpy as np
import pytest

from dashboards.recordings import RobotPosture, write_recording
from dashboards.recordings import layout as L
from dashboards.recordings.readback import read_recording
from dashboards.recordings.robot import ros_package_root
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


def test_the_pr2_meshes_are_logged_once_and_its_joints_move_per_step(tmp_path, scene_factory):
    scene = scene_factory(robot=_pr2_posture(6))
    rec = read_recording(write_recording(scene, tmp_path / "demo-1.rrd"))
    paths = rec.entity_paths()
    meshes = [p for p in paths if p.startswith("/world/pr2/visual_geometries/")]
    assert len(meshes) > 30
    assert not [p for p in paths if "collision_geometries" in p]
    blobs = [p for p in meshes if rec.static(p, "Asset3D:blob") is not None]
    assert blobs, "the URDF meshes were not found (package:// resolution)"
    pan = rec.rows(f"{L.ROBOT_JOINTS}/r_shoulder_pan_joint", "Transform3D:child_frame", L.TIMELINE_STEP)
    assert [t for t, _ in pan] == list(range(6)) and pan[0][1] == ["r_shoulder_pan_link"]
    quats = rec.rows(f"{L.ROBOT_JOINTS}/r_shoulder_pan_joint", "Transform3D:quaternion", L.TIMELINE_STEP)
    assert not np.allclose(quats[0][1], quats[-1][1])  # the joint turns from -0.5 to 0.2 rad
    # The right gripper opens and closes with the steps; its mimic fingers follow.
    tip = rec.rows(
        f"{L.ROBOT_JOINTS}/r_gripper_r_finger_tip_joint", "Transform3D:quaternion", L.TIMELINE_STEP
    )
    assert not np.allclose(tip[0][1], tip[1][1])  # step 1 open, step 2 closed
    mount = rec.static("/world/robot_mount", "Transform3D:parent_frame")
    assert mount == ["tf#/world"]


def test_a_joint_the_urdf_does_not_have_is_refused(tmp_path, scene_factory):
    scene = scene_factory(robot=_pr2_posture(6, joints=("r_shoulder_pan_joint", "r_tail_joint")))
    with pytest.raises(ValidationError, match="r_tail_joint"):
        write_recording(scene, tmp_path / "demo-1.rrd")
    assert not (tmp_path / "demo-1.rrd").exists()


def test_missing_meshes_are_refused_naming_the_package_root(tmp_path, scene_factory):
    posture = _pr2_posture(6)
    bad = RobotPosture(posture.urdf_path, str(tmp_path), posture.joint_names, posture.positions)
    with pytest.raises(ValidationError, match="meshes not found"):
        write_recording(scene_factory(robot=bad), tmp_path / "demo-1.rrd")
