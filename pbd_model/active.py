"""Active learning of crowd queries: sample scenarios where the seed needs fixing, grade them by
difficulty, choose a batch balanced across difficulties, or choose queries one at a time.

Pure: the reachability of the seed is an `oracle(landmark_poses (S, L, 7)) -> (S, J) bool`
passed in (J = the seed's steps, in a fixed order), randomness an explicit `numpy.random.Generator`.

The prior (the paper: "uniformly sample possible landmark configurations from a prior"): every
landmark independently gets x, y uniform in the caller's rectangle of the table [m, base frame],
yaw uniform on [-pi, pi), no roll or pitch, and rests on the table: z = table height + h / 2.
The paper's three discard rules, exactly:
  1. `overlap`: the oriented footprints (l x w rectangles, closed: touching counts) of two
     landmarks intersect (exact separating-axis test);
  2. `all_reachable`: every seed pose is reachable (the seed needs no fix);
  3. `none_reachable`: no seed pose is reachable (the seed is unlikely to be fixable).
Difficulty = number of unreachable seed poses (1 .. J-1 after the discards). Sampling continues
until every difficulty 1 .. J-1 holds `per_difficulty` candidates, or `max_draws` scenarios have
been drawn (difficulties that are rare or impossible for a seed then hold fewer; the pool says so).

Incremental queries (the paper's second limitation) need a model of how a fix made in query q
generalises to another scenario t. The model here uses the seed's per-step unreachability
pattern U (the set of seed steps unreachable in a scenario): a worker fixes the steps marked
unreachable, so
    P(fix in q reaches t) = |U_t| / |U_q|  if U_t is a subset of U_q  (Jaccard of the patterns),
                            0              otherwise (a step t needs fixed was left as the seed's),
optionally multiplied by a Gaussian kernel on the landmark poses (`landmark_kernel`). The next
query maximises the expected number of scenarios that no collected fix reaches yet; candidates a
fix already reaches are never asked (the limitation's "avoid queries for instances that were
solved previously"), and querying stops at a coverage threshold.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError
from pbd_model.geometry import quat_to_matrix

__all__ = [
    "CandidatePool",
    "DiscardReason",
    "ReachabilityOracle",
    "SamplerSettings",
    "balanced_allocation",
    "classify_scenarios",
    "coverage",
    "difficulty",
    "expected_new_coverage",
    "footprints_overlap",
    "landmark_kernel",
    "landmarks_overlap",
    "next_query",
    "pattern_generalisation",
    "sample_landmark_poses",
    "sample_query_candidates",
    "select_balanced",
    "simulate_queries",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

ReachabilityOracle = Callable[[FloatArray], ArrayLike]
"""oracle(landmark_poses (S, L, 7) in the base frame) -> (S, J) bool: seed step j reachable."""

DEFAULT_BATCH_SIZE: Final = 1024  # scenarios drawn (and passed to the oracle) per round


class DiscardReason(StrEnum):
    """Why a sampled scenario is not a query candidate (the paper's three rules)."""

    OVERLAP = "overlap"
    ALL_REACHABLE = "all_reachable"
    NONE_REACHABLE = "none_reachable"


# --------------------------------------------------------------------------- validation helpers


def _problem(where: str, field_: str, value: object, rule: str) -> ValidationError:
    return ValidationError.from_problems(where, [(field_, value, rule)])


def _int(value: object, field_: str, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < minimum:
        raise _problem(where, field_, value, f"expected an integer >= {minimum}")
    return int(value)


def _rng(rng: object, where: str) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise _problem(where, "rng", type(rng).__name__, "expected a numpy.random.Generator")
    return rng


def _bool2(value: ArrayLike, field_: str, where: str, shape: tuple[int | None, int | None]) -> BoolArray:
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        raise _problem(where, f"{field_}.dtype", str(arr.dtype), "expected bool")
    if arr.ndim != 2 or any(n is not None and n != m for n, m in zip(shape, arr.shape, strict=True)):
        want = ", ".join("N" if n is None else str(n) for n in shape)
        raise _problem(where, f"{field_}.shape", arr.shape, f"expected ({want})")
    return arr


def _dims(value: ArrayLike, where: str) -> FloatArray:
    dims = np.asarray(value, dtype=np.float64)
    if dims.ndim != 2 or dims.shape[1] != 3 or dims.shape[0] < 1:
        raise _problem(where, "landmark_dims.shape", dims.shape, "expected (L, 3): l, w, h [m], L >= 1")
    bad = ~np.isfinite(dims) | (dims <= 0)
    if bad.any():
        problems = [
            (f"landmark_dims[{i}].{'lwh'[c]}", float(dims[i, c]), "must be finite and > 0 [m]")
            for i, c in np.argwhere(bad)[:20].tolist()
        ]
        raise ValidationError.from_problems(where, problems)
    return dims


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- sampler settings


@dataclass(frozen=True, slots=True)
class SamplerSettings:
    """Everything that determines a candidate pool, storable in an event (`as_record`).

    Attributes:
        x_min_m, x_max_m, y_min_m, y_max_m: the table rectangle landmarks are placed in [m],
            robot base frame; min < max.
        table_height_m: z of the table surface in the base frame [m].
        per_difficulty: candidates wanted for each difficulty 1 .. J-1.
        max_draws: the most scenarios drawn before sampling stops short.
        random_seed: seed of the Generator the sampler uses (numpy default_rng), >= 0.
        batch_size: scenarios drawn and checked per round; part of the value because it changes
            which draws the seed produces.

    Raises:
        ValidationError: naming every bad field and its value (non-finite, empty rectangle,
            negative counts).
    """

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    table_height_m: float
    per_difficulty: int
    random_seed: int
    max_draws: int = 200_000
    batch_size: int = DEFAULT_BATCH_SIZE

    def __post_init__(self) -> None:
        problems: list[tuple[str, object, str]] = []
        for name in ("x_min_m", "x_max_m", "y_min_m", "y_max_m", "table_height_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) \
                    or not np.isfinite(v):
                problems.append((name, v, "expected a finite number [m]"))
            else:
                object.__setattr__(self, name, float(v))
        if not problems:
            if not self.x_min_m < self.x_max_m:
                problems.append(("x_max_m", self.x_max_m, f"empty region: must be > x_min_m={self.x_min_m}"))
            if not self.y_min_m < self.y_max_m:
                problems.append(("y_max_m", self.y_max_m, f"empty region: must be > y_min_m={self.y_min_m}"))
        for name, minimum in (("per_difficulty", 1), ("random_seed", 0), ("max_draws", 1), ("batch_size", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or int(v) < minimum:
                problems.append((name, v, f"expected an integer >= {minimum}"))
            else:
                object.__setattr__(self, name, int(v))
        if problems:
            raise ValidationError.from_problems("SamplerSettings", problems)

    def as_record(self) -> dict[str, float | int]:
        """Flat primitive fields, for an event payload."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> SamplerSettings:
        """From `as_record()`'s mapping (a payload's values: the constructor checks them)."""
        return cls(**record)

    def generator(self) -> np.random.Generator:
        """A fresh Generator seeded with `random_seed` (the one the sampler uses by default)."""
        return np.random.default_rng(self.random_seed)


# --------------------------------------------------------------------------- prior and geometry


def sample_landmark_poses(
    settings: SamplerSettings, landmark_dims: ArrayLike, n: int, rng: np.random.Generator
) -> FloatArray:
    """Draw n scenarios from the prior: (n, L, 7) landmark poses in the base frame.

    x, y uniform in the settings' rectangle, yaw uniform on [-pi, pi), z = table + h/2.
    """
    where = "sample_landmark_poses"
    dims = _dims(landmark_dims, where)
    n = _int(n, "n", where, 0)
    gen = _rng(rng, where)
    n_l = dims.shape[0]
    x = gen.uniform(settings.x_min_m, settings.x_max_m, (n, n_l))
    y = gen.uniform(settings.y_min_m, settings.y_max_m, (n, n_l))
    yaw = gen.uniform(-np.pi, np.pi, (n, n_l))
    out = np.zeros((n, n_l, 7))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = settings.table_height_m + 0.5 * dims[:, 2]
    out[..., 5] = np.sin(0.5 * yaw)
    out[..., 6] = np.cos(0.5 * yaw)
    return out


def footprints_overlap(
    poses_a: ArrayLike, dims_a: ArrayLike, poses_b: ArrayLike, dims_b: ArrayLike
) -> BoolArray:
    """Whether the table footprints of boxes a and b intersect (closed rectangles: touching counts).

    Each footprint is the l x w rectangle centred at the box's (x, y), turned by the yaw of the
    box's x-axis; exact for boxes resting on the table (rotation about z only), which is what the
    sampler produces. Separating-axis test over the four edge normals; shapes broadcast.

    Args:
        poses_a, poses_b: (..., 7) box poses in the base frame.
        dims_a, dims_b: (..., 3) l, w, h [m].

    Returns:
        (...) bool.
    """
    pa = np.asarray(poses_a, dtype=np.float64)
    pb = np.asarray(poses_b, dtype=np.float64)
    ha = 0.5 * np.asarray(dims_a, dtype=np.float64)[..., :2]
    hb = 0.5 * np.asarray(dims_b, dtype=np.float64)[..., :2]

    def axes(p: FloatArray) -> FloatArray:
        xa = quat_to_matrix(p[..., 3:])[..., :2, 0]  # box x-axis in the table plane
        yaw = np.arctan2(xa[..., 1], xa[..., 0])
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], axis=-2)  # (..., 2 axes, 2)

    ua, ub = axes(pa), axes(pb)
    normals = np.concatenate(np.broadcast_arrays(ua, ub), axis=-2)  # (..., 4, 2)
    d = (pb[..., :2] - pa[..., :2])[..., None, :]
    dist = np.abs((normals * d).sum(-1))  # (..., 4)
    ra = (np.abs(np.einsum("...kc,...ac->...ka", normals, ua)) * ha[..., None, :]).sum(-1)
    rb = (np.abs(np.einsum("...kc,...ac->...ka", normals, ub)) * hb[..., None, :]).sum(-1)
    # Tiny slack so a shared edge computed with rounding still counts as touching.
    separated = dist > ra + rb + 1e-12
    return ~separated.any(axis=-1)


def landmarks_overlap(landmark_poses: ArrayLike, landmark_dims: ArrayLike) -> BoolArray:
    """(S,) whether any two landmarks of each scenario (S, L, 7) have intersecting footprints."""
    poses = np.asarray(landmark_poses, dtype=np.float64)
    dims = np.asarray(landmark_dims, dtype=np.float64)
    n_l = dims.shape[0]
    if n_l < 2:
        return np.zeros(poses.shape[0], dtype=bool)
    i, j = np.triu_indices(n_l, k=1)
    return np.asarray(footprints_overlap(poses[:, i], dims[i], poses[:, j], dims[j]).any(axis=1))


def difficulty(seed_reachable: ArrayLike) -> IntArray:
    """(S,) number of seed poses unreachable in each scenario, from (S, J) bool reachability."""
    reach = _bool2(seed_reachable, "seed_reachable", "difficulty", (None, None))
    return (~reach).sum(axis=1).astype(np.int64)


def classify_scenarios(overlap: ArrayLike, seed_reachable: ArrayLike) -> NDArray[np.object_]:
    """(S,) the first discard rule each scenario breaks (a `DiscardReason`), or None to keep it.

    Args:
        overlap: (S,) bool, from `landmarks_overlap`.
        seed_reachable: (S, J) bool, the oracle's answer (ignored where overlap is True).
    """
    ov = np.asarray(overlap, dtype=bool)
    reach = _bool2(seed_reachable, "seed_reachable", "classify_scenarios", (ov.shape[0], None))
    out = np.full(ov.shape[0], None, dtype=object)
    out[reach.all(axis=1)] = DiscardReason.ALL_REACHABLE
    out[~reach.any(axis=1)] = DiscardReason.NONE_REACHABLE
    out[ov] = DiscardReason.OVERLAP
    return out


# --------------------------------------------------------------------------- candidate pool


@dataclass(frozen=True, slots=True)
class CandidatePool:
    """Query candidates kept by the sampler, with what it drew and discarded (arrays read-only).

    Attributes:
        settings: the sampler settings (with the random seed) that reproduce this pool.
        landmark_poses: (N, L, 7) kept scenarios, base frame, in the order they were drawn.
        seed_reachable: (N, J) bool, seed step j reachable.
        difficulty: (N,) unreachable seed poses, 1 .. J-1.
        n_drawn: scenarios drawn in total.
        discarded: count per `DiscardReason`.
        n_surplus: valid scenarios dropped because their difficulty already had enough.
    """

    settings: SamplerSettings
    landmark_poses: FloatArray
    seed_reachable: BoolArray
    difficulty: IntArray
    n_drawn: int
    discarded: dict[DiscardReason, int] = field(default_factory=dict)
    n_surplus: int = 0

    def __post_init__(self) -> None:
        for name in ("landmark_poses", "seed_reachable", "difficulty"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def n_steps(self) -> int:
        return int(self.seed_reachable.shape[1])

    def counts_by_difficulty(self) -> dict[int, int]:
        """Candidates per difficulty 1 .. J-1 (zeros included)."""
        counts = np.bincount(self.difficulty, minlength=self.n_steps)
        return {d: int(counts[d]) for d in range(1, self.n_steps)}


def _call_oracle(oracle: ReachabilityOracle, poses: FloatArray, n_steps: int | None) -> BoolArray:
    got = np.asarray(oracle(poses))
    if got.dtype != np.bool_ or got.ndim != 2 or got.shape[0] != poses.shape[0] or (
        n_steps is not None and got.shape[1] != n_steps
    ):
        want = f"({poses.shape[0]}, {'J' if n_steps is None else n_steps}) bool"
        raise _problem("oracle", "result", f"{got.dtype}{got.shape}", f"expected {want}")
    if got.shape[1] < 2:
        raise _problem(
            "oracle", "result.shape", got.shape, "a seed needs >= 2 steps to have a difficulty 1..J-1"
        )
    return got


def sample_query_candidates(
    settings: SamplerSettings,
    landmark_dims: ArrayLike,
    oracle: ReachabilityOracle,
    *,
    rng: np.random.Generator | None = None,
) -> CandidatePool:
    """Sample from the prior and keep scenarios that pass the three discard rules.

    Args:
        settings: the region, table height, targets and random seed.
        landmark_dims: (L, 3) l, w, h [m] of the landmarks the seed references, in the order the
            oracle expects them.
        oracle: seed reachability (module docstring); called only on non-overlapping scenarios,
            in batches of at most `settings.batch_size`.
        rng: the Generator; default `settings.generator()`, so the pool is reproducible from the
            stored settings alone.

    Returns:
        The pool; every difficulty 1 .. J-1 holds at most `per_difficulty` candidates, fewer only
        if `max_draws` ran out.
    """
    where = "sample_query_candidates"
    dims = _dims(landmark_dims, where)
    gen = settings.generator() if rng is None else _rng(rng, where)
    kept_poses: list[FloatArray] = []
    kept_reach: list[BoolArray] = []
    kept_diff: list[IntArray] = []
    counts: dict[int, int] = {}
    n_steps: int | None = None
    discarded = {r: 0 for r in DiscardReason}
    drawn = surplus = 0
    while drawn < settings.max_draws:
        n = min(settings.batch_size, settings.max_draws - drawn)
        poses = sample_landmark_poses(settings, dims, n, gen)
        drawn += n
        overlap = landmarks_overlap(poses, dims)
        discarded[DiscardReason.OVERLAP] += int(overlap.sum())
        ok = poses[~overlap]
        if ok.shape[0] == 0:
            continue
        reach = _call_oracle(oracle, ok, n_steps)
        if n_steps is None:
            n_steps = int(reach.shape[1])
            counts = dict.fromkeys(range(1, n_steps), 0)
        n_reach = reach.sum(axis=1)
        all_r = n_reach == n_steps
        none_r = n_reach == 0
        discarded[DiscardReason.ALL_REACHABLE] += int(all_r.sum())
        discarded[DiscardReason.NONE_REACHABLE] += int(none_r.sum())
        valid = np.flatnonzero(~all_r & ~none_r)
        diff = n_steps - n_reach[valid]
        # Keep, in draw order, the first scenarios of each difficulty until it holds enough.
        take = np.zeros(valid.shape[0], dtype=bool)
        for d in np.unique(diff):
            idx = np.flatnonzero(diff == d)
            room = max(settings.per_difficulty - counts[int(d)], 0)
            take[idx[:room]] = True
            counts[int(d)] += min(room, idx.shape[0])
        surplus += int((~take).sum())
        kept_poses.append(ok[valid[take]])
        kept_reach.append(reach[valid[take]])
        kept_diff.append(diff[take].astype(np.int64))
        if min(counts.values()) >= settings.per_difficulty:
            break
    n_l = dims.shape[0]
    j = n_steps or 0
    return CandidatePool(
        settings=settings,
        landmark_poses=np.concatenate(kept_poses) if kept_poses else np.zeros((0, n_l, 7)),
        seed_reachable=np.concatenate(kept_reach) if kept_reach else np.zeros((0, j), dtype=bool),
        difficulty=np.concatenate(kept_diff) if kept_diff else np.zeros(0, dtype=np.int64),
        n_drawn=drawn,
        discarded=discarded,
        n_surplus=surplus,
    )


# --------------------------------------------------------------------------- balanced batch


def balanced_allocation(available: dict[int, int], budget: int) -> dict[int, int]:
    """How many queries each difficulty gets: as equal as the candidates allow.

    Water-filling: every level gets the same share, a level with fewer candidates gives its
    unused share to the others; the remainder of an uneven split goes to the easiest levels
    first (lowest difficulty), a deterministic rule. The total is min(budget, candidates).

    Raises:
        ValidationError: a negative budget or a negative count.
    """
    where = "balanced_allocation"
    budget = _int(budget, "budget", where, 0)
    for level, n in available.items():
        _int(n, f"available[{level}]", where, 0)
    levels = sorted(available)
    alloc = {lv: 0 for lv in levels}
    left = min(budget, sum(available.values()))
    open_levels = [lv for lv in levels if available[lv] > 0]
    while left > 0 and open_levels:
        share, extra = divmod(left, len(open_levels))
        for i, lv in enumerate(open_levels):  # easiest first gets the remainder
            give = min(share + (1 if i < extra else 0), available[lv] - alloc[lv])
            alloc[lv] += give
            left -= give
        open_levels = [lv for lv in open_levels if alloc[lv] < available[lv]]
    return alloc


def select_balanced(
    difficulties: ArrayLike,
    budget: int,
    rng: np.random.Generator,
    *,
    levels: ArrayLike | None = None,
) -> IntArray:
    """A batch of query candidates balanced across difficulty (the paper's batch mode).

    Args:
        difficulties: (N,) difficulty of each candidate.
        budget: number of queries (demonstrations) to ask for, >= 0.
        rng: picks which candidates of a level are asked.
        levels: the difficulties to balance over (default: those present).

    Returns:
        (min(budget, candidates in levels),) candidate indices sorted by difficulty (easiest
        first), random order within a level; allocation as in `balanced_allocation`.
    """
    where = "select_balanced"
    gen = _rng(rng, where)
    diff = np.asarray(difficulties)
    if diff.ndim != 1 or (diff.size and not np.issubdtype(diff.dtype, np.integer)):
        raise _problem(where, "difficulties", f"{diff.dtype}{diff.shape}", "expected (N,) integers")
    lv = np.unique(diff) if levels is None else np.unique(np.asarray(levels, dtype=np.int64))
    alloc = balanced_allocation({int(v): int((diff == v).sum()) for v in lv}, budget)
    picked = [gen.permutation(np.flatnonzero(diff == v))[: alloc[int(v)]] for v in lv]
    return np.concatenate(picked).astype(np.int64) if picked else np.zeros(0, dtype=np.int64)


# --------------------------------------------------------------------------- incremental queries


def pattern_generalisation(unreachable_queries: ArrayLike, unreachable_targets: ArrayLike) -> FloatArray:
    """The model's P(a fix made in query q is reachable in target t), (Nq, Nt) in [0, 1].

    `|U_t| / |U_q|` when the seed steps unreachable in t are a subset of those unreachable in q
    (so equal patterns give 1), else 0. A target where the seed is fully reachable (U_t empty)
    gets 1: it needs no fix.

    Args:
        unreachable_queries: (Nq, J) bool, seed step j unreachable in candidate q.
        unreachable_targets: (Nt, J) bool, the same for the scenarios to cover.
    """
    where = "pattern_generalisation"
    uq = _bool2(unreachable_queries, "unreachable_queries", where, (None, None))
    ut = _bool2(unreachable_targets, "unreachable_targets", where, (None, uq.shape[1]))
    uq_i, ut_i = uq.astype(np.int64), ut.astype(np.int64)
    inter = uq_i @ ut_i.T  # (Nq, Nt) |U_q & U_t|
    n_q = uq_i.sum(1)[:, None]
    n_t = ut_i.sum(1)[None, :]
    subset = inter == n_t
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(n_q > 0, n_t / np.maximum(n_q, 1), 1.0)
    return np.where(subset, np.where(n_t == 0, 1.0, ratio), 0.0)


def landmark_kernel(
    poses_queries: ArrayLike,
    poses_targets: ArrayLike,
    *,
    length_scale_m: float = 0.15,
    yaw_weight_m_per_rad: float = 0.10,
) -> FloatArray:
    """Gaussian similarity of landmark configurations, (Nq, Nt) in (0, 1].

    `exp(-D^2 / (2 length_scale^2))`, D^2 summed over landmarks of (position distance [m])^2 +
    (yaw_weight * yaw difference on the circle [rad])^2. Multiply it into
    `pattern_generalisation` to say that fixes transfer to nearby configurations.
    """
    where = "landmark_kernel"
    pq = np.asarray(poses_queries, dtype=np.float64)
    pt = np.asarray(poses_targets, dtype=np.float64)
    if pq.ndim != 3 or pq.shape[2] != 7 or pt.shape[1:] != pq.shape[1:]:
        raise _problem(where, "poses.shape", (pq.shape, pt.shape), "expected (Nq, L, 7) and (Nt, L, 7)")
    for name, v in (("length_scale_m", length_scale_m), ("yaw_weight_m_per_rad", yaw_weight_m_per_rad)):
        if not np.isfinite(v) or v <= 0:
            raise _problem(where, name, v, "expected a finite number > 0")

    def yaw(p: FloatArray) -> FloatArray:
        x = quat_to_matrix(p[..., 3:])[..., :2, 0]
        return np.arctan2(x[..., 1], x[..., 0])

    dpos = ((pq[:, None, :, :3] - pt[None, :, :, :3]) ** 2).sum(-1)  # (Nq, Nt, L)
    dyaw = np.angle(np.exp(1j * (yaw(pq)[:, None] - yaw(pt)[None])))
    d2 = (dpos + (yaw_weight_m_per_rad * dyaw) ** 2).sum(-1)
    return np.exp(-d2 / (2.0 * length_scale_m**2))


def coverage(fix_reachable: ArrayLike, n_targets: int | None = None) -> BoolArray:
    """(Nt,) targets reached by at least one fix, from (F, Nt) bool (F may be 0)."""
    arr = np.asarray(fix_reachable)
    if arr.size == 0:
        n = arr.shape[1] if arr.ndim == 2 else (n_targets or 0)
        return np.zeros(n, dtype=bool)
    return np.asarray(_bool2(arr, "fix_reachable", "coverage", (None, n_targets)).any(axis=0))


def expected_new_coverage(generalisation: ArrayLike, covered: ArrayLike) -> FloatArray:
    """(Nq,) expected number of not-yet-covered targets a fix in each query would reach."""
    g = np.asarray(generalisation, dtype=np.float64)
    c = np.asarray(covered, dtype=bool)
    if g.ndim != 2 or c.shape != (g.shape[1],):
        raise _problem("expected_new_coverage", "shapes", (g.shape, c.shape), "expected (Nq, Nt) and (Nt,)")
    return g @ (~c).astype(np.float64)


def next_query(
    generalisation: ArrayLike,
    covered: ArrayLike,
    available: ArrayLike,
    rng: np.random.Generator,
    *,
    coverage_threshold: float = 1.0,
) -> int | None:
    """The candidate whose fix is expected to cover the most targets no fix reaches yet.

    Args:
        generalisation: (Nq, Nt) model probabilities (`pattern_generalisation`, optionally times
            `landmark_kernel`).
        covered: (Nt,) bool, targets some collected fix already reaches (observed, not modelled).
        available: (Nq,) bool, candidates that may still be asked (not asked before and not
            already reached by a fix: the caller decides; `simulate_queries` does both).
        rng: breaks ties between equally good candidates.
        coverage_threshold: stop (return None) once this share of the targets is covered.

    Returns:
        A candidate index, or None when the threshold is met or nothing is available. When the
        model expects no gain from any available candidate (it knows nothing useful), a uniform
        choice among the available ones, so an uninformed model degrades to random choice.
    """
    where = "next_query"
    gen = _rng(rng, where)
    if not (0.0 <= float(coverage_threshold) <= 1.0):
        raise _problem(where, "coverage_threshold", coverage_threshold, "expected a share in [0, 1]")
    cov = np.asarray(covered, dtype=bool)
    avail = np.asarray(available)
    gain = expected_new_coverage(generalisation, cov)
    if avail.dtype != np.bool_ or avail.shape != gain.shape:
        raise _problem(where, "available", f"{avail.dtype}{avail.shape}", f"expected ({gain.shape[0]},) bool")
    if cov.size and cov.mean() >= coverage_threshold:
        return None
    if not avail.any():
        return None
    gain = np.where(avail, gain, -np.inf)
    best = gain.max()
    ties = np.flatnonzero(gain == best)
    return int(ties[gen.integers(ties.shape[0])])


def simulate_queries(
    outcome: ArrayLike,
    budget: int,
    rng: np.random.Generator,
    *,
    strategy: str,
    generalisation: ArrayLike | None = None,
    candidate_target: ArrayLike | None = None,
) -> tuple[IntArray, FloatArray]:
    """Play a query strategy against known outcomes, to compare strategies.

    Args:
        outcome: (Nq, Nt) bool, ground truth: the fix the crowd gives in candidate q is reachable
            in target t (from a simulated crowd, or the study's fixes).
        budget: queries to make, >= 0.
        rng: the strategy's randomness.
        strategy: "incremental" (`next_query` with `generalisation`, after each answer the
            observed outcome row updates coverage) or "random" (uniform over candidates not yet
            asked, the batch baseline without a model).
        generalisation: (Nq, Nt) model, required for "incremental".
        candidate_target: (Nq,) the target index each candidate is (or -1): candidates whose
            target is already covered are not asked by "incremental". Default: candidate q is
            target q when Nq == Nt, else none.

    Returns:
        (queries asked in order (<= budget,), coverage share after 0 .. len(queries) queries).
    """
    where = "simulate_queries"
    truth = _bool2(outcome, "outcome", where, (None, None))
    n_q, n_t = truth.shape
    budget = _int(budget, "budget", where, 0)
    gen = _rng(rng, where)
    if strategy not in ("incremental", "random"):
        raise _problem(where, "strategy", strategy, "expected 'incremental' or 'random'")
    if strategy == "incremental":
        if generalisation is None:
            raise _problem(where, "generalisation", None, "required by the incremental strategy")
        model = np.asarray(generalisation, dtype=np.float64)
        if model.shape != truth.shape:
            raise _problem(where, "generalisation.shape", model.shape, f"expected {truth.shape}")
    if candidate_target is None:
        ct = np.arange(n_q) if n_q == n_t else np.full(n_q, -1)
    else:
        ct = np.asarray(candidate_target, dtype=np.int64)
    covered = np.zeros(n_t, dtype=bool)
    asked = np.zeros(n_q, dtype=bool)
    order: list[int] = []
    curve = [0.0]
    for _ in range(budget):
        if strategy == "random":
            free = np.flatnonzero(~asked)
            if free.size == 0:
                break
            q = int(free[gen.integers(free.size)])
        else:
            solved = np.where(ct >= 0, covered[np.maximum(ct, 0)], False)
            q_or_none = next_query(model, covered, ~asked & ~solved, gen)
            if q_or_none is None:
                break
            q = q_or_none
        asked[q] = True
        covered |= truth[q]
        order.append(q)
        curve.append(float(covered.mean()) if n_t else 0.0)
    return np.asarray(order, dtype=np.int64), np.asarray(curve)
