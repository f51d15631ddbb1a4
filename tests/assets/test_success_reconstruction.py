"""success_tests: the demonstration each physical (test, score, rank) executed, reconstructed from
the ranking; tie sizes; the agreement check of repeated demonstrations; the 2014 strata."""

from __future__ import annotations

import numpy as np
import polars as pl

from assets import crowd


def _ranking() -> pl.DataFrame:
    # scenario test/gentest_1/Action2 (stratum 1): demos a, b, c reachable; s_o ties a and b
    return pl.DataFrame(
        {
            "action_id": "crowd-pbd-2014/action1",
            "scenario_id": "test/gentest_1/Action2",
            "demo_id": ["a", "b", "c"],
            "difficulty": 1,
            "test_stratum": 2,
            "stratum_2014": 1,
            "score_function": "study_code_2014",
            "s_o": [1.0, 1.0, 0.5],
            "s_d": [0.3, 0.1, 0.2],
            "s_c": [0.1, 0.2, 0.3],
            "rank_s_o": [2, 1, 3],
            "rank_s_d": [3, 1, 2],
            "rank_s_c": [1, 2, 3],
            "tie_s_o": [2, 2, 1],
            "tie_s_d": [1, 1, 1],
            "tie_s_c": [1, 1, 1],
        }
    ).cast(crowd.RANKING_COLUMNS)


def _executions(rows: list[tuple[str, int, str]]) -> pl.DataFrame:
    return pl.DataFrame(
        {
            "execution_id": [f"e/{s}/{r}" for s, r, _ in rows],
            "demo_id": pl.Series([None] * len(rows), dtype=pl.String),
            "scenario_id": "test/gentest_1/Action2",
            "action_id": "crowd-pbd-2014/action1",
            "test_number": 1,
            "score": [s for s, _, _ in rows],
            "rank": [r for _, r, _ in rows],
            "outcome": [o for _, _, o in rows],
            "source": "physical",
        }
    )


SCEN = pl.DataFrame({"scenario_id": ["test/gentest_1/Action2"], "action_id": ["crowd-pbd-2014/action1"]})


def test_the_rank_r_execution_ran_the_r_th_reachable_demonstration_of_that_score():
    ex = _executions([("s_o", 1, "success"), ("s_d", 2, "failure"), ("s_c", 3, "success"),
                      ("s_c", 4, "failure")])
    t = crowd.build_success_tests(ex, _ranking(), SCEN)
    got = {(s, r): (d, src, tie) for s, r, d, src, tie in
           t.select("score", "rank", "demo_id", "demo_source", "tied").iter_rows()}
    assert got[("s_o", 1)] == ("b", "reconstructed", 2)  # tied with a: one of 2 equal picks
    assert got[("s_d", 2)] == ("c", "reconstructed", 1)
    assert got[("s_c", 3)] == ("c", "reconstructed", 1)
    assert got[("s_c", 4)] == (None, None, None)  # only 3 reachable by our engine
    assert t["reachable_demos"].to_list() == [3, 3, 3, 3]
    assert t["stratum_2014"].unique().to_list() == [1]


def test_a_recorded_demonstration_is_kept_and_ranked():
    ex = _executions([("s_d", 1, "success")]).with_columns(demo_id=pl.lit("c"))
    t = crowd.build_success_tests(ex, _ranking(), SCEN)
    assert t.select("demo_id", "demo_source", "our_rank").row(0) == ("c", "recorded", 2)


def test_repeated_demonstrations_are_counted_as_agreeing_or_conflicting():
    # c runs as s_d rank 2 (failure) and s_c rank 3 (success): a conflict; b as s_o 1 and s_d 1
    ex = _executions([("s_o", 1, "success"), ("s_d", 1, "success"), ("s_d", 2, "failure"),
                      ("s_c", 3, "success")])
    t = crowd.build_success_tests(ex, _ranking(), SCEN)
    a = crowd.execution_agreement(t)
    picked = a.select("which", "repeated", "agreements", "conflicts")
    rows = {w: (n, ok, bad) for w, n, ok, bad in picked.iter_rows()}
    assert rows["all"] == (2, 1, 1)
    assert rows["untied"] == (1, 0, 1)  # b's s_o pick was a draw among tied scores


def test_top1_ties_count_scenarios_whose_best_pick_was_a_draw():
    ties = crowd.top1_ties(_ranking())
    assert dict(zip(ties["score"], ties["tied_top1"], strict=True)) == {"s_c": 0, "s_d": 0, "s_o": 1}


def test_the_2014_strata_follow_the_file_index_of_test_and_query_scenarios():
    assert crowd.scenario_stratum_2014("test/gentest_7/Action9") == 5
    assert crowd.scenario_stratum_2014("experiment12/objects/Action11") == 3
    assert crowd.scenario_stratum_2014("sim/test/3") is None
    assert crowd.scenario_stratum_2014(None) is None


def test_tie_sizes_count_equal_scores_among_the_reachable_only():
    mat = np.array([[True, True], [True, False], [False, True]])
    sizes = crowd._tie_sizes(np.array([1.0, 1.0, 1.0]), mat)
    assert sizes.tolist() == [[2, 2], [2, 0], [0, 2]]


def test_strata_agreement_counts_seed_difficulty_equal_to_the_files_target():
    reach = pl.DataFrame(
        {
            "action_id": ["a", "a", "a", "a"],
            "scenario_id": ["test/gentest_1/Action1", "test/gentest_1/Action2", "test/gentest_1/Action3",
                            "sim/test/1"],
            "purpose": ["test"] * 4,
            "is_seed": [True] * 4,
            "difficulty": [2, 0, 1, 4],  # targets 2, 1, 3; the last is no 2014 file
        }
    )
    got = crowd.strata_agreement(reach).row(0, named=True)
    assert got == {"action_id": "a", "tests": 3, "equal": 1, "seed_reachable": 1}


def test_the_report_shows_both_protocols_and_the_reconstruction(tmp_path):
    from dashboards.report import render_report

    cov = pl.DataFrame(
        {
            "action_id": ["crowd-pbd-2014/action2", "crowd-pbd-2014/action3"] * 2,
            "protocol": ["study_2014", "study_2014", "ours", "ours"],
            "test_set": "all",
            "difficulty": 5,
            "scenarios": 100,
            "demonstrations": 155,
            "covered_share": [0.80, 0.34, 0.70, 0.50],
            "demo_share_mean": 0.03,
            "demo_share_std": 0.01,
        }
    )
    ex = _executions([("s_o", 1, "success"), ("s_d", 1, "success")])
    tests = crowd.build_success_tests(ex, _ranking(), SCEN)
    tables = {"coverage": cov, "success_tests": tests, "score_ranking": _ranking()}
    tables.update(crowd.report_summaries(tables))
    studies = pl.DataFrame(
        {"study_id": ["crowd-pbd-2014"], "name": ["s"], "source": ["x"], "simulated": [False]}
    )
    html = render_report(tables, studies=studies, questionnaire_reason=None, data_dir=str(tmp_path),
                         high_water_mark=0)
    assert "2014 protocol, stratum 5: 80 % of Action 2" in html and "both hold" in html
    assert "our protocol, difficulty 5: 70 % of Action 2" in html and "neither holds" in html
    assert "2 of 2 executions name no demonstration" in html
    assert "1 of them were a random draw" in html  # s_o's pick b is tied with a
