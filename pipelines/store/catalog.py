"""The DuckDB catalog: an in-memory connection with read-only views over the Parquet files.

Nothing is stored in DuckDB (the files are the truth, and a DuckDB file held by one process
cannot be opened by another: DESIGN.md pitfalls). Tables, all rebuilt per connection:
- `events`: the envelope columns of every visible event;
- one per event type in snake_case (`step_recorded`): envelope + payload columns;
- one per Parquet file under `derived/` (recursively), named after the file's stem
  (`derived/reachability_matrix.parquet` -> `reachability_matrix`; a stem that clashes with an
  event view or is not an identifier gets the prefix `derived_` and non-identifier characters
  become `_`). Files and folders starting with `.` or `_` are skipped.
Each is an Arrow dataset (`pyarrow.dataset`) over an explicit list of files (the batches visible
when the connection opened, see `Store.visible_head`), registered from Python; then the
connection turns off every file access (`enable_external_access = false`) and locks its
configuration. So the connection is read-only by construction, not by a parser: `COPY`,
`read_csv`, `read_text`, `ATTACH`, `INSTALL` fail whatever statement wraps them (issue 12:
`EXPLAIN ANALYZE COPY ... TO 'store/manifest.log'`), and only the registered tables are readable.
"""

from __future__ import annotations

import os
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.dataset as ds

from pbd_model.events import EVENT_TYPES
from pipelines.store.arrow import ENVELOPE_SCHEMA, schema_for
from pipelines.store.layout import PART_RE
from pipelines.store.location import S3Location, is_object_url, parse_location
from pipelines.store.log import Store
from pipelines.store.readonly import derived_name as _derived_name
from pipelines.store.readonly import lock_down

__all__ = ["connect", "view_names"]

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


def _dictionary_read(schema: pa.Schema) -> tuple[pa.Schema, ds.ParquetFileFormat]:
    """Read top-level string columns as Arrow dictionaries (the Parquet pages are dictionary
    encoded): DuckDB then groups and filters on the codes instead of copying every string.
    Measured on 2 M events: a group-by over `events` 1.19 -> 0.60 s, over one type 0.86 ->
    0.35 s. The columns stay VARCHAR in SQL."""
    strings = [f.name for f in schema if f.type == pa.string()]
    fmt = ds.ParquetFileFormat(
        read_options=ds.ParquetReadOptions(dictionary_columns=strings),
        default_fragment_scan_options=ds.ParquetFragmentScanOptions(pre_buffer=True))
    fields = [pa.field(f.name, pa.dictionary(pa.int32(), pa.string()), f.nullable)
              if f.type == pa.string() else f for f in schema]
    return pa.schema(fields), fmt


def _dataset(paths: list[Path], schema: pa.Schema, cut: int | None) -> ds.Dataset | pa.Table:
    """The files as one dataset with `schema` (a file lacking a nullable column added later
    reads null there, like `union_by_name`; columns outside `schema` are left out), rows with
    seq <= `cut` only when given; an empty table of that schema when there is no file."""
    if not paths:
        return schema.empty_table()
    read_schema, fmt = _dictionary_read(schema)
    dataset = ds.dataset([str(p) for p in paths], format=fmt, schema=read_schema)
    return dataset if cut is None else dataset.filter(ds.field("seq") <= cut)


def _register_events(con: duckdb.DuckDBPyConnection, store: Store, as_of: int | None) -> None:
    """The `events` table and one per type, over the files visible now (the datasets stat
    their files: FileNotFoundError when a compaction removed one since the listing)."""
    by_type: dict[str, list[Path]] = {t: [] for t in EVENT_TYPES}
    head = store.visible_head()
    limit = head if as_of is None else min(head, int(as_of))
    beyond = False  # a file holding seqs past the limit (a compaction's merged file)
    for p in store.files(as_of=limit):
        by_type[p.parent.name.removeprefix("event_type=")].append(p)
        m = PART_RE.match(p.name)
        beyond = beyond or (m is not None and int(m.group(2)) > limit)
    # files are chosen by their batch's first seq and batches are whole, so only a time-travel
    # cut inside the last chosen batch, or a merged file that a compaction committed after
    # `head` was read, needs a row filter
    cut = int(limit) if as_of is not None or beyond else None
    all_files: list[Path] = []
    for t, cls in sorted(EVENT_TYPES.items()):
        all_files += by_type[t]
        con.register(cls.view_name, _dataset(by_type[t], schema_for(t), cut))
    con.register("events", _dataset(sorted(all_files, key=lambda p: p.name), ENVELOPE_SCHEMA, cut))


_LIST_TRIES = 20


def connect(root: str | os.PathLike[str] | S3Location, *, as_of: int | None = None,
            derived: bool = True) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB connection with read-only tables over the data directory `root`.

    The connection can read the registered tables only: no file, no setting change (see the
    module docstring). Query with `con.execute(sql, params)` / `con.sql(sql)`.

    Args:
        root: the data directory.
        as_of: only events with seq <= as_of (time travel); default every visible event.
        derived: register the derived tables too (`pbd sql --as-of` leaves them out: they are
            computed from the whole log, not from the events up to as_of).
    """
    if isinstance(root, S3Location) or is_object_url(root):  # s3://bucket/prefix
        from pipelines.store.objectcatalog import connect_objects

        loc = root if isinstance(root, S3Location) else parse_location(root)
        assert isinstance(loc, S3Location)
        return connect_objects(loc, as_of=as_of, derived=derived)
    store = Store(root)
    con = duckdb.connect(":memory:")
    try:
        for attempt in range(_LIST_TRIES):
            try:
                _register_events(con, store, as_of)
                break
            except FileNotFoundError:  # a compaction removed a listed file: list again
                if attempt == _LIST_TRIES - 1:
                    raise
        taken = {"events", *(c.view_name for c in EVENT_TYPES.values())}
        for p in _derived_files(store.layout.derived) if derived else ():
            name = _derived_name(p.stem, taken)
            taken.add(name)
            read_schema, fmt = _dictionary_read(ds.dataset(str(p), format="parquet").schema)
            con.register(name, ds.dataset(str(p), format=fmt, schema=read_schema))
        lock_down(con)
    except BaseException:
        con.close()
        raise
    finally:
        store.close()
    return con
