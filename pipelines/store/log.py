"""The append-only event log on Parquet: durable, crash-safe, safe for concurrent processes.

The lock: an exclusive `fcntl.flock` on the data directory itself (a directory in use cannot
be deleted, so no operator's "stale lock" cleanup can let two writers in). Each writer re-checks
after acquiring that the directory it locked is the one at its path. A second writer waits up
to `lock_timeout_s` (default 60 s), then fails with `StoreBusy` naming the holder's pid, which
the holder writes into `store/lock` (information only: deleting that file changes nothing).

An append, under the lock:
1. catches up with batches other processes committed (the manifest since the last offset),
   finishing or dropping what a dead writer left (below);
2. plans the batch (duplicates skipped, stream versions, references; see `ledger`) - any
   problem raises before a byte is written;
3. writes one Parquet segment per event type of the batch to `store/tmp/`, each completely
   (short writes looped), not fsynced yet;
4. commits: appends the batch's line to `store/manifest.log` (complete, read back, not
   fsynced; with each file's size and crc32), renames each segment into
   `events/event_type=<T>/`, then fsyncs the segments AND those directories all at once
   (`durable.fsync_commit`): one flush wait whatever the number of event types - the commit
   point. What is durable at the acknowledgement is what the protocol before made durable (every
   segment, every rename); only the order before it changed: a power loss inside the flush may
   keep a rename whose data did not reach the disk. Such a batch was never acknowledged and is
   the last: readers skip it (a file not of its recorded size is not in place, `visible_head`),
   and the first writer after a restart checks the last batch's sizes and crc32 and drops it
   whole (`_roll_forward`). A batch left by a killed writer is fsynced by the next writer before
   it builds on it. `durable.ONE_FLUSH = False` runs the protocol before (segments fsynced
   before the line, directories after the renames: two waits) for `pbd bench store`'s A/B.
   docs/events.md states why this is safe;
5. returns (the acknowledgement): every step above succeeded, so a returned append is durable.

Group commit: appends from several threads of one process queue (`submit`, or `append`, which
is `submit(...).result()`). The first caller waiting finds no leader and leads: under the lock
it plans every queued request in queue order, each on its own (its expected versions, its
duplicates - also against the requests planned before it in the group -, its references; a
request that fails planning fails alone, nothing of it written), writes the planned requests as
ONE batch by the protocol above (one segment per event type, one commit line: the fsyncs of one
append cover them all), and only then acknowledges each waiter with its own seq range. A crash
or a failed commit takes the whole group (all its files or none, as for any batch), so every
acknowledged request is durable and none is half visible. Requests that arrive while a leader
writes wait for the next leader (one of them), so under load a group holds what arrived during
one commit.
   If any step fails (ENOSPC, EIO, a short write that cannot complete), the batch is rolled back
   (renamed segments back to `tmp/`, the manifest truncated to its size before, temporaries
   deleted) and `StoreUnavailable` says nothing of it was written; if the roll-back itself
   fails, it says the next writer finishes or drops the batch, and the store re-reads its state.

Recovery (the next writer, under the lock): a torn or corrupt last manifest line is truncated
(that batch was never acknowledged); the last batch's segments still in `tmp/` are renamed into
place (a writer killed after its line); a last batch with a segment that exists nowhere (a
power loss before its rename was durable: never acknowledged) loses its line, and its
segments already in place go to `store/quarantine/` (all its files or none). A new `Store` also scans the
event folders for segments past the manifest (a power loss that kept a rename but not its line)
and adopts them only as whole batches that pass the log's rules (every file of the batch, seqs
exactly the batch's range, ids new, stream versions continuing); anything else is moved to
`store/quarantine/` and never read. Leftover temporaries are deleted (the lock guarantees no
live writer owns them). So after a crash at any instant every acknowledged event is readable,
no torn file is visible, seq stays gap-free and no event id is in the log twice.

Readers take no lock: they see the batches up to the last one whose files are all in place
(`visible_head`), so a reader never sees half a batch or a seq gap.

Compaction (`compact`) is a record of its own in the manifest (`manifest.Compaction`: a type's
segments within a seq range now live in one merged file); it adds no seq. Recovery rolls a
last compaction record forward like a one-file batch (or drops it when its file is nowhere),
catch-up and the duplicate check read the merged file for those seqs (`CommitIndex.resolve`),
and readers skip a segment whose seq range lies inside another file's while it lingers
(`Store.files`; `sweep` removes them, stamping `store/compacted` first).
"""

from __future__ import annotations

import contextlib
import fcntl
import gc
import os
import threading
import time
import zlib
from collections import defaultdict
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import cast

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pbd_model.events import EVENT_TYPES, Envelope, Event, ReferenceIndex
from pbd_model.events.references import ReferenceStaging
from pipelines.store import durable
from pipelines.store.arrow import schema_for, segment_bytes, table_for
from pipelines.store.errors import StoreBusy, StoreCorrupted, StoreUnavailable
from pipelines.store.ids import HashedIdSet, hash_ids
from pipelines.store.layout import PART_RE, Layout, part_name
from pipelines.store.ledger import AppendResult, ExpectedVersion, Ledger, Plan, as_envelopes, utc_now
from pipelines.store.manifest import (
    Commit,
    CommitIndex,
    Compaction,
    Record,
    append_commit,
    contained,
    read_commits,
    tail_records,
)
from pipelines.store.reads import ScanReads
from pipelines.store.sweep import stamp, sweep

__all__ = ["DEFAULT_LOCK_TIMEOUT_S", "PendingAppend", "Store"]

_ENV_COLS = ["seq", "event_id", "stream_id", "stream_version"]
DEFAULT_LOCK_TIMEOUT_S = 60.0  # [s] how long a second writer waits for the lock

_READ_TRIES = 20  # listings a reader tries when a compaction removes files under it (`sweep`)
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


def _type_of(rel: str) -> str:
    return rel.split("/")[1].removeprefix("event_type=")


def _os_problem(err: OSError) -> str:
    what = err.strerror or str(err)
    return f"{what} ({err.filename})" if err.filename else what


def _note_holder(lock: Path) -> None:
    """Write our pid into `store/lock` for whoever waits, unless it is there already: no
    truncation (ext4 flushes a file truncated to 0 and rewritten when it is closed: ~1.7 ms
    of wall and 0.15 ms of CPU per commit), the file rewritten only when another pid holds it."""
    want = f"{os.getpid()}\n".encode()
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        if os.pread(fd, 64, 0) != want:
            os.pwrite(fd, want, 0)
            os.ftruncate(fd, len(want))
    finally:
        os.close(fd)


def _holds(path: Path, size: int, crc: int) -> bool:
    """Whether the file at `path` is exactly the one written (its recorded size and crc32)."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    return len(data) == size and zlib.crc32(data) == crc


def _in_place(path: Path, size: int | None) -> bool:
    """Whether a batch's file is in place: it exists, with its recorded size when known (a
    file whose rename became durable before its data, after a power loss, is short)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    return size is None or st.st_size == size


class _InTheWay(Exception):
    """A file sat where a segment was to go (rolled back; the group is re-read and retried)."""


class _Request:
    """One queued append: its input, and (once `done`) its result or error."""

    __slots__ = ("done", "envelopes", "error", "expected", "hashes", "labels", "plan", "result")

    def __init__(self, envelopes: list[Envelope], expected: ExpectedVersion,
                 labels: Sequence[str] | None):
        self.envelopes, self.expected, self.labels = envelopes, expected, labels
        self.done = False
        self.result: AppendResult | None = None
        self.error: BaseException | None = None
        self.plan: Plan | None = None
        self.hashes: np.ndarray | None = None


class PendingAppend:
    """An append queued by `Store.submit`: `result()` waits until the commit that covers it is
    durable (leading that commit if no other thread does) and returns its `AppendResult`, or
    raises what `Store.append` raises."""

    __slots__ = ("_req", "_store")

    def __init__(self, store: Store, req: _Request):
        self._store, self._req = store, req

    def done(self) -> bool:
        """True once the append is acknowledged or has failed (`result()` does not wait)."""
        return self._req.done

    def result(self) -> AppendResult:
        return self._store._wait(self._req)



def _merged(live: list[_Request]) -> Plan:
    """The planned requests of a group as one batch (their seq ranges follow each other)."""
    plans = [r.plan for r in live if r.plan is not None]
    assert len(plans) == len(live)
    if len(plans) == 1:
        return plans[0]
    envelopes = tuple(e for p in plans for e in p.envelopes)
    versions = tuple(v for p in plans for v in p.stream_versions)
    # (only written, never committed to the ledger: each plan's staging already was)
    merged = Plan(envelopes, versions, plans[0].first_seq, (), ReferenceStaging())
    assert merged.last_seq == plans[-1].last_seq
    return merged


def _copy(err: BaseException) -> BaseException:
    """A fresh exception like `err` for each waiter of a failed group (one object raised in
    several threads would share its traceback)."""
    if not isinstance(err, StoreUnavailable | StoreBusy | StoreCorrupted):
        return err
    out = type(err)(str(err))
    if hasattr(err, "rolled_back"):
        out.rolled_back = err.rolled_back  # pyright: ignore[reportAttributeAccessIssue]
    return out


class Store(ScanReads):
    """The event log of one data directory.

    Args:
        root: the data directory (created if missing).
        clock: the store's clock for `recorded_at` (UTC, timezone-aware).
        lock_timeout_s: how long an append waits for another writer's lock [s].

    Example:
        >>> store = Store("data")                                       # doctest: +SKIP
        >>> first, last = store.append([envelope1, envelope2])          # doctest: +SKIP
        >>> store.read(event_type="StepRecorded", as_of=last)           # doctest: +SKIP
    """

    def __init__(self, root: str | os.PathLike[str], *, clock: Callable[[], datetime] = utc_now,
                 lock_timeout_s: float = DEFAULT_LOCK_TIMEOUT_S):
        self.layout = Layout(Path(root))
        self._clock = clock
        self._lock_timeout_s = lock_timeout_s
        self._mutex = threading.Lock()  # held by the leader while it commits a group
        self._queue_cv = threading.Condition()
        self._queue: list[_Request] = []
        self._leading = False
        self._dir_fd: int | None = None
        self._tmp_dir, self._manifest = self.layout.tmp, self.layout.manifest  # (hot paths)
        self._reset()

    def _reset(self) -> None:
        """Forget the writer's view: the next append re-reads the log from its files."""
        self._ledger: Ledger | None = None
        self._ids = HashedIdSet()
        self._commits = CommitIndex()
        self._offset = 0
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
        """Append a batch atomically and durably (committed with whatever other threads append
        at the same time: see group commit in the module docstring).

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
            StoreUnavailable: the data directory cannot be written (read-only, full, I/O
                error; the message says whether anything of the batch was written).
            StoreBusy: another writer held the lock longer than `lock_timeout_s`.
            StoreCorrupted: the log breaks an invariant recovery cannot restore.
        """
        return self.submit(items, expected_version, labels=labels).result()

    def submit(
        self,
        items: Sequence[Envelope | Event],
        expected_version: ExpectedVersion = None,
        *,
        labels: Sequence[str] | None = None,
    ) -> PendingAppend:
        """Queue an append (arguments as `append`) and return at once; `result()` of the
        returned `PendingAppend` waits for it. Appends submitted by one thread, or under one
        lock of the caller's, are planned and committed in submission order."""
        req = _Request(as_envelopes(items, self._clock), expected_version, labels)
        with self._queue_cv:
            self._queue.append(req)
        return PendingAppend(self, req)

    def _wait(self, req: _Request) -> AppendResult:
        with self._queue_cv:
            while not req.done and self._leading:
                self._queue_cv.wait()
            if not req.done:  # no leader: lead everything queued (req among it)
                self._leading = True
                group, self._queue = self._queue, []
            else:
                group = None
        if group is not None:
            try:
                self._commit_group(group)
            finally:
                with self._queue_cv:
                    for r in group:
                        if not r.done and r.result is None and r.error is None:
                            r.error = StoreUnavailable(
                                f"the commit of this append to {self.root} was interrupted; "
                                "the next append finishes or drops it")
                        r.done = True
                    self._leading = False
                    self._queue_cv.notify_all()
        if req.error is not None:
            raise req.error
        assert req.result is not None
        return req.result

    def _commit_group(self, group: list[_Request]) -> None:
        """Plan, write and acknowledge a group (module docstring), under the lock; every
        request ends with its `result` or `error` set."""
        n = sum(len(r.envelopes) for r in group)
        with self._mutex, _gc_paused(n):
            try:
                fd = self._acquire()
            except (StoreBusy, StoreUnavailable) as err:  # nothing was written
                for r in group:
                    r.error = _copy(err)
                return
            try:
                self._commit_locked(group, retry=True)
            finally:
                fcntl.flock(fd, fcntl.LOCK_UN)

    def _commit_locked(self, group: list[_Request], retry: bool) -> None:
        try:
            ledger = self._sync()
        except OSError as err:
            self._reset()
            failure = StoreUnavailable(f"cannot recover the log in {self.root}: "
                                       f"{_os_problem(err)}; nothing was written")
            for r in group:
                r.error = _copy(failure)
            return
        except BaseException as err:  # StoreCorrupted: every request gets the same report
            for r in group:
                r.error = _copy(err)
            return
        live = self._plan_group(ledger, group)
        if not live:
            return
        try:
            commit = self._write(_merged(live))
        except _InTheWay:
            # a segment past the manifest sat where ours goes (a planted file, or one a power
            # loss left that this long-lived store never scanned): re-read the log, adopting or
            # quarantining it, and plan the group again
            self._reset()
            for r in live:
                r.plan = r.hashes = None
            if retry:
                self._commit_locked(live, retry=False)
                return
            failure = StoreUnavailable(f"cannot write to {self.root}: a file keeps appearing "
                                       "where a new segment goes; nothing was written")
            for r in live:
                r.error = _copy(failure)
            return
        except BaseException as err:
            self._reset()  # the ledger holds the group's plans: re-read the log next time
            for r in live:
                r.error = _copy(err)
            if not isinstance(err, StoreUnavailable):
                raise
            return
        self._commits.add([commit])
        for r in live:
            plan = r.plan
            assert plan is not None and r.hashes is not None
            self._ids.add(r.hashes, np.arange(plan.first_seq, plan.last_seq + 1, dtype=np.int64))
            r.result = AppendResult(plan.first_seq, plan.last_seq, len(plan.envelopes),
                                    plan.duplicates)
            r.plan = None

    def _plan_group(self, ledger: Ledger, group: list[_Request]) -> list[_Request]:
        """Plan each request after the ones before it (their plans entered in the ledger: undone
        by `_reset` if the group's write fails); the requests that have events to write."""
        live: list[_Request] = []
        planned: set[str] = set()  # ids of the requests planned so far in this group

        def duplicate(ids: list[str]) -> list[bool]:
            mask = self._is_duplicate(ids)
            if planned:
                mask = [m or i in planned for m, i in zip(mask, ids, strict=True)]
            return mask

        for r in group:
            try:
                plan = ledger.plan(r.envelopes, r.expected, duplicate, r.labels)
            except Exception as err:  # this request's own problem: it alone fails
                r.error = err
                continue
            if not plan.envelopes:
                r.result = AppendResult(None, None, 0, plan.duplicates)
                continue
            hashes = self._batch_hashes
            if plan.duplicates:  # the hashes of the new events only
                hashes = hash_ids([e.event_id for e in plan.envelopes])
            ledger.commit(plan)
            planned.update(e.event_id for e in plan.envelopes)
            r.plan, r.hashes = plan, hashes
            live.append(r)
        return live

    def _write(self, plan) -> Commit:
        """Steps 3-4 of the protocol; on failure roll back and raise `StoreUnavailable`."""
        lay = self.layout
        first, last = plan.first_seq, plan.last_seq
        recorded_at = self._clock()
        types = [e.event.event_type for e in plan.envelopes]
        pending: list[tuple[Path, Path]] = []
        rels: list[str] = []
        renamed: list[tuple[Path, Path]] = []
        line_from: int | None = None
        fds: list[int] = []
        sizes: list[int] = []
        crcs: list[int] = []
        one_flush = durable.ONE_FLUSH
        try:
            try:
                for event_type, envelopes, seqs, versions in _by_type(plan, types):
                    table = table_for(event_type, envelopes, seqs, versions, recorded_at)
                    rel = f"events/event_type={event_type}/{part_name(first, last)}"
                    final = lay.root / rel
                    tmp = self._tmp_dir / _tmp_name(rel)
                    data = segment_bytes(event_type, table)
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(tmp)  # a dead writer's, for the same seqs
                    pending.append((tmp, final))
                    rels.append(rel)
                    sizes.append(len(data))
                    crcs.append(zlib.crc32(data))
                    fds.append(durable.create_file(tmp, data))
                if not one_flush:
                    # the protocol before: every segment durable before the commit line
                    durable.fsync_all(fds, "segment_fsync")
                commit = Commit(first, last, tuple(rels), tuple(sizes), tuple(crcs))
                line_from = self._offset
                # not fsynced: the durable renames below are the commit point (module docstring)
                self._offset = append_commit(self._manifest, commit, durable_line=False)
                dirs: set[Path] = set()
                for tmp, final in pending:
                    self._make_type_dir(final.parent)
                    durable.rename(tmp, final)
                    renamed.append((tmp, final))
                    dirs.add(final.parent)
                if one_flush:
                    # the commit point: every segment and every rename durable, in ONE flush
                    # wait (the segments' data and the directories at once, `fsync_commit`)
                    durable.fsync_commit(fds, sorted(dirs))
                else:
                    durable.fsync_dirs(sorted(dirs))
            finally:
                for fd in fds:
                    os.close(fd)
            return commit
        except OSError as err:
            rolled_back = self._roll_back(pending, renamed, line_from)
            if rolled_back and isinstance(err, FileExistsError) and line_from is not None:
                raise _InTheWay(str(err)) from None
            outcome = ("nothing of it was written" if rolled_back else
                       "it could not be rolled back: the next append finishes or drops it")
            failure = StoreUnavailable(f"cannot write batch seq {first}..{last} to {self.root}: "
                                       f"{_os_problem(err)}; {outcome}")
            failure.rolled_back = rolled_back
            raise failure from None

    def _roll_back(self, pending: Sequence[tuple[Path, Path]], renamed: Sequence[tuple[Path, Path]],
                   line_from: int | None) -> bool:
        """Undo a failed commit (an append's or a compaction's): the `renamed` (tmp, final)
        files moved back, the manifest truncated to `line_from` (when a line was appended: the
        store's offset goes back there too), the `pending` temporaries deleted. True when
        nothing of it is left; else the caller forgets its view (`_reset`)."""
        ok = True
        for tmp, final in reversed(renamed):
            try:
                os.rename(final, tmp)
            except OSError:
                ok = False
        if ok and line_from is not None:
            try:
                with open(self.layout.manifest, "rb+") as f:
                    f.truncate(line_from)
                    os.fsync(f.fileno())
            except FileNotFoundError:
                pass
            except OSError:
                ok = False
            if ok:
                self._offset = line_from
        if ok:
            for tmp, _ in pending:
                with contextlib.suppress(OSError):
                    tmp.unlink(missing_ok=True)
        return ok

    def _make_type_dir(self, d: Path) -> None:
        if not os.path.isdir(d):
            d.mkdir(parents=True, exist_ok=True)
            durable.fsync_dir(d.parent)

    # ------------------------------------------------------------------ the lock

    @contextlib.contextmanager
    def _locked(self):
        fd = self._acquire()
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)

    def _open_dir(self) -> int:
        lay = self.layout
        try:
            if not lay.tmp.is_dir():
                lay.tmp.mkdir(parents=True, exist_ok=True)
                durable.fsync_dir(lay.store)
                durable.fsync_dir(lay.root)
            lay.events.mkdir(exist_ok=True)
            return os.open(lay.root, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as err:
            raise StoreUnavailable(f"cannot write to the data directory {lay.root}: "
                                   f"{_os_problem(err)}; nothing was written") from None

    def _acquire(self) -> int:
        """flock the data directory (waiting up to the timeout), re-check it is still the one
        at the path, write our pid into `store/lock` for whoever waits."""
        deadline = time.monotonic() + self._lock_timeout_s
        pause = 0.0005
        while True:
            if self._dir_fd is None:
                self._dir_fd = self._open_dir()
            fd = self._dir_fd
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise StoreBusy(
                        f"{self.root} is locked by another writer ({self._holder()}) for more "
                        f"than {self._lock_timeout_s:g} s; nothing was written (retry later)"
                    ) from None
                time.sleep(pause)
                pause = min(pause * 2, 0.02)
                continue
            try:
                same = os.stat(self.root).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            # the directory was replaced under us: lock the new one and forget the old state
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
            self._dir_fd = None
            self._reset()
        try:
            _note_holder(self.layout.lock)
        except OSError as err:
            fcntl.flock(fd, fcntl.LOCK_UN)
            raise StoreUnavailable(f"cannot write {self.layout.lock}: {_os_problem(err)}; "
                                   "nothing was written") from None
        return fd

    def _holder(self) -> str:
        try:
            text = self.layout.lock.read_bytes()[:64].decode("ascii").strip()
        except (OSError, UnicodeDecodeError):
            text = ""
        if text.isdigit():
            return f"pid {int(text)}"
        return f"pid unknown: {self.layout.lock} holds no pid"

    # ------------------------------------------------------------------ recovery

    def _sync(self) -> Ledger:
        """Under the lock: recover and catch up with batches committed since the last look."""
        lay = self.layout
        ledger = self._ledger
        first_look = ledger is None
        if ledger is None:
            self._reset()
            ledger = self._ledger = Ledger()
        starts: list[int] = []
        try:
            size = os.stat(self._manifest).st_size
        except FileNotFoundError:
            size = 0
        if size <= self._offset:  # nothing past what this store has read (what reading finds)
            commits, end, torn = [], self._offset, False
        else:
            commits, end, torn = read_commits(self._manifest, self._offset, starts=starts)
        if torn:  # a crash or failed write while writing the last line: never acknowledged
            with open(lay.manifest, "rb+") as f:
                f.truncate(end)
                os.fsync(f.fileno())
        if commits and not self._roll_forward(commits[-1], verify=first_look):
            # a batch with a segment that exists nowhere: its rename never became durable, so
            # it was never acknowledged; its line goes
            end = starts[-1]
            with open(lay.manifest, "rb+") as f:
                f.truncate(end)
                os.fsync(f.fileno())
            commits.pop()
        self._offset = end
        if commits:
            self._catch_up(commits)
        if first_look:
            self._adopt_orphans()
        if first_look or any(isinstance(c, Compaction) for c in commits):
            # segments a compaction merged, left by a crash before it removed them all
            sweep(lay, self._commits.merged_by_type())
        try:
            leftovers = list(os.scandir(self._tmp_dir))
        except FileNotFoundError:  # an operator may have removed it
            lay.tmp.mkdir(parents=True, exist_ok=True)
            leftovers = []
        for leftover in leftovers:  # segments of batches that never committed
            if leftover.is_file():
                os.unlink(leftover.path)
        return ledger

    def _roll_forward(self, commit: Record, verify: bool = False) -> bool:
        """Move a committed batch's segments into place and make it durable (idempotent): its
        files and their folders fsynced at once, since its writer may have died before its own
        flush (a batch of another process; ours are durable already and never come here).
        False for a batch with a segment that is nowhere, or (`verify`: the first look of a
        store, the only one after a power loss) whose recorded size or crc32 a file does not
        have - a rename that became durable before its data: never acknowledged (its segments
        in place quarantined; see `_sync`) -, or a compaction whose merged file is nowhere (it
        was never in place, so nothing was removed: the segments still hold it)."""
        lay = self.layout
        if isinstance(commit, Compaction) and not (lay.root / commit.file).exists() \
                and not (lay.tmp / _tmp_name(commit.file)).exists():
            return self._merged_still_in_segments(commit)
        where = {rel: lay.root / rel if (lay.root / rel).exists() else lay.tmp / _tmp_name(rel)
                 for rel in commit.files}
        missing = [rel for rel, p in where.items() if not p.exists()]
        if not missing and verify and isinstance(commit, Commit) and commit.sizes:
            missing = [rel for rel, size, crc in zip(commit.files, commit.sizes, commit.crcs,
                                                     strict=True)
                       if not _holds(where[rel], size, crc)]
        if missing:  # a rename or data that never became durable: never acknowledged
            present = [lay.root / rel for rel in commit.files if (lay.root / rel).exists()]
            if present:
                self._quarantine(present, f"batch seq {commit.first}..{commit.last}: "
                                 f"{', '.join(missing)} never became durable whole; never "
                                 "acknowledged")
            return False
        dirs: set[Path] = set()
        for rel in commit.files:
            final = lay.root / rel
            if final.exists():
                dirs.add(final.parent)
                continue
            self._make_type_dir(final.parent)
            durable.rename(lay.tmp / _tmp_name(rel), final)
            dirs.add(final.parent)
        if isinstance(commit, Compaction):  # its file was durable before its line (`compact`)
            return True
        fds: list[int] = []
        try:
            for rel in commit.files:
                fds.append(os.open(lay.root / rel, os.O_RDONLY))
            durable.fsync_commit(fds, sorted(dirs), recovery=True)
        finally:
            for fd in fds:
                os.close(fd)
        return True

    def _merged_still_in_segments(self, c: Compaction) -> bool:
        """False (the compaction's line goes) when the segments it merged hold its events."""
        d = self.layout.type_dir(c.event_type)
        live, _ = contained(e.name for e in os.scandir(d)) if d.is_dir() else ([], [])
        n = sum(pq.ParquetFile(d / name).metadata.num_rows for first, last, name in live
                if c.first <= first and last <= c.last)
        if n != c.events:
            raise StoreCorrupted(
                f"the compaction of {c.event_type} seq {c.first}..{c.last} is committed in "
                f"{self.layout.manifest} but {c.file} exists neither in place nor in "
                f"{self.layout.tmp}, and the segments it merged hold {n} of its {c.events} events")
        return False

    def _adopt_orphans(self) -> None:
        """Segments past the manifest (a power loss kept their rename, not their line): adopt
        whole valid batches in seq order, quarantine everything else."""
        ledger = self._ledger
        assert ledger is not None
        groups: dict[tuple[int, int], list[Path]] = defaultdict(list)
        for d in sorted(self.layout.events.glob("event_type=*")):
            for entry in os.scandir(d):
                m = PART_RE.match(entry.name)
                if m and int(m.group(1)) > ledger.head:
                    groups[(int(m.group(1)), int(m.group(2)))].append(Path(entry.path))
        for (first, last), paths in sorted(groups.items()):
            why = None if first == ledger.head + 1 else f"starts at seq {first}, after {ledger.head}"
            why = why or self._orphan_problem(first, last, paths)
            if why is not None:
                self._quarantine(paths, why)
                continue
            commit = Commit(first, last, tuple(self.layout.relative(p) for p in sorted(paths)))
            self._offset = append_commit(self.layout.manifest, commit)
            self._catch_up([commit])

    def _orphan_problem(self, first: int, last: int, paths: list[Path]) -> str | None:
        """Why these files are not one whole batch the log may take (None: they are)."""
        ledger = self._ledger
        assert ledger is not None
        frames = []
        for p in paths:
            t = p.parent.name.removeprefix("event_type=")
            if t not in EVENT_TYPES:
                return f"{p}: unknown event type {t!r}"
            try:
                # every column decoded (not only the envelope's): a power loss may keep a
                # rename whose data never became durable (`_write`), a file torn anywhere
                tbl = pq.read_table(p, schema=schema_for(t)).select([*_ENV_COLS, "event_type"])
            except (OSError, pa.ArrowException) as err:
                return f"{p}: unreadable or not the schema of {t} ({err})"
            frames.append(pl.from_arrow(tbl))
        df = pl.concat(frames).sort("seq")
        if df["seq"].to_list() != list(range(first, last + 1)):
            return f"seqs are not exactly {first}..{last} (some file of the batch is missing?)"
        if df["event_id"].n_unique() != df.height or any(self._is_duplicate(df["event_id"].to_list())):
            return "an event id is already in the log"
        for (stream,), g in df.group_by(["stream_id"]):
            v = g.sort("seq")["stream_version"].to_list()
            start = ledger.versions.get(stream, 0) + 1
            if v != list(range(start, start + len(v))):
                return f"stream {stream!r}: versions {v[:3]}... do not continue from {start - 1}"
        return None

    def _quarantine(self, paths: list[Path], why: str) -> None:
        q = self.layout.store / "quarantine"
        q.mkdir(exist_ok=True)
        for p in paths:
            os.rename(p, q / f"{_tmp_name(self.layout.relative(p))}.{time.time_ns()}")
        with open(q / "README.txt", "a", encoding="utf-8") as f:
            f.write(f"{', '.join(p.name for p in paths)}: {why}\n")
        durable.fsync_dir(q)
        for d in {p.parent for p in paths}:
            durable.fsync_dir(d)

    def _catch_up(self, commits: list[Record]) -> None:
        ledger = self._ledger
        assert ledger is not None
        since = ledger.head
        batches: list[Commit] = []
        for c in commits:
            if isinstance(c, Compaction):  # no new seq: which file holds them (read below)
                if c.last > ledger.head:
                    raise StoreCorrupted(f"{self.layout.manifest}: the compaction of seq "
                                         f"{c.first}..{c.last} is past seq {ledger.head}")
                self._commits.compact(c)
                continue
            if c.first != ledger.head + 1:
                raise StoreCorrupted(
                    f"{self.layout.manifest}: batch {c.first}..{c.last} follows seq {ledger.head}")
            batches.append(c)
            ledger.head = c.last
        self._commits.add(batches)
        files: dict[str, list[str]] = defaultdict(list)
        for rel in self._commits.live_files_since(since):  # merged files hold older seqs too
            files[_type_of(rel)].append(str(self.root / rel))
        ref_rows = []
        for event_type, paths in files.items():
            extra = ReferenceIndex.fields_needed(event_type)
            t = ds.dataset(paths, format="parquet").to_table(
                columns=_ENV_COLS + list(extra), filter=pc.field("seq") > since)
            df = cast(pl.DataFrame, pl.from_arrow(t))  # (a Table gives a DataFrame)
            self._ids.add(hash_ids(t.column("event_id")), df["seq"].to_numpy())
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
        """Which ids the log holds: a hash hit confirmed against only the segments that hold
        the hit seqs. Keeps the batch's hashes in `_batch_hashes` for the id set once the
        batch is committed."""
        hashes = self._batch_hashes = hash_ids(ids)
        mask = self._ids.maybe_contains(hashes)
        if not mask.any():
            return [False] * len(ids)
        candidates = [i for i, m in zip(ids, mask, strict=True) if m]
        rels = self._commits.files_holding(self._ids.seqs_of(hashes[mask]).tolist())
        paths = [str(self.root / r) for r in rels]
        t = ds.dataset(paths, format="parquet", schema=pa.schema([("event_id", pa.string())])).to_table(
            columns=["event_id"], filter=pc.field("event_id").isin(candidates)
        ) if paths else pa.table({"event_id": pa.array([], pa.string())})
        present = set(t.column("event_id").to_pylist())
        return [i in present for i in ids]

    # ------------------------------------------------------------------ reading

    def visible_head(self) -> int:
        """The last seq a reader sees: every batch up to it has all its files in place (a file
        a later compaction merged counts as in place when the merged file is)."""
        tail: list[Record] = []
        for _ in range(3):  # a compaction may commit and remove the last batch's file meanwhile
            seen, tail = tail, tail_records(self.layout.manifest, 2)
            batches = [c for c in tail if isinstance(c, Commit)]
            if not batches:
                return 0
            last = batches[-1]
            merged = [c for c in tail[tail.index(last) + 1:] if isinstance(c, Compaction)]

            sizes = dict(zip(last.files, last.sizes, strict=True)) if last.sizes else {}

            def in_place(rel: str, last: Commit = last, merged: list[Compaction] = merged,
                         sizes: dict[str, int] = sizes) -> bool:
                return _in_place(self.root / rel, sizes.get(rel)) or any(
                    c.event_type == _type_of(rel) and c.first <= last.first and last.last <= c.last
                    and (self.root / c.file).exists() for c in merged)

            if all(in_place(rel) for rel in last.files):
                return last.last
            if tail == seen:
                break
        return batches[-2].last if len(batches) > 1 else 0

    def files(self, event_type: str | None = None, as_of: int | None = None) -> list[Path]:
        """Committed segment files visible to readers, in seq order. A segment a compaction
        merged, while it is still beside the merged file, is left out (its seq range lies
        inside the merged file's); a listing that ran while a compaction removed segments is
        taken again (`sweep`)."""
        head = self.visible_head()
        limit = head if as_of is None else min(head, as_of)
        types = [event_type] if event_type is not None else sorted(EVENT_TYPES)
        for _ in range(_READ_TRIES):
            before = stamp(self.layout)
            out: list[tuple[int, Path]] = []
            for t in types:
                d = self.layout.type_dir(t)
                try:
                    names = [e.name for e in os.scandir(d)]
                except FileNotFoundError:
                    continue
                out += [(first, d / name) for first, _, name in contained(names)[0]
                        if first <= limit]
            if stamp(self.layout) == before:
                break
        out.sort()
        return [p for _, p in out]

    def head(self) -> int:
        """The last visible seq (0 for an empty log)."""
        return self.visible_head()

    def _scan(self, event_type, stream, as_of, columns=None) -> list[pa.Table]:
        for attempt in range(_READ_TRIES):
            try:
                return self._scan_files(event_type, stream, as_of, columns)
            except FileNotFoundError:  # a compaction removed a file after the listing
                if attempt == _READ_TRIES - 1:
                    raise
        raise AssertionError("unreachable")

    def _scan_files(self, event_type, stream, as_of, columns=None) -> list[pa.Table]:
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

    def close(self) -> None:
        if self._dir_fd is not None:
            os.close(self._dir_fd)
            self._dir_fd = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        fd = getattr(self, "_dir_fd", None)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

