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


@pytest.mark.realdata
@pytest.mark.parametrize(("action", "outcome"), [(1, None), (2, FailureReason.GRASP_TOO_FAR), (3, None)])
def test_the_2014_seeds_in_their_own_scene(dataset_2014, action, outcome):
    """Seeds 1 and 3 succeed. Seed 2 props the plate up with the left gripper and grasps the raised
    edge 3.6 cm above the flat plate's top: a rigid geometric check cannot tilt the plate, so the
    right gripper closes too far from it (a documented limit of the simulation)."""
    from pipelines.simulate.seeds import seeds_2014
    from robots.scenes import tabletop_2014

    seed = next(s for s in seeds_2014(dataset_2014) if s.action == action)
    scene = tabletop_2014(seed.scene_objects(seed.scene_poses))
    res = execute(seed.demonstration(f"seed{action}"), scene, seed.goal, "pr2")
    assert res.failure_reason is outcome, res.detail
