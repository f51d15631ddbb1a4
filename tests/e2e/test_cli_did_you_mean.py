"""A misspelt name gets the close names of the same kind (issue 16, item 5): an event type, a
SQL view, a Dagster asset. (Recording ids: tests/e2e/test_replay_cli.py.)"""

from __future__ import annotations

import pytest

from pbd.cli import main
from pbd_model.events import example_study
from pipelines.store import Store

pytestmark = pytest.mark.e2e


@pytest.fixture
def data(tmp_path):
    with Store(tmp_path / "data") as s:
        s.append(example_study())
    return tmp_path / "data"


@pytest.mark.parametrize(("typed", "meant", "other_spelling"), [
    ("StepRecordd", "StepRecorded", "step_recorded"),
    ("step_recordd", "step_recorded", "StepRecorded"),
])
def test_events_log_type(data, capsys, typed, meant, other_spelling) -> None:
    assert main(["events", "log", "--data", str(data), "--type", typed]) == 2
    err = capsys.readouterr().err
    hint = err.split("did you mean ", 1)[1].split("?", 1)[0].split(", ")
    assert hint[0] == meant and other_spelling not in hint


def test_sql_view(data, capsys) -> None:
    assert main(["sql", "--data", str(data), "SELECT * FROM step_recordd"]) == 2
    assert 'Did you mean "step_recorded"' in capsys.readouterr().err


def test_materialize_select(data, capsys) -> None:
    assert main(["materialize", "--data", str(data), "--select", "coverag+"]) == 2
    assert "did you mean coverage" in capsys.readouterr().err
