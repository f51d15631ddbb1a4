"""The Dagster assets of the analysis graph (their checks: `assets.checks`).

Each asset reads its inputs through the `store` resource, calls one builder (assets.projections,
reachability, crowd, people), writes `derived/<asset>.parquet` and returns a `MaterializeResult` with the row
count, a markdown preview and the seconds it took. A partitioned asset's table is one file
holding every partition (column `action_id`); a run replaces the rows of its partitions.

`reachability` and `step_reachability` are partitioned by action (`ACTION_PARTITIONS`, dynamic:
the actions of whatever study the store holds), made together by one multi-asset
(`reachability_matrix`: each pose resolved and solved once, in process or on Dask). It handles
every partition key of the run in one invocation, so one run over the partition range of all
actions carries the whole graph in dependency order (the sensor and `pbd materialize` launch exactly that).
"""

import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import dagster as dg
import polars as pl
from dagster import AssetExecutionContext

from assets import crowd, matrix, people, projections
from assets import reachability as reach_table
from assets._plots import lines_markdown
from assets.memory import release
from assets.partitions import ACTION_PARTITIONS_NAME
from assets.progress import notify, report_compute, tick
from pbd_model.events.words import Provider, Purpose
from pipelines.compute import DaskResource
from pipelines.resources import EventStoreResource, RobotsResource
from pipelines.store.location import S3Location

__all__ = ["ACTION_PARTITIONS", "ACTION_PARTITIONS_NAME", "ALL_ASSETS", "EVENTS", "GROUP", "preview_markdown"]

ACTION_PARTITIONS = dg.DynamicPartitionsDefinition(name=ACTION_PARTITIONS_NAME)
EVENTS = dg.AssetSpec(
    "events",
    description="The append-only event log (Parquet under <data>/events, written by pipelines.store); "
    "the `new_events` sensor watches its high-water mark.",
    group_name="store",
    kinds={"parquet"},
)
GROUP = "analyses"
# The slices of `reachability` the figures read (pushed down to Parquet: bounded memory).
CROWD_TESTS = (pl.col("purpose") == Purpose.TEST) & (
    (pl.col("provider") == Provider.CROWD_WORKER) | pl.col("is_seed")
)
SEED_ROWS = pl.col("is_seed")


def preview_markdown(frame: pl.DataFrame, n: int = 8) -> str:
    """The first `n` rows as a markdown table (numbers to 4 significant digits)."""
    head = frame.head(n)
    if head.width == 0:
        return "(no columns)"

    def cell(v: object) -> str:
        if v is None:
            return ""
        return f"{v:.4g}" if isinstance(v, float) else str(v).replace("|", "/")

    lines = ["| " + " | ".join(head.columns) + " |", "|" + "---|" * head.width]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in head.iter_rows()]
    return "\n".join(lines) if head.height else "(empty table)\n\n" + "\n".join(lines)


def _result(
    name: str, rows: int, head: pl.DataFrame, path: Path | S3Location, t0: float, *,
    asset_key: str | None = None,
    **extra: object,
) -> dg.MaterializeResult:
    release()  # what the asset freed goes back to the OS before the next asset runs
    seconds = time.perf_counter() - t0
    notify(name, rows, seconds)
    md: dict[str, Any] = {  # Dagster metadata values
        "dagster/row_count": rows,
        "path": dg.MetadataValue.path(str(path)),
        "preview": dg.MetadataValue.md(preview_markdown(head)),
        "seconds": round(seconds, 3),
    }
    md.update({k: v for k, v in extra.items() if v is not None})
    return dg.MaterializeResult(asset_key=asset_key, metadata=md)


def _write(store: EventStoreResource, name: str, frame: pl.DataFrame, t0: float, *,
           asset_key: str | None = None, **extra: object):
    path = store.write_derived(name, frame)
    return _result(name, frame.height, frame.head(8), path, t0, asset_key=asset_key, **extra)


def _reach_by_action(
    store: EventStoreResource, rows: pl.Expr, columns: tuple[str, ...] = crowd.FIGURE_COLUMNS
) -> crowd.ReachByAction:
    """The `rows` slice of `reachability`, `columns` only, read one action at a time (a 100x
    crowd's matrix is millions of rows: a figure holds one action's slice, not the table)."""
    actions = store.read_derived("reachability", rows=rows, columns=["action_id"], distinct=True)
    return crowd.ReachByAction(
        tuple(sorted(actions["action_id"].drop_nulls().to_list())),
        lambda a: store.read_derived("reachability", rows=rows & (pl.col("action_id") == a), columns=columns),
    )


# ----------------------------------------------------------------------------------- projections

_DEMO_VIEWS = projections.DEMONSTRATION_VIEWS


@dg.asset(deps=[EVENTS], group_name=GROUP, kinds={"polars"})
def demonstrations(store: EventStoreResource) -> dg.MaterializeResult:
    """Every demonstration's final steps (seeds, crowd fixes, adaptations), one row per step in
    the step's own frame: the fold of recording and edit events (assets.projections)."""
    t0 = time.perf_counter()
    frame = projections.build_demonstrations({v: store.events(v) for v in _DEMO_VIEWS})
    n = frame["demo_id"].n_unique() if frame.height else 0
    return _write(store, "demonstrations", frame, t0, demonstrations=n)


@dg.asset(deps=[EVENTS], group_name=GROUP, kinds={"polars"})
def scenarios(store: EventStoreResource) -> dg.MaterializeResult:
    """Every sampled scenario (query and test), one row per (scenario, landmark), base frame."""
    t0 = time.perf_counter()
    frame = projections.build_scenarios(store.events("scenario_sampled"))
    n = frame["scenario_id"].n_unique() if frame.height else 0
    return _write(store, "scenarios", frame, t0, scenarios=n)


def _action_inputs(store: EventStoreResource, action: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """One action's rows of `demonstrations` and `scenarios` (pushed down to Parquet)."""
    where = {"action_id": action}
    return store.read_derived("demonstrations", where=where), store.read_derived("scenarios", where=where)


def _spilled(paths: list[tuple[str, Path]], rows: int = 1_000_000):
    """(action, its rows as chunks of at most `rows`) read back one row group at a time from the
    spill files (one chunk alive, not the action's table)."""
    import pyarrow.parquet as pq

    def chunks(path: Path) -> Iterator[pl.DataFrame]:
        for batch in pq.ParquetFile(path).iter_batches(batch_size=rows):
            yield pl.DataFrame(pl.from_arrow(batch))

    for key, path in paths:
        yield key, chunks(path)


@dg.multi_asset(
    name="reachability_matrix",
    outs={
        "reachability": dg.AssetOut(
            group_name=GROUP,
            kinds={"numpy"},
            description="Every (demonstration, scenario) pair of the action with its unreachable "
            "steps per arm and in total: the full matrix over test scenarios (and the seed and each "
            "fix in the query scenarios), the seed's count as `difficulty`, each test scenario's "
            "stratum (assets.reachability).",
        ),
        "step_reachability": dg.AssetOut(
            group_name=GROUP,
            kinds={"numpy"},
            description="Per step of a demonstration in a scenario: reachable, and if not why "
            "(outside the arm's reach by how much, or the joint limits that block it); the seed's "
            "steps in every scenario and each fix's in its own query scenario, all of them; of the "
            "other (fix, test scenario) pairs only the unreachable steps (assets.step_reachability).",
        ),
    },
    deps=[demonstrations, scenarios],
    partitions_def=ACTION_PARTITIONS,
    can_subset=False,
)
def reachability_matrix(
    context: AssetExecutionContext, store: EventStoreResource, robots: RobotsResource, dask: DaskResource
):
    """`reachability` and `step_reachability` from one pass (assets.matrix): each pair's steps
    resolved once, each distinct pose solved once with its reason; per action, in this process,
    on this machine's other cores (`matrix.LocalPool`: worker processes, started only for an
    action large enough) or as Dask tasks of batches of whole demonstrations (`dask`,
    pipelines.compute). Both tables stream into their files: the step rows of each batch go to
    the action's spill file as they are solved (until `reachability` is written), and
    `reachability` is written in slices from the action's Enum-coded pair counts, so a batch's
    rows and one action's counts are held, not an action's tables (`matrix.stream_action`)."""
    t0 = time.perf_counter()
    spill = Path(tempfile.mkdtemp(prefix="pbd-step-reachability-"))
    spilled: list[tuple[str, Path]] = []
    rows: dict[str, int] = {}
    compute = dask.describe()
    counts: dict[str, int] = {"tasks": 0, "solved_poses": 0}
    try:
        with dask.client() as client, matrix.LocalPool() as pool:

            def built():
                keys = list(context.partition_keys)
                ahead = _action_inputs(store, keys[0]) if keys else None
                for k, key in enumerate(keys):
                    assert ahead is not None
                    demos, scen = ahead
                    robot = reach_table.robot_of_action(demos, key)
                    ahead = _action_inputs(store, keys[k + 1]) if k + 1 < len(keys) else None
                    if client is None and ahead is not None:  # its tasks queue behind this one's
                        pool.next_action(*ahead, keys[k + 1], robots,
                                         reach_table.robot_of_action(ahead[0], keys[k + 1]))
                    path = spill / f"{len(spilled)}.parquet"
                    m = matrix.stream_action(
                        demos, scen, key, robots, robot, path, client=client,
                        pool=None if client is not None else pool,
                        on_pairs=lambda n: tick("reachability", n, "pairs"))
                    del demos, scen
                    counts["tasks"] += m.tasks
                    counts["solved_poses"] += m.solved
                    spilled.append((key, path))
                    rows[key] = m.rows
                    yield key, m.reachability  # its slices, built as they are written
                    del m
                    release()

            path, total, head = store.write_partitions("reachability", "action_id", built())
            if client is not None:
                usage = client.run(matrix.worker_usage)
                report_compute("reachability_matrix", {"compute": compute, "workers": usage})
        done = _result("reachability", total, head, path, t0, asset_key="reachability",
                       rows_per_action=dg.MetadataValue.json(rows), compute=compute, **counts)
        t1 = time.perf_counter()
        path, total, head = store.write_partitions("step_reachability", "action_id", _spilled(spilled))
        steps = _result("step_reachability", total, head, path, t1, asset_key="step_reachability",
                        solved_with="reachability (one pass, assets.matrix)")
    finally:
        shutil.rmtree(spill, ignore_errors=True)
    return done, steps


# ----------------------------------------------------------------------------------- crowd figures

REACHABILITY = dg.AssetKey("reachability")  # an output of `reachability_matrix`


@dg.asset(deps=[REACHABILITY], group_name=GROUP, kinds={"numpy"})
def generalization_curve(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 4: share of test scenarios with >= 1 reachable crowd demonstration vs n random
    demonstrations (100 runs, explicit seed), mean and std, per group: the 2014 protocol (strata,
    10 sizes, subsets per test scenario) and ours (difficulty, every n), column protocol."""
    t0 = time.perf_counter()
    frame = crowd.build_generalization_curve(_reach_by_action(store, CROWD_TESTS))
    plot = lines_markdown(
        frame, "n", "mean", ("action_id", "difficulty"), "share of test scenarios reachable"
    )
    return _write(
        store,
        "generalization_curve",
        frame,
        t0,
        seed=crowd.CURVE_SEED,
        resamples=crowd.CURVE_RESAMPLES,
        plot=dg.MetadataValue.md(plot) if plot else None,
    )


@dg.asset(deps=[REACHABILITY], group_name=GROUP, kinds={"numpy"})
def coverage(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 5: with all crowd data, the share of test scenarios made reachable and the share of
    crowd demonstrations reachable per test scenario, per stratum (the 2014 protocol) and per
    difficulty (ours), column protocol."""
    t0 = time.perf_counter()
    frame = crowd.build_coverage(_reach_by_action(store, CROWD_TESTS))
    plot = lines_markdown(
        frame, "difficulty", "covered_share", ("action_id",), "covered share per difficulty"
    )
    return _write(store, "coverage", frame, t0, plot=dg.MetadataValue.md(plot) if plot else None)


@dg.asset(deps=[REACHABILITY, demonstrations], group_name=GROUP, kinds={"numpy"})
def score_ranking(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 6: s_o, s_d, s_c of every reachable (crowd demonstration, test scenario) pair and its
    rank under each score, in the action's score variant (column score_function: the 2014 code's,
    STUDY_CODE_2014, for the 2014 study; the paper's equations elsewhere), ties by a seeded random
    key (and s_o's by s_d first in the paper's variant); tie_<score> counts the tied."""
    t0 = time.perf_counter()
    frame = crowd.build_score_ranking(
        _reach_by_action(store, CROWD_TESTS),
        lambda a: store.read_derived(
            "demonstrations", where={"action_id": a}, columns=crowd.SCORE_DEMO_COLUMNS
        ),
        store.events("fix_submitted"),
    )
    return _write(store, "score_ranking", frame, t0, seed=crowd.RANKING_SEED)


@dg.asset(deps=[score_ranking, scenarios], group_name=GROUP, kinds={"polars"})
def success_tests(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 6: the recorded executions chosen by a score (physical tests, simulated executions)
    with their outcome, the demonstration executed (recorded, or reconstructed from the ranking
    for the 2014 physical tests, with its tie size) and our rank of the same pair."""
    t0 = time.perf_counter()
    frame = crowd.build_success_tests(
        store.events("execution_finished"),
        store.read_derived("score_ranking"),
        store.read_derived("scenarios"),
    )
    return _write(store, "success_tests", frame, t0)


@dg.asset(deps=[REACHABILITY, scenarios], group_name=GROUP, kinds={"numpy"})
def confidence_vs_difficulty(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 9: fixes per (action, difficulty of the query scenario, confidence decile)."""
    t0 = time.perf_counter()
    frame = crowd.build_confidence_vs_difficulty(
        store.events("fix_submitted"),
        store.events("task_assigned"),
        store.read_derived("reachability", rows=SEED_ROWS),
        store.read_derived("scenarios"),
    )
    return _write(store, "confidence_vs_difficulty", frame, t0)


# ----------------------------------------------------------------------------------- people


@dg.asset(deps=[REACHABILITY, scenarios], group_name=GROUP, kinds={"numpy"})
def worker_times(store: EventStoreResource) -> dg.MaterializeResult:
    """Figs. 7-8: time per (worker, task) from the TaskOpened log, and per unreachable marker."""
    t0 = time.perf_counter()
    frame = people.build_worker_times(
        store.events("task_opened"),
        store.events("task_assigned"),
        store.read_derived("reachability", rows=SEED_ROWS),
        store.read_derived("scenarios"),
        store.events("worker_session_started"),
        store.events("worker_session_ended"),
    )
    return _write(store, "worker_times", frame, t0)


@dg.asset(deps=[worker_times], group_name=GROUP, kinds={"scipy"})
def learning_effect(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 8: the power law of practice per worker and pooled, with 95 % intervals, and the
    spikes at action switches (observed / fitted)."""
    t0 = time.perf_counter()
    frame = people.build_learning_effect(store.read_derived("worker_times"))
    return _write(store, "learning_effect", frame, t0)


@dg.asset(deps=[EVENTS], group_name=GROUP, kinds={"polars"})
def questionnaire_summary(store: EventStoreResource) -> dg.MaterializeResult:
    """Fig. 10: mean and std per questionnaire item (NASA-TLX, Likert); empty, with the reason,
    when the study has no answers (the 2014 release)."""
    t0 = time.perf_counter()
    frame, reason = people.build_questionnaire_summary(store.events("questionnaire_answered"))
    return _write(
        store,
        "questionnaire_summary",
        frame,
        t0,
        empty_reason=dg.MetadataValue.text(reason) if reason else None,
    )


@dg.asset(deps=[EVENTS], group_name=GROUP, kinds={"polars"})
def adaptation_effort(store: EventStoreResource) -> dg.MaterializeResult:
    """Table I: DEMO and MOD gesture counts and programming time per locally programmed or
    adapted demonstration."""
    t0 = time.perf_counter()
    views = (
        "demonstration_started",
        "step_recorded",
        "demonstration_completed",
        "step_moved",
        "step_frame_changed",
        "step_duplicated",
        "step_deleted",
        "steps_reordered",
        "edit_reverted",
    )
    frame = people.build_adaptation_effort({v: store.events(v) for v in views})
    return _write(store, "adaptation_effort", frame, t0)


ALL_ASSETS = [
    demonstrations,
    scenarios,
    reachability_matrix,
    generalization_curve,
    coverage,
    score_ranking,
    success_tests,
    confidence_vs_difficulty,
    worker_times,
    learning_effect,
    questionnaire_summary,
    adaptation_effort,
]
