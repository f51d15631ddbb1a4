"""Time a simulated worker spends on each task: per marker edited, a practice effect, and a spike
on the first task of each new action (Figs. 7-8; the model and its fit are in `params` / `fit`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.crowd.params import TimeParameters
from pbd_model.errors import ValidationError

__all__ = ["action_switches", "task_design", "task_seconds"]


def action_switches(action: ArrayLike, worker: ArrayLike) -> NDArray[np.bool_]:
    """(N,) True where a task is a worker's first of a new action, for tasks in worker order.

    The very first task of a worker counts as a switch too (the worker starts an action)."""
    a = np.asarray(action)
    w = np.asarray(worker)
    out = np.ones(a.shape[0], dtype=bool)
    if a.size > 1:
        out[1:] = (a[1:] != a[:-1]) | (w[1:] != w[:-1])
    return out


def task_design(markers_edited: ArrayLike, position: ArrayLike, switch: ArrayLike) -> NDArray[np.float64]:
    """(N, 4) regressors [1, log(1 + markers edited), log(position), switch] of the time model."""
    m = np.asarray(markers_edited, dtype=np.float64)
    p = np.asarray(position, dtype=np.float64)
    s = np.asarray(switch, dtype=np.float64)
    if (
        not (m.shape == p.shape == s.shape)
        or m.ndim != 1
        or (p.size and p.min() < 1)
        or (m.size and m.min() < 0)
    ):
        raise ValidationError.from_problems(
            "task_design",
            [("shapes", (m.shape, p.shape, s.shape), "equal (N,), markers >= 0, position >= 1")],
        )
    return np.stack([np.ones_like(m), np.log1p(m), np.log(p), s], axis=1)


def task_seconds(
    markers_edited: ArrayLike,
    position: ArrayLike,
    switch: ArrayLike,
    speed: ArrayLike,
    params: TimeParameters,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """(N,) seconds per task: exp(design . coef + speed + N(0, residual_sd)).

    Args:
        markers_edited, position, switch: see `task_design` (position 1-based in the worker's
            order of tasks).
        speed: (N,) the worker's log-time effect (N(0, worker_sd) per worker, repeated per task).
        params: the time parameters.
        rng: the randomness.
    """
    x = task_design(markers_edited, position, switch)
    sp = np.asarray(speed, dtype=np.float64)
    if sp.shape != (x.shape[0],):
        raise ValidationError.from_problems(
            "task_seconds", [("speed", sp.shape, f"expected ({x.shape[0]},)")]
        )
    coef = np.array([params.intercept, params.per_marker, params.practice, params.switch])
    return np.exp(x @ coef + sp + params.residual_sd * rng.standard_normal(x.shape[0]))
