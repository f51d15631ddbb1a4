"""Domain edits as edit events: the one mapping of a PbD+A edit (`pbd_model.adaptation`) to the
event log's vocabulary (`pbd_model.events.edits`), used by the simulated PbD+A study and the web
editor alike, so a gesture in the browser and a scripted one write the same events."""

from __future__ import annotations

from typing import TypedDict

import numpy as np

from pbd_model.action import Demonstration, FrameKind, Step
from pbd_model.adaptation import ChangeFrame, Delete, Duplicate, Edit, Group, MoveGroup, Reorder, SetPose
from pbd_model.events import (
    PoseFields,
    StepDeleted,
    StepDuplicated,
    StepFrameChanged,
    StepMoved,
    StepsReordered,
    pose_fields,
)

__all__ = ["FrameFields", "edit_events", "frame_columns", "pose_columns"]


def pose_columns(step: Step) -> PoseFields:
    """A step's pose in its frame as the events' pose columns."""
    return pose_fields(step.pose_array())


class FrameFields(TypedDict):
    """The frame columns of a step event."""

    frame: FrameKind
    frame_landmark_id: str | None
    frame_step_id: str | None


def frame_columns(step: Step) -> FrameFields:
    """A step's frame as the events' frame columns."""
    f = step.frame
    return FrameFields(
        frame=f.kind,
        frame_landmark_id=f.target if f.kind is FrameKind.LANDMARK else None,
        frame_step_id=f.target if f.kind is FrameKind.STEP else None,
    )


def edit_events(demo_id: str, before: Demonstration, edit: Edit, after: Demonstration) -> list:
    """The edit events of one domain edit (poses from the demonstration after the edit)."""
    g = edit.gesture_id
    if isinstance(edit, Duplicate):
        return [
            StepDuplicated(demo_id=demo_id, step_id=s, new_step_id=n, gesture_id=g)
            for s, n in zip(edit.step_ids, edit.new_ids, strict=True)
        ]
    if isinstance(edit, Delete):
        return [StepDeleted(demo_id=demo_id, step_id=s, gesture_id=g) for s in edit.step_ids]
    if isinstance(edit, Reorder):
        return [StepsReordered(demo_id=demo_id, arm=edit.arm, step_ids=edit.order, gesture_id=g)]
    if isinstance(edit, ChangeFrame | Group | MoveGroup | SetPose):
        out = []
        for s in after.all_steps:
            old = before.step(s.id)
            if s.frame != old.frame:
                out.append(StepFrameChanged(demo_id=demo_id, step_id=s.id, gesture_id=g,
                                            **frame_columns(s), **pose_columns(s)))
            elif not np.array_equal(s.pose_array(), old.pose_array()):
                out.append(StepMoved(demo_id=demo_id, step_id=s.id, gesture_id=g, **pose_columns(s)))
        return out
    raise TypeError(f"no event mapping for edit {type(edit).__name__}")
