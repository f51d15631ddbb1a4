"""Build a rerun recording (`.rrd`) of one demonstration, crowd fix or execution.

Static geometry (table, landmarks, robot meshes, styles) is logged once; everything that varies
(steps per edit, the current step, joints, the step list, the unreachable count) goes through
columnar `send_columns` calls, one per entity, never a Python loop over poses. The layout of
entities and timelines is in `dashboards.recordings.layout`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import os
import uuid
from collections import deque
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Final

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings
from numpy.typing import NDArray

from dashboards.recordings import columns as C
from dashboards.recordings import layout as L
from dashboards.recordings import style as S
from dashboards.recordings.robot import log_robot, model_digest
from dashboards.recordings.scene import ARMS, RecordingScene, TableSurface
from pbd_model.errors import ValidationError
from pbd_model.geometry import quat_to_matrix, transform_points

__all__ = [
    "APPLICATION_ID",
    "blueprint_for",
    "default_eye",
    "log_scene",
    "recording_uuid",
    "scene_fingerprint",
    "write_recording",
    "write_recordings",
]

APPLICATION_ID: Final = "crowd_pbd"
# The version of what this module writes for a scene: bump it with any change to a file's
# content or blueprint, so that `scene_fingerprint` changes and kept files are rewritten.
WRITER_VERSION: Final = 2  # 2: fewer chunks (styles in rows, one pose entity, 3D-only blueprint)
_PARTIAL_SUFFIX: Final = ".partial"  # temp file beside the target, never matched by *.rrd

# Gripper outline in the step's (end-effector) frame [m]: x forward, fingers along +-y.
_PALM_X_M: Final = 0.08
_TIP_X_M: Final = 0.16
_FINGER_OPEN_Y_M: Final = 0.04
_FINGER_CLOSED_Y_M: Final = 0.012


def recording_uuid(recording_id: str) -> str:
    """The rerun recording id of a crowd-pbd recording: a UUID5 of its id (stable across runs)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"crowd-pbd:recording:{recording_id}"))


def _feed(h: hashlib.blake2b, value: object) -> None:
    """Feed `value` (scene dataclasses, arrays, tuples, plain values) into `h`, unambiguously."""
    if isinstance(value, np.ndarray):
        h.update(f"a{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"d{type(value).__name__}".encode())
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            if f.name in ("urdf_path", "package_root"):
                continue  # the model's content, not its location (fed by scene_fingerprint)
            _feed(h, getattr(value, f.name))
    elif isinstance(value, (tuple, list)):
        h.update(f"t{len(value)}".encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, enum.Enum):
        _feed(h, value.value)
    elif value is None or isinstance(value, (str, int, float, bool, np.generic)):
        h.update(f"v{type(value).__name__}:{value!r};".encode())
    else:
        raise TypeError(f"scene_fingerprint: cannot fingerprint a {type(value).__name__}")


def scene_fingerprint(scene: RecordingScene) -> str:
    """A digest of everything the file of `scene` depends on: the scene (the builder's whole
    input), `WRITER_VERSION`, rerun's version and the robot model's files (`model_digest`). Two
    scenes with one fingerprint are written as files of equal `content()`, so a file whose
    fingerprint is unchanged need not be written again."""
    h = hashlib.blake2b(digest_size=16)
    h.update(f"crowd-pbd recording v{WRITER_VERSION} rerun {rr.__version__};".encode())
    _feed(h, scene)
    if scene.robot is not None:
        h.update(model_digest(scene.robot.urdf_path, scene.robot.package_root))
    return h.hexdigest()


# The default camera stands behind the robot and above its head, looking over its shoulders at
# the table centre: the view the demonstrator and the crowd GUI had (x forward, z up).
CAMERA_BEHIND_M: Final = 1.1  # [m] behind the robot base, along -x
CAMERA_HEIGHT_ABOVE_TABLE_M: Final = 0.9  # [m]


def default_eye(scene: RecordingScene) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(camera position, look target) in the base frame [m]: the target is the table top's
    centre, the camera `CAMERA_BEHIND_M` behind the robot base (x < 0) and
    `CAMERA_HEIGHT_ABOVE_TABLE_M` above the table top."""
    table = scene.table or TableSurface.under(scene.landmarks, scene.steps)
    target = np.asarray(table.pose_base[:3], dtype=np.float64) + np.array([0.0, 0.0, table.size_m[2] / 2.0])
    eye = np.array([-CAMERA_BEHIND_M, 0.0, target[2] + CAMERA_HEIGHT_ABOVE_TABLE_M])
    return eye, target


def blueprint_for(scene: RecordingScene) -> rrb.Blueprint:
    """The 3D view of `/world` with its camera from the robot's side (`default_eye`), and the
    time panel on the recording's main timeline (`edit` for a fix, else `step`); the viewer adds
    its own views of the step list (text) and the unreachable-steps series beside it
    (`auto_views`). Spelling those two views and their containers out cost ~8 kB of every file
    (rerun frames each blueprint row with its schema), ~5 MB of the 2014 study's recordings."""
    timeline = L.TIMELINE_EDIT if scene.edits is not None else L.TIMELINE_STEP
    eye, target = default_eye(scene)
    return rrb.Blueprint(
        rrb.Spatial3DView(
            origin=L.WORLD,
            name=scene.title,
            eye_controls=rrb.EyeControls3D(
                position=eye.tolist(), look_target=target.tolist(), eye_up=[0.0, 0.0, 1.0]
            ),
        ),
        rrb.TimePanel(timeline=timeline),
        auto_views=True,
        collapse_panels=False,
    )


def write_recording(scene: RecordingScene, path: str | os.PathLike[str]) -> Path:
    """Write `scene` to `path` (an `.rrd`), atomically: a complete file or none.

    The file is written beside the target with a `.partial` suffix, fsynced and renamed into
    place (and the folder fsynced), so a reader (or the asset's index) never sees a torn
    recording, even after a crash. It has no footer (the chunk manifest for random access): in
    a recording of a few hundred kB the manifest was half the bytes, and the viewer reads such a
    file whole anyway.

    Returns:
        The path written.
    """
    write_recordings([scene], [path])
    return Path(path)


def _partial(path: Path) -> Path:
    return path.with_name(path.name + _PARTIAL_SUFFIX)


def _write_partial(scene: RecordingScene, tmp: Path) -> int:
    """Write `scene` to `tmp` (no fsync); its size in bytes."""
    tmp.parent.mkdir(parents=True, exist_ok=True)
    # No automatic properties (the write's start time: ~1 kB a file, not content); the name and
    # the crowd_pbd property are sent by `log_scene`.
    rec = rr.RecordingStream(
        APPLICATION_ID, recording_id=recording_uuid(scene.recording_id), send_properties=False
    )
    blueprint = _blueprint_stream(blueprint_for(scene))
    try:
        # `rec.save(tmp, default_blueprint=...)` less its leak (below): the blueprint's stream
        # is made here so that it can be disconnected with the recording's.
        rerun_bindings.save(path=str(tmp), default_blueprint=blueprint.memory_recording().storage,
                            recording=rec.to_native(), write_footer=False)
        log_scene(rec, scene)
        rec.flush()
    finally:
        rec.disconnect()
        blueprint.disconnect()
        del rec, blueprint
        _release_dropped_streams()
    return tmp.stat().st_size


def _blueprint_stream(blueprint: rrb.Blueprint) -> rr.RecordingStream:
    """A blueprint stream holding `blueprint`: what rerun's `save(default_blueprint=...)` builds
    (`rerun.blueprint.api.create_in_memory_blueprint`), kept so that it can be disconnected."""
    stream = rr.RecordingStream._from_native(  # rerun's own constructor path
        rerun_bindings.new_blueprint(application_id=APPLICATION_ID, make_default=False,
                                     make_thread_default=False, default_enabled=True)
    )
    stream.set_time("blueprint", sequence=0)
    blueprint._log_to_stream(stream)  # as rerun's save does
    return stream


def _release_dropped_streams() -> None:
    """Stop the threads of the recording streams no Python object refers to any more.

    rerun keeps every stream alive on its Rust side after Python drops it, and its two threads
    (`RecordingStream`, `ChunkBatcher`) keep running (rerun-io/rerun#2116); `save` with a
    default blueprint makes a second stream that nothing can disconnect. A process writing many
    files (a materialize: 672; a server's simulated executions, without bound) gathered four
    threads and two streams' buffers per file. `rr.init` releases disconnected orphans with this
    binding; streams still referred to are not touched.
    """
    rerun_bindings.flush_and_cleanup_orphaned_recordings()


def _write_batch(args: tuple[list[RecordingScene], list[str]]) -> list[int]:
    scenes, tmps = args
    return [_write_partial(s, Path(t)) for s, t in zip(scenes, tmps, strict=True)]


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# Files a task of the writer process writes: small enough that the two processes finish
# within ~one task of each other, big enough that a task's pickling and round trip are noise.
_BATCH_FILES: Final = 8


def _write_parallel(scenes: Sequence[RecordingScene], tmps: list[Path], workers: int) -> list[int]:
    """Write `scenes` to `tmps` in this process and `workers - 1` spawned ones, which take
    batches of `_BATCH_FILES` from one queue (this process starts at once; a spawned one first
    imports rerun and builds its caches, ~2 s), so neither idles while the other has a tail."""

    batches = deque(range(0, len(scenes), _BATCH_FILES))
    sizes: list[int] = [0] * len(scenes)

    def task(i: int) -> tuple[list[RecordingScene], list[str]]:
        j = i + _BATCH_FILES
        return list(scenes[i:j]), [str(t) for t in tmps[i:j]]

    with ProcessPoolExecutor(max_workers=workers - 1, mp_context=get_context("spawn")) as ex:
        inflight: dict = {}

        def collect(done) -> None:
            for f in done:
                i = inflight.pop(f)
                got = f.result()
                sizes[i : i + len(got)] = got

        while batches or inflight:
            while batches and len(inflight) < 2 * (workers - 1):  # a queued task each: no idle gap
                i = batches.pop()  # the spawned ones take from the end, this process from the front
                inflight[ex.submit(_write_batch, task(i))] = i
            if batches:
                i = batches.popleft()
                got = _write_batch(task(i))
                sizes[i : i + len(got)] = got
                collect([f for f in inflight if f.done()])
            else:
                collect(wait(inflight, return_when=FIRST_COMPLETED).done)
    return sizes


def write_recordings(
    scenes: Sequence[RecordingScene],
    paths: Sequence[str | os.PathLike[str]],
    workers: int = 1,
) -> list[int]:
    """Write each scene to its path, all or nothing: every file is written beside its target
    (`.partial`), then each is fsynced, then all are renamed into place and their folders
    fsynced once each. After a crash a path holds its previous file or the new complete one
    (never a torn one); on an error no target is touched and the partial files go. (One fsync
    pass after writing, not one per file between writes: the writers never wait on the disk.)

    `workers` > 1 writes in this process and `workers - 1` spawned ones (they import only this
    package, rerun and numpy), which share the list batch by batch.

    Returns:
        The size in bytes of each file, in order.
    """
    if len(scenes) != len(paths):
        raise ValidationError(f"write_recordings: {len(scenes)} scenes but {len(paths)} paths")
    targets = [Path(p) for p in paths]
    tmps = [_partial(p) for p in targets]
    try:
        if workers <= 1 or len(scenes) <= _BATCH_FILES:
            sizes = [_write_partial(s, t) for s, t in zip(scenes, tmps, strict=True)]
        else:
            sizes = _write_parallel(scenes, tmps, workers)
        for t in tmps:
            _fsync(t)
    except BaseException:
        for t in tmps:
            t.unlink(missing_ok=True)
        raise
    try:
        for t, p in zip(tmps, targets, strict=True):
            os.replace(t, p)
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)  # (none left unless a rename failed)
    for folder in dict.fromkeys(p.parent for p in targets):
        _fsync(folder)
    return sizes


def log_scene(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    """Log every part of `scene` into `rec` (any sink: file, memory, viewer)."""
    rec.send_recording_name(f"{scene.kind} {scene.recording_id}")
    rec.send_property(
        "crowd_pbd",
        rr.AnyValues(
            recording_id=scene.recording_id,
            kind=scene.kind,
            simulated=scene.simulated,
            n_steps=len(scene.steps),
            n_edits=0 if scene.edits is None else len(scene.edits) - 1,
            outcome=scene.outcome or "not judged",
        ),
    )
    rec.log(L.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_table(rec, scene.table or TableSurface.under(scene.landmarks, scene.steps))
    _log_landmarks(rec, scene)
    _log_steps(rec, scene)
    _log_current_step(rec, scene)
    _log_step_list(rec, scene)
    _log_unreachable_series(rec, scene)
    if scene.robot is not None and len(scene.steps):
        log_robot(rec, scene.robot, scene.steps)


# --------------------------------------------------------------------------- static geometry


def _log_table(rec: rr.RecordingStream, table: TableSurface) -> None:
    rec.log(
        L.TABLE,
        rr.Boxes3D(
            centers=[table.pose_base[:3]],
            half_sizes=[table.size_m / 2.0],
            quaternions=[rr.Quaternion(xyzw=table.pose_base[3:])],
            colors=[S.TABLE_DARK_GREY],
            fill_mode="solid",
        ),
        static=True,
    )


def _log_landmarks(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    lm = scene.landmarks
    if not len(lm):
        return
    rec.log(
        L.LANDMARKS,
        rr.Boxes3D(
            centers=lm.poses_base[:, :3],
            half_sizes=lm.dims_m / 2.0,
            quaternions=lm.poses_base[:, 3:],
            colors=[S.LANDMARK_GREEN] * len(lm),
            fill_mode="solid",
            labels=list(lm.names),
            show_labels=False,
        ),
        static=True,
    )


# --------------------------------------------------------------------------- steps


def _step_rows(scene: RecordingScene) -> tuple[list[rr.TimeColumn], NDArray, NDArray, NDArray]:
    """Index columns, the (R, N, 7) poses, (R, N) reachability and (R, N) landmark index of each
    logged row.

    Row 0 on `step` is the demonstration as executed; with edits, rows on `edit` and
    `worker_clock` follow the session. (Timelines are separate: `step` never sees edit rows.)
    """
    return (
        [rr.TimeColumn(L.TIMELINE_STEP, sequence=[0])],
        scene.steps.poses_base[None],
        scene.steps.reachable[None],
        scene.steps.landmark_index[None],
    )


def _edit_rows(scene: RecordingScene) -> tuple[list[rr.TimeColumn], NDArray, NDArray, NDArray] | None:
    e = scene.edits
    if e is None:
        return None
    return (
        [
            rr.TimeColumn(L.TIMELINE_EDIT, sequence=np.arange(len(e))),
            rr.TimeColumn(L.TIMELINE_WORKER_CLOCK, duration=e.clock_s),
        ],
        e.poses_base,
        e.reachable,
        _edit_landmarks(scene),
    )


def _edit_landmarks(scene: RecordingScene) -> NDArray[np.int64]:
    """(E+1, N) landmark index of every step after each edit."""
    e = scene.edits
    if e is None:
        return scene.steps.landmark_index[None]
    if e.landmark_index is not None:
        return e.landmark_index
    return np.broadcast_to(scene.steps.landmark_index, e.reachable.shape)


def _strips_column(points: NDArray, lengths: Sequence[int] | NDArray) -> rr.ComponentColumn:
    """`LineStrips3D:strips` of M strips of k points each ((M, k, 3) [m]), partitioned into rows
    of `lengths` strips."""
    return C.arrow_column(rr.LineStrips3D, "strips", C.strips(points), lengths)


def _gripper_outline(poses: NDArray, gripper_open: NDArray) -> NDArray:
    """(..., 7, 3) gripper outline points in the base frame for poses (..., 7)."""
    y = np.where(gripper_open, _FINGER_OPEN_Y_M, _FINGER_CLOSED_Y_M)[..., None]
    zeros = np.zeros_like(y)
    xs = np.array([_TIP_X_M, _PALM_X_M, _PALM_X_M, 0.0, _PALM_X_M, _PALM_X_M, _TIP_X_M])
    ys = np.concatenate([y, y, zeros, zeros, zeros, -y, -y], axis=-1)
    local = np.stack([np.broadcast_to(xs, ys.shape), ys, np.zeros_like(ys)], axis=-1)
    return transform_points(poses[..., None, :], local)


_AXIS_RGBA: Final = np.array([[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]], np.uint8)  # x, y, z


@functools.lru_cache(maxsize=256)
def _axis_colours(steps: int) -> pa.Array:
    """The x, y, z axis colours of `steps` step frames, packed (built once per count)."""
    return C.rgba32(np.tile(_AXIS_RGBA, (steps, 1)))


def _log_steps(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    steps = scene.steps
    rows = [_step_rows(scene)]
    edit_rows = _edit_rows(scene)
    if edit_rows is not None:
        rows.append(edit_rows)
    lm_centres = scene.landmarks.poses_base[:, :3]
    # The geometry of both arms and every set of rows in one numpy pass (sliced below).
    every = np.concatenate([poses_all for _i, poses_all, _r, _l in rows])  # (R_all, N, 7)
    cuts = np.cumsum([poses_all.shape[0] for _i, poses_all, _r, _l in rows])[:-1]
    geometry = list(
        zip(
            np.split(quat_to_matrix(every[..., 3:]).swapaxes(-1, -2) * S.AXIS_LENGTH_M, cuts),  # x, y, z axes
            np.split(_gripper_outline(every, np.broadcast_to(steps.gripper_open, every.shape[:2])), cuts),
            strict=True,
        )
    )
    for arm in ARMS:
        mask = steps.arm_mask(arm)
        n = int(mask.sum())
        if n == 0:
            continue
        labels = [lab for lab, m in zip(steps.labels, mask, strict=True) if m]
        # Styles that never change ride in each row (a static row would be a chunk of its own:
        # ~0.8 kB of the file each, for a few bytes).
        for (indexes, poses_all, reach_all, lm_all), (axes_all, outline_all) in zip(
            rows, geometry, strict=True
        ):
            poses = poses_all[:, mask]  # (R, n, 7)
            reach = reach_all[:, mask]  # (R, n)
            r = poses.shape[0]
            pos = poses[..., :3]
            colours = S.step_colours(arm, reach)  # (R, n, 4)
            rgba = C.rgba32(colours)
            axes = axes_all[:, mask]
            outline = outline_all[:, mask]  # (R, n, 7, 3)
            # Markers, axes and grippers: three archetypes of one entity, one chunk a timeline.
            rec.send_columns(
                L.step_entity(arm, "markers"),
                indexes=indexes,
                columns=[
                    C.arrow_column(rr.Points3D, "positions", C.vectors(pos.reshape(-1, 3)), [n] * r),
                    C.arrow_column(rr.Points3D, "colors", rgba, [n] * r),
                    C.arrow_column(rr.Points3D, "labels", C.strings(labels * r), [n] * r),
                    C.per_row(rr.Points3D, "radii", S.STEP_RADIUS_M, r),
                    C.per_row(rr.Points3D, "show_labels", True, r),
                    C.arrow_column(
                        rr.Arrows3D, "vectors", C.vectors(axes.reshape(-1, 3)), [3 * n] * r
                    ),
                    C.arrow_column(
                        rr.Arrows3D, "origins", C.vectors(np.repeat(pos.reshape(-1, 3), 3, axis=0)),
                        [3 * n] * r,
                    ),
                    C.arrow_column(rr.Arrows3D, "colors", _axis_colours(r * n), [3 * n] * r),
                    C.per_row(rr.Arrows3D, "radii", S.AXIS_RADIUS_M, r),
                    _strips_column(outline.reshape(-1, 7, 3), [n] * r),
                    C.arrow_column(rr.LineStrips3D, "colors", rgba, [n] * r),
                    C.per_row(rr.LineStrips3D, "radii", S.AXIS_RADIUS_M, r),
                ],
            )
            rec.send_columns(
                L.step_entity(arm, "path"),
                indexes=indexes,
                columns=[
                    _strips_column(pos, [1] * r),
                    C.per_row(rr.LineStrips3D, "colors", S.PATH_GREY, r),
                    C.per_row(rr.LineStrips3D, "radii", S.PATH_RADIUS_M, r),
                ],
            )
            rel = lm_all[:, mask]  # (R, n)
            rel_mask = rel >= 0
            if rel_mask.any():
                # Row-major selection keeps each row's links together; rows may differ in count.
                links = np.stack([pos[rel_mask], lm_centres[rel[rel_mask]]], axis=1)  # (M, 2, 3)
                rec.send_columns(
                    L.step_entity(arm, "landmark_links"),
                    indexes=indexes,
                    columns=[
                        _strips_column(links, rel_mask.sum(axis=1)),
                        C.per_row(rr.LineStrips3D, "colors", S.LANDMARK_LINK_GREEN, r),
                        C.per_row(rr.LineStrips3D, "radii", S.LANDMARK_LINK_RADIUS_M, r),
                    ],
                )


def _log_current_step(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    """At tick k of `step`, a white point on each arm's step k (both arms move together)."""
    steps = scene.steps
    if not len(steps):
        return
    ticks = steps.ticks
    order = np.argsort(ticks, kind="stable")
    rec.send_columns(
        L.CURRENT_STEP,
        indexes=[rr.TimeColumn(L.TIMELINE_STEP, sequence=np.arange(steps.n_ticks))],
        columns=[
            C.arrow_column(
                rr.Points3D, "positions", C.vectors(steps.poses_base[order, :3]),
                np.bincount(ticks, minlength=steps.n_ticks),
            ),
            C.per_row(rr.Points3D, "colors", S.CURRENT_STEP_WHITE, steps.n_ticks),
            C.per_row(rr.Points3D, "radii", 1.6 * S.STEP_RADIUS_M, steps.n_ticks),
        ],
    )


# --------------------------------------------------------------------------- text and series


_TABLE_HEAD: Final = (
    "| | # | arm | frame | gripper | reachable | x, y, z [m] |\n|---|---|---|---|---|---|---|"
)


def _step_rows_text(
    scene: RecordingScene, poses: NDArray, reachable: NDArray, lm: NDArray | None = None
) -> tuple[list[int], list[str]]:
    """(tick, row text after the mark column) of each step, rows by tick then arm: formatted
    once per state, then marked per tick (`_step_table_markdown`)."""
    steps = scene.steps
    frames: list[int] = np.asarray(steps.landmark_index if lm is None else lm).tolist()
    lm_names = scene.landmarks.names
    ticks = steps.ticks.tolist()
    xyz = np.asarray(poses)[:, :3].tolist()
    reach = np.asarray(reachable).tolist()
    grip = np.asarray(steps.gripper_open).tolist()
    order = np.argsort(steps.ticks, kind="stable").tolist()
    rows = []
    for i in order:
        frame = "base" if frames[i] < 0 else lm_names[frames[i]]
        x, y, z = xyz[i]
        rows.append(
            f" | {steps.labels[i]} | {steps.arms[i]} | {frame} | "
            f"{'open' if grip[i] else 'closed'} | {'yes' if reach[i] else '**no**'} | "
            f"{x:.3f}, {y:.3f}, {z:.3f} |"
        )
    return [ticks[i] for i in order], rows


def _step_table_markdown(rows: tuple[list[int], list[str]], current: int | None) -> str:
    """The step list of `_step_rows_text` rows; rows of tick `current` marked with ▶."""
    ticks, texts = rows
    lines = [_TABLE_HEAD]
    lines += [("| ▶" if t == current else "| ") + text for t, text in zip(ticks, texts, strict=True)]
    return "\n".join(lines)


def _header(scene: RecordingScene) -> list[str]:
    head = [f"## {scene.title}", ""]
    tags = [scene.kind] + (["**simulated**"] if scene.simulated else [])
    if scene.outcome is not None:
        tags.append(f"outcome: **{scene.outcome}**")
    head.append(" · ".join(tags))
    head.extend(f"- {note}" for note in scene.notes)
    head.append("")
    return head


def _text_columns(docs: Sequence[str]) -> list[rr.ComponentColumn]:
    """`rr.TextDocument.columns(text=docs, media_type=markdown)`, one document a row, built
    in Arrow (`columns.arrow_column`)."""
    return [
        C.arrow_column(rr.TextDocument, "text", C.strings(docs)),
        C.per_row(rr.TextDocument, "media_type", "text/markdown", len(docs)),
    ]


def _log_step_list(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    n = scene.steps.n_ticks
    head = "\n".join(_header(scene))
    rows = _step_rows_text(scene, scene.steps.poses_base, scene.steps.reachable)
    docs = [f"{head}\nstep {k + 1} of {n}\n\n{_step_table_markdown(rows, k)}" for k in range(n)]
    if not docs:
        docs = [f"{head}\n(no steps)"]
    rec.send_columns(
        L.STEP_LIST,
        indexes=[rr.TimeColumn(L.TIMELINE_STEP, sequence=np.arange(len(docs)))],
        columns=_text_columns(docs),
    )
    e = scene.edits
    if e is None:
        return
    edit_lm = _edit_landmarks(scene)
    edit_docs: Sequence[str] = [
        f"{head}\nedit {i} of {len(e) - 1} at {e.clock_s[i]:.1f} s: {e.descriptions[i]} — "
        f"{int((~e.reachable[i]).sum())} unreachable\n\n"
        + _step_table_markdown(_step_rows_text(scene, e.poses_base[i], e.reachable[i], edit_lm[i]), None)
        for i in range(len(e))
    ]
    rec.send_columns(
        L.STEP_LIST,
        indexes=[
            rr.TimeColumn(L.TIMELINE_EDIT, sequence=np.arange(len(e))),
            rr.TimeColumn(L.TIMELINE_WORKER_CLOCK, duration=e.clock_s),
        ],
        columns=_text_columns(edit_docs),
    )


def _series_style(rows: int) -> list[rr.ComponentColumn]:
    """The series' name and colour on each of `rows` rows (in the rows' chunk, not a static one)."""
    return [
        C.per_row(rr.SeriesLines, "names", "unreachable steps", rows),
        C.per_row(rr.SeriesLines, "colors", S.GREY_UNREACHABLE, rows),
    ]


def _log_unreachable_series(rec: rr.RecordingStream, scene: RecordingScene) -> None:
    steps = scene.steps
    if len(steps):
        # Unreachable steps reached so far: those of ticks <= k, both arms.
        per_tick = np.bincount(steps.ticks[~steps.reachable], minlength=steps.n_ticks)
        rec.send_columns(
            L.UNREACHABLE_SERIES,
            indexes=[rr.TimeColumn(L.TIMELINE_STEP, sequence=np.arange(steps.n_ticks))],
            columns=[C.arrow_column(rr.Scalars, "scalars", pa.array(np.cumsum(per_tick).astype(np.float64))),
                     *_series_style(steps.n_ticks)],
        )
    e = scene.edits
    if e is not None:
        rec.send_columns(
            L.UNREACHABLE_SERIES,
            indexes=[
                rr.TimeColumn(L.TIMELINE_EDIT, sequence=np.arange(len(e))),
                rr.TimeColumn(L.TIMELINE_WORKER_CLOCK, duration=e.clock_s),
            ],
            columns=[C.arrow_column(rr.Scalars, "scalars",
                                    pa.array((~e.reachable).sum(axis=1).astype(np.float64))),
                     *_series_style(len(e))],
        )
