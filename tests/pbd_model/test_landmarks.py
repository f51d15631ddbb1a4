import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_model.errors import ValidationError
from pbd_model.geometry import identity
from pbd_model.landmarks import (
    MATCH_THRESHOLD_L1_M,
    DimensionOrder,
    Landmark,
    UnmatchedLandmark,
    comparable_dims,
    dimension_distances,
    match_landmarks,
    nearest_landmark,
)

from .demo_factories import pose

I = identity()


def lm(lid, dims, x=0.0, y=0.0):
    return Landmark(lid, dims, pose(x, y, 0.7))


def test_sorted_footprint_matches_a_box_whose_length_and_width_swapped():
    # A long box turned by 90 degrees: the detector reports (w, l, h) instead of (l, w, h).
    demo = [lm("long", (0.30, 0.10, 0.05))]
    seen = [lm("obj0", (0.10, 0.30, 0.05))]
    m = match_landmarks(demo, seen)
    assert m.order is DimensionOrder.FOOTPRINT
    assert dict(m.assignment) == {"long": "obj0"} and m.distances["long"] == 0.0
    with pytest.raises(UnmatchedLandmark, match=r"'long'.*best candidate 'obj0' at L1 0\.4000"):
        match_landmarks(demo, seen, order="fixed")


def test_footprint_never_swaps_the_height():
    assert comparable_dims((0.1, 0.3, 0.05)).tolist() == [0.3, 0.1, 0.05]
    assert dimension_distances([(0.05, 0.1, 0.3)], [(0.3, 0.1, 0.05)])[0, 0] == pytest.approx(0.5)


def test_two_similar_objects_are_matched_one_to_one():
    # Both demo boxes are closest to obj_a: a greedy per-landmark match (the original PR2 system)
    # maps both to it. The optimal assignment gives each its own object.
    demo = [lm("box1", (0.075, 0.065, 0.070)), lm("box2", (0.078, 0.066, 0.071))]
    seen = [lm("obj_a", (0.077, 0.066, 0.071)), lm("obj_b", (0.090, 0.070, 0.080))]
    dist = dimension_distances([d.dims for d in demo], [s.dims for s in seen])
    assert (dist.argmin(axis=1) == 0).all()  # the greedy choice collides
    m = match_landmarks(demo, seen)
    assert sorted(m.assignment.values()) == ["obj_a", "obj_b"]
    # and the total L1 is minimal over all one-to-one assignments
    total = sum(m.distances.values())
    best = min(dist[0, p[0]] + dist[1, p[1]] for p in itertools.permutations(range(2)))
    assert total == pytest.approx(best)


def test_one_object_for_two_similar_landmarks_leaves_one_unmatched_and_says_who_took_it():
    demo = [lm("box1", (0.075, 0.065, 0.070)), lm("box2", (0.076, 0.065, 0.070))]
    seen = [lm("obj_a", (0.075, 0.065, 0.070))]
    with pytest.raises(UnmatchedLandmark) as err:
        match_landmarks(demo, seen)
    assert "landmark 'box2'" in str(err.value) and "already matched to 'box1'" in str(err.value)
    assert err.value.unmatched == {"box2": ("obj_a", pytest.approx(0.001))}


def test_a_missing_object_is_an_error_naming_it_and_its_best_candidate():
    demo = [lm("box", (0.075, 0.065, 0.07)), lm("bin", (0.47, 0.32, 0.20))]
    seen = [lm("obj0", (0.075, 0.065, 0.07)), lm("obj1", (0.40, 0.30, 0.15))]
    with pytest.raises(UnmatchedLandmark) as err:
        match_landmarks(demo, seen)
    msg = str(err.value)
    assert "landmark 'bin' (dims 0.470 x 0.320 x 0.200 m)" in msg
    assert "best candidate 'obj1' at L1 0.1400 m" in msg and "'box'" not in msg
    with pytest.raises(UnmatchedLandmark, match=r"'box'.*no object was observed"):
        match_landmarks(demo[:1], [])


def test_threshold_is_strict_exactly_at_0_075():
    demo = [lm("box", (0.100, 0.050, 0.050))]
    at = [lm("o", (0.175, 0.050, 0.050))]  # L1 = 0.075 in decimal
    just_below = [lm("o", (0.1749, 0.050, 0.050))]
    split = [lm("o", (0.125, 0.075, 0.075))]  # 0.025 * 3 = 0.075 spread over all three
    assert MATCH_THRESHOLD_L1_M == 0.075
    with pytest.raises(UnmatchedLandmark, match=r"L1 0\.0750"):
        match_landmarks(demo, at)
    with pytest.raises(UnmatchedLandmark):
        match_landmarks(demo, split)
    assert match_landmarks(demo, just_below).assignment == {"box": "o"}
    # the threshold given with the action is the one used
    assert match_landmarks(demo, at, threshold_l1_m=0.0751).assignment == {"box": "o"}


def test_matching_prefers_more_matches_over_a_smaller_total():
    # box1 is closest to o1, but o1 is box2's only admissible object: both must be matched.
    demo = [lm("box1", (0.10, 0.10, 0.10)), lm("box2", (0.16, 0.10, 0.10))]
    seen = [lm("o1", (0.11, 0.10, 0.10)), lm("o2", (0.05, 0.10, 0.10))]
    m = match_landmarks(demo, seen)
    assert dict(m.assignment) == {"box1": "o2", "box2": "o1"}


def test_extra_observed_objects_are_ignored_and_poses_come_from_the_matched_objects():
    demo = [lm("box", (0.075, 0.065, 0.07))]
    seen = [lm("bin", (0.47, 0.32, 0.2), x=0.1), lm("o9", (0.07, 0.066, 0.07), x=0.55, y=-0.2)]
    poses = match_landmarks(demo, seen).landmark_poses()
    assert list(poses) == ["box"] and poses["box"][:2].tolist() == [0.55, -0.2]


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(*[st.floats(0.02, 0.4)] * 3), min_size=1, max_size=5),
    st.lists(st.tuples(*[st.floats(0.02, 0.4)] * 3), min_size=0, max_size=6),
    st.sampled_from(list(DimensionOrder)),
)
def test_matching_is_one_to_one_admissible_and_maximal(ref_dims, obs_dims, order):
    demo = [lm(f"r{i}", d) for i, d in enumerate(ref_dims)]
    seen = [lm(f"o{i}", d) for i, d in enumerate(obs_dims)]
    dist = dimension_distances(ref_dims, obs_dims, order) if obs_dims else np.zeros((len(demo), 0))
    admissible = dist < MATCH_THRESHOLD_L1_M - 1e-9
    # the maximum number of admissible one-to-one pairs, by brute force
    best = 0
    for k in range(len(obs_dims) + 1):
        for cols in itertools.permutations(range(len(obs_dims)), min(k, len(demo))):
            best = max(best, sum(admissible[r, c] for r, c in enumerate(cols)))
    try:
        m = match_landmarks(demo, seen, order=order)
    except UnmatchedLandmark as err:
        assert best < len(demo)
        assert len(err.unmatched) >= 1
        return
    assert best == len(demo)
    assert len(set(m.assignment.values())) == len(demo)
    for r, o in m.assignment.items():
        assert admissible[int(r[1:]), int(o[1:])]


def test_matching_validates_its_inputs():
    with pytest.raises(ValidationError, match=r"threshold_l1_m=-0\.1"):
        match_landmarks([], [], threshold_l1_m=-0.1)
    with pytest.raises(ValidationError, match=r"referenced ids=\['a'\]"):
        match_landmarks([lm("a", (0.1, 0.1, 0.1)), lm("a", (0.1, 0.1, 0.1))], [])
    with pytest.raises(ValueError, match="'diagonal'"):
        match_landmarks([], [], order="diagonal")


def test_nearest_landmark_radius_is_inclusive_and_validated():
    a, b = lm("a", (0.1, 0.1, 0.1), x=0.0), lm("b", (0.1, 0.1, 0.1), x=1.0)
    assert nearest_landmark([0.6, 0.0, 0.7], [a, b]).id == "b"
    assert nearest_landmark([0.4, 0.0, 0.7], [a, b]).id == "a"  # exactly 0.40 m
    assert nearest_landmark([0.5, 0.0, 0.7], [a, b], radius_m=0.3) is None
    assert nearest_landmark([0.5, 0.0, 0.7], []) is None
    with pytest.raises(ValidationError, match="position_base"):
        nearest_landmark([0.5, np.nan, 0.7], [a])


def test_landmark_equality_and_move():
    a = lm("a", (0.1, 0.2, 0.3))
    assert a == lm("a", (0.1, 0.2, 0.3)) and a != lm("a", (0.1, 0.2, 0.31))
    moved = a.moved_to(I)
    assert moved.id == "a" and moved.pose.child == "landmark:a" and moved.pose_array().tolist() == I.tolist()
