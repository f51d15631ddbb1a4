"""Arrow schemas of the event types (built from `pbd_model.events`' column specs) and the
conversions between envelopes, Arrow tables and `RecordedEvent`s."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from functools import cache
from operator import attrgetter

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pbd_model.events import (
    ENVELOPE_COLUMNS,
    EVENT_TYPES,
    LANDMARK_POSE_FIELDS,
    SCHEMA_VERSION,
    ActorKind,
    ColumnType,
    Envelope,
    Event,
    RecordedEvent,
)

__all__ = [
    "ENVELOPE_SCHEMA",
    "arrow_type",
    "dictionary_columns",
    "events_from_table",
    "schema_for",
    "segment_bytes",
    "table_for",
]

_LANDMARK_STRUCT = pa.struct([(n, pa.string() if t is ColumnType.STRING else pa.float64())
                              for n, t in LANDMARK_POSE_FIELDS])
_TS = pa.timestamp("us", tz="UTC")
_TYPES = {
    ColumnType.STRING: pa.string(),
    ColumnType.FLOAT64: pa.float64(),
    ColumnType.INT64: pa.int64(),
    ColumnType.BOOL: pa.bool_(),
    ColumnType.TIMESTAMP: _TS,
    ColumnType.STRING_LIST: pa.list_(pa.string()),
    ColumnType.FLOAT64_LIST: pa.list_(pa.float64()),
    ColumnType.LANDMARK_LIST: pa.list_(_LANDMARK_STRUCT),
}
_LM_FIELDS = tuple(n for n, _ in LANDMARK_POSE_FIELDS)
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US = timedelta(microseconds=1)
_ENVELOPE_GETTERS = tuple(attrgetter(f) for f in (
    "event_id", "stream_id", "occurred_at", "actor_kind", "actor_id", "event"))


def arrow_type(t: ColumnType) -> pa.DataType:
    """The Arrow type of a logical column type."""
    return _TYPES[t]


ENVELOPE_SCHEMA = pa.schema([pa.field(c.name, arrow_type(c.type), nullable=c.nullable)
                             for c in ENVELOPE_COLUMNS])


@cache
def schema_for(event_type: str) -> pa.Schema:
    """Envelope columns then the type's payload columns."""
    cls = EVENT_TYPES[event_type]
    payload = [pa.field(c.name, arrow_type(c.type), nullable=c.nullable) for c in cls.columns]
    return pa.schema(list(ENVELOPE_SCHEMA) + payload)


@cache
def dictionary_columns(event_type: str) -> tuple[str, ...]:
    """The columns Parquet-dictionary-encoded when a segment is written: strings that repeat.

    The envelope's `event_type`, `stream_id`, `actor_kind`, `actor_id`, and the payload's string
    columns that are closed words (a `Literal`) or references to ids created elsewhere
    (`demo_id` in `StepRecorded`, `study_id`, ...). Ids an event creates, `event_id` and free
    text stay plain: they are (nearly) unique per row, where building a dictionary only costs.
    Measured on a 10,000-event `StepRecorded` segment: 7.2 -> 4.8 ms to write, 123 -> 61 KiB.
    """
    cls = EVENT_TYPES[event_type]
    specs = {s.name: s for s in cls._specs}
    referenced = {f for _, fields in cls.references for f in fields}
    created = {fields[-1] for _, fields in cls.creates}  # (demo_id, step_id) creates the step
    payload = [c.name for c in cls.columns if c.type is ColumnType.STRING
               and (specs[c.name].choices is not None or (c.name in referenced - created))]
    return ("event_type", "stream_id", "actor_kind", "actor_id", *payload)


@cache
def _row_type(event_type: str) -> pa.StructType:
    """The struct of one row of `schema_for(event_type)` (the small-batch conversion)."""
    return pa.struct(list(schema_for(event_type)))


_SMALL_BATCH = 8  # events; up to this, rows go to Arrow as one struct array (fewer calls)
_SMALL_SEGMENT = 64  # rows; up to this a segment is written plain (see `segment_bytes`)


def segment_bytes(event_type: str, table: pa.Table) -> bytes:
    """One segment's Parquet file, in memory.

    A segment of more than `_SMALL_SEGMENT` rows is zstd-compressed with the type's dictionary
    columns (`dictionary_columns`); a smaller one (a single web edit, most appends of a live
    study) is written plain: compressing a few rows saves nothing (a one-row
    `QuestionnaireAnswered` file: 4,545 bytes with zstd and dictionaries, 4,206 without) and
    costs ~0.5 ms of CPU per file (1.5 -> 1.0 ms), a third of a one-event commit. Readers
    see no difference (Parquet records the encoding per column chunk), and compaction
    rewrites small segments compressed (`compact`). Statistics are written either way.
    """
    sink = pa.BufferOutputStream()
    if table.num_rows <= _SMALL_SEGMENT:
        pq.write_table(table, sink, compression="none", use_dictionary=False)
    else:
        # use_dictionary takes a bool or the columns (pyarrow's signature is unannotated)
        pq.write_table(table, sink, compression="zstd", compression_level=1,
                       use_dictionary=list(dictionary_columns(event_type)))  # type: ignore[arg-type]
    return sink.getvalue().to_pybytes()


def _landmarks(col: list) -> list:
    get = attrgetter(*_LM_FIELDS)
    return [None if v is None else [dict(zip(_LM_FIELDS, get(lm), strict=True)) for lm in v]
            for v in col]


def _timestamps(values: Sequence[datetime]) -> pa.Array:
    """UTC microsecond timestamps; integer arithmetic (pyarrow converts aware datetimes one
    Python call at a time, ~25 us each), once per run of the same datetime object (a batch
    built with one clock reading: 3 -> 0.7 ms per 10,000 events)."""
    us = []
    prev, prev_us = None, 0
    for v in values:
        if v is not prev:
            prev, prev_us = v, (v - _EPOCH) // _US
        us.append(prev_us)
    return pa.array(us, pa.int64()).cast(_TS)


def table_for(
    event_type: str,
    envelopes: Sequence[Envelope],
    seqs: Sequence[int],
    stream_versions: Sequence[int],
    recorded_at: datetime,
) -> pa.Table:
    """One type's rows of a batch as a table with `schema_for(event_type)`."""
    cls = EVENT_TYPES[event_type]
    n = len(envelopes)
    if n <= _SMALL_BATCH:
        return _small_table_for(event_type, envelopes, seqs, stream_versions, recorded_at)
    # one C-level attribute pass per column (faster than rows of tuples, then transposed)
    event_ids, stream_ids, occurred, actor_kinds, actor_ids, events = (
        list(map(g, envelopes)) for g in _ENVELOPE_GETTERS)
    recorded = pa.array(np.full(n, (recorded_at - _EPOCH) // _US, dtype=np.int64)).cast(_TS)
    arrays = [
        pa.array(np.arange(seqs.start, seqs.stop, dtype=np.int64) if isinstance(seqs, range)
                 else seqs, pa.int64()),
        pa.array(event_ids, pa.string()),
        pa.array([event_type] * n, pa.string()),
        pa.array(stream_ids, pa.string()),
        pa.array(stream_versions, pa.int64()),
        _timestamps(occurred),
        recorded,
        pa.array(actor_kinds, pa.string()),  # ActorKind is a StrEnum: its values are str
        pa.array(actor_ids, pa.string()),
        pa.array(np.full(n, SCHEMA_VERSION, dtype=np.int64)),
    ]
    for c in cls.columns:
        values = list(map(attrgetter(c.name), events))
        if c.type is ColumnType.LANDMARK_LIST:
            values = _landmarks(values)
        arrays.append(pa.array(values, arrow_type(c.type)))
    return pa.Table.from_arrays(arrays, schema=schema_for(event_type))


def _small_table_for(event_type: str, envelopes: Sequence[Envelope], seqs: Sequence[int],
                     stream_versions: Sequence[int], recorded_at: datetime) -> pa.Table:
    """`table_for` of a few events: rows of Python values converted by one `pa.array` call
    (17 column conversions cost ~0.4 ms of CPU for a one-event batch; this ~0.1 ms). Aware
    datetimes convert to the same UTC microseconds as `_timestamps`' integer arithmetic
    (a datetime holds whole microseconds); `tests/pipelines/test_store.py` checks both paths
    give equal tables for every event type."""
    cls = EVENT_TYPES[event_type]
    names = [c.name for c in cls.columns]
    landmark = {c.name for c in cls.columns if c.type is ColumnType.LANDMARK_LIST}
    rows = []
    for env, seq, version in zip(envelopes, seqs, stream_versions, strict=True):
        ev = env.event
        row = {"seq": seq, "event_id": env.event_id, "event_type": event_type,
               "stream_id": env.stream_id, "stream_version": version,
               "occurred_at": env.occurred_at, "recorded_at": recorded_at,
               "actor_kind": env.actor_kind, "actor_id": env.actor_id,
               "schema_version": SCHEMA_VERSION}
        for name in names:
            row[name] = getattr(ev, name)
        for name in landmark:
            row[name] = _landmarks([row[name]])[0]
        rows.append(row)
    batch = pa.RecordBatch.from_struct_array(pa.array(rows, type=_row_type(event_type)))
    return pa.Table.from_batches([batch], schema=schema_for(event_type))


def _event_from_row(cls: type[Event], row: dict) -> Event:
    return cls(**{c.name: row[c.name] for c in cls.columns})


def events_from_table(table: pa.Table) -> list[RecordedEvent]:
    """Decode rows (of one or several types, envelope + payload columns) into RecordedEvents."""
    out = []
    for row in table.to_pylist():
        cls = EVENT_TYPES[row["event_type"]]
        out.append(RecordedEvent(
            seq=row["seq"], event_id=row["event_id"], stream_id=row["stream_id"],
            stream_version=row["stream_version"], occurred_at=row["occurred_at"],
            recorded_at=row["recorded_at"], actor_kind=ActorKind(row["actor_kind"]),
            actor_id=row["actor_id"], schema_version=row["schema_version"],
            event=_event_from_row(cls, row),
        ))
    return out
