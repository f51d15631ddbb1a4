"""Table builders on small frames: Table I grouping from PbD+A session ids, crowd-less studies."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import polars as pl
import pytest

from assets import crowd, people

T0 = datetime(2024, 1, 1, tzinfo=UTC)


def _ts(seconds: list[float]) -> list[datetime]:
    return [T0 + timedelta(seconds=s) for s in seconds]


def test_table_one_rows_from_pbda_session_ids():
    demo = "sim/pbda/s1/target/pbda/expert/t2"
    started = pl.DataFrame(
        {
            "demo_id": [demo, "seed/1/Action1"],
            "study_id": ["sim", "c"],
            "action_id": ["a", "b"],
            "provider": ["adaptation", "local_user"],
            "actor_id": ["expert", "author"],
            "occurred_at": _ts([0, 0]),
        }
    )
    moved = pl.DataFrame(
        {"demo_id": [demo] * 3, "gesture_id": ["g1", "g1", "g2"], "occurred_at": _ts([5, 6, 29])}
    )
    recorded = pl.DataFrame({"demo_id": ["seed/1/Action1"] * 2, "occurred_at": _ts([3, 9])})
    eff = people.build_adaptation_effort(
        {"demonstration_started": started, "step_moved": moved, "step_recorded": recorded}
    )
    row = eff.filter(pl.col("demo_id") == demo).row(0, named=True)
    assert (row["scenario"], row["phase"], row["system"], row["user_group"], row["trial"]) == (
        1,
        "target",
        "pbda",
        "expert",
        2,
    )
    assert (row["demo_gestures"], row["mod_gestures"], row["seconds"]) == (0, 2, 29.0)
    seed = eff.filter(pl.col("demo_id") == "seed/1/Action1").row(0, named=True)
    assert seed["system"] is None and seed["demo_gestures"] == 2 and seed["seconds"] == 9.0


def test_a_study_without_crowd_fixes_gives_empty_crowd_tables():
    reach = pl.DataFrame(
        {
            "action_id": ["a"] * 2,
            "demo_id": ["seed", "other"],
            "scenario_id": ["t1"] * 2,
            "purpose": ["test"] * 2,
            "is_seed": [True, False],
            "provider": ["local_user", "adaptation"],
            "reachable": [False, True],
            "difficulty": [1, 1],
            "test_stratum": [1, 1],
        }
    )
    assert crowd.build_coverage(reach).height == 0
    assert crowd.build_generalization_curve(reach).height == 0


def test_crowd_matrix_of_an_action_without_crowd_demonstrations_on_hard_tests():
    reach = pl.DataFrame(
        {
            "action_id": ["a", "a", "a", "b"],
            "demo_id": ["seed", "c1", "c1", "x"],
            "scenario_id": ["t1", "t1", "t2", "u1"],
            "purpose": ["test"] * 4,
            "is_seed": [True, False, False, None],  # b: a PbD+A action, no seed known
            "provider": ["local_user", "crowd_worker", "crowd_worker", "adaptation"],
            "reachable": [True, True, True, True],
            "difficulty": [0, 0, 0, None],
            "test_stratum": [1, 1, 2, 1],
        }
    )
    for action in ("a", "b", "unknown"):
        demos, scen, mat, diff = crowd.crowd_matrix(reach, action, "all")
        assert (demos, scen, mat.shape, diff.shape) == ([], [], (0, 0), (0,))
    empty_demos = pl.DataFrame(schema={"demo_id": pl.String, "action_id": pl.String})
    assert crowd.build_score_ranking(reach, empty_demos, pl.DataFrame()).height == 0


@pytest.mark.slow  # simulates the PbD+A study and materializes the whole graph
def test_a_pbda_only_store_materializes_every_crowd_table_empty(tmp_path):
    """The simulated PbD+A study alone (Fetch, no crowd): the crowd figures are empty tables and
    success_tests still joins its executions."""
    from pbd.cli import main as pbd_main
    from pbd.commands.materialize import materialize

    assert pbd_main(["study", "simulate", "--data", str(tmp_path), "--study", "pbda", "--seed", "0"]) == 0
    summary = materialize(tmp_path)
    rows = {a: r for a, r, _s in summary.assets}
    assert all(ok for _n, ok in summary.checks)
    for name in ("coverage", "generalization_curve", "score_ranking"):
        assert rows[name] == 0
    assert rows["reachability"] > 0 and "success_tests" in rows
    demos = pl.read_parquet(tmp_path / "derived" / "demonstrations.parquet")
    s1 = demos.filter(pl.col("demo_id").str.contains("/s1/target/baseline"))
    assert s1.height and set(s1.group_by("demo_id").len()["len"].to_list()) == {18}
    # `pbd materialize` with no selection runs what the Dagster job runs, the recordings included
    assert rows["recordings"] == pl.read_parquet(tmp_path / "derived" / "recordings.parquet").height > 0
    assert "recordings" in summary.table()
