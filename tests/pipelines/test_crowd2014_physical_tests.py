"""The physical success tests' layouts: notes.txt names the test scenario each was copied from,
the copies are checked, the executions carry the scenario ids, and bad notes refuse the import."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from pbd.cli import main
from pbd_model.events import ExecutionFinished
from pipelines.importers.crowd2014.files import StudyFileError
from pipelines.importers.crowd2014.importer import ImportPlan, StudyImportError, build_import
from pipelines.importers.crowd2014.layout import StudyLayout
from pipelines.importers.crowd2014.physical_tests import physical_tests, read_test_notes

pytestmark = [pytest.mark.realdata]

NOTES = """Format:

Action1.txt (1 unreachable)

Original objects (from gentest_x/Actiony.txt)
\tx\ty
newact\torigdir\torigact
{rows}
"""


def _notes(tmp_path: Path, rows: str) -> Path:
    path = tmp_path / "notes.txt"
    path.write_text(NOTES.format(rows=rows))
    return path


def test_notes_rows_are_read_with_trailing_comments():
    rows = "\n".join(f"{n}\t{n}\t{n + 10}" for n in range(1, 10)) + "\n10\t33\t14 # TODO copy in"
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        parsed = read_test_notes(_notes(Path(d), rows))
    assert parsed[-1][1:] == (10, 33, 14)
    assert [r[1] for r in parsed] == list(range(1, 11))


def test_notes_with_a_missing_test_number_or_a_bad_row_list_every_problem(tmp_path: Path):
    rows = "\n".join(f"{n}\t1\t2" for n in range(1, 9)) + "\n9\tone\t2"
    with pytest.raises(StudyFileError) as info:
        read_test_notes(_notes(tmp_path, rows))
    fields = [p[0] for p in info.value.problems]
    assert fields == ["line 16", "newact"]  # the malformed row and the incomplete 1..10


def _files_named_by_notes(dataset: Path, task: int) -> dict[int, str]:
    """Independent reading of notes.txt: 'N<TAB>D<TAB>K' rows -> test/gentest_D/ActionK."""
    text = (dataset / "experimentTesting" / f"task{task}" / "objects" / "notes.txt").read_text()
    return {int(n): f"test/gentest_{d}/Action{k}"
            for n, d, k in re.findall(r"^(\d+)\t(\d+)\t(\d+)", text, flags=re.M)}


def test_every_layout_is_an_identical_copy_of_the_test_scenario_notes_names(dataset_2014: Path):
    study = StudyLayout(dataset_2014)
    for task in (1, 2, 3):
        tests = physical_tests(study, task)
        assert {t.test_number: t.scenario_id for t in tests} == _files_named_by_notes(dataset_2014, task)
        for t in tests:  # byte-identical in the published data (the check compares numbers)
            assert t.layout_path.read_bytes() == study.test_scenario(t.test_set, t.file_index).read_bytes()


@pytest.mark.slow
def test_the_physical_executions_carry_the_scenario_ids_notes_names(dataset_2014: Path,
                                                                     import_plan_2014: ImportPlan):
    plan = import_plan_2014  # `build_import` of the study, once per run (tests/conftest.py)
    runs = [e.event for e in plan.envelopes if isinstance(e.event, ExecutionFinished)]
    assert len(runs) == 204
    imported = {e.event.scenario_id for e in plan.envelopes if type(e.event).__name__ == "ScenarioSampled"}
    for task in (1, 2, 3):
        named = _files_named_by_notes(dataset_2014, task)
        mine = [e for e in runs if e.action_id == f"crowd-pbd-2014/action{task}"]
        assert {(e.test_number, e.scenario_id) for e in mine} == set(named.items())
    assert {e.scenario_id for e in runs} <= imported
    assert all(e.demo_id is None for e in runs)  # not recorded: reconstructed downstream


def _mirror(src: Path, dst: Path) -> Path:
    for dirpath, _, filenames in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        if "figures" in rel.parts or "snapshots" in rel.parts:
            continue
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for name in filenames:
            (dst / rel / name).symlink_to(Path(dirpath) / name)
    return dst


def _replace(path: Path, text: str) -> None:
    path.unlink()
    path.write_text(text)


@pytest.mark.slow
@pytest.mark.e2e
def test_notes_naming_a_missing_scenario_exits_2_naming_the_file(
    dataset_2014: Path, tmp_path: Path, capsys: pytest.CaptureFixture
):
    copy = _mirror(dataset_2014, tmp_path / "study")
    notes = copy / "experimentTesting" / "task2" / "objects" / "notes.txt"
    _replace(notes, notes.read_text().replace("3\t1\t7", "3\t101\t7"))
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(copy)]) == 2
    err = capsys.readouterr().err
    assert "experimentTesting/task2/objects/notes.txt: line" in err and "origdir=101" in err
    assert not (data / "events").exists() or not any((data / "events").rglob("*.parquet"))


@pytest.mark.slow
def test_a_layout_that_differs_from_its_original_is_refused_naming_the_layout(
    dataset_2014: Path, tmp_path: Path, pr2_fk
):
    copy = _mirror(dataset_2014, tmp_path / "study")
    layout = copy / "experimentTesting" / "task1" / "objects" / "Action3.txt"
    _replace(layout, layout.read_text().replace("0.", "0.1", 1))
    gone = copy / "objects" / "test" / "gentest_33" / "Action14.txt"
    gone.unlink()  # task 3's test 9 names it
    with pytest.raises(StudyImportError) as info:
        build_import(copy, pr2_fk)
    messages = {p: m for p, m, _ in info.value.problems}
    assert "experimentTesting/task1/objects/Action3.txt" in messages
    assert "differ from objects/test/gentest_2/Action2.txt" in messages[
        "experimentTesting/task1/objects/Action3.txt"]
    assert "does not exist" in messages["experimentTesting/task3/objects/notes.txt"]
