"""The batched reachability engine (closed-form search per arm) and the reference solver."""

from robots.reachability.adapter import EngineReachability
from robots.reachability.engine import (
    POSITION_TOLERANCE_M,
    ROTATION_TOLERANCE_RAD,
    SearchPlan,
    pose_errors,
    reachable,
    search_plan,
)

__all__ = [
    "POSITION_TOLERANCE_M",
    "ROTATION_TOLERANCE_RAD",
    "EngineReachability",
    "SearchPlan",
    "pose_errors",
    "reachable",
    "search_plan",
]
