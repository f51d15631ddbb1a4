"""The whole graph materialized on the constructed study of conftest.py; every number by hand."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from pbd.commands.materialize import materialize


@pytest.fixture
def derived(materialized_study):
    path, _summary = materialized_study
    return lambda name: pl.read_parquet(path / "derived" / f"{name}.parquet")


def test_every_asset_ran_and_every_check_passed(materialized_study):
    _path, summary = materialized_study
    names = [a for a, _, _ in summary.assets]
    # every asset of the job: recordings, lineage and step_reachability too
    assert len(names) == len(set(names)) == 16
    assert names[:2] != ["report", "report"] and names[-1] == "report"
    assert dict(summary.checks) == {
        "event_log_consistent": True,
        "fixes_reference_known_entities": True,
        "reachability_matrix_complete": True,
        "generalization_curve_shares_in_unit_interval": True,
        "coverage_shares_in_unit_interval": True,
    }


def test_a_second_run_rewrites_the_same_tables(materialized_study, ball_robots):
    path, _first = materialized_study
    before = pl.read_parquet(path / "derived" / "score_ranking.parquet")
    again = materialize(path, ["score_ranking"], resources={"robots": ball_robots})
    assert [a for a, _, _ in again.assets] == ["score_ranking"]
    assert pl.read_parquet(path / "derived" / "score_ranking.parquet").equals(before)
    assert not list((path / "derived").glob(".*"))  # no temporary file left behind


def test_fixes_fold_onto_the_seed(derived):
    d = derived("demonstrations")
    assert sorted(d["demo_id"].unique()) == ["f1", "f2", "f3", "seed"]
    f1 = d.filter(pl.col("demo_id") == "f1").sort("step_index")
    assert f1["step_id"].to_list() == ["s1", "s2"]
    assert f1.row(0, named=True)["x"] == pytest.approx(-0.4)
    assert f1["edited"].to_list() == [True, False]
    assert f1["worker_id"].to_list() == ["w1", "w1"]


def test_reachability_matrix_and_difficulty(derived):
    r = derived("reachability")
    assert r.height == 4 * 5  # 4 demonstrations x 5 scenarios (4 test, 1 query)
    diff = dict(r.filter(pl.col("is_seed")).select("scenario_id", "difficulty").iter_rows())
    assert diff == {"test/gt1/t1": 1, "test/gt2/t2": 0, "test/gt3/t3": 1, "test/gt4/t4": 1, "q1": 1}
    ok = {(a, b) for a, b in r.filter(pl.col("reachable")).select("demo_id", "scenario_id").iter_rows()}
    tests = {x for x in ok if x[1].startswith("test/")}
    assert tests == {
        ("seed", "test/gt2/t2"),
        ("f1", "test/gt2/t2"),
        ("f2", "test/gt2/t2"),
        ("f3", "test/gt2/t2"),
        ("f1", "test/gt1/t1"),
        ("f1", "test/gt4/t4"),
        ("f2", "test/gt3/t3"),
        ("f2", "test/gt4/t4"),
    }


def test_coverage_and_curve_by_hand(derived):
    cov = derived("coverage").filter(pl.col("test_set") == "all")
    assert cov["difficulty"].to_list() == [1]
    row = cov.row(0, named=True)
    assert row["scenarios"] == 3 and row["demonstrations"] == 3
    assert row["covered_share"] == pytest.approx(1.0)
    assert row["demo_share_mean"] == pytest.approx(4 / 9)
    curve = derived("generalization_curve").filter(pl.col("test_set") == "all").sort("n")
    assert curve["n"].to_list() == [1, 2, 3]
    assert curve["mean"][-1] == pytest.approx(1.0) and curve["std"][-1] == pytest.approx(0.0)
    # expectation over draws: n=1 -> 4/9, n=2 -> 7/9 (100 resamples: within sampling error)
    np.testing.assert_allclose(curve["mean"][:2].to_numpy(), [4 / 9, 7 / 9], atol=0.08)


def test_score_ranking_breaks_the_s_o_tie_with_s_d(derived):
    s = derived("score_ranking")
    t4 = s.filter(pl.col("scenario_id") == "test/gt4/t4").sort("demo_id")
    assert t4["demo_id"].to_list() == ["f1", "f2"]
    assert t4["s_o"].to_list() == [1.0, 1.0]
    assert t4["s_d"].to_list() == pytest.approx([1 / 4, 1 / 5])
    assert t4["rank_s_o"].to_list() == [1, 2]
    assert t4["rank_s_d"].to_list() == [1, 2]
    assert set(s["scenario_id"]) == {"test/gt1/t1", "test/gt3/t3", "test/gt4/t4"}


def test_success_tests_join_our_rank(derived):
    st = derived("success_tests")
    assert st.height == 1
    row = st.row(0, named=True)
    assert (row["action_id"], row["score"], row["rank"], row["success"], row["our_rank"]) == (
        "a1",
        "s_o",
        1,
        True,
        1,
    )


def test_confidence_histogram_and_worker_times(derived):
    c = derived("confidence_vs_difficulty").filter(pl.col("fixes") > 0)
    assert sorted(c.select("bin_low", "fixes").rows()) == [(50.0, 1), (90.0, 2)]
    w = derived("worker_times").sort("worker_id", "position")
    rows = w.select("worker_id", "task_id", "seconds", "open_ended").rows()
    assert rows == [
        ("w1", "task-f1", 100.0, True),
        ("w1", "task-f2", 60.0, False),
        ("w2", "task-f3", 0.0, True),
    ]
    assert w["seconds_per_marker"].to_list()[:2] == [100.0, 60.0]


def test_questionnaire_is_empty_and_effort_counts_the_seed(derived):
    assert derived("questionnaire_summary").height == 0
    assert derived("adaptation_effort")["demo_id"].to_list() == ["seed"]


def test_key_figures_name_the_headline_numbers(materialized_study):
    from pbd.commands.materialize import key_figures

    path, _ = materialized_study
    lines = key_figures(path)
    assert "reachability: 20 (demonstration, scenario) pairs, 16 on test scenarios" in lines
    assert any(line.startswith("generalization (Fig. 4, ours): a1: 3 crowd demos") for line in lines)


def test_step_reachability_gives_the_seeds_difficulty_step_by_step_and_why(derived):
    """The ball robot misses the seed's s1 in t1, t3, t4 (difficulty 1), nothing in t2."""
    steps = derived("step_reachability")
    seed = steps.filter(pl.col("is_seed") & (pl.col("purpose") == "test"))
    assert set(seed["grain"]) == {"seed"}
    misses = dict(seed.group_by("scenario_id").agg((~pl.col("reachable")).sum()).iter_rows())
    reach = derived("reachability").filter(pl.col("is_seed") & (pl.col("purpose") == "test"))
    assert misses == dict(reach.select("scenario_id", "difficulty").iter_rows())
    miss = seed.filter(~pl.col("reachable"))
    assert set(miss["reason_kind"]) == {"reach"} and (miss["reach_m"] > 0).all()
    # every unreachable step of the matrix is there: per pair, the rows equal reachability's count
    per_pair = steps.filter(~pl.col("reachable")).group_by("demo_id", "scenario_id").len()
    counts = derived("reachability").filter(pl.col("unreachable_total") > 0)
    joined = counts.join(per_pair, on=["demo_id", "scenario_id"], how="left")
    assert (joined["len"] == joined["unreachable_total"]).all()
