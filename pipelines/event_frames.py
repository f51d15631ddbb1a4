"""One event type's rows as a polars DataFrame, read through the store, without Dagster.

`EventStoreResource.events` (the Dagster resource, `pipelines.resources`) and `pbd replay`
(`EventLogReader`, which must not pay for importing Dagster) read events here: one reader.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import polars as pl

from pipelines.store.location import S3Location, parse_location

if TYPE_CHECKING:
    from pipelines.store.log import Store
    from pipelines.store.objectlog import ObjectStore

__all__ = ["EVENTS_DIR", "EventLogReader", "empty_event_frame", "read_events"]

EVENTS_DIR = "events"  # under the data directory (DESIGN.md: one dataset per event type)


def _polars_dtype(column_type: str) -> pl.DataType:
    from pbd_model.events.schema import LANDMARK_POSE_FIELDS

    scalar = {
        "string": pl.String(),
        "float64": pl.Float64(),
        "int64": pl.Int64(),
        "bool": pl.Boolean(),
        "timestamp": pl.Datetime("us", "UTC"),
        "list<string>": pl.List(pl.String()),
        "list<float64>": pl.List(pl.Float64()),
    }
    if column_type in scalar:
        return scalar[column_type]
    fields = [pl.Field(name, _polars_dtype(str(t))) for name, t in LANDMARK_POSE_FIELDS]
    return pl.List(pl.Struct(fields))


def empty_event_frame(view: str) -> pl.DataFrame:
    """A 0-row frame with the envelope and payload columns of the event type named `view`."""
    from pbd_model.events.base import event_type_named
    from pbd_model.events.schema import ENVELOPE_COLUMNS

    cls = event_type_named(view)
    cols = [*ENVELOPE_COLUMNS, *cls.columns]
    return pl.DataFrame(schema={c.name: _polars_dtype(str(c.type)) for c in cols})


def has_events(root: Path | S3Location) -> bool:
    """Whether the data directory `root` holds an event log."""
    return (root / EVENTS_DIR).is_dir()


def read_events(store: Store | ObjectStore | None, view: str, *, as_of: int | None = None) -> pl.DataFrame:
    """Rows of one event type (CamelCase or snake_case name) of an open store (None: a data
    directory without events), envelope and payload columns, in `seq` order; `as_of` keeps seq
    <= as_of (time travel). A type without events gives a 0-row frame with the type's columns."""
    from pbd_model.events.base import event_type_named

    cls = event_type_named(view)
    if store is None:
        return empty_event_frame(view)
    return cast(pl.DataFrame, pl.from_arrow(store.read_table(cls.event_type, as_of=as_of)))


class EventLogReader:
    """The event log of a data directory, opened once for many reads (what `pbd replay` uses
    where the asset has `EventStoreResource`): `root`, `events(view)`; `close()` or `with`."""

    def __init__(self, data_dir: str | os.PathLike[str] | S3Location) -> None:
        self.root: Path | S3Location = (
            data_dir if isinstance(data_dir, S3Location) else parse_location(data_dir)
        )
        self._store: Any = None
        self._opened = False

    def _open(self) -> Store | ObjectStore | None:
        if not self._opened:
            from pipelines.store.opening import open_store

            self._store = open_store(self.root) if has_events(self.root) else None
            self._opened = True
        return self._store

    def events(self, view: str, *, as_of: int | None = None) -> pl.DataFrame:
        """As `EventStoreResource.events`."""
        return read_events(self._open(), view, as_of=as_of)

    def close(self) -> None:
        if self._store is not None:
            self._store.close()
        self._store, self._opened = None, False

    def __enter__(self) -> EventLogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
