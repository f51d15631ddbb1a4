"""How well the simulated crowd predicts held-out workers: one row per compared quantity, the
observed and simulated summaries side by side and a distance.

Distances: generalization curves - mean absolute difference of the mean curves over n = 1 ..
min(D_obs, D_sim) demonstrations and every difficulty (`curve_distance`); time per task and
confidence - the two-sample Kolmogorov-Smirnov statistic and the 1-Wasserstein distance (in
seconds / percent); shares (0 and 100 answers, complete fixes, markers edited) - the absolute
difference.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from pbd_model.analysis import generalization_curve
from pbd_model.crowd.observations import CrowdObservations

__all__ = [
    "SHARE_TOLERANCE",
    "WASSERSTEIN_RELATIVE",
    "ValidationRow",
    "curve_distance",
    "judge",
    "validation_table",
]

# The thresholds `judge` applies (decisions: the papers give none).
KS_ALPHA_COEFFICIENT = 1.36  # two-sample KS critical value at alpha = 0.05: c * sqrt((n + m) / (n m))
WASSERSTEIN_RELATIVE = 0.25  # a mean off by at most 25 % of the observed mean
SHARE_TOLERANCE = 0.10  # shares and curves within 0.10 (10 percentage points)

EXPLANATIONS = {
    "KS": "largest gap between the observed and simulated distributions (0 = same); passes below "
    "the 5 % two-sample critical value for these sample sizes",
    "Wasserstein": "how far the simulated values must move to match the observed ones, in the "
    "quantity's unit; passes within 25 % of the observed mean",
    "absolute difference": "observed minus simulated share, in absolute value; passes within 0.10",
    "mean absolute curve difference": "mean gap between the observed and simulated coverage curves "
    "over n demonstrations and difficulties; passes within 0.10",
}


@dataclass(frozen=True, slots=True)
class ValidationRow:
    """One compared quantity; `action` 0 means all actions."""

    quantity: str
    action: int
    n_observed: int
    n_simulated: int
    observed: float
    simulated: float
    distance: str
    value: float

    def as_record(self) -> dict[str, object]:
        return asdict(self)


def curve_distance(
    reach_obs: ArrayLike,
    reach_sim: ArrayLike,
    difficulty: ArrayLike,
    rng: np.random.Generator,
    resamples: int = 100,
) -> tuple[float, float, float]:
    """(mean |curve_obs - curve_sim|, full-data coverage observed, simulated) for one action.

    Both (D, S) reachability matrices are over the same S test scenarios of `difficulty`."""
    ro = np.asarray(reach_obs, dtype=bool)
    rs = np.asarray(reach_sim, dtype=bool)
    n = min(ro.shape[0], rs.shape[0])
    co = generalization_curve(ro, difficulty, resamples=resamples, rng=rng)
    cs = generalization_curve(rs, difficulty, resamples=resamples, rng=rng)
    dist = float(np.abs(co.mean[:, :n] - cs.mean[:, :n]).mean())
    return dist, float(ro.any(axis=0).mean()), float(rs.any(axis=0).mean())


def _dist_rows(name: str, action: int, a: np.ndarray, b: np.ndarray, unit_mean: str) -> list[ValidationRow]:
    a = a[np.isfinite(a)]
    b = b[np.isfinite(b)]
    if a.size == 0 or b.size == 0:
        return []
    ks_test: Any = stats.ks_2samp(a, b)  # scipy types its result bunch without its fields
    ks = float(ks_test.statistic)
    w1 = float(stats.wasserstein_distance(a, b))
    return [
        ValidationRow(name, action, a.size, b.size, float(np.median(a)), float(np.median(b)), "KS", ks),
        ValidationRow(
            name, action, a.size, b.size, float(a.mean()), float(b.mean()), f"Wasserstein [{unit_mean}]", w1
        ),
    ]


def _share_row(name: str, action: int, a: np.ndarray, b: np.ndarray) -> ValidationRow:
    oa, ob = float(a.mean()) if a.size else np.nan, float(b.mean()) if b.size else np.nan
    return ValidationRow(name, action, a.size, b.size, oa, ob, "absolute difference", abs(oa - ob))


def judge(row: ValidationRow) -> tuple[float, bool, str]:
    """(threshold, passed, what the distance means) of one row (`EXPLANATIONS`)."""
    if row.distance == "KS":
        n, m = max(row.n_observed, 1), max(row.n_simulated, 1)
        limit = KS_ALPHA_COEFFICIENT * float(np.sqrt((n + m) / (n * m)))
        return limit, row.value <= limit, EXPLANATIONS["KS"]
    if row.distance.startswith("Wasserstein"):
        limit = WASSERSTEIN_RELATIVE * abs(row.observed)
        return limit, row.value <= limit, EXPLANATIONS["Wasserstein"]
    key = "absolute difference" if row.distance == "absolute difference" else "mean absolute curve difference"
    return SHARE_TOLERANCE, row.value <= SHARE_TOLERANCE, EXPLANATIONS[key]


def validation_table(
    observed: CrowdObservations,
    simulated: CrowdObservations,
    curves: Mapping[int, tuple[ArrayLike, ArrayLike, ArrayLike]] | None = None,
    *,
    rng: np.random.Generator,
) -> list[ValidationRow]:
    """Rows comparing held-out workers (`observed`) and simulated ones (`simulated`).

    Args:
        observed, simulated: the two crowds (ideally the simulated workers did the observed
            workers' query scenarios).
        curves: per action number, (observed (D, S) reachability in the test scenarios,
            simulated (D', S), (S,) test difficulty).
        rng: resampling of the generalization curves.
    """
    rows: list[ValidationRow] = []
    actions = sorted(set(observed.action.tolist()) | set(simulated.action.tolist()))
    for a in [0, *actions]:
        mo = np.ones(observed.n_fixes, bool) if a == 0 else observed.action == a
        ms = np.ones(simulated.n_fixes, bool) if a == 0 else simulated.action == a
        rows += _dist_rows("seconds per task", a, observed.seconds[mo], simulated.seconds[ms], "s")
        rows += _dist_rows("confidence", a, observed.confidence[mo], simulated.confidence[ms], "%")
        co, cs = observed.confidence[mo], simulated.confidence[ms]
        co, cs = co[np.isfinite(co)], cs[np.isfinite(cs)]
        rows.append(_share_row("share of confidence 0", a, co == 0, cs == 0))
        rows.append(_share_row("share of confidence 100", a, co == 100, cs == 100))
        rows.append(_share_row("share of complete fixes", a, observed.complete[mo], simulated.complete[ms]))
        rows += _dist_rows(
            "markers edited per fix",
            a,
            observed.markers_edited[mo].astype(float),
            simulated.markers_edited[ms].astype(float),
            "markers",
        )
    for a, (ro, rs, diff) in sorted((curves or {}).items()):
        d, cov_o, cov_s = curve_distance(ro, rs, diff, rng)
        ro_a, rs_a = np.asarray(ro), np.asarray(rs)
        rows.append(
            ValidationRow(
                "generalization curve",
                a,
                ro_a.shape[0],
                rs_a.shape[0],
                cov_o,
                cov_s,
                "mean |curve difference|",
                d,
            )
        )
        rows.append(
            ValidationRow(
                "per-demonstration reachable share",
                a,
                ro_a.shape[0],
                rs_a.shape[0],
                float(ro_a.mean()),
                float(rs_a.mean()),
                "absolute difference",
                abs(float(ro_a.mean()) - float(rs_a.mean())),
            )
        )
    return rows
