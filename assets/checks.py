"""Asset checks: the event log's envelope, referential integrity of the crowd fixes, a complete
reachability matrix, and shares within [0, 1]. Each check reports what it counted as metadata
and names the first offending rows in its description."""

import dagster as dg
import polars as pl

from assets import defs
from pbd_model.events.words import Purpose
from pipelines.resources import EventStoreResource, StoreUnavailable

__all__ = ["ALL_CHECKS"]


@dg.asset_check(asset=defs.EVENTS.key, description="event ids are unique and seq is gap-free from 1")
def event_log_consistent(store: EventStoreResource) -> dg.AssetCheckResult:
    stats = store.envelope_stats()
    ok = stats["events"] == stats["distinct_event_ids"] and (
        stats["events"] == 0
        or (
            stats["min_seq"] == 1
            and stats["max_seq"] == stats["events"]
            and stats["distinct_seq"] == stats["events"]
        )
    )
    return dg.AssetCheckResult(passed=bool(ok), metadata={k: int(v or 0) for k, v in stats.items()})


@dg.asset_check(
    asset=defs.demonstrations,
    description="every fix refers to a known task, its task to a known scenario and seed",
)
def fixes_reference_known_entities(store: EventStoreResource) -> dg.AssetCheckResult:
    fixes, tasks = store.events("fix_submitted"), store.events("task_assigned")
    scen, demos = store.events("scenario_sampled"), store.events("demonstration_started")
    bad_task = fixes.filter(~pl.col("task_id").is_in(tasks["task_id"].implode()))["task_id"].to_list()
    used = tasks.filter(pl.col("task_id").is_in(fixes["task_id"].implode()))
    bad_scen = used.filter(~pl.col("scenario_id").is_in(scen["scenario_id"].implode()))[
        "scenario_id"
    ].to_list()
    bad_seed = used.filter(~pl.col("demo_id").is_in(demos["demo_id"].implode()))["demo_id"].to_list()
    bad_fix = fixes.filter(~pl.col("demo_id").is_in(demos["demo_id"].implode()))["demo_id"].to_list()
    problems = {
        "unknown tasks": bad_task,
        "unknown scenarios": bad_scen,
        "unknown seeds": bad_seed,
        "unknown fix demonstrations": bad_fix,
    }
    text = "; ".join(f"{k}: {v[:5]}" for k, v in problems.items() if v)
    return dg.AssetCheckResult(
        passed=not text,
        description=text or None,
        metadata={"fixes": fixes.height, **{k.replace(" ", "_"): len(v) for k, v in problems.items()}},
    )


@dg.asset_check(
    asset=dg.AssetKey("reachability"),
    description=(
        "every (demonstration, test scenario) pair, the seed in every query scenario and each fix "
        "in its own query scenario have a row"
    ),
)
def reachability_matrix_complete(store: EventStoreResource) -> dg.AssetCheckResult:
    """Counted one action at a time, reading only the id columns of each table (a 100x crowd's
    matrix is millions of rows). Duplicates are pairs (demonstration, scenario) with more than
    one row within an action (a demonstration and a scenario belong to one action)."""
    try:
        actions = store.read_derived("reachability", columns=["action_id"], distinct=True)
    except StoreUnavailable as err:
        return dg.AssetCheckResult(passed=False, description=str(err))
    demo_ids = store.read_derived(
        "demonstrations",
        columns=["action_id", "demo_id", "provider", "parent_demo_id", "task_scenario_id"],
        distinct=True,
    ).unique("demo_id")
    scen_ids = store.read_derived(
        "scenarios", columns=["action_id", "scenario_id", "purpose"], distinct=True
    ).unique("scenario_id")
    expected_n = rows_n = dupes = 0
    missing_n, first_missing = 0, []
    for action in sorted(actions["action_id"].drop_nulls().to_list()):
        reach = store.read_derived(
            "reachability", where={"action_id": action}, columns=["demo_id", "scenario_id", "is_seed"]
        )
        d = demo_ids.filter(pl.col("action_id") == action)
        s = scen_ids.filter(pl.col("action_id") == action)
        seeds = reach.filter(pl.col("is_seed")).select("demo_id").unique()
        expected = pl.concat(
            [
                # every demonstration in every test scenario of its action
                d.select("demo_id").join(
                    s.filter(pl.col("purpose") == Purpose.TEST).select("scenario_id"), how="cross"
                ),
                # the seed in every query scenario (their difficulty)
                seeds.join(s.filter(pl.col("purpose") != Purpose.TEST).select("scenario_id"), how="cross"),
                # each fix in the query scenario it was made in
                d.filter(pl.col("task_scenario_id").is_in(s["scenario_id"].implode())).select(
                    "demo_id", scenario_id=pl.col("task_scenario_id")
                ),
            ]
        ).unique()
        missing = expected.join(
            reach.select("demo_id", "scenario_id"), on=["demo_id", "scenario_id"], how="anti"
        )
        expected_n += expected.height
        rows_n += reach.height
        dupes += reach.height - reach.select("demo_id", "scenario_id").n_unique()
        missing_n += missing.height
        first_missing += [(action, *r) for r in missing.head(5 - len(first_missing)).rows()]
        del reach, expected, missing
    return dg.AssetCheckResult(
        passed=missing_n == 0 and dupes == 0,
        description=None if missing_n == 0 else f"missing pairs, first: {first_missing}",
        metadata={"expected_pairs": expected_n, "rows": rows_n, "missing": missing_n, "duplicates": dupes},
    )


def _shares_check(asset, table: str, columns: tuple[str, ...]):
    @dg.asset_check(
        asset=asset,
        name=f"{table}_shares_in_unit_interval",
        description=f"{', '.join(columns)} lie in [0, 1]",
    )
    def _check(store: EventStoreResource) -> dg.AssetCheckResult:
        frame = store.read_derived(table)
        bad = frame.filter(
            pl.any_horizontal([(pl.col(c) < 0) | (pl.col(c) > 1) | pl.col(c).is_nan() for c in columns])
        )
        return dg.AssetCheckResult(
            passed=bad.height == 0,
            metadata={"rows": frame.height, "out_of_range": bad.height},
            description=None if bad.height == 0 else f"first rows out of [0, 1]: {bad.head(3).rows()}",
        )

    return _check


ALL_CHECKS = [
    event_log_consistent,
    fixes_reference_known_entities,
    reachability_matrix_complete,
    _shares_check(defs.generalization_curve, "generalization_curve", ("mean",)),
    _shares_check(defs.coverage, "coverage", ("covered_share", "demo_share_mean")),
]
