"""`pbd sql`: read-only DuckDB SQL over the event log and the derived tables."""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from datetime import date, datetime, time, timedelta
from typing import Any

import duckdb

from pbd_model.errors import PbdError
from pipelines.paths import resolve_data_dir
from pipelines.store import connect

__all__ = ["SqlError", "check_read_only", "register", "run_query"]

_READ_ONLY = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}
# leading blanks and comments, then EXPLAIN [(options)] [ANALYZE]: what wraps the statement
_EXPLAIN = re.compile(r"(?:\s+|--[^\n]*(?:\n|$)|/\*.*?\*/)*EXPLAIN\b\s*(?:\([^)]*\)\s*)?(?:ANALY[SZ]E\b)?",
                      re.IGNORECASE | re.DOTALL)
_REFUSED = ("pbd sql runs exactly one read-only statement (SELECT, WITH ... SELECT, DESCRIBE, SHOW, "
            "SUMMARIZE, EXPLAIN [ANALYZE] of a query)")


class SqlError(PbdError):
    """A query was refused or failed."""


def check_read_only(con: duckdb.DuckDBPyConnection, query: str) -> None:
    """Refuse anything but one query, also inside EXPLAIN (EXPLAIN ANALYZE executes what it
    wraps). The connection itself cannot touch a file (`pipelines.store.catalog`); this check
    gives the clear message.

    Raises:
        SqlError: several statements, or one that is not a query.
    """
    try:
        statements = con.extract_statements(query)
    except duckdb.Error as err:
        raise SqlError(str(err)) from None
    if len(statements) != 1:
        raise SqlError(f"{_REFUSED}; got {len(statements)} statements "
                       f"{[s.type.name for s in statements]}")
    kind = statements[0].type
    if kind not in _READ_ONLY:
        raise SqlError(f"{_REFUSED}; got {kind.name}: the files are the truth and are never "
                       "changed through SQL")
    if kind == duckdb.StatementType.EXPLAIN:
        m = _EXPLAIN.match(query)
        inner = None
        if m:
            try:
                inner = con.extract_statements(query[m.end():])
            except duckdb.Error:
                inner = None
        if not inner or len(inner) != 1 or inner[0].type != duckdb.StatementType.SELECT:
            what = inner[0].type.name if inner and len(inner) == 1 else "a statement"
            raise SqlError(f"{_REFUSED}; got EXPLAIN of {what}: EXPLAIN ANALYZE runs what it "
                           "wraps, so it may wrap a query only")


def run_query(data_dir, query: str, params: list[Any] | None = None) -> tuple[list[str], list[tuple]]:
    """Run one read-only query over the data directory's tables; return (columns, rows).

    The connection reads the registered tables only (`pipelines.store.connect`): no file
    function (`read_csv`, `read_parquet`, `read_text`, `glob`), no COPY, ATTACH or INSTALL.

    Raises:
        SqlError: a statement that is not a query, or DuckDB's error message.
    """
    con = connect(data_dir)
    try:
        check_read_only(con, query)
        try:
            rel = con.execute(query, params or [])
            cols = [d[0] for d in rel.description]
            return cols, rel.fetchall()
        except duckdb.Error as err:
            raise SqlError(str(err).splitlines()[0] if str(err) else type(err).__name__) from None
    finally:
        con.close()


def _blob(v: bytes) -> str:
    """DuckDB's text form of a BLOB: printable ASCII as is, every other byte as \\xHH."""
    return "".join(chr(b) if 32 <= b < 127 and b != 92 else f"\\x{b:02X}" for b in v)


def _duration(v: timedelta) -> str:
    """ISO 8601 duration of an INTERVAL (`P3DT4H5M6.5S`; negative: `-P...`)."""
    sign, v = ("-", -v) if v < timedelta(0) else ("", v)
    secs = v.seconds + v.microseconds / 1e6
    h, rest = divmod(secs, 3600)
    m, s = divmod(rest, 60)
    out = f"{sign}P{v.days}D" if v.days else f"{sign}P"
    clock = "".join(f"{int(x)}{u}" for x, u in ((h, "H"), (m, "M")) if x)
    clock += f"{s:g}S" if s or not (v.days or clock) else ""
    return out + ("T" + clock if clock else "")


def _scalar(v: Any) -> Any:
    """A JSON-safe scalar: str for types JSON lacks (DECIMAL exact, UUID, TIME, BLOB, INTERVAL),
    None for NaN and infinities (strict JSON has neither)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, bool | int | str):
        return v
    if isinstance(v, datetime | date | time):
        return v.isoformat()
    if isinstance(v, timedelta):
        return _duration(v)
    if isinstance(v, bytes | bytearray | memoryview):
        return _blob(bytes(v))
    return str(v)  # Decimal, UUID, and whatever DuckDB adds


def _text(v: Any) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, float):
        return str(v) if math.isfinite(v) else {"nan": "NaN", "inf": "Infinity"}.get(
            str(v), "-Infinity")
    if isinstance(v, list | tuple | dict):
        return json.dumps(_jsonable(v))
    return str(_scalar(v))


def _jsonable(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k if isinstance(k, str) else str(_scalar(k)): _jsonable(x) for k, x in v.items()}
    return _scalar(v)


def _print(cols: list[str], rows: list[tuple], fmt: str, out=None) -> None:
    out = out or sys.stdout
    if fmt == "csv":
        w = csv.writer(out, lineterminator="\n")
        w.writerow(cols)
        w.writerows([["" if v is None else _text(v) for v in r] for r in rows])
    elif fmt == "json":
        json.dump([{c: _jsonable(v) for c, v in zip(cols, r, strict=True)} for r in rows], out,
                  allow_nan=False)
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
