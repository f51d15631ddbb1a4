"""`pbd sql`: read-only DuckDB SQL over the event log and the derived tables."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from datetime import date, datetime
from typing import Any

import duckdb

from pbd_model.errors import PbdError
from pipelines.paths import resolve_data_dir
from pipelines.store import connect

__all__ = ["register", "run_query"]

_READ_ONLY = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}


class SqlError(PbdError):
    """A query was refused or failed."""


def run_query(data_dir, query: str, params: list[Any] | None = None) -> tuple[list[str], list[tuple]]:
    """Run one read-only query over the data directory's views; return (columns, rows).

    Raises:
        SqlError: a statement that is not a SELECT / EXPLAIN, or DuckDB's error message.
    """
    con = connect(data_dir)
    try:
        try:
            statements = con.extract_statements(query)
        except duckdb.Error as err:
            raise SqlError(str(err)) from None
        bad = [s.type.name for s in statements if s.type not in _READ_ONLY]
        if bad or len(statements) != 1:
            raise SqlError(
                f"pbd sql runs exactly one read-only statement (SELECT, WITH ... SELECT, DESCRIBE, "
                f"SHOW, SUMMARIZE, EXPLAIN); got {bad or [s.type.name for s in statements]}: the files "
                "are the truth and are never changed through SQL"
            )
        try:
            rel = con.execute(query, params or [])
            cols = [d[0] for d in rel.description]
            return cols, rel.fetchall()
        except duckdb.Error as err:
            raise SqlError(str(err)) from None
    finally:
        con.close()


def _text(v: Any) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, datetime | date):
        return v.isoformat()
    return str(v)


def _jsonable(v: Any) -> Any:
    if isinstance(v, datetime | date):
        return v.isoformat()
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    return v


def _print(cols: list[str], rows: list[tuple], fmt: str, out=None) -> None:
    out = out or sys.stdout
    if fmt == "csv":
        w = csv.writer(out, lineterminator="\n")
        w.writerow(cols)
        w.writerows([["" if v is None else _text(v) for v in r] for r in rows])
    elif fmt == "json":
        json.dump([{c: _jsonable(v) for c, v in zip(cols, r, strict=True)} for r in rows], out)
        out.write("\n")
    else:
        cells = [[_text(v) for v in r] for r in rows]
        widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(cols)]
        out.write(" | ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)).rstrip() + "\n")
        out.write("-+-".join("-" * w for w in widths) + "\n")
        for r in cells:
            out.write(" | ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() + "\n")
        out.write(f"({len(rows)} row{'s' if len(rows) != 1 else ''})\n")


def _run(args: argparse.Namespace) -> int:
    root = resolve_data_dir(args.data)
    if not root.is_dir():
        raise SqlError(f"data directory {root} does not exist (--data, else $PBD_DATA, else ./data)")
    cols, rows = run_query(root, args.query, args.param)
    _print(cols, rows, args.format)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sql",
        help="read-only DuckDB SQL over the events (views: events, step_recorded, ...) and derived tables",
        description=(
            "Example: pbd sql --data data --format csv "
            "\"SELECT event_type, count(*) AS n FROM events GROUP BY 1 ORDER BY n DESC\"\n"
            "Views: events (envelope of every event), one per event type in snake_case "
            "(step_recorded, fix_submitted, ...; columns in docs/events.md) and one per Parquet "
            "file under DATA/derived/. Values go in as parameters: "
            "pbd sql \"SELECT * FROM step_recorded WHERE demo_id = ?\" --param d-1"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("query", help="one SELECT (or WITH/DESCRIBE/SHOW/SUMMARIZE/EXPLAIN) statement")
    p.add_argument("--data", help="data directory (default $PBD_DATA, else ./data)")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table")
    p.add_argument("--param", action="append", default=[], metavar="VALUE",
                   help="a value for the next ? placeholder (repeatable; passed as text)")
    p.set_defaults(func=_run)
