"""The layouts of the 2014 physical success tests: which test scenario each test ran in.

`experimentTesting/task{1,2,3}/objects/` (from branch `success-testing-pr2`, dataset README) holds
`Action1..10.txt`, the landmark layouts of the 10 physical tests of seed N (task N), and
`notes.txt`, whose table names the test scenario file each layout was copied from:

    Original objects (from gentest_x/Actiony.txt)
    <TAB>x<TAB>y
    newact<TAB>origdir<TAB>origact
    1<TAB>1<TAB>2            (test 1 = objects/test/gentest_1/Action2.txt)
    ...
    9<TAB>33<TAB>14 # TODO copy in

A row may end in a `#` comment (task 3's row 9 does; its copy is there and identical). Every
row is checked: test numbers 1..10 once each, the named file exists and is a test scenario of
this task's seed (`origact` in the seed's 5 file indices), and the layout file parses to exactly
the same numbers as the file it names (all 30 are byte-identical copies in the published data).
A bad notes file or layout fails with the file named; the importer turns that into a refused
import (the CLI exits 2).

The test scenario id of a physical test is then `layout.test_scenario_id(origdir, origact)`:
the `ExecutionFinished` events of that test carry it (the importer's `_execution_events`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from pipelines.importers.crowd2014 import layout as ids
from pipelines.importers.crowd2014.files import StudyFileError, read_scenario
from pipelines.importers.crowd2014.layout import ACTIONS_PER_SEED, N_TEST_SETS, StudyLayout

__all__ = [
    "TESTS_PER_TASK",
    "PhysicalTest",
    "physical_test_layout",
    "physical_test_notes",
    "physical_tests",
    "read_test_notes",
]

TESTS_PER_TASK: Final = 10
_ROW: Final = re.compile(r"\s*(\d+)\s+(\d+)\s+(\d+)\s*(#.*)?")
_HEADER: Final = re.compile(r"\s*newact\s+origdir\s+origact\s*")


@dataclass(frozen=True, slots=True)
class PhysicalTest:
    """One physical success test of one task (seed).

    Attributes:
        task: the seed / task number (1-3).
        test_number: 1-10, the row of `graphing/task{task}.txt` within each score block.
        test_set: `origdir`, the gentest folder the layout was copied from (1-100).
        file_index: `origact`, the scenario file K (1-15) in that folder.
        scenario_id: the imported test scenario (`test/gentest_{test_set}/Action{file_index}`).
        layout_path: the layout file `experimentTesting/task{task}/objects/Action{n}.txt`.
        line: the 1-based line of `notes.txt` naming it.
    """

    task: int
    test_number: int
    test_set: int
    file_index: int
    scenario_id: str
    layout_path: Path
    line: int


def physical_test_notes(study: StudyLayout, task: int) -> Path:
    return study.root / "experimentTesting" / f"task{task}" / "objects" / "notes.txt"


def physical_test_layout(study: StudyLayout, task: int, test_number: int) -> Path:
    return study.root / "experimentTesting" / f"task{task}" / "objects" / f"Action{test_number}.txt"


def read_test_notes(path: str | Path) -> tuple[tuple[int, int, int, int], ...]:
    """Parse `notes.txt`: (line, test number, origdir, origact) of each table row, in file order.

    Raises:
        StudyFileError: missing file, no `newact origdir origact` header, a malformed row after
            it, or test numbers other than 1..10 once each (every problem listed).
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise StudyFileError(path, [("file", str(path), "not found")]) from None
    except (OSError, UnicodeDecodeError) as err:
        raise StudyFileError(path, [("file", str(path), f"unreadable ({err})")]) from err
    problems: list[tuple[str, object, str]] = []
    header = next((i for i, text in enumerate(lines) if _HEADER.fullmatch(text)), None)
    if header is None:
        raise StudyFileError(path, [("header", "", "expected a line 'newact origdir origact'")])
    rows = []
    for number, text in enumerate(lines[header + 1:], start=header + 2):
        if not text.strip():
            continue
        m = _ROW.fullmatch(text)
        if m is None:
            problems.append((f"line {number}", text, "expected 'NEWACT ORIGDIR ORIGACT' (integers)"))
            continue
        rows.append((number, int(m[1]), int(m[2]), int(m[3])))
    numbers = sorted(r[1] for r in rows)
    if numbers != list(range(1, TESTS_PER_TASK + 1)):
        problems.append(("newact", numbers, f"expected the tests 1..{TESTS_PER_TASK} once each"))
    if problems:
        raise StudyFileError(path, problems)
    return tuple(rows)


def physical_tests(study: StudyLayout, task: int) -> tuple[PhysicalTest, ...]:
    """The 10 physical tests of `task`, each with the test scenario its layout was copied from.

    Raises:
        StudyFileError: `notes.txt` is malformed or names a file that is missing or not a test
            scenario of this task's seed (naming `notes.txt` and the line), or a layout file is
            missing, malformed or differs from the file it names (naming the layout file).
    """
    notes = physical_test_notes(study, task)
    first_k = (task - 1) * ACTIONS_PER_SEED + 1
    seed_files = range(first_k, first_k + ACTIONS_PER_SEED)
    bad_notes: list[tuple[str, object, str]] = []
    tests = []
    for line, n, test_set, k in read_test_notes(notes):
        where = f"line {line}"
        if not 1 <= test_set <= N_TEST_SETS:
            bad_notes.append((f"{where} origdir", test_set, f"expected a gentest folder 1..{N_TEST_SETS}"))
            continue
        if k not in seed_files:
            bad_notes.append((f"{where} origact", k, f"expected a scenario of seed {task}: "
                                                     f"Action{seed_files[0]}..{seed_files[-1]}"))
            continue
        source = study.test_scenario(test_set, k)
        if not source.is_file():
            bad_notes.append((f"{where} gentest_{test_set}/Action{k}.txt", study.relative(source),
                              "names a test scenario file that does not exist"))
            continue
        tests.append(PhysicalTest(task, n, test_set, k, ids.test_scenario_id(test_set, k),
                                  physical_test_layout(study, task, n), line))
    if bad_notes:
        raise StudyFileError(notes, bad_notes)
    for test in tests:
        copy = read_scenario(test.layout_path)
        original = read_scenario(study.test_scenario(test.test_set, test.file_index))
        same = copy.poses.shape == original.poses.shape and np.array_equal(
            copy.poses, original.poses) and np.array_equal(copy.dims, original.dims)
        if not same:
            raise StudyFileError(test.layout_path, [(
                "landmarks", study.relative(test.layout_path),
                f"differ from {study.relative(study.test_scenario(test.test_set, test.file_index))}, "
                f"which notes.txt line {test.line} names as its original")])
    return tuple(sorted(tests, key=lambda t: t.test_number))
