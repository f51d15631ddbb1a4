"""Recordings of the 2014 study agree with the reachability matrix of the asset graph."""

from __future__ import annotations

import polars as pl
import pytest

from dashboards.recordings import layout as L
from dashboards.recordings.readback import read_recording
from dashboards.recordings.style import GREY_UNREACHABLE

pytestmark = [pytest.mark.realdata, pytest.mark.slow]

_GREY = (GREY_UNREACHABLE[0] << 24) | (GREY_UNREACHABLE[1] << 16) | (GREY_UNREACHABLE[2] << 8) | 255


@pytest.fixture(scope="module")
def study(materialized_2014, tmp_path_factory):
    from pipelines.resources import EventStoreResource

    data = materialized_2014  # the 2014 import with the whole graph, once per run (read only)
    from assets.recordings import EVENT_VIEWS, build_recordings

    store = EventStoreResource(data_dir=str(data))
    demos, scenarios = store.read_derived("demonstrations"), store.read_derived("scenarios")
    events = {v: store.events(v) for v in EVENT_VIEWS}
    fixes = sorted(demos.filter(pl.col("provider") == "crowd_worker")["demo_id"].unique().to_list())
    seeds = sorted(demos.filter(pl.col("provider") == "local_user")["demo_id"].unique().to_list())
    # written into a folder of this module's: the session's data directory is shared read-only
    out = tmp_path_factory.mktemp("recordings2014")
    index = build_recordings(demos, scenarios, events, out, workers=1, only=[*seeds, *fixes[::40]])
    return out, index, store.read_derived("reachability")


def test_the_three_seeds_are_recorded_with_8_11_and_14_steps_per_arm(study):
    data, index, _ = study
    seeds = index.filter(pl.col("kind") == "seed").sort("recording_id")
    assert seeds["status"].to_list() == ["written"] * 3
    lengths = [len(read_recording(data / p).timeline_values(L.TIMELINE_STEP)) for p in seeds["path"]]
    assert lengths == [8, 11, 14]  # the seed bags' 8, 11 and 14 action steps (both arms per step)


def test_each_fix_opens_at_the_seed_difficulty_and_ends_at_its_own_unreachable_count(study):
    data, index, reach = study
    fixes = index.filter(pl.col("kind") == "fix")
    assert fixes.height >= 10 and set(fixes["status"]) == {"written"}
    for row in fixes.iter_rows(named=True):
        in_scenario = reach.filter(pl.col("scenario_id") == row["scenario_id"])
        seed_count = in_scenario.filter(pl.col("is_seed"))["unreachable_total"].item()
        fix_count = in_scenario.filter(pl.col("demo_id") == row["demo_id"])["unreachable_total"].item()
        rec = read_recording(data / row["path"])
        series = [r[1][0] for r in rec.rows(L.UNREACHABLE_SERIES, "Scalars:scalars", L.TIMELINE_EDIT)]
        assert len(series) == row["n_edits"] + 1
        assert series[0] == seed_count, row["recording_id"]
        assert series[-1] == row["n_unreachable"] == fix_count, row["recording_id"]
        grey = sum(
            c == _GREY
            for arm in ("right", "left")
            for _, colours in rec.rows(L.step_entity(arm, "markers"), "Points3D:colors", L.TIMELINE_STEP)
            for c in colours
        )
        assert grey == fix_count, row["recording_id"]


def test_the_whole_study_s_recordings_stay_under_100_mb_with_the_robot_in_every_file(materialized_2014):
    # Issue 16: 635 MB for 468 files when each embedded the PR2's mesh files; the study now has
    # 672 recordings (the 204 physical executions included). Sizes from the materialized index:
    # the sizes of the files the asset wrote (the `study` fixture above rewrites a few of them;
    # the S3 test checks the index against the files).
    index = pl.read_parquet(materialized_2014 / "derived" / "recordings.parquet")
    written = index.filter(pl.col("status") == "written")
    assert written.height == 672
    total = int(written["bytes"].sum())
    assert total < 100_000_000, f"{total / 1e6:.1f} MB"
    for path in written["path"][::97]:  # the robot is drawn in the files sampled across kinds
        entities = read_recording(materialized_2014 / path).entity_paths()
        assert any(p.startswith("/world/pr2/visual_geometries/") for p in entities), path
