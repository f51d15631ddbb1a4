import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_model.action import (
    Action,
    Arm,
    Demonstration,
    EmptyDemonstration,
    FrameCycle,
    FrameKind,
    FrameRef,
    Gripper,
    Scenario,
    Step,
    UnknownFrameReference,
    auto_frame,
    record_step,
    resolve,
    resolve_poses,
    stack_scenarios,
)
from pbd_model.errors import ValidationError
from pbd_model.geometry import Pose, compose, identity, invert, relative
from pbd_model.landmarks import Landmark, UnknownLandmark, UnmatchedLandmark

from .conftest import poses
from .demo_factories import demonstrations as demos
from .demo_factories import (
    make_landmark,
    make_step,
    pick_and_place,
    pose,
    root_of,
    scenario_of,
    scenarios_for,
)
from .quat_assert import assert_poses_close

IDENTITY = identity()


# --------------------------------------------------------------------------- resolution


def test_resolution_follows_landmark_and_step_chains_by_hand():
    box = make_landmark(x=0.6, y=0.1, z=0.7, yaw=np.pi / 2)
    steps = [
        make_step("a", frame=FrameRef.landmark("box"), x=0.1),  # 10 cm along the box's x (= base +y)
        make_step("b", frame=FrameRef.step("a"), z=0.2),
        make_step("c", frame=FrameRef.step("b"), y=0.05),  # along a's y (= base -x)
        make_step("d", x=0.3, y=-0.4, z=1.0),
    ]
    demo = Demonstration("d", steps, (box,))
    out = demo.resolve(demo.recorded_scenario())
    assert out.shape == (4, 7)
    expected = [[0.6, 0.2, 0.7], [0.6, 0.2, 0.9], [0.55, 0.2, 0.9], [0.3, -0.4, 1.0]]
    np.testing.assert_allclose(out[:, :3], expected, atol=1e-12)


def test_forward_references_resolve_and_survive_in_any_step_order():
    steps = [
        make_step("a", frame=FrameRef.step("b"), x=0.1),
        make_step("b", frame=FrameRef.landmark("box"), z=0.1),
    ]
    demo = Demonstration("d", steps, (make_landmark(),))
    out = demo.resolve(demo.recorded_scenario())
    np.testing.assert_allclose(out[0, :3], [0.7, 0.0, 0.85], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_batched_resolution_equals_resolution_one_scenario_at_a_time(data):
    demo = data.draw(demos())
    batch = data.draw(scenarios_for(demo))
    s = next(iter(batch.values())).shape[0] if batch else 1
    out = resolve(demo, batch) if batch else resolve(demo, {})[None]
    assert out.shape == (s, len(demo.step_ids), 7)
    for k in range(s):
        single = resolve(demo, scenario_of(batch, k))
        assert_poses_close(out[k], single, 1e-12, 1e-9)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_resolution_matches_a_naive_chain_walk(data):
    demo = data.draw(demos())
    batch = data.draw(scenarios_for(demo, n=1))
    sc = scenario_of(batch)
    out = resolve(demo, sc)
    for i, sid in enumerate(demo.step_ids):
        s = demo.step(sid)
        t = s.pose_array()
        while s.frame.kind is FrameKind.STEP:
            s = demo.step(s.frame.target)
            t = compose(s.pose_array(), t)
        if s.frame.kind is FrameKind.LANDMARK:
            t = compose(sc.landmark_poses[s.frame.target].as_array(), t)
        assert_poses_close(out[i], t, 1e-9, 1e-7)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_moving_a_landmark_moves_exactly_the_steps_relative_to_it_and_their_chains(data):
    demo = data.draw(demos(max_landmarks=3))
    if not demo.landmarks:
        return
    moved = data.draw(st.sampled_from([lm.id for lm in demo.landmarks]))
    before = demo.recorded_scenario()
    new_pose = data.draw(poses(1.0))
    after = before.moved(moved, new_pose)
    a, b = resolve(demo, before), resolve(demo, after)
    delta = compose(new_pose, invert(before.landmark_poses[moved].as_array()))  # T_base_new * T_old_base
    for i, sid in enumerate(demo.step_ids):
        if root_of(demo, sid) == FrameRef.landmark(moved):
            assert_poses_close(b[i], compose(delta, a[i]), 1e-9, 1e-7)
        else:
            np.testing.assert_array_equal(b[i], a[i])


def test_resolving_in_a_scenario_missing_a_landmark_names_it():
    demo = pick_and_place()
    with pytest.raises(UnknownLandmark, match=r"\['box'\].*given: \['cup'\]"):
        resolve(demo, {"cup": IDENTITY})


def test_resolve_rejects_bad_landmark_poses_naming_them():
    demo = pick_and_place()
    with pytest.raises(ValidationError, match=r"landmark_poses\['box'\].*norm"):
        resolve(demo, {"box": [0, 0, 0, 0, 0, 0, 2.0]})
    with pytest.raises(ValidationError, match="finite"):
        resolve(demo, {"box": [np.nan, 0, 0, 0, 0, 0, 1.0]})


def test_stack_scenarios_batches_and_rejects_differing_landmark_sets():
    demo = pick_and_place()
    s1 = demo.recorded_scenario()
    s2 = s1.moved("box", pose(0.5, 0.2, 0.75))
    out = resolve(demo, stack_scenarios([s1, s2]))
    assert out.shape == (2, 6, 7)
    np.testing.assert_allclose(out[1, 0, :3] - out[0, 0, :3], [-0.1, 0.2, 0.0], atol=1e-12)
    with pytest.raises(ValidationError, match="scenario 'other' landmarks"):
        stack_scenarios([s1, Scenario("other", {"cup": IDENTITY})])


def test_resolve_poses_labels_frames():
    demo = pick_and_place()
    out = resolve_poses(demo, demo.recorded_scenario())
    assert list(out) == list(demo.step_ids)
    assert out["s1"].frame == "base" and out["s1"].child == "step:s1"


# --------------------------------------------------------------------------- construction


def test_step_takes_its_frame_from_a_pose_and_refuses_a_disagreeing_one():
    s = Step("s", "left", Pose.from_array(pose(z=0.1), frame="landmark:box"))
    assert s.frame == FrameRef.landmark("box") and s.arm is Arm.LEFT
    with pytest.raises(ValidationError, match=r"pose.frame='base'.*'step:a'"):
        Step("s", "left", Pose.from_array(pose()), FrameRef.step("a"))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"id": ""}, "id=''"),
        ({"arm": "middle"}, "arm='middle'"),
        ({"gripper": "half"}, "gripper='half'"),
        ({"pose": [0, 0, np.inf, 0, 0, 0, 1]}, "must be finite"),
        ({"pose": [0, 0, 0, 0, 0, 0, 0.9]}, r"quaternion norm 0\.9"),
        ({"pose": [0, 0, 0]}, r"expected shape \(N, 7\)"),
        ({"joints": [0.1, float("nan")]}, "joints"),
    ],
)
def test_step_validates_every_field(kwargs, match):
    args = {"id": "s", "arm": "right", "pose": pose(), "frame": FrameRef.base(), "gripper": "open"}
    args.update(kwargs)
    with pytest.raises(ValidationError, match=match):
        Step(**args)


def test_near_unit_quaternions_are_normalised():
    s = Step("s", "right", [0, 0, 0, 0, 0, 0, 1.0005])
    assert s.pose.quaternion[3] == 1.0


@pytest.mark.parametrize(
    ("kind", "target", "match"),
    [("world", "", "kind='world'"), ("base", "x", "target='x'"), ("landmark", "", "names its id"),
     ("step", "", "names its id")],
)
def test_frame_ref_validates(kind, target, match):
    with pytest.raises(ValidationError, match=match):
        FrameRef(kind, target)


def test_frame_ref_labels_round_trip():
    for f in (FrameRef.base(), FrameRef.landmark("box"), FrameRef.step("s:1")):
        assert FrameRef.parse(f.label) == f
    with pytest.raises(ValidationError, match="label='table'"):
        FrameRef.parse("table")


@pytest.mark.parametrize(
    ("dims", "match"),
    [((0.1, -0.01, 0.1), r"must be >= 0"), ((0.1, np.nan, 0.1), "must be finite"), ((0.1, 0.1), "3 values")],
)
def test_landmark_validates_dims(dims, match):
    with pytest.raises(ValidationError, match=match):
        Landmark("box", dims, IDENTITY)


def test_landmark_validates_pose():
    with pytest.raises(ValidationError, match=r"landmark 'box': pose quaternion.*norm 0\.5"):
        Landmark("box", (0.1, 0.1, 0.1), [0, 0, 0, 0, 0, 0, 0.5])
    with pytest.raises(ValidationError, match=r"pose\.frame='step:a'"):
        Landmark("box", (0.1, 0.1, 0.1), Pose.from_array(IDENTITY, frame="step:a"))


def test_empty_demonstration_is_refused():
    with pytest.raises(EmptyDemonstration, match=r"demonstration 'd': steps=\{\}"):
        Demonstration("d", [])
    with pytest.raises(EmptyDemonstration):
        Demonstration("d", {Arm.RIGHT: (), Arm.LEFT: ()})


def test_unknown_step_and_landmark_references_are_all_named():
    steps = [make_step("a", frame=FrameRef.step("ghost")), make_step("b", frame=FrameRef.landmark("cup"))]
    with pytest.raises(UnknownFrameReference) as err:
        Demonstration("d", steps, (make_landmark("box"),))
    msg = str(err.value)
    assert "step 'a' frame='step:ghost'" in msg and "step 'b' frame='landmark:cup'" in msg
    assert "known: ['box']" in msg
    with pytest.raises(UnknownLandmark, match="landmark:cup"):
        Demonstration("d", steps[1:], (make_landmark("box"),))


def test_a_step_relative_to_the_other_arm_is_refused():
    steps = [make_step("a", arm="left"), make_step("b", arm="right", frame=FrameRef.step("a"))]
    with pytest.raises(UnknownFrameReference, match="same arm"):
        Demonstration("d", steps)


def test_cycles_are_refused_and_shown():
    steps = [
        make_step("a", frame=FrameRef.step("c")),
        make_step("b", frame=FrameRef.step("a")),
        make_step("c", frame=FrameRef.step("b")),
        make_step("d", frame=FrameRef.step("d")),
        make_step("e", frame=FrameRef.step("a")),  # hangs off the cycle: no new cycle reported
    ]
    with pytest.raises(FrameCycle) as err:
        Demonstration("d", steps)
    msg = str(err.value)
    assert "a -> c -> b -> a" in msg and "d -> d" in msg and msg.count("cycle") == 2


def test_demonstration_reports_every_field_problem_at_once():
    steps = [make_step("a"), make_step("a"), "not a step"]
    with pytest.raises(ValidationError) as err:
        Demonstration("", steps, (make_landmark("x"), make_landmark("x")), match_threshold_l1_m=-1)
    msg = str(err.value)
    parts = ("id=''", "step ids=['a']", "landmark ids=['x']", "match_threshold_l1_m=-1", "expected a Step")
    for part in parts:
        assert part in msg


def test_steps_keyed_by_the_wrong_arm_are_refused():
    with pytest.raises(ValidationError, match=r"steps\[left\]='a': step of arm 'right'"):
        Demonstration("d", {"left": [make_step("a", arm="right")]})


def test_flat_steps_are_grouped_by_arm_in_order():
    demo = Demonstration("d", [make_step("l1", arm="left"), make_step("r1"), make_step("l2", arm="left")])
    assert demo.arms == (Arm.RIGHT, Arm.LEFT)
    assert demo.step_ids == ("r1", "l1", "l2")
    assert demo.predecessor("l2").id == "l1" and demo.predecessor("l1") is None


def test_values_are_read_only():
    demo = pick_and_place()
    with pytest.raises(ValueError, match="read-only"):
        demo.local_poses[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        demo.landmarks[0].dims[0] = 1.0
    with pytest.raises(AttributeError):
        demo.id = "x"  # type: ignore[misc]  # assigning a frozen field on purpose


def test_action_seed_and_validation():
    seed = pick_and_place("d0")
    fix = pick_and_place("d1")
    action = Action("a1", (seed, fix))
    assert action.seed is seed and action.match_threshold_l1_m == 0.075
    assert action.with_demonstration(pick_and_place("d2")).demonstrations[-1].id == "d2"
    with pytest.raises(ValidationError, match=r"demonstrations=\[\]"):
        Action("a1", ())
    with pytest.raises(ValidationError, match=r"demonstration ids=\['d0'\]"):
        Action("a1", (seed, seed))


def test_scenario_validates_poses():
    with pytest.raises(ValidationError, match=r"landmark_poses\['box'\]"):
        Scenario("s", {"box": [0, 0, 0, 0, 0, 0, 3.0]})
    with pytest.raises(ValidationError, match="must be 'base'"):
        Scenario("s", {"box": Pose.from_array(IDENTITY, frame="landmark:table")})


# --------------------------------------------------------------------------- recording and matching


def test_recording_picks_the_nearest_landmark_within_the_radius_else_base():
    near = make_landmark("near", x=0.6, y=0.0, z=0.7)
    far = make_landmark("far", x=0.6, y=0.3, z=0.7)
    assert auto_frame(pose(0.6, 0.1, 0.8), [near, far]) == FrameRef.landmark("near")
    assert auto_frame(pose(0.6, 0.25, 0.7), [near, far]) == FrameRef.landmark("far")
    assert auto_frame(pose(0.6, 0.0, 1.2), [near, far]) == FrameRef.base()  # 0.5 m above both
    assert auto_frame(pose(0.6, 0.0, 1.2), [near], radius_m=0.6) == FrameRef.landmark("near")
    assert auto_frame(pose(0.6, 0.0, 1.1), [near]) == FrameRef.landmark("near")  # exactly 0.40 m


def test_recorded_step_keeps_its_absolute_pose():
    box = make_landmark(x=0.6, y=0.1, z=0.7, yaw=0.7)
    T_base_gripper = pose(0.65, 0.12, 0.85, 0.1, 1.2, -0.3)
    s = record_step("r1", "right", T_base_gripper, Gripper.CLOSED, [box], joints=[0.0] * 7)
    assert s.frame == FrameRef.landmark("box") and s.joints == (0.0,) * 7
    assert_poses_close(compose(box.pose_array(), s.pose_array()), T_base_gripper, 1e-12, 1e-9)
    assert_poses_close(s.pose_array(), relative(box.pose_array(), T_base_gripper), 1e-12, 1e-9)


def test_match_scene_uses_the_stored_threshold_and_places_matched_objects():
    demo = pick_and_place()
    seen = Landmark("obj7", (0.066, 0.074, 0.07), pose(0.5, 0.2, 0.75, yaw=np.pi / 2))  # turned box
    sc = demo.match_scene([Landmark("bin", (0.47, 0.32, 0.2), IDENTITY), seen], "new")
    assert_poses_close(sc.landmark_poses["box"].as_array(), seen.pose_array(), 0.0, 0.0)
    strict = Demonstration("d", demo.all_steps, demo.landmarks, match_threshold_l1_m=0.001)
    with pytest.raises(UnmatchedLandmark, match=r"'box'.*best candidate 'obj7'"):
        strict.match_scene([seen])


def test_step_and_landmark_list_every_problem_at_once():
    with pytest.raises(ValidationError) as err:
        Step("", "middle", [0, 0, np.nan, 0, 0, 0, 1])
    assert {p[0] for p in err.value.problems} == {"id", "arm", "pose[0].z"}
    with pytest.raises(ValidationError) as err:
        Landmark("box", (0.1, -0.2, 0.1), [0, 0, 0, 0, 0, 0, 0.5])
    assert "dims=" in str(err.value) and "norm 0.5" in str(err.value)


def test_auto_frame_needs_a_pose_in_base():
    with pytest.raises(ValidationError, match=r"T_base_gripper\.frame='landmark:box'"):
        auto_frame(Pose.from_array(IDENTITY, frame="landmark:box"), [make_landmark()])
