"""Edit events: crowd fixes and PbD+A adaptations of a demonstration's steps.

Every edit carries a `gesture_id`: the edits one user gesture makes together share it (grouping
three poses is three `StepFrameChanged` with one gesture id), so effort counts gestures.
Every edit also carries `derived_from`: null for an edit recorded live (a GUI gesture, a PbD+A
command), else the source it was reconstructed from (the 2014 import derives a fix's edits from
the final bag, e.g. `experiment7/Action4.bag`, since the bags keep only the result).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.demonstration import frame_problems
from pbd_model.events.words import Arm, FrameKind

__all__ = ["StepDeleted", "StepDuplicated", "StepFrameChanged", "StepMoved", "StepsReordered"]

_DEMO = (EntityKind.DEMONSTRATION, ("demo_id",))
_STEP = (EntityKind.STEP, ("demo_id", "step_id"))


@event_type(stream="demo_id", keys=("demo_id", "step_id"), references=(_DEMO, _STEP))
@dataclass(frozen=True, slots=True)
class StepMoved(Event):
    """A step gets a new pose in its (unchanged) frame: a drag or a rotation in the GUI."""

    demo_id: Annotated[str, "the demonstration"]
    step_id: Annotated[str, "the step moved"]
    x: Annotated[float, "[m] new position in the step's frame"]
    y: Annotated[float, "[m]"]
    z: Annotated[float, "[m]"]
    qx: Annotated[float, "new orientation, unit quaternion, scalar last"]
    qy: Annotated[float, ""]
    qz: Annotated[float, ""]
    qw: Annotated[float, ""]
    gesture_id: Annotated[str, "the gesture this edit belongs to"]
    derived_from: Annotated[
        str | None,
        "the source this edit was reconstructed from, e.g. experiment7/Action4.bag; null if recorded live",
    ] = None


@event_type(stream="demo_id", keys=("demo_id", "step_id"),
            references=(_DEMO, _STEP, (EntityKind.STEP, ("demo_id", "frame_step_id"))))
@dataclass(frozen=True, slots=True)
class StepFrameChanged(Event):
    """A step is re-expressed in another frame.

    The pose columns are the step's pose in the NEW frame, computed by the editor so that the
    absolute pose at edit time is unchanged (PbD+A's change of reference frame).
    """

    demo_id: Annotated[str, "the demonstration"]
    step_id: Annotated[str, "the step"]
    frame: Annotated[FrameKind, "base | landmark | step | previous"]
    frame_landmark_id: Annotated[str | None, "the landmark when frame is landmark, else null"]
    x: Annotated[float, "[m] position in the new frame"]
    y: Annotated[float, "[m]"]
    z: Annotated[float, "[m]"]
    qx: Annotated[float, "orientation in the new frame, scalar last"]
    qy: Annotated[float, ""]
    qz: Annotated[float, ""]
    qw: Annotated[float, ""]
    gesture_id: Annotated[str, "the gesture this edit belongs to"]
    frame_step_id: Annotated[str | None, "the step (same arm) when frame is step, else null"] = None
    derived_from: Annotated[
        str | None,
        "the source this edit was reconstructed from, e.g. experiment7/Action4.bag; null if recorded live",
    ] = None

    def _check(self) -> list[tuple[str, object, str]]:
        return frame_problems(self.frame, self.frame_landmark_id, self.frame_step_id, self.step_id)


@event_type(
    stream="demo_id", keys=("demo_id", "step_id", "new_step_id"),
    creates=((EntityKind.STEP, ("demo_id", "new_step_id")),),
    references=(_DEMO, _STEP),
)
@dataclass(frozen=True, slots=True)
class StepDuplicated(Event):
    """A copy of a step (same arm, pose, frame, gripper, joints) gets a new id.

    As the domain's `adaptation.Duplicate`: the copy is appended at the end of its arm.
    Consecutive `StepDuplicated` events of one demonstration with one `gesture_id` are one
    duplicate edit: copies appended in event order, and a copy whose frame is (`step`) another
    step copied by the same gesture is made relative to that step's copy, so a copied group
    stays a group.
    """

    demo_id: Annotated[str, "the demonstration"]
    step_id: Annotated[str, "the source step"]
    new_step_id: Annotated[str, "the copy's id, new in the demonstration"]
    gesture_id: Annotated[str, "the gesture this edit belongs to"]
    derived_from: Annotated[
        str | None,
        "the source this edit was reconstructed from, e.g. experiment7/Action4.bag; null if recorded live",
    ] = None

    def _check(self) -> list[tuple[str, object, str]]:
        if self.new_step_id == self.step_id:
            return [("new_step_id", self.new_step_id, "must differ from step_id")]
        return []


@event_type(stream="demo_id", keys=("demo_id", "step_id"), references=(_DEMO, _STEP))
@dataclass(frozen=True, slots=True)
class StepDeleted(Event):
    """A step is removed (as the domain's `adaptation.Delete`): a step relative to it takes the
    deleted step's frame and the composed pose, so its absolute pose is unchanged. The last
    step of a demonstration cannot be deleted."""

    demo_id: Annotated[str, "the demonstration"]
    step_id: Annotated[str, "the step removed"]
    gesture_id: Annotated[str, "the gesture this edit belongs to"]
    derived_from: Annotated[
        str | None,
        "the source this edit was reconstructed from, e.g. experiment7/Action4.bag; null if recorded live",
    ] = None


@event_type(
    stream="demo_id", keys=("demo_id", "arm"),
    references=(_DEMO, (EntityKind.STEP, ("demo_id", "step_ids"))),
)
@dataclass(frozen=True, slots=True)
class StepsReordered(Event):
    """One arm's steps get a new order: `step_ids` is a permutation of that arm's current steps."""

    demo_id: Annotated[str, "the demonstration"]
    arm: Annotated[Arm, "left | right"]
    step_ids: Annotated[tuple[str, ...], "list<string>: every step of the arm, in the new order"]
    gesture_id: Annotated[str, "the gesture this edit belongs to"]
    derived_from: Annotated[
        str | None,
        "the source this edit was reconstructed from, e.g. experiment7/Action4.bag; null if recorded live",
    ] = None

    def _check(self) -> list[tuple[str, object, str]]:
        if len(set(self.step_ids)) != len(self.step_ids):
            return [("step_ids", list(self.step_ids), "a step id is repeated")]
        if not self.step_ids:
            return [("step_ids", [], "must list the arm's steps")]
        return []
