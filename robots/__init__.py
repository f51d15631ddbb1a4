"""Robot models (PR2, Fetch), kinematics, the batched reachability engine and the simulated robot.

Public API: `load_robot(name)` -> `Robot` (`.arms` by name), `fk(arm, q)` -> poses, and
`reachable(arm, poses, seeds=None)` -> (ok, q). Poses are (N, 7) `x, y, z, qx, qy, qz, qw` of
the arm's end-effector frame in its base frame (`base_link`); q is (N, arm.dof).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pbd_model.lazy import lazy_exports

# The names are imported on first use (`lazy_exports` below): `robots.descriptions` alone loads no
# kinematics (Pinocchio).
if TYPE_CHECKING:
    from robots.calibration import PR2_TORSO_LIFT_M
    from robots.descriptions import ARM_SIDES, ROBOT_NAMES, ArmSide, RobotName, UnknownRobot
    from robots.kinematics import ArmChain, Robot, fk, load_robot
    from robots.reachability import reachable

_SUBMODULES = (
    "robots.calibration",
    "robots.descriptions",
    "robots.kinematics",
    "robots.reachability",
)

__all__ = [
    "ARM_SIDES",
    "PR2_TORSO_LIFT_M",
    "ROBOT_NAMES",
    "ArmChain",
    "ArmSide",
    "Robot",
    "RobotName",
    "UnknownRobot",
    "fk",
    "load_robot",
    "reachable",
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), __all__, _SUBMODULES)
