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

Limit sets (`LimitSet`): every joint has its hard `<limit lower upper>` and, where the URDF
says so, the `<safety_controller soft_lower_limit soft_upper_limit>` inside them. "soft" is the
default (`DEFAULT_LIMITS`): the PR2's safety controller holds the joints there, and the IK the
2014 system used (`pr2_arm_kinematics`) accepts only configurations inside them; "hard" is
there for comparison. A joint without soft values keeps its hard ones in the soft set (the PR2
forearm and wrist rolls are continuous; Fetch's description has no `safety_controller`
soft limits on its torso and arm joints, so Fetch's soft set equals its hard one; see
`robots/models/fetch.urdf`). `urdf_joint_limits` reads both sets straight from the XML
(Pinocchio reads only the hard ones).
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal, cast, get_args

from pbd_model.errors import PbdError

__all__ = [
    "ARM_SIDES",
    "DEFAULT_LIMITS",
    "LIMIT_SETS",
    "ROBOT_NAMES",
    "ArmDescription",
    "ArmSide",
    "JointLimits",
    "LimitSet",
    "RobotDescription",
    "RobotName",
    "UnknownRobot",
    "check_limit_set",
    "describe",
    "fetch_urdf_path",
    "pr2_urdf_path",
    "urdf_joint_limits",
]

RobotName = Literal["pr2", "fetch"]
ArmSide = Literal["right", "left"]
LimitSet = Literal["soft", "hard"]
ROBOT_NAMES: Final[tuple[str, ...]] = get_args(RobotName)
ARM_SIDES: Final[tuple[str, ...]] = get_args(ArmSide)
LIMIT_SETS: Final[tuple[str, ...]] = get_args(LimitSet)
DEFAULT_LIMITS: Final = "soft"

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


def check_limit_set(limits: object) -> LimitSet:
    """`limits` if it names a limit set ("soft", "hard").

    Raises:
        UnknownRobot: any other value, naming it and the known sets.
    """
    if not isinstance(limits, str) or limits not in LIMIT_SETS:
        raise UnknownRobot(f"limits={limits!r}: unknown limit set, expected one of "
                           f"{', '.join(LIMIT_SETS)}")
    return cast("LimitSet", limits)  # one of LIMIT_SETS (checked above)


@dataclass(frozen=True, slots=True)
class JointLimits:
    """One joint's limits as its URDF gives them [rad, or m for prismatic joints].

    Attributes:
        name: the URDF joint.
        type: the URDF joint type ("revolute", "prismatic", "continuous", ...).
        hard_lower, hard_upper: `<limit lower upper>` (-inf, inf for continuous joints).
        soft_lower, soft_upper: `<safety_controller soft_lower_limit soft_upper_limit>`, each
            the hard value where the URDF gives none.
        soft_source: where the soft values come from: "safety_controller", or "hard" when the
            joint has no safety_controller soft limits (the soft set is the hard one there).
    """

    name: str
    type: str
    hard_lower: float
    hard_upper: float
    soft_lower: float
    soft_upper: float
    soft_source: str

    def bounds(self, limits: LimitSet) -> tuple[float, float]:
        """(lower, upper) of the named set."""
        if check_limit_set(limits) == "soft":
            return self.soft_lower, self.soft_upper
        return self.hard_lower, self.hard_upper


def _float_attr(el: ET.Element, attr: str, where: str) -> float | None:
    raw = el.get(attr)
    if raw is None:
        return None
    try:
        v = float(raw)
    except ValueError:
        raise UnknownRobot(f"{where}: {attr}={raw!r} is not a number") from None
    if not math.isfinite(v):
        raise UnknownRobot(f"{where}: {attr}={raw!r} is not finite")
    return v


@functools.cache
def _joint_limits(urdf: str) -> Mapping[str, JointLimits]:
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as err:
        raise UnknownRobot(f"cannot read joint limits from {urdf}: {err}") from None
    out: dict[str, JointLimits] = {}
    for joint in root.findall("joint"):  # top-level joints (transmissions name joints too)
        name, jtype = joint.get("name"), joint.get("type", "")
        if not name or jtype in ("fixed", "floating", "planar"):
            continue
        where = f"{urdf}: joint {name}"
        limit = joint.find("limit")
        if jtype == "continuous":
            lo, hi = -math.inf, math.inf
        else:
            lo = _float_attr(limit, "lower", where) if limit is not None else None
            hi = _float_attr(limit, "upper", where) if limit is not None else None
            lo = 0.0 if lo is None else lo  # the URDF default
            hi = 0.0 if hi is None else hi
        soft_lo, soft_hi, source = lo, hi, "hard"
        safety = joint.find("safety_controller")
        if safety is not None and jtype != "continuous":
            s_lo = _float_attr(safety, "soft_lower_limit", where)
            s_hi = _float_attr(safety, "soft_upper_limit", where)
            if s_lo is not None or s_hi is not None:
                soft_lo = lo if s_lo is None else s_lo
                soft_hi = hi if s_hi is None else s_hi
                source = "safety_controller"
                if not (lo <= soft_lo < soft_hi <= hi):
                    raise UnknownRobot(
                        f"{where}: soft limits [{soft_lo}, {soft_hi}] are not inside the hard "
                        f"limits [{lo}, {hi}]")
        out[name] = JointLimits(name, jtype, lo, hi, soft_lo, soft_hi, source)
    return out


def urdf_joint_limits(urdf: str | Path, joints: Iterable[str]) -> tuple[JointLimits, ...]:
    """The hard and soft limits of `joints`, in that order, read from the URDF's XML.

    Raises:
        UnknownRobot: an unreadable file, a joint it lacks, non-numeric limit values, or soft
            limits outside the hard ones.
    """
    table = _joint_limits(str(urdf))
    names = list(joints)
    missing = [j for j in names if j not in table]
    if missing:
        raise UnknownRobot(f"{urdf}: no joints {missing}")
    return tuple(table[j] for j in names)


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
    import importlib.metadata  # here, not at import: ~0.15 s that the CLI's --help need not pay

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
    import importlib.resources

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
