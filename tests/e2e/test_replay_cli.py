"""`pbd replay` end to end: the command run as a process on a data directory built by the
recordings asset's builder, files read back with rerun's own reader."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e
pytest.importorskip("robots.reachability")

from assets.recordings import build_recordings  # noqa: E402
from dashboards.recordings import layout as L  # noqa: E402
from dashboards.recordings.readback import read_recording  # noqa: E402

_FACTORY = Path(__file__).parent.parent / "dashboards" / "study_factory.py"
_spec = importlib.util.spec_from_file_location("study_factory", _FACTORY)
study_factory = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study_factory)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    data = tmp_path_factory.mktemp("data")
    demos, scenarios, events = study_factory.study_tables()
    (data / "derived").mkdir()
    demos.write_parquet(data / "derived" / "demonstrations.parquet")
    scenarios.write_parquet(data / "derived" / "scenarios.parquet")
    build_recordings(demos, scenarios, events, data, workers=1).write_parquet(
        data / "derived" / "recordings.parquet"
    )
    return data


def _pbd(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    full_env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    full_env["RERUN_STRICT"] = "1"  # rerun strict mode in the command's process too
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "pbd.cli", "replay", *args],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=120,
        check=False,
    )


def test_replay_saves_a_fix_recording_that_rerun_reads_back(data_dir, tmp_path):
    out = tmp_path / "fix.rrd"
    done = _pbd("--data", str(data_dir), "fix-1", "--save", str(out))
    assert done.returncode == 0, done.stderr
    assert "fix fix-1: 3 steps, 1 unreachable, 1 edits" in done.stdout
    rec = read_recording(out)
    assert rec.timeline_values(L.TIMELINE_STEP) == [0, 1, 2]
    assert rec.timeline_values(L.TIMELINE_EDIT) == [0, 1]


def test_an_unknown_id_lists_the_close_matches(data_dir):
    done = _pbd("--data", str(data_dir), "fix-l")
    assert done.returncode == 2
    assert "unknown recording id 'fix-l'; did you mean: fix-1" in done.stderr


def test_replay_records_any_demonstration_in_another_scenario(data_dir, tmp_path):
    out = tmp_path / "seed-far.rrd"
    done = _pbd("--data", str(data_dir), "seed-1", "--scenario", "query-1", "--save", str(out))
    assert done.returncode == 0, done.stderr
    rec = read_recording(out)
    grey = [
        c
        for c in rec.rows(L.step_entity("right", "markers"), "Points3D:colors", "step")[0][1]
        if c == 0x808080FF
    ]
    assert len(grey) == 2  # the two steps relative to the box, moved 1.75 m away
    bad = _pbd("--data", str(data_dir), "seed-1", "--scenario", "query-2")
    assert bad.returncode == 2 and "did you mean: query-1" in bad.stderr


def test_spawn_without_a_display_fails_clearly_and_writes_nothing(data_dir, tmp_path):
    out = tmp_path / "never.rrd"
    done = _pbd("--data", str(data_dir), "fix-1", "--spawn", "--save", str(out))
    assert done.returncode == 2
    assert "no display" in done.stderr and "--save FILE" in done.stderr
    assert not out.exists()


def test_a_data_dir_without_the_index_says_what_to_run(tmp_path):
    done = _pbd("--data", str(tmp_path), "fix-1")
    assert done.returncode == 2 and "materialize" in done.stderr
