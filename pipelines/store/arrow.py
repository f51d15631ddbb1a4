"""Arrow schemas of the event types (built from `pbd_model.events`' column specs) and the
conversions between envelopes, Arrow tables and `RecordedEvent`s."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from functools import cache
from operator import attrgetter

import numpy as np
import pyarrow as pa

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

__all__ = ["ENVELOPE_SCHEMA", "arrow_type", "events_from_table", "schema_for", "table_for"]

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


def _landmarks(col: list) -> list:
    get = attrgetter(*_LM_FIELDS)
    return [None if v is None else [dict(zip(_LM_FIELDS, get(lm), strict=True)) for lm in v]
            for v in col]


def _timestamps(values: Sequence[datetime]) -> pa.Array:
    """UTC microsecond timestamps; integer arithmetic (pyarrow converts aware datetimes one
    Python call at a time, ~25 us each)."""
    us = [(v - _EPOCH) // _US for v in values]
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
    env = attrgetter("event_id", "stream_id", "occurred_at", "actor_kind", "actor_id", "event")
    cols_env = list(zip(*map(env, envelopes), strict=True)) if n else [()] * 6
    event_ids, stream_ids, occurred, actor_kinds, actor_ids, events = cols_env
    recorded = pa.array(np.full(n, (recorded_at - _EPOCH) // _US, dtype=np.int64)).cast(_TS)
    arrays = [
        pa.array(seqs, pa.int64()),
        pa.array(event_ids, pa.string()),
        pa.array([event_type] * n, pa.string()),
        pa.array(stream_ids, pa.string()),
        pa.array(stream_versions, pa.int64()),
        _timestamps(occurred),
        recorded,
        pa.array([str(k) for k in actor_kinds], pa.string()),
        pa.array(actor_ids, pa.string()),
        pa.array(np.full(n, SCHEMA_VERSION, dtype=np.int64)),
    ]
    names = [c.name for c in cls.columns]
    if names:
        get = attrgetter(*names)
        rows = list(map(get, events))
        cols = list(zip(*rows, strict=True)) if len(names) > 1 else [rows]
        if not rows:
            cols = [[] for _ in names]
        for c, values in zip(cls.columns, cols, strict=True):
            if c.type is ColumnType.LANDMARK_LIST:
                values = _landmarks(list(values))
            arrays.append(pa.array(values, arrow_type(c.type)))
    return pa.Table.from_arrays(arrays, schema=schema_for(event_type))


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
