import numpy as np
import pytest

from pbd_model.analysis import fit_power_law, scenario_times, switch_spikes
from pbd_model.errors import ValidationError


def test_power_law_is_recovered_from_synthetic_data_inside_its_interval():
    rng = np.random.default_rng(0)
    n = np.tile(np.arange(1, 16), 30)
    t = 240.0 * n ** (-0.6) * np.exp(rng.normal(0, 0.2, n.size))
    fit = fit_power_law(n, t)
    assert fit.a_ci[0] < 240.0 < fit.a_ci[1]
    assert fit.b_ci[0] < 0.6 < fit.b_ci[1]
    assert abs(fit.b - 0.6) < 0.05
    assert fit.n_obs == n.size


def test_exact_power_law_gives_a_degenerate_interval():
    n = np.arange(1, 10)
    fit = fit_power_law(n, 5.0 * n**-1.0)
    assert fit.a == pytest.approx(5.0)
    assert fit.b == pytest.approx(1.0)
    assert fit.r2 == pytest.approx(1.0)


def test_nonpositive_times_are_named():
    with pytest.raises(ValidationError, match=r"t\[1\]=0.0"):
        fit_power_law([1, 2, 3], [3.0, 0.0, 1.0])


def test_switch_rows_and_spike_ratio():
    n = np.array([1, 2, 3, 4, 1, 2])
    worker = np.array(["a"] * 4 + ["b"] * 2)
    action = np.array([1, 1, 2, 2, 1, 2])
    fit = fit_power_law([1, 2, 4], [10.0, 5.0, 2.5])  # a = 10, b = 1
    t = np.array([10.0, 5.0, 10.0, 2.5, 10.0, 15.0])  # switches at 3x the curve
    sp = switch_spikes(worker, n, action, t, fit)
    assert sp.is_switch.tolist() == [False, False, True, False, False, True]
    assert sp.mean_ratio_switch == pytest.approx(3.0)
    assert sp.mean_ratio_other == pytest.approx(1.0)


def test_scenario_times_from_selection_log():
    # worker w: opens 1 at 0 s, 2 at 60 s, 1 again at 100 s, 3 at 130 s (last, open ended)
    st = scenario_times(["w"] * 4, [1, 2, 1, 3], [0.0, 60.0, 100.0, 130.0])
    rows = {
        int(st.scenarios[s]): (sec, pos, op, oe)
        for s, sec, pos, op, oe in zip(
            st.scenario, st.seconds, st.position, st.openings, st.open_ended, strict=True
        )
    }
    assert rows[1] == (90.0, 1, 2, False)
    assert rows[2] == (40.0, 2, 1, False)
    assert rows[3] == (0.0, 3, 1, True)
    closed = scenario_times(["w"] * 4, [1, 2, 1, 3], [0.0, 60.0, 100.0, 130.0], session_end_s={"w": 150.0})
    assert closed.seconds[closed.scenario == 2].item() == 20.0
    assert not closed.open_ended.any()
