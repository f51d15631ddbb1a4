"""`pbd events append|log` and `pbd sql` driven through the command's entry point."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys

import pytest

from pbd.cli import main
from pbd_model.events import example_study, record_of
from pbd_model.events.envelope import RecordedEvent

pytestmark = pytest.mark.e2e


def study_lines() -> list[str]:
    out = []
    for i, env in enumerate(example_study(), start=1):
        rec = RecordedEvent(i, env.event_id, env.stream_id, 1, env.occurred_at, env.occurred_at,
                            env.actor_kind, env.actor_id, 1, env.event)
        d = record_of(rec)
        for k in ("seq", "stream_version", "recorded_at", "schema_version"):
            d.pop(k)
        out.append(json.dumps(d))
    return out


def test_append_prints_each_commit_and_log_reproduces_the_events(tmp_path, capsys):
    src = tmp_path / "study.jsonl"
    lines = study_lines()
    n = len(lines)
    src.write_text("\n".join(lines) + "\n")
    assert main(["events", "append", "--data", str(tmp_path / "a"), "--batch", "10", str(src)]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"committed {a} {min(a + 9, n)}" for a in range(1, n + 1, 10)
    ]
    assert main(["events", "log", "--data", str(tmp_path / "a")]) == 0
    exported = capsys.readouterr().out
    (tmp_path / "export.jsonl").write_text(exported)
    assert main(["events", "append", "--data", str(tmp_path / "b"), str(tmp_path / "export.jsonl")]) == 0
    assert capsys.readouterr().out == f"committed 1 {n}\n"
    assert main(["events", "log", "--data", str(tmp_path / "b")]) == 0
    again = capsys.readouterr().out

    def strip(text):
        rows = [json.loads(line) for line in text.splitlines()]
        for r in rows:
            r.pop("recorded_at")
        return rows

    assert strip(again) == strip(exported)
    # re-appending is a no-op
    assert main(["events", "append", "--data", str(tmp_path / "b"), str(tmp_path / "export.jsonl")]) == 0
    assert capsys.readouterr().out == f"skipped {n} duplicate events (already committed)\n"


def test_log_filters_by_type_stream_and_seq(tmp_path, capsys):
    src = tmp_path / "study.jsonl"
    lines = study_lines()
    src.write_text("\n".join(lines))
    main(["events", "append", "--data", str(tmp_path), str(src)])
    capsys.readouterr()
    # seqs follow the file's order: the seed's first two recorded steps and the seq of the first
    steps = [(i + 1, e["step_id"]) for i, e in enumerate(map(json.loads, lines))
             if e["event_type"] == "StepRecorded" and e.get("demo_id") == "demo-seed"]
    assert len(steps) >= 2
    first_seq = steps[0][0]
    main(["events", "log", "--data", str(tmp_path), "--type", "step_recorded", "--stream", "demo-seed",
          "--as-of", str(first_seq)])
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [(r["seq"], r["step_id"]) for r in rows] == [steps[0]]
    main(["events", "log", "--data", str(tmp_path), "--type", "step_recorded", "--stream", "demo-seed",
          "--as-of", str(steps[1][0])])
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [(r["seq"], r["step_id"]) for r in rows] == steps[:2]


def test_bad_line_exits_2_naming_line_field_and_value_and_writes_nothing(tmp_path, capsys):
    lines = study_lines()
    bad = json.loads(lines[4])
    bad["qw"] = 0.2
    lines[4] = json.dumps(bad)
    lines[6] = "{not json"
    src = tmp_path / "bad.jsonl"
    src.write_text("\n".join(lines))
    assert main(["events", "append", "--data", str(tmp_path / "d"), str(src)]) == 2
    err = capsys.readouterr().err
    assert "line 5" in err and "qx,qy,qz,qw" in err and "0.2" in err and "line 7: not JSON" in err
    assert not list((tmp_path / "d").rglob("*.parquet"))
    # with --batch, the batches before the bad one are committed, the bad one is not
    assert main(["events", "append", "--data", str(tmp_path / "e"), "--batch", "4", str(src)]) == 2
    out = capsys.readouterr()
    assert out.out.splitlines() == ["committed 1 4"]
    assert "line 5" in out.err


def test_reference_and_version_errors_name_the_line(tmp_path, capsys):
    line = {"event_type": "FixSubmitted", "event_id": "f1", "occurred_at": "2014-02-28T13:46:06Z",
            "actor_kind": "crowd_worker", "actor_id": "w", "task_id": "t-404", "demo_id": "d-1",
            "confidence": 50, "confidence_scale": "percent"}
    src = tmp_path / "x.jsonl"
    src.write_text(json.dumps(line) + "\n")
    assert main(["events", "append", "--data", str(tmp_path), str(src)]) == 2
    err = capsys.readouterr().err
    assert "line 1" in err and "task_id='t-404'" in err and "no task" in err
    q = {"event_type": "QuestionnaireAnswered", "event_id": "q1", "occurred_at": "2014-02-28T13:46:06Z",
         "actor_kind": "crowd_worker", "actor_id": "w", "worker_id": "w", "instrument": "likert",
         "item": "ease", "value": 3, "scale_min": 1, "scale_max": 7, "expected_version": 4}
    src.write_text(json.dumps(q) + "\n")
    assert main(["events", "append", "--data", str(tmp_path), str(src)]) == 2
    assert "expected version 4, current version 0" in capsys.readouterr().err


def test_sql_formats_and_parameters(tmp_path, capsys):
    src = tmp_path / "study.jsonl"
    src.write_text("\n".join(study_lines()))
    main(["events", "append", "--data", str(tmp_path), str(src)])
    capsys.readouterr()
    q = "SELECT step_id, x FROM step_recorded WHERE demo_id = ? ORDER BY seq"
    assert main(["sql", "--data", str(tmp_path), "--format", "csv", q, "--param", "demo-seed"]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["step_id", "x"] and [r[0] for r in rows[1:]] == ["s1", "s2", "l1", "l2"]
    assert main(["sql", "--data", str(tmp_path), "--format", "json",
                 "SELECT event_type, count(*) AS n FROM events GROUP BY 1 ORDER BY 1"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert {"event_type": "StepRecorded", "n": 4} in got
    assert main(["sql", "--data", str(tmp_path), "SELECT count(*) AS n FROM fix_submitted"]) == 0
    assert "(1 row)" in capsys.readouterr().out


def test_a_missing_data_directory_is_an_error_not_an_empty_result(tmp_path, capsys):
    assert main(["sql", "--data", str(tmp_path / "typo"), "SELECT 1"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["events", "log", "--data", str(tmp_path / "typo")]) == 2


def test_sql_refuses_writes_and_reports_duckdb_errors(tmp_path, capsys):
    assert main(["sql", "--data", str(tmp_path), "CREATE TABLE t (a INT)"]) == 2
    assert "read-only" in capsys.readouterr().err
    assert main(["sql", "--data", str(tmp_path), "SELECT nope FROM events"]) == 2
    assert "nope" in capsys.readouterr().err


def test_pbd_data_environment_variable_is_the_default(tmp_path):
    env = {"PBD_DATA": str(tmp_path), "PATH": "/usr/bin:/bin"}
    src = tmp_path / "study.jsonl"
    src.write_text("\n".join(study_lines()[:1]))
    run = subprocess.run([sys.executable, "-m", "pbd.cli", "events", "append", str(src)],
                         env=env, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout == "committed 1 1\n"
    assert (tmp_path / "events" / "event_type=StudyDefined").is_dir()
