"""Robot models (PR2, Fetch), kinematics, the batched reachability engine and the simulated robot.

Public API: `load_robot(name)` -> `Robot` (`.arms` by name), `fk(arm, q)` -> poses, and
`reachable(arm, poses, seeds=None)` -> (ok, q). Poses are (N, 7) `x, y, z, qx, qy, qz, qw` of
the arm's end-effector frame in its base frame (`base_link`); q is (N, arm.dof).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import TYPE_CHECKING, Any

# The names are imported on first use (`__getattr__` below): `robots.descriptions` alone loads no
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


def __getattr__(name: str) -> Any:
    """Import a public name's submodule on first use (PEP 562): importing one submodule, such
    as `robots.descriptions` for the CLI's `--help`, does not import every other one."""
    if name in __all__:
        for module_name in _SUBMODULES:
            value = getattr(importlib.import_module(module_name), name, _MISSING)
            if value is not _MISSING:
                globals()[name] = value
                return value
    if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a submodule not yet imported
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


_MISSING = object()
