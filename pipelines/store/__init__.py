"""The event store: an append-only Parquet log under a data directory, and its DuckDB views.

- `Store(path)`: the durable log (see `log` for the commit protocol); `MemoryStore()`: the same
  API in memory, for tests.
- `append(events, expected_version=...) -> AppendResult` (unpacks as `first_seq, last_seq`),
  `read(event_type=None, stream=None, as_of=None) -> list[RecordedEvent]`, `head()`,
  `version(stream_id)`; `Store.read_table(event_type)` gives Arrow.
- `connect(path)`: an in-memory DuckDB connection with read-only views over the files
  (`events`, one per event type in snake_case, one per derived table).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pbd_model.lazy import lazy_exports

# Names are imported on first use (PEP 562), so a light submodule (`pipelines.store.location`,
# imported by `pbd --help` through `pipelines.paths`) does not pull in pyarrow and DuckDB.
_WHERE = {
    "ENVELOPE_SCHEMA": "arrow", "arrow_type": "arrow", "schema_for": "arrow",
    "connect": "catalog", "view_names": "catalog",
    "EventValidationError": "errors", "StoreCorrupted": "errors", "StreamVersionConflict": "errors",
    "Layout": "layout", "AppendResult": "ledger", "ExpectedVersion": "ledger",
    "Store": "log", "CommittedAppend": "memory", "MemoryStore": "memory",
}

if TYPE_CHECKING:
    from pipelines.store.arrow import ENVELOPE_SCHEMA, arrow_type, schema_for
    from pipelines.store.catalog import connect, view_names
    from pipelines.store.errors import EventValidationError, StoreCorrupted, StreamVersionConflict
    from pipelines.store.layout import Layout
    from pipelines.store.ledger import AppendResult, ExpectedVersion
    from pipelines.store.log import Store
    from pipelines.store.memory import CommittedAppend, MemoryStore


__all__ = [
    "ENVELOPE_SCHEMA",
    "AppendResult",
    "CommittedAppend",
    "EventValidationError",
    "ExpectedVersion",
    "Layout",
    "MemoryStore",
    "Store",
    "StoreCorrupted",
    "StreamVersionConflict",
    "arrow_type",
    "connect",
    "schema_for",
    "view_names",
]

__getattr__, __dir__ = lazy_exports(
    __name__, globals(), __all__, {name: f"{__name__}.{mod}" for name, mod in _WHERE.items()})
