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
