"""`pbd sql` over an object-store data directory: the same read-only tables as `catalog`.

DuckDB's own S3 access (the httpfs extension) downloads at run time and is not used. The
committed event objects (those the commit records name, `objectlog`) and the derived tables
are read with boto3 into Arrow tables, registered on an in-memory connection that then turns
off every file access (`readonly.lock_down`): read-only by construction, as for a local folder.
The tables are held in memory for the connection's life (the 2014 study: ~2 MB).
"""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

from pbd_model.events import EVENT_TYPES
from pipelines.store.arrow import ENVELOPE_SCHEMA
from pipelines.store.location import S3Location
from pipelines.store.readonly import derived_name, lock_down

__all__ = ["connect_objects", "derived_objects"]


def derived_objects(loc: S3Location) -> list[S3Location]:
    """The derived tables' objects (`derived/**/*.parquet`, no `.`/`_` names), in key order."""
    out = []
    for obj in (loc / "derived").keys(".parquet"):
        parts = obj.relative_to(loc / "derived").parts
        if not any(p.startswith((".", "_")) for p in parts):
            out.append(obj)
    return out


def connect_objects(loc: S3Location, *, as_of: int | None = None,
                    derived: bool = True) -> duckdb.DuckDBPyConnection:
    """The `catalog.connect` of an `s3://` data directory (same table names and rules)."""
    from pipelines.store.objectlog import ObjectStore

    store = ObjectStore(loc)
    con = duckdb.connect(":memory:")
    try:
        head = store.head()
        limit = head if as_of is None else min(head, int(as_of))
        every = []
        for t, cls in sorted(EVENT_TYPES.items()):
            table = store.read_table(t, as_of=limit)
            con.register(cls.view_name, table)
            if table.num_rows:
                every.append(table.select(ENVELOPE_SCHEMA.names))
        events = pa.concat_tables(every).sort_by("seq") if every else ENVELOPE_SCHEMA.empty_table()
        con.register("events", events)
        taken = {"events", *(c.view_name for c in EVENT_TYPES.values())}
        objects = derived_objects(loc) if derived else []
        with ThreadPoolExecutor(8) as pool:
            tables = list(pool.map(lambda o: pq.read_table(io.BytesIO(o.read_bytes())), objects))
        for obj, table in zip(objects, tables, strict=True):
            name = derived_name(obj.stem, taken)
            taken.add(name)
            con.register(name, table)
        lock_down(con)
    except BaseException:
        con.close()
        raise
    return con


