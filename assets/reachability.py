"""The `reachability` table of one action: every (demonstration, scenario) pair with its number
of unreachable steps per arm and in total, from the batched engine of `robots/`.

Identical base-frame poses (base-relative steps repeat in every scenario) are solved once.
`difficulty` is the seed's unreachable step count in the scenario, computed here with the same
engine (the scenario's recorded difficulty is kept as `difficulty_recorded` for comparison).
`test_stratum` is the 1-based position of a test scenario within its test group in natural id
order (null for query scenarios). The 2014 data's `test/gentest_N` folder holds 5 scenarios per
action, and the position is a difficulty stratum: the 2014 generator re-sampled each file
`ActionK.txt` until the seed had exactly `robots.scenes.stratum_2014(K)` unreachable poses (the
same per-K targets for the query scenarios, copies of the pools' `generated_M/ActionK.txt`).
With the soft joint limits (the robot's default) our engine's difficulty equals that target in
1,441 of the 1,500 test scenarios and 453 of the 465 query scenarios (e.g. Action 2's fourth
file, `Action9`, is of difficulty 5 in 100 of the 100 folders, its first, `Action6`, of
difficulty 4 in 99); the others are poses within ~0.05 rad of a soft limit (with the limits
narrowed by 0.05 rad the 15 differing Action2 files of Action 1 all reach their target), which
the 2014 IK's discretised search missed. So the paper's "100 test scenarios" are 100 per
difficulty stratum, and the figures use every test scenario (500 per action). The matrix is
complete over test scenarios; of the query scenarios it holds the seed (their difficulty, for
Fig. 9 and time per marker) and each fix in the query scenario it was made in (did the fix reach
where the worker made it?), see `assets.projections.resolved_batches`. Built by `assets.matrix`
(one pass with `step_reachability`): `pair_counts` per batch, `reachability_table` per action.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import polars as pl

from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS, Arm, Provider, Purpose

__all__ = [
    "REACHABILITY_COLUMNS",
    "action_ids",
    "pair_counts",
    "reachability_slices",
    "reachability_table",
    "robot_of_action",
    "seed_of_action",
]

POSE = list(POSE_COLUMNS)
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
    "test_stratum": pl.Int64,
}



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
        & (pl.col("provider") == Provider.LOCAL_USER)
        & pl.col("parent_demo_id").is_null()
    )
    return cand["demo_id"].sort()[0] if cand.height else None


def pair_counts(resolved: pl.DataFrame, ok: np.ndarray, ids: tuple[pl.Enum, pl.Enum]) -> pl.DataFrame:
    """The batch's pair counts from the engine's (N,) answer `ok` of its rows, demo and scenario
    ids as the action's `ids` Enums (`action_ids`: 4 bytes a row instead of a string, the
    counts of every batch are held until the table is built).

    Raises:
        ValidationError: a row whose demonstration or scenario is not in `ids`.
    """
    counts = (
        resolved.select("demo_id", "scenario_id", "arm")
        .with_columns(miss=pl.Series(~np.asarray(ok, dtype=bool)))
        .group_by("demo_id", "scenario_id")
        .agg(
            unreachable_left=(pl.col("miss") & (pl.col("arm") == Arm.LEFT)).sum().cast(pl.Int64),
            unreachable_right=(pl.col("miss") & (pl.col("arm") == Arm.RIGHT)).sum().cast(pl.Int64),
            unreachable_total=pl.col("miss").sum().cast(pl.Int64),
        )
    )
    for col, dtype, what in (("demo_id", ids[0], "demonstrations"), ("scenario_id", ids[1], "scenarios")):
        unknown = counts.filter(~pl.col(col).is_in(pl.Series(dtype.categories).implode()))[col]
        if unknown.len():
            first = unknown.unique().sort().head(5).to_list()
            raise ValidationError.from_problems(
                "reachability", [(f"resolved.{col}", first, f"not in the action's {what}")]
            )
    return counts.with_columns(pl.col("demo_id").cast(ids[0]), pl.col("scenario_id").cast(ids[1]))


def action_ids(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str) -> tuple[pl.Enum, pl.Enum]:
    """(demo id Enum, scenario id Enum) of the action: its sorted ids."""
    d_act = demos.filter(pl.col("action_id") == action_id)
    scen = scenarios.filter(pl.col("action_id") == action_id)
    return (
        pl.Enum(d_act["demo_id"].unique().sort().to_list()),
        pl.Enum(scen["scenario_id"].unique().sort().to_list()),
    )


SLICE_PAIRS = 1_000_000  # pairs per slice of `reachability_slices` (its working set follows it)


def reachability_slices(
    parts: list[pl.DataFrame],
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    action_id: str,
    ids: tuple[pl.Enum, pl.Enum],
    slice_pairs: int = SLICE_PAIRS,
) -> Iterator[pl.DataFrame]:
    """The `reachability` table of the action from the pair counts of its batches (`pair_counts`,
    ids as `action_ids`), in slices of at most `slice_pairs` pairs in table order: provider,
    purpose, the seed's difficulty, the test stratum; sorted by (demo_id, scenario_id), so the
    batches' order does not matter. Only the Enum-coded counts are held whole (about 20 bytes a
    pair); the string columns are made one slice at a time. `parts` is emptied."""
    d_act = demos.filter(pl.col("action_id") == action_id)
    scen = scenarios.filter(pl.col("action_id") == action_id).unique("scenario_id", keep="first")
    parts[:] = [p for p in parts if p.height]
    if not parts:
        return
    counts = pl.concat(parts, rechunk=True).sort("demo_id", "scenario_id")  # the Enums' order is the ids'
    parts.clear()
    seed = seed_of_action(demos, scenarios, action_id)
    scen = scen.with_columns(pl.col("scenario_id").cast(ids[1]))
    strata = (
        scen.filter(pl.col("purpose") == Purpose.TEST)
        .with_columns(
            _n=pl.col("scenario_id").cast(pl.String).str.extract(r"(\d+)$").cast(pl.Int64).fill_null(0)
        )
        .sort("test_group", "_n", "scenario_id")
        .with_columns(test_stratum=(pl.int_range(pl.len()).over("test_group") + 1).cast(pl.Int64))
        .select("scenario_id", "test_stratum")
    )
    # no seed known (a PbD+A-only action): no difficulty, and no demonstration is the seed
    is_seed = (pl.col("demo_id") == seed) if seed in set(ids[0].categories.to_list()) else pl.lit(False)
    seed_diff = counts.filter(is_seed).select("scenario_id", difficulty=pl.col("unreachable_total"))
    info = (
        d_act.unique("demo_id")
        .select("demo_id", "provider")
        .with_columns(pl.col("demo_id").cast(ids[0]))
    )
    lookup = (
        scen.select("scenario_id", "purpose", "difficulty_recorded")
        .join(seed_diff, on="scenario_id", how="left")
        .join(strata, on="scenario_id", how="left")
    )
    for off in range(0, counts.height, slice_pairs):
        out = (
            counts.slice(off, slice_pairs)
            .join(info, on="demo_id", how="left")
            .join(lookup, on="scenario_id", how="left")
            .with_columns(
                action_id=pl.lit(action_id),
                is_seed=is_seed,
                reachable=pl.col("unreachable_total") == 0,
            )
            .sort("demo_id", "scenario_id")
        )
        yield out.select([pl.col(c).cast(t) for c, t in REACHABILITY_COLUMNS.items()])
        del out
    del counts


def reachability_table(
    parts: list[pl.DataFrame],
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    action_id: str,
    ids: tuple[pl.Enum, pl.Enum],
) -> pl.DataFrame:
    """`reachability_slices` in one table (small studies and tests). `parts` is emptied."""
    out = list(reachability_slices(parts, demos, scenarios, action_id, ids))
    return pl.concat(out) if out else pl.DataFrame(schema=REACHABILITY_COLUMNS)
