"""The `recordings` asset: the Dagster wrapper around `assets.recordings_build.build_recordings`
(a rerun recording `<data>/recordings/<id>.rrd` of every seed, crowd fix and execution, and the
index table `derived/recordings.parquet`; what is recorded is documented there). A simulated
study's fixes are sampled (`RecordingsConfig.simulated_sample` per action, top-scored and seeded
random); the others are indexed `on_demand` and written by `pbd replay ID`. The names of
`assets.recordings_build` are re-exported here for the callers that used them from this module.
"""

import time
from typing import Any

import dagster as dg
import polars as pl

from assets.progress import notify
from assets.recordings_build import (
    ADHOC_DIR,
    EVENT_VIEWS,
    INDEX_COLUMNS,
    RECORDINGS_DIR,
    SIMULATED_SAMPLE,
    ReplayWarning,
    UnknownRecording,
    _robot_inputs,
    build_recordings,
    plan_recordings,
    recording_file_name,
    replay_from_events,
    scene_for,
    with_reconstructed_demos,
)
from pipelines.resources import EventStoreResource, StoreUnavailable

__all__ = [
    "ADHOC_DIR",
    "EVENT_VIEWS",
    "INDEX_COLUMNS",
    "RECORDINGS_DIR",
    "SIMULATED_SAMPLE",
    "RecordingsConfig",
    "ReplayWarning",
    "UnknownRecording",
    "_robot_inputs",
    "build_recordings",
    "plan_recordings",
    "recording_file_name",
    "recordings_asset",
    "replay_from_events",
    "scene_for",
    "with_reconstructed_demos",
]


class RecordingsConfig(dg.Config):
    """Run configuration of the `recordings` asset.

    Attributes:
        robot_meshes: draw the robot model (URDF meshes, ~1.1 MB of every PR2 file).
        workers: processes writing the files.
        simulated_sample: recordings written per action of a simulated study's fixes (half
            the top-scored, half a seeded random sample); the others are indexed `on_demand`
            and written by `pbd replay ID`. Negative: every fix.
    """

    robot_meshes: bool = True
    workers: int = 2
    simulated_sample: int = SIMULATED_SAMPLE


def _success_tests(store: EventStoreResource) -> pl.DataFrame | None:
    try:
        return store.read_derived("success_tests", columns=["scenario_id", "score", "rank", "demo_id",
                                                             "demo_source", "tied", "source"])
    except StoreUnavailable:  # not materialized yet: executions without a demonstration are skipped
        return None


def _ranking(store: EventStoreResource) -> pl.DataFrame | None:
    """The first-ranked rows of `score_ranking` (the top-scored part of a simulated study's
    sample of recordings)."""
    try:
        ranks = ["rank_s_o", "rank_s_d", "rank_s_c"]
        return store.read_derived(
            "score_ranking", columns=["demo_id", *ranks],
            rows=pl.any_horizontal(*[pl.col(c) == 1 for c in ranks]),
        )
    except StoreUnavailable:  # not materialized: the sample is the seeded random part only
        return None


def _previous_index(store: EventStoreResource) -> pl.DataFrame | None:
    """The index of the last materialization (its fingerprints say which files can stay)."""
    try:
        return store.read_derived("recordings")
    except StoreUnavailable:  # the first materialization
        return None


def _materialize(
    store: EventStoreResource, config: RecordingsConfig
) -> tuple[pl.DataFrame, dict[str, Any]]:
    t0 = time.perf_counter()
    demos = store.read_derived("demonstrations")
    scenarios = store.read_derived("scenarios")
    events = {view: store.events(view) for view in EVENT_VIEWS}
    events["execution_finished"] = with_reconstructed_demos(
        events["execution_finished"], _success_tests(store)
    )
    counts: dict[str, int] = {}
    index = build_recordings(
        demos, scenarios, events, store.root, workers=config.workers, with_robot=config.robot_meshes,
        previous=_previous_index(store), counts=counts, ranking=_ranking(store),
        simulated_sample=None if config.simulated_sample < 0 else config.simulated_sample,
    )
    path = store.write_derived("recordings", index)
    written = index.filter(pl.col("status") == "written")
    meta = {
        "path": str(path),
        "recordings_dir": str(store.root / RECORDINGS_DIR),
        "written": written.height,
        "skipped": index.filter(pl.col("status") == "skipped").height,
        # simulated fixes outside the sample: listed in the index, written by `pbd replay ID`
        "on_demand": index.filter(pl.col("status") == "on_demand").height,
        "files_rewritten": counts.get("rewritten", 0),  # the others' inputs did not change: kept
        "files_unchanged": counts.get("unchanged", 0),
        "megabytes": round(float(written["bytes"].sum() or 0) / 1e6, 1),
        "seconds": round(time.perf_counter() - t0, 2),
    }
    return index, meta


@dg.asset(
    name="recordings",
    deps=[dg.AssetKey("demonstrations"), dg.AssetKey("scenarios"), dg.AssetKey("success_tests"),
          dg.AssetKey("score_ranking")],
    group_name="recordings",
    kinds={"rerun"},
)
def recordings_asset(config: RecordingsConfig, store: EventStoreResource) -> dg.MaterializeResult:
    """A rerun recording (<data>/recordings/<id>.rrd) of every seed in its scene, every crowd
    fix in its query scenario (with its edit timeline; of a simulated study, a sample per action,
    the others indexed `on_demand` for `pbd replay ID`) and every execution whose demonstration
    and scenario are known; the index is `derived/recordings.parquet` (`recordings` in
    `pbd sql`). Open one with `pbd replay ID --spawn` or `rerun FILE`."""
    index, meta = _materialize(store, config)
    notify("recordings", index.height, float(meta["seconds"]))  # the row count of `pbd materialize`
    return dg.MaterializeResult(
        metadata={"dagster/row_count": index.height, **meta, "path": dg.MetadataValue.path(meta["path"])}
    )
