"""Score functions s_o, s_d, s_c (equations 1-3) and the selection of demonstrations to execute."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_model.action import Arm, Demonstration, FrameRef, Step
from pbd_model.errors import ValidationError
from pbd_model.geometry import compose, quat_from_rpy
from pbd_model.landmarks import Landmark
from pbd_model.scoring import (
    MIN_OFFSET_M,
    ROTATION_WEIGHT_M_PER_RAD,
    STUDY_BASE_STEP_WEIGHT,
    UNMATCHED_STEP_TERM,
    OrdinalConfidence,
    SeedDistance,
    align_to_seed,
    compactness_sum,
    demonstration_s_c,
    demonstration_s_d,
    s_c,
    s_d,
    s_o,
    seed_distance,
    seed_distance_terms,
    select_best,
    select_top_k,
    selection_keys,
)


def pose(x=0.0, y=0.0, z=0.0, yaw=0.0):
    return np.concatenate([[x, y, z], quat_from_rpy(0.0, 0.0, yaw)])


# --------------------------------------------------------------------------- s_o


def test_s_o_maps_percent_to_unit_interval_and_keeps_missing_as_nan():
    out = s_o([100, 0, 35.5, None, float("nan")])
    np.testing.assert_allclose(out[:3], [1.0, 0.0, 0.355])
    assert np.isnan(out[3:]).all()


def test_s_o_maps_the_ordinal_scale_fail_maybe_success():
    out = s_o(["fail", OrdinalConfidence.MAYBE, " Success "], scale="ordinal")
    np.testing.assert_array_equal(out, [0.0, 0.5, 1.0])


@pytest.mark.parametrize(
    ("values", "scale", "field", "shown"),
    [
        ([50, 101], "percent", "confidences[1]", "101"),
        ([-1], "percent", "confidences[0]", "-1"),
        ([float("inf")], "percent", "confidences[0]", "inf"),
        (["sure"], "ordinal", "confidences[0]", "'sure'"),
        ([50], "stars", "scale", "'stars'"),
    ],
)
def test_s_o_rejects_bad_confidences_naming_the_position_and_value(values, scale, field, shown):
    with pytest.raises(ValidationError) as err:
        s_o(values, scale=scale)
    assert field in str(err.value) and shown in str(err.value)


# --------------------------------------------------------------------------- s_d


SEED = np.stack([pose(0.1, 0.0, 0.0), pose(0.5, 0.0, 0.0)])  # landmark-relative, base-relative
KINDS = ["landmark", "base"]


def fixed_demo():
    """Landmark step moved 2 cm in x and turned 0.5 rad; base step moved 10 cm in y."""
    return np.stack([pose(0.12, 0.0, 0.0, yaw=0.5), pose(0.5, 0.1, 0.0)])[None]


def test_s_d_pose_variant_matches_a_hand_computed_example():
    # landmark step: (0.02 m + 0.1 m/rad * 0.5 rad) / 0.1 m = 0.7; base step: 0.1 m / 0.5 m = 0.2
    assert ROTATION_WEIGHT_M_PER_RAD == 0.1
    terms = seed_distance_terms(SEED, fixed_demo(), KINDS)
    np.testing.assert_allclose(terms, [[0.7, 0.2]], atol=1e-12)
    np.testing.assert_allclose(s_d(SEED, fixed_demo(), KINDS), [1 / 0.9], atol=1e-12)


def test_s_d_study_positions_variant_ignores_rotation_and_weights_base_steps_by_six():
    # landmark step: 0.02 / 0.1 = 0.2; base step: 6.0 * 0.1 = 0.6
    assert STUDY_BASE_STEP_WEIGHT == 6.0
    terms = seed_distance_terms(SEED, fixed_demo(), KINDS, variant=SeedDistance.STUDY_POSITIONS)
    np.testing.assert_allclose(terms, [[0.2, 0.6]], atol=1e-12)
    np.testing.assert_allclose(s_d(SEED, fixed_demo(), KINDS, variant="study_positions"), [1.25])


def test_s_d_penalises_a_change_near_the_landmark_more_than_the_same_change_far_from_it():
    seed = np.stack([pose(0.05), pose(0.30)])
    near = np.stack([pose(0.06), pose(0.30)])[None]
    far = np.stack([pose(0.05), pose(0.31)])[None]
    kinds = ["landmark", "landmark"]
    for variant in SeedDistance:
        assert s_d(seed, near, kinds, variant=variant)[0] < s_d(seed, far, kinds, variant=variant)[0]


def test_s_d_of_a_copy_of_the_seed_is_infinite_and_ranks_first():
    demos = np.stack([SEED, fixed_demo()[0]])
    dist = seed_distance(SEED, demos, KINDS)
    score = s_d(SEED, demos, KINDS)
    assert dist[0] == 0.0 and score[0] == np.inf and np.isfinite(score[1])
    top = select_best(score, None, np.ones((2, 3), dtype=bool), np.random.default_rng(0))
    np.testing.assert_array_equal(top, [0, 0, 0])


def test_deleted_and_added_steps_each_add_one_unmatched_term():
    assert UNMATCHED_STEP_TERM == 1.0
    demos = np.stack([SEED, SEED])
    demos[1, 0] = np.nan  # deleted: its row may hold anything
    present = np.array([[True, True], [False, True]])
    dist = seed_distance(SEED, demos, KINDS, present=present, n_added=np.array([2, 0]))
    np.testing.assert_allclose(dist, [2.0, 1.0])


def test_a_seed_step_at_its_frames_origin_is_weighted_by_the_offset_floor():
    seed = pose(0.0)[None]
    demo = pose(0.001)[None, None]
    np.testing.assert_allclose(seed_distance(seed, demo, ["landmark"]), [0.001 / MIN_OFFSET_M])


def test_step_relative_steps_are_weighted_by_their_offset_in_the_end_effector_variants():
    seed = pose(0.2)[None]
    demo = pose(0.25)[None, None]
    for variant in (SeedDistance.POSE, SeedDistance.STUDY_POSITIONS):
        np.testing.assert_allclose(seed_distance(seed, demo, ["step"], variant=variant), [0.25])


def test_q_and_minus_q_are_the_same_orientation_for_s_d():
    demo = SEED.copy()
    demo[:, 3:] *= -1
    np.testing.assert_allclose(seed_distance(SEED, demo[None], KINDS), [0.0], atol=1e-12)


def test_seed_distance_rejects_bad_input_naming_field_and_value():
    bad = fixed_demo().copy()
    bad[0, 1, 0] = np.inf
    with pytest.raises(ValidationError, match=r"demo_poses\[0, 1\]\.x=inf"):
        seed_distance(SEED, bad, KINDS)
    with pytest.raises(ValidationError, match=r"frame_kinds\[1\]='world'"):
        seed_distance(SEED, fixed_demo(), ["landmark", "world"])
    with pytest.raises(ValidationError, match=r"demo_poses.shape"):
        seed_distance(SEED, fixed_demo()[:, :1], KINDS)
    with pytest.raises(ValidationError, match=r"variant='manhattan'"):
        seed_distance(SEED, fixed_demo(), KINDS, variant="manhattan")
    with pytest.raises(ValidationError, match=r"rotation_weight_m_per_rad=-1"):
        seed_distance(SEED, fixed_demo(), KINDS, rotation_weight_m_per_rad=-1)
    with pytest.raises(ValidationError, match=r"n_added"):
        seed_distance(SEED, fixed_demo(), KINDS, n_added=np.array([-1]))
    off_unit = fixed_demo().copy()
    off_unit[0, 0, 6] = 2.0
    with pytest.raises(ValidationError, match="quaternion norm"):
        seed_distance(SEED, off_unit, KINDS)


# --------------------------------------------------------------------------- s_c


def test_s_c_sums_offsets_of_relative_steps_only():
    demo = np.stack([pose(0.1), pose(0.0, 0.3), pose(0.5, 0.5)])[None]
    total, count = compactness_sum(demo, ["landmark", "step", "base"])
    np.testing.assert_allclose(total, [0.4])
    assert count.tolist() == [2]
    np.testing.assert_allclose(s_c(demo, ["landmark", "step", "base"]), [2.5])


def test_s_c_is_zero_without_relative_steps_and_infinite_when_all_sit_at_their_frames():
    only_base = np.stack([pose(0.5), pose(0.6)])[None]
    at_origin = np.stack([pose(0.0), pose(0.6)])[None]
    assert s_c(only_base, ["base", "base"]).tolist() == [0.0]
    assert s_c(at_origin, ["landmark", "base"]).tolist() == [np.inf]


def test_s_c_ignores_padding():
    demos = np.stack([np.stack([pose(0.2), pose(0.1)]), np.stack([pose(0.2), np.full(7, np.nan)])])
    present = np.array([[True, True], [True, False]])
    np.testing.assert_allclose(s_c(demos, ["landmark", "landmark"], present=present), [1 / 0.3, 5.0])


# --------------------------------------------------------------------------- demonstrations


BOX = Landmark("box", (0.1, 0.08, 0.1), pose(0.7, 0.0, 0.75))


def seed_demo():
    steps = [
        Step("s1", Arm.RIGHT, pose(-0.1, 0.0, 0.1), FrameRef.landmark("box")),
        Step("s2", Arm.RIGHT, pose(-0.02, 0.0, 0.0), FrameRef.landmark("box")),
        Step("s3", Arm.RIGHT, pose(0.0, 0.0, 0.1), FrameRef.step("s2")),
        Step("s4", Arm.RIGHT, pose(0.5, -0.3, 0.9), FrameRef.base()),
    ]
    return Demonstration("seed", steps, (BOX,))


def test_demonstration_s_d_equals_the_array_computation():
    seed = seed_demo()
    nudge = np.array([0.01, 0, 0, 0, 0, 0, 0])
    steps = [s.with_pose(s.pose_array() + nudge) if s.id == "s2" else s for s in seed.all_steps]
    demo = Demonstration("fix", steps, (BOX,))
    got = demonstration_s_d(seed, [demo])
    # s2 is 0.02 m from the box; moved 1 cm: term 0.01 / 0.02 = 0.5.
    np.testing.assert_allclose(got, [2.0])
    al = align_to_seed(seed, [demo])
    np.testing.assert_allclose(got, s_d(al.seed_poses, al.demo_poses, al.frame_kinds))


def test_steps_pair_by_id_so_reordering_changes_nothing():
    seed = seed_demo()
    steps = list(seed.all_steps)
    reordered = Demonstration("reordered", [steps[3], steps[2], steps[0], steps[1]], (BOX,))
    assert demonstration_s_d(seed, [reordered]).tolist() == [np.inf]


def test_deleting_and_duplicating_steps_count_as_unmatched():
    seed = seed_demo()
    steps = list(seed.all_steps)
    deleted = Demonstration("deleted", [steps[0], steps[1], steps[3]], (BOX,))
    duplicated = Demonstration("dup", [*steps, steps[3].with_id("s4-copy")], (BOX,))
    np.testing.assert_allclose(demonstration_s_d(seed, [deleted, duplicated]), [1.0, 1.0])


def test_a_step_moved_to_another_frame_is_compared_in_the_seeds_frame():
    seed = seed_demo()
    steps = list(seed.all_steps)
    # s1 re-expressed in base at the same absolute pose in the recorded scene: no change.
    absolute = compose(BOX.pose_array(), steps[0].pose_array())
    same = Demonstration("same", [Step("s1", Arm.RIGHT, absolute, FrameRef.base()), *steps[1:]], (BOX,))
    assert demonstration_s_d(seed, [same]).tolist() == [np.inf]
    # ... and 3 cm higher: term 0.03 / |(-0.1, 0, 0.1)|.
    higher = absolute + np.array([0, 0, 0.03, 0, 0, 0, 0])
    moved = Demonstration("moved", [Step("s1", Arm.RIGHT, higher, FrameRef.base()), *steps[1:]], (BOX,))
    np.testing.assert_allclose(demonstration_s_d(seed, [moved]), [np.hypot(0.1, 0.1) / 0.03])


def test_demonstration_s_c_counts_landmark_and_step_frames():
    got = demonstration_s_c([seed_demo()])
    np.testing.assert_allclose(got, [1.0 / (np.hypot(0.1, 0.1) + 0.02 + 0.1)])


# --------------------------------------------------------------------------- selection


def test_selection_ranks_by_score_then_tiebreak_then_random():
    scores = np.array([1.0, 1.0, 1.0, 0.5, np.nan])
    tiebreak = np.array([2.0, 3.0, 2.0, 9.0, 9.0])
    np.testing.assert_array_equal(selection_keys(scores, tiebreak), [1, 0, 1, 2, 3])
    reach = np.ones((5, 400), dtype=bool)
    top = select_top_k(scores, tiebreak, reach, 5, np.random.default_rng(7))
    assert (top[:, 0] == 1).all() and (top[:, 3] == 3).all() and (top[:, 4] == 4).all()
    # demos 0 and 2 tie exactly: broken at random, independently per scenario.
    assert set(top[:, 1]) == {0, 2}
    share = (top[:, 1] == 0).mean()
    assert 0.4 < share < 0.6


def test_selection_only_picks_reachable_demonstrations_and_pads_with_minus_one():
    scores = np.array([0.9, 0.8, 0.7])
    reach = np.array([[False, True, False], [True, True, False], [True, False, False]])
    top = select_top_k(scores, None, reach, 2, np.random.default_rng(0))
    np.testing.assert_array_equal(top, [[1, 2], [0, 1], [-1, -1]])
    np.testing.assert_array_equal(select_best(scores, None, reach, np.random.default_rng(0)), [1, 0, -1])
    assert select_top_k(scores, None, reach, 5, np.random.default_rng(0)).shape == (3, 5)
    assert select_top_k(scores, None, reach, 0, np.random.default_rng(0)).shape == (3, 0)


def test_tie_breaking_is_reproducible_from_the_seed():
    rng_scores = np.random.default_rng(1)
    scores = rng_scores.integers(0, 3, 50).astype(float)  # many ties
    reach = rng_scores.random((50, 30)) < 0.5
    a = select_top_k(scores, None, reach, 5, np.random.default_rng(42))
    b = select_top_k(scores, None, reach, 5, np.random.default_rng(42))
    c = select_top_k(scores, None, reach, 5, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 12).flatmap(
        lambda d: st.tuples(
            st.lists(st.sampled_from([0.0, 0.5, 1.0, np.inf, np.nan]), min_size=d, max_size=d),
            st.lists(st.sampled_from([0.0, 1.0, 2.0]), min_size=d, max_size=d),
            st.lists(st.lists(st.booleans(), min_size=4, max_size=4), min_size=d, max_size=d),
            st.integers(0, d + 2),
            st.integers(0, 2**32 - 1),
        )
    )
)
def test_top_k_agrees_with_sorting_every_scenario(case):
    scores, tiebreak, reach, k, seed = case
    scores, tiebreak, reach = np.array(scores), np.array(tiebreak), np.array(reach, dtype=bool)
    top = select_top_k(scores, tiebreak, reach, k, np.random.default_rng(seed))
    rank = selection_keys(scores, tiebreak)
    for s in range(reach.shape[1]):
        ok = np.flatnonzero(reach[:, s])
        got = top[s][top[s] >= 0]
        assert len(got) == min(k, len(ok)) and (top[s][len(got):] == -1).all()
        assert set(got) <= set(ok) and len(set(got)) == len(got)
        assert (np.diff(rank[got]) >= 0).all()
        if len(got):  # nothing better than the last pick was left out
            worst = rank[got[-1]]
            assert set(ok[rank[ok] < worst]) <= set(got)


def test_selection_rejects_bad_input_naming_field_and_value():
    scores = np.array([1.0, 0.5])
    reach = np.ones((2, 3), dtype=bool)
    rng = np.random.default_rng(0)
    with pytest.raises(ValidationError, match=r"k=-1"):
        select_top_k(scores, None, reach, -1, rng)
    with pytest.raises(ValidationError, match=r"k=1\.5"):
        select_top_k(scores, None, reach, 1.5, rng)
    with pytest.raises(ValidationError, match=r"reachable.dtype='int64'"):
        select_top_k(scores, None, reach.astype(np.int64), 1, rng)
    with pytest.raises(ValidationError, match=r"reachable.shape=\(3, 2\)"):
        select_top_k(scores, None, reach.T, 1, rng)
    with pytest.raises(ValidationError, match=r"tiebreak.shape=\(3,\)"):
        select_top_k(scores, np.zeros(3), reach, 1, rng)
    with pytest.raises(ValidationError, match=r"rng='int'"):
        select_top_k(scores, None, reach, 1, 0)


def test_selection_scales_to_the_study_size():
    rng = np.random.default_rng(0)
    scores = rng.integers(0, 11, 465) / 10.0
    reach = rng.random((465, 1500)) < 0.1
    top = select_top_k(scores, np.zeros(465), reach, 5, rng)
    assert top.shape == (1500, 5)


# --------------------------------------------------------------------------- score-function variants

from pbd_model.scoring import (  # noqa: E402
    MARKER_OFFSET_M,
    PAPER_EQUATIONS,
    SCORE_FUNCTIONS,
    STUDY_CODE_2014,
    marker_points,
)


def test_the_marker_point_sits_9_cm_along_the_grippers_own_x_axis():
    p = np.stack([pose(1.0, 2.0, 3.0), pose(1.0, 2.0, 3.0, yaw=np.pi / 2)])
    np.testing.assert_allclose(marker_points(p), [[1.09, 2.0, 3.0], [1.0, 2.09, 3.0]], atol=1e-12)
    assert MARKER_OFFSET_M == 0.09


def test_the_2014_s_d_counts_a_pure_rotation_through_the_marker_lever():
    seed = np.stack([pose(0.1, 0.0, 0.0), pose(0.5, 0.0, 0.0)])  # a landmark step, a base step
    turned = np.stack([pose(0.1, 0.0, 0.0, yaw=np.pi), pose(0.5, 0.0, 0.0)])[None]
    kinds = ["landmark", "base"]
    d_2014, _ = STUDY_CODE_2014.scores(seed, turned, kinds, sc_poses=turned, sc_kinds=np.array(kinds))
    # marker moves from (0.19, 0) to (0.01, 0): 0.18 m, weighted by 1 / |m_0| = 1 / 0.19
    np.testing.assert_allclose(d_2014, [0.18 / 0.19])
    # the end-effector-origin reading of the same weights sees no change at all
    d_ee = seed_distance(seed, turned, kinds, variant=SeedDistance.STUDY_POSITIONS)
    np.testing.assert_allclose(d_ee, [0.0])


def test_the_2014_s_d_weights_base_steps_by_six_and_landmark_steps_by_inverse_marker_offset():
    seed = np.stack([pose(0.21, 0.0, 0.0), pose(0.5, 0.0, 0.0)])
    moved = np.stack([pose(0.26, 0.0, 0.0), pose(0.5, 0.1, 0.0)])[None]
    terms = seed_distance_terms(seed, moved, ["landmark", "base"], variant="study_marker")
    np.testing.assert_allclose(terms, [[0.05 / 0.30, STUDY_BASE_STEP_WEIGHT * 0.1]])
    # a step relative to the previous step is not object-relative: weight 6.0 in the 2014 code
    terms = seed_distance_terms(seed, moved, ["step", "base"], variant="study_marker")
    np.testing.assert_allclose(terms[0, 0], STUDY_BASE_STEP_WEIGHT * 0.05)


def test_the_2014_variant_ranks_lower_totals_first_and_the_paper_variant_higher_reciprocals():
    seed = np.stack([pose(0.2, 0.0, 0.0)])
    demos = np.stack([pose(0.25, 0.0, 0.0), pose(0.2, 0.0, 0.0), pose(0.4, 0.0, 0.0)])[:, None]
    kinds = np.array(["landmark"])
    reach = np.ones((3, 1), dtype=bool)
    for fn in (PAPER_EQUATIONS, STUDY_CODE_2014):
        s_d_v, s_c_v = fn.scores(seed, demos, kinds, sc_poses=demos, sc_kinds=np.broadcast_to(kinds, (3, 1)))
        rng = np.random.default_rng(0)
        top = select_top_k(fn.ranking_key(s_d_v, "s_d"), None, reach, 3, rng)
        assert top[0].tolist() == [1, 0, 2], fn.name  # the copy, the small move, the big move
        top_c = select_top_k(fn.ranking_key(s_c_v, "s_c"), None, reach, 3, rng)
        assert top_c[0].tolist() == [1, 0, 2], fn.name  # the most compact first
    assert STUDY_CODE_2014.tiebreak("s_o", np.zeros(3)) is None
    np.testing.assert_array_equal(PAPER_EQUATIONS.tiebreak("s_o", [1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])
    assert set(SCORE_FUNCTIONS) == {"paper_equations", "study_code_2014"}


def test_the_2014_s_c_of_a_demonstration_without_relative_steps_is_the_worst():
    demos = np.stack([pose(0.5, 0.0, 0.0)])[None]
    _, s_c_v = STUDY_CODE_2014.scores(
        demos[0], demos, ["base"], sc_poses=demos, sc_kinds=np.array([["base"]])
    )
    assert s_c_v[0] == np.inf
