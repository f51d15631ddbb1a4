"""The Definitions load, hold every asset, check, the job and the sensor, and validate."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import dagster as dg
import pytest

from assets.definitions import JOB_NAME, build_definitions

EXPECTED_ASSETS = {
    "events",
    "demonstrations",
    "scenarios",
    "reachability",
    "step_reachability",
    "generalization_curve",
    "coverage",
    "score_ranking",
    "success_tests",
    "confidence_vs_difficulty",
    "worker_times",
    "learning_effect",
    "questionnaire_summary",
    "adaptation_effort",
    "report",
    "recordings",
    "lineage",
}


def test_definitions_load_with_every_asset_check_job_and_sensor(tmp_path):
    defs = build_definitions(tmp_path)
    graph = defs.resolve_asset_graph()
    assert {k.to_user_string() for k in graph.get_all_asset_keys()} == EXPECTED_ASSETS
    assert len(graph.asset_check_keys) == 5
    assert defs.resolve_job_def(JOB_NAME) is not None
    assert defs.resolve_sensor_def("new_events").default_status == dg.DefaultSensorStatus.RUNNING
    assert defs.resources["store"].data_dir == str(tmp_path.resolve())
    parts = graph.get(dg.AssetKey("reachability")).partitions_def
    assert isinstance(parts, dg.DynamicPartitionsDefinition) and parts.name == "action"


def test_store_follows_pbd_data(monkeypatch, tmp_path):
    monkeypatch.setenv("PBD_DATA", str(tmp_path))
    assert build_definitions().resources["store"].data_dir == str(tmp_path.resolve())


@pytest.mark.slow  # a dagster subprocess that imports the whole code location
def test_dagster_definitions_validate_passes_with_no_flags(tmp_path):
    # The module comes from [tool.dagster] in pyproject.toml, as for `dagster dev` (make ui).
    cmd = [sys.executable, "-m", "dagster", "definitions", "validate"]
    out = subprocess.run(
        cmd,
        cwd=Path(__file__).resolve().parents[2],
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "PBD_DATA": str(tmp_path), "DAGSTER_HOME": str(tmp_path)},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "All code locations passed validation" in out.stderr + out.stdout
