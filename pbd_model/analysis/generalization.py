"""The generalization curve of Fig. 4: share of test scenarios with at least one reachable crowd
demonstration when n demonstrations are drawn at random, mean and std over resamples.

Vectorized: for each resample, a random permutation ranks the demonstrations; a test scenario is
covered by the first n draws iff the smallest rank among its reachable demonstrations is < n. One
min-reduction per resample gives the whole curve n = 1 .. N at once (no loop over n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["GeneralizationCurve", "first_covering_draw", "generalization_curve"]

_CHUNK_CELLS = 8_000_000  # cells of the (resamples, demos, scenarios) min-reduction per chunk


@dataclass(frozen=True, slots=True)
class GeneralizationCurve:
    """One line per difficulty: `mean[g, n-1]` is the mean share over resamples of the test
    scenarios of difficulty `difficulties[g]` covered by n random demonstrations; `std` the
    population standard deviation over the resamples (ddof 0, as error bars of the paper).

    Attributes:
        n: (N,) int, 1 .. N demonstrations drawn without replacement.
        difficulties: (G,) int, sorted distinct difficulties of the test scenarios.
        scenarios: (G,) int, number of test scenarios per difficulty.
        mean, std: (G, N) float in [0, 1].
        resamples: number of random permutations used.
    """

    n: NDArray[np.int64]
    difficulties: NDArray[np.int64]
    scenarios: NDArray[np.int64]
    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    resamples: int

    def __post_init__(self) -> None:
        for name in ("n", "difficulties", "scenarios", "mean", "std"):
            arr = np.array(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


def _as_reach(reachable: ArrayLike) -> NDArray[np.bool_]:
    reach = np.asarray(reachable)
    if reach.ndim != 2:
        raise ValidationError.from_problems(
            "reachability matrix", [("shape", reach.shape, "expected (demonstrations, scenarios)")]
        )
    if reach.dtype != np.bool_:
        raise ValidationError.from_problems("reachability matrix", [("dtype", str(reach.dtype), "bool")])
    return reach


def first_covering_draw(reachable: ArrayLike, resamples: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """For each resample and test scenario, the 0-based position in a random draw order of the
    first demonstration reachable in it (`D` when none is).

    Args:
        reachable: (D, T) bool, demonstration d is reachable in test scenario t.
        resamples: number R of random draw orders (permutations of the D demonstrations).
        rng: the only source of randomness.

    Returns:
        (R, T) int64 in [0, D].
    """
    reach = _as_reach(reachable)
    d, t = reach.shape
    if resamples < 1:
        raise ValidationError.from_problems("generalization curve", [("resamples", resamples, ">= 1")])
    # rank[r, i] = position at which demonstration i is drawn in resample r.
    rank = np.argsort(rng.random((resamples, d)), axis=1).argsort(axis=1).astype(np.int64)
    out = np.empty((resamples, t), dtype=np.int64)
    step = max(1, _CHUNK_CELLS // max(1, d * t))
    big = np.int64(d)
    for r0 in range(0, resamples, step):  # chunks of resamples bound memory; not a loop over n
        r1 = min(resamples, r0 + step)
        ranks = np.where(reach[None, :, :], rank[r0:r1, :, None], big)
        out[r0:r1] = ranks.min(axis=1) if d else big
    return out


def generalization_curve(
    reachable: ArrayLike,
    difficulty: ArrayLike,
    *,
    resamples: int = 100,
    rng: np.random.Generator,
) -> GeneralizationCurve:
    """Fig. 4 of the crowd-fixes paper for one action.

    Args:
        reachable: (D, T) bool, crowd demonstration d reachable in test scenario t (seed excluded).
        difficulty: (T,) int, unreachable seed poses of each test scenario.
        resamples: random draw orders (the paper: 100).
        rng: explicit generator (seeded by the caller) so the curve is reproducible.

    Returns:
        The curve for n = 1 .. D. It reaches 1 at n = D for a difficulty iff every scenario of
        that difficulty has at least one reachable demonstration.
    """
    reach = _as_reach(reachable)
    diff = np.asarray(difficulty, dtype=np.int64)
    d, t = reach.shape
    if diff.shape != (t,):
        raise ValidationError.from_problems(
            "generalization curve", [("difficulty.shape", diff.shape, f"expected ({t},)")]
        )
    if d == 0:
        raise ValidationError.from_problems("generalization curve", [("demonstrations", 0, ">= 1")])
    first = first_covering_draw(reach, resamples, rng)  # (R, T)
    levels, group = np.unique(diff, return_inverse=True)
    g = len(levels)
    counts = np.bincount(group, minlength=g)
    # hist[r, g, k] = scenarios of group g first covered at draw k (k = D: never).
    idx = (np.arange(resamples)[:, None] * g + group[None, :]) * (d + 1) + first
    hist = np.bincount(idx.ravel(), minlength=resamples * g * (d + 1)).reshape(resamples, g, d + 1)
    covered = np.cumsum(hist[:, :, :d], axis=2) / counts[None, :, None]  # (R, G, D): n = k + 1
    return GeneralizationCurve(
        n=np.arange(1, d + 1, dtype=np.int64),
        difficulties=levels.astype(np.int64),
        scenarios=counts.astype(np.int64),
        mean=covered.mean(axis=0),
        std=covered.std(axis=0),
        resamples=resamples,
    )
