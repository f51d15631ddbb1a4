"""The `reachability` table of one action: every (demonstration, scenario) pair with its number
of unreachable steps per arm and in total, from the batched engine of `robots/`.

Identical base-frame poses (base-relative steps repeat in every scenario) are solved once.
`difficulty` is the seed's unreachable step count in the scenario, computed here with the same
engine (the scenario's recorded difficulty is kept as `difficulty_recorded` for comparison).
`paper_test_set` marks the first test scenario of each test group (the 2014 data's
`test/gentest_N` folder holds 5 scenarios per action; the paper speaks of 100 test scenarios per
action, i.e. one per folder). The figures use every test scenario (500 per action in 2014, the
same sampler, five times the statistics) and the tables also report the paper-sized set.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import polars as pl

__all__ = ["REACHABILITY_COLUMNS", "build_reachability", "robot_of_action", "seed_of_action"]

POSE = ["x", "y", "z", "qx", "qy", "qz", "qw"]
REACHABILITY_COLUMNS = {
    "action_id": pl.String,
    "demo_id": pl.String,
    "scenario_id": pl.String,
    "purpose": pl.String,
    "is_seed": pl.Boolean,
    "provider": pl.String,
    "unreachable_left": pl.Int64,
    "unreachable_right": pl.Int64,
    "unreachable_total": pl.Int64,
    "reachable": pl.Boolean,
    "difficulty": pl.Int64,
    "difficulty_recorded": pl.Int64,
    "paper_test_set": pl.Boolean,
}

ReachFn = Callable[[str, np.ndarray], np.ndarray]  # (arm, (N, 7) base-frame poses) -> (N,) bool


def robot_of_action(demos: pl.DataFrame, action_id: str) -> str:
    """The robot the action's demonstrations were recorded on (PR2 when none says)."""
    names = demos.filter(pl.col("action_id") == action_id)["robot"].drop_nulls().unique().sort().to_list()
    return names[0] if names else "pr2"


def seed_of_action(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str) -> str | None:
    """The seed demonstration of an action: the scenarios' `seed_demo_id` when recorded, else the
    action's local-user demonstration without a parent (the first by id)."""
    rec = scenarios.filter((pl.col("action_id") == action_id) & pl.col("seed_demo_id").is_not_null())
    if rec.height:
        return rec["seed_demo_id"][0]
    cand = demos.filter(
        (pl.col("action_id") == action_id)
        & (pl.col("provider") == "local_user")
        & pl.col("parent_demo_id").is_null()
    )
    return cand["demo_id"].sort()[0] if cand.height else None


def build_reachability(
    resolved: pl.DataFrame, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, reachable: ReachFn
) -> pl.DataFrame:
    """Args:
    resolved: `resolved_poses` rows of the action.
    demos, scenarios: the projection tables.
    reachable: the engine for the action's robot, called once per arm on the distinct poses.
    """
    if resolved.height == 0:
        return pl.DataFrame(schema=REACHABILITY_COLUMNS)
    parts = []
    for (arm,), part in resolved.group_by(["arm"], maintain_order=True):
        uniq = part.select(POSE).unique(maintain_order=True)
        ok = reachable(str(arm), uniq.to_numpy())
        parts.append(
            part.join(
                uniq.with_columns(ok=pl.Series(ok, dtype=pl.Boolean)), on=POSE, how="left", nulls_equal=True
            )
        )
    flags = pl.concat(parts)
    counts = flags.group_by("demo_id", "scenario_id").agg(
        unreachable_left=((~pl.col("ok")) & (pl.col("arm") == "left")).sum().cast(pl.Int64),
        unreachable_right=((~pl.col("ok")) & (pl.col("arm") == "right")).sum().cast(pl.Int64),
        unreachable_total=(~pl.col("ok")).sum().cast(pl.Int64),
    )
    seed = seed_of_action(demos, scenarios, action_id)
    scen = scenarios.filter(pl.col("action_id") == action_id).unique("scenario_id", keep="first")
    first_in_group = (
        scen.filter(pl.col("purpose") == "test")
        .sort("scenario_id")
        .group_by("test_group")
        .agg(pl.col("scenario_id").first())
    )["scenario_id"]
    seed_diff = counts.filter(pl.col("demo_id") == seed).select(
        "scenario_id", difficulty=pl.col("unreachable_total")
    )
    info = demos.filter(pl.col("action_id") == action_id).unique("demo_id").select("demo_id", "provider")
    out = (
        counts.join(info, on="demo_id", how="left")
        .join(scen.select("scenario_id", "purpose", "difficulty_recorded"), on="scenario_id", how="left")
        .join(seed_diff, on="scenario_id", how="left")
        .with_columns(
            action_id=pl.lit(action_id),
            is_seed=pl.col("demo_id") == pl.lit(seed),
            reachable=pl.col("unreachable_total") == 0,
            paper_test_set=pl.col("scenario_id").is_in(first_in_group.implode()),
        )
    )
    return out.select([pl.col(c).cast(t) for c, t in REACHABILITY_COLUMNS.items()]).sort(
        "demo_id", "scenario_id"
    )
