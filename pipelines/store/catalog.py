"""The DuckDB catalog: an in-memory connection with views over the Parquet files.

Nothing is stored in DuckDB (the files are the truth, and a DuckDB file held by one process
cannot be opened by another: DESIGN.md pitfalls). Views, all rebuilt per connection:
- `events`: the envelope columns of every visible event;
- one view per event type in snake_case (`step_recorded`): envelope + payload columns;
- one view per Parquet file under `derived/` (recursively), named after the file's stem
  (`derived/reachability_matrix.parquet` -> `reachability_matrix`; a stem that clashes with an
  event view or is not an identifier gets the prefix `derived_` and non-identifier characters
  become `_`). Files and folders starting with `.` or `_` are skipped.
Views list their files explicitly (the batches visible when the connection opened, see
`Store.visible_head`), so a query never sees half a batch.
"""

from __future__ import annotations

import os
import re
from collections import defaultdict
from pathlib import Path

import duckdb

from pbd_model.events import ENVELOPE_COLUMNS, EVENT_TYPES, LANDMARK_POSE_FIELDS, ColumnType
from pipelines.store.log import Store

__all__ = ["connect", "view_names"]

_SQL_TYPES = {
    ColumnType.STRING: "VARCHAR",
    ColumnType.FLOAT64: "DOUBLE",
    ColumnType.INT64: "BIGINT",
    ColumnType.BOOL: "BOOLEAN",
    ColumnType.TIMESTAMP: "TIMESTAMPTZ",
    ColumnType.STRING_LIST: "VARCHAR[]",
    ColumnType.FLOAT64_LIST: "DOUBLE[]",
    ColumnType.LANDMARK_LIST: "STRUCT("
    + ", ".join(f"{n} {'VARCHAR' if t is ColumnType.STRING else 'DOUBLE'}" for n, t in LANDMARK_POSE_FIELDS)
    + ")[]",
}
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ENVELOPE = ", ".join(c.name for c in ENVELOPE_COLUMNS)


def _lit(path: Path | str) -> str:
    """A SQL string literal of a path we found on disk (quotes doubled; never user values)."""
    return "'" + str(path).replace("'", "''") + "'"


def _file_list(paths: list[Path]) -> str:
    return "[" + ", ".join(_lit(p) for p in paths) + "]"


def _empty(columns) -> str:
    cols = ", ".join(f"CAST(NULL AS {_SQL_TYPES[c.type]}) AS {c.name}" for c in columns)
    return f"SELECT {cols} LIMIT 0"


def _derived_files(root: Path) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith((".", "_")))
        out += [Path(dirpath) / f for f in sorted(filenames)
                if f.endswith(".parquet") and not f.startswith((".", "_"))]
    return out


def view_names(root: str | os.PathLike[str]) -> dict[str, str]:
    """View name -> what it reads (an event type, `events`, or a derived file path)."""
    names = {"events": "events"}
    names.update({cls.view_name: t for t, cls in EVENT_TYPES.items()})
    for p in _derived_files(Path(root) / "derived"):
        names[_derived_name(p.stem, names)] = str(p)
    return names


def _derived_name(stem: str, taken) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem)
    if not _IDENT.match(name) or name in taken:
        name = f"derived_{name}"
    return name


def connect(root: str | os.PathLike[str], *, as_of: int | None = None) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB connection with the views over the data directory `root`.

    Args:
        root: the data directory.
        as_of: only events with seq <= as_of (time travel); default every visible event.
    """
    store = Store(root)
    con = duckdb.connect(":memory:")
    by_type: dict[str, list[Path]] = defaultdict(list)
    head = store.visible_head()
    limit = head if as_of is None else min(head, int(as_of))
    for p in store.files(as_of=limit):
        by_type[p.parent.name.removeprefix("event_type=")].append(p)
    # files are chosen by their batch's first seq and batches are whole, so only a time-travel
    # cut inside the last chosen batch needs a row filter
    cut = f" WHERE seq <= {int(limit)}" if as_of is not None else ""
    all_files: list[Path] = []
    for t, cls in sorted(EVENT_TYPES.items()):
        files = by_type.get(t, [])
        all_files += files
        if files:
            # union_by_name: files written before a nullable column was added lack it (null there)
            body = f"SELECT * FROM read_parquet({_file_list(files)}, union_by_name = true){cut}"
        else:
            body = _empty(ENVELOPE_COLUMNS + cls.columns)
        con.execute(f"CREATE VIEW {cls.view_name} AS {body}")
    if all_files:
        body = (f"SELECT {_ENVELOPE} FROM read_parquet({_file_list(all_files)}, "
                f"union_by_name = true){cut}")
    else:
        body = _empty(ENVELOPE_COLUMNS)
    con.execute(f"CREATE VIEW events AS {body}")
    taken = {"events", *(c.view_name for c in EVENT_TYPES.values())}
    for p in _derived_files(store.layout.derived):
        name = _derived_name(p.stem, taken)
        taken.add(name)
        con.execute(f"CREATE VIEW {name} AS SELECT * FROM read_parquet({_lit(p)})")
    store.close()
    return con
