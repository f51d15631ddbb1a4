"""docs/events.md, generated from the registered types so the docs cannot drift from the code."""

from __future__ import annotations

import inspect

from pbd_model.events.base import EVENT_TYPES
from pbd_model.events.schema import ENVELOPE_COLUMNS, SCHEMA_VERSION

__all__ = ["render_markdown"]

_HEADER = """# Event types

Generated from `pbd_model/events` (a test checks it is current); regenerate with
`python -c "import pbd_model.events as e; print(e.render_markdown(), end='')" > docs/events.md`.
Schema version {version}.

Every event is one row of its type's Parquet dataset `data/events/event_type=<Type>/` and of
the SQL view named in snake_case (`pbd sql "SELECT * FROM step_recorded"`); the `events` view
has the envelope columns of every event. Poses are `x, y, z` [m] and `qx, qy, qz, qw` (unit
quaternion, scalar last) columns; ids are strings. List-valued payloads are Arrow list columns:
`list<string>` (step ids), `list<float64>` (joint angles [rad]) and `list<landmark_pose>`
(a list of structs `landmark_id, dim_x, dim_y, dim_z, x, y, z, qx, qy, qz, qw`). In DuckDB:
`SELECT scenario_id, lm.* FROM (SELECT scenario_id, unnest(landmarks) AS lm FROM scenario_sampled)`.

The same names are the keys of the JSON lines of `pbd events append|log`.

## Using the log

```sh
pbd events append --data data --batch 10000 study.jsonl   # prints "committed <first> <last>" per batch
pbd events log --data data --type StepRecorded --stream demo-1 --as-of 1200 > part.jsonl
pbd sql --data data "SELECT event_type, count(*) FROM events GROUP BY 1"
pbd sql --data data --format csv "SELECT * FROM step_recorded WHERE demo_id = ?" --param demo-1
```

```python
from pipelines.store import Store, MemoryStore      # MemoryStore: same API, for tests
from pbd_model.events import Envelope, StepMoved, ActorKind
store = Store("data")
first, last = store.append([Envelope(StepMoved(...), "ev-1", occurred_at, ActorKind.CROWD_WORKER, "w-7")],
                           expected_version={"demo-1": 12})  # optional optimistic concurrency
store.read(event_type="StepMoved", stream="demo-1", as_of=last)   # -> [RecordedEvent]
from pbd_model.projection import project
project(store.read(as_of=last)).demonstration("demo-1")            # -> pbd_model.action.Demonstration
```

Rules (decisions the issue left open):
- `event_id` is chosen by the client; appending an id that is already in the log is a no-op
  (reported as a duplicate, `skipped N duplicate events`); the same id twice in one batch is an
  error. A bare event (no envelope) gets a uuid4 id, the store's clock and actor `system/pbd`.
- `stream_id` defaults to the type's stream field (shown per type below). `stream_version`
  is 1 for a stream's first event. `expected_version` (per envelope / JSON line, or per append
  as an int for a single-stream batch or a mapping stream -> version) is the version the
  stream must have before the event; 0 means "the stream must not exist". A mismatch refuses
  the whole batch: `stream 'demo-1': expected version 12, current version 14`.
- References are checked at append (the type's stream field and the `*_id` fields it names,
  listed in `pbd_model/events/references.py`): a referenced id must exist earlier in the log or
  the batch; a created id must be new (a scene may be observed again); steps are per
  demonstration, a demonstration with a parent starts with the parent's steps.
- Frames: `previous` is bound by the projection to the step then preceding it on the same arm
  (the 2014 PR2 "previous target"), `step` names the step (`frame_step_id`) as the domain's
  `FrameRef.step`. Duplicates, deletes and reorders fold exactly as `pbd_model.adaptation`.
- `seq`, `stream_version` and `recorded_at` are output-only: the store assigns them; in JSON
  input they are ignored (so `pbd events log` output appends as is).
- Timestamps are timezone-aware ISO 8601 in JSON (`2014-02-28T13:46:06Z`), stored in UTC [us].
- On disk: `data/events/event_type=<Type>/part-<first seq>-<last seq>.parquet` (immutable, one
  file per type per batch), `data/store/` (lock, manifest, temporaries; outside the glob root).
  A returned append is durable (fsync, atomic rename, directory fsync); an append that fails
  (full disk, read-only directory, I/O error) writes nothing of its batch and says so (exit 1).
  One writer at a time: a flock on the data directory itself (deleting `store/lock` changes
  nothing); a second writer waits up to 60 s, then fails naming the holder's pid. See
  `pipelines/store/log.py` for the commit protocol and crash recovery. Readers see whole batches
  only (`pbd sql`, `Store.read`); a raw `read_parquet('data/events/**/*.parquet',
  hive_partitioning = true, union_by_name = true)` also works but may, for a moment, show part of
  a batch that is being committed.

### An append's commit: one flush wait

What is fsynced before an append returns (its acknowledgement): **every segment file of the
batch (its data and its inode) and every folder it was renamed into**, all issued at once
(`durable.fsync_commit`, one thread per file: the file system commits them in one journal
transaction, so the append waits for about one disk flush, whatever the number of event types).
The manifest line and `store/tmp/` are not fsynced, as before. The steps, in order
(`durable.APPEND_STEPS`):

1. `segment_write`: each type's segment written completely to `store/tmp/` (not fsynced yet;
   `durable.START_WRITEBACK` would start its writeback at once, `sync_file_range`, a hint meant
   to put its block allocation in the renames' journal transaction; off by default: under 50
   concurrent crowd writers it made the commit wait ~4x longer, as the call blocks while the
   device's queue is busy);
2. `manifest_write`: the batch's line appended to `store/manifest.log`, now with each file's
   size and crc32 (`"sizes"`, `"crc32"`; older lines without them read as before);
3. `rename`: each segment linked into `events/event_type=<T>/` (a new name: never replacing);
4. `segment_fsync` + `dir_fsync`: the one flush wait (the commit point) - then the return.

Until this session the segments were fsynced before step 2 and the folders after step 3: two
flush waits per append. The set fsynced before the acknowledgement is the same, so an
acknowledged append is exactly as durable as before. What changes is the order in which things
may reach the disk *before* the acknowledgement: a power loss during step 4 may keep a rename
(and the line) whose segment's data did not reach the disk - on ext4 with delayed allocation an
empty or short file, on another file system possibly the right size with wrong bytes. Such a
batch was never acknowledged, and is only ever the last one (each append returns only after its
flush, under the writers' lock, so the batch before it is durable whole). Why that is safe:

- a reader (`Store.read`, `pbd sql`) sees the last batch only when each of its files has its
  recorded size (`visible_head`), so an empty or short segment is never read;
- the first writer after a restart (a new `Store`'s first append: the only one that can follow a
  power loss) reads the last batch's files and checks their sizes and crc32; a mismatch drops
  the batch whole, as a missing file did before: its line is truncated, its files in place go
  to `store/quarantine/` (with the reason in its `README.txt`), so seq stays gap-free and the
  retry appends it once; segments past the manifest (a rename kept, its line not) are adopted
  only when every column of every file decodes and the seqs, ids and versions continue the log;
- a writer killed (SIGKILL) after its renames and before its flush leaves a whole batch that may
  not be durable: the next writer fsyncs that batch's files and folders (`recovery_fsync`; ~0.2
  ms when they are clean) before planning its own, so no acknowledged batch ever follows a batch
  that is not durable.

Kill trials (`tests/pipelines/test_store_multitype_crash.py`): a three-type append SIGKILLed
before each step of each file and inside the concurrent fsyncs: whole or absent, the retry
commits it once, no gap, `store/tmp/` empty. The power loss the one flush allows is simulated
by emptying, shortening or zeroing a committed segment
(`tests/pipelines/test_store_faults.py`): dropped whole and retried once. `pbd bench store`
times two-type appends with one flush wait, two, serial fsyncs, and one flush wait with the
early writeback, in turn in one run (`durable.ONE_FLUSH`, `durable.CONCURRENT_FSYNCS`,
`durable.START_WRITEBACK`).

## Compaction (`pbd events compact`)

Every append writes one file per event type it touches, so a log of small appends becomes
folders of many tiny files. `pbd events compact [--type T ...] [--max-mb 64]` merges each
type's consecutive segments into files of up to 64 MiB of input each (one pass; a second pass
merges the merged files further) and prints, per type, files and bytes before -> after and the
seconds taken. Seqs, event ids, payload values and seq order do not change; a column added to a
type after a segment was written is stored as null in the merged file (what every reader
already read there). `pipelines/store/compact.py` states the protocol; in short, holding the
writers' lock for one merged file at a time (appends wait for it as for another writer, up to
60 s; between merged files they go ahead):
1. the run's rows are written, in seq order, to one file in `store/tmp/` (fsynced) and read
   back: exactly the run's seqs;
2. the compaction record is appended to `store/manifest.log` and fsynced:
   `{"compact": "<Type>", "first": F, "last": L, "events": n}` - the type's segments whose seq
   ranges lie in F..L now live in `event_type=<Type>/part-F-L.parquet`;
3. that file is renamed into its folder and the folder fsynced: the commit point;
4. `store/compacted` is replaced, then the merged segments are removed.
A failure before the commit point (full disk, read-only directory, I/O error, short write)
rolls back: the data directory is as it was, exit 1 with `nothing was changed`. After a kill,
the next writer (or compaction) finishes a recorded compaction (or drops its record when the
merged file is nowhere: then no segment was removed) and removes merged segments a crash left.
The store's readers (`Store.read`, `pbd sql`, `--as-of`, the duplicate-id check of an append)
never see an event missing or twice: a segment whose seq range lies inside another file's is
skipped, a listing that ran while merged segments were removed (the stamp `store/compacted`
changed) is taken again, and a file removed after the listing makes the read list again.
A `pipelines.store.connect` connection (what `pbd sql` queries) takes its file list when it
opens: a query on a connection opened before a compaction removed one of its files fails
naming the file (never a wrong answer); `pbd sql` opens one per query.
A plain glob over `events/**/*.parquet` sees whatever files exist: between step 3 and the end
of step 4 (milliseconds; after a kill there, until the next writer or compaction) it sees the
merged file and some segments it replaced, so some events twice; a glob reading files it listed
before step 4 may find one gone. Run plain tools when no compaction runs, or read through
`pbd sql`. `tests/pipelines/test_store_compact*.py` and `pbd bench store --only compact` check
all of this (30 and 100 kill -9 trials at random instants, a kill before each step, ENOSPC and
short writes at each step, readers and appends running during a compaction). The local store
only: an `s3://` data directory is refused (exit 2). Like the rest of the local store it needs a
POSIX file system with `flock` and atomic `rename`.

## On an object store (`--data s3://bucket/prefix`)

Every command that takes `--data` (and `$PBD_DATA`, and the Dagster resources) also takes an
S3 URL: the events, the derived tables, the report and the recordings are then objects under
the prefix, in the same tree as on a disk. The endpoint and credentials come from the standard
AWS environment: `AWS_ENDPOINT_URL_S3` or `AWS_ENDPOINT_URL` (an S3-compatible server such as
MinIO; unset: AWS itself), `AWS_ACCESS_KEY_ID` / `AWS_SECRET_ACCESS_KEY` / `AWS_SESSION_TOKEN`
or `AWS_PROFILE`, `AWS_REGION` (default `us-east-1`); `PBD_S3_MAX_ATTEMPTS` (default 3) and
`PBD_S3_CONNECT_TIMEOUT_S` (default 5) bound the retries. A malformed URL, an unreachable
endpoint, missing credentials or a bucket that refuses a read or a write is exit 2 with a
message naming the URL; nothing of the batch becomes visible. Dagster's instance stays local
(`$DAGSTER_HOME`, default `~/.cache/pbd/dagster/<bucket>/<prefix>`). `pbd sql` reads the
committed objects into Arrow tables in memory (DuckDB's httpfs extension is not used) and is
read-only as on a disk.

```sh
export AWS_ENDPOINT_URL=http://127.0.0.1:9000 AWS_ACCESS_KEY_ID=... AWS_SECRET_ACCESS_KEY=...
pbd import crowd-pbd-2014 --data s3://study-bucket/2014 ../shared/datasets/crowd-pbd-2014
pbd materialize --data s3://study-bucket/2014
pbd sql --data s3://study-bucket/2014 "SELECT * FROM coverage"
```

There is no lock and no rename on an object store; several processes on several hosts that
share nothing but the bucket append safely through one primitive, the conditional put
(`If-None-Match: *`: the server stores the object only if its key does not exist, atomically),
as the Delta Lake log does (`pipelines/store/objectlog.py`):

- Keys: `events/event_type=<T>/part-<first>-<last>-<token>.parquet` (data objects; `token`: 64
  random bits) and `store/commits/<n>.json` (commit records n = 1, 2, ..., 20 digits: the
  batch's seq range and the data objects it consists of).
- An append: (1) reads the records after the last one it knows (listing once, then GETs of n+1,
  n+2 ... until one is missing) and folds them into its view (ids, stream versions, references);
  (2) plans the batch on that view with the same rules as the local store (duplicates skipped,
  expected versions, references); (3) PUTs one data object per event type; (4) claims record
  n+1 with a conditional PUT. Its success is the commit point and the acknowledgement. 412 means
  another writer committed n+1 first: the loser deletes its data objects, reads the new
  records, plans again (its ids, expected versions and references re-checked against the
  winner's batch, its seqs re-assigned) and retries at the next number, for up to 300 s
  (then `StoreBusy`, exit 1: optimistic concurrency has no fairness, and a writer much slower
  than the others can lose many races in a row while the log makes progress). A refusal (a
  conflicting expected version, a bad reference) is only raised on a view just read from the
  bucket, never on a stale one.
- Why it is safe. Records form one total order: n+1 is only claimed by a writer that read n,
  and a record is never replaced, so there is no gap and no fork. A batch's plan was made on
  every record before its own (else its claim would have failed), so its first seq is one
  past its predecessor's last (gap-free, increasing), and its ids and expected versions were
  checked against exactly the batches before it (no id twice, versions as promised). Readers
  read only the objects a record names, and a writer puts the record after all its objects,
  so a batch is visible whole or not at all. A writer killed at any instant leaves either no
  record (its objects are orphans no reader opens; `pbd events sweep` removes them, below) or
  a record whose objects all exist. An append that returned is committed; one that failed
  before its claim wrote nothing visible; one whose claim's outcome is unknown (a timeout)
  keeps its objects and says so: the batch then is either whole or absent, and re-appending the
  same event ids is a no-op for what is committed. A raw `read_parquet` over the bucket may
  also see orphans: read through `pbd sql`, `Store.read` or the commit records.
- Needs a server that decides `If-None-Match: *` on PutObject atomically: AWS S3 (since 2024),
  MinIO, moto's server mode (the tests start one on 127.0.0.1, `pipelines/store/locals3.py`,
  which serializes conditional requests because moto checks then stores in two steps).
  Measured (4 writer processes x 10,000 events, 100 kill -9 trials): `pbd bench store-s3`.
- Orphans (`pbd events sweep --data s3://... [--grace 3600] [--dry-run]`,
  `pipelines/store/objectsweep.py`). An unnamed data object whose first seq F is at most the
  head can never be committed: its writer planned it after seq F-1, so the only record it could
  claim is the one starting at F, which exists, names other objects and is never replaced. Those
  go at once. One past the head may belong to a batch in flight: it goes only when older than
  the grace period by the server's clock (LastModified against the listing's Date), and a
  writer never claims a batch whose first object it wrote more than 360 s before (it deletes
  them and plans again), so only a writer stopped for longer than the grace between that check
  and its claim request could lose a batch to a sweep: choose the grace far above any stall.
  The records are read again before deleting; records and named objects are never touched.
- Several `pbd serve` processes on several hosts may serve one study from one bucket
  (`pbd serve --data s3://...`): each folds, before every request, the records the others
  committed (one GET of the next record), and before applying its own batch the batches that
  landed before it, so every server's read models are the log's. The admin token's hash is the
  object `web/admin_token.sha256`, created by a conditional put (one token for all servers). A
  server checks at start that it can list and write the bucket (exit 2 naming the URL).

## Envelope (every view)

| column | type | meaning |
| --- | --- | --- |
"""


def render_markdown() -> str:
    """The markdown of docs/events.md."""
    out = [_HEADER.replace("{version}", str(SCHEMA_VERSION))]
    out += [f"| `{c.name}` | {c.type} | {c.doc.replace('|', '/')} |\n" for c in ENVELOPE_COLUMNS]
    for name in sorted(EVENT_TYPES):
        cls = EVENT_TYPES[name]
        summary = inspect.cleandoc(cls.__doc__ or "").replace("\n", " ")
        out.append(f"\n## {name} (view `{cls.view_name}`, stream `{cls.stream_field}`)\n\n{summary}\n\n")
        refs = [f"{'creates' if i < len(cls.creates) else 'references'} {kind} "
                f"`{', '.join(fields)}`"
                for i, (kind, fields) in enumerate((*cls.creates, *cls.references))]
        if refs:
            out.append("Ids: " + "; ".join(refs) + " (a null optional reference is not checked).\n\n")
        out.append("| column | type | meaning |\n| --- | --- | --- |\n")
        for c in cls.columns:
            t = f"{c.type}{' (nullable)' if c.nullable else ''}"
            out.append(f"| `{c.name}` | {t} | {c.doc.replace('|', '/')} |\n")
    return "".join(out)
