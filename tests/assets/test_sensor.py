"""The `new_events` sensor: runs are requested when events arrive and not otherwise."""

from __future__ import annotations

import dagster as dg

from assets.definitions import affected_assets, build_definitions
from pipelines.resources import EventStoreResource
from pipelines.store import Store


def _evaluate(defs: dg.Definitions, instance: dg.DagsterInstance, cursor: str | None):
    sensor = defs.resolve_sensor_def("new_events")
    ctx = dg.build_sensor_context(
        instance=instance, cursor=cursor, definitions=defs, resources={"store": defs.resources["store"]}
    )
    return sensor.evaluate_tick(ctx)


def test_sensor_skips_on_an_empty_store_and_fires_once_per_new_batch(tmp_path, constructed_events):
    defs = build_definitions(tmp_path)
    events = constructed_events
    with dg.DagsterInstance.ephemeral() as instance:
        empty = _evaluate(defs, instance, None)
        assert empty.run_requests == [] and "no new events" in (empty.skip_message or "")
        with Store(tmp_path) as store:
            store.append(events[:-1])
        first = _evaluate(defs, instance, empty.cursor)
        assert len(first.run_requests) == 1
        assert first.cursor == str(len(events) - 1)
        req = first.run_requests[0]
        keys = {k.to_user_string() for k in req.asset_selection}
        assert {"demonstrations", "scenarios", "reachability", "generalization_curve", "report"} <= keys
        assert req.tags["dagster/asset_partition_range_start"] == "a1"
        assert [r.partition_keys for r in first.dynamic_partitions_requests] == [["a1"]]
        # nothing new since the cursor: no run
        quiet = _evaluate(defs, instance, first.cursor)
        assert quiet.run_requests == []
        # one ExecutionFinished arrives: only the success tests, the report and the recordings
        with Store(tmp_path) as store:
            store.append(events[-1:])
        last = _evaluate(defs, instance, first.cursor)
        assert {k.to_user_string() for k in last.run_requests[0].asset_selection} == {
            "success_tests",
            "report",
            "recordings",
        }
        assert last.run_requests[0].run_key == f"events-{len(events)}-{len(events)}"


def test_affected_assets_follow_the_graph():
    assert affected_assets(["QuestionnaireAnswered"]) == ["questionnaire_summary", "report"]
    assert "reachability" in affected_assets(["ScenarioSampled"])
    assert "reachability" not in affected_assets(["TaskOpened"])


def test_high_water_mark_of_an_empty_directory_is_zero(tmp_path):
    assert EventStoreResource(data_dir=str(tmp_path)).high_water_mark() == 0


def test_a_study_without_actions_requests_no_per_action_assets(tmp_path, constructed_events):
    defs = build_definitions(tmp_path)
    with dg.DagsterInstance.ephemeral() as instance:
        with Store(tmp_path) as store:
            store.append(constructed_events[:1])  # StudyDefined only
        tick = _evaluate(defs, instance, None)
        req = tick.run_requests[0]
        assert [k.to_user_string() for k in req.asset_selection] == ["report"]
        assert "dagster/asset_partition_range_start" not in req.tags
        assert tick.dynamic_partitions_requests == []
