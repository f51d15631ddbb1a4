"""Tabletop scenes of the two seed studies: surfaces, bins and objects with their grasp geometry.

A `Scene` is what the simulated robot acts in: support `Surface`s (axis-aligned rectangles in the
base frame at a height), `Bin`s (open boxes resting on a surface) and `SceneObject`s. An object is
what perception reports, a landmark (id, bounding-box dims (l, w, h) [m], `T_base_object` of the
box centre), plus the solid `parts` the executor's grasp check uses: boxes in the object frame,
by default the bounding box itself. Every pose is in the robot's `base_link`, metres, quaternion
(qx, qy, qz, qw).

Two setups:

- The 2014 tabletop (crowd-fixes paper, PR2). Its numbers are read off the 2014 data: all 4,450
  landmark lines of the 2,670 scenario files (`**/Action*.txt`, without the 30 physical-test
  copies under `experimentTesting/`) place five distinct objects whose
  boxes are upright (qx = qy = 0), and each object keeps one bottom height z - h/2 in every
  file: 0.589083, 0.592187, 0.594533, 0.601345, 0.605031 m. The segmented point clouds' bottoms
  sit on the table, so `TABLE_2014_HEIGHT_M` is their median, 0.594533 m, and the spread
  (+-0.008 m) sets its tolerance (`TABLE_2014_TOLERANCE_M` = 0.02 m: the spread plus 12 mm for the
  PR2 fingertips, 1 cm beyond the tool point, that touch the table when grasping flat objects; the
  executor checks the tool point only). The table's footprint (`TABLE_2014_X_M`, `TABLE_2014_Y_M`)
  is bounded by what the robot physically did (the seeds ran on the PR2) and by what the study
  put on the table (an object stands when its centre is over the table; sampled footprints
  overhang by up to 18 cm, so footprints bound nothing):
  - covered: every landmark centre of the 2,670 scenario files, x 0.4000 .. 0.9987 m,
    y -0.4797 .. 0.5695 m (the sampler's "anywhere on the table"); the demonstration-time
    landmarks of the three seeds (footprints x 0.436 .. 0.781, y -0.398 .. 0.275 m); and seed 2's
    placement of the plate, centre (0.392, -0.529) m (wrist-rigid transport of the recovered
    plate pose, `pbd_model.builtin_seeds`), which the paper says is "on the table";
  - not covered: seed 1's parked left arm, tool point (0.323, 0.651, 0.572) m, fingertips at
    x 0.332 m, 2.2 cm below the table top: the arm was in front of the near edge (or beside it).
  So the near edge lies in (0.332, 0.392) m: `TABLE_2014_X_M[0]` = 0.36 m, the middle, rounded to
  the cm (just ahead of the PR2 base's front face, about 0.33 m: half its ~0.67 m); the far edge is the
  largest centre x rounded up to the cm, 1.00 m; the right edge seed 2's placement rounded out to
  5 cm, -0.55 m; the left edge the largest centre y rounded up to the cm, 0.57 m (the parked arm
  at y 0.651 m is beside it as well).
  `tests/robots/test_scenes.py` recomputes all of these from the data.
- The PbD+A Fetch setup (adaptation paper, V-A and Fig. 3): boxes 7.5 x 6.5 x 7 cm on a table
  74.5 cm high in front of the robot, a bin 47 x 32 x 20 cm on a 36.5 cm surface (another robot)
  to the robot's right, a second identical bin to its left for scenario 4, and a bath toy of
  similar scale that needs a lower grasp. The paper gives no positions; the ones chosen here
  (`PBDA_*` constants) put the objects where Fetch reaches them with a top-down grasp and are
  documented as assumptions. The bath toy is a body (9 x 7 x 4.5 cm) with a head (4 x 4 x 4 cm) on
  one end: its bounding box (9 x 7 x 8.5 cm) is within the 0.075 m L1 matching threshold of a box
  (L1 0.035 m), so a box action runs on it, but a grasp at the bounding-box centre catches only
  the top 2.5 mm of the body between the fingers (a weak grip); 2.5 cm lower it holds.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError
from pbd_model.geometry import Pose, as_pose_array, quat_from_rpy, quat_rotate
from pbd_model.landmarks import Landmark

__all__ = [
    "BATH_TOY_DIMS_M",
    "BIN_DIMS_M",
    "BIN_SURFACE_HEIGHT_M",
    "BIN_WALL_M",
    "BOX_DIMS_M",
    "PBDA_BIN_LEFT_XY_M",
    "PBDA_BIN_RIGHT_XY_M",
    "PBDA_BOX_SPACING_M",
    "PBDA_FIRST_BOX_XY_M",
    "PBDA_TABLE_HEIGHT_M",
    "PBDA_TABLE_X_M",
    "PBDA_TABLE_Y_M",
    "STRATA_2014",
    "TABLE_2014_HEIGHT_M",
    "TABLE_2014_TOLERANCE_M",
    "TABLE_2014_X_M",
    "TABLE_2014_Y_M",
    "Bin",
    "Part",
    "Scene",
    "SceneObject",
    "Surface",
    "bath_toy",
    "box",
    "pbda_bin",
    "pbda_boxes",
    "pbda_scene",
    "pbda_table",
    "pose_of",
    "stratum_2014",
    "tabletop_2014",
]

FloatArray = NDArray[np.float64]

# --- the 2014 tabletop (derivation in the module docstring) -------------------------------------
TABLE_2014_HEIGHT_M: Final = 0.594533  # [m] median bottom z - h/2 of the five 2014 landmarks
TABLE_2014_TOLERANCE_M: Final = 0.02  # [m] +-0.008 spread of those bottoms + 12 mm fingertip margin
TABLE_2014_X_M: Final = (0.36, 1.00)  # [m] near edge: between parked fingertips and placed plate
TABLE_2014_Y_M: Final = (-0.55, 0.57)  # [m] right edge: seed 2's placement; left: largest centre y

# The 2014 generator's target: each scenario file `ActionK.txt` (K = 1..15; 1-5 seed 1, 6-10 seed 2,
# 11-15 seed 3) was re-sampled until the seed had exactly this many unreachable poses in it (the
# study's `generate-objects` code; issue 11 item 2). The figures group scenarios by it ("stratum").
STRATA_2014: Final = (2, 1, 3, 1, 2, 4, 2, 3, 5, 1, 3, 1, 2, 5, 4)


def stratum_2014(file_index: int) -> int:
    """The 2014 generator's target unreachable-seed-pose count of scenario file `ActionK.txt`,
    K = `file_index` (1-15), for the test sets (`objects/test/gentest_N/ActionK.txt`) and the query
    scenarios (`experimentN/objects/ActionK.txt`, copies of the pools' `generated_M/ActionK.txt`).

    Raises:
        ValidationError: `file_index` is not an int in 1..15.
    """
    if isinstance(file_index, bool) or not isinstance(file_index, (int, np.integer)) or not (
        1 <= file_index <= len(STRATA_2014)
    ):
        raise ValidationError(f"file_index={file_index!r}: expected an integer 1..{len(STRATA_2014)}")
    return STRATA_2014[int(file_index) - 1]


# --- the PbD+A Fetch setup (adaptation paper V-A; positions are this module's assumptions) ------
BOX_DIMS_M: Final = (0.075, 0.065, 0.070)  # [m] l, w, h of the study's boxes
PBDA_TABLE_HEIGHT_M: Final = 0.745  # [m] the table surface
PBDA_TABLE_X_M: Final = (0.45, 1.05)  # [m] assumed 60 cm deep table, front edge 45 cm ahead
PBDA_TABLE_Y_M: Final = (-0.45, 0.45)  # [m] assumed 90 cm wide, centred on the robot
BIN_DIMS_M: Final = (0.47, 0.32, 0.20)  # [m] outer l (along base x), w, h
BIN_SURFACE_HEIGHT_M: Final = 0.365  # [m] the surface the bin rests on
BIN_WALL_M: Final = 0.01  # [m] assumed wall and floor thickness
PBDA_BIN_RIGHT_XY_M: Final = (0.25, -0.62)  # [m] bin centre, to the robot's right (assumed)
PBDA_BIN_LEFT_XY_M: Final = (0.25, 0.62)  # [m] the second bin of scenario 4, to its left
PBDA_FIRST_BOX_XY_M: Final = (0.70, 0.10)  # [m] the first (leftmost) box's centre (assumed)
PBDA_BOX_SPACING_M: Final = 0.10  # [m] "10 cm apart": centre to centre, to the robot's right (-y)
BATH_TOY_DIMS_M: Final = (0.090, 0.070, 0.085)  # [m] bounding box of body + head
_TOY_BODY_H_M: Final = 0.045  # [m] body height; the head (4 cm cube) sits on it at +x


def _readonly(a: ArrayLike, shape: tuple[int, ...], where: str) -> FloatArray:
    v = np.array(a, dtype=np.float64, copy=True)
    if v.shape != shape or not np.isfinite(v).all():
        raise ValidationError(f"{where}: expected {shape} finite values, got {np.asarray(a).tolist()!r}")
    v.setflags(write=False)
    return v


@dataclass(frozen=True, slots=True, eq=False)
class Part:
    """A solid box of an object: `centre` (3,) [m] in the object frame, `dims` (3,) [m] along the
    object frame's axes."""

    centre: FloatArray
    dims: FloatArray

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores read-only arrays)

        def __init__(self, centre: ArrayLike, dims: ArrayLike) -> None: ...

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _readonly(self.centre, (3,), "part centre"))
        object.__setattr__(self, "dims", _readonly(self.dims, (3,), "part dims"))
        if (self.dims <= 0).any():
            raise ValidationError(f"part dims={self.dims.tolist()!r}: must be > 0 m")


@dataclass(frozen=True, slots=True, eq=False)
class SceneObject:
    """A movable object: id, bounding-box `dims` (l, w, h) [m], `pose` T_base_object (7,) of the
    box centre, and its solid `parts` (default: the bounding box). `perceived` objects are the
    landmarks the robot detects (the table's objects); others are invisible to matching."""

    id: str
    dims: FloatArray
    pose: FloatArray
    parts: tuple[Part, ...] = ()
    perceived: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValidationError(f"scene object id={self.id!r}: must be a non-empty string")
        dims = _readonly(self.dims, (3,), f"object {self.id!r} dims")
        if (dims <= 0).any():
            raise ValidationError(f"object {self.id!r}: dims={dims.tolist()!r}: must be > 0 m")
        pose = as_pose_array(self.pose, where=f"object {self.id!r} pose")
        if pose.shape[0] != 1:
            raise ValidationError(f"object {self.id!r}: pose: expected one pose (7,), got {pose.shape}")
        pose = pose[0]
        pose.setflags(write=False)
        parts = tuple(self.parts) or (Part(np.zeros(3), dims),)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "parts", parts)

    def landmark(self) -> Landmark:
        """What perception reports: the bounding box as a `Landmark`."""
        return Landmark(self.id, self.dims, self.pose)

    def moved_to(self, pose: ArrayLike) -> SceneObject:
        return replace(self, pose=np.asarray(pose, dtype=np.float64))

    def part_arrays(self) -> tuple[FloatArray, FloatArray]:
        """(P, 3) part centres and (P, 3) half extents [m] in the object frame."""
        return (np.stack([p.centre for p in self.parts]), np.stack([p.dims for p in self.parts]) / 2.0)

    def corners_base(self) -> FloatArray:
        """(8P, 3) corners of every part in base [m]."""
        c, h = self.part_arrays()
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        local = (c[:, None, :] + signs[None, :, :] * h[:, None, :]).reshape(-1, 3)
        return self.pose[:3] + quat_rotate(self.pose[3:], local)


@dataclass(frozen=True, slots=True)
class Surface:
    """A horizontal support: top at `height_m` over the base-frame rectangle `x_m` x `y_m` [m].

    `tolerance_m` is how far a gripper or held object may go below the top before it counts as
    below the surface (the success check's "below the table")."""

    id: str
    height_m: float
    x_m: tuple[float, float]
    y_m: tuple[float, float]
    tolerance_m: float = 0.005

    def __post_init__(self) -> None:
        vals = [self.height_m, *self.x_m, *self.y_m, self.tolerance_m]
        if not np.isfinite(vals).all() or self.x_m[0] >= self.x_m[1] or self.y_m[0] >= self.y_m[1]:
            raise ValidationError(
                f"surface {self.id!r}: height={self.height_m!r} x={self.x_m!r} y={self.y_m!r}: "
                "expected finite values and increasing ranges [m]"
            )
        if self.tolerance_m < 0:
            raise ValidationError(f"surface {self.id!r}: tolerance_m={self.tolerance_m!r}: must be >= 0")

    def covers(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where points (N, 2) [m] lie over the surface."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return ((p[:, 0] >= self.x_m[0]) & (p[:, 0] <= self.x_m[1])
                & (p[:, 1] >= self.y_m[0]) & (p[:, 1] <= self.y_m[1]))


@dataclass(frozen=True, slots=True)
class Bin:
    """An open box resting on a surface: centre `xy_m` [m], outer `dims_m` (l along base x, w, h),
    bottom at `bottom_m`, walls and floor `wall_m` thick (axis-aligned with the base)."""

    id: str
    xy_m: tuple[float, float]
    dims_m: tuple[float, float, float]
    bottom_m: float
    wall_m: float = BIN_WALL_M

    @property
    def floor_m(self) -> float:
        """[m] the inner floor's height."""
        return self.bottom_m + self.wall_m

    @property
    def rim_m(self) -> float:
        return self.bottom_m + self.dims_m[2]

    def inner_region(self) -> tuple[FloatArray, FloatArray]:
        """(lo, hi) (3,) corners [m] in base of the inside: inner walls, floor to rim."""
        x, y = self.xy_m
        hl, hw = self.dims_m[0] / 2 - self.wall_m, self.dims_m[1] / 2 - self.wall_m
        return np.array([x - hl, y - hw, self.floor_m]), np.array([x + hl, y + hw, self.rim_m])

    def inside(self, points: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where points (N, 3) [m] are inside the bin."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        lo, hi = self.inner_region()
        return np.all((p >= lo) & (p <= hi), axis=1)


@dataclass(frozen=True, slots=True, eq=False)
class Scene:
    """Surfaces, bins and objects; `landmarks()` is what the robot perceives."""

    id: str
    surfaces: tuple[Surface, ...]
    bins: tuple[Bin, ...] = ()
    objects: tuple[SceneObject, ...] = ()
    _by_id: Mapping[str, SceneObject] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ids = [o.id for o in self.objects] + [b.id for b in self.bins] + [s.id for s in self.surfaces]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValidationError(f"scene {self.id!r}: ids {dup} are used more than once")
        object.__setattr__(self, "surfaces", tuple(self.surfaces))
        object.__setattr__(self, "bins", tuple(self.bins))
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "_by_id", {o.id: o for o in self.objects})

    def object(self, object_id: str) -> SceneObject:
        try:
            return self._by_id[object_id]
        except KeyError:
            raise ValidationError(
                f"scene {self.id!r}: object={object_id!r}: unknown; objects: {list(self._by_id)}"
            ) from None

    def bin(self, bin_id: str) -> Bin:
        for b in self.bins:
            if b.id == bin_id:
                return b
        known = [b.id for b in self.bins]
        raise ValidationError(f"scene {self.id!r}: bin={bin_id!r}: unknown; bins: {known}")

    def landmarks(self) -> tuple[Landmark, ...]:
        """The perceived objects as landmarks (bounding boxes in base)."""
        return tuple(o.landmark() for o in self.objects if o.perceived)

    def with_objects(self, objects: Iterable[SceneObject], scene_id: str | None = None) -> Scene:
        return Scene(scene_id or self.id, self.surfaces, self.bins, tuple(objects))

    def support_height(self, xy: ArrayLike, ignore: Sequence[str] = ()) -> float:
        """[m] the highest support under a point (2,): a surface, a bin's floor, or the top of an
        object resting there (stacking); 0 (the floor) when nothing is under it."""
        p = np.asarray(xy, dtype=np.float64)[:2]
        h = 0.0
        for s in self.surfaces:
            if s.covers(p)[0]:
                h = max(h, s.height_m)
        for b in self.bins:
            lo, hi = b.inner_region()
            if lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]:
                h = max(h, b.floor_m)
            elif abs(p[0] - b.xy_m[0]) <= b.dims_m[0] / 2 and abs(p[1] - b.xy_m[1]) <= b.dims_m[1] / 2:
                h = max(h, b.rim_m)  # on a wall
        for o in self.objects:
            if o.id in ignore:
                continue
            corners = o.corners_base()
            local = quat_rotate(_conj(o.pose[3:]), np.append(p, o.pose[2]) - o.pose[:3])
            if abs(local[0]) <= o.dims[0] / 2 and abs(local[1]) <= o.dims[1] / 2:
                h = max(h, float(corners[:, 2].max()))
        return h


def _conj(q: FloatArray) -> FloatArray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


# --------------------------------------------------------------------------- builders


def tabletop_2014(objects: Iterable[SceneObject] = (), scene_id: str = "tabletop-2014") -> Scene:
    """The 2014 PR2 tabletop (numbers from the data; see the module docstring) with `objects`."""
    table = Surface("table", TABLE_2014_HEIGHT_M, TABLE_2014_X_M, TABLE_2014_Y_M, TABLE_2014_TOLERANCE_M)
    return Scene(scene_id, (table,), (), tuple(objects))


def pbda_table() -> Surface:
    """The PbD+A study's table: 74.5 cm high, in front of Fetch (extent assumed)."""
    return Surface("table", PBDA_TABLE_HEIGHT_M, PBDA_TABLE_X_M, PBDA_TABLE_Y_M, 0.005)


def pbda_bin(side: str = "right") -> tuple[Bin, Surface]:
    """A 47 x 32 x 20 cm bin on its 36.5 cm surface, to the robot's right or left."""
    if side not in ("right", "left"):
        raise ValidationError(f"bin side={side!r}: expected 'right' or 'left'")
    xy = PBDA_BIN_RIGHT_XY_M if side == "right" else PBDA_BIN_LEFT_XY_M
    b = Bin(f"bin_{side}", xy, BIN_DIMS_M, BIN_SURFACE_HEIGHT_M)
    margin = 0.05  # [m] the supporting robot's top extends past the bin (assumed)
    s = Surface(
        f"bin_{side}_surface", BIN_SURFACE_HEIGHT_M,
        (xy[0] - BIN_DIMS_M[0] / 2 - margin, xy[0] + BIN_DIMS_M[0] / 2 + margin),
        (xy[1] - BIN_DIMS_M[1] / 2 - margin, xy[1] + BIN_DIMS_M[1] / 2 + margin),
    )
    return b, s


def _on_table(xy: Sequence[float], h: float, yaw: float, table_m: float) -> FloatArray:
    return np.concatenate([[xy[0], xy[1], table_m + h / 2], quat_from_rpy(0.0, 0.0, yaw)])


def box(object_id: str, xy: Sequence[float], yaw: float = 0.0, table_m: float = PBDA_TABLE_HEIGHT_M
        ) -> SceneObject:
    """A 7.5 x 6.5 x 7 cm box standing on the table at `xy` [m], turned `yaw` [rad]."""
    return SceneObject(object_id, np.array(BOX_DIMS_M), _on_table(xy, BOX_DIMS_M[2], yaw, table_m))


def bath_toy(object_id: str, xy: Sequence[float], yaw: float = 0.0,
             table_m: float = PBDA_TABLE_HEIGHT_M) -> SceneObject:
    """The bath toy: a 9 x 7 x 4.5 cm body with a 4 cm head on its +x end (module docstring)."""
    l, w, h = BATH_TOY_DIMS_M
    body = Part([0.0, 0.0, -h / 2 + _TOY_BODY_H_M / 2], [l, w, _TOY_BODY_H_M])
    head_h = h - _TOY_BODY_H_M
    head = Part([l / 2 - 0.04 / 2, 0.0, h / 2 - head_h / 2], [0.04, 0.04, head_h])
    return SceneObject(object_id, np.array(BATH_TOY_DIMS_M), _on_table(xy, h, yaw, table_m), (body, head))


def _row(n: int) -> list[tuple[float, float]]:
    x, y = PBDA_FIRST_BOX_XY_M
    return [(x, y - k * PBDA_BOX_SPACING_M) for k in range(n)]


def pbda_boxes(n: int, prefix: str = "box") -> tuple[SceneObject, ...]:
    """`n` boxes 10 cm apart, the first (leftmost) at PBDA_FIRST_BOX_XY_M, the others to its right."""
    return tuple(box(f"{prefix}{k + 1}", xy) for k, xy in enumerate(_row(n)))


def pbda_scene(scene_id: str, objects: Iterable[SceneObject], bins: Sequence[str] = ("right",)) -> Scene:
    """The Fetch setup: the table, the bins named by side, and `objects`."""
    pairs = [pbda_bin(side) for side in bins]
    return Scene(scene_id, (pbda_table(), *[s for _, s in pairs]), tuple(b for b, _ in pairs), tuple(objects))


def pose_of(scene: Scene, object_id: str) -> Pose:
    """T_base_object of an object as a `Pose`."""
    return Pose.from_array(scene.object(object_id).pose, "base", f"object:{object_id}")

