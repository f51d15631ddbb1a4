"""The `lineage` asset: each demonstration's chain of parents (root = the seed) and the edits it
made to its parent's steps, counted per kind from its own events (assets/tables.py describes the
columns)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Final

import dagster as dg
import polars as pl

from pipelines.resources import EventStoreResource

__all__ = ["LINEAGE_COLUMNS", "LINEAGE_VIEWS", "build_lineage", "lineage"]

_EDITS: Final = {
    "step_moved": "moved",
    "step_frame_changed": "frame_changes",
    "step_duplicated": "duplicated",
    "step_deleted": "deleted",
    "steps_reordered": "reordered",
}
LINEAGE_VIEWS: Final = ("demonstration_started", "step_recorded", *_EDITS)
LINEAGE_COLUMNS: Final = {
    "demo_id": pl.String,
    "action_id": pl.String,
    "provider": pl.String,
    "parent_demo_id": pl.String,
    "root_demo_id": pl.String,
    "depth": pl.Int64,
    "chain": pl.List(pl.String),
    "task_id": pl.String,
    "worker_id": pl.String,
    "recorded_steps": pl.Int64,
    **{name: pl.Int64 for name in _EDITS.values()},
    "edits": pl.Int64,
    "edited_step_ids": pl.List(pl.String),
}


def _count(frame: pl.DataFrame | None, name: str) -> pl.DataFrame:
    if frame is None or frame.height == 0:
        return pl.DataFrame(schema={"demo_id": pl.String, name: pl.Int64})
    return frame.group_by("demo_id").agg(pl.len().cast(pl.Int64).alias(name))


def build_lineage(events: Mapping[str, pl.DataFrame]) -> pl.DataFrame:
    """One row per demonstration of `demonstration_started`.

    Args:
        events: view -> rows of `LINEAGE_VIEWS` (missing views count as empty), plus optionally
            `task_assigned` for the worker of a fix's task.

    Raises:
        ValueError: a parent cycle (a demonstration among its own ancestors).
    """
    started = events.get("demonstration_started")
    if started is None or started.height == 0:
        return pl.DataFrame(schema=LINEAGE_COLUMNS)
    started = started.sort("seq").unique("demo_id", keep="first", maintain_order=True)
    parent = dict(zip(started["demo_id"].to_list(), started["parent_demo_id"].to_list(), strict=True))
    chains = []
    for demo in started["demo_id"].to_list():
        chain = [demo]
        while parent.get(chain[-1]) is not None:
            nxt = parent[chain[-1]]
            if nxt in chain:
                raise ValueError(f"lineage: parent cycle through {demo!r}: {[*chain, nxt]}")
            chain.append(nxt)
        chains.append(chain[::-1])
    tasks = events.get("task_assigned")
    worker_of = (
        dict(zip(tasks["task_id"].to_list(), tasks["worker_id"].to_list(), strict=True))
        if tasks is not None and tasks.height
        else {}
    )
    out = started.select(
        "demo_id", "action_id", "provider", "parent_demo_id", "task_id"
    ).with_columns(
        root_demo_id=pl.Series([c[0] for c in chains], dtype=pl.String),
        depth=pl.Series([len(c) - 1 for c in chains], dtype=pl.Int64),
        chain=pl.Series(chains, dtype=pl.List(pl.String)),
        worker_id=pl.col("task_id").replace_strict(worker_of, default=None, return_dtype=pl.String),
    )
    out = out.join(_count(events.get("step_recorded"), "recorded_steps"), on="demo_id", how="left")
    named = []
    for view, name in _EDITS.items():
        frame = events.get(view)
        out = out.join(_count(frame, name), on="demo_id", how="left")
        if frame is not None and frame.height and "step_id" in frame.columns:
            named.append(frame.select("demo_id", "seq", "step_id"))
    counts = ["recorded_steps", *_EDITS.values()]
    out = out.with_columns(pl.col(c).fill_null(0) for c in counts)
    out = out.with_columns(edits=pl.sum_horizontal(*_EDITS.values()).cast(pl.Int64))
    if named:
        ids = (
            pl.concat(named)
            .sort("seq")
            .unique(["demo_id", "step_id"], keep="first", maintain_order=True)
            .group_by("demo_id", maintain_order=True)
            .agg(edited_step_ids=pl.col("step_id"))
        )
        out = out.join(ids, on="demo_id", how="left")
    else:
        out = out.with_columns(edited_step_ids=pl.lit(None, dtype=pl.List(pl.String)))
    out = out.with_columns(pl.col("edited_step_ids").fill_null(pl.lit([], dtype=pl.List(pl.String))))
    return out.select([pl.col(c).cast(t) for c, t in LINEAGE_COLUMNS.items()]).sort("action_id", "demo_id")


@dg.asset(deps=[dg.AssetKey("events")], group_name="analyses", kinds={"polars", "parquet"})
def lineage(store: EventStoreResource) -> dg.MaterializeResult:
    """Each demonstration's chain of parents and its edits (docs/tables.md#lineage)."""
    from assets.progress import notify

    t0 = time.perf_counter()
    frame = build_lineage({v: store.events(v) for v in (*LINEAGE_VIEWS, "task_assigned")})
    path = store.write_derived("lineage", frame)
    seconds = time.perf_counter() - t0
    notify("lineage", frame.height, seconds)
    return dg.MaterializeResult(
        metadata={
            "dagster/row_count": frame.height,
            "path": dg.MetadataValue.path(str(path)),
            "seconds": round(seconds, 3),
        }
    )
