"""The study's text files parse into exact values; every malformed line is named with its field."""

from __future__ import annotations

import datetime as dt
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipelines.importers.crowd2014.bags import read_action_bag
from pipelines.importers.crowd2014.files import (
    StudyFileError,
    read_action_log,
    read_experiment_state,
    read_scenario,
    read_success_tests,
    read_user_confidences,
    to_utc,
)

# --- synthetic files (no dataset needed) -----------------------------------------------------

LINE = "0.757664009693,-0.326688823349,0.638032227755,0.0,0.0,0.11354631913,0.993532703746," \
       "0.140946324722,0.0966388155749,0.0660033226013"


def test_a_scenario_line_becomes_a_base_frame_pose_and_dimensions(tmp_path: Path) -> None:
    path = tmp_path / "Action1.txt"
    path.write_text(LINE + "\n" + LINE.replace("0.757664009693", "0.5") + "\n")
    scenario = read_scenario(path)
    assert scenario.poses.shape == (2, 7) and scenario.dims.shape == (2, 3)
    assert scenario.poses[0, 0] == 0.757664009693 and scenario.poses[1, 0] == 0.5
    assert scenario.dims[0, 2] == 0.0660033226013
    assert scenario.landmark_names == ("thing0", "thing1")
    assert not scenario.poses.flags.writeable


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (LINE.replace("0.638032227755", "abc"), r"line 2 z='abc': expected a number"),
        (LINE + ",0.1", r"line 2=.*expected 10 comma separated fields"),
        (LINE.replace("0.993532703746", "0.5"), r"line 2 qx,qy,qz,qw=.*quaternion norm 0\.51"),
        (LINE.replace("0.0966388155749", "-0.1"), r"line 2 dy=-0\.1: expected a positive"),
        (LINE.replace("0.0,0.0,", "nan,0.0,"), r"line 2 qx='nan': expected a finite number"),
    ],
)
def test_a_malformed_scenario_line_names_file_line_field_and_value(
    tmp_path: Path, line: str, expected: str
) -> None:
    path = tmp_path / "Action3.txt"
    path.write_text(LINE + "\n" + line + "\n")
    with pytest.raises(StudyFileError, match=r"Action3\.txt: " + expected) as info:
        read_scenario(path)
    assert info.value.path == path


def test_every_problem_of_a_file_is_listed_and_blank_inner_lines_are_errors(
    tmp_path: Path,
) -> None:
    path = tmp_path / "Action3.txt"
    path.write_text(LINE.replace("0.0,0.0,", "x,0.0,") + "\n\n" + LINE + ",9\n\n\n")
    with pytest.raises(StudyFileError) as info:
        read_scenario(path)
    assert [field for field, _, _ in info.value.problems] == ["line 2", "line 1 qx", "line 3"]


def test_an_empty_or_missing_scenario_file_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(StudyFileError, match="no landmark line"):
        read_scenario(tmp_path / "empty.txt")
    with pytest.raises(StudyFileError, match="not found"):
        read_scenario(tmp_path / "missing.txt")


def test_action_log_lines_are_local_times_and_scenario_numbers(tmp_path: Path) -> None:
    path = tmp_path / "actionLog.txt"
    path.write_text("Fri Feb 28 13:46:06 2014,1\nMon Mar 10 08:14:31 2014,15\n")
    first, second = read_action_log(path)
    assert first.local_time == dt.datetime(2014, 2, 28, 13, 46, 6) and first.scenario == 1
    assert first.line == 1 and second.line == 2
    # PST (UTC-8) before the 2014-03-09 switch, PDT (UTC-7) after it
    assert first.utc == dt.datetime(2014, 2, 28, 21, 46, 6, tzinfo=dt.UTC)
    assert second.utc == dt.datetime(2014, 3, 10, 15, 14, 31, tzinfo=dt.UTC)
    assert to_utc(dt.datetime(2014, 3, 9, 1, 0)).hour == 9


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("Fri Feb 28 13:46:06 2014,16", r"line 2 scenario='16': expected an integer in \[1, 15\]"),
        ("Sat Feb 28 13:46:06 2014,1", r"line 2 time=.*weekday 'Sat' does not match"),
        ("Fri Feb 30 13:46:06 2014,1", r"line 2 time=.*not a valid date"),
        ("Fri Feb 28 13:46 2014,1", r"line 2 time=.*expected a ctime stamp"),
        ("Fri Feb 28 13:46:06 2014", r"line 2=.*expected 'TIME,SCENARIO'"),
    ],
)
def test_a_malformed_action_log_line_is_named(tmp_path: Path, line: str, expected: str) -> None:
    path = tmp_path / "actionLog.txt"
    path.write_text("Fri Feb 28 13:46:05 2014,1\n" + line + "\n")
    with pytest.raises(StudyFileError, match=r"actionLog\.txt: " + expected):
        read_action_log(path)


def test_confidence_rows_are_checked(tmp_path: Path) -> None:
    good = "7\t" + "\t".join(["90"] * 15)
    path = tmp_path / "user_confidences.txt"
    path.write_text("\t".join(["0"] * 16) + "\n" + good + "\n")
    assert read_user_confidences(path)[7].confidences == (90,) * 15
    path.write_text(good + "\n" + good.replace("\t90", "\t101", 1) + "\n")
    with pytest.raises(StudyFileError) as info:
        read_user_confidences(path)
    assert [f for f, _, _ in info.value.problems] == ["line 2 confidence 1", "line 2 experiment"]
    path.write_text("0\t" + "\t".join(["5"] * 15))
    with pytest.raises(StudyFileError, match=r"experiment-0 .* must be all zero"):
        read_user_confidences(path)


def test_success_test_cells_and_block_layout_are_checked(tmp_path: Path) -> None:
    rows = [f"{t},1" for t in range(1, 11)] * 3
    path = tmp_path / "task2.txt"
    path.write_text("\n".join(rows))
    parsed = read_success_tests(path)
    assert [r.score for r in parsed[::10]] == ["s_o", "s_d", "s_c"]
    rows[12] = "3,x"
    rows[20] = "2,1"
    path.write_text("\n".join(rows))
    with pytest.raises(StudyFileError) as info:
        read_success_tests(path)
    assert [f for f, _, _ in info.value.problems] == ["line 13 rank 1", "line 21 test"]
    path.write_text("\n".join(rows[:29]))
    with pytest.raises(StudyFileError, match=r"rows=29: expected 30"):
        read_success_tests(path)


# --- the real files --------------------------------------------------------------------------


@pytest.mark.realdata
def test_every_scenario_file_of_the_study_parses(dataset_2014: Path) -> None:
    tests = sorted((dataset_2014 / "objects" / "test").glob("gentest_*/Action*.txt"))
    assert len(tests) == 100 * 15
    sizes = {read_scenario(p).poses.shape[0] for p in tests}
    assert sizes == {1, 3}  # seeds 1 and 2 use one landmark, seed 3 three
    queries = [read_scenario(dataset_2014 / f"experiment{n}" / "objects" / f"Action{k}.txt")
               for n in range(4, 35) for k in range(1, 16)]
    assert len(queries) == 465


@pytest.mark.realdata
def test_real_values_spot_checks(dataset_2014: Path) -> None:
    scenario = read_scenario(dataset_2014 / "experiment7" / "objects" / "Action11.txt")
    np.testing.assert_array_equal(
        scenario.poses[2], [0.413834724081, 0.33715206839, 0.615162938833, 0.0, 0.0,
                            0.905895446744, 0.423501404447])
    log = read_action_log(dataset_2014 / "experiment7" / "actionLog.txt")
    assert log[2].local_time == dt.datetime(2014, 2, 28, 14, 52, 47) and log[2].scenario == 2
    confidences = read_user_confidences(dataset_2014 / "user_confidences.txt")
    assert sorted(confidences) == list(range(4, 35))
    assert confidences[9].confidences[14] == 55
    assert confidences[34].confidences == (70, 90, 0, 50, 50, 90, 45, 90, 0, 90, 90, 80, 90, 0, 0)
    state = read_experiment_state(dataset_2014 / "experiment7" / "experimentState.yaml")
    assert state.n_actions == 15


@pytest.mark.realdata
def test_success_tests_have_30_rows_with_up_to_5_ranked_outcomes(dataset_2014: Path) -> None:
    graphing = dataset_2014 / "experimentTesting" / "graphing"
    task1, task2, task3 = (read_success_tests(graphing / f"task{t}.txt") for t in (1, 2, 3))
    assert [len(t) for t in (task1, task2, task3)] == [30, 30, 30]
    assert {len(r.outcomes) for r in task1} == {5} and {len(r.outcomes) for r in task2} == {1}
    assert task1[8].outcomes == (True, True, False, None, None)  # "9,1,1,0,,": not run
    top1 = {s: sum(bool(r.outcomes[0]) for r in task1 if r.score == s) for s in ("s_o", "s_d",
                                                                              "s_c")}
    assert top1 == {"s_o": 6, "s_d": 9, "s_c": 4}  # the paper: s_d best on Action 1
    for task in (task2, task3):
        assert sum(bool(r.outcomes[0]) for r in task if r.score == "s_o") == 7


@pytest.mark.realdata
def test_pacific_time_puts_every_fix_save_after_the_workers_log(dataset_2014: Path) -> None:
    """The time-zone assumption, checked against the bags' UTC stamps: each worker's fixes were
    saved within minutes after (never an hour before) the last line of their action log."""
    for n in range(4, 35):
        log = read_action_log(dataset_2014 / f"experiment{n}" / "actionLog.txt")
        saved = read_action_bag(dataset_2014 / f"experiment{n}" / "Action1.bag").saved_at_ns
        lag_s = saved / 1e9 - log[-1].utc.timestamp()
        assert -60 < lag_s < 3 * 3600, (n, lag_s)


@pytest.mark.realdata
def test_a_broken_line_in_a_copied_scenario_is_named(dataset_2014: Path, tmp_path: Path) -> None:
    src = dataset_2014 / "objects" / "test" / "gentest_12" / "Action13.txt"
    dst = tmp_path / "Action13.txt"
    shutil.copy(src, dst)
    lines = dst.read_text().splitlines()
    lines[1] = lines[1].replace(",", ";", 1)
    dst.write_text("\n".join(lines) + "\n")
    with pytest.raises(StudyFileError, match=r"Action13\.txt: line 2=.*got 9"):
        read_scenario(dst)
