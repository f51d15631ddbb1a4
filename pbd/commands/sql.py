"""`pbd sql`: read-only DuckDB SQL over the event log and the derived tables."""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from datetime import date, datetime, time, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pbd.commands._options import add_data_option
from pbd_model.errors import PbdError
from pipelines.paths import resolve_data_dir

if TYPE_CHECKING:  # DuckDB and the store are imported where used: `pbd --help` stays fast
    import duckdb
    import pyarrow as pa

    from pipelines.store.location import S3Location

__all__ = ["FORMATS", "SqlError", "check_read_only", "register", "run_query", "run_query_arrow"]

FORMATS = ("table", "csv", "json", "parquet")  # parquet: to a file (--out) only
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
    import duckdb

    read_only = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}
    try:
        statements = con.extract_statements(query)
    except duckdb.Error as err:
        raise SqlError(str(err)) from None
    if len(statements) != 1:
        raise SqlError(f"{_REFUSED}; got {len(statements)} statements "
                       f"{[s.type.name for s in statements]}")
    kind = statements[0].type
    if kind not in read_only:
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


def _run_on_connection(data_dir, query: str, params: list[Any] | None, as_of: int | None, fetch):
    import duckdb

    from pipelines.store import connect

    if as_of is not None and as_of < 0:
        raise SqlError(f"--as-of {as_of}: must be a seq >= 0")
    # at a seq of the past the derived tables (computed from the whole log) would be of the
    # present: they are left out, so a query naming one fails instead of mixing two times
    con = connect(data_dir, as_of=as_of, derived=as_of is None)
    try:
        check_read_only(con, query)
        try:
            return fetch(con, query, params or [])
        except duckdb.Error as err:
            lines = str(err).splitlines()
            message = lines[0] if lines else type(err).__name__
            hint = [x for x in lines[1:3] if x.startswith(("Did you mean", "Candidate bindings"))]
            message = " ".join([message, *hint])  # DuckDB's own close names, of the same kind
            if as_of is not None and "does not exist" in message:
                message += (f" (with --as-of {as_of} only the event views exist: the derived "
                            "tables are of the whole log)")
            raise SqlError(message) from None
    finally:
        con.close()


def _fetch_rows(con, query: str, params: list[Any]) -> tuple[list[str], list[tuple]]:
    rel = con.execute(query, params)
    return [d[0] for d in rel.description], rel.fetchall()


def run_query(data_dir, query: str, params: list[Any] | None = None, *,
              as_of: int | None = None) -> tuple[list[str], list[tuple]]:
    """Run one read-only query over the data directory's tables; return (columns, rows).

    The connection reads the registered tables only (`pipelines.store.connect`): no file
    function (`read_csv`, `read_parquet`, `read_text`, `glob`), no COPY, ATTACH or INSTALL.
    With `as_of`, the event views hold the events with seq <= as_of only (time travel, as
    `pbd events log --as-of`) and the derived tables are left out.

    Raises:
        SqlError: a statement that is not a query, or DuckDB's error message.
    """
    return _run_on_connection(data_dir, query, params, as_of,
                              _fetch_rows)


def run_query_arrow(data_dir, query: str, params: list[Any] | None = None, *,
                    as_of: int | None = None) -> pa.Table:
    """`run_query`'s result as one Arrow table (DuckDB's types kept: for `--format parquet`)."""
    return _run_on_connection(data_dir, query, params, as_of,
                              lambda con, q, p: con.sql(q, params=p).to_arrow_table())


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


def _check_out(out: Path | None, fmt: str) -> None:
    """Refuse an output the result cannot go to, before the query runs."""
    if out is None:
        if fmt == "parquet":
            raise SqlError("--format parquet: needs --out FILE (Parquet is binary; it is not "
                           "printed to the terminal)")
        return
    if out.is_dir():
        raise SqlError(f"--out {out}: is a directory; name a file to write")
    if not out.parent.is_dir():
        raise SqlError(f"--out {out}: folder {out.parent} does not exist")


def _write_out(out: Path, fmt: str, data_dir: Path | S3Location, args: argparse.Namespace) -> str:
    """Write the result to `out` atomically (a temporary file beside it, renamed into place:
    an existing file is replaced whole or not at all). Returns the line `--out` prints."""
    from pipelines.store.atomic import atomic_write

    if fmt == "parquet":
        import pyarrow.parquet as pq

        table = run_query_arrow(data_dir, args.query, args.param, as_of=args.as_of)
        atomic_write(out, lambda tmp: pq.write_table(table, tmp))
        return f"{table.num_rows} row(s), {table.num_columns} column(s) -> {out}"
    cols, rows = run_query(data_dir, args.query, args.param, as_of=args.as_of)

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            _print(cols, rows, fmt, f)

    atomic_write(out, write)
    return f"{len(rows)} row(s), {len(cols)} column(s) -> {out}"


def _run(args: argparse.Namespace) -> int:
    root = resolve_data_dir(args.data)
    if not root.is_dir():
        raise SqlError(f"data directory {root} does not exist (--data, else $PBD_DATA, else ./data)")
    out = Path(args.out) if args.out else None
    _check_out(out, args.format)
    if out is not None:
        print(_write_out(out, args.format, root, args), file=sys.stderr)
        return 0
    cols, rows = run_query(root, args.query, args.param, as_of=args.as_of)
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
            "pbd sql \"SELECT * FROM step_recorded WHERE demo_id = ?\" --param d-1\n"
            "Time travel: pbd sql --as-of 1200 \"SELECT count(*) FROM events\" (the event views "
            "as they were at seq 1200; the derived tables are left out). To a file: "
            "pbd sql --format parquet --out steps.parquet \"SELECT * FROM step_recorded\"\n"
            "Reads only these tables: no file function (read_csv, read_parquet, read_text), no "
            "COPY, ATTACH or INSTALL; statements other than queries are refused."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("query", help="one SELECT (or WITH/DESCRIBE/SHOW/SUMMARIZE/EXPLAIN) statement")
    add_data_option(p)
    p.add_argument("--format", choices=FORMATS, default="table",
                   help="output format: table (aligned text), csv, json (one array of objects), "
                        "parquet (DuckDB's column types kept; needs --out) (default: table)")
    p.add_argument("--out", metavar="FILE",
                   help="write the result to FILE (replaced atomically) instead of stdout "
                        "(default: stdout; required for parquet)")
    p.add_argument("--as-of", type=int, dest="as_of", metavar="SEQ",
                   help="query the events as they were at seq SEQ (events with seq <= SEQ; "
                        "derived tables left out) (default: every committed event)")
    p.add_argument("--param", action="append", default=[], metavar="VALUE",
                   help="a value for the next ? placeholder (repeatable; passed as text) "
                        "(default: none)")
    p.set_defaults(func=_run)
