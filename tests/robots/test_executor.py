"""The simulated execution and its geometric success check: each failure reason on a built case."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_model.action import Arm, Demonstration, Gripper, record_step
from pbd_model.errors import ValidationError
from pbd_model.landmarks import Landmark
from robots import pbda
from robots.executor import (
    FETCH_GRIPPER,
    FailureReason,
    Goal,
    ObjectGoal,
    Region,
    execute,
    register,
)
from robots.scenes import BOX_DIMS_M, SceneObject, box, pbda_bin, pbda_boxes, pbda_scene

LAYOUT = pbda.layout()
IN_BIN = Goal((ObjectGoal("box1", Region.in_bin(pbda_bin("right")[0])),))


def pick_to_bin(landmark: Landmark, offset=(0.0, 0.0, 0.0), demo_id: str = "d") -> Demonstration:
    """A six-step pick-and-drop whose grasp point is the landmark centre + offset [m]."""
    grasp = landmark.pose.position + np.asarray(offset)
    above = grasp + np.array([0.0, 0.0, 0.12])
    drop = LAYOUT.bin_drop["right"]
    plan = [(above, Gripper.CLOSED), (above, Gripper.OPEN), (grasp, Gripper.OPEN), (grasp, Gripper.CLOSED),
            (drop, Gripper.CLOSED), (drop, Gripper.OPEN)]
    steps = [record_step(f"s{k}", Arm.RIGHT, LAYOUT.ee_pose(p), g, [landmark])
             for k, (p, g) in enumerate(plan)]
    return Demonstration(demo_id, steps, (landmark,))


def one_box_scene(obj: SceneObject | None = None):
    return pbda_scene("test", (obj or box("box1", (0.70, 0.10)),))


def test_a_seed_executes_successfully_in_its_own_scene_and_is_labelled_simulated():
    scene = one_box_scene()
    res = execute(pick_to_bin(scene.landmarks()[0]), scene, IN_BIN, "fetch")
    assert res.success and res.failure_reason is None
    assert res.source == "simulated"
    assert [e.kind for e in res.events] == ["grasp", "release"]
    lo, hi = pbda_bin("right")[0].inner_region()
    assert np.all(res.final_poses["box1"][:3] >= lo) and np.all(res.final_poses["box1"][:3] <= hi)
    q = res.joint_path["right"]
    assert q.shape == (6, 8) and np.isfinite(q).all()


def test_a_grasp_beyond_the_tolerance_is_too_far():
    scene = one_box_scene()
    # 3.75 cm half length along x + 2.25 cm: 0.5 cm beyond the 2 cm tolerance
    res = execute(pick_to_bin(scene.landmarks()[0], (BOX_DIMS_M[0] / 2 + 0.0225, 0.0, 0.0)), scene, IN_BIN)
    assert res.outcome == "failure" and res.failure_reason is FailureReason.GRASP_TOO_FAR
    assert res.events[0].kind == "miss"
    # ... and within the tolerance it is no longer "too far"
    ok = execute(pick_to_bin(scene.landmarks()[0], (BOX_DIMS_M[0] / 2 + 0.0175, 0.0, 0.0)), scene, IN_BIN)
    assert ok.failure_reason is not FailureReason.GRASP_TOO_FAR


def test_a_grasp_whose_palm_is_inside_the_object_collides():
    scene = one_box_scene()
    res = execute(pick_to_bin(scene.landmarks()[0], (0.0, 0.0, -0.02)), scene, IN_BIN)
    assert res.failure_reason is FailureReason.GRASP_COLLISION
    assert res.events[-1].kind == "collision"  # the execution stopped there
    np.testing.assert_array_equal(res.final_poses["box1"], scene.objects[0].pose)


def test_an_object_wider_than_the_opening_across_the_closing_axis_collides():
    wide = SceneObject("box1", np.array([FETCH_GRIPPER.max_opening_m + 0.02, 0.065, 0.07]),
                       np.array([0.70, 0.10, 0.745 + 0.035, 0, 0, 0, 1.0]))
    scene = one_box_scene(wide)
    res = execute(pick_to_bin(scene.landmarks()[0]), scene, IN_BIN)
    assert res.failure_reason is FailureReason.GRASP_COLLISION
    # turned by 90 degrees the 6.5 cm side is across the fingers: it holds
    turned = wide.moved_to(np.array([0.70, 0.10, 0.78, 0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]))
    scene2 = one_box_scene(turned)
    assert execute(pick_to_bin(scene2.landmarks()[0]), scene2, IN_BIN).success


def test_a_shallow_grasp_of_the_bath_toy_is_too_weak_and_a_lower_one_holds():
    scene = pbda.start_scene(2, "target")
    toy = scene.landmarks()[0]
    goal = pbda.goal(2, "target")
    weak = execute(pick_to_bin(toy), scene, goal)
    assert weak.failure_reason is FailureReason.GRIP_TOO_WEAK
    assert weak.events[0].kind == "fell"
    np.testing.assert_allclose(weak.final_poses["toy"], scene.objects[0].pose)  # fell back in place
    assert execute(pick_to_bin(toy, (0.0, 0.0, -LAYOUT.toy_grasp_lower_m)), scene, goal).success


def test_a_pose_below_the_table_fails_and_stops():
    scene = one_box_scene()
    res = execute(pick_to_bin(scene.landmarks()[0], (0.0, 0.0, -0.06)), scene, IN_BIN)
    assert res.failure_reason is FailureReason.BELOW_TABLE
    assert res.events == ()


def test_an_unreachable_step_makes_the_outcome_unreachable():
    scene = one_box_scene(box("box1", (1.6, 0.0)))
    res = execute(pick_to_bin(scene.landmarks()[0]), scene, IN_BIN)
    assert res.outcome == "unreachable" and res.failure_reason is FailureReason.UNREACHABLE
    assert set(res.unreachable_step_ids) == {"s0", "s1", "s2", "s3"}


def test_a_missing_landmark_fails_before_moving():
    demo = pick_to_bin(one_box_scene().landmarks()[0])
    big = SceneObject("big", np.array([0.3, 0.3, 0.3]), np.array([0.7, 0, 0.9, 0, 0, 0, 1.0]))
    goal = Goal((ObjectGoal("big", Region.in_bin(pbda_bin()[0])),))
    res = execute(demo, pbda_scene("no-box", (big,)), goal)
    assert res.failure_reason is FailureReason.LANDMARK_MISSING and res.events == ()
    assert "box1" in res.detail


def test_goal_not_met_and_wrong_order_are_told_apart():
    s1 = pbda.start_scene(1, "target")
    src = pick_to_bin(s1.landmarks()[0])
    res = execute(src, s1, pbda.goal(1, "target"))
    assert res.failure_reason is FailureReason.GOAL_NOT_MET
    assert "box2" in res.detail
    # scenario 4's source reaches every region but in the source's order
    from pbd_model.pbda_study import program_scenario

    source, _ = program_scenario(LAYOUT, 4, "pbda")
    res4 = execute(source.demonstration, pbda.start_scene(4, "target"), pbda.goal(4, "target"))
    assert res4.failure_reason is FailureReason.WRONG_ORDER
    assert res4.release_order == ("box1", "box2")


def test_identical_objects_are_registered_by_least_displacement():
    boxes = pbda_boxes(3)
    scene = pbda_scene("three", tuple(reversed(boxes)))  # perceived in another order
    demo = pick_to_bin(boxes[1].landmark().moved_to(boxes[1].pose + np.array([0.01, 0, 0, 0, 0, 0, 0])))
    assert register(demo, scene.landmarks()) == {"box2": "box2"}


def test_goal_records_round_trip():
    g = pbda.goal(4, "target")
    back = Goal.from_record(g.to_record())
    assert back.order == g.order
    assert [o.object_id for o in back.objects] == [o.object_id for o in g.objects]
    with pytest.raises(Exception, match="order"):
        Goal((ObjectGoal("a", Region.in_bin(pbda_bin()[0])),), ("b",))


def test_the_joint_path_is_within_limits_and_reaches_every_step():
    from pbd_model.action import resolve
    from robots import fk, load_robot
    from robots.kinematics import within_limits

    scene = pbda.start_scene(3, "source")
    from pbd_model.pbda_study import program_scenario

    source, _ = program_scenario(LAYOUT, 3, "pbda")
    res = execute(source.demonstration, scene, pbda.goal(3, "source"))
    arm = load_robot("fetch").arm("right")
    q = res.joint_path["right"]
    assert q.shape == (21, arm.dof) and within_limits(arm, q).all()
    target = resolve(source.demonstration, source.demonstration.recorded_scenario())
    got = fk(arm, q)
    assert np.abs(got[:, :3] - target[:, :3]).max() < 1e-3
    # consecutive waypoints take the short way round on continuous joints
    cont = np.asarray(arm.continuous)
    assert np.abs(np.diff(q[:, cont], axis=0)).max() <= np.pi + 1e-9


@given(st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6), st.lists(st.floats(0.01, 0.1), min_size=3,
                                                                          max_size=3))
@settings(max_examples=60, deadline=None)
def test_the_length_of_a_segment_inside_a_box_matches_dense_sampling(ends, half):
    from robots.executor import _segment_in_boxes

    p0, p1 = np.array(ends[:3]), np.array(ends[3:])
    h = np.array(half)
    got = _segment_in_boxes(p0, p1, np.zeros((1, 3)), h[None])[0]
    t = np.linspace(0.0, 1.0, 20001)
    pts = p0 + t[:, None] * (p1 - p0)
    inside = np.all(np.abs(pts) <= h, axis=1).mean() * np.linalg.norm(p1 - p0)
    assert got == pytest.approx(inside, abs=2e-4 * max(1.0, np.linalg.norm(p1 - p0)) + 1e-4)


def test_a_goal_naming_an_object_the_scene_lacks_is_refused():
    scene = one_box_scene()
    goal = Goal((ObjectGoal("box1", Region.moved("box9", [0.0, 0.1, 0.0])),))
    with pytest.raises(ValidationError, match="box9"):
        execute(pick_to_bin(scene.landmarks()[0]), scene, goal)


def _plate_prop_demo(pin: bool):
    """A constructed prop-up on the PR2 (two arms): a 20 x 15 x 3 cm plate; the left gripper
    (closed, tool point pointing down) presses 5 mm into its +y end when `pin`, else waits 5 cm
    above it (at 10 cm the soft limits of wrist flex and shoulder lift block it, by 0.05 rad);
    the right gripper approaches along +y and closes 3.5 cm above the flat plate's top, 6 cm in
    from its -y edge, lifts 10 cm and releases it 10 cm further right (-y)."""
    from pbd_model.action import Demonstration, FrameRef, Step
    from pbd_model.geometry import quat_from_rpy, quat_rotate
    from robots.executor import PR2_GRIPPER

    plate = SceneObject("plate", np.array([0.15, 0.20, 0.03]),
                        np.array([0.60, 0.0, 0.745 + 0.015, 0, 0, 0, 1.0]))
    down = quat_from_rpy(0.0, np.pi / 2, 0.0)  # ee x axis along -z
    side = quat_from_rpy(np.pi / 2, 0.0, np.pi / 2)  # ee x along +y, closing axis (ee y) vertical
    top = 0.745 + 0.03
    press = np.array([0.60, 0.085, top - 0.005 if pin else top + 0.05])
    grasp = np.array([0.60, -0.04, top + 0.035])
    lift = grasp + np.array([0.0, 0.0, 0.10])
    right = [grasp - [0, 0.10, 0], grasp, lift, lift - [0, 0.10, 0]]
    rg = [Gripper.OPEN, Gripper.CLOSED, Gripper.CLOSED, Gripper.OPEN]
    off = PR2_GRIPPER.tool_offset_m  # poses are of the wrist, the tool point ahead along its x

    def wrist(tool_point, q):
        return np.concatenate([tool_point - quat_rotate(q, np.array([off, 0.0, 0.0])), q])

    steps = [Step(f"r{k}", Arm.RIGHT, wrist(p, side), FrameRef.base(), g)
             for k, (p, g) in enumerate(zip(right, rg, strict=True))]
    steps += [Step(f"l{k}", Arm.LEFT, wrist(press, down), FrameRef.base(), Gripper.CLOSED) for k in range(4)]
    return Demonstration("prop", steps, (plate.landmark(),)), pbda_scene("prop", (plate,))


def test_a_plate_pinned_by_one_gripper_tilts_up_into_the_other_grippers_grasp():
    from robots.executor import MAX_PROP_TILT_RAD

    goal = Goal((ObjectGoal("plate", Region.moved("plate", [0.0, -0.10, 0.0], 0.03)),))
    demo, scene = _plate_prop_demo(pin=True)
    res = execute(demo, scene, goal, "pr2")
    assert res.success and [e.kind for e in res.events] == ["grasp", "release"], res.detail
    # without the pin the plate stays flat and the same grasp is too far above it
    demo2, scene2 = _plate_prop_demo(pin=False)
    res2 = execute(demo2, scene2, goal, "pr2")
    assert res2.failure_reason is FailureReason.GRASP_TOO_FAR and res2.events[0].kind == "miss"
    assert 0.0 < MAX_PROP_TILT_RAD <= np.pi / 4


def test_a_propped_tilt_is_the_least_that_reaches_the_grasp_and_raises_the_far_side():
    from robots.executor import _propped

    plate = SceneObject("plate", np.array([0.15, 0.20, 0.03]), np.array([0.60, 0.0, 0.76, 0, 0, 0, 1.0]))
    pin = np.array([0.60, 0.085, 0.77])
    tool = np.array([0.60, -0.04, 0.81])
    tilted = _propped(plate, pin, tool)
    assert tilted.pose[2] > plate.pose[2]  # the centre, on the grasp side, rose
    corners = tilted.corners_base()
    assert corners[corners[:, 1] < -0.05, 2].max() > 0.80  # the far edge is up at the grasp
    # the pin stays where it is; a pin on the grasp's side of the centre levers nothing up
    from robots.executor import _to_object

    np.testing.assert_allclose(_to_object(tilted, pin[None])[0], _to_object(plate, pin[None])[0], atol=1e-9)
    assert _propped(plate, np.array([0.60, -0.09, 0.77]), tool) is plate
    # an already reached tool point needs no tilt
    assert _propped(plate, pin, np.array([0.60, -0.04, 0.76])) is plate


@pytest.mark.realdata
@pytest.mark.parametrize("action", [1, 2, 3])
def test_the_2014_seeds_succeed_in_their_own_scene(dataset_2014, action):
    """Each 2014 seed, with its landmarks recovered at demonstration time
    (`pipelines.importers.crowd2014.seed_landmarks`), reaches its goal on the 2014 table. Seed 2
    grasps the plate in its propped pose (the left gripper pins its +y end)."""
    from pipelines.simulate.seeds import seeds_2014
    from robots.scenes import tabletop_2014

    seed = next(s for s in seeds_2014(dataset_2014) if s.action == action)
    scene = tabletop_2014(seed.scene_objects(seed.scene_poses))
    res = execute(seed.demonstration(f"seed{action}"), scene, seed.goal, "pr2")
    assert res.success, res.detail
    assert res.events and res.events[0].kind == "grasp"
    if action == 2:
        q = res.final_poses["thing0"][3:]
        assert abs(q[0]) < 1e-9 and abs(q[1]) < 1e-9  # released, it lies flat again
