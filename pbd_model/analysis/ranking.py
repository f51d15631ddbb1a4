"""Ranking reachable demonstrations within each test scenario by a score (Fig. 6).

The ranking is a stable lexicographic sort per scenario: higher score first, then the
tie-breaking keys in the order given (higher first), then a random key drawn from an explicit
Generator (the paper: "ties in the score function were broken randomly"). Which tie-breaking keys
a score uses is the domain's decision (pbd_model.scoring); this module only applies it, vectorized
over every (scenario, demonstration) pair at once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["rank_within_groups", "tie_sizes", "top_k_hits"]


def rank_within_groups(
    group: ArrayLike,
    score: ArrayLike,
    tiebreaks: tuple[ArrayLike, ...] = (),
    *,
    rng: np.random.Generator | None = None,
) -> NDArray[np.int64]:
    """1-based rank of every row within its group, best (highest score) first.

    Args:
        group: (M,) group key (e.g. test scenario index) of each row.
        score: (M,) float, higher is better; NaN ranks last.
        tiebreaks: further (M,) keys, higher is better, applied in order among equal scores.
        rng: when given, remaining ties are broken by a uniform random key from it; when None,
            remaining ties keep input order (deterministic).

    Returns:
        (M,) int64 ranks 1 .. size of the group, a permutation within each group.
    """
    g = np.asarray(group)
    s = np.asarray(score, dtype=np.float64)
    m = g.shape[0]
    keys = [np.asarray(k, dtype=np.float64) for k in tiebreaks]
    problems = [
        (name, arr.shape, f"expected ({m},)")
        for name, arr in [("score", s), *[(f"tiebreaks[{i}]", k) for i, k in enumerate(keys)]]
        if arr.shape != (m,)
    ]
    if problems:
        raise ValidationError.from_problems("rank_within_groups", problems)
    _, gid = np.unique(g, return_inverse=True)
    rand = rng.random(m) if rng is not None else np.zeros(m)

    # np.lexsort sorts by the LAST key first; negate so higher is better, NaN -> +inf (last).
    def neg(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(np.isnan(a), np.inf, -a)

    order = np.lexsort((np.arange(m), rand, *[neg(k) for k in reversed(keys)], neg(s), gid))
    sorted_gid = gid[order]
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_gid)) + 1]
    first_pos = np.repeat(starts, np.diff(np.r_[starts, m]))
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m) - first_pos + 1
    return rank


def tie_sizes(group: ArrayLike, score: ArrayLike) -> NDArray[np.int64]:
    """(M,) number of rows of the same group sharing each row's exact score (1 = no tie)."""
    g = np.unique(np.asarray(group), return_inverse=True)[1]
    s = np.unique(np.asarray(score, dtype=np.float64), return_inverse=True)[1]
    key = g.astype(np.int64) * (s.max(initial=0) + 1) + s
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return counts[inv].astype(np.int64)


def top_k_hits(group: ArrayLike, rank: ArrayLike, success: ArrayLike, k: int) -> NDArray[np.bool_]:
    """Per distinct group (sorted), whether any of its rows ranked <= k has success True.

    Args:
        group, rank: as returned for `rank_within_groups`.
        success: (M,) bool (False where not tested).
    """
    _, gid = np.unique(np.asarray(group), return_inverse=True)
    hit = (np.asarray(rank) <= k) & np.asarray(success, dtype=bool)
    return np.bincount(gid, weights=hit.astype(np.float64), minlength=gid.max(initial=-1) + 1) > 0
