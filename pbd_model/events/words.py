"""The project's vocabulary, defined once: the closed sets of words of event payloads, the
envelope and the domain (each a StrEnum or a `Literal`), the pose columns and the quaternion
tolerance. Everything else imports them from here (`pbd_model.action`, `pbd_model.geometry`,
`pbd_model.scoring`, the importers, the tables and the renderers re-export or use these
objects, never copies).

An event field annotated with a StrEnum below holds one of its values as a plain string (the
events check it like a `Literal`); polars filters compare with the members (`Arm.RIGHT`), which
are strings.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Final, Literal

__all__ = [
    "POSE_COLUMNS",
    "QUATERNION_NORM_TOLERANCE",
    "STEP_FRAME_KINDS",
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


# Poses are these columns (metres; scalar-last unit quaternion) in every array, event and table.
POSE_COLUMNS: Final = ("x", "y", "z", "qx", "qy", "qz", "qw")
# [-] the one accepted | |q| - 1 | at every boundary (domain arrays, event payloads, the 2014
# files and bags, `pbd reach` input); the domain normalises what it accepts (the 2014 files
# carry ~1e-12, the bags ~7e-13, hand-typed four-decimal quaternions ~1e-4).
QUATERNION_NORM_TOLERANCE: Final = 1e-3


class Arm(StrEnum):
    """An arm of the robot (PR2 has both, Fetch only `RIGHT`: its single arm)."""

    RIGHT = "right"
    LEFT = "left"


class Gripper(StrEnum):
    """The binary gripper state saved with a step."""

    OPEN = "open"
    CLOSED = "closed"


class FrameKind(StrEnum):
    """What a step's pose is relative to.

    base: the robot base; landmark: a landmark of the demonstration (frame_landmark_id); step:
    another step of the same arm, by id (frame_step_id; PbD+A's relative poses); previous (events
    only): the step preceding it on the same arm when the event happens (the 2014 PR2 "previous
    target" frame), which the fold (`pbd_model.projection`) binds to that step's id, so a domain
    `FrameRef` holds one of `STEP_FRAME_KINDS` only.
    """

    BASE = "base"
    LANDMARK = "landmark"
    STEP = "step"
    PREVIOUS = "previous"


STEP_FRAME_KINDS: Final = (FrameKind.BASE, FrameKind.LANDMARK, FrameKind.STEP)


class Provider(StrEnum):
    """Who provided a demonstration: the local user (a seed), a crowd worker (a fix), or an
    adaptation (a PbD+A edit of a demonstration)."""

    LOCAL_USER = "local_user"
    CROWD_WORKER = "crowd_worker"
    ADAPTATION = "adaptation"


class Purpose(StrEnum):
    """What a sampled scenario is for: a crowd query, or a test of the demonstrations."""

    QUERY = "query"
    TEST = "test"


class ConfidenceScale(StrEnum):
    """How a worker's confidence was asked: percent 0..100 (the 2014 study), or ordinal (an
    integer rank >= 0 on the instrument's scale; fail / maybe / success, `scoring`)."""

    PERCENT = "percent"
    ORDINAL = "ordinal"


Outcome = Literal["success", "failure", "unreachable"]
ExecutionSource = Literal["physical", "simulated"]
RobotName = Literal["pr2", "fetch"]
# s_o: worker confidence, s_d: similarity to the seed, s_c: coverage (crowd-fixes paper eqs 1-3);
# manual: chosen by a person; seed: the seed demonstration itself.
ScoreName = Literal["s_o", "s_d", "s_c", "manual", "seed"]
SessionEndReason = Literal["completed", "abandoned", "timeout"]
