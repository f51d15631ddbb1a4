"""Score functions s_o, s_d, s_c of the crowd-fixes paper (equations 1-3) and the choice of the
demonstration to execute in a scenario.

Everything here works on arrays first (the analyses score 465 demonstrations in 1500 scenarios
at once); `align_to_seed`, `demonstration_s_d` and `demonstration_s_c` only turn
`Demonstration` values into these arrays.

Decisions the paper and issue 2 left open (each is a named constant or parameter):

- **s_o** (eq. 1) is the worker's confidence on [0, 1]: percent / 100, or the ordinal scale
  `fail` -> 0.0, `maybe` -> 0.5, `success` -> 1.0 (`ORDINAL_CONFIDENCE`). A missing confidence
  (the worker skipped the question) is NaN, which every ranking here puts below every number.
- **s_d** (eq. 2) is `1 / distance`, where `distance = sum_j w_j * d(theta_0j, theta_ij)` over the
  seed's steps j, both poses expressed in the seed step's frame f. Two variants
  (`SeedDistance`):
    * `pose` (default): `d = |dp| [m] + ROTATION_WEIGHT_M_PER_RAD * geodesic angle [rad]` and
      `w_j = 1 / max(|p_0j|, MIN_OFFSET_M)` for every step, base-relative ones included: equation 2
      read literally (`|theta_0j|` is the seed pose's distance from the origin of its frame).
    * `study_positions`: the original 2014 study code: positions only, `d = |dp|`,
      landmark- (and step-) relative steps weighted by `1 / max(|p_0j|, MIN_OFFSET_M)`,
      base-relative steps by the constant `STUDY_BASE_STEP_WEIGHT` = 6.0 [1/m].
  Steps are paired by stable step id (across both arms; ids are unique in a demonstration).
  When a demonstration moved a step to another frame than the seed's, its pose is re-expressed
  in the seed step's frame in the scene the demonstration was recorded in (for a crowd fix: its
  query scenario), the frame taken as it is in that demonstration (a landmark at its recorded
  pose, a step frame at that demonstration's step); if the demonstration lacks the step that the
  seed's frame names, the step counts as unmatched. A seed step the demonstration deleted, and a
  demonstration step the seed does not have (added, e.g. duplicated), each add
  `UNMATCHED_STEP_TERM` = 1.0: the
  value equation 2 gives a step moved all the way to the origin of its frame
  (`|theta_0j - 0| / |theta_0j| = 1`). Zero distance (a demonstration equal to the seed, up to
  the round-off `ZERO_DISTANCE` of re-expressing a pose in another frame) gives `s_d = +inf`:
  equation 2 exactly, not capped, so an unchanged copy ranks above every fix and
  copies tie with each other (broken by the random key). This is harmless where it matters: an
  unchanged copy is unreachable wherever the seed is, i.e. in every query and test scenario (the
  2014 data has such submissions: 1, 1 and 6 of the fixes of actions 1-3). `seed_distance`
  returns the finite denominator for tables that prefer it.
- **s_c** (eq. 3) is `1 / sum_k |p_ik|` over the demonstration's steps whose frame is not the
  robot base, `|p_ik|` [m] the position offset from the step's reference frame (orientation does
  not make a pose less compact). With at least one relative step and all offsets zero, `+inf`;
  with no relative step at all, 0.0: the score measures robustness to landmark motion, and a
  demonstration without relative steps offers none (it also keeps the value finite).
- **Score functions as a whole** (`ScoreFunction`): two named variants of s_d and s_c.
    * `PAPER_EQUATIONS` ("paper_equations"): equations 2 and 3 as printed: `1 / distance`,
      higher = better, poses at the end-effector frame's origin, distance `pose`; s_o's ties
      are broken by s_d (the paper's recommendation).
    * `STUDY_CODE_2014` ("study_code_2014"): what the 2014 study's code computed for its
      success tests (`success-testing`, `ProgrammedAction.py` / `ActionStepMarker.py`, issue 11):
      both measured at the gripper's marker point (`marker_points`: the end-effector pose moved
      `MARKER_OFFSET_M` = 0.09 m along the gripper's own x axis, so orientation counts through a
      9 cm lever), positions only; s_d = `sum_j w_j |m_0j - m_ij|` with `w_j = 1 / |m_0j|`
      (floored at `MIN_OFFSET_M`) when the seed's step is landmark-relative and
      `STUDY_BASE_STEP_WEIGHT` = 6.0 [1/m] otherwise; s_c = `sum_k |m_ik|` over the steps not
      relative to the base. Both are the totals, LOWER = better (no reciprocal), and ties of
      every score are broken at random (the paper: "ties in the score function were broken
      randomly"), not by s_d. A re-framed or deleted step adds `UNMATCHED_STEP_TERM` as above
      (the 2014 fixes never delete steps; 3 of their 6,000 arm states changed frame).
  `ScoreFunction.scores` computes s_d and s_c of a variant from the aligned arrays and
  `ScoreFunction.ranking_key` turns any score into the higher-is-better key `select_top_k`
  takes.
- **Selection**: among the demonstrations reachable in a scenario, highest score first, ties by
  the tie-break key the caller passes (s_d, as the paper recommends; higher first), remaining
  ties by a uniform random key drawn per (scenario, demonstration) from an explicit
  `numpy.random.Generator`, so ties are broken independently in every scenario, reproducibly
  from the generator's seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.action import Demonstration, FrameKind
from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS, STEP_FRAME_KINDS, ConfidenceScale
from pbd_model.geometry import angle_between, identity, quat_to_matrix, relative, validate_quaternions

__all__ = [
    "FRAME_KINDS",
    "MARKER_OFFSET_M",
    "MIN_OFFSET_M",
    "ORDINAL_CONFIDENCE",
    "PAPER_EQUATIONS",
    "ROTATION_WEIGHT_M_PER_RAD",
    "SCORE_FUNCTIONS",
    "STUDY_BASE_STEP_WEIGHT",
    "STUDY_CODE_2014",
    "UNMATCHED_STEP_TERM",
    "ZERO_DISTANCE",
    "ConfidenceScale",
    "OrdinalConfidence",
    "ScoreFunction",
    "ScorePoint",
    "SeedAlignment",
    "SeedDistance",
    "align_to_seed",
    "compactness_sum",
    "demonstration_s_c",
    "demonstration_s_d",
    "marker_points",
    "s_c",
    "s_d",
    "s_d_from_distance",
    "s_o",
    "seed_distance",
    "seed_distance_terms",
    "select_best",
    "select_top_k",
    "selection_keys",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

ROTATION_WEIGHT_M_PER_RAD: Final = 0.10  # [m/rad]: 1 rad of gripper rotation counts as 10 cm,
# the arc a point one gripper length (~0.1 m) from the gripper frame sweeps.
MIN_OFFSET_M: Final = 0.01  # [m] floor on |p_0j| so a seed pose at its frame's origin has a finite weight
STUDY_BASE_STEP_WEIGHT: Final = 6.0  # [1/m] weight of base-relative steps in the 2014 study's s_d
UNMATCHED_STEP_TERM: Final = 1.0  # [-] s_d term of a deleted or added step (eq. 2 at the frame origin)
MARKER_OFFSET_M: Final = 0.09  # [m] the 2014 GUI's gripper marker: 9 cm along the gripper's x axis
ZERO_DISTANCE: Final = 1e-9  # [-] seed distances at or below this are round-off of an exact copy

FRAME_KINDS: Final = tuple(k.value for k in STEP_FRAME_KINDS)
"""The frame kinds the array functions accept ("base", "landmark", "step"): `words.STEP_FRAME_KINDS`."""


class SeedDistance(StrEnum):
    """The distance on poses used by s_d (equation 2).

    `POSE`: position + weighted geodesic angle at the end-effector origin, every step weighted
    by 1 / |p_0j|. `STUDY_POSITIONS`: positions of the end-effector origin with the 2014
    weights (landmark- and step-relative 1 / |p_0j|, base 6.0): the first round's reading of the
    2014 code, kept for comparison. `STUDY_MARKER`: what the 2014 code measured, positions of
    the marker point (`marker_points`), landmark-relative steps 1 / |m_0j|, all others 6.0.
    """

    POSE = "pose"
    STUDY_POSITIONS = "study_positions"
    STUDY_MARKER = "study_marker"


class ScorePoint(StrEnum):
    """Where on the gripper a step's position is taken: the end-effector frame's origin, or
    the 2014 GUI's marker point `MARKER_OFFSET_M` along the gripper's x axis."""

    END_EFFECTOR = "end_effector"
    MARKER = "marker"


class OrdinalConfidence(StrEnum):
    """The coarse scale the paper recommends for eliciting confidence."""

    FAIL = "fail"
    MAYBE = "maybe"
    SUCCESS = "success"


ORDINAL_CONFIDENCE: Final = {
    OrdinalConfidence.FAIL: 0.0,
    OrdinalConfidence.MAYBE: 0.5,
    OrdinalConfidence.SUCCESS: 1.0,
}


# --------------------------------------------------------------------------- validation helpers


def _check_rng(rng: object, where: str) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValidationError.from_problems(
            where, [("rng", type(rng).__name__, "expected a numpy.random.Generator")]
        )
    return rng


def _check_count(value: object, field: str, where: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < minimum:
        raise ValidationError.from_problems(
            where, [(field, value, f"expected an integer >= {minimum}")]
        )
    return int(value)


def _finite_rows(arr: FloatArray, mask: BoolArray, field: str, cols: tuple[str, ...]) -> list:
    """Problems for non-finite values of arr (..., C) where mask (...) is True."""
    bad = ~np.isfinite(arr) & mask[..., None]
    problems = []
    for idx in np.argwhere(bad)[:20]:
        *row, c = idx.tolist()
        problems.append((f"{field}[{', '.join(map(str, row))}].{cols[c]}", float(arr[tuple(idx)]),
                         "must be finite"))
    return problems


_POSE_COLS = POSE_COLUMNS


def _pose_stack(value: ArrayLike, field: str, where: str, lead: tuple[int | None, ...]) -> FloatArray:
    arr = np.array(value, dtype=np.float64, copy=True)
    ok = arr.ndim == len(lead) + 1 and arr.shape[-1] == 7 and all(
        n is None or n == m for n, m in zip(lead, arr.shape[:-1], strict=False)
    )
    if not ok:
        want = ", ".join("N" if n is None else str(n) for n in lead)
        raise ValidationError.from_problems(
            where, [(f"{field}.shape", arr.shape, f"expected ({want}, 7): x, y, z, qx, qy, qz, qw")]
        )
    return arr


def _frame_kinds(value: ArrayLike, shape: tuple[int, ...], field: str, where: str) -> NDArray[np.str_]:
    kinds = np.asarray(value).astype(str)
    if kinds.shape != shape:
        try:
            kinds = np.broadcast_to(kinds, shape)
        except ValueError:
            raise ValidationError.from_problems(
                where, [(f"{field}.shape", kinds.shape, f"expected {shape} (or broadcastable)")]
            ) from None
    bad = ~np.isin(kinds, FRAME_KINDS)
    if bad.any():
        problems = [
            (f"{field}[{', '.join(map(str, i))}]", str(kinds[tuple(i)]), f"expected one of {FRAME_KINDS}")
            for i in np.argwhere(bad)[:20].tolist()
        ]
        raise ValidationError.from_problems(where, problems)
    return kinds


def _mask(value: ArrayLike | None, shape: tuple[int, ...], field: str, where: str) -> BoolArray:
    if value is None:
        return np.ones(shape, dtype=bool)
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        raise ValidationError.from_problems(where, [(f"{field}.dtype", str(arr.dtype), "expected bool")])
    if arr.shape != shape:
        raise ValidationError.from_problems(where, [(f"{field}.shape", arr.shape, f"expected {shape}")])
    return arr


def _positive_finite(value: object, field: str, where: str, *, allow_zero: bool = True) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]  # any input: a non-number is caught below
    except (TypeError, ValueError):
        raise ValidationError.from_problems(where, [(field, value, "expected a number")]) from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        rule = "expected a finite number >= 0" if allow_zero else "expected a finite number > 0"
        raise ValidationError.from_problems(where, [(field, value, rule)])
    return v


def marker_points(poses: ArrayLike, offset_m: float = MARKER_OFFSET_M) -> FloatArray:
    """The 2014 GUI's gripper marker of each pose: position + R(q) @ (offset_m, 0, 0).

    Args:
        poses: (..., 7) x, y, z [m], qx, qy, qz, qw (unit), in any frame.
        offset_m: [m] distance along the gripper's own x axis.

    Returns:
        (..., 3) the marker point in the same frame [m].
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape[-1:] != (7,):
        raise ValidationError.from_problems(
            "marker_points", [("poses.shape", arr.shape, "expected (..., 7): x, y, z, qx, qy, qz, qw")]
        )
    return arr[..., :3] + offset_m * quat_to_matrix(arr[..., 3:])[..., :, 0]


# --------------------------------------------------------------------------- s_o (equation 1)


def s_o(confidences: ArrayLike, scale: ConfidenceScale | str = ConfidenceScale.PERCENT) -> FloatArray:
    """Equation 1: the worker's own confidence that the fix succeeds, on [0, 1].

    Args:
        confidences: (D,) percentages 0-100 (`scale="percent"`), or `OrdinalConfidence` values /
            the strings "fail", "maybe", "success" (`scale="ordinal"`). None (or NaN for
            percentages) means the worker gave none.
        scale: which of the two.

    Returns:
        (D,) float64: percent / 100, or 0.0 / 0.5 / 1.0; NaN where missing.

    Raises:
        ValidationError: a percentage outside [0, 100] or infinite, or an unknown ordinal word,
            naming the position and the value.
    """
    where = "s_o"
    try:
        scale = ConfidenceScale(scale)
    except ValueError:
        raise ValidationError.from_problems(
            where, [("scale", scale, f"expected one of {[s.value for s in ConfidenceScale]}")]
        ) from None
    values = list(np.asarray(confidences, dtype=object).reshape(-1))
    out = np.full(len(values), np.nan)
    problems = []
    for i, v in enumerate(values):
        if v is None:
            continue
        if scale is ConfidenceScale.PERCENT:
            try:
                f = float(v)
            except (TypeError, ValueError):
                problems.append((f"confidences[{i}]", v, "expected a percentage 0-100"))
                continue
            if np.isnan(f):
                continue
            if not (0.0 <= f <= 100.0):
                problems.append((f"confidences[{i}]", v, "expected a percentage 0-100"))
                continue
            out[i] = f / 100.0
        else:
            try:
                out[i] = ORDINAL_CONFIDENCE[OrdinalConfidence(str(v).strip().lower())]
            except ValueError:
                problems.append(
                    (f"confidences[{i}]", v, f"expected one of {[c.value for c in OrdinalConfidence]}")
                )
    if problems:
        raise ValidationError.from_problems(where, problems)
    return out


# --------------------------------------------------------------------------- s_d (equation 2)


def seed_distance_terms(
    seed_poses: ArrayLike,
    demo_poses: ArrayLike,
    frame_kinds: ArrayLike,
    *,
    present: ArrayLike | None = None,
    variant: SeedDistance | str = SeedDistance.POSE,
    rotation_weight_m_per_rad: float = ROTATION_WEIGHT_M_PER_RAD,
    base_step_weight: float = STUDY_BASE_STEP_WEIGHT,
) -> FloatArray:
    """The per-step terms `w_j * d(theta_0j, theta_ij)` of equation 2's denominator.

    Args:
        seed_poses: (J, 7) the seed's steps, each in its own frame (x, y, z [m], qx, qy, qz, qw).
        demo_poses: (D, J, 7) each demonstration's step with the same step id as seed step j,
            expressed in the SAME frame as seed step j. Rows where `present` is False are ignored
            (they may hold NaN).
        frame_kinds: (J,) the kind of seed step j's frame: "base", "landmark" or "step".
        present: (D, J) bool, False where the demonstration deleted seed step j (default all True).
        variant: `SeedDistance.POSE` or `SeedDistance.STUDY_POSITIONS` (module docstring).
        rotation_weight_m_per_rad: [m/rad] weight of the geodesic angle in the `pose` variant.
        base_step_weight: [1/m] weight of base-relative steps in the `study_positions` variant.

    Returns:
        (D, J) float64 terms; a deleted step's term is `UNMATCHED_STEP_TERM`.

    Raises:
        ValidationError: shapes, non-finite values where present, non-unit quaternions, unknown
            frame kinds, an unknown variant or a negative weight.
    """
    where = "seed_distance"
    try:
        variant = SeedDistance(variant)
    except ValueError:
        raise ValidationError.from_problems(
            where, [("variant", variant, f"expected one of {[v.value for v in SeedDistance]}")]
        ) from None
    w_rot = _positive_finite(rotation_weight_m_per_rad, "rotation_weight_m_per_rad", where)
    w_base = _positive_finite(base_step_weight, "base_step_weight", where)
    seed = _pose_stack(seed_poses, "seed_poses", where, (None,))
    j = seed.shape[0]
    demo = _pose_stack(demo_poses, "demo_poses", where, (None, j))
    d = demo.shape[0]
    kinds = _frame_kinds(frame_kinds, (j,), "frame_kinds", where)
    mask = _mask(present, (d, j), "present", where)
    problems = _finite_rows(seed, np.ones(j, dtype=bool), "seed_poses", _POSE_COLS)
    problems += _finite_rows(demo, mask, "demo_poses", _POSE_COLS)
    if problems:
        raise ValidationError.from_problems(where, problems)
    seed[:, 3:] = validate_quaternions(seed[:, 3:], where=f"{where}: seed_poses quaternion")
    demo = np.where(mask[..., None], demo, seed[None])  # deleted rows: placeholder, term replaced below
    demo[..., 3:] = validate_quaternions(demo[..., 3:], where=f"{where}: demo_poses quaternion")

    if variant is SeedDistance.STUDY_MARKER:
        seed_p, demo_p = marker_points(seed), marker_points(demo)
    else:
        seed_p, demo_p = seed[:, :3], demo[..., :3]
    dp = np.linalg.norm(demo_p - seed_p[None], axis=-1)  # (D, J) [m]
    offset = np.maximum(np.linalg.norm(seed_p, axis=-1), MIN_OFFSET_M)  # (J,) [m]
    weight = 1.0 / offset
    if variant is SeedDistance.POSE:
        dist = dp + w_rot * angle_between(seed[None, :, 3:], demo[..., 3:])
    elif variant is SeedDistance.STUDY_POSITIONS:
        dist = dp
        weight = np.where(kinds == "base", w_base, weight)
    else:
        dist = dp
        weight = np.where(kinds == "landmark", weight, w_base)
    return np.where(mask, weight[None, :] * dist, UNMATCHED_STEP_TERM)


def seed_distance(
    seed_poses: ArrayLike,
    demo_poses: ArrayLike,
    frame_kinds: ArrayLike,
    *,
    present: ArrayLike | None = None,
    n_added: ArrayLike | None = None,
    variant: SeedDistance | str = SeedDistance.POSE,
    rotation_weight_m_per_rad: float = ROTATION_WEIGHT_M_PER_RAD,
    base_step_weight: float = STUDY_BASE_STEP_WEIGHT,
) -> FloatArray:
    """Equation 2's denominator: weighted distance of each demonstration to the seed, (D,) >= 0.

    Args are those of `seed_distance_terms`, plus
        n_added: (D,) int >= 0, the demonstration's steps whose id the seed does not have; each
            adds `UNMATCHED_STEP_TERM`.
    """
    terms = seed_distance_terms(
        seed_poses, demo_poses, frame_kinds, present=present, variant=variant,
        rotation_weight_m_per_rad=rotation_weight_m_per_rad, base_step_weight=base_step_weight,
    )
    total = terms.sum(axis=1)
    if n_added is not None:
        added = np.asarray(n_added)
        if added.shape != total.shape or not np.issubdtype(added.dtype, np.integer) or (added < 0).any():
            raise ValidationError.from_problems(
                "seed_distance",
                [("n_added", added.tolist(), f"expected {total.shape[0]} integers >= 0")],
            )
        total = total + UNMATCHED_STEP_TERM * added
    return total


def s_d_from_distance(distance: ArrayLike) -> FloatArray:
    """`1 / distance`, with `+inf` where the distance is <= `ZERO_DISTANCE` (a copy of the seed)."""
    dist = np.asarray(distance, dtype=np.float64)
    copy = dist <= ZERO_DISTANCE
    return np.where(copy, np.inf, 1.0 / np.where(copy, 1.0, dist))


def s_d(
    seed_poses: ArrayLike,
    demo_poses: ArrayLike,
    frame_kinds: ArrayLike,
    **kwargs: Any,
) -> FloatArray:
    """Equation 2: `1 / seed_distance(...)`, (D,); `+inf` for a demonstration equal to the seed.

    Keyword arguments are those of `seed_distance`.
    """
    return s_d_from_distance(seed_distance(seed_poses, demo_poses, frame_kinds, **kwargs))


# --------------------------------------------------------------------------- s_c (equation 3)


def compactness_sum(
    demo_poses: ArrayLike,
    frame_kinds: ArrayLike,
    *,
    present: ArrayLike | None = None,
    point: ScorePoint | str = ScorePoint.END_EFFECTOR,
) -> tuple[FloatArray, IntArray]:
    """Equation 3's denominator: sum of |p| [m] over steps not relative to the base.

    Args:
        demo_poses: (D, K, 7) each demonstration's steps in their own frames (padded rows where
            `present` is False are ignored and may hold NaN).
        frame_kinds: (D, K) or (K,) frame kind per step.
        present: (D, K) bool, False on padding.
        point: measure |p| at the end-effector origin or at the 2014 marker point.

    Returns:
        ((D,) sum of offsets [m], (D,) number of relative steps counted).
    """
    where = "compactness"
    poses = _pose_stack(demo_poses, "demo_poses", where, (None, None))
    d, k = poses.shape[:2]
    kinds = _frame_kinds(frame_kinds, (d, k), "frame_kinds", where)
    mask = _mask(present, (d, k), "present", where)
    problems = _finite_rows(poses[..., :3], mask, "demo_poses", _POSE_COLS)
    if problems:
        raise ValidationError.from_problems(where, problems)
    counted = mask & (kinds != "base")
    if ScorePoint(point) is ScorePoint.MARKER:
        safe = np.where(counted[..., None], poses, np.array([0, 0, 0, 0, 0, 0, 1.0]))
        where_p = marker_points(safe)
    else:
        where_p = poses[..., :3]
    offsets = np.linalg.norm(np.where(counted[..., None], where_p, 0.0), axis=-1)
    return offsets.sum(axis=1), counted.sum(axis=1).astype(np.int64)


def s_c(demo_poses: ArrayLike, frame_kinds: ArrayLike, *, present: ArrayLike | None = None) -> FloatArray:
    """Equation 3: `1 / sum |p|` over relative steps, (D,) in [1/m].

    `+inf` when every relative step sits at its frame's origin; 0.0 when there is no relative
    step (module docstring).
    """
    total, count = compactness_sum(demo_poses, frame_kinds, present=present)
    with np.errstate(divide="ignore"):
        inv = np.where(total == 0.0, np.inf, 1.0 / total)
    return np.where(count == 0, 0.0, inv)


# --------------------------------------------------------------------------- score functions


@dataclass(frozen=True, slots=True)
class ScoreFunction:
    """One variant of s_d and s_c (s_o is the worker's confidence in every variant).

    Attributes:
        name: the variant's name, stored beside the scores it produced.
        distance: the pose distance s_d uses (`SeedDistance`).
        point: where s_c measures a step's offset (`ScorePoint`).
        higher_is_better: True for the reciprocal form (equations 2-3), False for the 2014
            code's totals (lower = better).
        s_o_tiebreak_by_s_d: ties of s_o are broken by s_d before the random key (the paper's
            recommendation) or only at random (how the 2014 success tests were run).
        description: one line for reports.
    """

    name: str
    distance: SeedDistance
    point: ScorePoint
    higher_is_better: bool
    s_o_tiebreak_by_s_d: bool
    description: str

    def scores(
        self,
        seed_poses: ArrayLike,
        demo_poses: ArrayLike,
        frame_kinds: ArrayLike,
        *,
        present: ArrayLike | None = None,
        n_added: ArrayLike | None = None,
        sc_poses: ArrayLike,
        sc_kinds: ArrayLike,
        sc_present: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """(s_d, s_c), each (D,), in this variant's own orientation (`higher_is_better`).

        Args:
            seed_poses, demo_poses, frame_kinds, present, n_added: as for `seed_distance`.
            sc_poses, sc_kinds, sc_present: as `demo_poses`, `frame_kinds`, `present` of
                `compactness_sum` (each demonstration's own steps).
        """
        dist = seed_distance(
            seed_poses, demo_poses, frame_kinds, present=present, n_added=n_added, variant=self.distance
        )
        total, count = compactness_sum(sc_poses, sc_kinds, present=sc_present, point=self.point)
        if not self.higher_is_better:
            return dist, np.where(count == 0, np.inf, total)  # no relative step: least compact
        with np.errstate(divide="ignore"):
            inv = np.where(total == 0.0, np.inf, 1.0 / total)
        return s_d_from_distance(dist), np.where(count == 0, 0.0, inv)

    def ranking_key(self, values: ArrayLike, score: str) -> FloatArray:
        """The higher-is-better key `select_top_k` takes for `score` ("s_o", "s_d", "s_c")
        computed by this variant (s_o is always higher-is-better); NaN stays NaN."""
        v = np.asarray(values, dtype=np.float64)
        return v if score == "s_o" or self.higher_is_better else -v

    def tiebreak(self, score: str, s_d_values: ArrayLike) -> FloatArray | None:
        """The second key among equal `score` values (higher first), or None (random only)."""
        if score == "s_o" and self.s_o_tiebreak_by_s_d:
            return self.ranking_key(s_d_values, "s_d")
        return None


PAPER_EQUATIONS: Final = ScoreFunction(
    name="paper_equations",
    distance=SeedDistance.POSE,
    point=ScorePoint.END_EFFECTOR,
    higher_is_better=True,
    s_o_tiebreak_by_s_d=True,
    description="equations 1-3 as printed: s_d = 1/sum w|dpose|, s_c = 1/sum|p| at the end "
    "effector, higher = better, s_o ties by s_d then at random",
)
STUDY_CODE_2014: Final = ScoreFunction(
    name="study_code_2014",
    distance=SeedDistance.STUDY_MARKER,
    point=ScorePoint.MARKER,
    higher_is_better=False,
    s_o_tiebreak_by_s_d=False,
    description="the 2014 study's code: s_d = sum w|dm|, s_c = sum|m| at the marker point "
    "(0.09 m along the gripper's x axis), positions only, w = 1/|m_0| for landmark-relative "
    "seed steps and 6.0 otherwise, lower = better, ties at random",
)
SCORE_FUNCTIONS: Final = {f.name: f for f in (PAPER_EQUATIONS, STUDY_CODE_2014)}


# --------------------------------------------------------------------------- selection


def _score_vector(value: ArrayLike, field: str, n: int | None, where: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = "(D,)" if n is None else f"({n},)"
        raise ValidationError.from_problems(where, [(f"{field}.shape", arr.shape, f"expected {want}")])
    return arr


def selection_keys(scores: ArrayLike, tiebreak: ArrayLike | None = None) -> IntArray:
    """Dense rank of each demonstration by (score, tiebreak), 0 = best; equal pairs share a rank.

    Higher is better for both; NaN (no score) ranks below -inf. This is the part of the ordering
    that does not depend on the scenario, computed once for all scenarios.
    """
    where = "selection"
    s = _score_vector(scores, "scores", None, where)
    n = s.shape[0]
    t = np.zeros(n) if tiebreak is None else _score_vector(tiebreak, "tiebreak", n, where)

    def key(a: FloatArray) -> tuple[BoolArray, FloatArray]:
        nan = np.isnan(a)
        return nan, np.where(nan, 0.0, -a)  # ascending sort: numbers first, higher first

    s_nan, s_neg = key(s)
    t_nan, t_neg = key(t)
    order = np.lexsort((t_neg, t_nan, s_neg, s_nan))
    sk = np.stack([s_nan, s_neg, t_nan, t_neg], axis=1)[order]
    new = np.r_[True, np.any(sk[1:] != sk[:-1], axis=1)] if n else np.zeros(0, dtype=bool)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.cumsum(new) - 1
    return rank


def select_top_k(
    scores: ArrayLike,
    tiebreak: ArrayLike | None,
    reachable: ArrayLike,
    k: int,
    rng: np.random.Generator,
) -> IntArray:
    """The k best reachable demonstrations in every scenario.

    Args:
        scores: (D,) the chosen score (s_o, s_d or s_c), higher is better; NaN = no score.
        tiebreak: (D,) second key among equal scores, higher first (pass s_d), or None.
        reachable: (D, S) bool, demonstration d reachable in scenario s.
        k: how many per scenario, >= 0.
        rng: draws one uniform key per (scenario, demonstration) for the remaining ties.

    Returns:
        (S, k) int64 demonstration indices, best first; -1 where fewer than k are reachable.

    Raises:
        ValidationError: shapes, a non-bool `reachable`, a negative or non-integer k, no Generator.
    """
    where = "select_top_k"
    kk = _check_count(k, "k", where)
    gen = _check_rng(rng, where)
    rank = selection_keys(scores, tiebreak)
    d = rank.shape[0]
    reach = np.asarray(reachable)
    if reach.dtype != np.bool_:
        raise ValidationError.from_problems(where, [("reachable.dtype", str(reach.dtype), "expected bool")])
    if reach.ndim != 2 or reach.shape[0] != d:
        raise ValidationError.from_problems(where, [("reachable.shape", reach.shape, f"expected ({d}, S)")])
    s = reach.shape[1]
    # rank + u with u in [0, 1) keeps the rank order and breaks ties uniformly; exact in float64
    # for ranks < 2**52.
    key = rank[None, :] + gen.random((s, d))
    key = np.where(reach.T, key, np.inf)
    kk_eff = min(kk, d)
    if kk_eff == 0:
        return np.full((s, kk), -1, dtype=np.int64)
    if kk_eff < d:
        part = np.argpartition(key, kk_eff - 1, axis=1)[:, :kk_eff]
    else:
        part = np.broadcast_to(np.arange(d), (s, d)).copy()
    part_keys = np.take_along_axis(key, part, axis=1)
    order = np.argsort(part_keys, axis=1, kind="stable")
    top = np.take_along_axis(part, order, axis=1)
    top_keys = np.take_along_axis(part_keys, order, axis=1)
    top = np.where(np.isinf(top_keys), -1, top).astype(np.int64)
    if kk_eff < kk:
        top = np.concatenate([top, np.full((s, kk - kk_eff), -1, dtype=np.int64)], axis=1)
    return top


def select_best(
    scores: ArrayLike, tiebreak: ArrayLike | None, reachable: ArrayLike, rng: np.random.Generator
) -> IntArray:
    """(S,) the top-1 of `select_top_k`; -1 where no demonstration is reachable."""
    return select_top_k(scores, tiebreak, reachable, 1, rng)[:, 0]


# --------------------------------------------------------------------------- demonstrations


@dataclass(frozen=True, slots=True)
class SeedAlignment:
    """Demonstrations paired with the seed's steps by step id, as arrays for `seed_distance`.

    Attributes:
        seed_step_ids: (J,) the seed's step ids, flattened order (arm by arm).
        seed_poses: (J, 7) the seed's steps in their own frames.
        frame_kinds: (J,) the kind of each seed step's frame.
        demo_poses: (D, J, 7) each demonstration's step j in seed step j's frame (NaN if absent).
        present: (D, J) bool, the demonstration has step j (and it could be expressed).
        n_added: (D,) the demonstration's steps whose ids the seed does not have.
    """

    seed_step_ids: tuple[str, ...]
    seed_poses: FloatArray
    frame_kinds: NDArray[np.str_]
    demo_poses: FloatArray
    present: BoolArray
    n_added: IntArray

    def __post_init__(self) -> None:
        for name in ("seed_poses", "frame_kinds", "demo_poses", "present", "n_added"):
            arr = np.array(getattr(self, name), copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


def _pose_in_frame(
    demo: Demonstration, absolute: FloatArray, step_id: str, frame_kind: FrameKind, target: str
) -> FloatArray | None:
    """demo's step `step_id` expressed in the frame (kind, target), in demo's recorded scene
    (`absolute`: demo's steps resolved in it)."""
    step_abs = absolute[demo.index_of(step_id)]
    if frame_kind is FrameKind.BASE:
        frame_abs = identity()
    elif frame_kind is FrameKind.LANDMARK:
        known = {lm.id: lm for lm in demo.landmarks}
        if target not in known:
            return None
        frame_abs = known[target].pose_array()
    else:
        if target not in demo.step_ids:
            return None
        frame_abs = absolute[demo.index_of(target)]
    return relative(frame_abs, step_abs)


def align_to_seed(seed: Demonstration, demonstrations: Sequence[Demonstration]) -> SeedAlignment:
    """Pair every demonstration's steps with the seed's by stable step id (module docstring).

    Raises:
        ValidationError: a non-Demonstration entry.
    """
    bad = [i for i, d in enumerate(demonstrations) if not isinstance(d, Demonstration)]
    if bad or not isinstance(seed, Demonstration):
        raise ValidationError.from_problems(
            "align_to_seed", [("demonstrations", bad or "seed", "expected Demonstration values")]
        )
    seed_steps = seed.all_steps
    j = len(seed_steps)
    d = len(demonstrations)
    poses = np.full((d, j, 7), np.nan)
    present = np.zeros((d, j), dtype=bool)
    added = np.zeros(d, dtype=np.int64)
    seed_ids = set(seed.step_ids)
    for i, demo in enumerate(demonstrations):
        demo_ids = set(demo.step_ids)
        added[i] = len(demo_ids - seed_ids)
        absolute: FloatArray | None = None  # resolved once, only if some frame differs
        for k, ss in enumerate(seed_steps):
            if ss.id not in demo_ids:
                continue
            step = demo.step(ss.id)
            if step.frame == ss.frame:
                poses[i, k] = step.pose_array()
                present[i, k] = True
            else:
                if absolute is None:
                    absolute = demo.resolve(demo.recorded_scenario())
                moved = _pose_in_frame(demo, absolute, ss.id, ss.frame.kind, ss.frame.target)
                if moved is not None:
                    poses[i, k] = moved
                    present[i, k] = True
    return SeedAlignment(
        seed_step_ids=seed.step_ids,
        seed_poses=seed.local_poses,
        frame_kinds=np.array([s.frame.kind.value for s in seed_steps], dtype=str),
        demo_poses=poses,
        present=present,
        n_added=added,
    )


def demonstration_s_d(
    seed: Demonstration,
    demonstrations: Sequence[Demonstration],
    *,
    variant: SeedDistance | str = SeedDistance.POSE,
    rotation_weight_m_per_rad: float = ROTATION_WEIGHT_M_PER_RAD,
    base_step_weight: float = STUDY_BASE_STEP_WEIGHT,
) -> FloatArray:
    """Equation 2 for each demonstration against the seed, (D,); `+inf` for an unchanged copy."""
    al = align_to_seed(seed, demonstrations)
    if len(demonstrations) == 0:
        return np.zeros(0)
    return s_d(
        al.seed_poses, al.demo_poses, al.frame_kinds, present=al.present, n_added=al.n_added,
        variant=variant, rotation_weight_m_per_rad=rotation_weight_m_per_rad,
        base_step_weight=base_step_weight,
    )


def demonstration_s_c(demonstrations: Sequence[Demonstration]) -> FloatArray:
    """Equation 3 for each demonstration, (D,) [1/m]."""
    if len(demonstrations) == 0:
        return np.zeros(0)
    k = max(len(d.step_ids) for d in demonstrations)
    poses = np.zeros((len(demonstrations), k, 7))
    poses[..., 6] = 1.0
    kinds = np.full((len(demonstrations), k), FrameKind.BASE.value, dtype=object)
    present = np.zeros((len(demonstrations), k), dtype=bool)
    for i, demo in enumerate(demonstrations):
        n = len(demo.step_ids)
        poses[i, :n] = demo.local_poses
        kinds[i, :n] = [s.frame.kind.value for s in demo.all_steps]
        present[i, :n] = True
    return s_c(poses, kinds.astype(str), present=present)
