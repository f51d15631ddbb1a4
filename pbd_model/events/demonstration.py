"""Demonstration events: a demonstration is the events that recorded it, not a stored object.

A `DemonstrationStarted` with a `parent_demo_id` starts as a copy of that demonstration's steps
(the parent's state as of the start event's seq: same step ids, order, poses, frames, grippers);
edits then change the copy. Steps of each arm are ordered by when they were recorded (or
duplicated / reordered). Step ids are unique within a demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.words import Arm, FrameKind, Gripper, Provider, RobotName

__all__ = ["DemonstrationCompleted", "DemonstrationStarted", "StepRecorded", "frame_problems"]

_DEMO = (EntityKind.DEMONSTRATION, ("demo_id",))


def frame_problems(
    frame: str, frame_landmark_id: str | None, frame_step_id: str | None, step_id: str
) -> list[tuple[str, object, str]]:
    """`frame_landmark_id` is set exactly when `frame` is `landmark`, `frame_step_id` exactly
    when it is `step` (and never the step itself)."""
    out: list[tuple[str, object, str]] = []
    if frame == "landmark" and frame_landmark_id is None:
        out.append(("frame_landmark_id", None, "required when frame is landmark"))
    if frame != "landmark" and frame_landmark_id is not None:
        out.append(("frame_landmark_id", frame_landmark_id, f"must be null when frame is {frame}"))
    if frame == "step" and frame_step_id is None:
        out.append(("frame_step_id", None, "required when frame is step"))
    if frame != "step" and frame_step_id is not None:
        out.append(("frame_step_id", frame_step_id, f"must be null when frame is {frame}"))
    if frame_step_id is not None and frame_step_id == step_id:
        out.append(("frame_step_id", frame_step_id, "a step cannot be relative to itself"))
    return out


@event_type(
    stream="demo_id", keys=("demo_id",), creates=(_DEMO,),
    references=(
        (EntityKind.DEMONSTRATION, ("parent_demo_id",)),
        (EntityKind.SCENE, ("scene_id",)),
        (EntityKind.STUDY, ("study_id",)),
        (EntityKind.TASK, ("task_id",)),
    ),
)
@dataclass(frozen=True, slots=True)
class DemonstrationStarted(Event):
    """A demonstration begins: by a local user, a crowd worker (a fix) or an adaptation."""

    demo_id: Annotated[str, "the demonstration's id (its stream)"]
    action_id: Annotated[str, "the action (goal) it demonstrates"]
    robot: Annotated[RobotName, "pr2 | fetch"]
    provider: Annotated[Provider, "local_user | crowd_worker | adaptation"]
    parent_demo_id: Annotated[str | None, "the demonstration it starts from (copied), if any"] = None
    scene_id: Annotated[str | None, "the scene (LandmarksObserved) it was demonstrated in"] = None
    task_id: Annotated[str | None, "the crowd task it answers, for a fix"] = None
    study_id: Annotated[str | None, "the study, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        if self.parent_demo_id == self.demo_id:
            return [("parent_demo_id", self.parent_demo_id, "a demonstration cannot start from itself")]
        return []


@event_type(
    stream="demo_id", keys=("demo_id", "step_id"),
    creates=((EntityKind.STEP, ("demo_id", "step_id")),),
    references=(_DEMO, (EntityKind.STEP, ("demo_id", "frame_step_id"))),
)
@dataclass(frozen=True, slots=True)
class StepRecorded(Event):
    """One saved end-effector state of one arm, appended at the end of that arm's steps."""

    demo_id: Annotated[str, "the demonstration"]
    step_id: Annotated[str, "unique within the demonstration"]
    arm: Annotated[Arm, "left | right"]
    frame: Annotated[FrameKind, "base | landmark | step | previous (see words.FrameKind)"]
    frame_landmark_id: Annotated[str | None, "the landmark when frame is landmark, else null"]
    x: Annotated[float, "[m] end-effector position in the frame"]
    y: Annotated[float, "[m]"]
    z: Annotated[float, "[m]"]
    qx: Annotated[float, "unit quaternion, scalar last, in the frame"]
    qy: Annotated[float, ""]
    qz: Annotated[float, ""]
    qw: Annotated[float, ""]
    gripper: Annotated[Gripper, "open | closed"]
    joint_angles: Annotated[tuple[float, ...] | None, "[rad] the arm's recorded joint angles, if any"] = None
    frame_step_id: Annotated[str | None, "the step (same arm) when frame is step, else null"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        return frame_problems(self.frame, self.frame_landmark_id, self.frame_step_id, self.step_id)


@event_type(stream="demo_id", keys=("demo_id",), references=(_DEMO,))
@dataclass(frozen=True, slots=True)
class DemonstrationCompleted(Event):
    """The demonstrator finished; later edits still apply (an adaptation or fix is a new demo)."""

    demo_id: Annotated[str, "the demonstration"]
