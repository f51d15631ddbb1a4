"""The projection: folding events gives the demonstrations the domain API builds directly."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from pbd_model.action import Arm, Demonstration, FrameRef, Gripper, Step
from pbd_model.adaptation import ChangeFrame, Delete, Duplicate, Reorder, SetPose, apply_edits
from pbd_model.events import (
    ActorKind,
    DemonstrationStarted,
    Envelope,
    LandmarkPose,
    LandmarksObserved,
    RecordedEvent,
    StepDeleted,
    StepDuplicated,
    StepFrameChanged,
    StepMoved,
    StepRecorded,
    StepsReordered,
    example_event,
    example_study,
)
from pbd_model.geometry import from_xyz_rpy
from pbd_model.landmarks import Landmark
from pbd_model.projection import ProjectionError, project
from pipelines.store import MemoryStore, Store

T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)
BOX = Landmark("box", np.array([0.1, 0.08, 0.2]), np.array([0.7, 0.1, 0.75, 0.0, 0.0, 0.3826834323650898,
                                                            0.9238795325112867]))
Q_DOWN = [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
POSES = {
    "s1": [0.0, 0.0, 0.15, *Q_DOWN],      # above the box, in the box frame
    "s2": [0.0, 0.0, -0.1, 0.0, 0.0, 0.0, 1.0],  # down, relative to s1
    "s3": [0.5, -0.3, 0.9, *Q_DOWN],      # drop, base frame
    "l1": [0.4, 0.4, 1.0, 0.0, 0.0, 0.0, 1.0],
}


def seed_by_domain() -> Demonstration:
    steps = [
        Step("s1", Arm.RIGHT, POSES["s1"], FrameRef.landmark("box"), Gripper.OPEN, (0.1,) * 7),
        Step("s2", Arm.RIGHT, POSES["s2"], FrameRef.step("s1"), Gripper.CLOSED),
        Step("s3", Arm.RIGHT, POSES["s3"], FrameRef.base(), Gripper.OPEN),
        Step("l1", Arm.LEFT, POSES["l1"], FrameRef.base(), Gripper.OPEN),
    ]
    return Demonstration("seed", steps, (BOX,))


def pose_fields(p) -> dict:
    return dict(zip(("x", "y", "z", "qx", "qy", "qz", "qw"), map(float, p), strict=True))


def seed_events() -> list:
    lm = LandmarkPose("box", *map(float, BOX.dims), **pose_fields(BOX.pose_array()))
    return [
        LandmarksObserved(scene_id="scene-seed", landmarks=(lm,)),
        DemonstrationStarted(demo_id="seed", action_id="pick", robot="pr2", provider="local_user",
                             scene_id="scene-seed"),
        StepRecorded(demo_id="seed", step_id="s1", arm="right", frame="landmark", frame_landmark_id="box",
                     gripper="open", joint_angles=(0.1,) * 7, **pose_fields(POSES["s1"])),
        StepRecorded(demo_id="seed", step_id="s2", arm="right", frame="previous", frame_landmark_id=None,
                     gripper="closed", **pose_fields(POSES["s2"])),
        StepRecorded(demo_id="seed", step_id="s3", arm="right", frame="base", frame_landmark_id=None,
                     gripper="open", **pose_fields(POSES["s3"])),
        StepRecorded(demo_id="seed", step_id="l1", arm="left", frame="base", frame_landmark_id=None,
                     gripper="open", **pose_fields(POSES["l1"])),
    ]


def envelopes(events, prefix="e"):
    return [Envelope(e, f"{prefix}{i}", T0 + timedelta(seconds=i), ActorKind.LOCAL_USER, "u")
            for i, e in enumerate(events)]


def adaptation_by_domain(seed: Demonstration):
    start = Demonstration("adapted", seed.steps, seed.landmarks)
    edits = [
        Duplicate(("s1", "s2"), ("s1c", "s2c"), "g-copy"),
        SetPose("s1c", 0.05, 0.0, 0.15, 0.0, np.pi / 2, 0.0, "g-move"),
        ChangeFrame("s3", FrameRef.step("s2"), "g-frame"),
        Delete(("s1",), "g-delete"),
        Reorder(Arm.RIGHT, ("s1c", "s2c", "s2", "s3"), "g-order"),
    ]
    return start, edits


def adaptation_events(start: Demonstration, edits) -> list:
    """The events an editor emits for the domain edits (poses computed as the domain does)."""
    after_frame = apply_edits(start, edits[:3]).step("s3")
    return [
        DemonstrationStarted(demo_id="adapted", action_id="pick", robot="pr2", provider="adaptation",
                             parent_demo_id="seed"),
        StepDuplicated(demo_id="adapted", step_id="s1", new_step_id="s1c", gesture_id="g-copy"),
        StepDuplicated(demo_id="adapted", step_id="s2", new_step_id="s2c", gesture_id="g-copy"),
        StepMoved(demo_id="adapted", step_id="s1c", gesture_id="g-move",
                  **pose_fields(from_xyz_rpy([0.05, 0.0, 0.15, 0.0, np.pi / 2, 0.0]))),
        StepFrameChanged(demo_id="adapted", step_id="s3", frame="step", frame_landmark_id=None,
                         frame_step_id="s2", gesture_id="g-frame", **pose_fields(after_frame.pose_array())),
        StepDeleted(demo_id="adapted", step_id="s1", gesture_id="g-delete"),
        StepsReordered(demo_id="adapted", arm="right", step_ids=("s1c", "s2c", "s2", "s3"),
                       gesture_id="g-order"),
    ]


@pytest.fixture
def store():
    return MemoryStore()


def test_a_recorded_demonstration_equals_the_domain_demonstration(store):
    store.append(envelopes(seed_events()))
    assert project(store.read()).demonstration("seed") == seed_by_domain()


def test_an_adaptation_folds_to_what_the_domain_edits_build(store):
    seed = seed_by_domain()
    start, edits = adaptation_by_domain(seed)
    store.append(envelopes(seed_events()))
    store.append(envelopes(adaptation_events(start, edits), prefix="a"))
    p = project(store.read())
    got, want = p.demonstration("adapted"), apply_edits(start, edits)
    assert got.is_close(want, atol_m=1e-12, atol_rad=1e-9)
    assert got.landmarks == want.landmarks
    assert [s.frame for s in got.all_steps] == [s.frame for s in want.all_steps]
    np.testing.assert_allclose(got.resolve(got.recorded_scenario()), want.resolve(want.recorded_scenario()),
                               atol=1e-12)
    state = p.demonstrations["adapted"]
    assert (state.gestures, state.edits, state.parent_demo_id) == (5, 6, "seed")
    # the seed is untouched by its adaptation
    assert p.demonstration("seed") == seed


def test_time_travel_gives_each_prefix_of_the_edits(store):
    seed = seed_by_domain()
    start, edits = adaptation_by_domain(seed)
    store.append(envelopes(seed_events()))
    first, _ = store.append(envelopes(adaptation_events(start, edits), prefix="a"))
    log = store.read()
    # seq first: started (a copy of the seed); +2: both copies (one gesture); +3.. one edit each
    assert project(log, as_of=first).demonstration("adapted").is_close(start)
    for n_edits, seq in [(1, first + 2), (2, first + 3), (3, first + 4), (4, first + 5), (5, first + 6)]:
        got = project(log, as_of=seq).demonstration("adapted")
        assert got.is_close(apply_edits(start, edits[:n_edits]), atol_m=1e-12), n_edits
    before = project(log, as_of=first - 1)
    assert "adapted" not in before.demonstrations and before.as_of == first - 1


def test_the_projection_is_the_same_through_parquet(tmp_path):
    seed = seed_by_domain()
    start, edits = adaptation_by_domain(seed)
    with Store(tmp_path) as s:
        s.append(envelopes(seed_events()))
        s.append(envelopes(adaptation_events(start, edits), prefix="a"))
        s.append(example_study())
        p = project(s.read())
    mem = MemoryStore()
    mem.append(envelopes(seed_events()))
    mem.append(envelopes(adaptation_events(start, edits), prefix="a"))
    mem.append(example_study())
    q = project(mem.read())
    assert set(p.demonstrations) == set(q.demonstrations)
    for k in p.demonstrations:
        assert p.demonstration(k) == q.demonstration(k)
    assert p.tasks == q.tasks and p.studies == q.studies


def test_tasks_studies_and_scenarios(store):
    store.append(example_study())
    p = project(store.read())
    task = p.tasks["task-1"]
    got = (task.worker_id, task.opened, task.fix_demo_id, task.confidence)
    assert got == ("worker-1", 1, "demo-fix", 80.0)
    assert task.session_ids == ("session-1",)
    study = p.studies["study-1"]
    assert study.demo_ids == ("demo-seed", "demo-fix") and study.task_ids == ("task-1",)
    assert study.simulated is True
    sc = p.scenarios["scenario-1"]
    assert sc.scenario.landmark_poses["thing0"].as_array()[0] == pytest.approx(0.65)
    assert sc.difficulty == 1 and sc.unreachable_step_ids == ("s1",)
    assert p.action("action-1").seed.id == "demo-seed"
    assert project(store.read(), as_of=9).tasks == {}


def test_a_previous_frame_binds_to_the_step_then_before_it_and_survives_reorder(store):
    store.append(envelopes(seed_events()))
    store.append(envelopes([StepsReordered(demo_id="seed", arm="right", step_ids=("s2", "s1", "s3"),
                                           gesture_id="g")], prefix="r"))
    demo = project(store.read()).demonstration("seed")
    assert demo.step("s2").frame == FrameRef.step("s1")
    assert [s.id for s in demo.arm_steps(Arm.RIGHT)] == ["s2", "s1", "s3"]


def test_an_event_that_cannot_fold_names_its_seq():
    def rec(seq, event):
        return RecordedEvent(seq, f"e{seq}", "seed", seq, T0, T0, ActorKind.SYSTEM, "x", 1, event)

    events = seed_events()
    log = [rec(i + 1, e) for i, e in enumerate(events)]
    bad = example_event("StepMoved", demo_id="seed", step_id="nope")
    pattern = r"seq 7 StepMoved\(demo_id='seed', step_id='nope'\).*no step 'nope'"
    with pytest.raises(ProjectionError, match=pattern):
        project([*log, rec(7, bad)])
    first = StepFrameChanged(demo_id="seed", step_id="s1", frame="previous", frame_landmark_id=None,
                             gesture_id="g", **pose_fields(POSES["s1"]))
    with pytest.raises(ProjectionError, match=r"seq 7 .*no step precedes it"):
        project([*log, rec(7, first)])
    with pytest.raises(ProjectionError, match="seq order"):
        project([log[0], log[0]])


def test_the_store_refuses_what_the_projection_could_not_fold(store):
    store.append(envelopes(seed_events()))
    from pbd_model.events import EventValidationError

    with pytest.raises(EventValidationError, match=r"frame_step_id='l1'.*same arm"):
        store.append(envelopes([example_event("StepFrameChanged", demo_id="seed", step_id="s3", frame="step",
                                              frame_step_id="l1")], prefix="x"))
    with pytest.raises(EventValidationError, match="no earlier step on the left arm"):
        store.append(envelopes([DemonstrationStarted(demo_id="d2", action_id="a", robot="pr2",
                                                     provider="local_user"),
                                StepRecorded(demo_id="d2", step_id="a", arm="left", frame="previous",
                                             frame_landmark_id=None, gripper="open",
                                             **pose_fields(POSES["l1"]))],
                               prefix="y"))
    one = [DemonstrationStarted(demo_id="d3", action_id="a", robot="pr2", provider="local_user"),
           StepRecorded(demo_id="d3", step_id="a", arm="left", frame="base", frame_landmark_id=None,
                        gripper="open", **pose_fields(POSES["l1"]))]
    store.append(envelopes(one, prefix="z"))
    with pytest.raises(EventValidationError, match="last step"):
        store.append(envelopes([StepDeleted(demo_id="d3", step_id="a", gesture_id="g")], prefix="w"))
