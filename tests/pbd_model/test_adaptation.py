import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_model.action import (
    Arm,
    Demonstration,
    EmptyDemonstration,
    FrameCycle,
    FrameKind,
    FrameRef,
    Scenario,
    UnknownFrameReference,
    resolve,
)
from pbd_model.adaptation import (
    ChangeFrame,
    Delete,
    Duplicate,
    EditKind,
    Group,
    InvalidEdit,
    MoveGroup,
    Reorder,
    SetPose,
    apply_edits,
    count_gestures,
    edit_from_record,
    fresh_step_ids,
    gestures,
)
from pbd_model.geometry import compose, from_xyz_rpy, relative, to_xyz_rpy
from pbd_model.landmarks import UnknownLandmark

from .demo_factories import demonstrations as demos
from .demo_factories import make_landmark, make_step, pick_and_place, scenario_of, scenarios_for
from .quat_assert import assert_poses_close

SETTINGS = settings(max_examples=60, deadline=None)


def by_id(demo: Demonstration, absolute: np.ndarray) -> dict[str, np.ndarray]:
    """Step id -> absolute pose(s) (last axes of `resolve`'s output)."""
    return {sid: absolute[..., i, :] for i, sid in enumerate(demo.step_ids)}


def a_scenario(data, demo) -> Scenario:
    return scenario_of(data.draw(scenarios_for(demo, n=1)), 0, "ref")


# --------------------------------------------------------------------------- properties


@SETTINGS
@given(st.data())
def test_change_frame_keeps_every_absolute_pose_in_the_given_scenario(data):
    demo = data.draw(demos())
    ref = a_scenario(data, demo)
    step = demo.step(data.draw(st.sampled_from(demo.step_ids)))
    banned = {step.id, *demo.descendants(step.id)}
    options = [FrameRef.base()] + [FrameRef.landmark(lm.id) for lm in demo.landmarks]
    options += [FrameRef.step(s.id) for s in demo.arm_steps(step.arm) if s.id not in banned]
    frame = data.draw(st.sampled_from(options))
    after = ChangeFrame(step.id, frame, "g", ref).apply(demo)
    assert after.step(step.id).frame == frame
    assert after.step_ids == demo.step_ids
    b, a = by_id(demo, resolve(demo, ref)), by_id(after, resolve(after, ref))
    for sid in demo.step_ids:
        assert_poses_close(a[sid], b[sid], 1e-9, 1e-7)


@SETTINGS
@given(st.data())
def test_reorder_keeps_ids_and_absolute_poses(data):
    demo = data.draw(demos())
    arm = data.draw(st.sampled_from(demo.arms))
    order = tuple(data.draw(st.permutations([s.id for s in demo.arm_steps(arm)])))
    after = Reorder(arm, order, "g").apply(demo)
    assert tuple(s.id for s in after.arm_steps(arm)) == order
    assert sorted(after.step_ids) == sorted(demo.step_ids)
    batch = data.draw(scenarios_for(demo, n=3))
    b, a = by_id(demo, resolve(demo, batch)), by_id(after, resolve(after, batch))
    for sid in demo.step_ids:
        np.testing.assert_array_equal(a[sid], b[sid])


@SETTINGS
@given(st.data())
def test_a_moved_group_keeps_its_internal_offsets_and_moves_its_chains_with_it(data):
    demo = data.draw(demos())
    ref = a_scenario(data, demo)
    members = data.draw(st.lists(st.sampled_from(demo.step_ids), min_size=1, unique=True))
    delta = data.draw(st.tuples(*[st.floats(-0.3, 0.3)] * 3, *[st.floats(-np.pi, np.pi)] * 3))
    edit = MoveGroup(tuple(members), *delta, gesture_id="g", scenario=ref)
    after = edit.apply(demo)
    b, a = by_id(demo, resolve(demo, ref)), by_id(after, resolve(after, ref))
    for i in members:
        for j in members:
            assert_poses_close(relative(a[i], a[j]), relative(b[i], b[j]), 1e-9, 1e-7)
    moved = set(members).union(*(demo.descendants(m) for m in members))
    motion = edit.motion_base(b[members[0]][:3])
    for sid in demo.step_ids:
        if sid in moved:
            assert_poses_close(a[sid], compose(motion, b[sid]), 1e-9, 1e-7)
        else:
            np.testing.assert_array_equal(a[sid], b[sid])
    # the pivot (the first listed step) is translated by exactly (dx, dy, dz)
    np.testing.assert_allclose(a[members[0]][:3] - b[members[0]][:3], delta[:3], atol=1e-9)


@SETTINGS
@given(st.data())
def test_duplicates_go_to_the_end_and_resolve_like_their_originals_in_every_scenario(data):
    demo = data.draw(demos())
    copied = data.draw(st.lists(st.sampled_from(demo.step_ids), min_size=1, unique=True))
    new_ids = fresh_step_ids(demo, copied)
    after = Duplicate(tuple(copied), new_ids, "g").apply(demo)
    for arm in demo.arms:
        old = [s.id for s in demo.arm_steps(arm)]
        mine = [n for c, n in zip(copied, new_ids, strict=True) if demo.step(c).arm is arm]
        assert [s.id for s in after.arm_steps(arm)] == old + mine
    batch = data.draw(scenarios_for(demo, n=3))
    b, a = by_id(demo, resolve(demo, batch)), by_id(after, resolve(after, batch))
    for sid in demo.step_ids:
        np.testing.assert_array_equal(a[sid], b[sid])
    for c, n in zip(copied, new_ids, strict=True):
        assert_poses_close(a[n], b[c], 1e-12, 1e-9)
        assert after.step(n).gripper == demo.step(c).gripper


def test_a_copied_chain_hangs_off_its_own_copy():
    demo = Demonstration("d", [make_step("a", x=0.5), make_step("b", frame=FrameRef.step("a"), z=0.1)])
    after = Duplicate(("a", "b"), ("a2", "b2"), "g").apply(demo)
    assert after.step("b2").frame == FrameRef.step("a2")
    only_b = Duplicate(("b",), ("b3",), "g").apply(demo)
    assert only_b.step("b3").frame == FrameRef.step("a")


@SETTINGS
@given(st.data())
def test_delete_keeps_the_absolute_pose_of_every_remaining_step_in_every_scenario(data):
    demo = data.draw(demos())
    if len(demo.step_ids) < 2:
        return
    n = len(demo.step_ids)
    gone = data.draw(st.lists(st.sampled_from(demo.step_ids), min_size=1, max_size=n - 1, unique=True))
    after = Delete(tuple(gone), "g").apply(demo)
    assert after.step_ids == tuple(s for s in demo.step_ids if s not in gone)
    batch = data.draw(scenarios_for(demo, n=3))
    b, a = by_id(demo, resolve(demo, batch)), by_id(after, resolve(after, batch))
    for sid in after.step_ids:
        assert_poses_close(a[sid], b[sid], 1e-9, 1e-7)
        f = after.step(sid).frame
        assert not (f.kind is FrameKind.STEP and f.target in gone)


@SETTINGS
@given(st.data())
def test_group_keeps_absolute_poses_and_then_moves_together_with_its_anchor(data):
    demo = data.draw(demos())
    arm = data.draw(st.sampled_from(demo.arms))
    seq = [s.id for s in demo.arm_steps(arm)]
    if len(seq) < 2:
        return
    start = data.draw(st.integers(0, len(seq) - 2))
    stop = data.draw(st.integers(start + 2, len(seq)))
    run = tuple(seq[start:stop])
    ref = a_scenario(data, demo)
    anchor_chain = {run[0]}
    s = demo.step(run[0])
    while s.frame.kind is FrameKind.STEP:
        anchor_chain.add(s.frame.target)
        s = demo.step(s.frame.target)
    if anchor_chain & set(run[1:]):
        with pytest.raises(FrameCycle, match="cycle"):
            Group(run, "g", ref).apply(demo)
        return
    after = Group(run, "g", ref).apply(demo)
    for prev, sid in itertools.pairwise(run):
        assert after.step(sid).frame == FrameRef.step(prev)
    b, a = by_id(demo, resolve(demo, ref)), by_id(after, resolve(after, ref))
    for sid in demo.step_ids:
        assert_poses_close(a[sid], b[sid], 1e-9, 1e-7)
    # moving the anchor moves the whole group rigidly
    anchor = after.step(run[0])
    shift = from_xyz_rpy([0.05, -0.1, 0.02, 0.0, 0.0, 0.3])
    x, y, z, r, p, yw = to_xyz_rpy(compose(shift, anchor.pose_array()))
    moved = SetPose(run[0], x, y, z, r, p, yw, "g2").apply(after)
    m = by_id(moved, resolve(moved, ref))
    for i in run:
        for j in run:
            assert_poses_close(relative(m[i], m[j]), relative(a[i], a[j]), 1e-9, 1e-7)


@SETTINGS
@given(st.data())
def test_edits_round_trip_through_flat_records(data):
    demo = data.draw(demos())
    ref = a_scenario(data, demo)
    sid = data.draw(st.sampled_from(demo.step_ids))
    arm = demo.step(sid).arm
    edits = [
        Duplicate((sid,), ("copy",), "g1"),
        Delete((sid,), "g2"),
        Reorder(arm, tuple(s.id for s in demo.arm_steps(arm))[::-1], "g3"),
        SetPose(sid, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6, "g4"),
        ChangeFrame(sid, FrameRef.base(), "g5", ref),
        ChangeFrame(sid, FrameRef.base(), "g5b"),
        MoveGroup((sid,), 0.1, 0.0, 0.0, 0.0, 0.0, 0.5, "g6", ref),
    ]
    if len(demo.arm_steps(arm)) >= 2:
        edits.append(Group(tuple(s.id for s in demo.arm_steps(arm))[:2], "g7"))
    for e in edits:
        rec = e.to_record()
        _assert_plain(rec)
        back = edit_from_record(rec)
        # Quaternions are re-normalised on the way back in, which may move their last bit.
        assert type(back) is type(e)
        again = back.to_record()
        for key, value in rec.items():
            if key == "scenario_landmark_poses":
                np.testing.assert_allclose(np.array(again[key]), np.array(value), rtol=0, atol=1e-15)
            else:
                assert again[key] == value, (e.kind, key)
        try:
            expected = e.apply(demo)
        except (FrameCycle, InvalidEdit, UnknownFrameReference, EmptyDemonstration):
            continue  # e.g. deleting the only step
        assert back.apply(demo).is_close(expected, 1e-12, 1e-9)


def _assert_plain(value):
    if isinstance(value, dict):
        for k, v in value.items():
            assert isinstance(k, str)
            _assert_plain(v)
    elif isinstance(value, list):
        for v in value:
            _assert_plain(v)
    else:
        assert isinstance(value, str | float | int) and not isinstance(value, bool), repr(value)


# --------------------------------------------------------------------------- the paper's scenarios


def scenario1_target_edits() -> list:
    """PbD+A, scenario 1 (adaptation paper, V-D-1-b): six MOD gestures, no demonstration."""
    src = ("s1", "s2", "s3", "s4", "s5", "s6")
    c = tuple(f"c{k}" for k in range(1, 7))
    d = tuple(f"d{k}" for k in range(1, 7))
    right = -1.0  # the robot's right is base -y
    return [
        Duplicate(src, c, "copy-1"),  # 1) copy each of the poses
        ChangeFrame("c2", FrameRef.step("c1"), "group-1"),  # 2) 2nd-4th copies relative to predecessors
        ChangeFrame("c3", FrameRef.step("c2"), "group-1"),
        ChangeFrame("c4", FrameRef.step("c3"), "group-1"),
        MoveGroup(("c1",), 0.0, right * 0.10, 0.0, 0.0, 0.0, 0.0, "move-1"),  # 3) 10 cm to the right
        Duplicate(src, d, "copy-2"),  # 4)
        ChangeFrame("d2", FrameRef.step("d1"), "group-2"),  # 5)
        ChangeFrame("d3", FrameRef.step("d2"), "group-2"),
        ChangeFrame("d4", FrameRef.step("d3"), "group-2"),
        MoveGroup(("d1",), 0.0, right * 0.20, 0.0, 0.0, 0.0, 0.0, "move-2"),  # 6) 20 cm to the right
    ]


def test_scenario_1_target_action_takes_six_mod_gestures_and_picks_all_three_boxes():
    source = pick_and_place()  # 6 DEMO steps: s1-s4 on the box, s5-s6 above the bin
    edits = scenario1_target_edits()
    assert count_gestures(edits) == 6  # Table I: "1, target, PbD+A: 0 DEMO, 6 MOD"
    assert len(edits) == 10 and next(g for g, _ in gestures(edits)) == "copy-1"
    target = apply_edits(source, edits)
    assert len(target.step_ids) == 18

    scene = source.recorded_scenario()
    a = by_id(target, resolve(target, scene))
    for k in range(1, 5):  # the copied grasp poses sit above the 2nd and 3rd boxes
        for copy, dy in ((f"c{k}", -0.10), (f"d{k}", -0.20)):
            expected = a[f"s{k}"] + [0, dy, 0, 0, 0, 0, 0]  # same orientation, shifted right
            assert_poses_close(a[copy], expected, 1e-12, 1e-9)
    for k in (5, 6):  # the poses above the bin do not move
        assert_poses_close(a[f"c{k}"], a[f"s{k}"], 1e-12, 1e-9)
        assert_poses_close(a[f"d{k}"], a[f"s{k}"], 1e-12, 1e-9)
    assert [target.step(s).gripper for s in ("c1", "c2", "c3", "c4", "c5", "c6")] == [
        source.step(s).gripper for s in ("s1", "s2", "s3", "s4", "s5", "s6")
    ]

    # The row of boxes shifted together: every grasp pose follows the first box, the bin poses stay.
    shifted = scene.moved("box", from_xyz_rpy([0.65, 0.05, 0.75, 0, 0, 0]))
    b = by_id(target, resolve(target, shifted))
    for sid in target.step_ids:
        expected = [0.05, 0.05, 0.0] if sid[1] in "1234" else [0.0, 0.0, 0.0]
        np.testing.assert_allclose(b[sid][:3] - a[sid][:3], expected, atol=1e-12)

    # Grouping in one gesture is the same as the three changes of frame.
    grouped = apply_edits(
        source,
        [edits[0], Group(("c1", "c2", "c3", "c4"), "group-1"), edits[4]],
    )
    three = apply_edits(source, edits[:5])
    assert grouped.is_close(three, 1e-12, 1e-9)


def test_scenario_2_lower_grasp_is_two_set_pose_gestures():
    source = pick_and_place()
    s3, s4 = source.step("s3").pose_array(), source.step("s4").pose_array()
    lower = 0.015  # [m] the bath toy needs a slightly lower grasp
    edits = [
        SetPose("s3", s3[0], s3[1], s3[2] - lower, 0.0, np.pi / 2, 0.0, "lower-s3"),
        SetPose("s4", s4[0], s4[1], s4[2] - lower, 0.0, np.pi / 2, 0.0, "lower-s4"),
    ]
    target = apply_edits(source, edits)
    assert count_gestures(edits) == 2  # Table I: 0 DEMO, 2 MOD
    a, b = resolve(source, source.recorded_scenario()), resolve(target, source.recorded_scenario())
    np.testing.assert_allclose(b[:, 2] - a[:, 2], [0, 0, -lower, -lower, 0, 0], atol=1e-12)


def test_scenario_4_reordering_the_two_objects_is_one_gesture():
    left, right = make_landmark("left", y=0.05), make_landmark("right", y=-0.05)
    steps = [make_step(f"L{k}", frame=FrameRef.landmark("left"), z=0.1) for k in range(6)]
    steps += [make_step(f"R{k}", frame=FrameRef.landmark("right"), z=0.1) for k in range(6)]
    source = Demonstration("d", steps, (left, right))
    order = tuple(f"R{k}" for k in range(6)) + tuple(f"L{k}" for k in range(6))
    edits = [Reorder(Arm.RIGHT, order, "swap")]
    target = apply_edits(source, edits)
    assert count_gestures(edits) == 1 and target.step_ids == order  # Table I: 0 DEMO, 1 MOD


# --------------------------------------------------------------------------- bad edits


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: SetPose("s1", 0.0, np.nan, 0.0, 0.0, 0.0, 0.0, "g"),
         r"y=nan: must be a finite number \[m\]$"),
        (lambda: SetPose("s1", 0.0, 0.0, 0.0, 0.0, np.inf, 0.0, "g"), r"pitch=inf.*\[rad\]"),
        (lambda: SetPose("s1", 0.0, 0.0, 0.0, 0.0, 0.0, True, "g"), "yaw=True"),
        (lambda: MoveGroup((), 0, 0, 0, 0, 0, 0, "g"), r"step_ids=\[\]"),
        (lambda: Duplicate(("s1", "s2"), ("c1",), "g"), "expected 2 ids"),
        (lambda: Duplicate(("s1",), ("s1",), "g"), "different from every copied step"),
        (lambda: Delete(("s1", "s1"), "g"), "more than once"),
        (lambda: Delete("s1", "g"), "sequence of step ids"),
        (lambda: Reorder("both", ("s1",), "g"), "arm='both'"),
        (lambda: Group(("s1",), "g"), "at least 2"),
        (lambda: ChangeFrame("s1", FrameRef.step("s1"), "g"), "relative to itself"),
        (lambda: ChangeFrame("s1", FrameRef.base(), "g", scenario="recorded"), "expected a Scenario"),
        (lambda: Delete(("s1",), ""), "gesture_id=''"),
    ],
)
def test_malformed_edits_are_refused_on_construction(build, match):
    with pytest.raises(InvalidEdit, match=match):
        build()


def test_edits_that_do_not_fit_the_demonstration_are_refused_with_their_context():
    demo = pick_and_place()
    with pytest.raises(InvalidEdit, match=r"step_id=\['zz'\]: no such step; steps: \['s1'"):
        SetPose("zz", 0, 0, 0, 0, 0, 0, "g").apply(demo)
    with pytest.raises(InvalidEdit, match=r"new_ids=\['s2'\]: already used"):
        Duplicate(("s1",), ("s2",), "g").apply(demo)
    with pytest.raises(InvalidEdit, match="permutation"):
        Reorder("right", ("s1", "s2"), "g").apply(demo)
    with pytest.raises(InvalidEdit, match="consecutive"):
        Group(("s1", "s3"), "g").apply(demo)
    chained = ChangeFrame("s2", FrameRef.step("s1"), "g").apply(demo)
    with pytest.raises(FrameCycle, match="'s2' is itself relative to 's1'"):
        ChangeFrame("s1", FrameRef.step("s2"), "g").apply(chained)
    with pytest.raises(UnknownLandmark, match="'cup'"):
        ChangeFrame("s1", FrameRef.landmark("cup"), "g").apply(demo)
    with pytest.raises(UnknownLandmark, match=r"\['box'\]"):
        ChangeFrame("s5", FrameRef.base(), "g", Scenario("empty", {})).apply(demo)
    with pytest.raises(EmptyDemonstration, match=r"delete edit \(gesture 'g'\).*would delete every step"):
        Delete(demo.step_ids, "g").apply(demo)


def test_replay_names_the_failing_edit():
    demo = pick_and_place()
    edits = [SetPose("s1", 0, 0, 0.1, 0, 0, 0, "g1"), Delete(("s9",), "g2")]
    with pytest.raises(InvalidEdit, match=r"edit 1 \(delete, gesture 'g2'\)"):
        apply_edits(demo, edits)


def test_edit_records_are_checked():
    with pytest.raises(InvalidEdit, match="kind='teleport'"):
        edit_from_record({"kind": "teleport"})
    with pytest.raises(InvalidEdit, match=r"missing fields \['gesture_id'\]"):
        edit_from_record({"kind": "delete", "step_ids": ["s1"]})
    assert {k.value for k in EditKind} == {
        "duplicate", "delete", "reorder", "set_pose", "change_frame", "group", "move_group"
    }


def test_edits_do_not_mutate_their_input():
    demo = pick_and_place()
    before = demo.local_poses.copy()
    ids = demo.step_ids
    apply_edits(demo, scenario1_target_edits())
    SetPose("s1", 0, 0, 0.3, 0, 0, 0, "g").apply(demo)
    np.testing.assert_array_equal(demo.local_poses, before)
    assert demo.step_ids == ids


def test_change_frame_defaults_to_the_recorded_scene():
    box = make_landmark(x=0.6, y=0.2)
    demo = Demonstration("d", [make_step("a", x=0.7, y=0.2, z=0.9)], (box,))
    after = ChangeFrame("a", FrameRef.landmark("box"), "g").apply(demo)
    np.testing.assert_allclose(after.step("a").pose_array()[:3], [0.1, 0.0, 0.15], atol=1e-12)
    shifted = after.resolve(demo.recorded_scenario().moved("box", from_xyz_rpy([0.5, 0.2, 0.75, 0, 0, 0])))
    np.testing.assert_allclose(shifted[0, :3], [0.6, 0.2, 0.9], atol=1e-12)



def test_to_predecessor_fixes_the_predecessor_id_so_reorder_does_not_change_it():
    demo = pick_and_place()
    edit = ChangeFrame.to_predecessor(demo, "s3", "g")
    assert edit.frame == FrameRef.step("s2")
    after = apply_edits(demo, [edit, Reorder("right", ("s2", "s1", "s4", "s3", "s5", "s6"), "g2")])
    assert after.step("s3").frame == FrameRef.step("s2")  # still s2, now two steps before it
    with pytest.raises(InvalidEdit, match="no predecessor"):
        ChangeFrame.to_predecessor(demo, "s1", "g")
    with pytest.raises(InvalidEdit, match="'zz'"):
        ChangeFrame.to_predecessor(demo, "zz", "g")
