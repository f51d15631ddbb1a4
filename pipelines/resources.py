"""Dagster resources: the event store rooted at a data directory, and the robot models.

Both are `ConfigurableResource`s chosen in one place (`assets.definitions`). Assets only talk to
these interfaces:

- `EventStoreResource.events(view)` returns one event type's rows (envelope + payload columns) as
  a polars DataFrame, `high_water_mark()` the last committed visible `seq` (0 for an empty
  store); both read through `pipelines.store.Store`, which never shows half a batch.
- `write_derived(name, frame)` writes `derived/<name>.parquet` atomically (temp file with a
  non-`.parquet` suffix, fsync, rename, fsync the folder) so `pbd sql` views (one per file stem)
  and concurrent readers never see a torn table. A partitioned table is still one file:
  `write_partitions` replaces the rows of the partitions given and keeps the others, streaming
  them into the file one partition at a time.
- `RobotsResource.reachable(robot, arm, poses)` calls the batched engine of `robots/`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast, overload

import dagster as dg
import duckdb
import numpy as np
import polars as pl
import pyarrow.parquet as pq

from pbd_model.errors import PbdError, ValidationError
from pbd_model.protocols import Reachability
from pipelines.event_frames import EVENTS_DIR, empty_event_frame, read_events
from pipelines.store.atomic import atomic_write, temporary_for
from pipelines.store.location import S3Location, parse_location, polars_source

__all__ = ["DERIVED_DIR", "EVENTS_DIR", "EventStoreResource", "RobotsResource", "StoreUnavailable"]

DERIVED_DIR = "derived"  # derived tables: derived/<asset>.parquet
_TMP_SUFFIX = ".tmp-write"  # never matches a reader's *.parquet glob
PARTITION_SLICE_ROWS = 500_000  # rows per row group streamed by `write_partitions` (bounded copies)


class StoreUnavailable(PbdError):
    """The data directory has no readable event store (the message says where it looked)."""


@overload
def atomic_write_parquet(frame: pl.DataFrame, path: Path) -> Path: ...
@overload
def atomic_write_parquet(frame: pl.DataFrame, path: S3Location) -> S3Location: ...
@overload
def atomic_write_parquet(frame: pl.DataFrame, path: Path | S3Location) -> Path | S3Location: ...
def atomic_write_parquet(frame: pl.DataFrame, path: Path | S3Location) -> Path | S3Location:
    """Write `frame` to `path` so that readers see either the old file or the whole new one."""


    return atomic_write(
        path, lambda tmp: frame.write_parquet(tmp, compression="zstd", compression_level=1, statistics=True),
        suffix=_TMP_SUFFIX,
    )


class EventStoreResource(dg.ConfigurableResource):
    """The event store and the derived tables under one data directory.

    Attributes:
        data_dir: the data directory (`--data`, `$PBD_DATA`, else `./data`, resolved by
            `assets.definitions`).
    """

    data_dir: str

    @property
    def root(self) -> Path | S3Location:
        """The data directory: a folder, or an `S3Location` for `s3://bucket/prefix`."""
        return parse_location(self.data_dir)

    @property
    def derived_dir(self) -> Path | S3Location:
        return self.root / DERIVED_DIR

    def _store(self):
        from pipelines.store.opening import open_store

        return open_store(self.root)

    def _has_events(self) -> bool:
        return (self.root / EVENTS_DIR).is_dir()

    def high_water_mark(self) -> int:
        """The largest committed, visible `seq` (0 when the store holds no event)."""
        if not self._has_events():
            return 0
        with self._store() as store:
            return int(store.head())

    def event_types_since(self, seq: int) -> dict[str, int]:
        """{event_type: events with seq > `seq`} over the visible batches (what arrived since a
        cursor), counted from the segment files' seq ranges (no Parquet is read, except the seq
        column of a merged file holding seqs on both sides of the cursor)."""
        from pipelines.store.layout import PART_RE
        from pipelines.store.objectlog import ObjectStore

        if not self._has_events():
            return {}
        out: dict[str, int] = {}
        with self._store() as store:
            if isinstance(store, ObjectStore):  # counted from the committed objects
                return store.event_counts_since(seq)
            for path in store.files():
                m = PART_RE.match(path.name)
                if m and int(m.group(2)) > seq:
                    t = path.parent.name.removeprefix("event_type=")
                    if int(m.group(1)) > seq:
                        n = pq.ParquetFile(path).metadata.num_rows
                    else:  # a compaction's merged file: it holds older seqs too
                        n = pq.read_table(path, columns=["seq"], filters=[("seq", ">", seq)]).num_rows
                    if n:
                        out[t] = out.get(t, 0) + n
        return out

    def envelope_stats(self) -> dict[str, int]:
        """Counts over every visible event: events, distinct event ids, distinct seq, min and max seq."""
        from pipelines.store.objectlog import ObjectStore

        keys = ("events", "distinct_event_ids", "distinct_seq", "min_seq", "max_seq")
        if not self._has_events():
            return dict.fromkeys(keys, 0)
        with self._store() as store:
            files = [str(p) for p in store.files()]
            remote = store.envelopes() if isinstance(store, ObjectStore) else None
        if not files:
            return dict.fromkeys(keys, 0)
        con = duckdb.connect()
        try:
            source = "read_parquet(?, union_by_name = true)"
            if remote is not None:  # an Arrow table of the committed objects' envelopes
                con.register("remote_envelopes", remote)
                source, files = "remote_envelopes", None
            row = con.execute(
                "SELECT count(*), count(DISTINCT event_id), count(DISTINCT seq), min(seq), max(seq) "
                f"FROM {source}",
                [files] if files is not None else [],
            ).fetchone()
        finally:
            con.close()
        return {k: int(v or 0) for k, v in zip(keys, row or (0,) * len(keys), strict=True)}

    def events(self, view: str, *, as_of: int | None = None) -> pl.DataFrame:
        """Rows of one event type (CamelCase or snake_case name), envelope and payload columns,
        in `seq` order; `as_of` keeps seq <= as_of (time travel). A type without events gives a
        0-row frame with the type's columns."""
        if not self._has_events():
            return empty_event_frame(view)
        with self._store() as store:
            return read_events(store, view, as_of=as_of)

    def write_derived(self, name: str, frame: pl.DataFrame) -> Path | S3Location:
        """Atomically (re)write the derived table `derived/<name>.parquet`."""
        return atomic_write_parquet(frame, self.derived_path(name))

    def derived_path(self, name: str) -> Path | S3Location:
        return self.derived_dir / f"{name}.parquet"

    def write_partitions(
        self,
        name: str,
        column: str,
        fresh: Mapping[str, pl.DataFrame] | Iterable[tuple[str, pl.DataFrame | Iterable[pl.DataFrame]]],
    ) -> tuple[Path | S3Location, int, pl.DataFrame]:
        """Replace the partitions `fresh` (value of `column` -> its rows, a mapping or an
        iterable of pairs built one at a time, a partition's rows a frame or an iterable of frames,
        its chunks in order) of the partitioned table `derived/<name>.parquet`,
        keeping the rows of every other partition, in one atomic write (one file per table, so
        `pbd sql` has one view of it).

        The partitions are streamed into the file as they come (row groups of at most
        `PARTITION_SLICE_ROWS` rows), so an iterable that builds each partition on demand and
        drops it holds one partition at a time, never the whole table. The first partition's
        columns (the first with any columns) are the table's; later partitions and the kept rows are cast to
        them (a kept column the table no longer has is dropped, a missing one is null).

        Returns:
            (path, total rows written, the first rows (at most 8) as a preview frame).

        Raises:
            ValueError: a fresh partition with columns the first one does not have (named), or
                a fresh partition given twice; nothing is written then.
        """
        path = self.derived_path(name)
        remote: S3Location | None = None
        if isinstance(path, S3Location):  # written locally, then one upload (whole or not at all)
            remote = path
            local_dir = Path(tempfile.mkdtemp(prefix="pbd-derived-"))
            path = local_dir / f"{name}.parquet"
            if remote.is_file():
                path.write_bytes(remote.read_bytes())
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_for(path, _TMP_SUFFIX)
        # (key, frame) pairs; the cast: isinstance(Mapping) also admits a mapping keyed by pairs
        pairs = fresh.items() if isinstance(fresh, Mapping) else fresh
        items = cast("Iterable[tuple[str, pl.DataFrame | Iterable[pl.DataFrame]]]", pairs)
        state: dict[str, Any] = {"writer": None, "schema": None, "rows": 0, "head": None}
        keys: list[str] = []

        def put(frame: pl.DataFrame, where: str) -> None:
            if state["schema"] is None:
                if frame.width == 0:
                    return
                state["schema"] = frame.schema
            schema = state["schema"]
            extra = [c for c in frame.columns if c not in schema]
            if extra and where != "kept":
                raise ValidationError(
                    f"write_partitions({name!r}): partition {where} has columns {extra} "
                    f"the table ({list(schema)}) does not"
                )
            if list(frame.columns) != list(schema) or frame.schema != schema:
                frame = frame.select(
                    [
                        (pl.col(c) if c in frame.columns else pl.lit(None)).cast(t).alias(c)
                        for c, t in schema.items()
                    ]
                )
            if state["head"] is None or state["head"].height < 8:
                # a copy: a slice would keep the whole partition's buffers alive
                top = pl.DataFrame(frame.head(8).rows(), schema=frame.schema, orient="row")
                state["head"] = top if state["head"] is None else pl.concat([state["head"], top]).head(8)
            for off in range(0, max(frame.height, 1), PARTITION_SLICE_ROWS):
                table = frame.slice(off, PARTITION_SLICE_ROWS).to_arrow()
                if state["writer"] is None:
                    state["writer"] = pq.ParquetWriter(
                        tmp, table.schema, compression="zstd", compression_level=1, write_statistics=True
                    )
                elif table.schema != state["writer"].schema:
                    table = table.cast(state["writer"].schema)
                if table.num_rows or state["rows"] == 0:
                    state["writer"].write_table(table)
                state["rows"] += table.num_rows
                del table

        try:
            for key, frame in items:
                if key in keys:
                    raise ValidationError(f"write_partitions({name!r}): partition {key!r} given twice")
                keys.append(key)
                if isinstance(frame, pl.DataFrame):
                    put(frame, repr(key))
                else:  # a partition given as its chunks, in order (one chunk alive at a time)
                    for chunk in frame:
                        put(chunk, repr(key))
                        del chunk
                del frame  # (the next partition is built without this one alive)
            if path.is_file():
                kept = pl.scan_parquet(path).filter(~pl.col(column).is_in(keys)).collect()
                if kept.height:
                    put(kept, "kept")
                del kept
            if state["writer"] is None:  # nothing with columns: an empty table
                pl.DataFrame().write_parquet(tmp)
            else:
                state["writer"].close()
                state["writer"] = None
            if remote is not None:
                remote.upload(tmp)
            else:
                with open(tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
                os.replace(tmp, path)
        finally:
            if state["writer"] is not None:
                state["writer"].close()
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            if remote is not None:
                shutil.rmtree(path.parent, ignore_errors=True)
        if remote is not None:
            return remote, state["rows"], state["head"] if state["head"] is not None else pl.DataFrame()
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
        return path, state["rows"], state["head"] if state["head"] is not None else pl.DataFrame()

    def read_derived(
        self,
        name: str,
        *,
        where: Mapping[str, str] | None = None,
        rows: pl.Expr | None = None,
        columns: Sequence[str] | None = None,
        distinct: bool = False,
    ) -> pl.DataFrame:
        """A derived table written by an upstream asset; `where` keeps rows whose columns equal
        the given values (one partition: `where={"action_id": key}`, pushed down to Parquet);
        `rows` keeps the rows of a polars predicate (pushed down too: a 100x crowd's
        `reachability` is millions of rows, and most readers need a slice); `columns` reads only
        those columns (in that order); `distinct` keeps one row of each distinct combination,
        in no particular order (computed by the streaming engine, so only the distinct rows
        are held).

        Raises:
            StoreUnavailable: the table has not been materialized yet.
        """
        path = self.derived_path(name)
        if not path.is_file():
            raise StoreUnavailable(f"derived table {name!r} not found at {path}: materialize it first")
        source, opts = polars_source(path)  # a local file, or s3:// with the AWS environment's keys
        if not where and rows is None and columns is None and not distinct:
            return pl.read_parquet(source, **opts)
        lazy = pl.scan_parquet(source, **opts)
        for col, value in (where or {}).items():
            lazy = lazy.filter(pl.col(col) == value)
        if rows is not None:
            lazy = lazy.filter(rows)
        if columns is not None:
            lazy = lazy.select(list(columns))
        if distinct:  # streamed: only the distinct rows are held
            return lazy.unique().collect(engine="streaming")
        return lazy.collect()

    def action_ids(self) -> list[str]:
        """Distinct action ids of the demonstrations and scenarios in the store (sorted)."""
        ids: set[str] = set()
        for view in ("demonstration_started", "scenario_sampled"):
            frame = self.events(view)
            if frame.height:
                ids.update(frame["action_id"].drop_nulls().unique().to_list())
        return sorted(ids)


class RobotsResource(dg.ConfigurableResource):
    """The robot models and the batched reachability engine (`robots/`).

    Attributes:
        chunk: poses per engine call (bounded memory for any N).
        workers: the engine's threads per call in `reasons` (0: its default, min(2, CPU
            count)); the matrix's worker processes use 1 (one core each already).
    """

    chunk: int = 200_000
    workers: int = 0

    def reachability(self, robot: str) -> Reachability:
        """`robot`'s engine as a `pbd_model.protocols.Reachability` (chunks of `chunk` poses);
        a stand-in robot overrides this one method."""
        from robots.reachability import EngineReachability

        return EngineReachability(_load_robot(robot), self.chunk)

    def reachable(self, robot: str, arm: str, poses: np.ndarray) -> np.ndarray:
        """(N,) bool: pose i (base frame, (N, 7) x, y, z, qx, qy, qz, qw) has an IK solution
        within joint limits for `arm` of `robot`."""
        return self.reachability(robot).reach(arm, np.ascontiguousarray(poses, dtype=np.float64)).reachable


    def reasons(self, robot: str, arm: str, poses: np.ndarray
                ) -> tuple[np.ndarray, list[str], list[str], np.ndarray, list[tuple[str, ...]]]:
        """As `reachable`, with why each unreachable pose is (`robots.reachability.reasons`):
        (ok (N,), kind (N,) "reachable"/"reach"/"limits"/"unexplained", detail (N,) one line,
        reach_m (N,) [m] beyond reach or NaN, blocking (N,) joint names)."""
        import robots

        model = _load_robot(robot)
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        out: tuple[list, list, list, list, list] = ([], [], [], [], [])
        for i in range(0, len(poses), self.chunk):
            ok, _q, why = robots.reachable(model.arm(arm), poses[i : i + self.chunk], reasons=True,
                                           workers=self.workers or None)
            blocking = why.blocking_all()
            for part, value in zip(out, (ok, why.kind_names(), why.details(blocking), why.reach_m,
                                         blocking), strict=True):
                part.append(value)
        if not len(poses):
            return np.zeros(0, bool), [], [], np.zeros(0), []
        return (np.concatenate(out[0]), [k for p in out[1] for k in p],
                [d for p in out[2] for d in p], np.concatenate(out[3]),
                [b for p in out[4] for b in p])


_ROBOTS: dict[str, Any] = {}


def _load_robot(name: str) -> Any:
    import robots

    if name not in _ROBOTS:
        _ROBOTS[name] = robots.load_robot(name)
    return _ROBOTS[name]
