"""The 2014 crowd-PbD study (mbforbes/pr2_pbd, branch `da`): decoders and the event import.

`bags` decodes the ROS 1 action bags; `files` parses the text files (scenarios, action logs,
confidences, success tests); `seed_landmarks` recovers the seeds' demonstration-time landmark
poses; `importer.build_import` turns the whole study into one batch of events (imported from its
module, so that decoding the bags does not load the event vocabulary). See docs/crowd2014.md.
"""

from pipelines.importers.crowd2014.bags import (
    ARMS,
    Arm,
    ArmArrays,
    BagAction,
    BagArmState,
    BagError,
    BagObject,
    BagStep,
    Gripper,
    RefFrame,
    StepType,
    read_action_bag,
    read_action_bags,
    stack_arm_states,
)
from pipelines.importers.crowd2014.files import (
    LOCAL_TIME_ZONE,
    SCORE_BLOCK_ORDER,
    ActionLogEntry,
    ExperimentState,
    ScenarioFile,
    ScoreName,
    StudyFileError,
    SuccessTestRow,
    WorkerConfidences,
    landmark_name,
    read_action_log,
    read_experiment_state,
    read_scenario,
    read_success_tests,
    read_user_confidences,
    to_utc,
)
from pipelines.importers.crowd2014.seed_landmarks import RecoveredLandmark, recover_landmarks

__all__ = [
    "ARMS",
    "LOCAL_TIME_ZONE",
    "SCORE_BLOCK_ORDER",
    "ActionLogEntry",
    "Arm",
    "ArmArrays",
    "BagAction",
    "BagArmState",
    "BagError",
    "BagObject",
    "BagStep",
    "ExperimentState",
    "Gripper",
    "RecoveredLandmark",
    "RefFrame",
    "ScenarioFile",
    "ScoreName",
    "StepType",
    "StudyFileError",
    "SuccessTestRow",
    "WorkerConfidences",
    "landmark_name",
    "read_action_bag",
    "read_action_bags",
    "read_action_log",
    "read_experiment_state",
    "read_scenario",
    "read_success_tests",
    "read_user_confidences",
    "recover_landmarks",
    "stack_arm_states",
    "to_utc",
]
