"""The domain: poses, landmarks, actions, adaptation, scoring, active learning, events.

Pure Python + numpy/scipy: no file, network, Dagster or DuckDB. The names below are the public
surface of the domain; the submodules (`pbd_model.geometry` for the batch pose operations,
`pbd_model.events` for the event vocabulary, ...) hold the rest.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pbd_model.lazy import lazy_exports

# The names are imported on first use (`lazy_exports` below), so importing a submodule stays cheap.
if TYPE_CHECKING:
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
    from pbd_model.active import (
        DiscardReason,
        ReachabilityOracle,
        SamplerSettings,
        classify_scenarios,
        coverage,
        difficulty,
        next_query,
        sample_query_candidates,
        select_balanced,
    )
    from pbd_model.adaptation import (
        ChangeFrame,
        Delete,
        Duplicate,
        Edit,
        EditKind,
        Group,
        InvalidEdit,
        MoveGroup,
        Reorder,
        SetPose,
        apply_edits,
        count_gestures,
        edit_from_record,
        fresh_step_ids,
    )
    from pbd_model.errors import PbdError, ValidationError
    from pbd_model.geometry import POSE_COLUMNS, FrameMismatch, Pose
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
    from pbd_model.scoring import (
        ConfidenceScale,
        OrdinalConfidence,
        demonstration_s_c,
        demonstration_s_d,
        s_c,
        s_d,
        s_o,
        seed_distance,
        select_best,
        select_top_k,
    )

_SUBMODULES = (
    "pbd_model.action",
    "pbd_model.active",
    "pbd_model.adaptation",
    "pbd_model.errors",
    "pbd_model.geometry",
    "pbd_model.landmarks",
    "pbd_model.scoring",
)

__all__ = [
    "ARM_ORDER",
    "AUTO_RELATIVE_RADIUS_M",
    "MATCH_THRESHOLD_L1_M",
    "POSE_COLUMNS",
    "Action",
    "Arm",
    "ChangeFrame",
    "ConfidenceScale",
    "Delete",
    "Demonstration",
    "DimensionOrder",
    "DiscardReason",
    "Duplicate",
    "Edit",
    "EditKind",
    "EmptyDemonstration",
    "FrameCycle",
    "FrameKind",
    "FrameMismatch",
    "FrameRef",
    "Gripper",
    "Group",
    "InvalidEdit",
    "Landmark",
    "LandmarkMatching",
    "MoveGroup",
    "OrdinalConfidence",
    "PbdError",
    "Pose",
    "ReachabilityOracle",
    "Reorder",
    "SamplerSettings",
    "Scenario",
    "SetPose",
    "Step",
    "UnknownFrameReference",
    "UnknownLandmark",
    "UnmatchedLandmark",
    "ValidationError",
    "apply_edits",
    "auto_frame",
    "classify_scenarios",
    "count_gestures",
    "coverage",
    "demonstration_s_c",
    "demonstration_s_d",
    "difficulty",
    "edit_from_record",
    "fresh_step_ids",
    "match_landmarks",
    "next_query",
    "record_step",
    "resolve",
    "resolve_poses",
    "s_c",
    "s_d",
    "s_o",
    "sample_query_candidates",
    "seed_distance",
    "select_balanced",
    "select_best",
    "select_top_k",
    "stack_scenarios",
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), __all__, _SUBMODULES)
