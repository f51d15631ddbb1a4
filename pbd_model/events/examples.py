"""Valid example events: one of every type, with keyword overrides, and a coherent study log.

For tests, docs and notebooks: `example_event("StepMoved", x=0.7)` is a valid `StepMoved`;
`example_study()` is a list of envelopes using every event type in an order that satisfies every
reference rule (a seed demonstration, a scenario, a crowd task, its fix, an execution, an
answer). Clock and ids are fixed, so the output is deterministic.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

from pbd_model.events.base import EVENT_TYPES, Event, LandmarkPose
from pbd_model.events.envelope import Envelope
from pbd_model.events.words import ActorKind

__all__ = ["EXAMPLE_T0", "example_event", "example_study"]

EXAMPLE_T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)
_POSE = {"x": 0.6, "y": -0.1, "z": 0.8, "qx": 0.0, "qy": 0.7071067811865476, "qz": 0.0,
         "qw": 0.7071067811865476}
_LM = LandmarkPose("thing0", 0.08, 0.08, 0.2, 0.65, 0.0, 0.72, 0.0, 0.0, 0.0, 1.0)

_EXAMPLES: dict[str, dict[str, Any]] = {
    "StudyDefined": dict(study_id="study-1", name="example study", robot="pr2",
                         source="examples", simulated=True, description="one of every event"),
    "LandmarksObserved": dict(scene_id="scene-1", landmarks=(_LM,), study_id="study-1"),
    "DemonstrationStarted": dict(demo_id="demo-seed", action_id="action-1", robot="pr2",
                                 provider="local_user", scene_id="scene-1", study_id="study-1"),
    "StepRecorded": dict(demo_id="demo-seed", step_id="s1", arm="right", frame="landmark",
                         frame_landmark_id="thing0", gripper="open",
                         joint_angles=(0.1, -0.2, 0.3, -1.2, 0.0, -0.5, 0.0), **_POSE),
    "DemonstrationCompleted": dict(demo_id="demo-seed"),
    "StepMoved": dict(demo_id="demo-fix", step_id="s1", gesture_id="g1", **_POSE),
    "StepFrameChanged": dict(demo_id="demo-fix", step_id="s2", frame="previous",
                             frame_landmark_id=None, gesture_id="g2", **_POSE),
    "StepDuplicated": dict(demo_id="demo-fix", step_id="s1", new_step_id="s1-copy", gesture_id="g3"),
    "StepDeleted": dict(demo_id="demo-fix", step_id="s1-copy", gesture_id="g4"),
    "StepsReordered": dict(demo_id="demo-fix", arm="right", step_ids=("s2", "s1"), gesture_id="g5"),
    "ScenarioSampled": dict(scenario_id="scenario-1", action_id="action-1", purpose="query",
                            landmarks=(_LM,), sampler="uniform-table",
                            sampler_settings_json='{"max_tries": 100}', seed=7,
                            seed_demo_id="demo-seed", difficulty=1, unreachable_step_ids=("s1",),
                            study_id="study-1"),
    "TaskAssigned": dict(task_id="task-1", scenario_id="scenario-1", worker_id="worker-1",
                         demo_id="demo-seed", study_id="study-1"),
    "WorkerSessionStarted": dict(session_id="session-1", worker_id="worker-1", study_id="study-1"),
    "InstructionsViewed": dict(session_id="session-1", page="tutorial-1", duration_s=42.5),
    "TaskOpened": dict(task_id="task-1", session_id="session-1"),
    "FixSubmitted": dict(task_id="task-1", demo_id="demo-fix", confidence=80.0,
                         confidence_scale="percent"),
    "WorkerSessionEnded": dict(session_id="session-1", reason="completed"),
    "ExecutionFinished": dict(execution_id="exec-1", demo_id="demo-fix", scenario_id="scenario-1",
                              score="s_o", rank=1, outcome="success", source="simulated",
                              study_id="study-1"),
    "StudyPublished": dict(study_id="study-1", platform="prolific", seed_demo_ids=("demo-seed",),
                           tasks_per_action=5, confidence_scale="ordinal", completion_code="C0DE1",
                           sampler_settings_json="{}"),
    "WebSessionEntered": dict(session_id="session-1", token_sha256="0" * 64, platform="prolific",
                              platform_worker_id="pid-1", platform_study_id="st-1",
                              platform_session_id="se-1"),
    "TaskSkipped": dict(task_id="task-1", reason="cannot be fixed"),
    "EditReverted": dict(demo_id="demo-fix", gesture_id="g7", reverted_gesture_id="g1", kind="undo"),
    "QuestionnaireTextAnswered": dict(worker_id="worker-1", instrument="free-text", item="comments",
                                      text="the rings were hard to grab", study_id="study-1"),
    "QuestionnaireAnswered": dict(worker_id="worker-1", instrument="NASA-TLX", item="mental-demand",
                                  value=35.0, scale_min=0.0, scale_max=100.0, study_id="study-1"),
}


def example_event(event_type: str, **overrides: Any) -> Event:
    """A valid event of `event_type` (CamelCase), with fields replaced by `overrides`."""
    return EVENT_TYPES[event_type](**{**_EXAMPLES[event_type], **overrides})


def example_study() -> list[Envelope]:
    """A coherent log touching every event type (33 envelopes, ids `ex-001` ...)."""
    e = example_event
    events: list[tuple[ActorKind, str, Event]] = [
        (ActorKind.SYSTEM, "examples", e("StudyDefined")),
        (ActorKind.LOCAL_USER, "researcher", e("StudyPublished")),
        (ActorKind.ROBOT, "pr2", e("LandmarksObserved")),
        (ActorKind.LOCAL_USER, "user-1", e("DemonstrationStarted")),
        (ActorKind.LOCAL_USER, "user-1", e("StepRecorded")),
        (ActorKind.LOCAL_USER, "user-1", e("StepRecorded", step_id="s2", frame="previous",
                                           frame_landmark_id=None, gripper="closed", joint_angles=None)),
        (ActorKind.LOCAL_USER, "user-1", e("StepRecorded", step_id="l1", arm="left", frame="base",
                                           frame_landmark_id=None, joint_angles=None)),
        (ActorKind.LOCAL_USER, "user-1", e("StepRecorded", step_id="l2", arm="left", frame="step",
                                           frame_landmark_id=None, frame_step_id="l1", joint_angles=None)),
        (ActorKind.LOCAL_USER, "user-1", e("DemonstrationCompleted")),
        (ActorKind.SYSTEM, "sampler", e("ScenarioSampled")),
        (ActorKind.SYSTEM, "crowd", e("TaskAssigned")),
        (ActorKind.CROWD_WORKER, "worker-1", e("WorkerSessionStarted")),
        (ActorKind.CROWD_WORKER, "worker-1", e("WebSessionEntered")),
        (ActorKind.CROWD_WORKER, "worker-1", e("InstructionsViewed")),
        (ActorKind.CROWD_WORKER, "worker-1", e("TaskOpened")),
        (ActorKind.CROWD_WORKER, "worker-1", e("DemonstrationStarted", demo_id="demo-fix",
                                               provider="crowd_worker", parent_demo_id="demo-seed",
                                               task_id="task-1")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepMoved")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepMoved", x=0.62, gesture_id="g1")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepMoved", x=0.6, gesture_id="g7")),
        (ActorKind.CROWD_WORKER, "worker-1", e("EditReverted")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepFrameChanged")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepDuplicated")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepDeleted")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepsReordered")),
        (ActorKind.CROWD_WORKER, "worker-1", e("StepsReordered", step_ids=("s1", "s2"), gesture_id="g6")),
        (ActorKind.CROWD_WORKER, "worker-1", e("DemonstrationCompleted", demo_id="demo-fix")),
        (ActorKind.CROWD_WORKER, "worker-1", e("FixSubmitted")),
        (ActorKind.CROWD_WORKER, "worker-1", e("WorkerSessionEnded")),
        (ActorKind.CROWD_WORKER, "worker-1", e("QuestionnaireAnswered")),
        (ActorKind.CROWD_WORKER, "worker-1", e("QuestionnaireTextAnswered")),
        (ActorKind.CROWD_WORKER, "worker-1", e("TaskSkipped")),
        (ActorKind.ROBOT, "pr2", e("ExecutionFinished")),
        (ActorKind.ROBOT, "pr2", e("ExecutionFinished", execution_id="exec-2", rank=2,
                                   outcome="failure", failure_reason="grasp missed")),
    ]
    return [
        Envelope(ev, f"ex-{i:03d}", EXAMPLE_T0 + timedelta(seconds=10 * i), kind, actor)
        for i, (kind, actor, ev) in enumerate(events, start=1)
    ]
