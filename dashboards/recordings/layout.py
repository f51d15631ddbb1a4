"""Entity paths and timeline names of a crowd-pbd recording: the contract tests and readers rely on.

Layout (everything spatial is under `/world`, whose frame is the robot's base frame):

    /world/table                      Boxes3D, static: the table top, thin dark grey
    /world/landmarks                  Boxes3D, static: one semi-transparent green box per landmark
    /world/steps/{arm}/poses          the step poses of that arm, three archetypes on one entity:
                                      Points3D, one point per step, label = step index (markers);
                                      Arrows3D, x, y, z axes (red, green, blue) of each pose (axes);
                                      LineStrips3D, a small open/closed gripper outline per step
                                      (grippers)
    /world/steps/{arm}/path           LineStrips3D: thin grey line through that arm's steps in order
    /world/steps/{arm}/landmark_links LineStrips3D: thick green line, landmark-relative step -> landmark
    /world/current_step               Points3D on `step`: the step being executed
    /world/{robot}/...                the URDF model (visual geometry, static), if a posture is given
    /world/robot_joints               Transform3D on `step` and `motion`: one row per (sample,
                                      joint), the joint's parent -> child link transform (named frames)
    /step_list                        TextDocument (markdown): the step list, current step marked
    /metrics/unreachable_steps        Scalars: unreachable steps (so far on `step`, total on `edit`)

Timelines:
    step          sequence, one value per step 0..N-1: the execution through the steps
    edit          sequence 0..E: the fix as opened (0) and after each edit event (crowd fixes only)
    worker_clock  duration [s] since the task opened, on the same rows as `edit`
    motion        duration [s]: the robot moving along its joint path between steps (linear in
                  joint space, MOTION_SAMPLES_PER_STEP samples and a nominal 2 s per step)
"""

from __future__ import annotations

from typing import Final

__all__ = [
    "CURRENT_STEP",
    "LANDMARKS",
    "ROBOT_JOINTS",
    "STEPS",
    "STEP_LIST",
    "TABLE",
    "TIMELINE_EDIT",
    "TIMELINE_MOTION",
    "TIMELINE_STEP",
    "TIMELINE_WORKER_CLOCK",
    "UNREACHABLE_SERIES",
    "WORLD",
    "step_entity",
]

WORLD: Final = "/world"
TABLE: Final = "/world/table"
LANDMARKS: Final = "/world/landmarks"
STEPS: Final = "/world/steps"
CURRENT_STEP: Final = "/world/current_step"
ROBOT_JOINTS: Final = "/world/robot_joints"
STEP_LIST: Final = "/step_list"
UNREACHABLE_SERIES: Final = "/metrics/unreachable_steps"

TIMELINE_STEP: Final = "step"
TIMELINE_EDIT: Final = "edit"
TIMELINE_WORKER_CLOCK: Final = "worker_clock"
TIMELINE_MOTION: Final = "motion"


POSE_PARTS: Final = ("markers", "axes", "grippers")  # the archetypes of `/world/steps/{arm}/poses`


def step_entity(arm: str, part: str) -> str:
    """The entity of `part` (markers, axes, grippers, path, landmark_links) of `arm`'s steps:
    `/world/steps/{arm}/poses` for the first three (one entity: every entity costs each file a
    chunk per timeline, ~1 kB each, whatever its data), `/world/steps/{arm}/{part}` else."""
    return f"{STEPS}/{arm}/{'poses' if part in POSE_PARTS else part}"
