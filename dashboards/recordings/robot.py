"""The robot model in a recording: URDF visual geometry (logged once per file, from a per-process
cache) and joint transforms per step through rerun's named transform frames.

The URDF's meshes are `package://` URIs; rerun resolves them through ROS_PACKAGE_PATH, which is
set to the posture's `package_root` while the model is loaded. Collision geometry is dropped (it
doubles the file size and the viewer hides it anyway). Each visual mesh is logged simplified
(`dashboards.recordings.meshes`: ~160 triangles a link, indexed, with normals), and the links
that no driven joint separates are merged into one mesh per rigid body (an entity per body, not
per visual): tens of kB of robot per file instead of 1.4 MB. The
model's root link is attached to the `/world` entity frame so that `/world` is the robot's
base frame (`RobotPosture.root_link`).
"""

from __future__ import annotations

import functools
import os
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.urdf as rru
from numpy.typing import NDArray

from dashboards.recordings import columns as C
from dashboards.recordings.layout import ROBOT_JOINTS, TIMELINE_MOTION, TIMELINE_STEP, WORLD
from dashboards.recordings.meshes import SimpleMesh, read_stl, simplify
from dashboards.recordings.scene import RobotPosture, StepTable
from pbd_model.errors import ValidationError
from pbd_model.geometry import compose, from_xyz_rpy, identity, invert, quat_to_matrix, transform_points

__all__ = [
    "MOTION_SAMPLES_PER_STEP",
    "MOTION_SECONDS_PER_STEP",
    "joint_path",
    "joint_transforms",
    "log_robot",
    "model_digest",
    "ros_package_root",
]

MOTION_SAMPLES_PER_STEP: Final = 4  # samples of the joint path between two ticks (each costs file bytes)
MOTION_SECONDS_PER_STEP: Final = 2.0  # [s] nominal time per step on `motion` (not the robot's timing)

_PACKAGE_URI = re.compile(r'filename="package://([^/"]+)/([^"]+)"')

_ENV_LOCK = threading.Lock()
_URDF_PREFIX = WORLD.strip("/")  # URDF entities land under /world/<robot name>/...


def ros_package_root(urdf_path: str | os.PathLike[str]) -> Path:
    """The folder holding the packages the URDF's `package://NAME/...` URIs name: the nearest
    ancestor of the URDF that contains a folder NAME (the URDF's own folder when it has none).
    Looked up once per URDF path and process (every recording's posture asks)."""
    return _package_root(str(Path(urdf_path).resolve()))


@functools.lru_cache(maxsize=16)
def _package_root(urdf_path: str) -> Path:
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


@functools.lru_cache(maxsize=16)
def model_digest(urdf_path: str, package_root: str) -> bytes:
    """A digest of what a recording draws of the robot model: the URDF's bytes and those of every
    mesh it names under `package_root` (not their paths: a checkout elsewhere has the same
    digest). Computed once per process and model."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    text = Path(urdf_path).read_bytes()
    h.update(text)
    for m in sorted({m.groups() for m in _PACKAGE_URI.finditer(text.decode("utf-8"))}):
        mesh = Path(package_root) / m[0] / m[1]
        h.update("/".join(m).encode())
        h.update(mesh.read_bytes() if mesh.is_file() else b"(missing)")
    return h.digest()


_BLOB: Final = "Asset3D:blob"


@dataclass(frozen=True, slots=True)
class _Visual:
    """One visual mesh of the URDF: its link, T_link_visual (7,), the simplified mesh, RGBA."""

    link: str
    T_link_visual: NDArray[np.float64]
    mesh: SimpleMesh
    rgba: int


def _bytes_of(array: Any) -> bytes:
    """The bytes of a uint8 Arrow array (its data buffer from its offset; no pandas, which
    pyarrow's `to_numpy` imports)."""
    data = array.buffers()[1]
    return bytes(memoryview(data)[array.offset : array.offset + len(array)]) if data is not None else b""


def _visuals(chunks: list[rr.chunk.Chunk]) -> tuple[_Visual, ...]:
    """The STL visuals among rerun's URDF chunks (an entity's frame, origin and mesh bytes come
    in separate chunks); other geometry (the PR2's 1 cm footprint box) is left out."""
    by_entity: dict[str, dict[str, Any]] = {}  # entity -> component -> Arrow value (untyped)
    for chunk in chunks:
        if "/visual_geometries/" not in chunk.entity_path:
            continue
        batch = chunk.to_record_batch()
        if not batch.num_rows:
            continue
        parts = by_entity.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name == _BLOB:  # the mesh file's bytes, taken from Arrow's buffer (not as ints)
                value = batch.column(name)[0]
                parts[name] = [_bytes_of(value.values[0].values)] if value.is_valid else None
            elif name != "rerun.controls.RowId":
                parts[name] = batch.column(name)[0].as_py()
    out = []
    for parts in by_entity.values():
        blob, media = parts.get(_BLOB), parts.get("Asset3D:media_type")
        if not blob or (media and media != ["model/stl"]):
            continue
        t = (parts.get("InstancePoses3D:translations") or [[0.0, 0.0, 0.0]])[0]
        q = (parts.get("InstancePoses3D:quaternions") or [[0.0, 0.0, 0.0, 1.0]])[0]
        albedo = parts.get("Asset3D:albedo_factor") or [0xB0B0B0FF]
        mesh = simplify(*read_stl(bytes(blob[0])))
        frame = parts["CoordinateFrame:frame"][0]
        out.append(_Visual(str(frame), np.array([*t, *q], dtype=np.float64), mesh, int(albedo[0])))
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _model(urdf_path: str, package_root: str) -> tuple[rru.UrdfTree, tuple[_Visual, ...]]:
    """The parsed URDF and its simplified visual meshes, loaded once per process.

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
            loaded = tree.stream().drop(content=f"{WORLD}/{tree.name}/collision_geometries/**").to_chunks()
        finally:
            if before is None:
                os.environ.pop("ROS_PACKAGE_PATH", None)
            else:
                os.environ["ROS_PACKAGE_PATH"] = before
    return tree, _visuals(list(loaded))


@dataclass(frozen=True, slots=True)
class _Bodies:
    """The robot as rigid bodies for a set of driven joints: every link joined to its parent by
    a joint that is not driven (fixed, or left at 0) belongs to its parent's body, named after
    the body's first link. `meshes`: body -> its visuals merged in the body frame; `mount`:
    driven joint -> (parent body, T_body_parentlink)."""

    meshes: tuple[tuple[str, SimpleMesh, NDArray[np.uint32]], ...]
    mount: dict[str, tuple[str, NDArray[np.float64]]]


@functools.lru_cache(maxsize=16)
def _bodies(urdf_path: str, package_root: str, driven: frozenset[str]) -> _Bodies:
    """One mesh per rigid body: a recording then holds a few dozen entities for the robot, not
    one per visual (each entity costs a chunk, ~1.5 kB of schema in an .rrd)."""
    tree, visuals = _model(urdf_path, package_root)
    by_child = {j.child_link: j for j in tree.joints()}
    root = tree.root_link().name
    found: dict[str, tuple[str, NDArray[np.float64]]] = {}

    def body_of(link: str) -> tuple[str, NDArray[np.float64]]:
        """(body, T_body_link) through the joint origins at value 0."""
        if link in found:
            return found[link]
        joint = by_child.get(link)
        if link == root or joint is None or joint.name in driven:
            out = (link, identity())
        else:
            body, T_body_parent = body_of(joint.parent_link)
            origin = from_xyz_rpy(np.array([*joint.origin_xyz, *joint.origin_rpy]))
            out = (body, compose(T_body_parent, origin))
        found[link] = out
        return out

    parts: dict[str, list[tuple[NDArray, NDArray, NDArray, NDArray]]] = {}
    for v in visuals:
        body, T_body_link = body_of(v.link)
        T = compose(T_body_link, v.T_link_visual)
        pos = transform_points(T, v.mesh.positions.astype(np.float64))
        nrm = np.einsum("ij,nj->ni", quat_to_matrix(T[3:]), v.mesh.normals.astype(np.float64))
        colors = np.full(len(pos), v.rgba, dtype=np.uint32)
        parts.setdefault(body, []).append((pos, v.mesh.triangles.astype(np.int64), nrm, colors))
    meshes = []
    for body, items in sorted(parts.items()):
        offsets = np.cumsum([0, *(len(p) for p, _, _, _ in items[:-1])])
        mesh = SimpleMesh(
            np.vstack([p for p, _, _, _ in items]).astype(np.float32),
            np.vstack([t + o for (_, t, _, _), o in zip(items, offsets, strict=True)]).astype(np.uint32),
            np.vstack([n for _, _, n, _ in items]).astype(np.float32),
        )
        meshes.append((body, mesh, np.concatenate([c for _, _, _, c in items])))
    mount = {j.name: body_of(j.parent_link) for j in tree.joints() if j.name in driven}
    return _Bodies(tuple(meshes), mount)


@functools.lru_cache(maxsize=16)
def _mesh_chunks(urdf_path: str, package_root: str, driven: frozenset[str]) -> tuple[rr.chunk.Chunk, ...]:
    """The static chunks of the robot's body meshes (`_bodies`), built once per process and
    sent to every recording (`rr.send_chunks`: a chunk takes the identity of the recording it
    is sent to), so a file costs no mesh conversion: the same rows as logging
    `rr.Mesh3D(...)` and `rr.CoordinateFrame(frame=body)` statically on each body's entity."""
    tree, _visuals = _model(urdf_path, package_root)
    out = []
    for body, mesh, colors in _bodies(urdf_path, package_root, driven).meshes:
        parts = (
            rr.Mesh3D.columns(vertex_positions=mesh.positions).partition([len(mesh.positions)]),
            rr.Mesh3D.columns(triangle_indices=mesh.triangles).partition([len(mesh.triangles)]),
            rr.Mesh3D.columns(vertex_normals=mesh.normals).partition([len(mesh.normals)]),
            rr.Mesh3D.columns(vertex_colors=colors).partition([len(colors)]),
            rr.CoordinateFrame.columns(frame=[body]),
        )
        out.append(
            rr.chunk.Chunk.from_columns(
                f"{WORLD}/{tree.name}/visual_geometries/{body}",
                indexes=[],
                columns=[c for p in parts for c in p],
            )
        )
    return tuple(out)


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


_JOINTS: dict[int, dict[str, rru.UrdfJoint]] = {}


def _joint(tree: rru.UrdfTree, name: str) -> rru.UrdfJoint | None:
    """`tree.get_joint_by_name(name)` from a dict built once per tree (rerun's lookup walks the
    joint list: ~90 lookups a recording)."""
    table = _JOINTS.get(id(tree))
    if table is None:
        table = _JOINTS[id(tree)] = {j.name: j for j in tree.joints()}  # trees live in _model's cache
    return table.get(name)


@functools.lru_cache(maxsize=64)
def _gripper_mimics_of(
    urdf_path: str, package_root: str, driver: str
) -> tuple[tuple[str, float, float], ...]:
    """`_gripper_mimics` of the model's tree, computed once per process and driver joint."""
    tree, _visuals = _model(urdf_path, package_root)
    return tuple(_gripper_mimics(tree, driver))


def _gripper_mimics(tree: rru.UrdfTree, driver: str) -> list[tuple[str, float, float]]:
    """The mimics of `driver` that a recording animates: those hanging off a link that no joint
    of the gripper moves. A mimic on a moved link (the PR2's fingertips, on the fingers) is left
    at 0, so its link rides on its parent's body: 4 bodies fewer for the PR2, ~11 kB of every
    file (each body is a chunk, ~2.7 kB with its schema), for fingertips that turn with their
    fingers instead of staying parallel."""
    mimics = _mimics(tree, driver)
    moved = {j.child_link for name in (driver, *(m[0] for m in mimics))
             if (j := _joint(tree, name)) is not None}
    return [m for m in mimics
            if (j := _joint(tree, m[0])) is None or j.parent_link not in moved]


def log_robot(rec: rr.RecordingStream, posture: RobotPosture, steps: StepTable) -> str:
    """Log the model once (static), its joints at each tick of `step`, and the joint path between
    ticks on the `motion` duration timeline; return the model's name.

    Joint values are drawn as given (no clamping to limits): the kinematics engine owns limits.
    Gripper driver joints open/close with `steps.gripper_open`; their mimic joints follow the
    URDF's `<mimic>` multiplier and offset.

    Raises:
        ValidationError: a joint name that the URDF does not have, or a missing URDF.
    """
    tree, _visuals = _model(posture.urdf_path, posture.package_root)
    mount = _mount(posture.urdf_path, posture.package_root, posture.root_link)
    rec.log(f"{WORLD}/robot_mount", mount, static=True)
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
        for name, mult, offset in _gripper_mimics_of(posture.urdf_path, posture.package_root, driver):
            columns[name] = mult * value + offset
    unknown = [name for name in columns if _joint(tree, name) is None]
    if unknown:
        raise ValidationError.from_problems(
            "robot posture", [("joint_names", unknown, f"not joints of the URDF {tree.name!r}")]
        )
    names = list(columns)
    joints = [j for name in names if (j := _joint(tree, name)) is not None]  # all (checked above)
    bodies = _bodies(posture.urdf_path, posture.package_root, frozenset(names))
    rr.send_chunks(_mesh_chunks(posture.urdf_path, posture.package_root, frozenset(names)), recording=rec)
    mounts = [bodies.mount[name] for name in names]
    values = np.stack([columns[name] for name in names], axis=1)  # (n, J)
    gripper_names = {
        g for _arm, d in posture.gripper_joints
        for g in (d, *(m[0] for m in _gripper_mimics_of(posture.urdf_path, posture.package_root, d)))
    }
    gripper = np.array([name in gripper_names for name in names], dtype=bool)
    path = joint_path(joints, values, gripper)
    # The transforms of both timelines in one numpy pass (each row's arithmetic is the same).
    T_body_parent = np.array([T for _, T in mounts]).reshape(len(joints), 7)
    T = compose(T_body_parent, joint_transforms(joints, np.concatenate([values, path])))  # T_body_child
    dt = MOTION_SECONDS_PER_STEP / MOTION_SAMPLES_PER_STEP
    _send_joints(rec, joints, mounts, values, T[:n], lambda k: rr.TimeColumn(TIMELINE_STEP, sequence=k))
    _send_joints(
        rec, joints, mounts, path, T[n:], lambda k: rr.TimeColumn(TIMELINE_MOTION, duration=k * dt)
    )
    return tree.name


@functools.lru_cache(maxsize=16)
def _mount(urdf_path: str, package_root: str, root_link: str) -> rr.Transform3D:
    """The static transform attaching the URDF's root link to the `/world` frame so that `/world`
    is `root_link`'s frame (built once per process: an archetype's conversion is most of a small
    log call's cost)."""
    tree, _visuals = _model(urdf_path, package_root)
    T_base_root = invert(_T_root_link(tree, root_link))
    return rr.Transform3D(
        translation=T_base_root[:3],
        quaternion=rr.Quaternion(xyzw=T_base_root[3:]),
        parent_frame=f"tf#{WORLD}",
        child_frame=tree.root_link().name,
    )


def _send_joints(
    rec: rr.RecordingStream,
    joints: list[rru.UrdfJoint],
    mounts: list[tuple[str, NDArray[np.float64]]],
    values: NDArray,
    T: NDArray[np.float64],
    index: Callable[[NDArray[np.intp]], rr.TimeColumn],
) -> None:
    """One entity, one row per (sample, joint) where the joint moved: rerun resolves named-frame
    transforms per child frame. A joint's parent frame is the body holding its parent link
    (`mounts`: (body, T_body_parentlink) per joint); `T` (n, J, 7) is T_body_child of each joint
    at each sample of `values`. `index` maps sample numbers to the time column."""
    values = np.asarray(values, dtype=np.float64)
    # A joint's row is sent only where its value changes (and at the first sample): the viewer
    # holds the latest value, so a still joint costs one row, not one per sample (most of a
    # file's bytes before).
    keep = np.ones(values.shape, dtype=bool)
    keep[1:] = np.abs(np.diff(values, axis=0)) > 0.0
    rows, cols = np.nonzero(keep)  # row-major: sample order, joints in order within a sample
    take = pa.array(cols.astype(np.int32))  # the joint of each row: names gathered in Arrow
    parents = C.strings([body for body, _ in mounts]).take(take)
    children = C.strings([j.child_link for j in joints]).take(take)
    rec.send_columns(
        ROBOT_JOINTS,
        indexes=[index(rows)],
        columns=[
            C.arrow_column(rr.Transform3D, "translation", C.vectors(T[rows, cols, :3])),
            C.arrow_column(rr.Transform3D, "quaternion", C.vectors(T[rows, cols, 3:])),
            C.arrow_column(rr.Transform3D, "child_frame", children),
            C.arrow_column(rr.Transform3D, "parent_frame", parents),
        ],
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
    continuous = _joint_statics(joints)[5]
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


_STATICS: dict[tuple[int, ...], tuple] = {}


def _joint_statics(joints: list[rru.UrdfJoint]) -> tuple:
    """(joints, origins (J, 7), unit axes (J, 3), rotates, slides, continuous) of a joint list,
    read from the URDF objects once per list (the same joint objects every recording: `_joint`;
    the entry holds them, so their ids stay theirs)."""
    key = tuple(map(id, joints))
    got = _STATICS.get(key)
    if got is None:
        origins = from_xyz_rpy(np.array([[*j.origin_xyz, *j.origin_rpy] for j in joints]))  # (J, 7)
        axes = np.array([j.axis for j in joints], dtype=np.float64)
        axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
        kind = np.array([j.joint_type for j in joints])
        if len(_STATICS) >= 64:  # (callers passing fresh joint objects each time: tests)
            _STATICS.clear()
        got = _STATICS[key] = (
            list(joints), origins, axes, np.isin(kind, ("revolute", "continuous")), kind == "prismatic",
            kind == "continuous",
        )
        for a in got[1:]:
            a.flags.writeable = False
    return got


def joint_transforms(joints: list[rru.UrdfJoint], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, J, 7) T_parent_child of J URDF joints at n values each: origin * motion, in numpy.

    Revolute and continuous joints rotate about their axis by the value [rad]; prismatic joints
    translate along it [m]; fixed joints ignore the value. Values are not clamped to limits.
    """
    _joints, origins, axes, rotates, slides, _continuous = _joint_statics(joints)
    v = np.asarray(values, dtype=np.float64)
    half = np.where(rotates, v, 0.0) / 2.0
    motion = np.zeros((*v.shape, 7))
    motion[..., :3] = axes * np.where(slides, v, 0.0)[..., None]
    motion[..., 3:6] = axes * np.sin(half)[..., None]
    motion[..., 6] = np.cos(half)
    return compose(np.broadcast_to(origins, motion.shape), motion)
