"""The declarative column spec of the event log: logical column types, the envelope, the version.

`pbd_model` stays free of pyarrow: each event type's columns are described here as plain
(name, logical type) pairs, and `pipelines.store` turns them into Arrow schemas. The on-disk
layout (one Parquet dataset per event type) is described in `pipelines.store.layout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Final

__all__ = [
    "ENVELOPE_COLUMNS",
    "LANDMARK_POSE_FIELDS",
    "SCHEMA_VERSION",
    "Column",
    "ColumnType",
]

SCHEMA_VERSION: Final = 1  # bump when an event type's columns change meaning


class ColumnType(StrEnum):
    """Logical column types; `pipelines.store.arrow` maps each to one Arrow type."""

    STRING = "string"
    FLOAT64 = "float64"
    INT64 = "int64"
    BOOL = "bool"
    TIMESTAMP = "timestamp"  # microseconds, UTC
    STRING_LIST = "list<string>"
    FLOAT64_LIST = "list<float64>"
    # list<struct<landmark_id, dim_x, dim_y, dim_z, x, y, z, qx, qy, qz, qw>>
    LANDMARK_LIST = "list<landmark_pose>"


# The struct fields of one element of a LANDMARK_LIST column, in order.
LANDMARK_POSE_FIELDS: Final = (
    ("landmark_id", ColumnType.STRING),
    ("dim_x", ColumnType.FLOAT64),
    ("dim_y", ColumnType.FLOAT64),
    ("dim_z", ColumnType.FLOAT64),
    ("x", ColumnType.FLOAT64),
    ("y", ColumnType.FLOAT64),
    ("z", ColumnType.FLOAT64),
    ("qx", ColumnType.FLOAT64),
    ("qy", ColumnType.FLOAT64),
    ("qz", ColumnType.FLOAT64),
    ("qw", ColumnType.FLOAT64),
)


@dataclass(frozen=True, slots=True)
class Column:
    """One column of an event type's table: name, logical type, nullability and a one-line doc."""

    name: str
    type: ColumnType
    nullable: bool = False
    doc: str = ""


ENVELOPE_COLUMNS: Final = (
    Column("seq", ColumnType.INT64, doc="global sequence number, gap-free from 1, store-assigned"),
    Column("event_id", ColumnType.STRING, doc="client-chosen unique id; re-appending it is a no-op"),
    Column("event_type", ColumnType.STRING, doc="the type name, e.g. StepRecorded"),
    Column("stream_id", ColumnType.STRING, doc="the aggregate (demo, task, worker, study ...)"),
    Column("stream_version", ColumnType.INT64, doc="1 for a stream's first event, +1 per event"),
    Column("occurred_at", ColumnType.TIMESTAMP, doc="the actor's clock (UTC)"),
    Column("recorded_at", ColumnType.TIMESTAMP, doc="the store's clock at commit (UTC)"),
    Column("actor_kind", ColumnType.STRING, doc="local_user | crowd_worker | robot | system"),
    Column("actor_id", ColumnType.STRING, doc="who acted (user, worker, robot or program id)"),
    Column("schema_version", ColumnType.INT64, doc="SCHEMA_VERSION the event was written with"),
)
