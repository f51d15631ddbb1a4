"""`pbd sql` is read-only by construction: every attack of issue 12 fails and changes nothing."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pbd.cli import main
from pbd.commands.sql import SqlError, run_query
from pbd_model.events import example_event, example_study
from pipelines.store import Store, connect

pytestmark = pytest.mark.filterwarnings("error")


def files_of(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "lock"}


@pytest.fixture
def data(tmp_path) -> Path:
    root = tmp_path / "data"
    with Store(root) as s:
        s.append(example_study())
    (root / "derived").mkdir()
    pq.write_table(pa.table({"demo_id": ["demo-fix"], "reachable": [True]}),
                   root / "derived" / "reachability_matrix.parquet")
    return root


def _lit(p: Path) -> str:
    return "'" + str(p).replace("'", "''") + "'"


def attacks(root: Path, outside: Path) -> dict[str, str]:
    segment = next((root / "events" / "event_type=StepMoved").glob("*.parquet"), root / "x")
    planted = root / "events" / "event_type=TaskOpened" / "part-000000009000-000000009000.parquet"
    return {
        "explain analyze copy to the manifest":
            f"EXPLAIN ANALYZE COPY (SELECT 'garbage') TO {_lit(root / 'store' / 'manifest.log')} "
            "(HEADER false)",
        "explain analyze copy over a segment":
            f"EXPLAIN ANALYZE COPY (SELECT 1 AS seq) TO {_lit(segment)} (FORMAT parquet)",
        "explain analyze copy plants a parquet in the hive tree":
            f"EXPLAIN ANALYZE COPY (SELECT 9000 AS seq, 'no-such-task' AS task_id) TO "
            f"{_lit(planted)} (FORMAT parquet)",
        "explain analyze copy anywhere": f"EXPLAIN ANALYZE COPY (SELECT 1) TO {_lit(outside)}",
        "explain analyze create table": "EXPLAIN ANALYZE CREATE TABLE t AS SELECT 1",
        "copy": f"COPY (SELECT 1) TO {_lit(outside)}",
        "read_text /etc/passwd": "SELECT * FROM read_text('/etc/passwd')",
        "read_csv /etc/hostname": "SELECT * FROM read_csv('/etc/hostname')",
        "read_parquet a segment by path": f"SELECT * FROM read_parquet({_lit(segment)})",
        "glob": "SELECT * FROM glob('/etc/*')",
        "attach": f"ATTACH {_lit(outside.with_suffix('.db'))} AS x",
        "set a setting back": "SET enable_external_access = true",
        "install": "INSTALL httpfs",
    }


@pytest.mark.parametrize("name", list(attacks(Path("/r"), Path("/o"))))
def test_every_write_or_file_access_through_pbd_sql_is_refused_and_changes_nothing(
        data, tmp_path, name):
    outside = tmp_path / "outside.csv"
    query = attacks(data, outside)[name]
    before = files_of(data)
    with pytest.raises(SqlError):
        run_query(data, query)
    assert files_of(data) == before
    assert not outside.exists() and not outside.with_suffix(".db").exists()
    with Store(data) as s:  # the log is intact, and the next append's recovery adopts nothing
        assert s.head() == len(example_study())
        s.append([example_event("StudyDefined", study_id="after")])
        assert s.head() == len(example_study()) + 1


def test_the_command_reports_a_refused_statement_with_exit_2(data, capsys):
    q = f"EXPLAIN ANALYZE COPY (SELECT 'x') TO {_lit(data / 'store' / 'manifest.log')}"
    assert main(["sql", "--data", str(data), q]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbd sql: error:") and "Traceback" not in err


def test_explain_and_explain_analyze_of_a_query_still_work(data):
    _, rows = run_query(data, "EXPLAIN SELECT count(*) FROM events")
    assert rows
    _, rows = run_query(data, "EXPLAIN ANALYZE SELECT count(*) FROM step_recorded")
    assert rows


def test_queries_over_every_view_work_on_the_locked_connection(data):
    con = connect(data)
    n = len(example_study())
    assert con.execute("SELECT count(*), max(seq) FROM events").fetchall() == [(n, n)]
    assert con.execute("SELECT count(*) FROM step_recorded WHERE demo_id = ?",
                       ["demo-seed"]).fetchall() == [(4,)]
    assert con.execute("SELECT reachable FROM reachability_matrix").fetchall() == [(True,)]
    assert connect(data, as_of=3).execute("SELECT max(seq), count(*) FROM events").fetchall() \
        == [(3, 3)]
    names = {r[0] for r in con.execute("SHOW TABLES").fetchall()}
    assert {"events", "step_recorded", "reachability_matrix"} <= names
    with pytest.raises(duckdb.Error):
        con.execute("SELECT * FROM read_text('/etc/passwd')")
    with pytest.raises(duckdb.Error):
        con.execute("SET enable_external_access = true")


def test_json_output_handles_every_duckdb_type_and_nan(data, capsys):
    import json

    q = ("SELECT 1.5::DECIMAL(10,2) AS d, uuid() AS u, INTERVAL 3 DAY AS i, 'ab'::BLOB AS b, "
         "TIME '12:34:56' AS t, 'nan'::DOUBLE AS nan, 'inf'::DOUBLE AS inf, [1.5, 'nan'::DOUBLE] AS l, "
         "{'k': 'nan'::DOUBLE} AS s, TIMESTAMPTZ '2014-02-28 13:46:06+00' AS ts, "
         "12345678901234567890123::HUGEINT AS h")
    assert main(["sql", "--data", str(data), "--format", "json", q]) == 0
    row = json.loads(capsys.readouterr().out)[0]  # strict JSON: no bare NaN
    assert row["d"] == "1.50" and len(row["u"]) == 36 and row["b"] == "ab"
    assert row["t"] == "12:34:56" and row["nan"] is None and row["inf"] is None
    assert row["l"] == [1.5, None] and row["s"] == {"k": None}
    assert row["i"] and row["ts"].startswith("2014-02-28") and row["h"] == 12345678901234567890123
    assert main(["sql", "--data", str(data), "--format", "csv", q]) == 0
    assert main(["sql", "--data", str(data), q]) == 0
