"""The 2014 scenario generator: its stated distributions (KS tests on large samples), the reach
prior, the overlap rule that re-draws only the new object, and re-sampling to a file's target."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pbd_model.errors import ValidationError
from pbd_model.sampling2014 import (
    REACH_RADIUS_M,
    Generator2014,
    draw_objects_2014,
    footprints_overlap_2014,
    sample_file_2014,
    sample_scenario_2014,
    within_reach_prior_2014,
)

ROOTS = ((0.05, -0.188), (0.05, 0.188))  # PR2 upper_arm_roll_link x, y at shoulder pan 0 [m]
GEN = Generator2014(table_height_m=0.5945, arm_roots_xy_m=ROOTS)
P_CRIT = 1e-3  # a correct sampler fails a KS test at this level once in 1000 runs


def test_a_large_raw_sample_has_the_stated_position_and_orientation_distributions():
    xy, q = draw_objects_2014(40_000, np.random.default_rng(1))
    assert stats.kstest(xy[:, 0], stats.uniform(0.40, 0.60).cdf).pvalue > P_CRIT
    assert stats.kstest(xy[:, 1], stats.uniform(-0.48, 1.05).cdf).pvalue > P_CRIT
    assert stats.kstest(q[:, 2], stats.uniform(0.0, 1.0).cdf).pvalue > P_CRIT
    np.testing.assert_allclose(q[:, 3], np.sqrt(1 - q[:, 2] ** 2))
    np.testing.assert_array_equal(q[:, :2], 0.0)
    yaw = 2 * np.arctan2(q[:, 2], q[:, 3])
    assert yaw.min() >= 0 and yaw.max() <= np.pi
    # yaw = 2 asin(qz): CDF sin(yaw / 2) on [0, pi], not uniform
    assert stats.kstest(yaw, lambda a: np.sin(np.clip(a, 0, np.pi) / 2)).pvalue > P_CRIT
    assert stats.kstest(yaw, stats.uniform(0, np.pi).cdf).pvalue < 1e-6


def test_the_reach_prior_is_a_planar_radius_from_both_arm_roots():
    dims = np.array([0.3, 0.4, 0.0 + 1e-9])  # |dims| / 2 = 0.25
    r = REACH_RADIUS_M + 0.25
    inside = (0.05 + np.sqrt(r**2 - 0.188**2) - 1e-6, 0.0)  # on the x axis, just inside both
    outside = (inside[0] + 2e-6, 0.0)
    np.testing.assert_array_equal(within_reach_prior_2014([inside, outside], dims, ROOTS), [True, False])
    # within reach of the right root (y = -0.188) but not of the left one (y = +0.188)
    right_only = (0.05, -0.188 - r + 0.3)
    assert np.hypot(0, right_only[1] + 0.188) <= r < np.hypot(0, right_only[1] - 0.188)
    assert within_reach_prior_2014([right_only], dims, ROOTS).tolist() == [False]


def test_objects_overlap_when_centres_are_closer_than_the_half_diagonals():
    a, b = np.array([0.3, 0.4, 0.1]), np.array([0.6, 0.8, 0.1])  # half diagonals 0.25 and 0.5
    got = footprints_overlap_2014([[0.7499, 0.0], [0.75, 0.0]], a, [0.0, 0.0], b)
    assert got.tolist() == [True, False]


def test_a_large_sample_of_scenarios_keeps_the_prior_and_the_overlap_rule():
    dims = np.array([[0.14, 0.10, 0.07], [0.20, 0.15, 0.10], [0.3, 0.25, 0.1]])
    rng = np.random.default_rng(2)
    poses = np.stack([sample_scenario_2014(dims, rng, GEN) for _ in range(1500)])  # (S, 3, 7)
    for i in range(3):
        assert within_reach_prior_2014(poses[:, i, :2], dims[i], ROOTS).all()
        np.testing.assert_allclose(poses[:, i, 2], GEN.table_height_m + dims[i, 2] / 2)
    for i in range(3):
        for j in range(i):
            gap = np.linalg.norm(poses[:, i, :2] - poses[:, j, :2], axis=1)
            assert (gap >= np.hypot(*dims[i, :2]) / 2 + np.hypot(*dims[j, :2]) / 2).all()
    # the orientation is never conditioned: still qz ~ U(0, 1) for every object
    assert stats.kstest(poses[:, :, 5].ravel(), stats.uniform(0, 1).cdf).pvalue > P_CRIT


def test_only_the_new_object_is_redrawn_so_the_first_keeps_the_prior_distribution():
    # big objects overlap often; the first object is placed before any other, so its position is
    # uniform on the rectangle restricted to the reach prior, whatever the later ones do
    big = np.array([[0.35, 0.35, 0.1], [0.35, 0.35, 0.1]])
    rng = np.random.default_rng(3)
    firsts = np.stack([sample_scenario_2014(big, rng, GEN)[0, :2] for _ in range(3000)])
    ref_xy, _ = draw_objects_2014(200_000, np.random.default_rng(4))
    ref = ref_xy[within_reach_prior_2014(ref_xy, big[0], ROOTS)]
    assert stats.ks_2samp(firsts[:, 0], ref[:, 0]).pvalue > P_CRIT
    assert stats.ks_2samp(firsts[:, 1], ref[:, 1]).pvalue > P_CRIT


def test_a_file_is_resampled_until_the_seed_has_exactly_the_target_unreachable_poses():
    dims = np.array([[0.14, 0.10, 0.07]])

    def oracle(p):  # seed step k reachable iff x < 0.5 + 0.1 k: unreachable count grows with x
        return p[:, 0, 0][:, None] < 0.5 + 0.1 * np.arange(5)[None, :]

    rng = np.random.default_rng(5)
    for target in (1, 3, 5):
        got = sample_file_2014(dims, target, oracle, rng, GEN)
        assert got.unreachable == target == int((~oracle(got.landmark_poses[None])[0]).sum())
        assert got.scenarios_drawn >= 1
    with pytest.raises(ValidationError, match="target"):
        sample_file_2014(dims, 6, oracle, rng, Generator2014(0.6, ROOTS, max_scenarios=50))
    with pytest.raises(ValidationError, match="arm_roots_xy_m"):
        Generator2014(0.6, ((0.0, 0.0),))  # type: ignore[arg-type]  # a wrong type on purpose
