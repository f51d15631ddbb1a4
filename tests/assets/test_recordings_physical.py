"""Physical executions get the demonstration success_tests reconstructed before recording."""

from __future__ import annotations

import polars as pl

from assets.recordings import with_reconstructed_demos


def test_a_physical_execution_without_a_demo_gets_the_reconstructed_one_and_keeps_a_recorded_one():
    ex = pl.DataFrame(
        {
            "execution_id": ["p1", "p2", "s1"],
            "demo_id": [None, None, "d9"],
            "scenario_id": ["test/gentest_1/Action2", "test/gentest_1/Action2", "x"],
            "score": ["s_o", "s_d", "s_o"],
            "rank": [1, 5, 1],
            "outcome": ["success", "failure", "success"],
            "source": ["physical", "physical", "simulated"],
        }
    )
    tests = pl.DataFrame(
        {
            "scenario_id": ["test/gentest_1/Action2", "test/gentest_1/Action2", "x"],
            "score": ["s_o", "s_d", "s_o"],
            "rank": [1, 5, 1],
            "demo_id": ["experiment4/Action2", None, "d9"],
            "demo_source": ["reconstructed", None, "recorded"],
            "tied": [3, None, 1],
            "source": ["physical", "physical", "simulated"],
        }
    )
    out = with_reconstructed_demos(ex, tests).sort("execution_id")
    assert out["demo_id"].to_list() == ["experiment4/Action2", None, "d9"]
    assert out["reconstructed"].to_list() == [True, False, False]
    assert out["rec_tied"].to_list()[0] == 3
    assert with_reconstructed_demos(ex, None) is ex  # success_tests not materialized: unchanged
