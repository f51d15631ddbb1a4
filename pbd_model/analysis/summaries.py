"""Grouped mean / standard deviation (questionnaires, Fig. 10) and the histogram of confidence
against difficulty (Fig. 9), on flat numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["CONFIDENCE_BIN_EDGES_PERCENT", "GroupStats", "confidence_histogram", "group_stats"]

# [%] Fig. 9's bins: 0-10, 10-20, ..., 90-100 (100 falls in the last bin).
CONFIDENCE_BIN_EDGES_PERCENT = np.linspace(0.0, 100.0, 11)


@dataclass(frozen=True, slots=True)
class GroupStats:
    """Per distinct key (sorted): count, mean and sample standard deviation (ddof 1; NaN for a
    single value), the convention of questionnaire tables such as Fig. 10 and Table I."""

    keys: NDArray
    count: NDArray[np.int64]
    mean: NDArray[np.float64]
    std: NDArray[np.float64]


def group_stats(key: ArrayLike, value: ArrayLike) -> GroupStats:
    """Mean and std of `value` per `key`; NaN values are ignored (not counted)."""
    k = np.asarray(key)
    v = np.asarray(value, dtype=np.float64)
    if k.shape != v.shape or k.ndim != 1:
        raise ValidationError.from_problems(
            "group stats", [("shape", (k.shape, v.shape), "equal 1-d arrays")]
        )
    ok = np.isfinite(v)
    keys, inv = np.unique(k, return_inverse=True)
    g = len(keys)
    n = np.bincount(inv, weights=ok.astype(float), minlength=g)
    s = np.bincount(inv, weights=np.where(ok, v, 0.0), minlength=g)
    mean = np.divide(s, n, out=np.full(g, np.nan), where=n > 0)
    dev = np.where(ok, v - mean[inv], 0.0)
    ss = np.bincount(inv, weights=dev**2, minlength=g)
    std = np.divide(ss, n - 1, out=np.full(g, np.nan), where=n > 1) ** 0.5
    return GroupStats(keys=keys, count=n.astype(np.int64), mean=mean, std=std)


def confidence_histogram(difficulty: ArrayLike, confidence_percent: ArrayLike) -> tuple[NDArray, NDArray]:
    """Counts of fixes per (difficulty, confidence bin) for Fig. 9.

    Args:
        difficulty: (M,) int, unreachable seed poses in the fix's query scenario.
        confidence_percent: (M,) in [0, 100].

    Returns:
        (difficulties (G,), counts (G, 10)) with bins `CONFIDENCE_BIN_EDGES_PERCENT`.
    """
    d = np.asarray(difficulty, dtype=np.int64)
    c = np.asarray(confidence_percent, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(c) | (c < 0) | (c > 100))
    if bad.size:
        raise ValidationError.from_problems(
            "confidence histogram",
            [(f"confidence_percent[{i}]", float(c[i]), "in [0, 100]") for i in bad[:5]],
        )
    levels, g = np.unique(d, return_inverse=True)
    b = np.clip(np.searchsorted(CONFIDENCE_BIN_EDGES_PERCENT, c, side="right") - 1, 0, 9)
    counts = np.bincount(g * 10 + b, minlength=len(levels) * 10).reshape(len(levels), 10)
    return levels, counts
