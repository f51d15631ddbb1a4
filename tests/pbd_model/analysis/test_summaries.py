import numpy as np
import pytest

from pbd_model.analysis import confidence_histogram, group_stats, programming_effort
from pbd_model.errors import ValidationError


def test_group_stats_sample_std_and_nan_ignored():
    gs = group_stats(["m", "m", "m", "e"], [2.0, 4.0, np.nan, 3.0])
    assert gs.keys.tolist() == ["e", "m"]
    assert gs.count.tolist() == [1, 2]
    np.testing.assert_allclose(gs.mean, [3.0, 3.0])
    assert np.isnan(gs.std[0])
    assert gs.std[1] == pytest.approx(np.sqrt(2.0))


def test_confidence_histogram_bins_100_in_the_last_bin():
    levels, counts = confidence_histogram([1, 1, 2, 2], [100, 95, 0, 55])
    assert levels.tolist() == [1, 2]
    assert counts[0, 9] == 2
    assert counts[1, 0] == 1 and counts[1, 5] == 1
    with pytest.raises(ValidationError, match=r"confidence_percent\[0\]=120"):
        confidence_histogram([1], [120])


def test_table_one_scenario_one_target_pbd_a_counts_six_mod_gestures():
    # the PbD+A target of scenario 1: 6 MOD gestures, some of which emit several edit events.
    kinds = ["other"] + ["mod"] * 9 + ["other"]
    gestures = ["", "g1", "g1", "g1", "g1", "g2", "g3", "g4", "g5", "g6", ""]
    t = np.linspace(0, 190.6, 11)
    eff = programming_effort(["d"] * 11, kinds, gestures, t)
    assert eff.mod_gestures.tolist() == [6]
    assert eff.demo_gestures.tolist() == [0]
    assert eff.seconds[0] == pytest.approx(190.6)


def test_demo_steps_without_gesture_id_count_each():
    eff = programming_effort(
        ["a", "a", "a", "b"], ["demo", "demo", "other", "mod"], ["", "", "", "x"], [0, 1, 2, 5]
    )
    assert eff.demos.tolist() == ["a", "b"]
    assert eff.demo_gestures.tolist() == [2, 0]
    assert eff.mod_gestures.tolist() == [0, 1]
    with pytest.raises(ValidationError, match="kind"):
        programming_effort(["a"], ["push"], [""], [0.0])
