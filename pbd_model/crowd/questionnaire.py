"""The stated questionnaire model (Fig. 10 items): answers labelled simulated, never fitted.

See `QuestionnaireParameters` for the model. The per-worker signals come from what the simulated
worker experienced: the share of their fixes of an action that stayed incomplete (difficulty),
the share that were complete (success) and their total time (effort), each standardised across
the simulated workers (0 when all workers are equal).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.crowd.params import QuestionnaireParameters
from pbd_model.errors import ValidationError

__all__ = ["QuestionnaireAnswers", "simulate_questionnaire"]


@dataclass(frozen=True, slots=True)
class QuestionnaireAnswers:
    """answers[w, i] on 1..5 for worker w and item i of `params.items`."""

    answers: NDArray[np.int64]


def _z(v: NDArray[np.float64]) -> NDArray[np.float64]:
    sd = v.std()
    return (v - v.mean()) / sd if sd > 0 else np.zeros_like(v)


def simulate_questionnaire(
    incomplete_share: ArrayLike,
    total_seconds: ArrayLike,
    params: QuestionnaireParameters,
    rng: np.random.Generator,
    *,
    action_numbers: Sequence[int] | None = None,
) -> QuestionnaireAnswers:
    """Answers of W workers.

    Args:
        incomplete_share: (W, A) share of each worker's fixes of action a (1-based in item
            names) that stayed incomplete (NaN where the worker had none: signal 0).
        total_seconds: (W,) the worker's total task time [s].
        params: the items and rho.
        rng: the randomness.
        action_numbers: the action number of each column of `incomplete_share` (default 1, 2, ...);
            an item about an action the crowd did not do gets no signal (0).
    """
    inc = np.asarray(incomplete_share, dtype=np.float64)
    tot = np.asarray(total_seconds, dtype=np.float64)
    if inc.ndim != 2 or tot.shape != (inc.shape[0],):
        raise ValidationError.from_problems(
            "simulate_questionnaire", [("shapes", (inc.shape, tot.shape), "(W, A) and (W,)")]
        )
    w = inc.shape[0]
    inc0 = np.nan_to_num(inc, nan=float(np.nanmean(inc)) if np.isfinite(inc).any() else 0.0)
    signals: dict[str, NDArray[np.float64]] = {"": np.zeros(w), "effort": _z(np.log(np.maximum(tot, 1.0)))}
    signals["difficulty:all"] = _z(inc0.mean(axis=1))
    signals["success:all"] = -signals["difficulty:all"]
    numbers = list(action_numbers or range(1, inc.shape[1] + 1))
    for a, number in enumerate(numbers):
        signals[f"difficulty:{number}"] = _z(inc0[:, a])
        signals[f"success:{number}"] = -signals[f"difficulty:{number}"]
    for item in params.items:
        kind, _, number = item.follows.partition(":")
        if kind in ("difficulty", "success") and number.isdigit():
            signals.setdefault(item.follows, np.zeros(w))
    unknown = sorted({i.follows for i in params.items} - set(signals))
    if unknown:
        raise ValidationError.from_problems(
            "simulate_questionnaire", [("follows", unknown, f"known: {sorted(signals)}")]
        )
    rho = params.rho
    out = np.empty((w, len(params.items)), dtype=np.int64)
    noise = rng.standard_normal((w, len(params.items)))
    for k, item in enumerate(params.items):  # a loop over the 11 items, vectorised over workers
        latent = rho * signals[item.follows] + np.sqrt(1.0 - rho * rho) * noise[:, k]
        out[:, k] = np.clip(np.round(item.mean + item.sd * latent), 1, 5).astype(np.int64)
    return QuestionnaireAnswers(out)
