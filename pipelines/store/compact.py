"""Compaction: merge an event type's small segment files into few big ones, through the
store's own commit protocol (`pbd events compact`).

Why: every append writes one file per event type it touches, so a log of single-event
appends is a folder of thousands of tiny files (slow to list, open and scan).

What one merge does, holding the store's lock (as an append does: it waits for the lock up to
the store's `lock_timeout_s`, and appends wait for it the same way), for a run of consecutive
live segments of one type whose sizes add up to at most `max_bytes` (one pass: the runs are cut
from the files there when the pass began; a later pass merges the merged files further):
1. catches up with the log (`Store._sync`: recovery, roll-forward, leftovers swept);
2. reads the run's rows in seq order (with the type's current schema: a column added later
   reads null, as every reader sees it) and checks them: seqs strictly increasing, as many
   rows as the files' footers say;
3. writes them as one Parquet file to `store/tmp/` (complete, fsynced), fsyncs `store/tmp/`;
4. appends the compaction record `{"compact": T, "first": F, "last": L, "events": n}` to the
   manifest and fsyncs it (`manifest.Compaction`);
5. renames the file to `events/event_type=T/part-F-L.parquet` (F, L: the first seq of the
   run's first batch and the last of its last) and fsyncs that folder: the commit point;
6. replaces `store/compacted` and removes the run's segments (`sweep`).
A failure in steps 2-5 (ENOSPC, EIO, a short write) rolls back: the file renamed back and
removed, the manifest truncated to its size before, so the data directory is as it was. A
kill -9 at any instant: before step 4's line the temporary file is a leftover the next writer
deletes; after it, the next writer rolls the record forward (renames the file in place, or,
when it exists nowhere, drops the line: it was never in place, so the segments are all there)
and removes the merged segments. Until they are removed they sit beside the merged file;
every reader of the store skips a segment whose seq range lies inside another file's
(`Store.files`), so no event is read twice. The lock is released between runs, so appends
interleave with a long compaction; one run holds it for about as long as it takes to rewrite
`max_bytes` of Parquet.

The local store only: an `s3://` data directory is refused (`ObjectStoreError`, exit 2).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pbd_model.events import EVENT_TYPES
from pipelines.store import durable
from pipelines.store.arrow import dictionary_columns, schema_for
from pipelines.store.errors import StoreBusy, StoreCorrupted, StoreUnavailable
from pipelines.store.log import Store, _os_problem, _tmp_name
from pipelines.store.manifest import Compaction, append_commit, contained
from pipelines.store.sweep import sweep

__all__ = ["DEFAULT_MAX_BYTES", "TypeCompaction", "compact"]

DEFAULT_MAX_BYTES = 64 << 20  # [bytes] of input segments per merged file (64 MiB)
_ROW_GROUP = 1 << 20  # rows per Parquet row group of a merged file
_CHUNK_ROWS = 1 << 18  # rows gathered before a row group is written (bounds the memory)


@dataclass(slots=True)
class TypeCompaction:
    """What compaction did to one event type."""

    event_type: str
    files_before: int = 0
    files_after: int = 0
    bytes_before: int = 0
    bytes_after: int = 0
    events: int = 0  # events rewritten
    merges: int = 0  # merged files written
    seconds: float = 0.0
    leftovers: int = 0  # merged segments not removed (a later writer removes them)
    ranges: list[tuple[int, int]] = field(default_factory=list)


def _live(store: Store, event_type: str, head: int) -> list[tuple[int, int, Path, int]]:
    """(first, last, path, bytes) of the type's committed live segments, in seq order."""
    d = store.layout.type_dir(event_type)
    try:
        names = [e.name for e in os.scandir(d)]
    except FileNotFoundError:
        return []
    out = []
    for first, last, name in contained(names)[0]:
        if first <= head:  # (past the head: an orphan a new Store adopts or quarantines)
            p = d / name
            out.append((first, last, p, p.stat().st_size))
    return out


def _runs(live: list[tuple[int, int, Path, int]], max_bytes: int
          ) -> list[list[tuple[int, int, Path, int]]]:
    """The live segments cut greedily, in seq order, into runs of consecutive segments whose
    sizes add up to at most `max_bytes` (a bigger segment stands alone); the runs of >= 2."""
    runs: list[list[tuple[int, int, Path, int]]] = []
    run: list[tuple[int, int, Path, int]] = []
    size = 0
    for seg in live:
        if run and size + seg[3] > max_bytes:
            runs.append(run)
            run, size = [], 0
        run.append(seg)
        size += seg[3]
    runs.append(run)
    return [r for r in runs if len(r) >= 2]


def _chunks(paths: list[Path], size: int = 8 << 20) -> list[list[Path]]:
    """Consecutive paths in groups of about `size` bytes (read as one dataset each)."""
    out: list[list[Path]] = [[]]
    total = 0
    for p in paths:
        if out[-1] and total >= size:
            out.append([])
            total = 0
        out[-1].append(p)
        total += p.stat().st_size
    return out


def _merged_bytes(event_type: str, paths: list[Path]) -> tuple[bytes, int]:
    """The segments' rows, in seq order, as one Parquet file; checked: seqs strictly
    increasing across the segments, and the written file reads back with exactly those seqs."""
    schema = schema_for(event_type)
    sink = pa.BufferOutputStream()
    seqs: list[np.ndarray] = []
    last_seq = 0
    with pq.ParquetWriter(sink, schema, compression="zstd", compression_level=1,
                          use_dictionary=list(dictionary_columns(event_type))) as writer:  # type: ignore[arg-type]
        pending: list[pa.Table] = []
        rows = 0

        def flush() -> None:
            nonlocal pending, rows
            if pending:
                writer.write_table(pa.concat_tables(pending), row_group_size=_ROW_GROUP)
            pending, rows = [], 0

        for chunk in _chunks(paths):
            t = ds.dataset([str(p) for p in chunk], format="parquet", schema=schema).to_table()
            if t.num_rows == 0:
                continue
            s = t.column("seq").to_numpy()
            if len(s) > 1 and not (s[1:] > s[:-1]).all():
                t = t.sort_by("seq")
                s = t.column("seq").to_numpy()
            if s[0] <= last_seq or (len(s) > 1 and not (s[1:] > s[:-1]).all()):
                raise StoreCorrupted(f"{chunk[0].parent}: the segments from {chunk[0].name} on "
                                     "hold a seq twice; nothing was compacted")
            last_seq = int(s[-1])
            seqs.append(s)
            pending.append(t)
            rows += t.num_rows
            if rows >= _CHUNK_ROWS:
                flush()
        flush()
    data = sink.getvalue()
    written = pq.read_table(pa.BufferReader(data), columns=["seq"]).column("seq").to_numpy()
    expected = np.concatenate(seqs) if seqs else np.array([], dtype=np.int64)
    if not np.array_equal(written, expected):
        raise StoreCorrupted(f"{paths[0].parent}: the merged file did not read back with the "
                             "segments' seqs; nothing was compacted")
    return data.to_pybytes(), len(expected)


def _merge(store: Store, event_type: str, run: list[tuple[int, int, Path, int]],
           report: TypeCompaction) -> None:
    """Steps 2-6 of the module docstring, under the lock."""
    lay = store.layout
    first, last = run[0][0], run[-1][1]
    final = lay.part(event_type, first, last)
    rel = lay.relative(final)
    tmp = lay.tmp / _tmp_name(rel)
    line_from: int | None = None
    renamed = False
    try:
        data, n = _merged_bytes(event_type, [p for _, _, p, _ in run])
        record = Compaction(event_type, first, last, n)
        tmp.unlink(missing_ok=True)
        durable.write_file(tmp, data)
        durable.fsync_dir(lay.tmp, "tmp_dir_fsync")
        line_from = store._offset
        store._offset = append_commit(lay.manifest, record, durable_line=True)
        durable.rename(tmp, final)
        renamed = True
        durable.fsync_dir(final.parent)
    except OSError as err:
        rolled_back = store._roll_back([(tmp, final)], [(tmp, final)] if renamed else [], line_from)
        if not rolled_back:
            store._reset()  # re-read the log next time
        outcome = ("nothing was changed" if rolled_back else
                   "it could not be rolled back: the next writer finishes or drops it")
        raise StoreUnavailable(f"cannot compact {event_type} seq {first}..{last} in "
                               f"{store.root}: {_os_problem(err)}; {outcome}") from None
    store._commits.compact(record)
    report.merges += 1
    report.events += n
    report.ranges.append((first, last))
    with contextlib.suppress(OSError):  # committed; else the next writer or compaction removes them
        sweep(lay, {event_type: store._commits.merged(lay.relative(lay.type_dir(event_type)))})


def _count(store: Store, event_type: str) -> tuple[int, int]:
    """(files, bytes) of the type's live segments (what a reader reads)."""
    files = store.files(event_type)
    return len(files), sum(p.stat().st_size for p in files)


def compact(store: Store, event_types: list[str] | None = None, *,
            max_bytes: int = DEFAULT_MAX_BYTES) -> list[TypeCompaction]:
    """Merge each type's segments (every type by default) into files of up to about
    `max_bytes` of input each; return what was done per type.

    Raises:
        StoreUnavailable: the data directory cannot be written (read-only, full): the run
            being merged is rolled back, the runs merged before it stay merged.
        StoreBusy: another writer held the lock longer than the store's lock timeout.
        StoreCorrupted: the log breaks an invariant (nothing of the run was changed).
    """
    types = sorted(EVENT_TYPES) if event_types is None else list(event_types)
    unknown = [t for t in types if t not in EVENT_TYPES]
    if unknown:
        raise ValueError(f"unknown event types {unknown}")
    if max_bytes < 1:
        raise ValueError(f"max_bytes={max_bytes}: must be >= 1")
    out = []
    for t in types:
        report = TypeCompaction(t)
        report.files_before, report.bytes_before = _count(store, t)
        t0 = time.perf_counter()
        runs: list[list[tuple[int, int, Path, int]]] | None = None
        while runs is None or runs:
            with store._mutex:  # (the group-commit leader's: no append of this process between)
                fd = _acquire(store)
                try:
                    ledger = _sync(store)
                    live = _live(store, t, ledger.head)
                    if runs is None:  # one pass: the runs of the files there when it began
                        runs = _runs(live, max_bytes)
                        if not runs:
                            break
                    run = runs.pop(0)
                    if [seg[:3] for seg in run] != [seg[:3] for seg in live if seg in run]:
                        runs = None  # (cannot happen while this process compacts alone)
                        continue
                    _merge(store, t, run, report)
                finally:
                    fcntl.flock(fd, fcntl.LOCK_UN)
        report.seconds = time.perf_counter() - t0
        report.files_after, report.bytes_after = _count(store, t)
        d = store.layout.type_dir(t)
        report.leftovers = (len(contained(e.name for e in os.scandir(d))[1])
                            if d.is_dir() else 0)
        out.append(report)
    return out


def _acquire(store: Store) -> int:
    try:
        return store._acquire()
    except StoreBusy:
        raise
    except StoreUnavailable as err:
        raise StoreUnavailable(str(err).replace("nothing was written", "nothing was changed")) from None


def _sync(store: Store):
    try:
        return store._sync()
    except OSError as err:
        store._reset()
        raise StoreUnavailable(f"cannot recover the log in {store.root}: {_os_problem(err)}; "
                               "nothing was changed") from None
