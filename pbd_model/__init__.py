"""The domain: poses, landmarks, actions, adaptation, scoring, active learning, events.

Pure Python + numpy/scipy: no file, network, Dagster or DuckDB. The names below are the public
surface; submodules (`pbd_model.geometry`, `pbd_model.action`, ...) hold the rest.
"""

from pbd_model.action import (
    ARM_ORDER,
    Action,
    Arm,
    Demonstration,
    EmptyDemonstration,
    FrameCycle,
    FrameKind,
    FrameRef,
    Gripper,
    Scenario,
    Step,
    UnknownFrameReference,
    auto_frame,
    record_step,
    resolve,
    resolve_poses,
    stack_scenarios,
)
from pbd_model.errors import PbdError, ValidationError
from pbd_model.geometry import FrameMismatch, Pose
from pbd_model.landmarks import (
    AUTO_RELATIVE_RADIUS_M,
    MATCH_THRESHOLD_L1_M,
    DimensionOrder,
    Landmark,
    LandmarkMatching,
    UnknownLandmark,
    UnmatchedLandmark,
    match_landmarks,
)

__all__ = [
    "ARM_ORDER",
    "AUTO_RELATIVE_RADIUS_M",
    "MATCH_THRESHOLD_L1_M",
    "Action",
    "Arm",
    "Demonstration",
    "DimensionOrder",
    "EmptyDemonstration",
    "FrameCycle",
    "FrameKind",
    "FrameMismatch",
    "FrameRef",
    "Gripper",
    "Landmark",
    "LandmarkMatching",
    "PbdError",
    "Pose",
    "Scenario",
    "Step",
    "UnknownFrameReference",
    "UnknownLandmark",
    "UnmatchedLandmark",
    "ValidationError",
    "auto_frame",
    "match_landmarks",
    "record_step",
    "resolve",
    "resolve_poses",
    "stack_scenarios",
]
