"""Small robot meshes: STL read and welded, simplified keeping each link's extent, and a PR2
recording that stays small (the 2014 study's 468 recordings were 635 MB with the raw meshes)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from dashboards.recordings import write_recording
from dashboards.recordings.meshes import TRIANGLES_PER_MESH, read_stl, simplify
from dashboards.recordings.robot import _model, ros_package_root

descriptions = pytest.importorskip("robots.descriptions")


def _binary_stl(triangles: np.ndarray) -> bytes:
    out = bytearray(b"\0" * 80 + struct.pack("<I", len(triangles)))
    for tri in triangles:
        out += struct.pack("<3f", 0, 0, 0) + struct.pack("<9f", *tri.reshape(-1)) + b"\0\0"
    return bytes(out)


def test_a_binary_stl_is_read_with_shared_corners_welded():
    square = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    vertices, triangles = read_stl(_binary_stl(square))
    assert vertices.shape == (4, 3) and triangles.shape == (2, 3)
    assert np.allclose(vertices[triangles], square)


def test_text_that_is_no_stl_is_refused():
    with pytest.raises(ValueError, match="not an STL"):
        read_stl(b"hello, this is not a mesh file at all" + b"." * 60)


def test_the_pr2_links_keep_their_extent_after_simplification():
    urdf = descriptions.pr2_urdf_path()
    _tree, visuals = _model(str(urdf), str(ros_package_root(urdf)))
    assert len(visuals) > 30
    package = ros_package_root(urdf)
    stl = sorted(package.rglob("shoulder_pan.stl"))
    assert stl, "the PR2 meshes are not installed"
    full_vertices, full_triangles = read_stl(stl[0].read_bytes())
    small = simplify(full_vertices, full_triangles)
    assert len(small.triangles) <= TRIANGLES_PER_MESH < len(full_triangles)
    lo, hi = full_vertices.min(axis=0), full_vertices.max(axis=0)
    assert np.allclose(small.positions.min(axis=0), lo, atol=0.04 * np.ptp(full_vertices, axis=0).max())
    assert np.allclose(small.positions.max(axis=0), hi, atol=0.04 * np.ptp(full_vertices, axis=0).max())
    assert np.allclose(np.linalg.norm(small.normals, axis=1), 1.0, atol=1e-5)


def test_a_pr2_recording_with_the_robot_is_small(tmp_path, scene_factory):
    from dashboards.recordings import RobotPosture

    urdf = descriptions.pr2_urdf_path()
    joints = ("r_shoulder_pan_joint", "r_elbow_flex_joint", "l_shoulder_pan_joint", "l_elbow_flex_joint")
    q = np.linspace(-0.5, 0.5, 3 * len(joints)).reshape(3, len(joints))
    posture = RobotPosture(
        urdf_path=str(urdf),
        package_root=str(ros_package_root(urdf)),
        joint_names=joints,
        positions=q,
        gripper_joints=(("right", "r_gripper_l_finger_joint"), ("left", "l_gripper_l_finger_joint")),
    )
    path = write_recording(scene_factory(robot=posture), tmp_path / "demo-1.rrd")
    # This 2-arm scene is 91 kB (123 kB before the styles rode in the rows, the blueprint left
    # the text views to the viewer and the fingertips rode on the fingers); the 2014 study's
    # 672 recordings are 94.7 MB (117.8 MB before): its test is in test_recordings_realdata.py.
    assert path.stat().st_size < 100_000
