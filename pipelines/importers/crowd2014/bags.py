"""Decode the 2014 study's ROS 1 action bags into plain frozen records, without ROS.

Every `.bag` of the study holds one message on topic `sequence` of type
`pr2_pbd_interaction/ActionStepSequence`. The message definitions are embedded in the bag's
connection record; they are registered into an empty `rosbags` typestore (one per distinct
definition, cached), so nothing depends on a ROS install or on a built-in type store.

What one message holds (printed from the embedded definition, May 2014 version of pr2_pbd):
`ActionStep[] seq`, each step with `type` (0 ARM_TARGET, 1 ARM_TRAJECTORY), an `ArmTarget`
(`rArm`, `lArm`: `ArmState`, and a velocity per arm), an `ArmTrajectory` (empty in every bag of
the study), `preCond` / `postCond` (gripper positions, all 0 in the study) and a `GripperAction`
(`rGripper`, `lGripper`). An `ArmState` is `refFrame` (0 ROBOT_BASE, 1 ROBOT_OTHER_ARM,
2 PREVIOUS_TARGET, 3 OBJECT), `ee_pose` (geometry_msgs/Pose), `joint_pose` (float64[], the 7 arm
joint angles recorded when the step was saved) and `refFrameObject` (`type`, `name`, `pose`,
`dimensions`).

Decisions (the issue left them open):
- Frames: `ee_pose` is the pose of the end effector (`r_wrist_roll_link` / `l_wrist_roll_link`
  in pr2_pbd's `Arm.py`) in the robot base frame (`base_link`) when `ref_frame` is ROBOT_BASE,
  and in the referenced object's frame when it is OBJECT. The object's `pose` is its bounding
  box pose in the base frame. All positions in metres, quaternions `qx, qy, qz, qw`.
- Accepted frames are 0, 2 and 3 (the issue's list). ROBOT_OTHER_ARM (1) never occurs in the
  study and is rejected like any unknown value, naming file, step, arm and value.
- Only ARM_TARGET steps occur in the study; an ARM_TRAJECTORY step is rejected (its trajectory
  would need a representation the project does not have).
- Gripper: `GripperAction` 0 = open, 1 = closed (pr2_pbd's `GripperState.msg`: OPEN = 0,
  CLOSED = 1; consistent with the seeds: open on approach, closed from the grasp, open again on
  release). Any other value is an error.
- `joint_pose` is kept exactly as recorded: the forearm and wrist roll joints are continuous and
  carry many turns (wrist roll down to -18.9 rad, forearm roll up to 196.8 rad); FK is
  2*pi-periodic in them, so no wrapping is applied here.
- The empty `refFrameObject` of a non-object step (name '', zero quaternion) becomes `None`.
  An OBJECT step must name its object with a unit quaternion and positive dimensions.
- Quaternions must have norm 1 +/- `QUATERNION_NORM_TOLERANCE` (1e-3, the project's one tolerance;
  the study's bags are within 7e-13); these records keep them as recorded (the events
  built from them are stored normalised).
- Content checks (`check_seed_fk`, `check_fix_against_seed`, run by the importer): a changed
  byte can still decode, so a seed's base-frame steps must match the FK of their joint angles
  and a fix's joint angles must be the seed's. A changed pose of a fix cannot be told from a
  worker's move: the dataset's checksums (`checksums.py`) report those.
- `BagAction.landmarks` lists each referenced object once, sorted by name (`thing0`, `thing1`,
  ...: the order of the scenario files' lines), with the pose of its first reference. Every arm
  state keeps its own copy: in one bag outside the N = 31 study (experiment1/Action21.bag) the
  stored pose of `thing0` differs between steps.
- `saved_at_ns` is the bag's message time stamp (nanoseconds since the Unix epoch, UTC): when
  the action was saved.
- Any unreadable, truncated or corrupt file raises `BagError` naming the file (whatever the
  decoder raised: each decoding error of one file is that file's error); content problems
  list every problem of the file at once, each naming the step (0-based, as in the bag) and arm.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pbd_model.errors import ValidationError
from pbd_model.events.words import QUATERNION_NORM_TOLERANCE, Arm

__all__ = [
    "ACTION_MSGTYPE",
    "ACTION_TOPIC",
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
    "check_fix_against_seed",
    "check_seed_fk",
    "read_action_bag",
    "read_action_bags",
    "stack_arm_states",
]

ACTION_TOPIC: Final = "sequence"
ACTION_MSGTYPE: Final = "pr2_pbd_interaction/msg/ActionStepSequence"
# content checks (issue 12: a few changed bytes can still decode): measured on the study, the
# base-frame seed steps' FK(joint_pose) is within 0.07 mm / 3e-4 rad of `ee_pose` except two
# steps of seed 1's right arm (27.7 mm, 0.115 rad): the tolerance sits above those
SEED_FK_TOLERANCE_M: Final = 0.05  # [m]
SEED_FK_TOLERANCE_RAD: Final = 0.2  # [rad]

ARMS: Final[tuple[Arm, Arm]] = (Arm.RIGHT, Arm.LEFT)

FloatArray = NDArray[np.float64]


class RefFrame(IntEnum):
    """`ArmState.refFrame`: what the step's `ee_pose` is expressed in (the message's constants)."""

    ROBOT_BASE = 0
    ROBOT_OTHER_ARM = 1
    PREVIOUS_TARGET = 2
    OBJECT = 3


SUPPORTED_REF_FRAMES: Final = (RefFrame.ROBOT_BASE, RefFrame.PREVIOUS_TARGET, RefFrame.OBJECT)


class StepType(IntEnum):
    """`ActionStep.type`."""

    ARM_TARGET = 0
    ARM_TRAJECTORY = 1


class Gripper(IntEnum):
    """`GripperAction.rGripper` / `lGripper`: the gripper state the step commands."""

    OPEN = 0
    CLOSED = 1


class BagError(ValidationError):
    """A bag that cannot be read or whose content breaks the rules above; names the file."""

    def __init__(
        self,
        path: Path,
        message: str,
        problems: list[tuple[str, object, str]] | None = None,
    ):
        super().__init__(f"{path}: {message}", problems)
        self.path = path


def _frozen(values: Any, shape: tuple[int, ...]) -> FloatArray:
    array = np.array(values, dtype=np.float64, copy=True)
    if array.shape != shape:
        raise ValidationError(f"expected shape {shape}, got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class BagObject:
    """A landmark as the bag stores it (`refFrameObject`).

    Attributes:
        name: landmark name (`thing0`, `thing1`, ...).
        object_type: `Object.type` (1 TABLE_TOP, 2 SURFACE; 1 for every object of the study).
        pose: (7,) bounding-box pose in the robot base frame, `x, y, z` [m], `qx, qy, qz, qw`.
            In the seeds this is not always the demonstration-time pose (docs/crowd2014.md).
        dims: (3,) bounding-box dimensions `dx, dy, dz` [m].
    """

    name: str
    object_type: int
    pose: FloatArray
    dims: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", _frozen(self.pose, (7,)))
        object.__setattr__(self, "dims", _frozen(self.dims, (3,)))


@dataclass(frozen=True, slots=True)
class BagArmState:
    """One arm's saved state in one step.

    Attributes:
        ref_frame: what `ee_pose` is relative to.
        ee_pose: (7,) end-effector pose in `ref_frame` (base frame or the object's frame), `x, y, z`
            [m], `qx, qy, qz, qw`.
        joint_pose: (7,) recorded joint angles [rad], pr2_pbd's order: shoulder pan, shoulder lift,
            upper arm roll, elbow flex, forearm roll, wrist flex, wrist roll (unwrapped).
        ref_object: the referenced landmark when `ref_frame` is OBJECT, else None.
        gripper: the gripper state the step commands for this arm.
        velocity: `ArmTarget.rArmVelocity` / `lArmVelocity` (0.2 in every step of the study).
    """

    ref_frame: RefFrame
    ee_pose: FloatArray
    joint_pose: FloatArray
    ref_object: BagObject | None
    gripper: Gripper
    velocity: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "ee_pose", _frozen(self.ee_pose, (7,)))
        object.__setattr__(self, "joint_pose", _frozen(self.joint_pose, (7,)))


@dataclass(frozen=True, slots=True)
class BagStep:
    """One step of an action: both arms' states.

    Attributes:
        index: 0-based position in the bag's `seq`.
        step_type: always ARM_TARGET in the study (trajectories are rejected).
        right, left: the arms' states.
        pre_gripper_positions, post_gripper_positions: `preCond` / `postCond` as (right, left)
            gripper positions [m] (0 in every step of the study).
    """

    index: int
    step_type: StepType
    right: BagArmState
    left: BagArmState
    pre_gripper_positions: tuple[float, float]
    post_gripper_positions: tuple[float, float]

    def arm(self, arm: Arm) -> BagArmState:
        """The state of `arm` ("right" or "left")."""
        if arm == "right":
            return self.right
        if arm == "left":
            return self.left
        raise ValidationError(f"arm {arm!r}: expected one of {ARMS}")


@dataclass(frozen=True, slots=True)
class ArmArrays:
    """One arm's steps as arrays (row i is step i), for batch work such as FK calibration.

    Attributes:
        ref_frames: (N,) int8 `RefFrame` values.
        ee_poses: (N, 7) `ee_pose` in each row's frame.
        joint_poses: (N, 7) recorded joint angles [rad].
        grippers: (N,) int8 `Gripper` values.
        landmark_names: (N,) the referenced object's name, '' where `ref_frame` is not OBJECT.
    """

    ref_frames: NDArray[np.int8]
    ee_poses: FloatArray
    joint_poses: FloatArray
    grippers: NDArray[np.int8]
    landmark_names: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class BagAction:
    """A decoded action bag.

    Attributes:
        path: the file it was read from.
        saved_at_ns: the message's bag time stamp [ns since the Unix epoch, UTC].
        steps: the steps in order.
    """

    path: Path
    saved_at_ns: int
    steps: tuple[BagStep, ...]

    @property
    def landmarks(self) -> tuple[BagObject, ...]:
        """Every referenced object once, sorted by name, as stored at its first reference."""
        first: dict[str, BagObject] = {}
        for step in self.steps:
            for arm in ARMS:
                obj = step.arm(arm).ref_object
                if obj is not None and obj.name not in first:
                    first[obj.name] = obj
        return tuple(first[name] for name in sorted(first, key=_natural_key))

    def arm_arrays(self, arm: Arm) -> ArmArrays:
        """`arm`'s steps stacked into arrays (see `ArmArrays`)."""
        states = [step.arm(arm) for step in self.steps]
        return ArmArrays(
            ref_frames=np.array([s.ref_frame for s in states], dtype=np.int8),
            ee_poses=np.array([s.ee_pose for s in states], dtype=np.float64).reshape(-1, 7),
            joint_poses=np.array([s.joint_pose for s in states], dtype=np.float64).reshape(-1, 7),
            grippers=np.array([s.gripper for s in states], dtype=np.int8),
            landmark_names=tuple(s.ref_object.name if s.ref_object else "" for s in states),
        )


def _natural_key(name: str) -> tuple[str, int]:
    stem = name.rstrip("0123456789")
    digits = name[len(stem) :]
    return (stem, int(digits) if digits else -1)


def _typestore(msgtype: str, msgdef: str) -> Any:
    """An empty typestore with the bag's embedded definition registered (cached per definition).

    The study's bags embed seven texts of one definition that differ only in how many blank
    lines end them (blank lines mean nothing in a ROS message definition: each text parses to
    the same types), so the cache keys on the text without its trailing whitespace: one store
    (one parse, one set of generated decoders, ~0.17 s CPU) instead of seven per process."""
    return _typestore_of(msgtype, msgdef.rstrip())


@functools.lru_cache(maxsize=16)
def _typestore_of(msgtype: str, msgdef: str) -> Any:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store


def _pose(msg: Any) -> list[float]:
    p, q = msg.position, msg.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def _check_pose(where: str, field: str, pose: FloatArray, problems: list) -> None:
    if not np.isfinite(pose).all():
        problems.append((f"{where} {field}", pose.tolist(), "expected finite numbers"))
        return
    norm = float(np.linalg.norm(pose[3:]))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        problems.append(
            (f"{where} {field} quaternion", pose[3:].tolist(),
             f"norm {norm:.6g}, expected 1 +/- {QUATERNION_NORM_TOLERANCE:g}")
        )


def _arm_state(msg: Any, gripper_value: int, velocity: float, where: str,
               problems: list) -> BagArmState | None:
    n_before = len(problems)
    frame_value = int(msg.refFrame)
    if frame_value not in SUPPORTED_REF_FRAMES:
        allowed = ", ".join(f"{f.value} ({f.name})" for f in SUPPORTED_REF_FRAMES)
        problems.append((f"{where} refFrame", frame_value, f"expected one of {allowed}"))
    if gripper_value not in (Gripper.OPEN, Gripper.CLOSED):
        problems.append((f"{where} gripperAction", gripper_value, "expected 0 (open) or 1 (closed)"))
    ee_pose = np.array(_pose(msg.ee_pose), dtype=np.float64)
    _check_pose(where, "ee_pose", ee_pose, problems)
    joints = np.asarray(msg.joint_pose, dtype=np.float64)
    if joints.shape != (7,):
        problems.append((f"{where} joint_pose", joints.tolist(), "expected 7 joint angles"))
    elif not np.isfinite(joints).all():
        problems.append((f"{where} joint_pose", joints.tolist(), "expected finite numbers"))
    ref_object = None
    if frame_value == RefFrame.OBJECT:
        obj = msg.refFrameObject
        pose = np.array(_pose(obj.pose), dtype=np.float64)
        dims = np.array([obj.dimensions.x, obj.dimensions.y, obj.dimensions.z], dtype=np.float64)
        if not obj.name:
            problems.append((f"{where} refFrameObject.name", obj.name, "expected a landmark name"))
        _check_pose(where, "refFrameObject.pose", pose, problems)
        if not (np.isfinite(dims).all() and (dims > 0).all()):
            problems.append((f"{where} refFrameObject.dimensions", dims.tolist(),
                             "expected positive finite metres"))
        if len(problems) == n_before:
            ref_object = BagObject(name=str(obj.name), object_type=int(obj.type), pose=pose,
                                   dims=dims)
    if len(problems) > n_before:
        return None
    return BagArmState(
        ref_frame=RefFrame(frame_value),
        ee_pose=ee_pose,
        joint_pose=joints,
        ref_object=ref_object,
        gripper=Gripper(gripper_value),
        velocity=float(velocity),
    )


def _steps(message: Any, problems: list) -> tuple[BagStep, ...]:
    steps = []
    for index, step in enumerate(message.seq):
        where = f"step {index}"
        if int(step.type) != StepType.ARM_TARGET:
            problems.append((f"{where} type", int(step.type),
                             "expected 0 (ARM_TARGET); trajectory steps are not supported"))
            continue
        target, grippers = step.armTarget, step.gripperAction
        right = _arm_state(target.rArm, int(grippers.rGripper), target.rArmVelocity,
                           f"{where} right arm", problems)
        left = _arm_state(target.lArm, int(grippers.lGripper), target.lArmVelocity,
                          f"{where} left arm", problems)
        if right is None or left is None:
            continue
        steps.append(BagStep(
            index=index,
            step_type=StepType.ARM_TARGET,
            right=right,
            left=left,
            pre_gripper_positions=(float(step.preCond.rGripperPosition),
                                   float(step.preCond.lGripperPosition)),
            post_gripper_positions=(float(step.postCond.rGripperPosition),
                                    float(step.postCond.lGripperPosition)),
        ))
    return tuple(steps)


def read_action_bag(path: str | Path) -> BagAction:
    """Decode one action bag.

    Args:
        path: a `.bag` file holding one `ActionStepSequence` message on topic `sequence`.

    Returns:
        The decoded action (see `BagAction`).

    Raises:
        BagError: the file is missing, unreadable, truncated or corrupt, holds no or several
            action messages, or a step breaks a rule (every problem listed, each naming the step,
            the arm, the field and the value).
    """
    path = Path(path)
    if not path.is_file():
        raise BagError(path, "bag file not found" if not path.exists() else "not a file")
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections
                           if c.topic == ACTION_TOPIC and c.msgtype == ACTION_MSGTYPE]
            if not connections:
                found = sorted({(c.topic, c.msgtype) for c in reader.connections})
                raise BagError(path, f"no topic {ACTION_TOPIC!r} of type {ACTION_MSGTYPE}; "
                                     f"found {found}")
            messages = []
            for connection, timestamp, raw in reader.messages(connections=connections):
                store = _typestore(connection.msgtype, connection.msgdef.data)
                messages.append((timestamp, store.deserialize_ros1(raw, connection.msgtype)))
    except BagError:
        raise
    except Exception as err:
        # Decoding is rosbags' black box: a corrupt file can fail it in any way (ReaderError,
        # SerdeError, AssertionError, KeyError for a mangled type name, struct.error,
        # UnicodeDecodeError, MemoryError for a huge length ...). Each is this file's error.
        raise BagError(path, f"unreadable, truncated or corrupt bag "
                             f"({type(err).__name__}: {_clip(str(err))})") from err
    if len(messages) != 1:
        raise BagError(path, f"expected 1 message on topic {ACTION_TOPIC!r}, "
                             f"found {len(messages)}")
    timestamp, message = messages[0]
    problems: list[tuple[str, object, str]] = []
    try:
        steps = _steps(message, problems)
    except Exception as err:
        raise BagError(path, f"corrupt action message ({type(err).__name__}: "
                             f"{_clip(str(err))})") from err
    if problems:
        raise BagError(path, "; ".join(f"{field}={value!r}: {rule}"
                                       for field, value, rule in problems), problems)
    if not steps:
        raise BagError(path, "the action has no steps")
    return BagAction(path=path, saved_at_ns=int(timestamp), steps=steps)


def check_seed_fk(action: BagAction, fk: Any) -> list[tuple[str, object, str]]:
    """Base-frame steps whose recorded joint angles do not give their recorded pose.

    Args:
        fk: (arm, (N, 7) joint angles [rad]) -> (N, 7) poses in the base frame.

    Returns:
        One problem per step and arm off by more than `SEED_FK_TOLERANCE_M` / `_RAD`.
    """
    problems = []
    for arm in ARMS:
        arrays = action.arm_arrays(arm)
        rows = np.flatnonzero(arrays.ref_frames == RefFrame.ROBOT_BASE)
        if not rows.size:
            continue
        got = np.asarray(fk(arm, arrays.joint_poses[rows]))
        want = arrays.ee_poses[rows]
        dist = np.linalg.norm(got[:, :3] - want[:, :3], axis=1)
        dot = np.clip(np.abs(np.sum(got[:, 3:] * want[:, 3:], axis=1)), 0.0, 1.0)
        angle = 2.0 * np.arccos(dot)
        for r, d, a in zip(rows, dist, angle, strict=True):
            if not (d <= SEED_FK_TOLERANCE_M and a <= SEED_FK_TOLERANCE_RAD):
                problems.append((f"step {action.steps[r].index} {arm} arm ee_pose",
                                 want[np.flatnonzero(rows == r)[0]].round(6).tolist(),
                                 f"{d * 1000:.1f} mm / {a:.3f} rad from the FK of its recorded "
                                 f"joint_pose (tolerance {SEED_FK_TOLERANCE_M * 1000:g} mm / "
                                 f"{SEED_FK_TOLERANCE_RAD:g} rad): the file was changed"))
    return problems


def check_fix_against_seed(fix: BagAction, seed: BagAction) -> list[tuple[str, object, str]]:
    """Fix steps whose recorded joint angles are not the seed's.

    The 2014 GUI moved the markers, never the joint angles: in every fix of the N = 31 study
    each step's `joint_pose` equals the seed step's, bit for bit. A different one means the file
    was changed (a pose moved by a worker is indistinguishable from a changed pose; the
    dataset's checksums catch those).
    """
    problems = []
    for step, seed_step in zip(fix.steps, seed.steps, strict=False):
        for arm in ARMS:
            got, want = step.arm(arm).joint_pose, seed_step.arm(arm).joint_pose
            if not np.array_equal(got, want):
                problems.append((f"step {step.index} {arm} arm joint_pose", got.tolist(),
                                 "differs from the seed's recorded joint angles (the 2014 GUI "
                                 "never changed them): the file was changed"))
    return problems


def _clip(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


def read_action_bags(paths: Iterable[str | Path]) -> tuple[BagAction, ...]:
    """Decode several bags in order (raises the first file's `BagError`)."""
    return tuple(read_action_bag(p) for p in paths)


def stack_arm_states(
    actions: Sequence[BagAction], arm: Arm, ref_frame: RefFrame | None = None
) -> ArmArrays:
    """Every step of `arm` over `actions`, stacked, optionally only those in `ref_frame`.

    With `ref_frame=RefFrame.ROBOT_BASE` this is the data the PR2 end-effector calibration
    fits: FK(`joint_poses`) should equal `ee_poses` (both in the base frame).
    """
    parts = [a.arm_arrays(arm) for a in actions]
    if not parts:
        empty = np.zeros((0, 7))
        return ArmArrays(np.zeros(0, np.int8), empty, empty.copy(), np.zeros(0, np.int8), ())
    frames = np.concatenate([p.ref_frames for p in parts])
    keep = np.ones(frames.shape, bool) if ref_frame is None else frames == int(ref_frame)
    names = tuple(n for p in parts for n in p.landmark_names)
    return ArmArrays(
        ref_frames=frames[keep],
        ee_poses=np.concatenate([p.ee_poses for p in parts])[keep],
        joint_poses=np.concatenate([p.joint_poses for p in parts])[keep],
        grippers=np.concatenate([p.grippers for p in parts])[keep],
        landmark_names=tuple(n for n, k in zip(names, keep, strict=True) if k),
    )
