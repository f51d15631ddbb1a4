"""Packaging: the SPDX license string, no `wheel` in the build requirements."""

from __future__ import annotations

import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def test_license_is_an_spdx_string_and_the_build_needs_no_wheel():
    meta = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "BSD-3-Clause"
    assert not any(r.split(">")[0].split("=")[0].strip() == "wheel" for r in meta["build-system"]["requires"])
    assert meta["tool"]["dagster"]["module_name"] == "assets.definitions"


LOCK = PYPROJECT.parent / "requirements.lock"


def _name(requirement: str) -> str:
    import re

    return re.split(r"[\[<>=!~ ;]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def test_the_lock_pins_every_dependency_and_make_installs_it():
    meta = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    pinned = {}
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"not pinned in requirements.lock: {line!r}"
            pinned[_name(name)] = version
    wanted = [*meta["project"]["dependencies"], *meta["project"]["optional-dependencies"]["dev"]]
    missing = sorted({_name(r) for r in wanted} - set(pinned))
    assert not missing, f"requirements.lock lacks {missing}: run make lock"
    makefile = (PYPROJECT.parent / "Makefile").read_text(encoding="utf-8")
    assert "-r $(LOCK)" in makefile and "--no-deps -e" in makefile


def test_rerun_comes_without_the_catalog_extra_and_reads_recordings_back_without_it(tmp_path):
    import subprocess
    import sys

    meta = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    rerun = [r for r in meta["project"]["dependencies"] if _name(r) == "rerun-sdk"]
    assert rerun and "[" not in rerun[0], rerun
    assert "datafusion" not in LOCK.read_text(encoding="utf-8")
    blocker = tmp_path / "blocked"
    blocker.mkdir()
    (blocker / "datafusion.py").write_text("raise ImportError('datafusion is not installed')\n")
    probe = (
        "import rerun as rr\n"
        f"rec = rr.RecordingStream('probe'); rec.save({str(tmp_path / 'r.rrd')!r})\n"
        "rec.log('box', rr.Points3D([[1.0, 2.0, 3.0]])); rec.flush(); del rec\n"
        "from dashboards.recordings.readback import read_recording\n"
        f"print(sorted(read_recording({str(tmp_path / 'r.rrd')!r}).entity_paths()))\n"
    )
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(blocker), str(PYPROJECT.parent)])}
    run = subprocess.run([sys.executable, "-W", "error", "-c", probe], capture_output=True,
                         text=True, env=env, timeout=120, cwd=PYPROJECT.parent)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "/box" in run.stdout
