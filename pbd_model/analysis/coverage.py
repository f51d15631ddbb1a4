"""Full-data coverage per difficulty (Fig. 5): the share of test scenarios made reachable by at
least one crowd demonstration, and the share of crowd demonstrations reachable in a test scenario
(mean and std over the scenarios of that difficulty)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["Coverage", "coverage_by_difficulty"]


@dataclass(frozen=True, slots=True)
class Coverage:
    """Per difficulty `difficulties[g]`: `scenarios[g]` test scenarios, `covered_share[g]` of them
    with a reachable demonstration (Fig. 5 left), and the per-scenario share of demonstrations
    reachable, mean `demo_share_mean[g]` and std `demo_share_std[g]` (ddof 0) (Fig. 5 right)."""

    difficulties: NDArray[np.int64]
    scenarios: NDArray[np.int64]
    covered_share: NDArray[np.float64]
    demo_share_mean: NDArray[np.float64]
    demo_share_std: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("difficulties", "scenarios", "covered_share", "demo_share_mean", "demo_share_std"):
            arr = np.array(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


def coverage_by_difficulty(reachable: ArrayLike, difficulty: ArrayLike) -> Coverage:
    """Args: reachable (D, T) bool over crowd demonstrations x test scenarios; difficulty (T,) int.

    Raises:
        ValidationError: shapes disagree or there are no demonstrations.
    """
    reach = np.asarray(reachable, dtype=bool)
    diff = np.asarray(difficulty, dtype=np.int64)
    problems = []
    if reach.ndim != 2:
        problems.append(("reachable.shape", reach.shape, "expected (demonstrations, scenarios)"))
    elif diff.shape != (reach.shape[1],):
        problems.append(("difficulty.shape", diff.shape, f"expected ({reach.shape[1]},)"))
    elif reach.shape[0] == 0:
        problems.append(("demonstrations", 0, ">= 1"))
    if problems:
        raise ValidationError.from_problems("coverage", problems)
    levels, group = np.unique(diff, return_inverse=True)
    counts = np.bincount(group, minlength=len(levels)).astype(np.float64)
    covered = reach.any(axis=0).astype(np.float64)
    share = reach.mean(axis=0)
    mean = np.bincount(group, weights=share, minlength=len(levels)) / counts
    sq = np.bincount(group, weights=share**2, minlength=len(levels)) / counts
    return Coverage(
        difficulties=levels.astype(np.int64),
        scenarios=counts.astype(np.int64),
        covered_share=np.bincount(group, weights=covered, minlength=len(levels)) / counts,
        demo_share_mean=mean,
        demo_share_std=np.sqrt(np.maximum(sq - mean**2, 0.0)),
    )
