"""The CLI's edges: --version, and a reader that closes the pipe early."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from pbd.cli import main

pytestmark = pytest.mark.e2e

_CONFTEST = Path(__file__).parent.parent / "assets" / "conftest.py"
_spec = importlib.util.spec_from_file_location("constructed_study_edges", _CONFTEST)
constructed = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(constructed)


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("pbd ")


class _ClosedPipe:
    """stdout whose reader has gone: every write raises BrokenPipeError, as `| head` causes."""

    def __init__(self, path: Path) -> None:
        self._file = path.open("w")

    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self._file.fileno()


def test_a_closed_pipe_ends_quietly(tmp_path, monkeypatch, capsys):
    data = constructed.write_study(tmp_path / "data")
    pipe = _ClosedPipe(tmp_path / "stdout")
    monkeypatch.setattr(sys, "stdout", pipe)
    assert main(["events", "log", "--data", str(data)]) == 0  # no traceback, exit 0
    monkeypatch.undo()
    pipe._file.close()
    assert "Traceback" not in capsys.readouterr().err
