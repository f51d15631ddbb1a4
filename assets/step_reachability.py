"""The `step_reachability` table of one action: per step of a demonstration resolved in a
scenario, whether the arm reaches it and, if not, why (`robots.reachability.reasons`: outside
the arm's reach by so many metres, or the joint limits that block it).

Grain (what a row is; column `grain`), chosen to keep the table small as the crowd grows:
- "seed": every step of the action's seed in every scenario (test and query): what "which seed
  steps are most often unreachable" needs, and each scenario's difficulty step by step;
- "own_scenario": every step of every other demonstration (a fix) in the query scenario it was
  made in (did the fix reach where the worker made it);
- "unreachable" (with `misses=True`): of every other (demonstration, test scenario) pair of the
  `reachability` matrix, only the unreachable steps. A reachable step of such a pair is not
  stored; the pair's per-arm counts are in `reachability`, and they equal this grain's rows.
Reachability is the engine's answer with the robot's default (soft) limits, the same as
`reachability`'s; a row's reason columns are null when it is reachable.

SQL (the catalog's view `step_reachability`): which seed steps are most often unreachable in
the test scenarios, and why:
    SELECT action_id, arm, step_id, count(*) FILTER (NOT reachable) AS unreachable,
           count(*) FILTER (reason_kind = 'limits') AS by_limits
    FROM step_reachability WHERE grain = 'seed' AND purpose = 'test'
    GROUP BY ALL ORDER BY unreachable DESC
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import polars as pl

from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS

__all__ = [
    "GRAINS",
    "STEP_REACHABILITY_COLUMNS",
    "ReasonCache",
    "ReasonsFn",
    "step_table",
]

POSE = list(POSE_COLUMNS)
GRAINS = ("seed", "own_scenario", "unreachable")
STEP_REACHABILITY_COLUMNS = {
    "action_id": pl.String,
    "demo_id": pl.String,
    "scenario_id": pl.String,
    "purpose": pl.String,
    "is_seed": pl.Boolean,
    "grain": pl.String,
    "arm": pl.String,
    "step_index": pl.Int64,
    "step_id": pl.String,
    "reachable": pl.Boolean,
    "reason_kind": pl.String,
    "reason_detail": pl.String,
    "reach_m": pl.Float64,
    "blocking_joints": pl.String,  # comma-separated joint names, largest excess first
}

# (arm, (N, 7) base-frame poses) -> (ok (N,), kind (N,) str, detail (N,) str, reach_m (N,),
# blocking (N,) list of joint names); see `pipelines.resources.RobotsResource.reasons`
ReasonsFn = Callable[[str, np.ndarray], tuple[np.ndarray, list[str], list[str], np.ndarray, list]]


# Distinct poses per arm remembered across batches. Across batches (whole demonstrations) only
# poses shared by demonstrations repeat: a fix's unmoved steps are the seed's poses, which the
# first batch already holds (it is always cached whole); a moved step is one fix's, in one
# batch. A larger cap only holds poses never asked again, at about 100 bytes an entry plus
# the reason texts of the unreachable ones (4,000,000 an arm: an estimated 0.5-0.8 GB; the
# 300-worker simulated study peaked at 2.2 GB with it, against 1.6 GB at 100 workers).
CACHE_CAP = 1_000_000


class ReasonCache:
    """Engine answers with reasons of every distinct pose seen, per arm, across batches (a fix's
    unmoved steps resolve to the seed's exact poses in the same scenario, so most matrix rows are
    answered without the engine), keyed by a 64-bit row hash and verified exactly."""

    def __init__(self, solve: ReasonsFn, cap: int = CACHE_CAP) -> None:
        self.solve, self.cap = solve, cap
        self.arms: dict[str, dict[str, np.ndarray]] = {}
        self.solved = 0

    def peek(self, arm: str, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(known (N,), ok (N,)) from the cache alone: which poses it holds, and their answer."""
        c = self.arms.get(arm)
        if c is None:
            return np.zeros(len(pose), bool), np.zeros(len(pose), bool)
        h = pl.DataFrame(pose, schema=POSE).hash_rows(seed=0).to_numpy()
        pos = np.minimum(np.searchsorted(c["hash"], h), len(c["hash"]) - 1)
        hit = (c["hash"][pos] == h) & (c["pose"][pos] == pose).all(axis=1)
        return hit, hit & c["ok"][pos]

    def lookup(self, arm: str, pose: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """(the arm's cache columns, (N,) row of each pose in them), solving the new ones.

        A batch repeats most of its poses (a fix's unmoved steps are the seed's poses): they are
        made unique first (by row hash, verified exactly), and only the unique ones are looked
        up in the cache and solved."""
        h = pl.DataFrame(pose, schema=POSE).hash_rows(seed=0).to_numpy()
        if len(h) > 1:
            uh, first, inv = np.unique(h, return_index=True, return_inverse=True)
            inv = inv.ravel()
            if len(uh) < len(h) and bool((pose[first][inv] == pose).all()):
                c, pos = self._lookup(arm, pose[first], uh)
                return c, pos[inv]
        return self._lookup(arm, pose, h)  # no repeats, or two poses sharing a hash

    def _lookup(self, arm: str, pose: np.ndarray, h: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        c = self.arms.get(arm)
        if c is None:
            pos = np.zeros(len(pose), np.intp)
            hit = np.zeros(len(pose), bool)
        else:
            pos = np.minimum(np.searchsorted(c["hash"], h), len(c["hash"]) - 1)
            hit = (c["hash"][pos] == h) & (c["pose"][pos] == pose).all(axis=1)
        new = np.flatnonzero(~hit)
        if new.size:
            _u, first, inv = np.unique(h[new], return_index=True, return_inverse=True)
            cand = new[first]
            ok, kind, detail, reach_m, blocking = self.solve(arm, pose[cand])
            self.solved += len(cand)
            fresh = {"hash": h[cand], "pose": pose[cand], "ok": np.asarray(ok, bool),
                     "kind": np.array(kind, dtype=object), "detail": np.array(detail, dtype=object),
                     "reach_m": np.asarray(reach_m, float),
                     "blocking": np.array([",".join(b) if b else "" for b in blocking], dtype=object)}
            if c is None or len(c["hash"]) + len(cand) <= self.cap:
                merged = fresh if c is None else {k: np.concatenate([c[k], fresh[k]]) for k in c}
                order = np.argsort(merged["hash"], kind="stable")
                c = self.arms[arm] = {k: v[order] for k, v in merged.items()}
                pos = np.minimum(np.searchsorted(c["hash"], h), len(c["hash"]) - 1)
                ok_rows = (c["hash"][pos] == h) & (c["pose"][pos] == pose).all(axis=1)
                if ok_rows.all():
                    return c, pos
            # full (or a hash collision): answer this batch from the fresh solve, uncached
            out = {k: np.concatenate([c[k], fresh[k]]) if c is not None else fresh[k] for k in fresh}
            pos = pos.copy()
            base = 0 if c is None else len(c["hash"])
            pos[new] = base + inv.ravel()
            return out, pos
        if c is None:  # an empty batch for an arm never solved (callers pass >= 1 pose)
            raise ValidationError(f"reason cache: arm {arm!r}: no pose to look up")
        return c, pos


def step_table(parts: list[pl.DataFrame], scenarios: pl.DataFrame, action_id: str,
               seed_id: str | None) -> pl.DataFrame:
    """The `step_reachability` rows of an action from its batches' kept step rows, sorted by
    (demo_id, scenario_id, arm, step_index): the batches' order does not matter. `parts` is
    emptied."""
    parts[:] = [p for p in parts if p.height]
    if not parts:
        return pl.DataFrame(schema=STEP_REACHABILITY_COLUMNS)
    purpose = scenarios.unique("scenario_id", keep="first").select("scenario_id", "purpose")
    out = (
        pl.concat(parts, how="diagonal_relaxed")
        .join(purpose, on="scenario_id", how="left")
        .with_columns(action_id=pl.lit(action_id), is_seed=pl.col("demo_id") == (seed_id or ""))
        .sort("demo_id", "scenario_id", "arm", "step_index")
    )
    parts.clear()
    return out.select([pl.col(c).cast(t) for c, t in STEP_REACHABILITY_COLUMNS.items()])
