"""Reading a recording back with rerun's own reader (`rerun.chunk.RrdReader`, the catalog extra).

Used by the tests and by `pbd replay` to say what a file holds: entity paths, the values of
each timeline, and the rows of one component. Reads the whole file into memory (recordings are
a few megabytes).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import rerun as rr
from rerun.error_utils import RerunWarning

__all__ = ["RecordingContents", "read_recording"]

_START_TIME = "RecordingInfo:start_time"  # the wall-clock time of the write: not content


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
        values: set[Any] = set()  # Arrow values (ints, timedeltas)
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
        out: list[tuple[Any, list[Any]]] = []  # Arrow values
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

    def content(self) -> dict[tuple[str, str], object]:
        """What the recording shows, independent of how the writer cut it into chunks.

        (entity, component) -> the static value, or the sorted (timeline values, value) rows.
        Left out: rerun's own columns (row ids, ...) and the recording's start time, which differ
        between two writes of one scene. Two recordings of one scene, written at different times
        or under different load (the batcher cuts chunks on a timer), have equal contents; their
        byte sizes differ by the compressed random ids.
        """
        static: dict[tuple[str, str], object] = {}
        temporal: dict[tuple[str, str], list[tuple[tuple[object, ...], object]]] = {}
        for c in self.chunks:
            batch = _plain(c.to_record_batch())
            times = [batch.column(t).to_pylist() for t in c.timeline_names]
            for name in batch.schema.names:
                if name.startswith("rerun.") or name in c.timeline_names or name == _START_TIME:
                    continue
                values = batch.column(name).to_pylist()
                if c.is_static:
                    static[(c.entity_path, name)] = values[-1]
                else:
                    stamps = zip(*times, strict=True) if times else iter([()] * len(values))
                    temporal.setdefault((c.entity_path, name), []).extend(
                        (tuple(t), v) for t, v in zip(stamps, values, strict=True))
        out: dict[tuple[str, str], object] = dict(static)
        for key, rows in temporal.items():
            out[key] = sorted(rows, key=lambda r: repr(r))
        return out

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


def _reader(path: Path) -> rr.chunk.RrdReader:
    with warnings.catch_warnings():
        # The builder writes no footer (a manifest for random access, ~half of a small file's
        # bytes); the reader then scans the whole file, which is what it does here anyway.
        warnings.filterwarnings("ignore", message="RRD file has no footer", category=RerunWarning)
        return rr.chunk.RrdReader(path)


def read_recording(path: str | Path) -> RecordingContents:
    """Read the first recording store of `path` (blueprints are skipped)."""
    path = Path(path)
    return RecordingContents(path, tuple(_reader(path).stream().to_chunks()))


def _plain(batch: pa.RecordBatch) -> pa.RecordBatch:
    """`batch` with timestamp and duration columns as int64 (their nanoseconds): pyarrow turns
    a nanosecond timestamp into a Python value only through pandas, which is not a dependency."""
    cols = [c.cast(pa.int64()) if pa.types.is_timestamp(c.type) or pa.types.is_duration(c.type) else c
            for c in batch.columns]
    return pa.RecordBatch.from_arrays(cols, names=batch.schema.names)


def read_blueprint(path: str | Path) -> list[tuple[str, dict[str, object]]]:
    """(entity, row) of every blueprint row in `path` (views, containers, eye controls ...)."""
    path = Path(path)
    (blueprint,) = _reader(path).blueprints()
    out = []
    for chunk in _reader(path).stream(store=blueprint).to_chunks():
        for row in _plain(chunk.to_record_batch()).to_pylist():
            out.append((chunk.entity_path, {k: v for k, v in row.items() if not k.startswith("rerun.")}))
    return out
