"""Dagster remembers: one persistent instance under the data directory for the CLI and the UI,
partitions registered when events arrive, Dagster's selection syntax, one process per run,
the event log's check on the events, code versions and storage kinds."""

from __future__ import annotations

import dagster as dg
import pytest

from assets.definitions import (
    JOB_NAME,
    build_definitions,
    instance_for,
    resolve_selection,
    sync_partitions,
)
from pbd_model.errors import PbdError
from pipelines.paths import dagster_home


def test_the_instance_lives_under_the_data_directory_unless_dagster_home_is_set(tmp_path, monkeypatch):
    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    assert dagster_home(tmp_path) == (tmp_path / ".dagster").resolve()
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "elsewhere"))
    assert dagster_home(tmp_path) == tmp_path / "elsewhere"


@pytest.mark.slow
def test_a_materialization_is_remembered_by_the_next_process(materialized_study, monkeypatch):
    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    path, _summary = materialized_study
    with instance_for(path) as instance:  # a new instance object on the same home
        event = instance.get_latest_materialization_event(dg.AssetKey("demonstrations"))
        assert event is not None
        assert "a1" in instance.get_dynamic_partitions("action")


def test_actions_become_partitions_when_events_arrive(study_dir, monkeypatch):
    from pbd.cli import main

    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    assert sync_partitions(study_dir) == ["a1"]  # what `pbd import` / `events append` call
    assert sync_partitions(study_dir) == []  # once
    jsonl = study_dir / "more.jsonl"
    jsonl.write_text(
        '{"event_type": "ScenarioSampled", "occurred_at": "2014-02-28T13:46:06Z", "scenario_id": "b/q1",'
        ' "event_id": "ev-b1", "actor_kind": "system", "actor_id": "test",'
        ' "action_id": "b1", "purpose": "query",'
        ' "landmarks": [], "sampler": "manual", "sampler_settings_json": "{}", "seed": null}\n'
    )
    assert main(["events", "append", "--data", str(study_dir), str(jsonl)]) == 0
    with instance_for(study_dir) as instance:
        assert set(instance.get_dynamic_partitions("action")) == {"a1", "b1"}


def test_select_takes_dagster_selection_syntax(tmp_path):
    defs = build_definitions(tmp_path)
    down = resolve_selection(defs, ["reachability+"])
    assert "reachability" in down and "coverage" in down and "demonstrations" not in down
    assert resolve_selection(defs, ["coverage,scenarios"]) == ["coverage", "scenarios"]
    assert "demonstrations" in resolve_selection(defs, ["+reachability"])
    with pytest.raises(PbdError, match=r"nope.*known assets: .*coverage"):
        resolve_selection(defs, ["nope"])


def test_the_job_runs_in_one_process_with_versions_kinds_and_the_log_check(tmp_path):
    defs = build_definitions(tmp_path)
    assert defs.resolve_job_def(JOB_NAME).executor_def is dg.in_process_executor
    graph = defs.resolve_asset_graph()
    check_assets = {k.name: k.asset_key.to_user_string() for k in graph.asset_check_keys}
    assert check_assets["event_log_consistent"] == "events"
    for key in graph.get_all_asset_keys():
        node = graph.get(key)
        if key.to_user_string() == "events":
            continue
        assert node.code_version, key
    assert "parquet" in graph.get(dg.AssetKey("coverage")).kinds
