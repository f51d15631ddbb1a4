"""The append-only event log on Parquet: durable, crash-safe, safe for concurrent processes.

An append, under an exclusive `fcntl.flock` on `store/lock`:
1. catches up with batches other processes committed (the manifest since the last offset),
   finishing a batch whose writer died after its commit point;
2. plans the batch (duplicates skipped, stream versions, references; see `ledger`) - any
   problem raises before a byte is written;
3. writes one Parquet segment per event type of the batch to `store/tmp/` and fsyncs it;
4. commits, in one of two ways:
   - one segment (the common case, e.g. every single-event append): notes the batch in the lock
     file (an intent, not fsynced), renames the segment into `events/event_type=<T>/` and fsyncs
     that directory - the durable rename is the commit point - then appends the batch's line
     to `store/manifest.log` (not fsynced) and clears the intent. Two fsyncs in all;
   - several segments: fsyncs `store/tmp/`, appends the batch's checksummed line to the
     manifest and fsyncs it - the commit point - then renames the segments into place and
     fsyncs their directories;
5. returns. So a returned append is durable. After a crash at any instant every returned event
   is readable, no torn file is visible, and seq stays gap-free: the next writer adds the
   manifest line of a renamed single segment (from the intent after a kill; from a scan of the
   event directories when a store is opened, after a power loss), rolls a multi-segment batch
   with a durable line forward, truncates a torn last line, and deletes leftover temporaries.

Readers take no lock: they see the batches up to the last one whose files are all in place
(`visible_head`), so a reader never sees half a batch or a seq gap.
"""

from __future__ import annotations

import contextlib
import fcntl
import gc
import os
import threading
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from datetime import datetime
from pathlib import Path

import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pbd_model.events import EVENT_TYPES, Envelope, Event, RecordedEvent, ReferenceIndex
from pipelines.store.arrow import dictionary_columns, events_from_table, schema_for, table_for
from pipelines.store.errors import StoreCorrupted
from pipelines.store.ids import HashedIdSet, hash_ids
from pipelines.store.layout import PART_RE, Layout
from pipelines.store.ledger import AppendResult, ExpectedVersion, Ledger, as_envelopes, utc_now
from pipelines.store.manifest import Commit, append_commit, fsync_dir, read_commits, tail_commits

__all__ = ["Store"]

_ENV_COLS = ["seq", "event_id", "stream_id", "stream_version"]


_GC_PAUSE_MIN = 1000  # events; below this a collection pass costs less than it would save


@contextlib.contextmanager
def _gc_paused(n: int):
    """Pause the cyclic GC while a big batch is converted: the batch allocates ~20 tuples per
    event and each gen-0 pass would otherwise traverse every live event (measured: 40 -> 18 ms
    of CPU to build a 10,000-row table). Reference counting still frees everything."""
    if n < _GC_PAUSE_MIN or not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _by_type(plan, types: list[str]):
    """(event type, envelopes, seqs, stream versions) per type of the batch, in first-seen order;
    a single-type batch (the bulk case) without per-event index lists."""
    first = plan.first_seq
    if len(set(types)) == 1:
        yield types[0], plan.envelopes, range(first, plan.last_seq + 1), plan.stream_versions
        return
    groups: dict[str, list[int]] = defaultdict(list)
    for j, t in enumerate(types):
        groups[t].append(j)
    for t, idx in groups.items():
        yield (t, [plan.envelopes[j] for j in idx], [first + j for j in idx],
               [plan.stream_versions[j] for j in idx])


def _tmp_name(rel: str) -> str:
    return rel.replace("/", "__") + ".tmp"


class Store:
    """The event log of one data directory.

    Args:
        root: the data directory (created if missing).
        clock: the store's clock for `recorded_at` (UTC, timezone-aware).

    Example:
        >>> store = Store("data")                                       # doctest: +SKIP
        >>> first, last = store.append([envelope1, envelope2])          # doctest: +SKIP
        >>> store.read(event_type="StepRecorded", as_of=last)           # doctest: +SKIP
    """

    def __init__(self, root: str | os.PathLike[str], *, clock: Callable[[], datetime] = utc_now):
        self.layout = Layout(Path(root))
        self._clock = clock
        self._mutex = threading.Lock()
        self._ledger: Ledger | None = None
        self._ids = HashedIdSet()
        self._offset = 0
        self._lock_fd: int | None = None
        self._batch_hashes = hash_ids([])

    @property
    def root(self) -> Path:
        return self.layout.root

    # ------------------------------------------------------------------ writing

    def append(
        self,
        items: Sequence[Envelope | Event],
        expected_version: ExpectedVersion = None,
        *,
        labels: Sequence[str] | None = None,
    ) -> AppendResult:
        """Append a batch atomically and durably.

        Args:
            items: envelopes (or bare events: id uuid4, clock now, actor system/pbd).
            expected_version: the version the batch's single stream must have (an int), or per
                stream (a mapping); checked against the stream's version before the first new
                event of that stream. `Envelope.expected_version` checks per event.
            labels: how errors name each item (default `event <i>`), e.g. `line 12`.

        Returns:
            The seq range appended (unpackable as `first, last`), and the skipped duplicates.

        Raises:
            EventValidationError: bad reference, id repeated within the batch (nothing written).
            StreamVersionConflict: an expected version mismatch (nothing written).
        """
        envelopes = as_envelopes(items, self._clock)
        with self._mutex, _gc_paused(len(envelopes)), self._locked():
            ledger = self._sync()
            plan = ledger.plan(envelopes, expected_version, self._is_duplicate, labels)
            if not plan.envelopes:
                return AppendResult(None, None, 0, plan.duplicates)
            self._write(plan)
            ledger.commit(plan)
            hashes = self._batch_hashes
            if plan.duplicates:  # the hashes of the new events only
                hashes = hash_ids([e.event_id for e in plan.envelopes])
            self._ids.add(hashes)
            return AppendResult(plan.first_seq, plan.last_seq, len(plan.envelopes), plan.duplicates)

    def _write(self, plan) -> None:
        lay = self.layout
        first, last = plan.first_seq, plan.last_seq
        recorded_at = self._clock()
        types = [e.event.event_type for e in plan.envelopes]
        pending: list[tuple[Path, Path]] = []
        try:
            for event_type, envelopes, seqs, versions in _by_type(plan, types):
                table = table_for(event_type, envelopes, seqs, versions, recorded_at)
                final = lay.part(event_type, first, last)
                tmp = lay.tmp / _tmp_name(lay.relative(final))
                with open(tmp, "wb") as f:
                    pq.write_table(table, f, compression="zstd", compression_level=1,
                                   use_dictionary=list(dictionary_columns(event_type)))
                    f.flush()
                    os.fsync(f.fileno())
                pending.append((tmp, final))
            if len(pending) > 1:
                fsync_dir(lay.tmp)
        except BaseException:
            for tmp, _ in pending:
                tmp.unlink(missing_ok=True)
            raise
        commit = Commit(first, last, tuple(lay.relative(f) for _, f in pending))
        if len(pending) == 1:
            # one file: its durable rename is the commit point (2 fsyncs in all); the intent in
            # the lock file lets the next writer add the manifest line if we die before it does
            self._set_intent(commit)
            self._roll_forward(commit)
            self._offset = append_commit(lay.manifest, commit, durable=False)
            self._set_intent(None)
        else:
            # several files: the durable manifest line is the commit point, renames follow
            self._offset = append_commit(lay.manifest, commit)
            self._roll_forward(commit)

    def _set_intent(self, commit: Commit | None) -> None:
        fd = self._lock_fd
        assert fd is not None
        if commit is None:
            os.ftruncate(fd, 0)
        else:
            os.pwrite(fd, f"{commit.first} {commit.last} {commit.files[0]}\n".encode(), 0)

    def _read_intent(self) -> Commit | None:
        assert self._lock_fd is not None
        data = os.pread(self._lock_fd, 4096, 0)
        if not data.endswith(b"\n"):
            return None
        first, last, rel = data.decode().split(" ", 2)
        return Commit(int(first), int(last), (rel.strip(),))

    def _orphans(self, after: int) -> list[Commit]:
        """Single-file batches whose rename is durable but whose manifest line is missing."""
        found = []
        for d in sorted(self.layout.events.glob("event_type=*")):
            for entry in os.scandir(d):
                m = PART_RE.match(entry.name)
                if m and int(m.group(1)) > after:
                    found.append(Commit(int(m.group(1)), int(m.group(2)),
                                        (self.layout.relative(Path(entry.path)),)))
        found.sort(key=lambda c: c.first)
        return found

    def _roll_forward(self, commit: Commit) -> None:
        """Move a committed batch's segments into place (idempotent; also crash recovery)."""
        lay = self.layout
        dirs: set[Path] = set()
        for rel in commit.files:
            final = lay.root / rel
            if final.exists():
                continue
            tmp = lay.tmp / _tmp_name(rel)
            if not tmp.exists():
                raise StoreCorrupted(
                    f"batch seq {commit.first}..{commit.last} is committed in {lay.manifest} "
                    f"but neither {final} nor its temporary file {tmp} exists"
                )
            if not final.parent.exists():
                final.parent.mkdir(parents=True)
                fsync_dir(final.parent.parent)
            os.rename(tmp, final)
            dirs.add(final.parent)
        for d in dirs:
            fsync_dir(d)

    def _locked(self):
        store = self

        class _Lock:
            def __enter__(self):
                fd = store._open_lock()
                fcntl.flock(fd, fcntl.LOCK_EX)

            def __exit__(self, *exc):
                fcntl.flock(store._lock_fd, fcntl.LOCK_UN)

        return _Lock()

    def _open_lock(self) -> int:
        if self._lock_fd is None:
            lay = self.layout
            if not lay.tmp.exists():
                lay.tmp.mkdir(parents=True, exist_ok=True)
                fsync_dir(lay.store)
                fsync_dir(lay.root)
            lay.events.mkdir(exist_ok=True)
            self._lock_fd = os.open(lay.lock, os.O_RDWR | os.O_CREAT, 0o644)
        return self._lock_fd

    def _sync(self) -> Ledger:
        """Under the lock: recover and catch up with batches committed since the last look."""
        lay = self.layout
        ledger_is_new = self._ledger is None
        if self._ledger is None:
            self._ledger = Ledger()
            self._offset = 0
        first_look = self._offset == 0 and ledger_is_new
        commits, end, torn = read_commits(lay.manifest, self._offset)
        if torn:  # a crash while writing the last line: that batch never committed
            os.truncate(lay.manifest, end)
            with open(lay.manifest, "rb+") as f:
                os.fsync(f.fileno())
        last = commits[-1].last if commits else self._ledger.head
        intent = self._read_intent()
        if first_look or intent is not None:
            # a single-file batch is committed once renamed; add the line its writer did not
            # get to write (killed: the intent says which; power loss: the scan on open finds it)
            if commits:
                self._roll_forward(commits[-1])
            for orphan in self._orphans(last):
                if orphan.first != last + 1:
                    raise StoreCorrupted(f"{orphan.files[0]}: starts at seq {orphan.first}, after seq {last}")
                end = append_commit(lay.manifest, orphan)
                commits.append(orphan)
                last = orphan.last
            self._set_intent(None)
        if commits:
            self._roll_forward(commits[-1])
            self._catch_up(commits)
        self._offset = end
        for leftover in os.scandir(lay.tmp):  # segments of batches that never committed
            os.unlink(leftover.path)
        return self._ledger

    def _catch_up(self, commits: list[Commit]) -> None:
        ledger = self._ledger
        assert ledger is not None
        files: dict[str, list[str]] = defaultdict(list)
        for c in commits:
            if c.first != ledger.head + 1:
                raise StoreCorrupted(
                    f"{self.layout.manifest}: batch {c.first}..{c.last} follows seq {ledger.head}")
            for rel in c.files:
                files[rel.split("/")[1].removeprefix("event_type=")].append(str(self.root / rel))
            ledger.head = c.last
        ref_rows = []
        for event_type, paths in files.items():
            extra = ReferenceIndex.fields_needed(event_type)
            t = ds.dataset(paths, format="parquet").to_table(columns=_ENV_COLS + list(extra))
            df = pl.from_arrow(t)
            self._ids.add(hash_ids(df["event_id"]))
            top = df.group_by("stream_id").agg(pl.col("stream_version").max())
            for s, v in top.iter_rows():
                if v > ledger.versions.get(s, 0):
                    ledger.versions[s] = v
            if extra:
                rows = df.select(["seq", *extra]).iter_rows(named=True)
                ref_rows += [(r["seq"], event_type, r) for r in rows]
        ref_rows.sort(key=lambda r: r[0])
        ledger.refs.add_rows((t, r) for _, t, r in ref_rows)

    def _is_duplicate(self, ids: list[str]) -> list[bool]:
        """Which ids the log holds (a hash hit confirmed against the files). Keeps the batch's
        hashes in `_batch_hashes` for the id set once the batch is committed."""
        hashes = self._batch_hashes = hash_ids(ids)
        mask = self._ids.maybe_contains(hashes)
        if not mask.any():
            return [False] * len(ids)
        candidates = [i for i, m in zip(ids, mask, strict=True) if m]
        paths = [str(p) for p in self.files()]
        t = ds.dataset(paths, format="parquet", schema=pa.schema([("event_id", pa.string())])).to_table(
            columns=["event_id"], filter=pc.field("event_id").isin(candidates)
        ) if paths else pa.table({"event_id": pa.array([], pa.string())})
        present = set(t.column("event_id").to_pylist())
        return [i in present for i in ids]

    # ------------------------------------------------------------------ reading

    def visible_head(self) -> int:
        """The last seq a reader sees: every batch up to it has all its files in place."""
        tail = tail_commits(self.layout.manifest, 2)
        if not tail:
            return 0
        last = tail[-1]
        if all((self.root / rel).exists() for rel in last.files):
            return last.last
        return tail[-2].last if len(tail) > 1 else 0

    def files(self, event_type: str | None = None, as_of: int | None = None) -> list[Path]:
        """Committed segment files visible to readers, in seq order."""
        head = self.visible_head()
        limit = head if as_of is None else min(head, as_of)
        types = [event_type] if event_type is not None else sorted(EVENT_TYPES)
        out: list[tuple[int, Path]] = []
        for t in types:
            d = self.layout.type_dir(t)
            try:
                entries = list(os.scandir(d))
            except FileNotFoundError:
                continue
            for entry in entries:
                m = PART_RE.match(entry.name)
                if m and int(m.group(1)) <= limit:
                    out.append((int(m.group(1)), Path(entry.path)))
        out.sort()
        return [p for _, p in out]

    def head(self) -> int:
        """The last visible seq (0 for an empty log)."""
        return self.visible_head()

    def version(self, stream_id: str) -> int:
        """A stream's current version (0 when it has no event), as of the visible head."""
        t = self._scan(None, stream_id, None, ["stream_version"])
        return max((pc.max(tbl.column("stream_version")).as_py() for tbl in t), default=0)

    def _scan(self, event_type, stream, as_of, columns=None) -> list[pa.Table]:
        head = self.visible_head()
        limit = head if as_of is None else min(head, as_of)
        tables = []
        by_type: dict[str, list[str]] = defaultdict(list)
        for p in self.files(event_type, limit):
            by_type[p.parent.name.removeprefix("event_type=")].append(str(p))
        for t, paths in by_type.items():
            flt = pc.field("seq") <= limit
            if stream is not None:
                flt = flt & (pc.field("stream_id") == stream)
            tbl = ds.dataset(paths, format="parquet", schema=schema_for(t)).to_table(
                columns=columns, filter=flt)
            if tbl.num_rows:
                tables.append(tbl)
        return tables

    def read_table(self, event_type: str, *, stream: str | None = None, as_of: int | None = None) -> pa.Table:
        """One type's rows (envelope + payload columns) as an Arrow table, in seq order."""
        if event_type not in EVENT_TYPES:
            from pbd_model.events import event_type_named

            event_type = event_type_named(event_type).event_type
        tables = self._scan(event_type, stream, as_of)
        if not tables:
            return schema_for(event_type).empty_table()
        return pa.concat_tables(tables).sort_by("seq")

    def read(
        self, event_type: str | None = None, stream: str | None = None, as_of: int | None = None
    ) -> list[RecordedEvent]:
        """Events in seq order, optionally of one type, one stream, up to seq `as_of`."""
        if event_type is not None and event_type not in EVENT_TYPES:
            from pbd_model.events import event_type_named

            event_type = event_type_named(event_type).event_type
        out: list[RecordedEvent] = []
        for tbl in self._scan(event_type, stream, as_of):
            out.extend(events_from_table(tbl))
        out.sort(key=lambda r: r.seq)
        return out

    def iter_batches(self, as_of: int | None = None) -> Iterable[RecordedEvent]:
        """Every event up to `as_of`, in seq order (for folding into projections)."""
        return iter(self.read(as_of=as_of))

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        fd = getattr(self, "_lock_fd", None)
        if fd is not None:
            os.close(fd)

