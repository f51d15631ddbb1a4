"""Parse the 2014 study's text files strictly: scenarios, action logs, confidences, success tests.

Every parser reads the whole file and lists every malformed line at once in one
`StudyFileError`, each problem naming the file, the 1-based line number, the field and the value.
A final newline (or trailing blank lines) is accepted; a blank line between data lines is not.

Formats (README of the dataset; decisions the issue left open are marked "decision"):
- scenario `ActionK.txt`: one landmark per line, `x, y, z, qx, qy, qz, qw, dx, dy, dz` — the
  bounding box pose in the robot base frame [m] and its dimensions [m]. Line i is landmark
  `thing{i}` of the seed (verified on the data: every fix bag that was edited stores exactly
  the lines of its scenario file as `thing0`, `thing1`, ...). Quaternions must have norm
  1 +/- `QUATERNION_NORM_TOLERANCE` (1e-3; the files carry ~1e-12), dimensions must be positive.
- `actionLog.txt`: `Fri Feb 28 13:46:06 2014,1`: the local wall-clock time a scenario was
  selected, then the scenario number (decision: 1 .. `max_scenario`, default 15; the earlier
  runs experiment1-3 had up to 30). The weekday must agree with the date. Times are returned
  naive (local); `LOCAL_TIME_ZONE` is the documented assumption that turns them into UTC.
- `user_confidences.txt`: tab separated, 16 integer columns: experiment number, then the 15
  confidences (0-100, percent). Rows with experiment number 0 are the file's empty leading rows
  and must be all zero (decision: they are skipped, not imported).
- `experimentTesting/graphing/task{1,2,3}.txt`: comma separated, 30 rows: test number, then the
  outcome (1 success, 0 failure, empty: not run) of the top-1 .. top-5 demonstration chosen by a
  score function. Decision: the rows are three blocks of ten tests in the order s_o, s_d, s_c.
  The file does not say so; it is the only order that reproduces the paper's Fig. 6 text:
  Action 1 top-1 successes s_d 9 > s_o 6 > s_c 4 and 9 of 10 with a top-5 success for every
  score; Actions 2 and 3 top-1 s_o 7 > s_d 6 > s_c 5.
- `experimentState.yaml`: `{currentProgrammedActionIndex: 14, nProgrammedActions: 15}`.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal
from zoneinfo import ZoneInfo

import numpy as np
from numpy.typing import NDArray

from pbd_model.errors import ValidationError
from pbd_model.events.words import QUATERNION_NORM_TOLERANCE

__all__ = [
    "LOCAL_TIME_ZONE",
    "SCORE_BLOCK_ORDER",
    "ActionLogEntry",
    "ExperimentState",
    "ScenarioFile",
    "ScoreName",
    "StudyFileError",
    "SuccessTestRow",
    "WorkerConfidences",
    "landmark_name",
    "read_action_log",
    "read_experiment_state",
    "read_scenario",
    "read_success_tests",
    "read_user_confidences",
    "to_utc",
]

# Decision: the study ran at the University of Washington, Seattle. The action logs are
# `time.ctime()` strings of the lab machines' local clock: US Pacific time (PST, UTC-8 until
# 2014-03-09 02:00, PDT, UTC-7 after: the logs span Feb 27 - Mar 14 2014, on both sides of the
# switch). The bags' UTC time stamps confirm it (docs/crowd2014.md).
LOCAL_TIME_ZONE: Final = ZoneInfo("America/Los_Angeles")
N_CONFIDENCES: Final = 15
TESTS_PER_SCORE: Final = 10
MAX_RANKS: Final = 5

ScoreName = Literal["s_o", "s_d", "s_c"]
SCORE_BLOCK_ORDER: Final[tuple[ScoreName, ScoreName, ScoreName]] = ("s_o", "s_d", "s_c")

_SCENARIO_FIELDS: Final = ("x", "y", "z", "qx", "qy", "qz", "qw", "dx", "dy", "dz")
_MONTHS: Final = {m: i + 1 for i, m in enumerate(
    ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"))}
_WEEKDAYS: Final = ("Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun")
_CTIME: Final = re.compile(
    r"(?P<wd>[A-Z][a-z]{2}) (?P<mon>[A-Z][a-z]{2}) +(?P<day>\d{1,2}) "
    r"(?P<h>\d{2}):(?P<m>\d{2}):(?P<s>\d{2}) (?P<y>\d{4})")

Problem = tuple[str, object, str]


class StudyFileError(ValidationError):
    """A malformed study file; `problems` hold (`line N field`, value, rule) tuples."""

    def __init__(self, path: Path, problems: list[Problem]):
        lines = "; ".join(f"{field}={value!r}: {rule}" for field, value, rule in problems)
        super().__init__(f"{path}: {lines}", problems)
        self.path = path


def landmark_name(index: int) -> str:
    """The seed's name of the landmark on 0-based scenario line `index`: `thing{index}`."""
    return f"thing{index}"


def _data_lines(path: Path, problems: list[Problem]) -> list[tuple[int, str]]:
    """(1-based line number, text) of every data line; blank lines inside are problems."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyFileError(path, [("file", str(path), "not found")]) from None
    except (OSError, UnicodeDecodeError) as err:
        raise StudyFileError(path, [("file", str(path), f"unreadable ({err})")]) from err
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    out = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            problems.append((f"line {number}", line, "blank line between data lines"))
            continue
        out.append((number, line))
    return out


def _float(text: str, where: str, problems: list[Problem]) -> float:
    try:
        value = float(text)
    except ValueError:
        problems.append((where, text, "expected a number"))
        return math.nan
    if not math.isfinite(value):
        problems.append((where, text, "expected a finite number"))
    return value


def _int(text: str, where: str, problems: list[Problem], low: int, high: int) -> int | None:
    stripped = text.strip()
    if not re.fullmatch(r"[+-]?\d{1,18}", stripped):  # more digits: out of every range here
        problems.append((where, text, f"expected an integer in [{low}, {high}]"))
        return None
    value = int(stripped)
    if not low <= value <= high:
        problems.append((where, text, f"expected an integer in [{low}, {high}]"))
        return None
    return value


# --- scenarios -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ScenarioFile:
    """One scenario: the poses and dimensions of the seed's landmarks, in line order.

    Attributes:
        path: the file.
        poses: (K, 7) bounding-box poses in the robot base frame, `x, y, z` [m],
            `qx, qy, qz, qw`; row i is landmark `thing{i}`.
        dims: (K, 3) bounding-box dimensions `dx, dy, dz` [m].
    """

    path: Path
    poses: NDArray[np.float64]
    dims: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name, width in (("poses", 7), ("dims", 3)):
            array = np.array(getattr(self, name), dtype=np.float64, copy=True).reshape(-1, width)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def landmark_names(self) -> tuple[str, ...]:
        """`thing0`, `thing1`, ... for the file's lines."""
        return tuple(landmark_name(i) for i in range(len(self.poses)))


def read_scenario(path: str | Path) -> ScenarioFile:
    """Parse one scenario file (see the module docstring).

    Raises:
        StudyFileError: missing file, no landmark line, or any malformed line (wrong number of
            fields, a non-number, a non-unit quaternion, a non-positive dimension).
    """
    path = Path(path)
    problems: list[Problem] = []
    rows = []
    for number, line in _data_lines(path, problems):
        fields = line.split(",")
        if len(fields) != len(_SCENARIO_FIELDS):
            problems.append((f"line {number}", line,
                             f"expected {len(_SCENARIO_FIELDS)} comma separated fields "
                             f"{','.join(_SCENARIO_FIELDS)}, got {len(fields)}"))
            continue
        values = [_float(text, f"line {number} {name}", problems)
                  for name, text in zip(_SCENARIO_FIELDS, fields, strict=True)]
        if all(math.isfinite(v) for v in values):
            norm = math.sqrt(sum(v * v for v in values[3:7]))
            if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
                problems.append((f"line {number} qx,qy,qz,qw", values[3:7],
                                 f"quaternion norm {norm:.6g}, expected 1 +/- "
                                 f"{QUATERNION_NORM_TOLERANCE:g}"))
            for name, value in zip(_SCENARIO_FIELDS[7:], values[7:], strict=True):
                if value <= 0:
                    problems.append((f"line {number} {name}", value, "expected a positive size [m]"))
        rows.append(values)
    if not rows and not problems:
        problems.append(("file", str(path), "no landmark line"))
    if problems:
        raise StudyFileError(path, problems)
    array = np.array(rows, dtype=np.float64)
    return ScenarioFile(path=path, poses=array[:, :7], dims=array[:, 7:])


# --- action logs -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ActionLogEntry:
    """One scenario selection of a worker.

    Attributes:
        line: 1-based line number in `actionLog.txt`.
        local_time: the lab's local wall-clock time (naive; see `LOCAL_TIME_ZONE`).
        scenario: the selected scenario / action number (1-15 in the N = 31 study).
    """

    line: int
    local_time: dt.datetime
    scenario: int

    @property
    def utc(self) -> dt.datetime:
        """`local_time` in UTC under the `LOCAL_TIME_ZONE` assumption."""
        return to_utc(self.local_time)


def to_utc(local_time: dt.datetime) -> dt.datetime:
    """A naive local study time as an aware UTC datetime (`LOCAL_TIME_ZONE` assumption).

    The study's times never fall in the repeated hour of a DST switch; `fold=0` is used.
    """
    return local_time.replace(tzinfo=LOCAL_TIME_ZONE).astimezone(dt.UTC)


def _ctime(text: str, where: str, problems: list[Problem]) -> dt.datetime | None:
    match = _CTIME.fullmatch(text)
    if match is None:
        problems.append((where, text, "expected a ctime stamp like 'Fri Feb 28 13:46:06 2014'"))
        return None
    month = _MONTHS.get(match["mon"])
    if month is None:
        problems.append((where, text, f"unknown month {match['mon']!r}"))
        return None
    try:
        value = dt.datetime(int(match["y"]), month, int(match["day"]), int(match["h"]),
                            int(match["m"]), int(match["s"]))
    except ValueError as err:
        problems.append((where, text, f"not a valid date/time ({err})"))
        return None
    if _WEEKDAYS[value.weekday()] != match["wd"]:
        problems.append((where, text, f"weekday {match['wd']!r} does not match the date "
                                      f"({_WEEKDAYS[value.weekday()]})"))
        return None
    return value


def read_action_log(path: str | Path, max_scenario: int = N_CONFIDENCES) -> tuple[
        ActionLogEntry, ...]:
    """Parse `actionLog.txt`: every scenario selection in file order.

    Args:
        path: the log.
        max_scenario: highest valid scenario number (15 for experiments 4-34).

    Raises:
        StudyFileError: missing file, or any malformed line (not two fields, a bad time stamp,
            a scenario number outside 1..max_scenario).
    """
    path = Path(path)
    problems: list[Problem] = []
    entries = []
    for number, line in _data_lines(path, problems):
        fields = line.split(",")
        if len(fields) != 2:
            problems.append((f"line {number}", line, "expected 'TIME,SCENARIO'"))
            continue
        when = _ctime(fields[0], f"line {number} time", problems)
        scenario = _int(fields[1], f"line {number} scenario", problems, 1, max_scenario)
        if when is not None and scenario is not None:
            entries.append(ActionLogEntry(line=number, local_time=when, scenario=scenario))
    if problems:
        raise StudyFileError(path, problems)
    return tuple(entries)


# --- confidences -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WorkerConfidences:
    """One row of `user_confidences.txt`.

    Attributes:
        experiment: the experiment folder number (`experiment{N}`).
        confidences: the 15 confidences [percent, 0-100] of Action1 .. Action15 (s_o).
        line: 1-based line number.
    """

    experiment: int
    confidences: tuple[int, ...]
    line: int


def read_user_confidences(path: str | Path) -> dict[int, WorkerConfidences]:
    """Parse `user_confidences.txt` into {experiment number: its row}.

    Raises:
        StudyFileError: missing file, or any malformed row (not 16 tab-separated integers,
            a confidence outside 0-100, a non-zero value on a leading experiment-0 row, an
            experiment listed twice).
    """
    path = Path(path)
    problems: list[Problem] = []
    rows: dict[int, WorkerConfidences] = {}
    first_line: dict[int, int] = {}
    for number, line in _data_lines(path, problems):
        fields = line.split("\t")
        if len(fields) != 1 + N_CONFIDENCES:
            problems.append((f"line {number}", line,
                             f"expected {1 + N_CONFIDENCES} tab separated integers, "
                             f"got {len(fields)}"))
            continue
        experiment = _int(fields[0], f"line {number} experiment", problems, 0, 10_000)
        values = [_int(text, f"line {number} confidence {k}", problems, 0, 100)
                  for k, text in enumerate(fields[1:], start=1)]
        if experiment:
            if experiment in first_line:
                problems.append((f"line {number} experiment", experiment,
                                 f"listed twice (first on line {first_line[experiment]})"))
                continue
            first_line[experiment] = number
        if experiment is None or any(v is None for v in values):
            continue
        confidences = tuple(v for v in values if v is not None)
        if experiment == 0:
            if any(confidences):
                problems.append((f"line {number}", line,
                                 "an experiment-0 (empty) row must be all zero"))
            continue
        rows[experiment] = WorkerConfidences(experiment, confidences, number)
    if problems:
        raise StudyFileError(path, problems)
    return rows


# --- success tests ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SuccessTestRow:
    """One physical-robot test of one score function.

    Attributes:
        line: 1-based line number.
        score: the score function that ranked the demonstrations (`SCORE_BLOCK_ORDER`).
        test_number: 1-10, the test scenario of this action's success tests.
        outcomes: outcome of the rank-1, rank-2, ... demonstration: True success, False failure,
            None not run (an empty cell). Length = the file's number of outcome columns (5 for
            task1, 1 for task2 and task3).
    """

    line: int
    score: ScoreName
    test_number: int
    outcomes: tuple[bool | None, ...]


def read_success_tests(path: str | Path) -> tuple[SuccessTestRow, ...]:
    """Parse one `task{1,2,3}.txt`: 3 blocks (s_o, s_d, s_c) of tests 1-10 in order.

    Raises:
        StudyFileError: missing file, not 30 rows, rows of different widths, a test number out
            of sequence, or a cell other than 1, 0 or empty.
    """
    path = Path(path)
    problems: list[Problem] = []
    data = _data_lines(path, problems)
    expected_rows = len(SCORE_BLOCK_ORDER) * TESTS_PER_SCORE
    if len(data) != expected_rows:
        problems.append(("rows", len(data), f"expected {expected_rows} (3 scores x 10 tests)"))
    width = len(data[0][1].split(",")) if data else 0
    if data and not 2 <= width <= 1 + MAX_RANKS:
        problems.append((f"line {data[0][0]}", data[0][1],
                         f"expected a test number and 1-{MAX_RANKS} outcomes"))
    rows = []
    for index, (number, line) in enumerate(data):
        fields = line.split(",")
        if len(fields) != width:
            problems.append((f"line {number}", line,
                             f"expected {width} comma separated fields like line 1"))
            continue
        expected_test = index % TESTS_PER_SCORE + 1
        test = _int(fields[0], f"line {number} test", problems, 1, TESTS_PER_SCORE)
        if test is not None and test != expected_test:
            problems.append((f"line {number} test", fields[0],
                             f"expected test {expected_test} (blocks of tests 1-10)"))
        outcomes: list[bool | None] = []
        for rank, cell in enumerate(fields[1:], start=1):
            text = cell.strip()
            if text == "":
                outcomes.append(None)
            elif text in ("0", "1"):
                outcomes.append(text == "1")
            else:
                problems.append((f"line {number} rank {rank}", cell,
                                 "expected 1 (success), 0 (failure) or empty (not run)"))
        if test is not None and index < expected_rows:
            score = SCORE_BLOCK_ORDER[index // TESTS_PER_SCORE]
            rows.append(SuccessTestRow(number, score, test, tuple(outcomes)))
    if problems:
        raise StudyFileError(path, problems)
    return tuple(rows)


# --- experimentState.yaml --------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ExperimentState:
    """`experimentState.yaml`: the GUI's state when the session was saved."""

    current_action_index: int
    n_actions: int


def read_experiment_state(path: str | Path) -> ExperimentState:
    """Parse `{currentProgrammedActionIndex: I, nProgrammedActions: N}` (a one-line YAML map).

    Raises:
        StudyFileError: missing file or any other content.
    """
    path = Path(path)
    problems: list[Problem] = []
    data = _data_lines(path, problems)
    text = " ".join(line.strip() for _, line in data)
    match = re.fullmatch(
        r"\{\s*currentProgrammedActionIndex:\s*(\d{1,9})\s*,\s*nProgrammedActions:\s*(\d{1,9})\s*\}", text)
    if match is None:
        problems.append(("line 1", text, "expected '{currentProgrammedActionIndex: I, "
                                         "nProgrammedActions: N}'"))
        raise StudyFileError(path, problems)
    return ExperimentState(int(match[1]), int(match[2]))
