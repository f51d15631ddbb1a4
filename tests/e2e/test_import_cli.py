"""`pbd import crowd-pbd-2014`: the report, idempotency, and all-or-nothing on bad files."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pbd.cli import main
from pipelines.store import Store, connect

pytestmark = [pytest.mark.e2e, pytest.mark.realdata, pytest.mark.slow]


def _mirror(src: Path, dst: Path) -> Path:
    """A copy of the study as symlinks (fast); replace one link to break that file."""
    for dirpath, _, filenames in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        if "figures" in rel.parts or "snapshots" in rel.parts:
            continue
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for name in filenames:
            (dst / rel / name).symlink_to(Path(dirpath) / name)
    return dst


def _count(data: Path, sql: str) -> int:
    return connect(data).sql(sql).fetchall()[0][0]


def test_import_reports_and_a_second_import_adds_nothing(dataset_2014: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(dataset_2014)]) == 0
    out, err = capsys.readouterr()
    assert "Traceback" not in err  # progress is a bar on a terminal only (quiet under capture)
    assert re.search(r"seeds: 3 +workers: 31 +fixes: 465", out)
    assert "scenarios: 465 query, 1500 test" in out
    assert re.search(r"derived edits: 1350 steps moved \(median 0\.1\d\d m", out)
    assert "3 frame changes" in out
    assert re.search(r"StepRecorded +66", out) and re.search(r"FixSubmitted +465", out)
    assert "experiment1: earlier run" in out and "experiment35: query scenarios only" in out
    assert "skipped: 0 (none)" in out
    total = int(re.search(r"(\d+) new events", out)[1])
    assert _count(data, "SELECT count(*) FROM events") == total
    assert _count(data, "SELECT count(*) FROM fix_submitted") == 465
    assert _count(data, "SELECT count(DISTINCT worker_id) FROM task_assigned") == 31
    assert _count(data, "SELECT count(*) FROM scenario_sampled WHERE purpose = 'test'") == 1500
    assert _count(data, "SELECT count(*) FROM study_defined WHERE NOT simulated") == 1

    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(dataset_2014)]) == 0
    out, _ = capsys.readouterr()
    assert f"0 new events, {total} already present" in out
    assert _count(data, "SELECT count(*) FROM events") == total


def test_a_truncated_bag_writes_nothing_and_skip_bad_imports_the_rest(
    dataset_2014: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    copy = _mirror(dataset_2014, tmp_path / "study")
    bag = copy / "experiment12" / "Action7.bag"
    bag.unlink()
    bag.write_bytes((dataset_2014 / "experiment12" / "Action7.bag").read_bytes()[:-200])
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(copy)]) == 2
    _, err = capsys.readouterr()
    assert "nothing was written" in err
    assert "experiment12/Action7.bag: " in err and "truncated or corrupt" in err
    assert Store(data).head() == 0

    assert main(["import", "crowd-pbd-2014", "--skip-bad", "--data", str(data), str(copy)]) == 0
    out, _ = capsys.readouterr()
    assert "skipped: 1" in out and "  experiment12/Action7.bag: " in out
    assert "fixes: 464" in out
    assert _count(data, "SELECT count(*) FROM fix_submitted") == 464


def test_a_malformed_line_is_named_with_file_line_and_field(
    dataset_2014: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    copy = _mirror(dataset_2014, tmp_path / "study")
    log = copy / "experiment20" / "actionLog.txt"
    lines = (dataset_2014 / "experiment20" / "actionLog.txt").read_text().splitlines()
    lines[4] = lines[4].split(",")[0] + ",sixteen"
    log.unlink()
    log.write_text("\n".join(lines) + "\n")
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(copy)]) == 2
    _, err = capsys.readouterr()
    assert "experiment20/actionLog.txt: " in err
    assert "line 5 scenario='sixteen': expected an integer in [1, 15]" in err
    assert not (data / "events").exists() or Store(data).head() == 0


def test_the_installed_command_runs_and_bad_arguments_exit_2(dataset_2014: Path,
                                                             tmp_path: Path) -> None:
    pbd = Path(sys.executable).with_name("pbd")
    done = subprocess.run([str(pbd), "import", "crowd-pbd-2014", "--data", str(tmp_path / "d"),
                           str(tmp_path / "nowhere")], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 2
    assert "nowhere" in done.stderr and "not a folder" in done.stderr
    done = subprocess.run([str(pbd), "import"], capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.returncode == 2 and "crowd-pbd-2014" in done.stdout


def test_a_silently_changed_bag_is_reported_by_its_checksum_and_refused_on_request(
    dataset_2014: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """Issue 12: 4 bytes at offset 9353 of experiment14/Action1.bag decode into an extra
    StepMoved; the dataset's sha256 manifest names the file."""
    copy = _mirror(dataset_2014, tmp_path / "study")
    bag = copy / "experiment14" / "Action1.bag"
    data_bytes = bytearray((dataset_2014 / "experiment14" / "Action1.bag").read_bytes())
    data_bytes[9353:9357] = b"\x12\x34\x56\x78"
    bag.unlink()
    bag.write_bytes(bytes(data_bytes))
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--require-checksums", "--data", str(data),
                 str(copy)]) == 2
    _, err = capsys.readouterr()
    assert "experiment14/Action1.bag: differs" in err and "nothing was written" in err
    assert not (data / "events").exists() or Store(data).head() == 0
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(copy)]) == 0
    out, err = capsys.readouterr()
    assert "experiment14/Action1.bag: differs" in out and "warning" in err
    assert re.search(r"checksums: 1 file\(s\) differ from the published dataset", out)


def test_the_published_dataset_passes_its_checksums(dataset_2014: Path) -> None:
    from pipelines.importers.crowd2014.checksums import verify_checksums

    report = verify_checksums(dataset_2014)
    assert report.ok, report.lines()
    assert report.checked == 3368


def _study_like(root: Path) -> Path:
    """A folder shaped like the study's (its content does not matter for the folder check)."""
    (root / "seed" / "1").mkdir(parents=True)
    (root / "seed" / "1" / "Action1.bag").write_bytes(b"")
    (root / "experiment7" / "objects").mkdir(parents=True)
    (root / "experiment7" / "Action1.bag").write_bytes(b"")
    return root


@pytest.mark.parametrize(("pointed", "hint"), [
    ("parent", "did you mean {study}?"),          # the dataset's parent folder
    ("experiment7", "did you mean {study}?"),     # one worker's folder
    ("seed/1", "did you mean {study}?"),          # the seeds' folder
    ("elsewhere", None),                          # a folder of something else
])
def test_the_wrong_folder_says_what_it_expected_and_found_and_writes_nothing(
        tmp_path: Path, capsys, pointed: str, hint: str | None) -> None:
    study = _study_like(tmp_path / "parent" / "crowd-pbd-2014")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "notes.txt").write_text("not a study")
    folder = study / pointed if pointed in ("experiment7", "seed/1") else tmp_path / pointed
    data = tmp_path / "data"
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{folder} is not the 2014 study's data folder" in err
    assert "expected seed/1/Action1..3.bag" in err and "found " in err
    assert "notes.txt" in err if pointed == "elsewhere" else True
    if hint:
        assert hint.format(study=study) in err
    else:
        assert "did you mean" not in err
    assert "bad file" not in err and "Traceback" not in err  # not one line per file of the folder
    assert "nothing was written" in err and not data.exists()


def test_the_folder_comes_from_path_or_dataset_2014_or_the_environment(
        tmp_path: Path, capsys, monkeypatch) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    data = tmp_path / "data"
    monkeypatch.setenv("CROWD_PBD_2014", str(elsewhere))
    assert main(["import", "crowd-pbd-2014", "--data", str(data)]) == 2  # $CROWD_PBD_2014
    assert f"{elsewhere} is not the 2014 study's data folder" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    assert main(["import", "crowd-pbd-2014", "--data", str(data), "--dataset-2014", str(other)]) == 2
    assert f"{other} is not the 2014 study's data folder" in capsys.readouterr().err
    assert main(["import", "crowd-pbd-2014", "--data", str(data), "--dataset-2014", str(other),
                 str(elsewhere)]) == 2
    assert "name two folders" in capsys.readouterr().err
    assert not data.exists()
