"""The matrix streams its tables (bounded memory for a large crowd): step rows reach the spill
file a batch at a time, `reachability` is built in slices, a fix's unmoved steps are gathered
from the seed's resolution; each gives the tables the whole-table path gives, row for row."""

from __future__ import annotations

import polars as pl
import pyarrow.parquet as pq

from assets import matrix, projections
from assets import reachability as reach_table
from assets.defs import _DEMO_VIEWS
from pbd_model.action import resolve
from pipelines.resources import EventStoreResource

from .conftest import BallRobots


def _tables(study_dir):
    store = EventStoreResource(data_dir=str(study_dir))
    demos = projections.build_demonstrations({v: store.events(v) for v in _DEMO_VIEWS})
    scen = projections.build_scenarios(store.events("scenario_sampled"))
    return demos, scen


def test_step_rows_are_written_a_batch_at_a_time_in_table_order(study_dir, tmp_path, monkeypatch):
    demos, scen = _tables(study_dir)
    whole = matrix.solve_action(demos, scen, "a1", BallRobots(), "pr2")
    # one demonstration a batch: as many row groups as batches with kept rows
    monkeypatch.setattr(projections, "BATCH_ROWS", 1)
    real = projections.resolved_parts
    monkeypatch.setattr(projections, "resolved_parts",
                        lambda *a, **k: real(*a, **{**k, "batch_rows": 1}))
    path = tmp_path / "steps.parquet"
    m = matrix.stream_action(demos, scen, "a1", BallRobots(), "pr2", path)
    assert pq.ParquetFile(path).num_row_groups > 1
    streamed = pl.read_parquet(path)
    assert streamed.schema == whole.step_reachability.schema
    assert streamed.equals(whole.step_reachability)  # the same order, without a sort at the end
    assert m.step_rows == streamed.height
    reach = pl.concat(list(m.reachability))
    assert m.rows == reach.height
    assert reach.equals(whole.reachability)


def test_reachability_slices_are_the_table_in_order(study_dir, monkeypatch):
    demos, scen = _tables(study_dir)
    ids = reach_table.action_ids(demos, scen, "a1")
    real = projections.resolved_parts
    monkeypatch.setattr(projections, "resolved_parts", lambda *a, **k: real(*a, **{**k, "batch_rows": 1}))
    counts = [c for c, _s in matrix._action_batches(
        demos, scen, "a1", matrix.step_table.ReasonCache(lambda arm, p: BallRobots().reasons("pr2", arm, p)))]
    assert len(counts) > 1
    whole = reach_table.reachability_table(list(counts), demos, scen, "a1", ids)
    parts = list(reach_table.reachability_slices(list(counts), demos, scen, "a1", ids, slice_pairs=3))
    assert len(parts) == -(-whole.height // 3) and all(p.height <= 3 for p in parts)
    assert pl.concat(parts).equals(whole)
    assert whole["demo_id"].is_sorted() and whole.height == 4 * 4 + 1 + 3


def test_resolution_shared_with_the_seed_is_resolve_bit_for_bit(study_dir):
    demos, scen = _tables(study_dir)
    got = projections.build_resolved_poses(demos, scen, "a1")
    # the reference: every demonstration resolved whole by pbd_model.action.resolve
    sc = scen.filter(pl.col("action_id") == "a1")
    ids = sc["scenario_id"].unique(maintain_order=True).to_list()
    lms = {lid: part.unique("scenario_id", keep="last").sort(
        pl.col("scenario_id").replace_strict(ids, list(range(len(ids))))).select(projections.POSE).to_numpy()
        for (lid,), part in sc.group_by(["landmark_id"])}
    objects = projections.demonstration_objects(demos.filter(pl.col("action_id") == "a1"))
    position = {s: i for i, s in enumerate(ids)}
    for (demo_id, scenario_id), rows in got.group_by(["demo_id", "scenario_id"]):
        demo = objects[str(demo_id)]
        k = position[str(scenario_id)]
        want = resolve(demo, {lid: v[k] for lid, v in lms.items()})
        order = {s.id: j for j, s in enumerate(demo.all_steps)}
        mine = rows.sort(pl.col("step_id").replace_strict(order)).select(projections.POSE).to_numpy()
        assert (mine == want).all(), (demo_id, scenario_id)


def test_write_partitions_takes_a_partition_as_chunks(tmp_path):
    store = EventStoreResource(data_dir=str(tmp_path))
    frame = pl.DataFrame({"action_id": ["a"] * 5 + ["b"] * 2, "v": list(range(7))})
    chunks = (frame.filter(pl.col("action_id") == "a").slice(i, 2) for i in range(0, 5, 2))
    _path, total, head = store.write_partitions(
        "t", "action_id", [("a", chunks), ("b", frame.filter(pl.col("action_id") == "b"))])
    assert total == 7 and head.height == 7
    assert store.read_derived("t").equals(frame)
