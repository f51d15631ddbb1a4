"""The readers' methods every event store has in the same form, over its own `_scan`: the
local store (`log.Store`) and the object store (`objectlog.ObjectStore`) differ only in how
they find and open the committed files of a read."""

from __future__ import annotations

from collections.abc import Iterable

import pyarrow as pa
import pyarrow.compute as pc

from pbd_model.events import EVENT_TYPES, RecordedEvent
from pipelines.store.arrow import events_from_table, schema_for

__all__ = ["ScanReads"]


def _canonical(event_type: str) -> str:
    """`event_type` as the log names it (a known type, or raises naming the unknown one)."""
    if event_type in EVENT_TYPES:
        return event_type
    from pbd_model.events import event_type_named

    return event_type_named(event_type).event_type


class ScanReads:
    """`read`, `read_table`, `version`, `iter_batches` over `_scan(event_type, stream, as_of,
    columns)`: the tables (of one type each) of the visible committed rows up to `as_of` (seq
    <= the visible head), of one type and one stream when given, with only `columns`."""

    def _scan(self, event_type: str | None, stream: str | None, as_of: int | None,
              columns: list[str] | None = None) -> list[pa.Table]:
        raise NotImplementedError

    def read_table(self, event_type: str, *, stream: str | None = None, as_of: int | None = None) -> pa.Table:
        """One type's rows (envelope + payload columns) as an Arrow table, in seq order."""
        event_type = _canonical(event_type)
        tables = self._scan(event_type, stream, as_of)
        if not tables:
            return schema_for(event_type).empty_table()
        return pa.concat_tables(tables).sort_by("seq")

    def read(
        self, event_type: str | None = None, stream: str | None = None, as_of: int | None = None
    ) -> list[RecordedEvent]:
        """Events in seq order, optionally of one type, one stream, up to seq `as_of`."""
        if event_type is not None:
            event_type = _canonical(event_type)
        out: list[RecordedEvent] = []
        for tbl in self._scan(event_type, stream, as_of):
            out.extend(events_from_table(tbl))
        out.sort(key=lambda r: r.seq)
        return out

    def version(self, stream_id: str) -> int:
        """A stream's current version (0 when it has no event), as of the visible head."""
        tables = self._scan(None, stream_id, None, ["stream_version"])
        # pc.max exists at run time only (pyarrow.compute makes its functions on import)
        return max((pc.max(t.column("stream_version")).as_py() for t in tables), default=0)  # type: ignore[attr-defined]

    def iter_batches(self, as_of: int | None = None) -> Iterable[RecordedEvent]:
        """Every event up to `as_of`, in seq order (for folding into projections)."""
        return iter(self.read(as_of=as_of))
