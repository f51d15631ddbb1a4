"""`pbd sql --as-of SEQ` (time travel, as `pbd events log --as-of`) and `--out FILE` in every
format, Parquet with the query's column types (issue 16, item 5)."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pbd.cli import main
from pbd_model.events import example_study
from pipelines.store import Store

pytestmark = pytest.mark.e2e


@pytest.fixture
def data(tmp_path) -> Path:
    root = tmp_path / "data"
    with Store(root) as s:
        s.append(example_study())
    (root / "derived").mkdir()
    pq.write_table(pa.table({"demo_id": ["d-1"], "reachable": [True]}),
                   root / "derived" / "reachability_matrix.parquet")
    return root


def _json(capsys, *args: str) -> list[dict]:
    assert main(["sql", *args, "--format", "json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_as_of_sees_the_events_of_that_seq_only(data, capsys) -> None:
    now = _json(capsys, "--data", str(data), "SELECT max(seq) AS head, count(*) AS n FROM events")
    head, n = now[0]["head"], now[0]["n"]
    assert n >= 10
    cut = head // 2
    past = _json(capsys, "--data", str(data), "--as-of", str(cut),
                 "SELECT max(seq) AS head, count(*) AS n FROM events")
    assert past == [{"head": cut, "n": cut}]  # seqs are dense from 1
    # the same cut as `pbd events log --as-of` prints
    assert main(["events", "log", "--data", str(data), "--as-of", str(cut)]) == 0
    logged = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    by_type: dict[str, int] = {}
    for e in logged:
        by_type[e["event_type"]] = by_type.get(e["event_type"], 0) + 1
    rows = _json(capsys, "--data", str(data), "--as-of", str(cut),
                 "SELECT event_type, count(*) AS n FROM events GROUP BY 1")
    assert {r["event_type"]: r["n"] for r in rows} == by_type
    # a per-type view is cut too
    steps = _json(capsys, "--data", str(data), "--as-of", str(cut),
                  "SELECT count(*) AS n FROM step_recorded")
    assert steps[0]["n"] == by_type.get("StepRecorded", 0)


def test_as_of_leaves_the_derived_tables_out_and_says_why(data, capsys) -> None:
    assert _json(capsys, "--data", str(data), "SELECT count(*) AS n FROM reachability_matrix") \
        == [{"n": 1}]
    assert main(["sql", "--data", str(data), "--as-of", "3", "SELECT * FROM reachability_matrix"]) == 2
    err = capsys.readouterr().err
    assert "reachability_matrix" in err and "--as-of 3" in err and "derived" in err


def test_as_of_refuses_a_negative_seq(data, capsys) -> None:
    assert main(["sql", "--data", str(data), "--as-of", "-1", "SELECT 1"]) == 2
    assert "--as-of -1" in capsys.readouterr().err


def test_parquet_out_keeps_the_column_types(data, capsys) -> None:
    out = data.parent / "steps.parquet"
    q = "SELECT seq, event_type, occurred_at, seq * 0.5 AS half FROM events ORDER BY seq"
    assert main(["sql", "--data", str(data), "--format", "parquet", "--out", str(out), q]) == 0
    said = capsys.readouterr()
    assert said.out == "" and str(out) in said.err
    table = pq.read_table(out)
    assert table.column_names == ["seq", "event_type", "occurred_at", "half"]
    assert pa.types.is_integer(table.schema.field("seq").type)
    assert pa.types.is_timestamp(table.schema.field("occurred_at").type)
    assert table.column("seq").to_pylist() == list(range(1, table.num_rows + 1))
    assert sorted(p.name for p in data.parent.iterdir()) == ["data", "steps.parquet"]  # no temporary


@pytest.mark.parametrize("fmt", ["csv", "json", "table"])
def test_text_formats_go_to_out_as_they_print(data, capsys, fmt) -> None:
    q = "SELECT event_type, count(*) AS n FROM events GROUP BY 1 ORDER BY 1"
    assert main(["sql", "--data", str(data), "--format", fmt, q]) == 0
    printed = capsys.readouterr().out
    out = data.parent / f"r.{fmt}"
    assert main(["sql", "--data", str(data), "--format", fmt, "--out", str(out), q]) == 0
    assert out.read_text() == printed


@pytest.mark.parametrize(("args", "needle"), [
    (["--format", "parquet"], "needs --out"),
    (["--format", "parquet", "--out", "{dir}"], "is a directory"),
    (["--format", "csv", "--out", "{dir}/no/such/r.csv"], "does not exist"),
])
def test_bad_out_is_refused_before_the_query(data, capsys, args, needle) -> None:
    args = [a.replace("{dir}", str(data.parent)) for a in args]
    before = sorted(p.name for p in data.parent.iterdir())
    assert main(["sql", "--data", str(data), *args, "SELECT 1"]) == 2
    assert needle in capsys.readouterr().err
    assert sorted(p.name for p in data.parent.iterdir()) == before
