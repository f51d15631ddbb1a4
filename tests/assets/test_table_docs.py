"""docs/tables.md is generated from assets/tables.py and says exactly what the materialized tables
hold; the Dagster assets carry the same; the lineage view folds parents and edits."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from assets import tables
from assets.lineage import build_lineage

DOCS = Path(__file__).resolve().parents[2] / "docs" / "tables.md"


def test_docs_tables_md_is_generated_from_the_code():
    assert DOCS.read_text(encoding="utf-8") == tables.render_markdown(), (
        "docs/tables.md is stale: regenerate it (command at the top of the file)"
    )


def test_every_table_names_its_grain_and_every_column_its_meaning():
    for t in tables.TABLES:
        assert t.grain.startswith("one row per "), t.name
        assert all(c.meaning for c in t.columns), t.name
        assert len({c.name for c in t.columns}) == len(t.columns), f"{t.name}: a column twice"
    text = tables.render_markdown()
    for trap in ("task_assigned.demo_id", "fix_submitted.demo_id", "test_stratum", "File index vs action"):
        assert trap in text


@pytest.mark.slow
def test_every_materialized_table_has_exactly_the_documented_columns(materialized_study):
    path, _summary = materialized_study
    documented = {t.name: t for t in tables.TABLES}
    found = sorted(p.stem for p in (path / "derived").glob("*.parquet"))
    assert "lineage" in found
    undocumented = [n for n in found if n not in documented]
    assert not undocumented, f"derived tables without an entry in assets/tables.py: {undocumented}"
    wrong = {}
    for name in found:
        schema = pl.read_parquet_schema(path / "derived" / f"{name}.parquet")
        actual = [(c, str(t)) for c, t in schema.items()]
        expected = [(c.name, c.type) for c in documented[name].columns]
        if actual != expected:
            wrong[name] = {"actual": actual, "documented": expected}
    assert not wrong, f"tables whose columns differ from assets/tables.py: {wrong}"


def test_the_dagster_assets_carry_the_description_and_column_schema(tmp_path):
    import dagster as dg

    from assets.definitions import build_definitions

    graph = build_definitions(tmp_path).resolve_asset_graph()
    for t in tables.TABLES:
        node = graph.get(dg.AssetKey(t.name))
        assert t.grain in (node.description or ""), t.name
        cols = node.metadata["dagster/column_schema"].columns
        assert [c.name for c in cols] == [c.name for c in t.columns], t.name


def _started(demo, parent=None, task=None, seq=1, provider="local_user"):
    return {"seq": seq, "demo_id": demo, "action_id": "a1", "provider": provider,
            "parent_demo_id": parent, "task_id": task}


def test_lineage_folds_the_chain_of_parents_and_counts_each_edit():
    events = {
        "demonstration_started": pl.DataFrame(
            [
                _started("seed"),
                _started("fix", "seed", "t1", 2, "crowd_worker"),
                _started("adapt", "fix", None, 3),
            ]
        ),
        "step_recorded": pl.DataFrame({"seq": [4, 5], "demo_id": ["seed", "seed"], "step_id": ["s1", "s2"]}),
        "step_moved": pl.DataFrame(
            {"seq": [6, 7, 9], "demo_id": ["fix", "fix", "adapt"], "step_id": ["s2", "s1", "s1"]}
        ),
        "step_deleted": pl.DataFrame({"seq": [8], "demo_id": ["adapt"], "step_id": ["s2"]}),
        "task_assigned": pl.DataFrame({"task_id": ["t1"], "worker_id": ["w7"]}),
    }
    rows = {r["demo_id"]: r for r in build_lineage(events).to_dicts()}
    assert rows["seed"]["depth"] == 0 and rows["seed"]["chain"] == ["seed"]
    assert rows["seed"]["recorded_steps"] == 2
    assert rows["fix"]["chain"] == ["seed", "fix"] and rows["fix"]["worker_id"] == "w7"
    assert rows["fix"]["moved"] == 2 and rows["fix"]["edits"] == 2
    assert rows["fix"]["edited_step_ids"] == ["s2", "s1"]  # in the order they were first edited
    assert rows["adapt"]["root_demo_id"] == "seed" and rows["adapt"]["depth"] == 2
    assert (rows["adapt"]["moved"], rows["adapt"]["deleted"], rows["adapt"]["edits"]) == (1, 1, 2)
    assert rows["seed"]["edited_step_ids"] == []


def test_a_parent_cycle_is_refused_naming_it():
    events = {"demonstration_started": pl.DataFrame([_started("a", "b"), _started("b", "a", seq=2)])}
    with pytest.raises(ValueError, match="parent cycle"):
        build_lineage(events)
