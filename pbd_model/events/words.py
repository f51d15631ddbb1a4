"""Closed sets of words used by event payloads and the envelope (each a `Literal` or StrEnum)."""

from __future__ import annotations

from enum import StrEnum
from typing import Literal

__all__ = [
    "ActorKind",
    "Arm",
    "ConfidenceScale",
    "ExecutionSource",
    "FrameKind",
    "Gripper",
    "Outcome",
    "Provider",
    "Purpose",
    "RobotName",
    "ScoreName",
    "SessionEndReason",
]


class ActorKind(StrEnum):
    """Who made an event happen (envelope column `actor_kind`)."""

    LOCAL_USER = "local_user"
    CROWD_WORKER = "crowd_worker"
    ROBOT = "robot"
    SYSTEM = "system"


Arm = Literal["left", "right"]
# base: the robot base; landmark: a landmark of the demonstration (frame_landmark_id);
# step: another step of the same arm, by id (frame_step_id; PbD+A's relative poses, the domain's
# FrameRef.step); previous: the step preceding it on the same arm when the event happens (the
# 2014 PR2 "previous target" frame), bound to that step's id by the projection.
FrameKind = Literal["base", "landmark", "step", "previous"]
Gripper = Literal["open", "closed"]
Provider = Literal["local_user", "crowd_worker", "adaptation"]
Purpose = Literal["query", "test"]
# percent: 0..100 (the 2014 study); ordinal: an integer rank >= 0 on the instrument's scale.
ConfidenceScale = Literal["percent", "ordinal"]
Outcome = Literal["success", "failure", "unreachable"]
ExecutionSource = Literal["physical", "simulated"]
RobotName = Literal["pr2", "fetch"]
# s_o: worker confidence, s_d: similarity to the seed, s_c: coverage (crowd-fixes paper eqs 1-3);
# manual: chosen by a person; seed: the seed demonstration itself.
ScoreName = Literal["s_o", "s_d", "s_c", "manual", "seed"]
SessionEndReason = Literal["completed", "abandoned", "timeout"]
