"""The worker's stated confidence (s_o, percent): mostly 0 or 100, as the 2014 workers answered."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.crowd.params import ConfidenceParameters
from pbd_model.errors import ValidationError

__all__ = ["confidence_design", "confidence_kind_probabilities", "simulate_confidences"]


def confidence_design(difficulty: ArrayLike, complete: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) regressors [1, difficulty, fix complete] of the confidence model."""
    d = np.asarray(difficulty, dtype=np.float64)
    c = np.asarray(complete, dtype=np.float64)
    if d.shape != c.shape or d.ndim != 1:
        raise ValidationError.from_problems(
            "confidence_design", [("shapes", (d.shape, c.shape), "equal (N,)")]
        )
    return np.stack([np.ones_like(d), d, c], axis=1)


def confidence_kind_probabilities(x: ArrayLike, params: ConfidenceParameters) -> NDArray[np.float64]:
    """(N, 3) probabilities of answering [0, in between, 100] (multinomial logit, mid = reference)."""
    xa = np.asarray(x, dtype=np.float64)
    eta = np.stack(
        [xa @ np.asarray(params.zero_coef), np.zeros(xa.shape[0]), xa @ np.asarray(params.full_coef)], axis=1
    )
    eta -= eta.max(axis=1, keepdims=True)
    e = np.exp(eta)
    return e / e.sum(axis=1, keepdims=True)


def simulate_confidences(
    difficulty: ArrayLike, complete: ArrayLike, params: ConfidenceParameters, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(N,) confidences in percent 0..100 for fixes of the given difficulty and completeness."""
    p = confidence_kind_probabilities(confidence_design(difficulty, complete), params)
    n = p.shape[0]
    u = rng.random(n)
    kind = (u[:, None] > np.cumsum(p, axis=1)).sum(axis=1)  # 0, 1 (mid), 2
    mid = 100.0 * rng.beta(params.mid_a, params.mid_b, n)
    five = rng.random(n) < params.p_round5
    mid = np.where(five, 5.0 * np.round(mid / 5.0), np.round(mid))
    mid = np.clip(mid, 1.0, 99.0)  # an in-between answer is neither 0 nor 100
    return np.select([kind == 0, kind == 2], [0.0, 100.0], mid)
