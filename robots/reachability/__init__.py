"""The batched reachability engine (closed-form search per arm), why poses are unreachable
(`reachable(..., reasons=True)`, `reasons.Reasons`), and the reference solver."""

from robots.reachability.engine import (
    POSITION_TOLERANCE_M,
    ROTATION_TOLERANCE_RAD,
    SearchPlan,
    pose_errors,
    reachable,
    search_plan,
)
from robots.reachability.reasons import REASON_KINDS, Reasons

__all__ = [
    "POSITION_TOLERANCE_M",
    "REASON_KINDS",
    "ROTATION_TOLERANCE_RAD",
    "Reasons",
    "SearchPlan",
    "pose_errors",
    "reachable",
    "search_plan",
]
