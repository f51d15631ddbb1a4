"""Rigid-body poses: a `Pose` value that knows its frame, and batch operations on (N, 7) arrays.

Conventions (everywhere in crowd-pbd):
- A pose array has shape (N, 7) and columns `x, y, z, qx, qy, qz, qw` (`POSE_COLUMNS`): position in
  metres, unit quaternion with the scalar LAST (ROS / scipy order). A single pose is shape (7,).
- A pose `T_a_b` expresses frame b in frame a: `p_a = R_a_b @ p_b + t_a_b`. `compose(T_a_b, T_b_c)`
  is `T_a_c`; `invert(T_a_b)` is `T_b_a`.
- Roll-pitch-yaw are fixed-axis X-Y-Z angles (roll about x, then pitch about fixed y, then yaw
  about fixed z), i.e. `R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`: the URDF / ROS tf convention. Pitch is
  returned in [-pi/2, pi/2]; at pitch = +-pi/2 (gimbal lock) roll is set to 0.
- Quaternions whose norm is within `QUATERNION_NORM_TOLERANCE` of 1 are normalised on input;
  others are rejected with an error naming the row and the norm. q and -q are the same rotation;
  `canonical` picks qw >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import PbdError, ValidationError
from pbd_model.events.words import POSE_COLUMNS, QUATERNION_NORM_TOLERANCE

__all__ = [
    "POSE_COLUMNS",
    "QUATERNION_NORM_TOLERANCE",
    "FrameMismatch",
    "Pose",
    "angle_between",
    "as_pose_array",
    "canonical",
    "compose",
    "from_matrix",
    "from_xyz_rpy",
    "identity",
    "invert",
    "one_pose_or_problems",
    "plain_value",
    "quat_conjugate",
    "quat_from_matrix",
    "quat_from_rpy",
    "quat_multiply",
    "quat_rotate",
    "quat_to_matrix",
    "quat_to_rpy",
    "relative",
    "to_matrix",
    "to_xyz_rpy",
    "transform_points",
    "validate_quaternions",
]


FloatArray = NDArray[np.float64]


class FrameMismatch(PbdError):
    """Two poses were composed whose frames do not chain (T_a_b composed with T_c_d, b != c)."""


# --------------------------------------------------------------------------- validation


def validate_quaternions(q: ArrayLike, *, where: str = "quaternion") -> FloatArray:
    """Return `q` (..., 4) normalised, or raise naming every row whose norm is off or non-finite.

    Raises:
        ValidationError: a non-finite component, or a norm outside 1 +/- QUATERNION_NORM_TOLERANCE.
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape[-1:] != (4,):
        raise ValidationError(f"{where}: expected 4 components (qx, qy, qz, qw), got shape {arr.shape}")
    flat = arr.reshape(-1, 4)
    norms = np.linalg.norm(flat, axis=1)
    bad = ~np.isfinite(norms) | (np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.any():
        rows = np.flatnonzero(bad)
        problems = [
            (f"{where}[{r}]" if flat.shape[0] > 1 or arr.ndim > 1 else where, flat[r].tolist(),
             f"quaternion norm {norms[r]:.6g}, expected 1 +/- {QUATERNION_NORM_TOLERANCE:g}")
            for r in rows[:20]
        ]
        extra = f" (and {rows.size - 20} more rows)" if rows.size > 20 else ""
        err = ValidationError.from_problems(where, problems)
        raise ValidationError(str(err) + extra, err.problems)
    return (flat / norms[:, None]).reshape(arr.shape)


def as_pose_array(poses: ArrayLike, *, where: str = "poses") -> FloatArray:
    """Validate and copy poses into a float64 (N, 7) array with normalised quaternions.

    Accepts (7,) or (N, 7). Every problem is reported at once with its row and column name.

    Raises:
        ValidationError: wrong shape, a non-finite value, or a non-unit quaternion.
    """
    arr = np.array(poses, dtype=np.float64, copy=True)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValidationError(
            f"{where}: expected shape (N, 7) with columns {', '.join(POSE_COLUMNS)}, got {arr.shape}"
        )
    finite = np.isfinite(arr)
    if not finite.all():
        rows, cols = np.nonzero(~finite)
        problems = [
            (f"{where}[{r}].{POSE_COLUMNS[c]}", float(arr[r, c]), "must be finite")
            for r, c in zip(rows[:20], cols[:20], strict=True)
        ]
        raise ValidationError.from_problems(where, problems)
    arr[:, 3:] = validate_quaternions(arr[:, 3:], where=f"{where} quaternion")
    return arr


def checked_pose_rows(poses: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
    """(N, 7) poses as a `Pose` built from each row stores them (`as_pose_array`'s normalised
    quaternion, normalised once more by `Pose`), and (N,) which rows are valid (finite, unit
    quaternion within the tolerance): a fold that makes many poses checks them in one pass and
    builds the valid ones with `Pose.checked` (the invalid ones go through the constructor, which
    names the problem). Row i equals `Pose.from_array(as_pose_array(poses[i])[0]).as_array()`."""
    arr = np.array(poses, dtype=np.float64, copy=True).reshape(-1, 7)
    if not len(arr):
        return arr, np.zeros(0, bool)
    with np.errstate(invalid="ignore", over="ignore"):
        n1 = np.linalg.norm(arr[:, 3:], axis=1)
        ok = np.isfinite(arr).all(axis=1) & np.isfinite(n1) & (np.abs(n1 - 1.0) <= QUATERNION_NORM_TOLERANCE)
        q1 = arr[:, 3:] / n1[:, None]
        n2 = np.linalg.norm(q1, axis=1)
        ok &= np.isfinite(n2) & (np.abs(n2 - 1.0) <= QUATERNION_NORM_TOLERANCE)
        arr[:, 3:] = q1 / n2[:, None]
    return arr, ok


def plain_value(v: object) -> object:
    """`v` as plain Python lists/numbers for an error message (repr when it is not array-like)."""
    try:
        return np.asarray(v).tolist()
    except Exception:
        return repr(v)


def one_pose_or_problems(value: ArrayLike, problems: list[tuple[str, object, str]]) -> FloatArray | None:
    """A (7,) pose array of `value`, or None with its problems appended, so that a constructor can
    list them with the rest of its problems."""
    try:
        arr = as_pose_array(value, where="pose")
    except ValidationError as err:
        problems.extend(err.problems or [("pose", plain_value(value), str(err))])
        return None
    if arr.shape[0] != 1:
        problems.append(("pose", arr.shape, "expected one pose (7,)"))
        return None
    return arr[0]


# --------------------------------------------------------------------------- quaternions


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product a * b of (..., 4) xyzw quaternions (rotation b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]  # (moveaxis: 3x the time)
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """The inverse rotation of unit quaternions (..., 4)."""
    q = np.array(q, dtype=np.float64, copy=True)
    q[..., :3] *= -1.0
    return q


def quat_rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4); shapes broadcast."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """`np.cross` of (..., 3) vectors, the same products and differences (the same bits) without
    its axis handling, which cost 3x the arithmetic on the few poses of a demonstration."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def canonical(q: ArrayLike) -> FloatArray:
    """The same rotations with qw >= 0 (q and -q are one rotation)."""
    q = np.array(q, dtype=np.float64, copy=True)
    flip = q[..., 3] < 0
    q[flip] *= -1.0
    return q


def angle_between(qa: ArrayLike, qb: ArrayLike) -> FloatArray:
    """Geodesic angle [rad] in [0, pi] between rotations (..., 4); q and -q count as equal."""
    qa = np.asarray(qa, dtype=np.float64)
    qb = np.asarray(qb, dtype=np.float64)
    # atan2 form is accurate near 0 where acos(|dot|) loses half the digits.
    rel = quat_multiply(quat_conjugate(qa), qb)
    vec = np.linalg.norm(rel[..., :3], axis=-1)
    return 2.0 * np.arctan2(vec, np.abs(rel[..., 3]))


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape((*q.shape[:-1], 3, 3))


def quat_from_matrix(m: ArrayLike) -> FloatArray:
    """Unit quaternions (..., 4), qw >= 0, of rotation matrices (..., 3, 3) (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    r = m.reshape(-1, 3, 3)
    n = r.shape[0]
    q = np.empty((n, 4))
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    diag = np.stack([r[:, 0, 0], r[:, 1, 1], r[:, 2, 2], tr], axis=1)
    k = np.argmax(diag, axis=1)
    # Case w largest.
    s = k == 3
    t = np.sqrt(np.maximum(1.0 + tr[s], 0.0)) * 2.0
    q[s, 3] = 0.25 * t
    q[s, 0] = (r[s, 2, 1] - r[s, 1, 2]) / t
    q[s, 1] = (r[s, 0, 2] - r[s, 2, 0]) / t
    q[s, 2] = (r[s, 1, 0] - r[s, 0, 1]) / t
    for i, (j, l) in enumerate(((1, 2), (2, 0), (0, 1))):
        s = k == i
        t = np.sqrt(np.maximum(1.0 + r[s, i, i] - r[s, j, j] - r[s, l, l], 0.0)) * 2.0
        q[s, i] = 0.25 * t
        q[s, 3] = (r[s, l, j] - r[s, j, l]) / t
        q[s, j] = (r[s, j, i] + r[s, i, j]) / t
        q[s, l] = (r[s, l, i] + r[s, i, l]) / t
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return canonical(q).reshape((*shape, 4))


def quat_from_rpy(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> FloatArray:
    """Quaternions (..., 4) of fixed-axis X-Y-Z angles [rad]: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    hr = 0.5 * np.asarray(roll, dtype=np.float64)
    hp = 0.5 * np.asarray(pitch, dtype=np.float64)
    hy = 0.5 * np.asarray(yaw, dtype=np.float64)
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def quat_to_rpy(q: ArrayLike) -> FloatArray:
    """Fixed-axis X-Y-Z angles (..., 3) [rad] of unit quaternions; pitch in [-pi/2, pi/2]."""
    m = quat_to_matrix(q)
    sp = np.clip(-m[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    gimbal = np.abs(sp) > 1.0 - 1e-12
    roll = np.where(gimbal, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    yaw = np.where(
        gimbal,
        np.arctan2(-m[..., 0, 1], m[..., 1, 1]),
        np.arctan2(m[..., 1, 0], m[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


# --------------------------------------------------------------------------- pose arrays


def identity(n: int | None = None) -> FloatArray:
    """The identity pose, (7,) or (n, 7)."""
    one = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    return one if n is None else np.tile(one, (n, 1))


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """T_a_c = T_a_b * T_b_c for pose arrays (..., 7); shapes broadcast."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    q = quat_multiply(a[..., 3:], b[..., 3:])
    p = a[..., :3] + quat_rotate(a[..., 3:], b[..., :3])
    return np.concatenate([p, q], axis=-1)


def invert(a: ArrayLike) -> FloatArray:
    """T_b_a from T_a_b for pose arrays (..., 7)."""
    a = np.asarray(a, dtype=np.float64)
    qi = quat_conjugate(a[..., 3:])
    return np.concatenate([-quat_rotate(qi, a[..., :3]), qi], axis=-1)


def relative(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """T_a_b = inv(T_w_a) * T_w_b: pose b expressed in frame a (both given in one frame w)."""
    return compose(invert(a), b)


def transform_points(a: ArrayLike, points: ArrayLike) -> FloatArray:
    """Points (..., 3) given in frame b, expressed in frame a by T_a_b (..., 7)."""
    a = np.asarray(a, dtype=np.float64)
    return a[..., :3] + quat_rotate(a[..., 3:], points)


def to_matrix(a: ArrayLike) -> FloatArray:
    """Homogeneous matrices (..., 4, 4) of pose arrays (..., 7)."""
    a = np.asarray(a, dtype=np.float64)
    m = np.zeros((*a.shape[:-1], 4, 4))
    m[..., :3, :3] = quat_to_matrix(a[..., 3:])
    m[..., :3, 3] = a[..., :3]
    m[..., 3, 3] = 1.0
    return m


def from_matrix(m: ArrayLike) -> FloatArray:
    """Pose arrays (..., 7) of homogeneous matrices (..., 4, 4) (rotation part assumed orthonormal)."""
    m = np.asarray(m, dtype=np.float64)
    return np.concatenate([m[..., :3, 3], quat_from_matrix(m[..., :3, :3])], axis=-1)


def from_xyz_rpy(xyz_rpy: ArrayLike) -> FloatArray:
    """Pose arrays (..., 7) of (..., 6) `x, y, z, roll, pitch, yaw` (metres, radians)."""
    v = np.asarray(xyz_rpy, dtype=np.float64)
    return np.concatenate([v[..., :3], quat_from_rpy(v[..., 3], v[..., 4], v[..., 5])], axis=-1)


def to_xyz_rpy(a: ArrayLike) -> FloatArray:
    """(..., 6) `x, y, z, roll, pitch, yaw` of pose arrays (..., 7)."""
    a = np.asarray(a, dtype=np.float64)
    return np.concatenate([a[..., :3], quat_to_rpy(a[..., 3:])], axis=-1)


# --------------------------------------------------------------------------- the Pose value


def _frozen(v: FloatArray) -> FloatArray:
    v = np.array(v, dtype=np.float64, copy=True)
    v.setflags(write=False)
    return v


@dataclass(frozen=True, slots=True)
class Pose:
    """A rigid transform T_frame_child: `position` [m] and unit `quaternion` (qx, qy, qz, qw) of
    `child` expressed in `frame`.

    `frame` names what the pose is relative to ("base", "landmark:box", "step:s3"); `child` names
    what it places (optional, "" when unnamed). Composition checks that frames chain.

    Raises:
        ValidationError: non-finite position, or a quaternion norm off by more than the tolerance.
    """

    position: FloatArray
    quaternion: FloatArray
    frame: str = "base"
    child: str = ""

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores read-only arrays)

        def __init__(
            self, position: ArrayLike, quaternion: ArrayLike, frame: str = "base", child: str = ""
        ) -> None: ...

    def __post_init__(self) -> None:
        where = f"pose in frame {self.frame!r}" + (f" of {self.child!r}" if self.child else "")
        p = np.asarray(self.position, dtype=np.float64)
        problems: list[tuple[str, object, str]] = []
        if p.shape != (3,):
            problems.append(("position", p.tolist(), "expected 3 values (x, y, z) in metres"))
        elif not np.isfinite(p).all():
            problems.append(("position", p.tolist(), "must be finite"))
        if not isinstance(self.frame, str) or not self.frame:
            problems.append(("frame", self.frame, "must be a non-empty string"))
        if problems:
            raise ValidationError.from_problems(where, problems)
        q = validate_quaternions(self.quaternion, where=f"{where}: quaternion")
        object.__setattr__(self, "position", _frozen(p))
        object.__setattr__(self, "quaternion", _frozen(q))

    # construction -----------------------------------------------------------------------
    @classmethod
    def from_array(cls, a: ArrayLike, frame: str = "base", child: str = "") -> Pose:
        """From a (7,) array x, y, z, qx, qy, qz, qw."""
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (7,):
            raise ValidationError(f"pose array: expected shape (7,), got {a.shape}")
        return cls(a[:3], a[3:], frame, child)

    @classmethod
    def checked(cls, row: FloatArray, frame: str, child: str) -> Pose:
        """From a (7,) row of `checked_pose_rows` marked valid, without checking it again."""
        out = object.__new__(cls)
        object.__setattr__(out, "position", _frozen(row[:3]))
        object.__setattr__(out, "quaternion", _frozen(row[3:]))
        object.__setattr__(out, "frame", frame)
        object.__setattr__(out, "child", child)
        return out

    @classmethod
    def from_matrix(cls, m: ArrayLike, frame: str = "base", child: str = "") -> Pose:
        """From a 4x4 homogeneous matrix."""
        return cls.from_array(from_matrix(m), frame, child)

    @classmethod
    def from_xyz_rpy(
        cls, x: float, y: float, z: float, roll: float, pitch: float, yaw: float,
        frame: str = "base", child: str = "",
    ) -> Pose:
        """From position [m] and fixed-axis X-Y-Z roll, pitch, yaw [rad]."""
        return cls([x, y, z], quat_from_rpy(roll, pitch, yaw), frame, child)

    @classmethod
    def identity(cls, frame: str = "base", child: str = "") -> Pose:
        return cls.from_array(identity(), frame, child)

    # views --------------------------------------------------------------------------------
    def as_array(self) -> FloatArray:
        """(7,) x, y, z, qx, qy, qz, qw."""
        return np.concatenate([self.position, self.quaternion])

    def matrix(self) -> FloatArray:
        return to_matrix(self.as_array())

    def rpy(self) -> FloatArray:
        """(roll, pitch, yaw) [rad], fixed-axis X-Y-Z."""
        return quat_to_rpy(self.quaternion)

    # algebra ------------------------------------------------------------------------------
    def compose(self, other: Pose) -> Pose:
        """T_a_c = self (T_a_b) * other (T_b_c). Raises FrameMismatch when b does not chain."""
        if self.child and other.frame != self.child:
            raise FrameMismatch(
                f"cannot compose a pose of {self.child!r} in {self.frame!r} with a pose "
                f"expressed in {other.frame!r}: expected a pose expressed in {self.child!r}"
            )
        return Pose.from_array(compose(self.as_array(), other.as_array()), self.frame, other.child)

    __matmul__ = compose

    def inverse(self) -> Pose:
        """T_b_a of T_a_b; needs a named child (it becomes the frame)."""
        if not self.child:
            raise FrameMismatch(f"cannot invert a pose in {self.frame!r} whose child frame is unnamed")
        return Pose.from_array(invert(self.as_array()), self.child, self.frame)

    def in_frame(self, frame: str, child: str | None = None) -> Pose:
        """The same numbers relabelled (for poses read from data whose frame is known)."""
        return Pose(self.position, self.quaternion, frame, self.child if child is None else child)

    def is_close(self, other: Pose, atol_m: float = 1e-9, atol_rad: float = 1e-9) -> bool:
        """Same frame and the same transform within tolerances (q and -q equal)."""
        return (
            self.frame == other.frame
            and bool(np.all(np.abs(self.position - other.position) <= atol_m))
            and float(angle_between(self.quaternion, other.quaternion)) <= atol_rad
        )
