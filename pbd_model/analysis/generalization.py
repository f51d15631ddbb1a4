"""The generalization curve of Fig. 4: share of test scenarios with at least one reachable crowd
demonstration when n demonstrations are drawn at random, mean and std over resamples.

Two protocols:
- `generalization_curve` (ours): one random draw order of the demonstrations per resample,
  shared by every test scenario, evaluated at every n = 1 .. N.
- `generalization_curve_2014` (the 2014 study's analysis, issue 11): for each of 10 sizes
  (`FRACTIONS_2014`: 10 %, 20 %, .. 100 % of the N fixes) and each of 100 runs, a subset of that
  size drawn independently FOR EACH test scenario; the share covered per group, mean and std
  over the runs. Independent subsets per scenario make the runs' shares average over more
  draws, so the std is smaller than ours at the same n.

Vectorized: for each resample, a random permutation ranks the demonstrations; a test scenario is
covered by the first n draws iff the smallest rank among its reachable demonstrations is < n. One
min-reduction per resample gives the whole curve n = 1 .. N at once (no loop over n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = [
    "FRACTIONS_2014",
    "GeneralizationCurve",
    "first_covering_draw",
    "generalization_curve",
    "generalization_curve_2014",
    "sizes_2014",
]

FRACTIONS_2014 = tuple(round(0.1 * k, 1) for k in range(1, 11))  # 10 % .. 100 % of the fixes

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


def sizes_2014(n_demonstrations: int, fractions: tuple[float, ...] = FRACTIONS_2014) -> NDArray[np.int64]:
    """The subset sizes of the 2014 protocol: round(f * N) for each fraction, at least 1."""
    return np.maximum(1, np.rint(np.asarray(fractions) * n_demonstrations)).astype(np.int64)


def generalization_curve_2014(
    reachable: ArrayLike,
    group: ArrayLike,
    *,
    runs: int = 100,
    fractions: tuple[float, ...] = FRACTIONS_2014,
    rng: np.random.Generator,
) -> GeneralizationCurve:
    """Fig. 4 as the 2014 analysis computed it (module docstring).

    A scenario is covered by a random n-subset iff its first reachable demonstration in a random
    order of all D is at position < n; each (run, scenario) gets its own order (the first
    position is the count of keys below the smallest key among its reachable demonstrations).

    Args:
        reachable: (D, T) bool, crowd demonstration d reachable in test scenario t.
        group: (T,) int, the group of each scenario (the 2014 analysis: its file's stratum).
        runs: random runs per size (100).
        fractions: subset sizes as fractions of D.
        rng: the only source of randomness.

    Returns:
        A `GeneralizationCurve` whose `n` are the subset sizes, `difficulties` the groups,
        `resamples` the runs.
    """
    reach = _as_reach(reachable)
    grp = np.asarray(group, dtype=np.int64)
    d, t = reach.shape
    problems = []
    if grp.shape != (t,):
        problems.append(("group.shape", grp.shape, f"expected ({t},)"))
    if d == 0:
        problems.append(("demonstrations", 0, ">= 1"))
    if runs < 1:
        problems.append(("runs", runs, ">= 1"))
    if problems:
        raise ValidationError.from_problems("generalization curve (2014 protocol)", problems)
    sizes = sizes_2014(d, fractions)
    levels, gi = np.unique(grp, return_inverse=True)
    counts = np.bincount(gi, minlength=len(levels))
    first = np.empty((runs, t), dtype=np.int64)
    step = max(1, _CHUNK_CELLS // max(1, d * t))
    for r0 in range(0, runs, step):  # chunks of runs bound memory
        r1 = min(runs, r0 + step)
        keys = rng.random((r1 - r0, t, d))
        lowest = np.where(reach.T[None], keys, np.inf).min(axis=2)  # (R, T)
        first[r0:r1] = (keys < lowest[..., None]).sum(axis=2)  # d when none is reachable
    covered = first[:, None, :] < sizes[None, :, None]  # (R, N, T)
    share = np.stack(
        [covered[:, :, gi == g].sum(axis=2) / counts[g] for g in range(len(levels))], axis=1
    )  # (R, G, N)
    return GeneralizationCurve(
        n=sizes,
        difficulties=levels.astype(np.int64),
        scenarios=counts.astype(np.int64),
        mean=share.mean(axis=0),
        std=share.std(axis=0),
        resamples=runs,
    )
