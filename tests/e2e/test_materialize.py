"""The whole graph on the imported 2014 study: shapes and ranges of every table, and the CLI."""

from __future__ import annotations

import json

import polars as pl
import pytest

from pbd.cli import main

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.realdata]

ACTIONS = ["crowd-pbd-2014/action1", "crowd-pbd-2014/action2", "crowd-pbd-2014/action3"]


@pytest.fixture(scope="module")
def study(materialized_2014):
    return materialized_2014  # imported and materialized (exit 0) once per session: tests/conftest.py


@pytest.fixture(scope="module")
def materialized(study):
    return lambda name: pl.read_parquet(study / "derived" / f"{name}.parquet")


def test_projections_hold_the_whole_study(materialized):
    d = materialized("demonstrations")
    assert d["demo_id"].n_unique() == 3 + 465
    assert sorted(d["action_id"].unique()) == ACTIONS
    steps = (
        d.filter(pl.col("provider") == "local_user").group_by("action_id").agg(pl.col("step_id").n_unique())
    )
    # 8, 11 and 14 steps per arm-pair in the seeds: both arms record every step
    assert sorted(steps["step_id"].to_list()) == [16, 22, 28]
    s = materialized("scenarios")
    per = s.unique("scenario_id").group_by("action_id", "purpose").len().sort("action_id", "purpose")
    assert per["len"].to_list() == [155, 500] * 3


def test_reachability_matrix_is_complete_and_consistent(materialized):
    r = materialized("reachability")
    # every demonstration x 500 test scenarios; the seed x 155 query scenarios; each fix in its own
    assert r.height == 3 * (156 * 500 + 155 + 155)
    assert r.select("demo_id", "scenario_id").n_unique() == r.height
    assert (r["unreachable_total"] == r["unreachable_left"] + r["unreachable_right"]).all()
    assert (r["reachable"] == (r["unreachable_total"] == 0)).all()
    seed_tests = r.filter(pl.col("is_seed") & (pl.col("purpose") == "test"))
    assert (seed_tests["difficulty"] == seed_tests["unreachable_total"]).all()
    assert seed_tests["test_stratum"].min() == 1 and seed_tests["test_stratum"].max() == 5


def test_figure_tables_lie_in_their_ranges(materialized):
    curve = materialized("generalization_curve")
    assert curve["mean"].is_between(0, 1).all() and (curve["std"] >= 0).all()
    assert set(curve["protocol"]) == {"study_2014", "ours"}
    # the 2014 protocol: 10 sizes (10 % .. 100 % of the 155 fixes), 5 strata per action 2 and 3
    sizes = curve.filter(pl.col("protocol") == "study_2014")["n"].unique().sort().to_list()
    assert sizes == [16, 31, 46, 62, 78, 93, 108, 124, 140, 155]
    last = curve.filter(pl.col("n") == 155)
    assert last.height == curve.select("action_id", "protocol", "difficulty").n_unique()
    mono = (
        curve.sort("action_id", "protocol", "difficulty", "n")
        .group_by("action_id", "protocol", "difficulty")
        .agg(ok=(pl.col("mean").diff().fill_null(0) >= -1e-12).all())
    )
    assert mono["ok"].all()
    cov = materialized("coverage")
    assert cov["covered_share"].is_between(0, 1).all() and cov["demo_share_mean"].is_between(0, 1).all()
    assert (cov["demonstrations"] == 155).all()
    strata = cov.filter(pl.col("protocol") == "study_2014")
    assert (strata.group_by("action_id").agg(pl.col("scenarios").sum())["scenarios"] == 500).all()
    # the paper: Action 2 at difficulty 5 about 80 % (the 2014 protocol: stratum 5; within 10 points)
    a2 = strata.filter((pl.col("action_id") == ACTIONS[1]) & (pl.col("difficulty") == 5))["covered_share"][0]
    assert abs(a2 - 0.8) < 0.1
    sr = materialized("score_ranking")
    assert set(sr["score_function"]) == {"study_code_2014"}  # lower s_d, s_c = better
    assert sr["s_o"].is_between(0, 1).all() and (sr["s_d"] >= 0).all() and (sr["s_c"] >= 0).all()
    for c in ("rank_s_o", "rank_s_d", "rank_s_c"):
        per = sr.group_by("scenario_id").agg(
            n=pl.len(), lo=pl.col(c).min(), hi=pl.col(c).max(), u=pl.col(c).n_unique()
        )
        assert (per["lo"] == 1).all() and (per["hi"] == per["n"]).all() and (per["u"] == per["n"]).all()
    conf = materialized("confidence_vs_difficulty")
    per_protocol = dict(conf.group_by("protocol").agg(pl.col("fixes").sum()).iter_rows())
    assert per_protocol == {"study_2014": 465, "ours": 465}  # every query scenario is a 2014 file
    # The paper's Fig. 9 reading: the share rated 90-100 % is highest at one unreachable pose.
    s = conf.filter(pl.col("protocol") == "study_2014").group_by("difficulty").agg(
        high=pl.col("fixes").filter(pl.col("bin_low") >= 90).sum() / pl.col("fixes").sum()
    ).sort("difficulty")
    assert s["difficulty"].to_list() == [1, 2, 3, 4, 5]
    assert s["high"][0] == s["high"].max()


def test_people_tables(materialized):
    w = materialized("worker_times")
    assert w["worker_id"].n_unique() == 31
    assert (w["seconds"] >= 0).all() and w["position"].is_between(1, 15).all()
    fits = materialized("learning_effect")
    pooled = fits.filter(pl.col("scope") == "all")
    assert set(pooled["measure"]) == {"seconds", "seconds_per_marker", "seconds_per_marker_difficulty"}
    assert (pooled["b_low"] <= pooled["b"]).all() and (pooled["b"] <= pooled["b_high"]).all()
    assert materialized("questionnaire_summary").height == 0
    assert set(materialized("adaptation_effort")["provider"]) == {"local_user"}


def test_report_and_sql_views(study, materialized, capsys):
    html = (study / "reports" / "index.html").read_text()
    for key in ("fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "table1"):
        assert f"id='{key}'" in html
    assert "SIMULATED" not in html
    assert (
        main(
            [
                "sql",
                "--data",
                str(study),
                "--format",
                "json",
                "SELECT count(*) AS n FROM reachability WHERE is_seed",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert json.loads(out) == [{"n": 3 * (155 + 500)}]
    own = materialized("reachability").filter((pl.col("purpose") == "query") & ~pl.col("is_seed"))
    assert own.height == 465 and own["reachable"].mean() > 0.5  # most fixes reach their own scenario
