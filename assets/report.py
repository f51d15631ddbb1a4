"""The `report` asset (the last node of the graph): reads the derived tables the report shows
and the studies, renders them with `dashboards.report.render_report` (pure: tables in, HTML
out) and writes `<data>/reports/index.html` atomically."""

import time
from pathlib import Path
from typing import overload

import dagster as dg
import polars as pl

from assets import defs as asset_defs
from assets.crowd import report_summaries
from assets.people import NO_QUESTIONNAIRE_REASON
from assets.progress import notify
from dashboards.report import REPORT_REACH_COLUMNS, REPORT_TABLES, questionnaire_reason_for, render_report
from pbd_model.events.words import Purpose
from pipelines.resources import EventStoreResource, StoreUnavailable
from pipelines.store.atomic import atomic_write_text
from pipelines.store.layout import Layout
from pipelines.store.location import S3Location

__all__ = ["report", "write_report"]


@overload
def write_report(html_text: str, path: Path) -> Path: ...
@overload
def write_report(html_text: str, path: S3Location) -> S3Location: ...
def write_report(html_text: str, path: Path | S3Location) -> Path | S3Location:
    """Write the report atomically (the store's one helper: temp file beside it, fsync, rename,
    fsync the folder)."""
    return atomic_write_text(path, html_text)


@dg.asset(
    deps=[
        asset_defs.generalization_curve,
        asset_defs.coverage,
        asset_defs.success_tests,
        asset_defs.confidence_vs_difficulty,
        asset_defs.learning_effect,
        asset_defs.questionnaire_summary,
        asset_defs.adaptation_effort,
    ],
    group_name=asset_defs.GROUP,
    kinds={"html"},
)
def report(store: EventStoreResource) -> dg.MaterializeResult:
    """The static HTML report `<data>/reports/index.html` (every figure with the paper's numbers)."""
    t0 = time.perf_counter()
    tables = {}
    for name in REPORT_TABLES:
        try:
            if name == "reachability":  # the test note needs one row per (scenario, is_seed)
                tables[name] = store.read_derived(
                    name, rows=pl.col("purpose") == Purpose.TEST, columns=REPORT_REACH_COLUMNS, distinct=True
                )
            else:
                tables[name] = store.read_derived(name)
        except StoreUnavailable:
            continue
    tables.update(report_summaries(tables))
    q = tables.get("questionnaire_summary")
    studies = store.events("study_defined")
    text = render_report(
        tables,
        studies=studies,
        questionnaire_reason=questionnaire_reason_for(studies, NO_QUESTIONNAIRE_REASON)
        if q is None or q.height == 0 else None,
        data_dir=str(store.root),
        high_water_mark=store.high_water_mark(),
    )
    root = store.root  # (Layout(root).report, for an object store too)
    where = Layout(root).report if isinstance(root, Path) else root / "reports" / "index.html"
    path = write_report(text, where)
    seconds = time.perf_counter() - t0
    notify("report", len(REPORT_TABLES), seconds)
    return dg.MaterializeResult(
        metadata={
            "path": dg.MetadataValue.path(str(path)),
            "bytes": path.stat().st_size,
            "seconds": round(seconds, 3),
        }
    )
