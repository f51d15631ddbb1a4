"""The PbD+A study's four Fetch scenarios as scenes and goals, and the layout its scripted users see.

Start scenes (adaptation paper V-B, Fig. 4; positions from `robots.scenes`): box1 is the leftmost
box, box2 and box3 follow 10 cm apart to the robot's right.

| scenario | source start | source goal | target start | target goal |
| --- | --- | --- | --- | --- |
| 1 | box1 | box1 in the right bin | box1..3 | all three in the right bin |
| 2 | box1 | box1 in the right bin | the bath toy where box1 was | the toy in the right bin |
| 3 | box1..3 | each box 10 cm to the left (+-2 cm) | box1..3 | each box 5 cm to the left (+-2 cm) |
| 4 | box1, box2, two bins | box1 in the left bin, then box2 in the right | the same | box2, then box1 |
"""

from __future__ import annotations

from typing import Final

import numpy as np

from pbd_model.errors import ValidationError
from pbd_model.geometry import quat_from_matrix
from pbd_model.landmarks import Landmark
from pbd_model.pbda_study import SCENARIOS, PbdaLayout, Phase
from robots.executor import FETCH_GRIPPER, Goal, ObjectGoal, Region
from robots.scenes import PBDA_FIRST_BOX_XY_M, Scene, bath_toy, pbda_bin, pbda_boxes, pbda_scene

__all__ = ["DROP_CLEARANCE_M", "TOP_DOWN_QUATERNION", "goal", "layout", "start_scene"]

# Top-down grasp: approach (ee x) along -z, closing axis (ee y) along base x, so the fingers
# open along the row's depth and never reach into the neighbouring boxes 10 cm away along y.
TOP_DOWN_QUATERNION: Final = quat_from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))
DROP_CLEARANCE_M: Final = 0.10  # [m] the tool point above the bin's rim when dropping


def _check(scenario: int, phase: str) -> None:
    if scenario not in SCENARIOS or phase not in ("source", "target"):
        raise ValidationError(f"PbD+A scene: scenario={scenario!r} (1..4), phase={phase!r} (source | target)")


def start_scene(scenario: int, phase: Phase) -> Scene:
    """The scene at the start of an action (table above)."""
    _check(scenario, phase)
    sid = f"pbda/s{scenario}/{phase}"
    if scenario in (1, 2) and phase == "source":
        return pbda_scene(sid, pbda_boxes(1))
    if scenario == 1:
        return pbda_scene(sid, pbda_boxes(3))
    if scenario == 2:
        return pbda_scene(sid, (bath_toy("toy", PBDA_FIRST_BOX_XY_M),))
    if scenario == 3:
        return pbda_scene(sid, pbda_boxes(3))
    return pbda_scene(sid, pbda_boxes(2), bins=("left", "right"))


def goal(scenario: int, phase: Phase) -> Goal:
    """The goal of an action (table above)."""
    _check(scenario, phase)
    right = Region.in_bin(pbda_bin("right")[0])
    left = Region.in_bin(pbda_bin("left")[0])
    if scenario == 1:
        ids = ("box1",) if phase == "source" else ("box1", "box2", "box3")
        return Goal(tuple(ObjectGoal(i, right) for i in ids))
    if scenario == 2:
        return Goal((ObjectGoal("box1" if phase == "source" else "toy", right),))
    if scenario == 3:
        dy = 0.10 if phase == "source" else 0.05
        return Goal(tuple(ObjectGoal(f"box{k}", Region.moved(f"box{k}", [0.0, dy, 0.0])) for k in (1, 2, 3)))
    order = ("box1", "box2") if phase == "source" else ("box2", "box1")
    return Goal((ObjectGoal("box1", left), ObjectGoal("box2", right)), order)


def layout() -> PbdaLayout:
    """What the scripted users perceive and where they drop: the scenes' landmarks, the points
    above the bins, Fetch's top-down grasp (the tool point is gripper_link's origin)."""
    phases: tuple[Phase, ...] = ("source", "target")
    lms: dict[tuple[int, Phase], tuple[Landmark, ...]] = {
        (s, p): start_scene(s, p).landmarks() for s in SCENARIOS for p in phases
    }
    drops = {}
    for side in ("right", "left"):
        b, _ = pbda_bin(side)
        drops[side] = np.array([b.xy_m[0], b.xy_m[1], b.rim_m + DROP_CLEARANCE_M])
    return PbdaLayout(lms, drops, TOP_DOWN_QUATERNION, FETCH_GRIPPER.tool_offset_m)
