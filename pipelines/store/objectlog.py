"""The event log on an object store (`s3://bucket/prefix`): the local store's guarantees
without a lock or a rename, from one primitive - a conditional put (`If-None-Match: *`).

Keys under the prefix (the same tree as a local data directory, `layout`):
```
events/event_type=<Type>/part-<first seq>-<last seq>-<token>.parquet   data objects
store/commits/<n, 20 digits>.json                                      commit records 1, 2, ...
derived/, reports/, recordings/                                        as on a local disk
```

The protocol (the Delta Lake log's, with a total order of events on top), per append:
1. sync: read the records this writer has not read yet (a listing of `store/commits/` the
   first time; after that only when a claim was lost or a refusal needs the current log: GETs
   of n+1, n+2, ... until one is missing) and catch up (ids, stream versions, references from
   the envelope columns of their data objects);
2. plan the batch against that state (duplicates skipped, expected versions, references; the
   same `Ledger` as the local store) - a problem raises before anything is written, but only
   on a view just read (a stale view may not know a stream version or an id another writer
   committed: it reads the new records and plans again first);
3. write the batch's data objects, one per event type, under names nobody else chooses
   (`token`: 64 random bits), each one PUT: an object is whole or absent;
4. claim commit n+1 (n: the last record read) with a PUT of its record under `If-None-Match: *`:
   the server stores it only if no record n+1 exists. Success is the commit point and the
   acknowledgement. 412 Precondition Failed means another writer committed n+1 first: delete our
   data objects, go to 1 and plan again (ids, versions and references re-checked against the
   winner's batch; seqs re-assigned), up to `timeout_s`.

Why it is safe: records are numbered without gaps (n+1 is only claimed by a writer that read
n) and a record is never replaced (the conditional put), so the records are one total order of
batches; each batch's seqs start after its predecessor's last (the plan is made on a state that
includes every earlier record, else its claim of n+1 would have failed: so a stale view costs a
lost race, never a wrong commit), so seqs are gap-free and
increasing; a batch's ids and expected versions were checked against exactly the batches before
it. Readers use only the objects a record names, and a record is written after its objects, so
a batch is visible whole or not at all; a writer killed at any instant leaves either no record
(its objects are orphans no reader looks at) or a record whose objects all exist. An append
that returned is committed; one that raised `ObjectStoreError` or `StoreUnavailable` before its
claim wrote nothing visible. What a crash can leave: orphan data objects (harmless, never read;
`objectsweep.sweep_orphans`, `pbd events sweep`, removes them).

Needs an S3 (or compatible server) that decides `If-None-Match: *` on PutObject atomically:
AWS S3 since 2024-08, MinIO, moto's server (see `locals3` for the test server).
"""

from __future__ import annotations

import bisect
import contextlib
import io
import json
import os
import threading
import time
import uuid
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pbd_model.events import Envelope, Event, RecordedEvent, ReferenceIndex
from pipelines.store.arrow import events_from_table, schema_for, segment_bytes, table_for
from pipelines.store.errors import (
    EventValidationError,
    StoreBusy,
    StoreCorrupted,
    StreamVersionConflict,
)
from pipelines.store.ids import HashedIdSet, hash_ids
from pipelines.store.ledger import AppendResult, ExpectedVersion, Ledger, as_envelopes, utc_now
from pipelines.store.location import ObjectStoreError, S3Location, describe_failure
from pipelines.store.manifest import Commit, CommitIndex
from pipelines.store.reads import ScanReads

__all__ = ["COMMITS_PREFIX", "DEFAULT_TIMEOUT_S", "MAX_CLAIM_DELAY_S", "PROBES_PREFIX", "ObjectStore"]

COMMITS_PREFIX = "store/commits/"
PROBES_PREFIX = "store/probes/"  # write probes (`probe_write`), deleted at once
# [s] how long an append keeps losing commit races before StoreBusy. Optimistic concurrency has
# no fairness: a writer much slower than the others (a starved CPU) can lose many races in a
# row while the log makes progress; 60 s was too short for 4 writers on a loaded 2-core machine.
DEFAULT_TIMEOUT_S = 300.0
# [s] a batch whose first data object was written longer ago than this (a stalled writer) is
# not claimed but planned again: `objectsweep` may remove unnamed objects older than its grace
# period (default 3600 s, ten times this) that lie past the head
MAX_CLAIM_DELAY_S = 360.0
_ENV_COLS = ["seq", "event_id", "stream_id", "stream_version"]
_READ_THREADS = 8  # parallel GETs of data objects
_PROBE_MAX = 8  # records fetched one GET at a time before a listing is cheaper


def _record_key(n: int) -> str:
    return f"{COMMITS_PREFIX}{n:020d}.json"


def _data_name(event_type: str, first: int, last: int, token: str) -> str:
    return f"events/event_type={event_type}/part-{first:012d}-{last:012d}-{token}.parquet"


def _type_of(rel: str) -> str:
    return rel.split("/")[1].removeprefix("event_type=")


def _by_type(plan) -> Iterable[tuple[str, list, list[int], list[int]]]:
    groups: dict[str, list[int]] = defaultdict(list)
    for j, e in enumerate(plan.envelopes):
        groups[e.event.event_type].append(j)
    for t, idx in groups.items():
        yield (t, [plan.envelopes[j] for j in idx], [plan.first_seq + j for j in idx],
               [plan.stream_versions[j] for j in idx])


def _frame(table: pa.Table) -> pl.DataFrame:
    """`pl.from_arrow` of a Table (always a DataFrame; its signature also admits a Series)."""
    df = pl.from_arrow(table)
    assert isinstance(df, pl.DataFrame)
    return df


class _Lost(Exception):
    """Another writer claimed the commit number first."""


class ObjectStore(ScanReads):
    """The event log of one `s3://bucket/prefix` data directory (the `Store` API).

    Args:
        location: where (`pipelines.store.location.parse_location`).
        clock: the store's clock for `recorded_at`.
        timeout_s: how long an append retries lost commit races before `StoreBusy`.
    """

    def __init__(self, location: S3Location, *, clock: Callable[[], datetime] = utc_now,
                 timeout_s: float = DEFAULT_TIMEOUT_S):
        self.location = location
        self._clock = clock
        self._timeout_s = timeout_s
        self._mutex = threading.Lock()
        self._records: list[Commit] = []  # every record read, in order (record n at n-1)
        self.lost_races = 0  # commit claims other writers won (for benchmarks)
        self._listed = False
        self._reset_ledger()

    def _reset_ledger(self) -> None:
        self._ledger = Ledger()
        self._ids = HashedIdSet()
        self._index = CommitIndex()
        self._caught_up = 0  # records folded into the ledger
        self._batch_hashes = hash_ids([])

    @property
    def root(self) -> S3Location:
        return self.location

    def __repr__(self) -> str:
        return f"ObjectStore({self.location.url!r})"

    # ------------------------------------------------------------------ S3 calls

    def _call(self, doing: str, fn, *args, **kwargs):
        from botocore import exceptions as bx

        try:
            return fn(*args, **kwargs)
        except (bx.BotoCoreError, bx.ClientError) as err:
            raise describe_failure(self.location, err, doing) from None

    def _get(self, rel: str) -> bytes:
        loc = self.location
        body = self._call("read", loc.client.get_object, Bucket=loc.bucket, Key=loc.key(rel))
        return body["Body"].read()

    def _put(self, rel: str, data: bytes) -> None:
        loc = self.location
        self._call("write to", loc.client.put_object, Bucket=loc.bucket, Key=loc.key(rel), Body=data)

    def _put_new(self, rel: str, data: bytes) -> bool:
        """PUT under `If-None-Match: *`; False when the key exists (412)."""
        from botocore import exceptions as bx

        loc = self.location
        try:
            loc.client.put_object(Bucket=loc.bucket, Key=loc.key(rel), Body=data, IfNoneMatch="*")
            return True
        except bx.ClientError as err:
            status = err.response.get("ResponseMetadata", {}).get("HTTPStatusCode")
            code = err.response.get("Error", {}).get("Code")
            if status == 412 or code == "PreconditionFailed":
                return False
            if status == 409 or code == "ConditionalRequestConflict":  # a racing put: re-check
                return False
            raise describe_failure(loc, err, "write to") from None
        except bx.BotoCoreError as err:
            raise describe_failure(loc, err, "write to") from None

    def _delete(self, rels: Sequence[str]) -> None:
        """Best effort (orphans are harmless): remove our data objects of a lost claim."""
        loc = self.location
        for rel in rels:
            with contextlib.suppress(Exception):  # an orphan left behind is never read
                loc.client.delete_object(Bucket=loc.bucket, Key=loc.key(rel))

    def _list(self, prefix: str, start_after: str | None = None) -> list[str]:
        """Keys (relative) under `prefix`, in key order."""
        loc = self.location
        paginator = loc.client.get_paginator("list_objects_v2")
        kwargs = {"Bucket": loc.bucket, "Prefix": loc.key(prefix)}
        if start_after:
            kwargs["StartAfter"] = loc.key(start_after)
        out: list[str] = []
        from botocore import exceptions as bx

        try:
            for page in paginator.paginate(**kwargs):
                out += [loc.rel(o["Key"]) for o in page.get("Contents", [])]
        except (bx.BotoCoreError, bx.ClientError) as err:
            raise describe_failure(loc, err, "list") from None
        return out

    # ------------------------------------------------------------------ records

    def _refresh(self) -> None:
        """Read every commit record after the last one read (in order, no gaps): a listing the
        first time, then GETs of record n+1, n+2, ... until one is missing (a GET is cheaper
        than a listing, and after a lost race only a few records are new)."""
        if self._records or self._listed:
            for _ in range(_PROBE_MAX):
                n = len(self._records) + 1
                data = self._get_if_exists(_record_key(n))
                if data is None:
                    return
                self._records.append(self._parse_record(n, data))
        self._listed = True
        after = _record_key(len(self._records)) if self._records else None
        for rel in self._list(COMMITS_PREFIX, after):
            name = rel.removeprefix(COMMITS_PREFIX).removesuffix(".json")
            if not name.isdigit() or len(name) != 20:
                continue  # not a record of this protocol
            n = int(name)
            if n != len(self._records) + 1:
                raise StoreCorrupted(f"{self.location.url}: commit record {n} follows record "
                                     f"{len(self._records)} (a record was deleted?)")
            self._records.append(self._parse_record(n, self._get(rel)))

    def _get_if_exists(self, rel: str) -> bytes | None:
        from botocore import exceptions as bx

        loc = self.location
        try:
            return loc.client.get_object(Bucket=loc.bucket, Key=loc.key(rel))["Body"].read()
        except bx.ClientError as err:
            if err.response.get("Error", {}).get("Code") in ("NoSuchKey", "404"):
                return None
            raise describe_failure(loc, err, "read") from None
        except bx.BotoCoreError as err:
            raise describe_failure(loc, err, "read") from None

    def _parse_record(self, n: int, data: bytes) -> Commit:
        head = self._records[-1].last if self._records else 0
        try:
            d = json.loads(data)
            c = Commit(int(d["first"]), int(d["last"]), tuple(str(f) for f in d["files"]))
            ok = d["commit"] == n and c.first == head + 1 and c.last >= c.first and c.files
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            raise StoreCorrupted(f"{self.location.uri(_record_key(n))} is not a valid commit "
                                 f"record following seq {head}")
        return c

    def _read_objects(self, rels: list[str], read: Callable[[str, bytes], pa.Table]
                      ) -> list[pa.Table]:
        if len(rels) <= 1:
            return [read(r, self._get(r)) for r in rels]
        with ThreadPoolExecutor(min(_READ_THREADS, len(rels))) as pool:
            return list(pool.map(lambda r: read(r, self._get(r)), rels))

    def _catch_up(self) -> None:
        """Fold the records read but not yet in the ledger (ids, versions, references)."""
        ledger = self._ledger
        new = self._records[self._caught_up:]
        if not new:
            return
        rels = [rel for c in new for rel in c.files]

        def read(rel: str, data: bytes) -> pa.Table:
            t = _type_of(rel)
            cols = _ENV_COLS + list(ReferenceIndex.fields_needed(t))
            return pq.read_table(io.BytesIO(data), columns=cols, schema=schema_for(t))

        tables = dict(zip(rels, self._read_objects(rels, read), strict=True))
        ref_rows = []
        for c in new:
            for rel in c.files:
                df = _frame(tables[rel])
                self._ids.add(hash_ids(df["event_id"]), df["seq"].to_numpy())
                top = df.group_by("stream_id").agg(pl.col("stream_version").max())
                for s, v in top.iter_rows():
                    if v > ledger.versions.get(s, 0):
                        ledger.versions[s] = v
                extra = ReferenceIndex.fields_needed(_type_of(rel))
                if extra:
                    ref_rows += [(r["seq"], _type_of(rel), r)
                                 for r in df.select(["seq", *extra]).iter_rows(named=True)]
            ledger.head = c.last
        ref_rows.sort(key=lambda r: r[0])
        ledger.refs.add_rows((t, r) for _, t, r in ref_rows)
        self._index.add(new)
        self._caught_up = len(self._records)

    def _is_duplicate(self, ids: list[str]) -> list[bool]:
        hashes = self._batch_hashes = hash_ids(ids)
        mask = self._ids.maybe_contains(hashes)
        if not mask.any():
            return [False] * len(ids)
        candidates = [i for i, m in zip(ids, mask, strict=True) if m]
        rels = self._index.files_holding(self._ids.seqs_of(hashes[mask]).tolist())
        tables = self._read_objects(rels, lambda r, b: pq.read_table(
            io.BytesIO(b), columns=["event_id"], filters=pc.field("event_id").isin(candidates)))
        present = {i for t in tables for i in t.column("event_id").to_pylist()}
        return [i in present for i in ids]

    # ------------------------------------------------------------------ writing

    def append(self, items: Sequence[Envelope | Event], expected_version: ExpectedVersion = None,
               *, labels: Sequence[str] | None = None) -> AppendResult:
        """Append a batch atomically (see the module docstring for the protocol).

        Raises:
            EventValidationError, StreamVersionConflict: as `Store.append` (nothing written).
            ObjectStoreError: the bucket cannot be reached or written (nothing visible written).
            StoreBusy: other writers won every commit race for `timeout_s`.
            StoreCorrupted: a commit record is missing or malformed.
        """
        envelopes = as_envelopes(items, self._clock)
        deadline = time.monotonic() + self._timeout_s
        losses = 0
        with self._mutex:
            fresh = False
            if not self._listed:
                self._refresh()
                fresh = True
            while True:
                self._catch_up()
                try:
                    plan = self._ledger.plan(envelopes, expected_version, self._is_duplicate,
                                             labels)
                except (EventValidationError, StreamVersionConflict):
                    if fresh:
                        raise
                    # the view may be behind (a stream version or an id another writer has
                    # committed since): decide on the current log
                    self._refresh()
                    fresh = True
                    continue
                if not plan.envelopes:
                    return AppendResult(None, None, 0, plan.duplicates)
                try:
                    commit = self._write(plan, len(self._records) + 1)
                except _Lost:
                    losses += 1
                    self.lost_races += 1
                    if time.monotonic() >= deadline:
                        raise StoreBusy(
                            f"{self.location.url}: lost {losses} commit races to other writers in "
                            f"{self._timeout_s:g} s; nothing was written (retry later)") from None
                    # randomized backoff, so that two losers do not collide again at once
                    time.sleep(min(0.002 * 2 ** min(losses, 6), 0.1) * np.random.random())
                    self._refresh()
                    fresh = True
                    continue
                self._records.append(commit)
                self._ledger.commit(plan)
                self._index.add([commit])
                self._caught_up = len(self._records)
                hashes = self._batch_hashes
                if plan.duplicates:
                    hashes = hash_ids([e.event_id for e in plan.envelopes])
                self._ids.add(hashes, np.arange(plan.first_seq, plan.last_seq + 1, dtype=np.int64))
                return AppendResult(plan.first_seq, plan.last_seq, len(plan.envelopes),
                                    plan.duplicates)

    def _write(self, plan, n: int) -> Commit:
        """Steps 3-4: the data objects, then the claim of record `n`."""
        first, last = plan.first_seq, plan.last_seq
        recorded_at = self._clock()
        token = uuid.uuid4().hex[:16]
        written: list[str] = []
        record = b""
        started = time.monotonic()
        try:
            for event_type, envelopes, seqs, versions in _by_type(plan):
                table = table_for(event_type, envelopes, seqs, versions, recorded_at)
                data = segment_bytes(event_type, table)
                rel = _data_name(event_type, first, last, token)
                # a plain PUT: the name is ours alone (64 random bits), and a PUT that botocore
                # retries after a lost response must not fail on its own first attempt
                written.append(rel)
                self._put(rel, data)
            record = json.dumps({"commit": n, "first": first, "last": last, "files": written,
                                 "events": len(plan.envelopes), "writer": token,
                                 "recorded_at": recorded_at.isoformat()},
                                separators=(",", ":")).encode()
        except BaseException:
            self._delete(written)  # no claim was sent: these objects are ours alone
            raise
        commit = Commit(first, last, tuple(written))
        if time.monotonic() - started > MAX_CLAIM_DELAY_S:  # stalled: a sweep may take them
            self._delete(written)
            raise _Lost
        try:
            claimed = self._put_new(_record_key(n), record)
        except ObjectStoreError as err:
            # the claim's outcome is unknown (it may have landed, or land later): keep the data
            # objects, so that the batch is whole whichever way it went
            if self._record_is(n, record):
                return commit
            raise ObjectStoreError(
                f"{err}. Batch seq {first}..{last} was not acknowledged; its commit record may "
                "still appear (whole, never torn): re-append the same event ids, which is a "
                "no-op for those already committed") from None
        if claimed or self._record_is(n, record):  # 412 after a retried put of our own record
            return commit
        self._delete(written)  # record n is another writer's: ours can never be committed
        raise _Lost

    def _record_is(self, n: int, record: bytes) -> bool:
        """Whether commit record `n` exists and is exactly `record` (ours)."""
        from botocore import exceptions as bx

        loc = self.location
        try:
            got = loc.client.get_object(Bucket=loc.bucket, Key=loc.key(_record_key(n)))
            return got["Body"].read() == record
        except (bx.BotoCoreError, bx.ClientError):
            return False

    # ------------------------------------------------------------------ reading

    def _visible(self, as_of: int | None) -> tuple[list[Commit], int]:
        with self._mutex:
            self._refresh()
            records = list(self._records)
        head = records[-1].last if records else 0
        return records, head if as_of is None else min(head, int(as_of))

    def head(self) -> int:
        return self._visible(None)[1]

    visible_head = head

    def files(self, event_type: str | None = None, as_of: int | None = None) -> list[str]:
        """Relative keys of the committed data objects visible to readers, in seq order."""
        records, limit = self._visible(as_of)
        return [rel for c in records if c.first <= limit for rel in c.files
                if event_type is None or _type_of(rel) == event_type]

    def _scan(self, event_type, stream, as_of, columns=None) -> list[pa.Table]:
        records, limit = self._visible(as_of)
        rels = [rel for c in records if c.first <= limit for rel in c.files
                if event_type is None or _type_of(rel) == event_type]
        flt = pc.field("seq") <= limit
        if stream is not None:
            flt = flt & (pc.field("stream_id") == stream)

        def read(rel: str, data: bytes) -> pa.Table:
            return pq.read_table(io.BytesIO(data), schema=schema_for(_type_of(rel)),
                                 columns=columns, filters=flt)

        return [t for t in self._read_objects(rels, read) if t.num_rows]

    def read_after(self, after: int, upto: int | None = None) -> list[RecordedEvent]:
        """The events with `after` < seq <= `upto` (default: the head), in seq order; only the
        data objects of the records holding them are read (a server following what other
        servers append to the log reads just the new batches)."""
        records, limit = self._visible(upto)
        start = bisect.bisect_right(records, after, key=lambda c: c.last)
        rels = [rel for c in records[start:] if c.first <= limit for rel in c.files]
        flt = (pc.field("seq") > after) & (pc.field("seq") <= limit)
        tables = self._read_objects(rels, lambda rel, data: pq.read_table(
            io.BytesIO(data), schema=schema_for(_type_of(rel)), filters=flt))
        out = [e for t in tables if t.num_rows for e in events_from_table(t)]
        out.sort(key=lambda r: r.seq)
        return out

    def event_counts_since(self, seq: int) -> dict[str, int]:
        """{event_type: events with seq > `seq`} over the committed objects."""
        out: dict[str, int] = {}
        for t in self._scan(None, None, None, ["seq", "event_type"]):
            t = t.filter(pc.field("seq") > seq)
            for name, n in _frame(t).group_by("event_type").len().iter_rows():
                out[name] = out.get(name, 0) + n
        return out

    def envelopes(self) -> pa.Table:
        """seq and event_id of every committed event (for the log's checks)."""
        tables = self._scan(None, None, None, ["seq", "event_id"])
        if not tables:
            return pa.table({"seq": pa.array([], pa.int64()), "event_id": pa.array([], pa.string())})
        return pa.concat_tables(tables)

    def records(self) -> list[Commit]:
        """Every commit record, in order (for checks and benchmarks)."""
        return self._visible(None)[0]

    def check_writable(self) -> None:
        """Fail early with a clear `ObjectStoreError` when the bucket cannot be listed
        (unreachable endpoint, missing credentials, no such bucket, access denied)."""
        self._list(COMMITS_PREFIX, None)

    def probe_write(self) -> None:
        """Fail early with a clear `ObjectStoreError` when the bucket refuses a write (a server
        should not start on a log it cannot append to): one small object under `store/probes/`
        is written and deleted (a probe a failed delete leaves is no part of the log; `sweep`
        removes it)."""
        self.check_writable()
        rel = f"{PROBES_PREFIX}{uuid.uuid4().hex}"
        self._put(rel, b"probe\n")
        self._delete([rel])

    def close(self) -> None:
        pass

    def __enter__(self) -> ObjectStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def environ_summary() -> str:
    """The AWS variables in effect (no secrets), for messages and benchmark headers."""
    keys = ("AWS_ENDPOINT_URL_S3", "AWS_ENDPOINT_URL", "AWS_REGION", "AWS_DEFAULT_REGION",
            "AWS_PROFILE")
    return ", ".join(f"{k}={os.environ[k]}" for k in keys if os.environ.get(k)) or "AWS defaults"
