"""The robot model in a recording: URDF visual geometry (logged once per file, from a per-process
cache) and joint transforms per step through rerun's named transform frames.

The URDF's meshes are `package://` URIs; rerun resolves them through ROS_PACKAGE_PATH, which is
set to the posture's `package_root` while the model is loaded. Collision geometry is dropped (it
doubles the file size and the viewer hides it anyway). The model's root link is attached to the
`/world` entity frame so that `/world` is the robot's base frame (`RobotPosture.root_link`).
"""

from __future__ import annotations

import functools
import os
import re
import threading
from pathlib import Path
from typing import Final

import numpy as np
import rerun as rr
import rerun.urdf as rru
from numpy.typing import NDArray

from dashboards.recordings.layout import ROBOT_JOINTS, TIMELINE_MOTION, TIMELINE_STEP, WORLD
from dashboards.recordings.scene import RobotPosture, StepTable
from pbd_model.errors import ValidationError
from pbd_model.geometry import compose, from_xyz_rpy, identity, invert

__all__ = [
    "MOTION_SAMPLES_PER_STEP",
    "MOTION_SECONDS_PER_STEP",
    "joint_path",
    "joint_transforms",
    "log_robot",
    "ros_package_root",
]

MOTION_SAMPLES_PER_STEP: Final = 10  # samples of the joint path between two ticks
MOTION_SECONDS_PER_STEP: Final = 2.0  # [s] nominal time per step on `motion` (not the robot's timing)

_PACKAGE_URI = re.compile(r'filename="package://([^/"]+)/([^"]+)"')

_ENV_LOCK = threading.Lock()
_URDF_PREFIX = WORLD.strip("/")  # URDF entities land under /world/<robot name>/...


def ros_package_root(urdf_path: str | os.PathLike[str]) -> Path:
    """The folder holding the packages the URDF's `package://NAME/...` URIs name: the nearest
    ancestor of the URDF that contains a folder NAME (the URDF's own folder when it has none).
    """
    urdf = Path(urdf_path)
    names = {m.group(1) for m in _PACKAGE_URI.finditer(urdf.read_text(encoding="utf-8"))}
    for parent in urdf.resolve().parents:
        if names and all((parent / name).is_dir() for name in names):
            return parent
    return urdf.resolve().parent


def _check_meshes(urdf_path: str, package_root: str) -> None:
    text = Path(urdf_path).read_text(encoding="utf-8")
    missing = sorted(
        {
            f"package://{m.group(1)}/{m.group(2)}"
            for m in _PACKAGE_URI.finditer(text)
            if not (Path(package_root) / m.group(1) / m.group(2)).is_file()
        }
    )
    if missing:
        raise ValidationError.from_problems(
            "robot posture",
            [("package_root", package_root, f"{len(missing)} meshes not found there, e.g. {missing[0]}")],
        )


@functools.lru_cache(maxsize=4)
def _model(urdf_path: str, package_root: str) -> tuple[rru.UrdfTree, tuple[rr.chunk.Chunk, ...]]:
    """The parsed URDF and its visual-geometry chunks (static), loaded once per process.

    Raises:
        ValidationError: no URDF at the path, or meshes it names missing under `package_root`.
    """
    if not Path(urdf_path).is_file():
        raise ValidationError.from_problems("robot posture", [("urdf_path", urdf_path, "no such file")])
    _check_meshes(urdf_path, package_root)
    with _ENV_LOCK:
        before = os.environ.get("ROS_PACKAGE_PATH")
        os.environ["ROS_PACKAGE_PATH"] = package_root
        try:
            tree = rru.UrdfTree.from_file_path(urdf_path, entity_path_prefix=_URDF_PREFIX)
            chunks = tuple(
                tree.stream().drop(content=f"{WORLD}/{tree.name}/collision_geometries/**").to_chunks()
            )
        finally:
            if before is None:
                os.environ.pop("ROS_PACKAGE_PATH", None)
            else:
                os.environ["ROS_PACKAGE_PATH"] = before
    return tree, chunks


def _T_root_link(tree: rru.UrdfTree, link: str) -> NDArray[np.float64]:
    """(7,) pose of `link` in the URDF root link, through the joints' origins at value 0."""
    by_child = {j.child_link: j for j in tree.joints()}
    root = tree.root_link().name
    if tree.get_link_by_name(link) is None:
        raise ValidationError.from_problems("robot posture", [("root_link", link, "not a link of the URDF")])
    T = identity()
    current = link
    while current != root:
        joint = by_child[current]
        T = compose(from_xyz_rpy(np.array([*joint.origin_xyz, *joint.origin_rpy])), T)
        current = joint.parent_link
    return T


_MIMICS: dict[int, dict[str, list[tuple[str, float, float]]]] = {}


def _mimics(tree: rru.UrdfTree, driver: str) -> list[tuple[str, float, float]]:
    """(joint, multiplier, offset) of the joints that mimic `driver` (computed once per tree)."""
    table = _MIMICS.get(id(tree))
    if table is None:
        table = {}
        for j in tree.joints():
            m = j.mimic
            if m is not None:
                table.setdefault(m.joint, []).append((j.name, float(m.multiplier), float(m.offset)))
        _MIMICS[id(tree)] = table  # trees live in the lru cache of _model for the process
    return table.get(driver, [])


def log_robot(rec: rr.RecordingStream, posture: RobotPosture, steps: StepTable) -> str:
    """Log the model once (static), its joints at each tick of `step`, and the joint path between
    ticks on the `motion` duration timeline; return the model's name.

    Joint values are drawn as given (no clamping to limits): the kinematics engine owns limits.
    Gripper driver joints open/close with `steps.gripper_open`; their mimic joints follow the
    URDF's `<mimic>` multiplier and offset.

    Raises:
        ValidationError: a joint name that the URDF does not have, or a missing URDF.
    """
    tree, chunks = _model(posture.urdf_path, posture.package_root)
    rec.send_chunks(list(chunks))
    T_root_base = _T_root_link(tree, posture.root_link)
    T_base_root = invert(T_root_base)
    rec.log(
        f"{WORLD}/robot_mount",
        rr.Transform3D(
            translation=T_base_root[:3],
            quaternion=rr.Quaternion(xyzw=T_base_root[3:]),
            parent_frame=f"tf#{WORLD}",
            child_frame=tree.root_link().name,
        ),
        static=True,
    )
    n = steps.n_ticks
    columns: dict[str, NDArray[np.float64]] = {
        name: posture.positions[:, i] for i, name in enumerate(posture.joint_names)
    }
    for arm, driver in posture.gripper_joints:
        mask = steps.arm_mask(arm)
        # At tick k the gripper has the state of the arm's step k; after its last step it keeps
        # that state; an arm without steps keeps its gripper open.
        grip = steps.gripper_open[mask]
        open_now = grip[np.minimum(np.arange(n), grip.size - 1)] if grip.size else np.ones(n, dtype=bool)
        value = np.where(open_now, posture.gripper_open_rad, posture.gripper_closed_rad)
        columns[driver] = value
        for name, mult, offset in _mimics(tree, driver):
            columns[name] = mult * value + offset
    unknown = [name for name in columns if tree.get_joint_by_name(name) is None]
    if unknown:
        raise ValidationError.from_problems(
            "robot posture", [("joint_names", unknown, f"not joints of the URDF {tree.name!r}")]
        )
    names = list(columns)
    joints = [tree.get_joint_by_name(name) for name in names]
    values = np.stack([columns[name] for name in names], axis=1)  # (n, J)
    gripper_names = {g for _arm, d in posture.gripper_joints for g in (d, *(m[0] for m in _mimics(tree, d)))}
    gripper = np.array([name in gripper_names for name in names], dtype=bool)
    _send_joints(
        rec, joints, values, rr.TimeColumn(TIMELINE_STEP, sequence=np.repeat(np.arange(n), len(names)))
    )
    path = joint_path(joints, values, gripper)
    times = np.arange(path.shape[0]) * (MOTION_SECONDS_PER_STEP / MOTION_SAMPLES_PER_STEP)
    _send_joints(rec, joints, path, rr.TimeColumn(TIMELINE_MOTION, duration=np.repeat(times, len(names))))
    return tree.name


def _send_joints(
    rec: rr.RecordingStream, joints: list[rru.UrdfJoint], values: NDArray, index: rr.TimeColumn
) -> None:
    """One entity, one row per (sample, joint): rerun resolves named-frame transforms per child frame."""
    n = values.shape[0]
    T = joint_transforms(joints, values)  # (n, J, 7) T_parent_child of each joint at each sample
    rec.send_columns(
        ROBOT_JOINTS,
        indexes=[index],
        columns=rr.Transform3D.columns(
            translation=T[..., :3].reshape(-1, 3),
            quaternion=T[..., 3:].reshape(-1, 4),
            parent_frame=[j.parent_link for j in joints] * n,
            child_frame=[j.child_link for j in joints] * n,
        ),
    )


def joint_path(
    joints: list[rru.UrdfJoint], values: NDArray[np.float64], gripper: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """((n-1) K + 1, J) the arm moving from each tick's configuration to the next, K =
    MOTION_SAMPLES_PER_STEP samples per step, linear in joint space (continuous joints the short
    way round); gripper joints (`gripper` mask) change only on arrival, as the PR2 did.
    """
    v = np.asarray(values, dtype=np.float64)
    n = v.shape[0]
    if n < 2:
        return v.copy()
    continuous = np.array([j.joint_type == "continuous" for j in joints])
    v = v.copy()
    v[:, continuous] = np.unwrap(v[:, continuous], axis=0)
    k = MOTION_SAMPLES_PER_STEP
    t = np.arange((n - 1) * k + 1) / k  # in ticks
    lo = np.minimum(np.floor(t).astype(int), n - 2)
    frac = (t - lo)[:, None]
    path = v[lo] * (1.0 - frac) + v[lo + 1] * frac
    arrived = np.where(frac[:, 0] >= 1.0, lo + 1, lo)
    path[:, gripper] = v[arrived][:, gripper]
    return path


def joint_transforms(joints: list[rru.UrdfJoint], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, J, 7) T_parent_child of J URDF joints at n values each: origin * motion, in numpy.

    Revolute and continuous joints rotate about their axis by the value [rad]; prismatic joints
    translate along it [m]; fixed joints ignore the value. Values are not clamped to limits.
    """
    origins = from_xyz_rpy(np.array([[*j.origin_xyz, *j.origin_rpy] for j in joints]))  # (J, 7)
    axes = np.array([j.axis for j in joints], dtype=np.float64)
    axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
    kind = np.array([j.joint_type for j in joints])
    rotates = np.isin(kind, ("revolute", "continuous"))
    slides = kind == "prismatic"
    v = np.asarray(values, dtype=np.float64)
    half = np.where(rotates, v, 0.0) / 2.0
    motion = np.zeros((*v.shape, 7))
    motion[..., :3] = axes * np.where(slides, v, 0.0)[..., None]
    motion[..., 3:6] = axes * np.sin(half)[..., None]
    motion[..., 6] = np.cos(half)
    return compose(np.broadcast_to(origins, motion.shape), motion)
