"""The recordings' Arrow-built component columns equal rerun's own `Archetype.columns(...)`."""

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from dashboards.recordings import columns as C


def _same(ours: rr.ComponentColumn, theirs: rr.ComponentColumn) -> None:
    assert ours.component_descriptor() == theirs.component_descriptor()
    a, b = ours.as_arrow_array(), theirs.as_arrow_array()
    assert a.to_pylist() == b.to_pylist()
    assert a.type.value_type == b.type.value_type


@pytest.mark.parametrize(
    ("archetype", "field", "value", "rows"),
    [
        (rr.Points3D, "radii", 0.012, 3),
        (rr.Points3D, "show_labels", True, 2),
        (rr.SeriesLines, "names", "unreachable steps", 4),
        (rr.TextDocument, "media_type", "text/markdown", 5),
    ],
)
def test_per_row_equals_reruns_columns_and_is_shared(archetype, field, value, rows) -> None:
    ours = C.per_row(archetype, field, value, rows)
    (theirs,) = archetype.columns(**{field: [value] * rows})
    _same(ours, theirs)
    # built once: the same (immutable) column for the same style and row count, not for others
    assert C.per_row(archetype, field, value, rows) is ours
    assert C.per_row(archetype, field, value, rows + 1) is not ours
    assert len(C.per_row(archetype, field, value, rows + 1).as_arrow_array()) == rows + 1


def test_per_row_keeps_true_and_one_apart() -> None:
    """`True == 1` in Python: the cache must not hand a bool column to a numeric field."""
    radii = C.per_row(rr.Points3D, "radii", 1, 2)
    labels = C.per_row(rr.Points3D, "show_labels", True, 2)
    assert radii.as_arrow_array().to_pylist() == [[1.0], [1.0]]
    assert labels.as_arrow_array().to_pylist() == [[True], [True]]


def test_text_and_scalars_columns_equal_reruns() -> None:
    docs = ["# a", "b ▶ c"]
    _same(C.arrow_column(rr.TextDocument, "text", C.strings(docs)),
          next(iter(rr.TextDocument.columns(text=docs))))
    values = np.array([0.0, 1.0, 3.0])
    _same(C.arrow_column(rr.Scalars, "scalars", pa.array(values)),
          next(iter(rr.Scalars.columns(scalars=values))))
