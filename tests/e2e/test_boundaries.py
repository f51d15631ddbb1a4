"""No traceback at any boundary (issue 12): each failure the adversarial run found ends with one
line naming the problem and exit 2 (input) or 1 (environment), and the store unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pbd.cli import main
from pbd_model.events import example_study, record_of
from pbd_model.events.envelope import RecordedEvent
from pipelines.store import Store

pytestmark = pytest.mark.e2e


def good_record(i: int = 0) -> dict:
    env = example_study()[0]
    rec = RecordedEvent(1, f"ok-{i}", env.stream_id, 1, env.occurred_at, env.occurred_at,
                        env.actor_kind, env.actor_id, 1, env.event)
    d = record_of(rec)
    for k in ("seq", "stream_version", "recorded_at"):
        d.pop(k)
    d["study_id"] = f"study-ok-{i}"
    return d


def files_of(root: Path) -> dict[str, bytes]:
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "lock"}


def run(capsys, *argv) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


BAD_LINES = {
    "nested brackets": b"[" * 100_000,
    "nested objects": b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
    "400-digit integer": json.dumps({**good_record(), "value": 1}).encode()[:-1]
    + b', "x": ' + b"9" * 400 + b"}",
    "400-digit expected_version": json.dumps(good_record()).encode().replace(
        b'"study_id": "study-ok-0"', b'"study_id": "study-ok-0", "expected_version": ' + b"9" * 400),
    "raw 0xff byte": b'{"event_type": "StudyDefined", "event_id": "a\xff"}',
    "lone surrogate in event_id": json.dumps({**good_record(), "event_id": "x\ud800y"}).encode(),
    "lone surrogate in a payload string": json.dumps({**good_record(), "name": "\udfff"}).encode(),
    "event_type list": json.dumps({**good_record(), "event_type": []}).encode(),
    "event_type object": json.dumps({**good_record(), "event_type": {}}).encode(),
    "event_type number": json.dumps({**good_record(), "event_type": 7}).encode(),
    "not an object": b"[1, 2]",
    "NaN literal": json.dumps({**good_record(), "name": "n"}).encode().replace(b'"n"', b"NaN"),
    "huge float": json.dumps(good_record()).encode().replace(b'"simulated": true',
                                                             b'"simulated": 1e999'),
    "seq given": json.dumps({**good_record(), "seq": 5, "stream_version": 9}).encode(),
}


@pytest.mark.parametrize("name", list(BAD_LINES))
def test_events_append_refuses_bad_lines_with_exit_2_and_writes_nothing(tmp_path, capsys, name):
    data = tmp_path / "data"
    with Store(data) as s:
        s.append(example_study()[:1])
    before = files_of(data)
    src = tmp_path / "in.jsonl"
    src.write_bytes(json.dumps(good_record(1)).encode() + b"\n" + BAD_LINES[name] + b"\n")
    code, err = run(capsys, "events", "append", "--data", str(data), str(src))
    if name == "seq given":  # documented: seq and stream_version are output-only, ignored
        assert code == 0, err
        with Store(data) as s:
            assert [(r.seq, r.stream_version) for r in s.read()][-1] == (3, 3)  # not 5, 9
        return
    assert code == 2, err
    assert err.startswith("pbd events: error:") and "line 2" in err
    assert len(err) < 4000
    assert files_of(data) == before


def test_events_append_from_a_directory_or_missing_file_is_exit_2(tmp_path, capsys):
    code, err = run(capsys, "events", "append", "--data", str(tmp_path / "d"), str(tmp_path))
    assert code == 2 and str(tmp_path) in err
    code, err = run(capsys, "events", "append", "--data", str(tmp_path / "d"),
                    str(tmp_path / "nope.jsonl"))
    assert code == 2 and "nope.jsonl" in err


def test_a_data_directory_that_is_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "data"
    f.write_text("x")
    src = tmp_path / "in.jsonl"
    src.write_text(json.dumps(good_record()) + "\n")
    code, err = run(capsys, "events", "append", "--data", str(f), str(src))
    assert code == 1 and len(err.strip().splitlines()) == 1
    code, err = run(capsys, "sql", "--data", str(f), "SELECT 1")
    assert code == 2 and len(err.strip().splitlines()) == 1


def _poses_csv(path: Path, header: bytes) -> Path:
    values = [b"0.5", b"0.0", b"0.8", b"0", b"0", b"0", b"1"]
    n = header.count(b",") + 1
    path.write_bytes(header + b"\n" + b",".join((values + [b"7"] * n)[:n]) + b"\n")
    return path


@pytest.mark.parametrize("header, needle", [
    (b"x,y,z,qx,qy,qz,qw,x", "x"),
    (b"x,y,z,qx,qy,qz,qw,\xff", "header"),
    (b"x,y,z,qx,qy,qz", "qw"),
    (b"\xff\xfe", "header"),
])
def test_reach_refuses_a_bad_header_with_exit_2(tmp_path, capsys, header, needle):
    src = _poses_csv(tmp_path / "in.csv", header)
    code, err = run(capsys, "reach", "--robot", "pr2", "--in", str(src), "--out",
                    str(tmp_path / "out.csv"))
    assert code == 2, err
    assert needle in err and str(src) in err
    assert not (tmp_path / "out.csv").exists()


def test_reach_out_naming_a_directory_is_exit_2_and_leaves_no_temporary(tmp_path, capsys):
    src = _poses_csv(tmp_path / "in.csv", b"x,y,z,qx,qy,qz,qw")
    out = tmp_path / "result.csv"
    out.mkdir()
    code, err = run(capsys, "reach", "--robot", "pr2", "--in", str(src), "--out", str(out))
    assert code == 2 and "directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "result.csv"]


def test_reach_output_gets_the_umask_mode_and_no_hidden_file_is_left(tmp_path, capsys):
    import os
    import stat

    src = _poses_csv(tmp_path / "in.csv", b"x,y,z,qx,qy,qz,qw")
    old = os.umask(0o022)
    try:
        code, err = run(capsys, "reach", "--robot", "pr2", "--in", str(src), "--out",
                        str(tmp_path / "out.parquet"))
    finally:
        os.umask(old)
    assert code == 0, err
    assert stat.S_IMODE((tmp_path / "out.parquet").stat().st_mode) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "out.parquet"]


def test_reach_removes_the_temporary_a_killed_earlier_run_left(tmp_path, capsys):
    src = _poses_csv(tmp_path / "in.csv", b"x,y,z,qx,qy,qz,qw")
    stale = tmp_path / ".out.csv.999999999.0badc0de.tmp"  # no such pid: a kill -9 left it
    stale.write_bytes(b"x" * 1000)
    code, err = run(capsys, "reach", "--robot", "pr2", "--in", str(src), "--out",
                    str(tmp_path / "out.csv"))
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "out.csv"]
