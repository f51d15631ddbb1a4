"""The README's one-liners for reading the event files with plain tools are true as written
(issue 16, item 6): run each against a store of the example study; each returns every event
once with the payload columns of every type."""

from __future__ import annotations

import glob
import re
from pathlib import Path

import duckdb
import polars as pl
import pytest

from pbd_model.events import example_study
from pipelines.store import Store

pytestmark = pytest.mark.e2e

README = Path(__file__).resolve().parents[2] / "README.md"


def _one_liners() -> list[tuple[str, str]]:
    text = README.read_text(encoding="utf-8")
    block = text.split("<!-- one-liners: begin -->", 1)[1].split("<!-- one-liners: end -->", 1)[0]
    return re.findall(r"```(sql|python)\n(.*?)\n```", block, re.DOTALL)


@pytest.fixture
def store_dir(tmp_path, monkeypatch) -> Path:
    with Store(tmp_path / "data") as s:
        s.append(example_study())
    monkeypatch.chdir(tmp_path)  # the one-liners name data/ relative to the working directory
    return tmp_path / "data"


def _run(kind: str, code: str) -> pl.DataFrame:
    if kind == "sql":
        return duckdb.sql(code).pl()
    return eval(code, {"pl": pl, "glob": glob})


def test_the_readme_has_the_one_liners() -> None:
    kinds = [k for k, _ in _one_liners()]
    assert kinds.count("sql") >= 1 and kinds.count("python") >= 2


@pytest.mark.parametrize(("kind", "code"), _one_liners(), ids=lambda x: x[:40])
def test_each_one_liner_reads_what_the_store_holds(store_dir: Path, kind: str, code: str) -> None:
    with Store(store_dir) as s:
        events = s.read()
    frame = _run(kind, code)
    types = {e.event_type for e in events}
    if "event_type=" in code:  # one type's files
        wanted = code.split("event_type=", 1)[1].split("/", 1)[0]
        events = [e for e in events if e.event_type == wanted]
    assert frame.height == len(events)
    assert sorted(frame["seq"].to_list()) == [e.seq for e in events]  # every event once
    assert frame["event_id"].n_unique() == frame.height
    if "event_type=" not in code:
        assert len(types) > 5
        # payload columns of different types survive, with their values
        fix = next(e for e in events if e.event_type == "FixSubmitted")
        step = next(e for e in events if e.event_type == "StepRecorded")
        for ev, column in ((fix, "task_id"), (step, "step_id")):
            assert column in frame.columns, f"{column} dropped"
            row = frame.filter(pl.col("seq") == ev.seq)
            assert row[column][0] == getattr(ev.event, column)


def test_without_union_by_name_duckdb_drops_payload_columns(store_dir: Path) -> None:
    """Why the README insists on union_by_name (what the one-liner guards against)."""
    plain = duckdb.sql("SELECT * FROM read_parquet('data/events/**/*.parquet')").columns
    union = duckdb.sql("SELECT * FROM read_parquet('data/events/**/*.parquet', "
                       "union_by_name = true)").columns
    assert len(plain) < len(union)
