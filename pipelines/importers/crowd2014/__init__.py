"""The 2014 crowd-PbD study (mbforbes/pr2_pbd, branch `da`): decoders and the event import.

`bags` decodes the ROS 1 action bags; `files` parses the text files (scenarios, action logs,
confidences, success tests). See docs/crowd2014.md for how files map to events.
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

__all__ = [
    "ARMS",
    "Arm",
    "ArmArrays",
    "BagAction",
    "BagArmState",
    "BagError",
    "BagObject",
    "BagStep",
    "Gripper",
    "RefFrame",
    "StepType",
    "read_action_bag",
    "read_action_bags",
    "stack_arm_states",
]
