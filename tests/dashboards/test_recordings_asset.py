"""The recordings asset's builder on a tiny study: files, index rows, the fix's edit timeline."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("robots.reachability")

from assets.recordings import INDEX_COLUMNS, build_recordings, recording_file_name
from dashboards.recordings import layout as L
from dashboards.recordings.readback import read_recording

_spec = importlib.util.spec_from_file_location("study_factory", Path(__file__).with_name("study_factory.py"))
study_factory = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study_factory)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    demos, scenarios, events = study_factory.study_tables()
    index = build_recordings(demos, scenarios, events, data, workers=1)
    return data, index


def test_every_seed_fix_and_known_execution_gets_a_file_and_an_index_row(built):
    data, index = built
    assert dict(index.schema) == INDEX_COLUMNS
    by_id = {r["recording_id"]: r for r in index.iter_rows(named=True)}
    assert set(by_id) == {"seed-1", "fix-1", "exec-1", "exec-2"}
    for rid in ("seed-1", "fix-1", "exec-1"):
        assert by_id[rid]["status"] == "written"
        assert (data / by_id[rid]["path"]).is_file()
        assert by_id[rid]["path"] == f"recordings/{recording_file_name(rid)}"
    assert by_id["exec-2"]["status"] == "skipped" and "unknown" in by_id["exec-2"]["note"]
    assert by_id["seed-1"]["n_unreachable"] == 0  # in its own scene
    assert by_id["fix-1"]["n_unreachable"] == 1  # s2 stays relative to the far box
    assert by_id["fix-1"]["n_edits"] == 1 and by_id["fix-1"]["worker_id"] == "w7"
    assert by_id["exec-1"]["outcome"] == "success" and by_id["exec-1"]["simulated"] is True


def test_the_fix_recording_replays_the_move_on_the_worker_clock(built):
    data, _index = built
    rec = read_recording(data / "recordings" / recording_file_name("fix-1"))
    assert rec.timeline_values(L.TIMELINE_EDIT) == [0, 1]
    clock = rec.timeline_values(L.TIMELINE_WORKER_CLOCK)
    assert [c.total_seconds() for c in clock] == [0.0, 42.0]
    unreachable = rec.rows(L.UNREACHABLE_SERIES, "Scalars:scalars", L.TIMELINE_EDIT)
    assert [r[1][0] for r in unreachable] == [2, 1]  # the opened seed misses both box steps
    assert rec.timeline_values(L.TIMELINE_STEP) == [0, 1, 2]
    assert any(p.startswith("/world/pr2/visual_geometries") for p in rec.entity_paths())


@pytest.mark.slow
def test_the_dagster_asset_writes_the_index_as_a_derived_table(tmp_path):
    import dagster as dg
    import polars as pl

    from assets.recordings import recordings_asset
    from pipelines.resources import EventStoreResource

    demos, scenarios, _events = study_factory.study_tables()
    (tmp_path / "derived").mkdir()
    demos.write_parquet(tmp_path / "derived" / "demonstrations.parquet")
    scenarios.write_parquet(tmp_path / "derived" / "scenarios.parquet")
    store = EventStoreResource(data_dir=str(tmp_path))
    result = dg.materialize([recordings_asset], resources={"store": store})
    assert result.success
    index = pl.read_parquet(tmp_path / "derived" / "recordings.parquet")
    # An empty event log: the seed has no recorded scene and the fix no task, both listed as skipped.
    assert sorted(index["recording_id"].to_list()) == ["fix-1", "seed-1"]
    assert set(index["status"].to_list()) == {"skipped"}


def test_a_rebuild_removes_files_of_recordings_that_no_longer_exist(tmp_path):
    demos, scenarios, _events = study_factory.study_tables()
    stale = tmp_path / "recordings" / "gone.rrd"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    keep = tmp_path / "recordings" / "adhoc" / "mine.rrd"
    keep.parent.mkdir()
    keep.write_bytes(b"ad hoc")
    build_recordings(demos, scenarios, {}, tmp_path, workers=1, with_robot=False)
    assert not stale.exists() and keep.exists()
