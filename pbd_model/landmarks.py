"""Landmarks (detected boxes) and matching an action's landmarks to the objects of a new scene.

A `Landmark` is a bounding box detected on the table: its dimensions (l, w, h) [m] and the pose of
its centre in the robot base frame (`T_base_landmark`).

Matching (the adaptation paper, section IV-B): a landmark referenced by a demonstration and an
observed object are "the same object" when the L1 norm of their dimension difference is below a
threshold (0.075 m by default, stored with the demonstration). Among all candidate pairs the
assignment is optimal and one-to-one (`scipy.optimize.linear_sum_assignment`): the largest number
of landmarks is matched, and among those assignments the one with the smallest total L1 distance
is taken, so two demonstration landmarks are never matched to one observed object (a defect of
the original PR2 system, which matched each landmark greedily on its own).

Decisions:
- Dimensions are compared as a sorted footprint by default (`DimensionOrder.FOOTPRINT`): length
  and width are sorted (larger first) and height stays last. A box detector reports the extent
  along its own axes, so the same box turned by 90 degrees about the vertical comes back with l
  and w swapped; boxes rest on the table, so the height never swaps. `DimensionOrder.FIXED`
  compares (l, w, h) as given, which is what the original code did.
- "Less than the threshold" is strict, and distances within `DISTANCE_EPSILON_M` (1e-9 m) of a
  threshold count as at it: a pair whose dimensions differ by exactly 0.075 m written in decimal
  never matches, whatever the binary rounding of the subtraction.
- The automatic frame of a recorded pose uses the distance from the gripper position to the
  landmark's centre (`nearest_landmark`), with the radius inclusive (<= 0.40 m, same epsilon:
  a gripper 0.40 m away in decimal is within it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import PbdError, ValidationError
from pbd_model.geometry import Pose, one_pose_or_problems, plain_value

__all__ = [
    "AUTO_RELATIVE_RADIUS_M",
    "DISTANCE_EPSILON_M",
    "MATCH_THRESHOLD_L1_M",
    "DimensionOrder",
    "Landmark",
    "LandmarkMatching",
    "UnknownLandmark",
    "UnmatchedLandmark",
    "comparable_dims",
    "dimension_distances",
    "landmark_frame_label",
    "match_landmarks",
    "nearest_landmark",
]

MATCH_THRESHOLD_L1_M: Final = 0.075  # [m] L1 of (l, w, h) differences; adaptation paper IV-B
DISTANCE_EPSILON_M: Final = 1e-9  # [m] distances within this of a threshold count as at it
AUTO_RELATIVE_RADIUS_M: Final = 0.40  # [m] a recorded pose this close to a landmark is relative to it

FloatArray = NDArray[np.float64]


class UnknownLandmark(ValidationError):
    """A landmark id that is not among the landmarks known to a demonstration or a scenario."""


class UnmatchedLandmark(PbdError):
    """A landmark referenced by a demonstration has no observed object within the threshold.

    `unmatched` maps each such landmark id to its best candidate (observed id or None when nothing
    was observed) and that candidate's L1 distance [m].
    """

    def __init__(self, message: str, unmatched: Mapping[str, tuple[str | None, float]]):
        super().__init__(message)
        self.unmatched = dict(unmatched)


class DimensionOrder(StrEnum):
    """How (l, w, h) are compared: as given, or with l and w sorted (the box's footprint)."""

    FIXED = "fixed"
    FOOTPRINT = "footprint"


def landmark_frame_label(landmark_id: str) -> str:
    """The frame name of a landmark, as used in `Pose.frame`: "landmark:<id>"."""
    return f"landmark:{landmark_id}"


def _readonly(a: ArrayLike) -> FloatArray:
    v = np.array(a, dtype=np.float64, copy=True)
    v.setflags(write=False)
    return v


@dataclass(frozen=True, slots=True, eq=False)
class Landmark:
    """A detected object: `id`, bounding-box `dims` (l, w, h) [m] and `pose` T_base_landmark.

    `pose` may be given as a geometry `Pose` expressed in "base" or as a (7,) array
    (x, y, z, qx, qy, qz, qw); it is stored as a `Pose` in "base" whose child is
    "landmark:<id>". Equality compares ids, dims and poses exactly.

    Raises:
        ValidationError: empty id, dims not three finite non-negative numbers, a pose that is not
            in the base frame, non-finite or a quaternion off unit norm by more than the tolerance.
    """

    id: str
    dims: FloatArray
    pose: Pose

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores arrays and a Pose)

        def __init__(self, id: str, dims: ArrayLike, pose: Pose | ArrayLike) -> None: ...

    def __post_init__(self) -> None:
        where = f"landmark {self.id!r}"
        problems: list[tuple[str, object, str]] = []
        if not isinstance(self.id, str) or not self.id:
            problems.append(("id", self.id, "must be a non-empty string"))
        try:
            dims = np.asarray(self.dims, dtype=np.float64)
        except (TypeError, ValueError):
            dims = np.full(1, np.nan)
        if dims.shape != (3,):
            problems.append(("dims", plain_value(self.dims), "expected 3 values (l, w, h) in metres"))
        elif not np.isfinite(dims).all():
            problems.append(("dims", dims.tolist(), "must be finite"))
        elif (dims < 0).any():
            problems.append(("dims", dims.tolist(), "must be >= 0 m"))
        pose = self.pose
        arr = None
        if isinstance(pose, Pose):
            if pose.frame != "base":
                problems.append(("pose.frame", pose.frame, "a landmark pose is expressed in 'base'"))
        else:
            arr = one_pose_or_problems(pose, problems)
        if problems:
            raise ValidationError.from_problems(where, problems)
        if arr is not None:
            pose = Pose.from_array(arr, "base", landmark_frame_label(self.id))
        elif pose.child != landmark_frame_label(self.id):
            pose = pose.in_frame("base", landmark_frame_label(self.id))
        object.__setattr__(self, "dims", _readonly(dims))
        object.__setattr__(self, "pose", pose)

    @property
    def frame_label(self) -> str:
        return landmark_frame_label(self.id)

    def pose_array(self) -> FloatArray:
        """(7,) T_base_landmark."""
        return self.pose.as_array()

    def moved_to(self, pose: Pose | ArrayLike) -> Landmark:
        """The same object (id, dims) at another pose in base."""
        return Landmark(self.id, self.dims, pose)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Landmark):
            return NotImplemented
        return (
            self.id == other.id
            and np.array_equal(self.dims, other.dims)
            and np.array_equal(self.pose.as_array(), other.pose.as_array())
        )

    # unhashable (array fields): a class that defines __eq__ gets __hash__ = None


# --------------------------------------------------------------------------- matching


def comparable_dims(dims: ArrayLike, order: DimensionOrder | str = DimensionOrder.FOOTPRINT) -> FloatArray:
    """Dimensions (..., 3) in the order they are compared: as given, or (max(l,w), min(l,w), h)."""
    d = np.asarray(dims, dtype=np.float64)
    if DimensionOrder(order) is DimensionOrder.FIXED:
        return d
    lw = d[..., :2]
    return np.concatenate(
        [lw.max(axis=-1, keepdims=True), lw.min(axis=-1, keepdims=True), d[..., 2:3]], axis=-1
    )


def dimension_distances(
    dims_a: ArrayLike, dims_b: ArrayLike, order: DimensionOrder | str = DimensionOrder.FOOTPRINT
) -> FloatArray:
    """L1 distances [m] (A, B) between every dims row of `dims_a` (A, 3) and of `dims_b` (B, 3)."""
    a = comparable_dims(np.atleast_2d(dims_a), order)
    b = comparable_dims(np.atleast_2d(dims_b), order)
    return np.abs(a[:, None, :] - b[None, :, :]).sum(axis=-1)


@dataclass(frozen=True, slots=True)
class LandmarkMatching:
    """An optimal one-to-one match: demonstration landmark id -> observed landmark id.

    `distances` holds the L1 dimension distance [m] of each matched pair; `threshold_l1_m` and
    `order` say how they were compared.
    """

    assignment: Mapping[str, str]
    distances: Mapping[str, float]
    threshold_l1_m: float
    order: DimensionOrder
    observed_poses: Mapping[str, FloatArray] = field(repr=False)

    def landmark_poses(self) -> dict[str, FloatArray]:
        """Demonstration landmark id -> (7,) pose of its matched object in base (a scenario)."""
        return {ref: self.observed_poses[obs] for ref, obs in self.assignment.items()}


def match_landmarks(
    referenced: Sequence[Landmark],
    observed: Sequence[Landmark],
    *,
    threshold_l1_m: float = MATCH_THRESHOLD_L1_M,
    order: DimensionOrder | str = DimensionOrder.FOOTPRINT,
) -> LandmarkMatching:
    """Match each referenced landmark to a distinct observed object with L1(dims) < threshold.

    The assignment maximises the number of matched pairs, then minimises the total L1 distance
    (linear_sum_assignment on a cost where an inadmissible pair costs more than all admissible
    pairs together).

    Args:
        referenced: the landmarks a demonstration references (ids unique).
        observed: the objects detected in the new scene (ids unique).
        threshold_l1_m: a pair matches when L1 < threshold [m] (strict; see DISTANCE_EPSILON_M).
        order: compare dims as given (FIXED) or as a sorted footprint (FOOTPRINT, the default).

    Returns:
        LandmarkMatching covering every referenced landmark.

    Raises:
        ValidationError: a non-finite or negative threshold, duplicate ids.
        UnmatchedLandmark: some referenced landmark has no admissible object left; the message
            names every such landmark and its best candidate with its distance.
    """
    order = DimensionOrder(order)
    problems: list[tuple[str, object, str]] = []
    if not (isinstance(threshold_l1_m, int | float) and math.isfinite(threshold_l1_m)) or threshold_l1_m < 0:
        problems.append(("threshold_l1_m", threshold_l1_m, "must be a finite number >= 0 [m]"))
    for name, group in (("referenced", referenced), ("observed", observed)):
        ids = [lm.id for lm in group]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            problems.append((f"{name} ids", dup, "must be unique"))
    if problems:
        raise ValidationError.from_problems("landmark matching", problems)
    observed_poses = MappingProxyType({lm.id: lm.pose_array() for lm in observed})
    if not referenced:
        return LandmarkMatching(MappingProxyType({}), MappingProxyType({}), float(threshold_l1_m), order,
                                observed_poses)
    if not observed:
        unmatched = {lm.id: (None, math.inf) for lm in referenced}
        raise UnmatchedLandmark(_unmatched_message(referenced, unmatched, threshold_l1_m, {}), unmatched)

    ref_dims = np.stack([lm.dims for lm in referenced])
    obs_dims = np.stack([lm.dims for lm in observed])
    dist = dimension_distances(ref_dims, obs_dims, order)
    admissible = dist < threshold_l1_m - DISTANCE_EPSILON_M
    big = float(dist[admissible].sum()) + 1.0 + len(referenced)
    cost = np.where(admissible, dist, big + dist)
    # imported here: scipy.optimize costs ~1.5 s to import, and most users of this module
    # (`pbd replay`, the web app's start) never match landmarks
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(cost)
    assignment: dict[str, str] = {}
    distances: dict[str, float] = {}
    taken: dict[str, str] = {}
    for r, c in zip(rows, cols, strict=True):
        if admissible[r, c]:
            assignment[referenced[r].id] = observed[c].id
            distances[referenced[r].id] = float(dist[r, c])
            taken[observed[c].id] = referenced[r].id
    unmatched = {}
    for r, lm in enumerate(referenced):
        if lm.id not in assignment:
            best = int(np.argmin(dist[r]))
            unmatched[lm.id] = (observed[best].id, float(dist[r, best]))
    if unmatched:
        raise UnmatchedLandmark(_unmatched_message(referenced, unmatched, threshold_l1_m, taken), unmatched)
    return LandmarkMatching(
        MappingProxyType(assignment), MappingProxyType(distances), float(threshold_l1_m), order,
        observed_poses,
    )


def _unmatched_message(
    referenced: Sequence[Landmark],
    unmatched: Mapping[str, tuple[str | None, float]],
    threshold: float,
    taken: Mapping[str, str],
) -> str:
    dims = {lm.id: lm.dims for lm in referenced}
    parts = []
    for ref_id, (best, d) in unmatched.items():
        l, w, h = dims[ref_id]
        head = f"landmark {ref_id!r} (dims {l:.3f} x {w:.3f} x {h:.3f} m)"
        if best is None:
            parts.append(f"{head}: no object was observed")
            continue
        note = f", already matched to {taken[best]!r}" if best in taken else ""
        parts.append(f"{head}: best candidate {best!r} at L1 {d:.4f} m{note}")
    return f"no observed object within L1 < {threshold:g} m for: " + "; ".join(parts)


# --------------------------------------------------------------------------- automatic frame


def nearest_landmark(
    position_base: ArrayLike, landmarks: Iterable[Landmark], radius_m: float = AUTO_RELATIVE_RADIUS_M
) -> Landmark | None:
    """The landmark whose centre is nearest to a position (3,) [m] in base, if within radius_m.

    The radius is inclusive; ties go to the first landmark given. None when no landmark is close.
    """
    lms = list(landmarks)
    p = np.asarray(position_base, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValidationError(f"position_base={plain_value(position_base)!r}: expected 3 finite values [m]")
    if not math.isfinite(radius_m) or radius_m < 0:
        raise ValidationError(f"radius_m={radius_m!r}: must be a finite number >= 0 [m]")
    if not lms:
        return None
    centres = np.stack([lm.pose.position for lm in lms])
    d = np.linalg.norm(centres - p, axis=1)
    i = int(np.argmin(d))
    return lms[i] if d[i] <= radius_m + DISTANCE_EPSILON_M else None
