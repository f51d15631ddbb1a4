"""The learning effect of Figs. 7-8: the power law of practice T(n) = a * n^(-b) fitted to time per
scenario (or per unreachable marker) against the scenario's position n in a worker's sequence,
with confidence intervals, and the spikes at action switches.

Fit: nonlinear least squares on log T = log a - b log n (multiplicative noise, which is what
task times show: the spread grows with the time), i.e. a linear regression in log-log space with
exact t-distribution confidence intervals for log a and b. Times <= 0 or non-finite are rejected
with the row named (they have no logarithm); callers drop unfinished scenarios beforehand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from pbd_model.errors import ValidationError

__all__ = ["PowerLawFit", "SwitchSpikes", "fit_power_law", "switch_spikes"]


@dataclass(frozen=True, slots=True)
class PowerLawFit:
    """T(n) = a * n^(-b). `a` in the unit of the times (seconds), `b` dimensionless (b > 0:
    the worker speeds up). `*_ci` are (low, high) at `level`; `r2` is in log space."""

    a: float
    b: float
    a_ci: tuple[float, float]
    b_ci: tuple[float, float]
    r2: float
    n_obs: int
    level: float

    def predict(self, n: ArrayLike) -> NDArray[np.float64]:
        return self.a * np.asarray(n, dtype=np.float64) ** (-self.b)


def fit_power_law(n: ArrayLike, t: ArrayLike, *, level: float = 0.95) -> PowerLawFit:
    """Fit the power law of practice.

    Args:
        n: (M,) trial index, 1-based (first scenario a worker fixes is 1).
        t: (M,) time of that trial (seconds), > 0.
        level: confidence level of the intervals.

    Raises:
        ValidationError: fewer than 3 observations, fewer than 2 distinct n, n < 1 or t <= 0.
    """
    x = np.asarray(n, dtype=np.float64)
    y = np.asarray(t, dtype=np.float64)
    problems: list[tuple[str, object, str]] = []
    if x.shape != y.shape or x.ndim != 1:
        problems.append(("shape", (x.shape, y.shape), "n and t must be equal 1-d arrays"))
    else:
        bad_n = np.flatnonzero(~np.isfinite(x) | (x < 1))
        bad_t = np.flatnonzero(~np.isfinite(y) | (y <= 0))
        problems += [(f"n[{i}]", float(x[i]), "finite and >= 1") for i in bad_n[:5]]
        problems += [(f"t[{i}]", float(y[i]), "finite and > 0 (seconds)") for i in bad_t[:5]]
        if len(x) < 3:
            problems.append(("observations", len(x), ">= 3"))
        elif len(np.unique(x)) < 2:
            problems.append(("distinct n", len(np.unique(x)), ">= 2"))
    if problems:
        raise ValidationError.from_problems("power-law fit", problems)
    lx, ly = np.log(x), np.log(y)
    res: Any = stats.linregress(lx, ly)  # scipy types its result bunch without its fields
    dof = len(x) - 2
    q = stats.t.ppf(0.5 + level / 2, dof)
    slope_lo, slope_hi = res.slope - q * res.stderr, res.slope + q * res.stderr
    int_lo, int_hi = res.intercept - q * res.intercept_stderr, res.intercept + q * res.intercept_stderr
    return PowerLawFit(
        a=float(np.exp(res.intercept)),
        b=float(-res.slope),
        a_ci=(float(np.exp(int_lo)), float(np.exp(int_hi))),
        b_ci=(float(-slope_hi), float(-slope_lo)),
        r2=float(res.rvalue**2),
        n_obs=len(x),
        level=level,
    )


@dataclass(frozen=True, slots=True)
class SwitchSpikes:
    """Per-row spike statistics. `is_switch[i]`: row i is the first scenario of a new action for
    its worker (not the worker's very first scenario). `ratio[i]`: observed time / power-law
    prediction (1 = on the curve). `mean_ratio_switch`, `mean_ratio_other`: means over switch rows
    and over the other rows after each worker's first; a spike shows as the first above the second."""

    is_switch: NDArray[np.bool_]
    ratio: NDArray[np.float64]
    mean_ratio_switch: float
    mean_ratio_other: float


def switch_spikes(
    worker: ArrayLike, n: ArrayLike, action: ArrayLike, t: ArrayLike, fit: PowerLawFit
) -> SwitchSpikes:
    """Locate action switches in each worker's ordered sequence and compare their times with the fit.

    Args:
        worker: (M,) worker key; n: (M,) 1-based position in that worker's sequence;
        action: (M,) action key of the scenario; t: (M,) seconds; fit: the pooled power law.
    """
    w = np.unique(np.asarray(worker), return_inverse=True)[1]
    a = np.unique(np.asarray(action), return_inverse=True)[1]
    nn = np.asarray(n, dtype=np.float64)
    order = np.lexsort((nn, w))
    ws, as_ = w[order], a[order]
    sw_sorted = np.r_[False, (ws[1:] == ws[:-1]) & (as_[1:] != as_[:-1])]
    first_sorted = np.r_[True, ws[1:] != ws[:-1]]
    is_switch = np.empty_like(sw_sorted)
    is_switch[order] = sw_sorted
    first = np.empty_like(first_sorted)
    first[order] = first_sorted
    ratio = np.asarray(t, dtype=np.float64) / fit.predict(nn)
    other = ~is_switch & ~first
    return SwitchSpikes(
        is_switch=is_switch,
        ratio=ratio,
        mean_ratio_switch=float(ratio[is_switch].mean()) if is_switch.any() else float("nan"),
        mean_ratio_other=float(ratio[other].mean()) if other.any() else float("nan"),
    )
