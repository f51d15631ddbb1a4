"""Component columns for `send_columns` built straight in Arrow: the same data (and the same
Arrow types and descriptors, taken from rerun itself once per field) as rerun's archetype
`columns(...)` builds, without its per-call Python conversion, which was most of a
recording's CPU (issue 11: ~0.09 s of Python per file, 468 files in the 2014 study).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from numpy.typing import NDArray

__all__ = ["arrow_column", "per_row", "rgba32", "strings", "strips", "vectors"]

# A valid one-instance value per field, to ask rerun for the field's descriptor and type.
_SAMPLES: dict[str, Any] = {
    "positions": np.zeros((1, 3), np.float32),
    "origins": np.zeros((1, 3), np.float32),
    "vectors": np.zeros((1, 3), np.float32),
    "translation": np.zeros((1, 3), np.float32),
    "quaternion": np.array([[0.0, 0.0, 0.0, 1.0]], np.float32),
    "colors": np.zeros((1, 4), np.uint8),
    "parent_frame": ["a"],
    "child_frame": ["a"],
    "strips": [np.zeros((2, 3), np.float32)],
    "radii": np.zeros(1, np.float32),
    "labels": ["a"],
    "show_labels": [True],
    "names": ["a"],
    "text": ["a"],
    "media_type": ["text/markdown"],
    "scalars": np.zeros(1, np.float64),
}


class _Partitioned(rr.ComponentColumn):
    """A component column already partitioned into rows (an Arrow list array of the field's
    type): what `send_columns` reads of a `ComponentColumn` (its descriptor and Arrow array),
    built in one step instead of through rerun's conversion and partitioning."""

    def __init__(self, descriptor: Any, array: pa.Array) -> None:  # (no super: nothing to convert)
        self.descriptor = descriptor
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


@functools.cache
def _spec(archetype: type, field: str) -> tuple[Any, pa.DataType]:
    """Descriptor and Arrow type of `archetype`'s `field`, from rerun's own `columns`."""
    (column,) = list(archetype.columns(**{field: _SAMPLES[field]}))  # type: ignore[attr-defined]
    return column.component_descriptor(), column.component_batch.as_arrow_array().type


def _typed(values: pa.Array, arrow_type: pa.DataType) -> pa.Array:
    """`values` as `arrow_type` (rerun's types mark list items non-null): nested lists re-tagged
    without a copy where they can be, else cast."""
    if values.type == arrow_type:
        return values
    fixed, listed = pa.types.is_fixed_size_list, pa.types.is_list
    if values.offset == 0 and fixed(arrow_type) and fixed(values.type):
        return pa.FixedSizeListArray.from_arrays(
            _typed(values.values, arrow_type.value_type), type=arrow_type
        )
    if values.offset == 0 and listed(arrow_type) and listed(values.type):
        return pa.ListArray.from_arrays(
            values.offsets, _typed(values.values, arrow_type.value_type), type=arrow_type
        )
    return values.cast(arrow_type)


def arrow_column(
    archetype: type, field: str, values: pa.Array, lengths: Sequence[int] | NDArray | None = None
) -> rr.ComponentColumn:
    """`archetype.columns(field=...)` (partitioned into rows of `lengths` instances; None: one
    instance a row) from an Arrow array of the field's values."""
    descriptor, arrow_type = _spec(archetype, field)
    values = _typed(values, arrow_type)
    if lengths is None:
        offsets = np.arange(len(values) + 1, dtype=np.int32)
    else:
        offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
        np.cumsum(lengths, out=offsets[1:])
    if offsets[-1] != len(values):
        raise ValueError(f"{field}: rows of {int(offsets[-1])} instances in all, {len(values)} given")
    return _Partitioned(descriptor, pa.ListArray.from_arrays(pa.array(offsets), values))


def per_row(archetype: type, field: str, value: Any, rows: int) -> rr.ComponentColumn:
    """One value of `archetype`'s `field` on each of `rows` rows (a style: a radius, a colour),
    in the rows' own chunk. A static row would cost a chunk of its own, ~0.8 kB of a file for
    a few bytes of data (rerun frames every chunk with its schema).

    Built once per (archetype, field, value, rows) and process: the styles are constants and
    the row counts repeat, and a column is immutable (its Arrow array is only read by
    `send_columns`), so recordings share it (~5 ms of Python per file before)."""
    return _per_row(archetype, field, value, int(rows))


@functools.lru_cache(maxsize=4096, typed=True)
def _per_row(archetype: type, field: str, value: Any, rows: int) -> rr.ComponentColumn:
    _, arrow_type = _spec(archetype, field)
    if field == "colors":
        value = int(rgba32(np.asarray(value))[0].as_py())
    return arrow_column(archetype, field, pa.array([value] * rows, type=arrow_type))


@functools.cache
def _vector_type(k: int) -> pa.DataType:
    return pa.list_(pa.field("item", pa.float32(), nullable=False), k)  # rerun's VecN / quaternion


def vectors(values: NDArray) -> pa.Array:
    """(N, k) numbers as Arrow fixed-size lists of k float32 (positions, vectors, quaternions)."""
    v = np.ascontiguousarray(values, dtype=np.float32)
    k = v.shape[-1]
    return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), type=_vector_type(k))


def rgba32(colours: NDArray) -> pa.Array:
    """(N, 4) uint8 RGBA as rerun's packed uint32 colours (0xRRGGBBAA)."""
    c = np.asarray(colours, dtype=np.uint32).reshape(-1, 4)
    return pa.array((c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3], type=pa.uint32())


def strings(values: Sequence[str]) -> pa.Array:
    return pa.array(list(values), type=pa.string())


def strips(points: NDArray) -> pa.Array:
    """M line strips of k points each ((M, k, 3) [m]) as Arrow lists of float32 triples (30x
    faster than `LineStrips3D.columns`' per-strip conversion)."""
    m, k, _ = points.shape
    flat = vectors(np.asarray(points).reshape(-1, 3))
    return pa.ListArray.from_arrays(pa.array(np.arange(0, (m + 1) * k, k, dtype=np.int32)), flat)
