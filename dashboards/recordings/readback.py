"""Reading a recording back with rerun's own reader (`rerun.chunk.RrdReader`, the catalog extra).

Used by the tests and by `pbd replay` to say what a file holds: entity paths, the values of
each timeline, and the rows of one component. Reads the whole file into memory (recordings are
a few megabytes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import rerun as rr

__all__ = ["RecordingContents", "read_recording"]


@dataclass(frozen=True, slots=True)
class RecordingContents:
    """The chunks of one `.rrd` recording store, with small queries over them."""

    path: Path
    chunks: tuple[rr.chunk.Chunk, ...]

    def entity_paths(self) -> frozenset[str]:
        return frozenset(c.entity_path for c in self.chunks)

    def timelines(self) -> frozenset[str]:
        return frozenset(t for c in self.chunks for t in c.timeline_names)

    def timeline_values(self, timeline: str) -> list[object]:
        """Sorted distinct values of `timeline` over every chunk (ints; timedeltas for durations)."""
        values: set[object] = set()
        for c in self.chunks:
            if timeline in c.timeline_names:
                values.update(c.to_record_batch().column(timeline).to_pylist())
        return sorted(values)

    def static(self, entity: str, component: str) -> list[object] | None:
        """The static value (a list of instances) of `entity`'s `component`, or None."""
        for c in self.chunks:
            if c.entity_path == entity and c.is_static:
                batch = c.to_record_batch()
                if component in batch.schema.names:
                    return batch.column(component).to_pylist()[-1]
        return None

    def rows(self, entity: str, component: str, timeline: str) -> list[tuple[object, list[object]]]:
        """(time, instances) rows of `entity`'s `component` logged on `timeline`, sorted by time."""
        out: list[tuple[object, list[object]]] = []
        for c in self.chunks:
            if c.entity_path != entity or c.is_static or timeline not in c.timeline_names:
                continue
            batch = c.to_record_batch()
            if component not in batch.schema.names:
                continue
            out.extend(
                zip(batch.column(timeline).to_pylist(), batch.column(component).to_pylist(), strict=True)
            )
        return sorted(out, key=lambda r: r[0])

    def property(self, name: str) -> dict[str, object]:
        """The recording property `name` (sent with `send_property`) as field -> value."""
        entity = f"/__properties/{name}"
        out: dict[str, object] = {}
        for c in self.chunks:
            if c.entity_path == entity:
                batch = c.to_record_batch()
                for field_name in batch.schema.names:
                    if not field_name.startswith("rerun."):
                        value = batch.column(field_name).to_pylist()[-1]
                        out[field_name] = value[0] if isinstance(value, list) and len(value) == 1 else value
        return out


def read_recording(path: str | Path) -> RecordingContents:
    """Read the first recording store of `path` (blueprints are skipped)."""
    path = Path(path)
    reader = rr.chunk.RrdReader(path)
    return RecordingContents(path, tuple(reader.stream().to_chunks()))
