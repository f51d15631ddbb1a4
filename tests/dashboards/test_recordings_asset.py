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


def _files(data: Path) -> dict[str, tuple[int, int]]:
    """recording file -> (inode, mtime): a file written again is a new inode (renamed into place)."""
    return {
        p.relative_to(data).as_posix(): (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in (data / "recordings").rglob("*.rrd")
    }


def test_a_second_build_rewrites_nothing_and_a_changed_event_exactly_its_recordings(tmp_path):
    import polars as pl

    demos, scenarios, events = study_factory.study_tables()
    counts: dict[str, int] = {}
    first = build_recordings(demos, scenarios, events, tmp_path, workers=1, counts=counts)
    assert counts == {"rewritten": 3, "unchanged": 0}
    before = _files(tmp_path)

    again = build_recordings(demos, scenarios, events, tmp_path, workers=1, previous=first, counts=counts)
    assert counts == {"rewritten": 0, "unchanged": 3}
    assert _files(tmp_path) == before
    assert again.equals(first)  # the same index, sizes included

    # The execution's outcome changes: its recording only (the fix it executed is not its input).
    changed = dict(events)
    changed["execution_finished"] = events["execution_finished"].with_columns(
        outcome=pl.when(pl.col("execution_id") == "exec-1").then(pl.lit("failure")).otherwise("outcome")
    )
    third = build_recordings(demos, scenarios, changed, tmp_path, workers=1, previous=again, counts=counts)
    after = _files(tmp_path)
    assert counts == {"rewritten": 1, "unchanged": 2}
    assert {f for f in before if after[f] != before[f]} == {"recordings/exec-1.rrd"}
    shown = read_recording(tmp_path / "recordings" / "exec-1.rrd").property("crowd_pbd")
    assert shown["outcome"] == "failure"

    # The fix's edit happens later on the worker clock: the fix's recording only.
    changed["step_moved"] = events["step_moved"].with_columns(pl.col("occurred_at") + pl.duration(seconds=8))
    fourth = build_recordings(demos, scenarios, changed, tmp_path, workers=1, previous=third, counts=counts)
    assert counts == {"rewritten": 1, "unchanged": 2}
    assert {f for f, v in _files(tmp_path).items() if v != after[f]} == {"recordings/fix-1.rrd"}
    clock = read_recording(tmp_path / "recordings" / "fix-1.rrd").timeline_values(L.TIMELINE_WORKER_CLOCK)
    assert [c.total_seconds() for c in clock] == [0.0, 50.0]

    # A kept file that was removed or truncated since is written again; a recording that no
    # longer exists loses its file.
    (tmp_path / "recordings" / "seed-1.rrd").write_bytes(b"torn")
    changed["execution_finished"] = changed["execution_finished"].filter(pl.col("execution_id") != "exec-1")
    build_recordings(demos, scenarios, changed, tmp_path, workers=1, previous=fourth, counts=counts)
    assert counts == {"rewritten": 1, "unchanged": 1}
    assert sorted(_files(tmp_path)) == ["recordings/fix-1.rrd", "recordings/seed-1.rrd"]
    assert read_recording(tmp_path / "recordings" / "seed-1.rrd").property("crowd_pbd")["kind"] == "seed"


def test_the_fingerprint_follows_every_input_of_the_file(tmp_path, scene_factory, steps_factory, edits_for):
    import numpy as np

    from dashboards.recordings import scene_fingerprint

    base = scene_fingerprint(scene_factory())
    assert base == scene_fingerprint(scene_factory())  # stable: a rebuilt scene keeps its files
    moved = steps_factory().poses_base.copy()
    moved[4, 2] += 1e-9
    others = [
        scene_factory(steps=steps_factory(poses_base=moved)),
        scene_factory(steps=steps_factory(reachable=[True] * 6)),
        scene_factory(title="another title"),
        scene_factory(recording_id="demo-2"),
        scene_factory(outcome="failure", kind="execution"),
        scene_factory(notes=("worker w1",)),
        scene_factory(edits=edits_for(steps_factory())),
        scene_factory(simulated=True),
    ]
    fingerprints = [scene_fingerprint(s) for s in others]
    assert base not in fingerprints and len(set(fingerprints)) == len(others)
    demos, scenarios, events = study_factory.study_tables()
    index = build_recordings(demos, scenarios, events, tmp_path, workers=1)
    bare = build_recordings(demos, scenarios, events, tmp_path / "bare", workers=1, with_robot=False)
    fp = dict(zip(index["recording_id"], index["fingerprint"], strict=True))
    assert fp["exec-2"] is None and len({fp["seed-1"], fp["fix-1"], fp["exec-1"]}) == 3  # skipped: none
    assert set(bare["fingerprint"].drop_nulls()).isdisjoint(fp.values())  # no robot drawn: other files
    assert np.all(index["bytes"].drop_nulls().to_numpy() > 0)
