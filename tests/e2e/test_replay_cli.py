"""`pbd replay` end to end on a data directory holding only the event log (the constructed study
of tests/assets/conftest.py, no derived table), files read back with rerun's own reader. The first
two tests run the command once as a process (`pbd.cli.main` in a fresh interpreter, rerun strict
through `RERUN_STRICT`), which also reports the top-level modules it imported: `pbd replay` must
not import Dagster (issue 16: it cost 2.3 s of a 7 s replay). The others call the same entry
point in this process (rerun strict mode on, no display), which spares a process start with its
imports per test."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e
pytest.importorskip("robots.reachability")

from assets.recordings import recording_file_name  # noqa: E402
from dashboards.recordings import layout as L  # noqa: E402
from dashboards.recordings.readback import read_recording  # noqa: E402

_CONFTEST = Path(__file__).parent.parent / "assets" / "conftest.py"
_spec = importlib.util.spec_from_file_location("constructed_study", _CONFTEST)
constructed = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(constructed)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    data = tmp_path_factory.mktemp("data")
    constructed.write_study(data)
    assert not (data / "derived").exists()  # the replay needs no materialized table
    return data


# `pbd.cli.main(argv)` as `python -m pbd.cli` runs it, then the name of every module the
# command imported, as the last line of stderr (as tests/e2e/test_cli_help.py probes).
_PROBE = """
import json, sys
from pbd.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:
    code = e.code
print(json.dumps(sorted(sys.modules)), file=sys.stderr)
sys.exit(code)
"""


def _pbd_process(*args: str) -> tuple[subprocess.CompletedProcess, set[str]]:
    """`pbd replay ARGS` as a process, without a display, rerun strict: (the process with the
    probe's line taken off stderr, the modules it imported)."""
    full_env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    full_env["RERUN_STRICT"] = "1"  # rerun strict mode in the command's process too
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, "replay", *args],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=180,
        check=False,
    )
    *err, modules = done.stderr.rstrip("\n").split("\n")
    done.stderr = "\n".join(err)
    return done, set(json.loads(modules))


@pytest.fixture(scope="module")
def fix_process(data_dir, tmp_path_factory) -> tuple[subprocess.CompletedProcess, set[str], Path]:
    """`pbd replay f1 --save FILE` run once as a process: (process, modules imported, FILE)."""
    out = tmp_path_factory.mktemp("fix") / "fix.rrd"
    done, modules = _pbd_process("--data", str(data_dir), "f1", "--save", str(out))
    return done, modules, out


@pytest.fixture
def replay(capsys, monkeypatch):
    """`replay(*args)`: `pbd replay ARGS` through `pbd.cli.main` in this process, without a
    display and in rerun strict mode, as (returncode, stdout, stderr)."""
    import rerun as rr

    from pbd.cli import main

    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    before = rr.strict_mode()
    rr.set_strict_mode(True)

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        try:
            code = main(["replay", *args])
        except SystemExit as e:  # argparse
            code = e.code if isinstance(e.code, int) else 2
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(["pbd", "replay", *args], code, out, err)

    yield run
    rr.set_strict_mode(before)


def test_replay_builds_a_fix_recording_from_the_event_log_alone(fix_process):
    done, _modules, out = fix_process
    assert done.returncode == 0, done.stderr
    assert "fix f1: 2 steps" in done.stdout and "1 edits" in done.stdout
    rec = read_recording(out)
    assert rec.timeline_values(L.TIMELINE_EDIT) == [0, 1]
    assert any(p.startswith("/world/pr2/visual_geometries") for p in rec.entity_paths())


def test_replay_imports_no_dagster(fix_process):
    """The replay's import chain (`assets.recordings_build`, `pipelines.event_frames`) stays
    clear of Dagster and of the Dagster resources; it still draws with rerun."""
    done, modules, _out = fix_process
    assert done.returncode == 0, done.stderr
    top = {m.split(".")[0] for m in modules}
    assert {"rerun", "assets.recordings_build"} <= top | modules  # the probe saw the command's imports
    assert not {m for m in top if m.startswith("dagster")}
    assert "pipelines.resources" not in modules and "assets.recordings" not in modules


def test_replay_writes_the_asset_s_file_under_a_readable_name(data_dir, replay):
    done = replay("--data", str(data_dir), "x1")
    assert done.returncode == 0, done.stderr
    assert (data_dir / "recordings" / "x1.rrd").is_file()
    assert f"rerun {data_dir / 'recordings' / 'x1.rrd'}" in done.stdout
    assert recording_file_name("experiment7/Action4") == "experiment7/Action4.rrd"
    assert recording_file_name("../x") == "%2E%2E/x.rrd"  # never escapes the folder
    assert recording_file_name("adhoc/1") != "adhoc/1.rrd"  # the ad hoc folder stays the command's


def test_an_unknown_id_suggests_ids_of_the_same_kind(data_dir, replay):
    done = replay("--data", str(data_dir), "f9")
    assert done.returncode == 2
    assert "unknown recording id 'f9'; did you mean fix ids: " in done.stderr
    assert "x1" not in done.stderr and "seed" not in done.stderr.split("did you mean")[1]


def test_replay_records_a_demonstration_in_another_scenario(data_dir, tmp_path, replay):
    out = tmp_path / "seed-t1.rrd"
    done = replay("--data", str(data_dir), "seed", "--scenario", "test/gt1/t1", "--save", str(out))
    assert done.returncode == 0, done.stderr
    assert "warning" not in done.stderr  # the scenario is of the seed's own action
    assert read_recording(out).timeline_values(L.TIMELINE_STEP) == [0, 1]
    bad = replay("--data", str(data_dir), "seed", "--scenario", "test/gt9/t1")
    assert bad.returncode == 2 and "did you mean test scenario ids: test/gt1/t1" in bad.stderr


def test_a_scenario_of_another_action_warns(tmp_path, replay):
    from pbd_model.events import ScenarioSampled
    from pipelines.store import Store

    data = constructed.write_study(tmp_path / "data")
    with Store(data) as store:
        store.append(
            [
                ScenarioSampled(
                    scenario_id="other/t1",
                    action_id="a2",
                    purpose="test",
                    study_id="mini",
                    landmarks=(constructed._lm((0.5, 0.0)),),
                    sampler="manual",
                    sampler_settings_json="{}",
                    seed=None,
                )
            ]
        )
    done = replay("--data", str(data), "f1", "--scenario", "other/t1", "--save", str(tmp_path / "x.rrd"))
    assert done.returncode == 0, done.stderr
    assert "warning: scenario 'other/t1' belongs to action 'a2' but 'f1' demonstrates 'a1'" in done.stderr


def test_spawn_without_a_display_fails_clearly_and_writes_nothing(data_dir, tmp_path, replay):
    out = tmp_path / "never.rrd"
    done = replay("--data", str(data_dir), "f1", "--spawn", "--save", str(out))
    assert done.returncode == 2
    assert "no display" in done.stderr and "--save FILE" in done.stderr
    assert not out.exists()


def test_an_execution_that_names_no_demonstration_says_so(data_dir, replay):
    from pbd_model.events import ExecutionFinished
    from pipelines.store import Store

    with Store(data_dir) as store:
        store.append(
            [
                ExecutionFinished(
                    execution_id="phys-1",
                    outcome="success",
                    action_id="a1",
                    test_number=1,
                    score="s_o",
                    rank=1,
                    source="physical",
                    study_id="mini",
                )
            ]
        )
    done = replay("--data", str(data_dir), "phys-1")
    assert done.returncode == 2
    assert "names no recorded demonstration" in done.stderr
