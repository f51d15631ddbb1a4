"""Scenario sampling, the three discard rules, difficulty, balanced and incremental queries."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pbd_model.active import (
    CandidatePool,
    DiscardReason,
    SamplerSettings,
    balanced_allocation,
    classify_scenarios,
    coverage,
    difficulty,
    footprints_overlap,
    landmark_kernel,
    landmarks_overlap,
    next_query,
    pattern_generalisation,
    sample_landmark_poses,
    sample_query_candidates,
    select_balanced,
    simulate_queries,
)
from pbd_model.errors import ValidationError
from pbd_model.geometry import invert, quat_from_rpy, quat_to_rpy, transform_points


def make_settings(**overrides) -> SamplerSettings:
    values = dict(
        x_min_m=0.3, x_max_m=1.1, y_min_m=-0.6, y_max_m=0.6, table_height_m=0.7,
        per_difficulty=20, random_seed=3,
    )
    values.update(overrides)
    return SamplerSettings(**values)


def box(x, y, yaw=0.0, z=0.0):
    return np.concatenate([[x, y, z], quat_from_rpy(0.0, 0.0, yaw)])


# A seed of five steps relative to one landmark; the robot reaches a disc of radius REACH_M.
REACH_M = 0.8
OFFSETS = np.array([[0.15, 0, 0.1], [0.05, 0, 0.02], [0, 0, 0.05], [-0.1, 0.1, 0.1], [-0.2, 0.0, 0.15]])
DIMS = np.array([[0.1, 0.06, 0.1]])


def disc_oracle(landmark_poses):
    p = transform_points(landmark_poses[:, :1, :], OFFSETS[None])
    return np.linalg.norm(p[..., :2], axis=-1) <= REACH_M


# --------------------------------------------------------------------------- settings


def test_settings_round_trip_through_an_event_record():
    s = make_settings()
    rec = s.as_record()
    assert all(isinstance(v, int | float) for v in rec.values())
    assert rec["random_seed"] == 3
    assert SamplerSettings.from_record(rec) == s


@pytest.mark.parametrize(
    ("overrides", "field", "shown"),
    [
        (dict(x_max_m=0.3), "x_max_m", "0.3"),  # empty region
        (dict(y_min_m=0.7), "y_max_m", "0.6"),
        (dict(table_height_m=float("nan")), "table_height_m", "nan"),
        (dict(x_min_m=float("-inf")), "x_min_m", "-inf"),
        (dict(per_difficulty=-1), "per_difficulty", "-1"),
        (dict(random_seed=True), "random_seed", "True"),
        (dict(max_draws=0), "max_draws", "0"),
    ],
)
def test_settings_reject_bad_values_naming_field_and_value(overrides, field, shown):
    with pytest.raises(ValidationError) as err:
        make_settings(**overrides)
    assert f"{field}={shown}" in str(err.value)


# --------------------------------------------------------------------------- the prior


def test_prior_places_boxes_on_the_table_inside_the_region():
    s = make_settings()
    dims = np.array([[0.1, 0.06, 0.1], [0.3, 0.2, 0.04]])
    poses = sample_landmark_poses(s, dims, 5000, np.random.default_rng(0))
    assert poses.shape == (5000, 2, 7)
    np.testing.assert_allclose(poses[..., 2], np.broadcast_to(s.table_height_m + dims[:, 2] / 2, (5000, 2)))
    assert (poses[..., 0] >= 0.3).all() and (poses[..., 0] <= 1.1).all()
    assert (poses[..., 1] >= -0.6).all() and (poses[..., 1] <= 0.6).all()
    rpy = quat_to_rpy(poses[..., 3:])
    np.testing.assert_allclose(rpy[..., :2], 0.0, atol=1e-12)  # resting: yaw only
    assert stats.kstest(poses[:, 0, 0], stats.uniform(0.3, 0.8).cdf).pvalue > 0.01
    assert stats.kstest(poses[:, 1, 1], stats.uniform(-0.6, 1.2).cdf).pvalue > 0.01


def test_yaw_is_uniform_over_the_whole_circle():
    poses = sample_landmark_poses(make_settings(), DIMS, 20000, np.random.default_rng(11))
    yaw = quat_to_rpy(poses[:, 0, 3:])[:, 2]
    assert stats.kstest(yaw, stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > 0.01
    # The test can fail: yaw restricted to a half circle is rejected.
    assert stats.kstest(np.abs(yaw), stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue < 1e-6


# --------------------------------------------------------------------------- overlap (rule 1)


def _clip_area(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection area of two convex CCW polygons (Sutherland-Hodgman), the test's reference."""
    out = list(a)
    for i in range(len(b)):
        p, q = b[i], b[(i + 1) % len(b)]
        inside = [(q[0] - p[0]) * (v[1] - p[1]) - (q[1] - p[1]) * (v[0] - p[0]) >= 0 for v in out]
        nxt = []
        for k in range(len(out)):
            u, v = out[k], out[(k + 1) % len(out)]
            if inside[k]:
                nxt.append(u)
            if inside[k] != inside[(k + 1) % len(out)]:
                d1 = (q[0] - p[0]) * (u[1] - p[1]) - (q[1] - p[1]) * (u[0] - p[0])
                d2 = (q[0] - p[0]) * (v[1] - p[1]) - (q[1] - p[1]) * (v[0] - p[0])
                nxt.append(u + (v - u) * d1 / (d1 - d2))
        out = nxt
        if not out:
            return 0.0
    x, y = np.array(out).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _corners(x, y, yaw, l, w):
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-l, -w], [l, -w], [l, w], [-l, w]]) / 2
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def test_footprint_overlap_hand_cases():
    d = np.array([0.1, 0.1, 0.05])
    assert not footprints_overlap(box(0, 0), d, box(0.11, 0), d)  # 1 cm gap
    assert footprints_overlap(box(0, 0), d, box(0.1, 0), d)  # touching edges count
    assert footprints_overlap(box(0, 0), d, box(0.05, 0.05), d)
    assert footprints_overlap(box(0, 0), np.array([0.4, 0.4, 0.1]), box(0.01, 0.02, 0.7), d)  # inside
    # A 45-degree square whose axis-aligned bounds overlap the other's but whose footprint does not:
    # only the rotated box's own axes separate them.
    diag = 0.1 * np.sqrt(2) / 2
    assert not footprints_overlap(box(0, 0), d, box(0.05 + diag + 0.005, 0.05 + 0.02, np.pi / 4), d)
    # Yaw is taken modulo the box's symmetry: turning by pi changes nothing.
    assert footprints_overlap(box(0, 0, np.pi), np.array([0.3, 0.02, 0.1]), box(0.14, 0.0, 0.0), d)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(*[st.floats(-0.3, 0.3)] * 2, st.floats(-np.pi, np.pi), *[st.floats(0.02, 0.3)] * 2),
    st.tuples(*[st.floats(-0.3, 0.3)] * 2, st.floats(-np.pi, np.pi), *[st.floats(0.02, 0.3)] * 2),
)
def test_footprint_overlap_agrees_with_polygon_clipping(a, b):
    area = _clip_area(_corners(*a), _corners(*b))
    got = bool(footprints_overlap(box(a[0], a[1], a[2]), [a[3], a[4], 0.1], box(b[0], b[1], b[2]),
                                  [b[3], b[4], 0.1]))
    if area > 1e-9:
        assert got
    elif got:  # SAT says they meet: the reference must find them touching (area ~ 0, not apart)
        grown = [_corners(*r[:3], r[3] + 1e-6, r[4] + 1e-6) for r in (a, b)]
        assert _clip_area(*grown) > 0.0


def test_landmarks_overlap_checks_every_pair():
    dims = np.array([[0.1, 0.1, 0.1], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])
    apart = np.stack([box(0, 0), box(0.5, 0), box(0, 0.5)])
    third_on_first = np.stack([box(0, 0), box(0.5, 0), box(0.05, 0.0)])
    np.testing.assert_array_equal(landmarks_overlap(np.stack([apart, third_on_first]), dims), [False, True])
    assert not landmarks_overlap(apart[None, :1], dims[:1]).any()  # one landmark never overlaps


# --------------------------------------------------------------------------- discard rules


def test_classify_scenarios_names_each_discard_rule():
    overlap = np.array([True, False, False, False, True])
    reach = np.array([[True, False], [True, True], [False, False], [True, False], [True, True]])
    got = classify_scenarios(overlap, reach).tolist()
    assert got == [DiscardReason.OVERLAP, DiscardReason.ALL_REACHABLE, DiscardReason.NONE_REACHABLE, None,
                   DiscardReason.OVERLAP]
    np.testing.assert_array_equal(difficulty(reach), [1, 0, 2, 1, 0])


def test_sampler_applies_all_three_discard_rules_and_grades_difficulty():
    # Two landmarks crowded into a small region: many draws overlap.
    dims = np.array([[0.25, 0.2, 0.1], [0.25, 0.2, 0.1]])
    calls: list[np.ndarray] = []

    def oracle(poses):
        calls.append(poses)
        return disc_oracle(poses)

    s = make_settings(x_min_m=0.4, x_max_m=1.0, y_min_m=-0.3, y_max_m=0.3, per_difficulty=15)
    pool = sample_query_candidates(s, dims, oracle)
    assert isinstance(pool, CandidatePool)
    for reason in DiscardReason:
        assert pool.discarded[reason] > 0, reason
    # The oracle only ever sees non-overlapping scenarios.
    seen = np.concatenate(calls)
    assert not landmarks_overlap(seen, dims).any()
    assert not landmarks_overlap(pool.landmark_poses, dims).any()
    reach = pool.seed_reachable
    assert reach.any(axis=1).all() and not reach.all(axis=1).any()
    np.testing.assert_array_equal(pool.difficulty, (~reach).sum(axis=1))
    np.testing.assert_array_equal(reach, disc_oracle(pool.landmark_poses))
    assert pool.counts_by_difficulty() == {1: 15, 2: 15, 3: 15, 4: 15}
    assert pool.n_drawn == sum(pool.discarded.values()) + pool.n_surplus + len(pool.difficulty)


def test_sampler_is_reproducible_from_the_stored_settings():
    a = sample_query_candidates(make_settings(), DIMS, disc_oracle)
    b = sample_query_candidates(SamplerSettings.from_record(make_settings().as_record()), DIMS, disc_oracle)
    c = sample_query_candidates(make_settings(random_seed=4), DIMS, disc_oracle)
    np.testing.assert_array_equal(a.landmark_poses, b.landmark_poses)
    assert not np.array_equal(a.landmark_poses, c.landmark_poses)
    with pytest.raises(ValueError, match="read-only"):
        a.difficulty[0] = 3


def test_sampler_stops_at_max_draws_when_a_difficulty_cannot_occur():
    def two_by_two(poses):  # steps 0-1 and 2-3 are always reachable together: odd counts never occur
        r = disc_oracle(poses)[:, :2]
        return np.repeat(r, 2, axis=1)

    pool = sample_query_candidates(make_settings(max_draws=3000, batch_size=500), DIMS, two_by_two)
    counts = pool.counts_by_difficulty()
    assert pool.n_drawn == 3000
    assert counts[1] == counts[3] == 0 and counts[2] == 20


def test_sampler_rejects_a_bad_oracle_and_bad_dimensions():
    with pytest.raises(ValidationError, match="oracle"):
        sample_query_candidates(make_settings(), DIMS, lambda p: np.ones((p.shape[0], 5), dtype=np.int64))
    with pytest.raises(ValidationError, match="oracle"):
        sample_query_candidates(make_settings(), DIMS, lambda p: np.ones((1, 5), dtype=bool))
    with pytest.raises(ValidationError, match=r"landmark_dims\[0\]\.w=-0\.06"):
        sample_query_candidates(make_settings(), [[0.1, -0.06, 0.1]], disc_oracle)
    with pytest.raises(ValidationError, match=r"landmark_dims\[0\]\.h=nan"):
        sample_query_candidates(make_settings(), [[0.1, 0.06, np.nan]], disc_oracle)


# --------------------------------------------------------------------------- balanced batch


def test_balanced_allocation_is_even_and_redistributes_what_a_level_lacks():
    assert balanced_allocation({1: 10, 2: 10, 3: 10}, 15) == {1: 5, 2: 5, 3: 5}
    assert balanced_allocation({1: 10, 2: 10, 3: 10}, 16) == {1: 6, 2: 5, 3: 5}  # easiest first
    assert balanced_allocation({1: 2, 2: 10, 3: 10}, 15) == {1: 2, 2: 7, 3: 6}
    assert balanced_allocation({1: 2, 2: 1}, 10) == {1: 2, 2: 1}
    # The paper's success tests for actions 2 and 3: 10 scenarios, 2 of each difficulty 1-5.
    assert balanced_allocation({d: 20 for d in range(1, 6)}, 10) == {d: 2 for d in range(1, 6)}


def test_select_balanced_returns_the_allocation_sorted_by_difficulty():
    rng = np.random.default_rng(5)
    diff = rng.integers(1, 5, 200)
    picked = select_balanced(diff, 12, np.random.default_rng(0))
    assert len(set(picked.tolist())) == 12
    assert np.bincount(diff[picked], minlength=5)[1:].tolist() == [3, 3, 3, 3]
    assert (np.diff(diff[picked]) >= 0).all()
    np.testing.assert_array_equal(picked, select_balanced(diff, 12, np.random.default_rng(0)))
    assert not np.array_equal(picked, select_balanced(diff, 12, np.random.default_rng(1)))
    assert len(select_balanced(diff[:5], 50, rng)) == 5  # a budget beyond the pool takes all
    assert len(select_balanced(diff, 0, rng)) == 0


def test_select_balanced_rejects_a_negative_or_fractional_budget():
    with pytest.raises(ValidationError, match="budget=-1"):
        select_balanced(np.array([1, 2]), -1, np.random.default_rng(0))
    with pytest.raises(ValidationError, match=r"budget=2\.5"):
        select_balanced(np.array([1, 2]), 2.5, np.random.default_rng(0))
    with pytest.raises(ValidationError, match="rng"):
        select_balanced(np.array([1, 2]), 1, 7)


# --------------------------------------------------------------------------- incremental queries


def test_pattern_generalisation_hand_example():
    u = np.array([[1, 0, 0], [1, 1, 0], [0, 1, 1], [0, 0, 0]], dtype=bool)
    g = pattern_generalisation(u, u)
    expected = np.array([
        [1.0, 0.0, 0.0, 1.0],
        [0.5, 1.0, 0.0, 1.0],  # a fix for {0, 1} is modelled to cover {0} half the time
        [0.0, 0.0, 1.0, 1.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    np.testing.assert_allclose(g, expected)


def test_next_query_maximises_expected_new_coverage_and_respects_availability():
    g = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(0)
    assert next_query(g, np.zeros(3, bool), np.ones(3, bool), rng) == 1
    assert next_query(g, np.zeros(3, bool), np.array([True, False, True]), rng) == 0
    assert next_query(g, np.array([True, True, False]), np.array([True, False, True]), rng) == 2
    assert next_query(g, np.ones(3, bool), np.ones(3, bool), rng) is None  # everything covered
    assert next_query(g, np.array([True, True, False]), np.ones(3, bool), rng, coverage_threshold=0.6) is None
    assert next_query(g, np.zeros(3, bool), np.zeros(3, bool), rng) is None  # nothing left to ask
    # A model that expects nothing falls back to a uniform choice among the available.
    picks = {next_query(np.zeros((3, 3)), np.zeros(3, bool), np.ones(3, bool), rng) for _ in range(50)}
    assert picks == {0, 1, 2}
    with pytest.raises(ValidationError, match=r"coverage_threshold=1\.5"):
        next_query(g, np.zeros(3, bool), np.ones(3, bool), rng, coverage_threshold=1.5)


def _simulated_crowd_outcome(pool: CandidatePool) -> np.ndarray:
    """(Nq, Nq) bool: the fix a worker makes in q (each unreachable step pulled radially to 95 % of
    the reach) is reachable in scenario t; the ground truth the strategies are played against."""
    lm = pool.landmark_poses[:, 0, :]
    a = transform_points(lm[:, None, :], OFFSETS[None])
    scale = np.where(~pool.seed_reachable, 0.95 * REACH_M / np.linalg.norm(a[..., :2], axis=-1), 1.0)
    a[..., :2] *= scale[..., None]
    fixes = transform_points(invert(lm)[:, None, :], a)  # (Nq, J, 3) relative to the landmark
    absolute = transform_points(lm[None, :, None, :], fixes[:, None, :, :])  # (Nq, Nt, J, 3)
    return (np.linalg.norm(absolute[..., :2], axis=-1) <= REACH_M + 1e-9).all(axis=-1)


def test_incremental_queries_cover_more_scenarios_than_random_queries():
    pool = sample_query_candidates(make_settings(per_difficulty=40), DIMS, disc_oracle)
    truth = _simulated_crowd_outcome(pool)
    assert truth.diagonal().all()  # every fix works where it was made
    u = ~pool.seed_reachable
    model = pattern_generalisation(u, u)
    budget = 5
    order, curve = simulate_queries(truth, budget, np.random.default_rng(0), strategy="incremental",
                                    generalisation=model)
    assert len(order) == budget and len(set(order.tolist())) == budget
    assert (np.diff(curve) >= 0).all()
    np.testing.assert_allclose(curve[-1], coverage(truth[order]).mean())
    random_final = np.array([
        simulate_queries(truth, budget, np.random.default_rng(i), strategy="random")[1][-1]
        for i in range(200)
    ])
    balanced_final = np.array([
        truth[select_balanced(pool.difficulty, budget, np.random.default_rng(i))].any(axis=0).mean()
        for i in range(200)
    ])
    assert curve[-1] > np.quantile(random_final, 0.99)
    assert curve[-1] > random_final.mean() + 0.2
    assert curve[-1] > np.quantile(balanced_final, 0.99)
    # With the landmark kernel the model still beats random.
    kernel = landmark_kernel(pool.landmark_poses, pool.landmark_poses)
    _, curve_k = simulate_queries(truth, budget, np.random.default_rng(0), strategy="incremental",
                                  generalisation=model * kernel)
    assert curve_k[-1] > random_final.mean() + 0.2


def test_incremental_never_asks_a_scenario_a_fix_already_reaches():
    truth = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]], dtype=bool)
    model = np.full((3, 3), 0.1)
    model[0] = 1.0
    order, curve = simulate_queries(truth, 3, np.random.default_rng(0), strategy="incremental",
                                    generalisation=model)
    assert order.tolist() == [0, 2]  # 1 was solved by the fix from 0; then everything is covered
    np.testing.assert_allclose(curve, [0.0, 2 / 3, 1.0])


def test_simulate_queries_rejects_bad_input():
    truth = np.eye(3, dtype=bool)
    rng = np.random.default_rng(0)
    with pytest.raises(ValidationError, match="budget=-2"):
        simulate_queries(truth, -2, rng, strategy="random")
    with pytest.raises(ValidationError, match="strategy='greedy'"):
        simulate_queries(truth, 1, rng, strategy="greedy")
    with pytest.raises(ValidationError, match="generalisation=None"):
        simulate_queries(truth, 1, rng, strategy="incremental")
    with pytest.raises(ValidationError, match=r"outcome.dtype"):
        simulate_queries(truth.astype(float), 1, rng, strategy="random")
