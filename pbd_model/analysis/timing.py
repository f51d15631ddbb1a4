"""Time per scenario from a worker's log of scenario selections (Figs. 7-8).

A worker's session is a sequence of "opened scenario k at time s" records. The time spent on a
scenario is the sum of the intervals from each opening of it to the next opening of any scenario
by the same worker. The last opening of a session has no recorded end: it is closed by the
worker's session end when one is given, else it is not counted (and `open_ended` says so).
Revisits add up. The position of a scenario in the worker's sequence is the order of its FIRST
opening (1-based), the x-axis of the learning effect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["ScenarioTimes", "scenario_times"]


@dataclass(frozen=True, slots=True)
class ScenarioTimes:
    """One row per (worker, scenario) opened at least once. `worker`, `scenario` are indices into
    the sorted unique keys `workers`, `scenarios`; `seconds` the summed time; `position` the
    1-based order of first opening; `openings` how often it was opened; `open_ended` True when
    the last opening of the session had no end and so was not counted."""

    workers: NDArray
    scenarios: NDArray
    worker: NDArray[np.int64]
    scenario: NDArray[np.int64]
    seconds: NDArray[np.float64]
    position: NDArray[np.int64]
    openings: NDArray[np.int64]
    open_ended: NDArray[np.bool_]


def scenario_times(
    worker: ArrayLike,
    scenario: ArrayLike,
    opened_at_s: ArrayLike,
    *,
    session_end_s: dict | None = None,
) -> ScenarioTimes:
    """Args:
        worker, scenario: (M,) keys of each opening record.
        opened_at_s: (M,) float, time of the opening in seconds (any epoch, one per study).
        session_end_s: optional {worker key: end time in seconds} closing the last interval.

    Raises:
        ValidationError: non-finite times, or a session end before that worker's last opening.
    """
    wk = np.asarray(worker)
    sc = np.asarray(scenario)
    ts = np.asarray(opened_at_s, dtype=np.float64)
    m = ts.shape[0]
    problems: list[tuple[str, object, str]] = [
        (f"opened_at_s[{i}]", float(ts[i]), "finite seconds") for i in np.flatnonzero(~np.isfinite(ts))[:5]
    ]
    if wk.shape != (m,) or sc.shape != (m,):
        problems.append(("shape", (wk.shape, sc.shape, ts.shape), "worker, scenario, time of equal length"))
    if problems:
        raise ValidationError.from_problems("scenario times", problems)
    workers, w = np.unique(wk, return_inverse=True)
    scenarios, s = np.unique(sc, return_inverse=True)
    order = np.lexsort((np.arange(m), ts, w))
    w, s, ts = w[order], s[order], ts[order]
    last = np.r_[w[1:] != w[:-1], True] if m else np.zeros(0, bool)
    end = np.r_[ts[1:], np.nan] if m else ts
    end = np.where(last, np.nan, end)
    if session_end_s:
        closing = np.array([session_end_s.get(k, np.nan) for k in workers], dtype=np.float64)[w]
        end = np.where(last, closing, end)
        early = last & (end < ts)
        if early.any():
            i = int(np.flatnonzero(early)[0])
            raise ValidationError.from_problems(
                "scenario times",
                [(f"session_end_s[{workers[w[i]]!r}]", float(end[i]), f">= last opening {ts[i]}")],
            )
    dur = end - ts
    ns = len(scenarios)
    pair = w * ns + s
    uniq, inv = np.unique(pair, return_inverse=True)
    seconds = np.asarray(np.bincount(inv, weights=np.nan_to_num(dur), minlength=len(uniq)), dtype=np.float64)
    openings = np.bincount(inv, minlength=len(uniq))
    open_ended = np.bincount(inv, weights=np.isnan(dur).astype(float), minlength=len(uniq)) > 0
    # first opening index (in sorted order) of each pair -> its position within the worker.
    first_idx = np.full(len(uniq), m, dtype=np.int64)
    np.minimum.at(first_idx, inv, np.arange(m))
    pw = uniq // ns
    by_time = np.lexsort((first_idx, pw))
    pos = np.empty(len(uniq), dtype=np.int64)
    starts = np.r_[0, np.flatnonzero(np.diff(pw[by_time])) + 1]
    pos[by_time] = np.arange(len(uniq)) - np.repeat(starts, np.diff(np.r_[starts, len(uniq)])) + 1
    return ScenarioTimes(
        workers=workers,
        scenarios=scenarios,
        worker=pw.astype(np.int64),
        scenario=(uniq % ns).astype(np.int64),
        seconds=seconds,
        position=pos,
        openings=openings.astype(np.int64),
        open_ended=open_ended,
    )
