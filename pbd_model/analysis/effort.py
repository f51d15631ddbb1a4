"""Programming effort per demonstration (Table I of the adaptation paper): DEMO gestures (steps
recorded by moving the robot), MOD gestures (GUI edits; edits sharing a `gesture_id` are one
gesture) and programming time, from the flat list of a demonstration's events."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError

__all__ = ["GestureKind", "ProgrammingEffort", "programming_effort"]

GestureKind = Literal["demo", "mod", "other"]
_KINDS = ("demo", "mod", "other")


@dataclass(frozen=True, slots=True)
class ProgrammingEffort:
    """Per demonstration (sorted keys): DEMO and MOD gesture counts and programming time in
    seconds = last event time - first event time of that demonstration (its start event to its
    completion), the definition of "time to program the action" used for Table I."""

    demos: NDArray
    demo_gestures: NDArray[np.int64]
    mod_gestures: NDArray[np.int64]
    seconds: NDArray[np.float64]


def programming_effort(
    demo: ArrayLike, kind: ArrayLike, gesture: ArrayLike, t_s: ArrayLike
) -> ProgrammingEffort:
    """Args:
    demo: (M,) demonstration key of each event.
    kind: (M,) "demo" (a StepRecorded), "mod" (an edit event) or "other" (start, completion).
    gesture: (M,) gesture key; for "demo" rows each step is its own gesture when the key is
        empty; edits with the same key in one demonstration count once.
    t_s: (M,) event time in seconds.
    """
    d = np.asarray(demo)
    k = np.asarray(kind).astype(str)
    gs = np.asarray(gesture).astype(str)
    t = np.asarray(t_s, dtype=np.float64)
    m = d.shape[0]
    bad = np.flatnonzero(~np.isin(k, _KINDS))
    problems = [(f"kind[{i}]", k[i], f"one of {_KINDS}") for i in bad[:5]]
    problems += [(f"t_s[{i}]", float(t[i]), "finite seconds") for i in np.flatnonzero(~np.isfinite(t))[:5]]
    if problems:
        raise ValidationError.from_problems("programming effort", problems)
    demos, di = np.unique(d, return_inverse=True)
    nd = len(demos)
    # a gesture key unique per demonstration; empty keys of DEMO rows are unique per row.
    gkey = np.where((gs == "") & (k == "demo"), np.char.add("row", np.arange(m).astype(str)), gs)
    counts = {}
    for kind_name in ("demo", "mod"):
        sel = k == kind_name
        pairs = (
            np.unique(np.stack([di[sel].astype(str), gkey[sel]], axis=1), axis=0)
            if sel.any()
            else np.zeros((0, 2))
        )
        counts[kind_name] = (
            np.bincount(pairs[:, 0].astype(np.int64), minlength=nd) if len(pairs) else np.zeros(nd, np.int64)
        )
    lo = np.full(nd, np.inf)
    hi = np.full(nd, -np.inf)
    np.minimum.at(lo, di, t)
    np.maximum.at(hi, di, t)
    return ProgrammingEffort(
        demos=demos,
        demo_gestures=counts["demo"].astype(np.int64),
        mod_gestures=counts["mod"].astype(np.int64),
        seconds=hi - lo,
    )
