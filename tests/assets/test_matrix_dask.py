"""The reachability matrix solved once (both tables from one pass) and on Dask: the same tables
bit for bit as the in-process run, whatever the batching of demonstrations."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from assets import matrix, projections
from assets import step_reachability as step_table
from assets.defs import _DEMO_VIEWS
from pbd_model.events.words import POSE_COLUMNS
from pipelines.compute import DaskResource, parse_dask
from pipelines.resources import EventStoreResource, RobotsResource

from .conftest import BallRobots


def _tables(study_dir):
    store = EventStoreResource(data_dir=str(study_dir))
    demos = projections.build_demonstrations({v: store.events(v) for v in _DEMO_VIEWS})
    scen = projections.build_scenarios(store.events("scenario_sampled"))
    return demos, scen


class CountingBall(BallRobots):
    """The ball robot, recording every pose the engine is asked about (in this process)."""

    def reasons(self, robot, arm, poses):
        _ASKED.extend((arm, tuple(p)) for p in np.asarray(poses).tolist())
        return super().reasons(robot, arm, poses)


_ASKED: list = []


def test_each_distinct_pose_is_solved_once_for_both_tables(study_dir):
    demos, scen = _tables(study_dir)
    _ASKED.clear()
    out = matrix.solve_action(demos, scen, "a1", CountingBall(), "pr2")
    assert len(_ASKED) == len(set(_ASKED)) == out.solved
    resolved = projections.build_resolved_poses(demos, scen, "a1")
    distinct = resolved.select("arm", *projections.POSE).unique().height
    assert out.solved == distinct
    # the step table's misses are the pair counts, pair by pair and arm by arm
    misses = (out.step_reachability.filter(~pl.col("reachable"))
              .group_by("demo_id", "scenario_id", "arm").len())
    right = out.reachability.filter(pl.col("unreachable_right") > 0).select(
        "demo_id", "scenario_id", n=pl.col("unreachable_right").cast(pl.UInt32))
    got = misses.filter(pl.col("arm") == "right").select("demo_id", "scenario_id", n="len")
    assert got.sort("demo_id", "scenario_id").equals(right.sort("demo_id", "scenario_id"))
    assert out.reachability.height == 4 * 4 + 1 + 3


def test_grain_seed_everywhere_fixes_at_home_and_only_misses_elsewhere(study_dir):
    demos, scen = _tables(study_dir)
    out = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2").step_reachability
    grains = dict(out.group_by("grain").len().iter_rows())
    # the seed: 2 steps x 5 scenarios; 3 fixes x 2 steps in q1; misses of fixes in test scenarios
    assert grains["seed"] == 10 and grains["own_scenario"] == 6
    other = out.filter(pl.col("grain") == "unreachable")
    assert other.height and not other["reachable"].any() and (other["purpose"] == "test").all()
    assert (other["reason_kind"] == "reach").all() and (other["reach_m"] > 0).all()
    ok_rows = out.filter(pl.col("reachable"))
    assert ok_rows["reason_kind"].null_count() == ok_rows.height


def test_plan_tasks_splits_whole_demonstrations(study_dir):
    demos, scen = _tables(study_dir)
    plan = matrix.plan_tasks(demos, scen, "a1", task_rows=1)
    assert [len(p) for p in plan] == [1, 1, 1, 1]
    assert sorted(d for p in plan for d in p) == sorted(demos["demo_id"].unique().to_list())
    assert matrix.plan_tasks(demos, scen, "a1") == [sorted(demos["demo_id"].unique().to_list())]


def test_on_dask_threads_the_tables_equal_the_in_process_run_bit_for_bit(study_dir):
    demos, scen = _tables(study_dir)
    here = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2")
    with DaskResource(address="local:2", processes=False).client() as client:
        there = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2", client=client, task_rows=1)
    assert there.tasks == 4
    assert there.reachability.equals(here.reachability)
    assert there.step_reachability.equals(here.step_reachability)


@pytest.fixture(scope="module")
def pool2():
    """One local pool of two processes for the module's pool tests (each start of a spawned
    process imports the engine: seconds of CPU); each test leaves it with nothing pending."""
    with matrix.LocalPool(2) as pool:
        yield pool
        assert not pool.pending and pool.then is None


def test_on_the_local_pool_the_tables_equal_the_in_process_run_bit_for_bit(study_dir, monkeypatch,
                                                                           pool2):
    demos, scen = _tables(study_dir)
    here = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2")
    monkeypatch.setattr(matrix, "POOL_MIN_ROWS", 1)  # the study is tiny: pool it anyway
    pool = pool2
    there = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2", pool=pool)
    again = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2", pool=pool)  # warm caches
    assert there.tasks >= 2 and again.tasks == there.tasks
    for out in (there, again):
        assert out.reachability.equals(here.reachability)
        assert out.step_reachability.equals(here.step_reachability)


def test_the_next_action_queued_ahead_on_the_pool_gives_its_in_process_tables(study_dir, monkeypatch,
                                                                             pool2):
    demos, scen = _tables(study_dir)
    d_b, sc_b = (f.with_columns(action_id=pl.lit("b1")) for f in (demos, scen))
    here = matrix.solve_action(d_b, sc_b, "b1", BallRobots(), "pr2")
    monkeypatch.setattr(matrix, "POOL_MIN_ROWS", 1)
    pool = pool2
    assert not pool.pending and pool.then is None
    pool.next_action(d_b, sc_b, "b1", BallRobots(), "pr2")
    first = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2", pool=pool)
    assert "b1" in pool.pending and pool.then is None  # submitted behind a1's tasks
    there = matrix.solve_action(d_b, sc_b, "b1", BallRobots(), "pr2", pool=pool)
    assert not pool.pending
    assert first.tasks >= 2 and there.tasks == first.tasks
    assert there.reachability.equals(here.reachability)
    assert there.step_reachability.equals(here.step_reachability)


def test_a_small_action_or_one_worker_stays_in_this_process(study_dir):
    demos, scen = _tables(study_dir)
    with matrix.LocalPool(1) as one, matrix.LocalPool(2) as two:
        for pool in (one, two):  # one worker; an action below POOL_MIN_ROWS
            out = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2", pool=pool)
            assert out.tasks == 1 and pool._ex is None


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_a_bad_matrix_workers_setting_is_an_error_naming_it(value, monkeypatch):
    from pbd_model.errors import ValidationError

    monkeypatch.setenv(matrix.MATRIX_WORKERS_ENV, value)
    with pytest.raises(ValidationError, match=matrix.MATRIX_WORKERS_ENV):
        matrix.LocalPool()


@pytest.mark.slow
def test_on_dask_worker_processes_the_real_engine_gives_the_in_process_tables(study_dir):
    demos, scen = _tables(study_dir)
    robots = RobotsResource()
    here = matrix.solve_action(demos, scen, "a1", robots, "pr2")
    with DaskResource(address="local:2").client() as client:
        there = matrix.solve_action(demos, scen, "a1", robots, "pr2", client=client, task_rows=1)
        usage = client.run(matrix.worker_usage)
    assert len(usage) == 2 and all(u["peak_rss_mb"] > 0 for u in usage.values())
    assert there.reachability.equals(here.reachability)
    assert there.step_reachability.equals(here.step_reachability)


@pytest.mark.parametrize(
    ("value", "want"),
    [("", ("off", None)), ("local", ("local", 2)), ("local:3", ("local", 3)),
     ("tcp://10.0.0.5:8786", ("address", "tcp://10.0.0.5:8786"))],
)
def test_the_dask_setting_is_off_local_or_a_scheduler_address(value, want):
    assert parse_dask(value) == want


@pytest.mark.parametrize("value", ["local:0", "local:x", "dask", "tcp://"])
def test_a_bad_dask_setting_is_an_error_naming_the_value(value):
    from pbd_model.errors import ValidationError

    with pytest.raises(ValidationError, match="dask"):
        parse_dask(value)


def test_an_unreachable_scheduler_is_an_error_naming_its_address():
    import socket

    from pipelines.compute import DaskUnavailable

    with socket.socket() as sock:  # a loopback port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(DaskUnavailable, match=address), \
            DaskResource(address=address, connect_timeout_s=2).client():
        pass


@pytest.mark.slow
def test_the_dagster_run_on_dask_writes_the_in_process_tables(tmp_path, materialized_study):
    from pbd.commands.materialize import materialize

    from .conftest import write_study

    # in process: the session's run of the whole graph on the same study and robot, Dask off
    here, _summary = materialized_study
    path = write_study(tmp_path / "dask")
    dask = DaskResource(address="local:2", processes=False)
    materialize(path, ["+reachability"], resources={"robots": BallRobots(), "dask": dask})
    tables = {name: {t: pl.read_parquet(p / "derived" / f"{t}.parquet")
                     for t in ("reachability", "step_reachability")}
              for name, p in (("here", here), ("dask", path))}
    for t in ("reachability", "step_reachability"):
        assert tables["dask"][t].height and tables["dask"][t].equals(tables["here"][t]), t


def test_selecting_one_table_of_the_matrix_selects_both():
    from assets.definitions import defs, resolve_selection

    assert {"reachability", "step_reachability"} <= set(resolve_selection(defs, ["reachability"]))
    assert {"reachability", "step_reachability"} <= set(resolve_selection(defs, ["step_reachability"]))


# The row-by-row reference of the matrix (the array path of `assets.matrix._solve_parts` must
# give its tables): solve a resolved frame's rows through the cache, keep the step table's rows.


def _solve_rows(frame: pl.DataFrame, cache: step_table.ReasonCache) -> tuple[np.ndarray, pl.DataFrame]:
    """(ok (N,) of the frame's rows, the reason columns of its unreachable rows with their row
    number `_row`), each distinct pose not cached solved once by the cache's engine."""
    n = frame.height
    ok = np.zeros(n, bool)
    pose = np.ascontiguousarray(frame.select(list(POSE_COLUMNS)).to_numpy(), dtype=np.float64)
    arm_col = frame["arm"]
    miss_rows, miss_parts = [], []
    for name in arm_col.unique().sort().to_list():
        sel = np.flatnonzero((arm_col == name).to_numpy())
        c, pos = cache.lookup(str(name), pose[sel])
        hit = c["ok"][pos]
        ok[sel] = hit
        mpos = pos[~hit]
        miss_rows.append(sel[~hit])
        miss_parts.append(pl.DataFrame({
            "reason_kind": pl.Series(c["kind"][mpos].tolist(), dtype=pl.String),
            "reason_detail": pl.Series(c["detail"][mpos].tolist(), dtype=pl.String),
            "reach_m": pl.Series(c["reach_m"][mpos], dtype=pl.Float64).fill_nan(None),
            "blocking_joints": pl.Series(c["blocking"][mpos].tolist(), dtype=pl.String),
        }))
    rows = np.concatenate(miss_rows) if miss_rows else np.zeros(0, np.int64)
    reasons = (pl.concat(miss_parts) if miss_parts else pl.DataFrame(
        schema={"reason_kind": pl.String, "reason_detail": pl.String, "reach_m": pl.Float64,
                "blocking_joints": pl.String})).with_columns(_row=pl.Series(rows, dtype=pl.Int64))
    return ok, reasons


def _step_rows(frame: pl.DataFrame, ok: np.ndarray, reasons: pl.DataFrame, keep_all: pl.Expr | None,
               seed_id: str | None) -> pl.DataFrame:
    """The rows of `frame` the table keeps, with `reachable`, the reasons and `grain`: every
    row where `keep_all` holds (grain "seed" for the seed's, else "own_scenario"; None: no row
    kept whole), and the unreachable rows of the others (grain "unreachable")."""
    base = frame.drop(list(POSE_COLUMNS)).with_columns(reachable=pl.Series(ok),
                                                 _row=pl.int_range(frame.height, dtype=pl.Int64))
    whole = pl.lit(False) if keep_all is None else keep_all
    kept = base.with_columns(_whole=whole).filter(pl.col("_whole") | ~pl.col("reachable"))
    return (
        kept.join(reasons, on="_row", how="left")
        .with_columns(
            grain=pl.when(~pl.col("_whole")).then(pl.lit("unreachable"))
            .when(pl.col("demo_id") == (seed_id or "")).then(pl.lit("seed"))
            .otherwise(pl.lit("own_scenario")))
        .drop("_row", "_whole")
    )


def _row_by_row(demos, scen, action_id, robots, robot):
    """The matrix as resolving every row (`projections.resolved_batches`) and solving the rows
    one batch at a time (`_solve_rows`, `_step_rows`): the reference the array path keeps."""
    from assets import reachability as reach_table

    ids = reach_table.action_ids(demos, scen, action_id)
    seed = reach_table.seed_of_action(demos, scen, action_id)
    own = demos.select("demo_id", _own="task_scenario_id").unique("demo_id")
    cache = step_table.ReasonCache(lambda arm, p: robots.reasons(robot, arm, p))
    counts, steps = [], []
    for batch in projections.resolved_batches(demos, scen, action_id, batch_rows=7):
        ok, reasons = _solve_rows(batch, cache)
        counts.append(reach_table.pair_counts(batch, ok, ids))
        tagged = batch.with_columns(_own=pl.col("demo_id").replace_strict(
            own["demo_id"], own["_own"], default=None, return_dtype=pl.String))
        at_home = (pl.col("scenario_id") == pl.col("_own")).fill_null(False)
        whole = (pl.col("demo_id") == (seed or "")) | at_home
        steps.append(_step_rows(tagged, ok, reasons, whole, seed).drop("_own"))
    return (reach_table.reachability_table(counts, demos, scen, action_id, ids),
            step_table.step_table(steps, scen, action_id, seed))


def test_the_array_path_gives_the_tables_of_solving_every_resolved_row(study_dir, monkeypatch):
    demos, scen = _tables(study_dir)
    reach, steps = _row_by_row(demos, scen, "a1", BallRobots(), "pr2")
    assert steps.filter(pl.col("grain") == "unreachable").height  # misses, reasons and seed rows
    for batch_rows in (1, 7, projections.BATCH_ROWS):  # one demonstration a batch, a few, all
        real = projections.resolved_parts
        monkeypatch.setattr(projections, "resolved_parts",
                            lambda *a, _r=real, _b=batch_rows, **k: _r(*a, **{**k, "batch_rows": _b}))
        out = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2")
        assert out.reachability.equals(reach)
        assert out.step_reachability.equals(steps)
        monkeypatch.undo()
