"""docs/events.md, generated from the registered types so the docs cannot drift from the code."""

from __future__ import annotations

import inspect

from pbd_model.events.base import EVENT_TYPES
from pbd_model.events.schema import ENVELOPE_COLUMNS, SCHEMA_VERSION

__all__ = ["render_markdown"]

_HEADER = """# Event types

Generated from `pbd_model/events` (a test checks it is current); regenerate with
`python -c "import pbd_model.events as e; print(e.render_markdown(), end='')" > docs/events.md`.
Schema version {version}.

Every event is one row of its type's Parquet dataset `data/events/event_type=<Type>/` and of
the SQL view named in snake_case (`pbd sql "SELECT * FROM step_recorded"`); the `events` view
has the envelope columns of every event. Poses are `x, y, z` [m] and `qx, qy, qz, qw` (unit
quaternion, scalar last) columns; ids are strings. List-valued payloads are Arrow list columns:
`list<string>` (step ids), `list<float64>` (joint angles [rad]) and `list<landmark_pose>`
(a list of structs `landmark_id, dim_x, dim_y, dim_z, x, y, z, qx, qy, qz, qw`). In DuckDB:
`SELECT scenario_id, lm.* FROM (SELECT scenario_id, unnest(landmarks) AS lm FROM scenario_sampled)`.

The same names are the keys of the JSON lines of `pbd events append|log`.

## Envelope (every view)

| column | type | meaning |
| --- | --- | --- |
"""


def render_markdown() -> str:
    """The markdown of docs/events.md."""
    out = [_HEADER.format(version=SCHEMA_VERSION)]
    out += [f"| `{c.name}` | {c.type} | {c.doc.replace('|', '/')} |\n" for c in ENVELOPE_COLUMNS]
    for name in sorted(EVENT_TYPES):
        cls = EVENT_TYPES[name]
        summary = inspect.cleandoc(cls.__doc__ or "").replace("\n", " ")
        out.append(f"\n## {name} (view `{cls.view_name}`, stream `{cls.stream_field}`)\n\n{summary}\n\n")
        out.append("| column | type | meaning |\n| --- | --- | --- |\n")
        for c in cls.columns:
            t = f"{c.type}{' (nullable)' if c.nullable else ''}"
            out.append(f"| `{c.name}` | {t} | {c.doc.replace('|', '/')} |\n")
    return "".join(out)
