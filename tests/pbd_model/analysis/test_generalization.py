import numpy as np
import pytest

from pbd_model.analysis import coverage_by_difficulty, first_covering_draw, generalization_curve
from pbd_model.errors import ValidationError


def test_curve_reaches_one_at_n_equals_N_when_every_scenario_has_a_reachable_demo():
    reach = np.zeros((4, 3), bool)
    reach[0, 0] = reach[1, 1] = reach[3, 2] = True  # each scenario covered by exactly one demo
    curve = generalization_curve(reach, [1, 1, 2], resamples=200, rng=np.random.default_rng(0))
    assert curve.n.tolist() == [1, 2, 3, 4]
    assert curve.difficulties.tolist() == [1, 2]
    np.testing.assert_allclose(curve.mean[:, -1], 1.0)
    np.testing.assert_allclose(curve.std[:, -1], 0.0)
    # difficulty 2: one covering demo of 4; P(covered by n draws) = n / 4 exactly in expectation.
    np.testing.assert_allclose(curve.mean[1], [0.25, 0.5, 0.75, 1.0], atol=0.08)
    assert np.all(np.diff(curve.mean, axis=1) >= 0)


def test_curve_stays_below_one_for_a_scenario_no_demo_reaches():
    reach = np.array([[True, False], [True, False]])
    curve = generalization_curve(reach, [3, 3], resamples=10, rng=np.random.default_rng(1))
    np.testing.assert_allclose(curve.mean[0], [0.5, 0.5])


def test_curve_is_reproducible_from_the_seed_and_varies_with_it():
    rng = np.random.default_rng(5)
    reach = rng.random((30, 20)) < 0.1
    diff = rng.integers(1, 4, 20)
    a = generalization_curve(reach, diff, resamples=50, rng=np.random.default_rng(7))
    b = generalization_curve(reach, diff, resamples=50, rng=np.random.default_rng(7))
    c = generalization_curve(reach, diff, resamples=50, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean, c.mean)


def test_first_covering_draw_matches_a_direct_loop():
    rng = np.random.default_rng(3)
    reach = rng.random((12, 9)) < 0.2
    first = first_covering_draw(reach, 5, np.random.default_rng(11))
    rank = np.argsort(np.random.default_rng(11).random((5, 12)), axis=1).argsort(axis=1)
    for r in range(5):
        for t in range(9):
            ranks = rank[r][reach[:, t]]
            assert first[r, t] == (ranks.min() if ranks.size else 12)


def test_bad_matrix_is_refused_with_the_field():
    with pytest.raises(ValidationError, match="dtype"):
        generalization_curve(np.zeros((2, 2)), [1, 1], rng=np.random.default_rng(0))
    with pytest.raises(ValidationError, match=r"difficulty.shape"):
        generalization_curve(np.zeros((2, 2), bool), [1], rng=np.random.default_rng(0))


def test_coverage_per_difficulty_by_hand():
    reach = np.array(
        [
            [True, False, False, True],
            [False, False, False, True],
            [True, False, False, False],
        ]
    )
    cov = coverage_by_difficulty(reach, [1, 1, 2, 2])
    assert cov.difficulties.tolist() == [1, 2]
    np.testing.assert_allclose(cov.covered_share, [0.5, 0.5])
    # difficulty 1: per-scenario shares 2/3 and 0 -> mean 1/3, std 1/3
    np.testing.assert_allclose(cov.demo_share_mean, [1 / 3, 1 / 3])
    np.testing.assert_allclose(cov.demo_share_std, [1 / 3, 1 / 3])


# --------------------------------------------------------------------------- the 2014 protocol

from math import comb  # noqa: E402

from pbd_model.analysis import generalization_curve_2014, sizes_2014  # noqa: E402


def test_the_2014_protocol_uses_ten_sizes_from_10_to_100_percent_of_the_fixes():
    assert sizes_2014(155).tolist() == [16, 31, 46, 62, 78, 93, 108, 124, 140, 155]
    assert sizes_2014(5).tolist() == [1, 1, 2, 2, 2, 3, 4, 4, 4, 5]


def test_the_2014_curve_matches_the_hypergeometric_chance_of_a_subset_hitting_a_reachable_demo():
    d = 20
    reach = np.zeros((d, 3), bool)
    reach[:1, 0] = True  # 1 of 20
    reach[:5, 1] = True  # 5 of 20
    reach[:, 2] = True  # all
    c = generalization_curve_2014(reach, [1, 2, 3], runs=4000, rng=np.random.default_rng(0))
    for g, k in enumerate((1, 5, 20)):
        exact = [1 - comb(d - k, n) / comb(d, n) for n in c.n]
        np.testing.assert_allclose(c.mean[g], exact, atol=0.03)
    np.testing.assert_allclose(c.mean[:, -1], 1.0)


def test_subsets_drawn_per_scenario_shrink_the_run_to_run_spread_against_one_shared_draw():
    reach = np.zeros((10, 25), bool)
    reach[0, :] = True  # 25 scenarios, all reached by the same one demonstration
    group = np.ones(25, dtype=np.int64)
    ours = generalization_curve(reach, group, resamples=2000, rng=np.random.default_rng(1))
    theirs = generalization_curve_2014(reach, group, runs=2000, rng=np.random.default_rng(2))
    n = int(theirs.n[4])  # 5 of 10: p = 0.5
    assert n == 5
    np.testing.assert_allclose(ours.std[0, n - 1], 0.5, atol=0.03)  # all or nothing per run
    np.testing.assert_allclose(theirs.std[0, 4], 0.5 / np.sqrt(25), atol=0.02)  # binomial / 25


def test_the_2014_curve_is_reproducible_and_rejects_bad_input():
    rng = np.random.default_rng(5)
    reach = rng.random((30, 20)) < 0.1
    grp = rng.integers(1, 4, 20)
    a = generalization_curve_2014(reach, grp, runs=30, rng=np.random.default_rng(7))
    b = generalization_curve_2014(reach, grp, runs=30, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.std, b.std)
    with pytest.raises(ValidationError, match=r"group\.shape"):
        generalization_curve_2014(reach, grp[:3], rng=np.random.default_rng(0))
