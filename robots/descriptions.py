"""Where the PR2 and Fetch models come from, and which part of each one an arm is.

- PR2: `pr2.urdf` of the installed `example-robot-data` package (found through the package's own
  file list, `importlib.metadata`, never a hard-coded path). Both 7-DoF arms; the torso lift
  joint is a fixed parameter (see `robots.calibration.PR2_TORSO_LIFT_M`).
- Fetch: `robots/models/fetch.urdf`, a kinematic URDF shipped as package data whose every number
  is copied from the public fetch_description (the file says where from). One 7-DoF arm plus
  the prismatic torso lift, which is a *joint variable* of the arm here (8 values per
  configuration, torso first), because the Fetch programs of the PbD+A study use the torso.

Frames: every pose of an arm is expressed in the robot's `base_link`. The end-effector frame is
`{r,l}_wrist_roll_link` for the PR2 (the frame the 2014 study's `ee_pose` was recorded in: FK of
the recorded joint angles reproduces it to 1e-16 m, see `tests/robots/test_calibration_2014.py`)
and `gripper_link` for Fetch (the end effector of Fetch's own MoveIt configuration).
Fetch has one arm; it answers to the name "right" so that single-arm code and `--arm right`
work for both robots.
"""

from __future__ import annotations

import functools
import importlib.metadata
import importlib.resources
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal, get_args

from pbd_model.errors import PbdError

__all__ = [
    "ARM_SIDES",
    "ROBOT_NAMES",
    "ArmDescription",
    "ArmSide",
    "RobotDescription",
    "RobotName",
    "UnknownRobot",
    "describe",
    "fetch_urdf_path",
    "pr2_urdf_path",
]

RobotName = Literal["pr2", "fetch"]
ArmSide = Literal["right", "left"]
ROBOT_NAMES: Final[tuple[str, ...]] = get_args(RobotName)
ARM_SIDES: Final[tuple[str, ...]] = get_args(ArmSide)

_PR2_ARM_JOINTS: Final = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upper_arm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
_FETCH_JOINTS: Final = (
    "torso_lift_joint",
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)


class UnknownRobot(PbdError):
    """A robot or arm name that is not one of the known ones."""


@dataclass(frozen=True, slots=True)
class ArmDescription:
    """Which joints and frames of a URDF make one arm.

    Attributes:
        side: the arm's name ("right", "left").
        joint_names: the URDF joints whose values form the arm's configuration, base to tip.
        base_frame: URDF link the arm's poses are expressed in.
        ee_frame: URDF link (or frame) whose pose the arm's FK returns.
    """

    side: ArmSide
    joint_names: tuple[str, ...]
    base_frame: str
    ee_frame: str


@dataclass(frozen=True, slots=True)
class RobotDescription:
    """A robot's model file and its arms.

    Attributes:
        name: "pr2" or "fetch".
        urdf: path of the installed URDF file.
        arms: the arm descriptions by side.
        torso_joint: name of the torso lift joint.
        torso_is_variable: True when the torso is one of the arm's joint variables (Fetch);
            False when it is locked at a parameter value (PR2).
    """

    name: RobotName
    urdf: Path
    arms: tuple[ArmDescription, ...]
    torso_joint: str
    torso_is_variable: bool


def pr2_urdf_path() -> Path:
    """The installed `pr2.urdf` of the example-robot-data package.

    Raises:
        UnknownRobot: the package or its file is not installed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:
        raise UnknownRobot("the PR2 model needs the example-robot-data package") from err
    for f in dist.files or ():
        if f.as_posix().endswith("pr2_description/urdf/pr2.urdf"):
            path = Path(str(dist.locate_file(f)))
            if path.is_file():
                return path
    raise UnknownRobot("example-robot-data is installed but has no pr2_description/urdf/pr2.urdf")


def fetch_urdf_path() -> Path:
    """The Fetch kinematic URDF shipped as package data in `robots/models/`."""
    path = Path(str(importlib.resources.files("robots") / "models" / "fetch.urdf"))
    if not path.is_file():
        raise UnknownRobot(f"the Fetch model file is missing: {path}")
    return path


@functools.cache
def describe(name: str) -> RobotDescription:
    """The description of robot `name` ("pr2" or "fetch").

    Cached per name (the description is immutable): locating the PR2 URDF scans the installed
    package's file list (`importlib.metadata`), ~10-60 ms, which `load_robot` paid on every call
    before looking at its model cache. A failed lookup raises and is not cached.

    Raises:
        UnknownRobot: `name` is not a known robot.
    """
    if name == "pr2":
        arms = tuple(
            ArmDescription(
                side=side,
                joint_names=tuple(f"{side[0]}_{j}" for j in _PR2_ARM_JOINTS),
                base_frame="base_link",
                ee_frame=f"{side[0]}_wrist_roll_link",
            )
            for side in ("right", "left")
        )
        return RobotDescription("pr2", pr2_urdf_path(), arms, "torso_lift_joint", False)
    if name == "fetch":
        arm = ArmDescription("right", _FETCH_JOINTS, "base_link", "gripper_link")
        return RobotDescription("fetch", fetch_urdf_path(), (arm,), "torso_lift_joint", True)
    raise UnknownRobot(f"robot {name!r}: unknown, expected one of {', '.join(ROBOT_NAMES)}")
