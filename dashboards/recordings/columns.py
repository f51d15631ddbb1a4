"""Component columns for `send_columns` built straight in Arrow: the same data (and the same
Arrow types and descriptors, taken from rerun itself once per field) as rerun's archetype
`columns(...)` builds, without its per-call Python conversion, which was most of a
recording's CPU (issue 11: ~0.09 s of Python per file, 468 files in the 2014 study).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from numpy.typing import NDArray

__all__ = ["arrow_column", "rgba32", "strings", "strips", "vectors"]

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
}


@dataclass(frozen=True, slots=True)
class _ArrowBatch:
    """A component batch already in Arrow (rerun's ComponentBatchLike protocol)."""

    descriptor: object
    array: pa.Array

    def as_arrow_array(self) -> pa.Array:
        return self.array

    def component_descriptor(self) -> object:
        return self.descriptor


@functools.cache
def _spec(archetype: type, field: str) -> tuple[Any, pa.DataType]:
    """Descriptor and Arrow type of `archetype`'s `field`, from rerun's own `columns`."""
    (column,) = list(archetype.columns(**{field: _SAMPLES[field]}))  # type: ignore[attr-defined]
    return column.component_descriptor(), column.component_batch.as_arrow_array().type


def arrow_column(
    archetype: type, field: str, values: pa.Array, lengths: Sequence[int] | NDArray | None = None
) -> rr.ComponentColumn:
    """`archetype.columns(field=...)` (partitioned into rows of `lengths` instances; None: one
    instance a row) from an Arrow array of the field's values."""
    descriptor, arrow_type = _spec(archetype, field)
    if values.type != arrow_type:
        values = values.cast(arrow_type)
    return rr.ComponentColumn(descriptor, _ArrowBatch(descriptor, values), lengths=lengths)


def vectors(values: NDArray) -> pa.Array:
    """(N, k) numbers as Arrow fixed-size lists of k float32 (positions, vectors, quaternions)."""
    v = np.ascontiguousarray(values, dtype=np.float32)
    k = v.shape[-1]
    return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), type=pa.float32()), k)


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
