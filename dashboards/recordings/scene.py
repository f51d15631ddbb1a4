"""What one recording shows, as plain validated arrays: steps, landmarks, robot posture, edits.

These values are the recording builder's whole input. They are deliberately free of the domain
types (`pbd_model.action`, `robots`) so that the builder can be tested on hand-built scenes;
`dashboards.recordings.from_domain` fills them from demonstrations, scenarios and the
kinematics engine.

Frames and units: every pose is `x, y, z, qx, qy, qz, qw` (metres, unit quaternion, scalar last)
in the robot BASE frame (the frame the demonstration's absolute poses are expressed in), already
resolved in the recording's scenario. Joint angles are radians (continuous joints as angles,
not the (cos, sin) pairs Pinocchio stores).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError
from pbd_model.events.words import Arm
from pbd_model.geometry import as_pose_array

__all__ = [
    "ARMS",
    "OUTCOMES",
    "RECORDING_KINDS",
    "Arm",
    "EditTimeline",
    "LandmarkBoxes",
    "Outcome",
    "RecordingKind",
    "RecordingScene",
    "RobotPosture",
    "StepTable",
    "TableSurface",
]

ARMS: Final[tuple[Arm, ...]] = (Arm.RIGHT, Arm.LEFT)

RecordingKind = Literal["seed", "fix", "execution", "demonstration"]
Outcome = Literal["success", "failure", "unreachable"]  # an execution's judged result
OUTCOMES: Final[tuple[Outcome, ...]] = get_args(Outcome)
RECORDING_KINDS: Final[tuple[RecordingKind, ...]] = get_args(RecordingKind)

NO_LANDMARK: Final = -1  # landmark_index of an absolute (base-frame) step
TABLE_MARGIN_M: Final = 0.15  # [m] a default table extends this far beyond landmarks and steps
TABLE_THICKNESS_M: Final = 0.02  # [m]


def _frozen(a: NDArray) -> NDArray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _poses(values: ArrayLike, name: str, problems: list) -> NDArray[np.float64]:
    """Validated (N, 7) poses, or an empty array with the pose problems appended to `problems`."""
    try:
        return as_pose_array(values, where=name)
    except ValidationError as err:
        problems.extend(err.problems or [(name, "invalid", str(err))])
        return np.zeros((0, 7))


def _vector(values: ArrayLike, n: int, name: str, dtype: type, problems: list) -> NDArray:
    arr = np.asarray(values, dtype=dtype)
    if arr.shape != (n,):
        problems.append((name, f"shape {arr.shape}", f"expected shape ({n},)"))
        return np.zeros(n, dtype=dtype)
    return arr


@dataclass(frozen=True, slots=True)
class LandmarkBoxes:
    """The scenario's landmarks: names, bounding-box poses in the base frame, dimensions (l, w, h) [m].

    Attributes:
        names: one name per landmark (`thing0`, ...), unique.
        poses_base: (L, 7) pose of each box centre in the base frame.
        dims_m: (L, 3) full box sizes along the box's own x, y, z [m], all > 0.
    """

    names: tuple[str, ...]
    poses_base: NDArray[np.float64]
    dims_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        n = len(names)
        problems: list[tuple[str, object, str]] = []
        if len(set(names)) != n:
            problems.append(("names", names, "landmark names must be unique"))
        poses = _poses(self.poses_base, "poses_base", problems) if n else np.zeros((0, 7))
        if poses.shape[0] != n and not problems:
            problems.append(("poses_base", f"{poses.shape[0]} rows", f"expected {n} (one per name)"))
        dims = np.asarray(self.dims_m, dtype=np.float64).reshape(-1, 3) if n else np.zeros((0, 3))
        if dims.shape != (n, 3):
            problems.append(("dims_m", f"shape {dims.shape}", f"expected ({n}, 3)"))
        elif not (np.isfinite(dims).all() and (dims > 0).all()):
            problems.append(("dims_m", dims.tolist(), "every dimension must be finite and > 0 m"))
        if problems:
            raise ValidationError.from_problems("landmarks", problems)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "poses_base", _frozen(poses))
        object.__setattr__(self, "dims_m", _frozen(dims))

    @classmethod
    def empty(cls) -> LandmarkBoxes:
        return cls((), np.zeros((0, 7)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.names)


@dataclass(frozen=True, slots=True)
class StepTable:
    """The demonstration's steps, one row per step of either arm, each arm's steps in order.

    Attributes:
        arms: (N,) arm of each step (`right` / `left`).
        poses_base: (N, 7) end-effector pose of each step, resolved in the scenario, base frame.
        reachable: (N,) whether the step has an IK solution in the scenario.
        gripper_open: (N,) gripper state after the step (True = open).
        landmark_index: (N,) index into the scene's landmarks of the step's reference frame, or -1
            for an absolute (base-frame) step; a step relative to the preceding step (PbD+A)
            counts as absolute here because it draws no landmark line.
        labels: (N,) the label drawn beside each step; default the step's 1-based position in the
            demonstration (the GUI's index j, which the paper numbers from 1).
    """

    arms: tuple[Arm, ...]
    poses_base: NDArray[np.float64]
    reachable: NDArray[np.bool_]
    gripper_open: NDArray[np.bool_]
    landmark_index: NDArray[np.int64]
    labels: tuple[str, ...] = ()

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores read-only arrays)

        def __init__(
            self,
            arms: Sequence[Arm | str],
            poses_base: ArrayLike,
            reachable: ArrayLike,
            gripper_open: ArrayLike,
            landmark_index: ArrayLike,
            labels: Sequence[str] = (),
        ) -> None: ...

    def __post_init__(self) -> None:
        arms = tuple(self.arms)
        n = len(arms)
        problems: list[tuple[str, object, str]] = []
        for i, arm in enumerate(arms):
            if arm not in ARMS:
                problems.append((f"arms[{i}]", arm, f"expected one of {', '.join(ARMS)}"))
        n_before = len(problems)
        poses = _poses(self.poses_base, "poses_base", problems) if n else np.zeros((0, 7))
        if poses.shape[0] != n and len(problems) == n_before:
            problems.append(("poses_base", f"{poses.shape[0]} rows", f"expected {n} (one per arm entry)"))
        reach = _vector(self.reachable, n, "reachable", bool, problems)
        grip = _vector(self.gripper_open, n, "gripper_open", bool, problems)
        lm = _vector(self.landmark_index, n, "landmark_index", np.int64, problems)
        if (lm < NO_LANDMARK).any():
            problems.append(("landmark_index", lm.tolist(), "must be -1 (absolute) or a landmark index"))
        labels = tuple(str(s) for s in self.labels) if self.labels else tuple(str(j + 1) for j in range(n))
        if len(labels) != n:
            problems.append(("labels", len(labels), f"expected {n} labels"))
        if problems:
            raise ValidationError.from_problems("steps", problems)
        object.__setattr__(self, "arms", arms)
        object.__setattr__(self, "poses_base", _frozen(poses))
        object.__setattr__(self, "reachable", _frozen(reach))
        object.__setattr__(self, "gripper_open", _frozen(grip))
        object.__setattr__(self, "landmark_index", _frozen(lm))
        object.__setattr__(self, "labels", labels)

    def __len__(self) -> int:
        return len(self.arms)

    def arm_mask(self, arm: Arm | str) -> NDArray[np.bool_]:
        return np.array([a == arm for a in self.arms], dtype=bool)

    @property
    def ticks(self) -> NDArray[np.int64]:
        """(N,) each step's value on the `step` timeline: its 0-based position within its arm.

        Decision: both arms advance together, step k of the right arm and step k of the left arm
        at tick k, as the PR2 executed a recorded step (one action step holds both arms' targets in
        the 2014 study). A single-arm demonstration is simply its step order.
        """
        ticks = np.zeros(len(self.arms), dtype=np.int64)
        for arm in ARMS:
            mask = self.arm_mask(arm)
            ticks[mask] = np.arange(int(mask.sum()))
        return ticks

    @property
    def n_ticks(self) -> int:
        """Length of the `step` timeline: the most steps any arm has."""
        return int(self.ticks.max()) + 1 if len(self.arms) else 0


@dataclass(frozen=True, slots=True)
class RobotPosture:
    """The robot's joint angles at each step, from the kinematics engine.

    Attributes:
        urdf_path: the robot's URDF (meshes resolved through `package_root`).
        package_root: the folder that holds the URDF's `package://` packages (ROS_PACKAGE_PATH);
            see `dashboards.recordings.robot.ros_package_root`.
        joint_names: (J,) URDF joint names that move (arm joints, torso).
        positions: (T, J) joint values at each tick of the `step` timeline (`StepTable.ticks`)
            [rad, or m for prismatic joints]; what an arm does at an unreachable step is the
            caller's choice (the builder draws whatever it is given).
        gripper_joints: per arm, the URDF driver joint of its gripper (mimic joints follow).
        gripper_open_rad / gripper_closed_rad: driver joint value of an open / closed gripper.
        root_link: the URDF link that the base frame of the poses is (PR2: `base_link`).
    """

    urdf_path: str
    package_root: str
    joint_names: tuple[str, ...]
    positions: NDArray[np.float64]
    gripper_joints: tuple[tuple[Arm, str], ...] = ()
    gripper_open_rad: float = 0.5
    gripper_closed_rad: float = 0.0
    root_link: str = "base_link"

    def __post_init__(self) -> None:
        names = tuple(self.joint_names)
        q = np.asarray(self.positions, dtype=np.float64)
        problems: list[tuple[str, object, str]] = []
        if q.ndim != 2 or q.shape[1] != len(names):
            problems.append(
                ("positions", f"shape {q.shape}", f"expected (N, {len(names)}) one column per joint")
            )
        elif not np.isfinite(q).all():
            problems.append(("positions", "non-finite", "joint values must be finite"))
        if problems:
            raise ValidationError.from_problems("robot posture", problems)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "positions", _frozen(q))
        object.__setattr__(self, "gripper_joints", tuple(self.gripper_joints))


@dataclass(frozen=True, slots=True)
class EditTimeline:
    """A crowd worker's session (or an adaptation) replayed edit by edit.

    Row 0 is the demonstration as the task opened it; row e >= 1 is the state after edit e.

    Attributes:
        clock_s: (E+1,) the worker's clock at each row, seconds since the task opened
            (non-decreasing, row 0 is usually 0); logged as a duration timeline.
        poses_base: (E+1, N, 7) every step's pose after each edit, base frame.
        reachable: (E+1, N) reachability of every step after each edit.
        descriptions: (E+1,) what each edit did ("opened", "moved step 3", ...).
        landmark_index: (E+1, N) each step's landmark after each edit (-1 absolute), or None when
            no edit changes a frame (the scene's `StepTable.landmark_index` is used for all rows).
    """

    clock_s: NDArray[np.float64]
    poses_base: NDArray[np.float64]
    reachable: NDArray[np.bool_]
    descriptions: tuple[str, ...]
    landmark_index: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        clock = np.asarray(self.clock_s, dtype=np.float64).reshape(-1)
        e = clock.shape[0]
        problems: list[tuple[str, object, str]] = []
        if e == 0:
            problems.append(("clock_s", [], "needs at least the opening row"))
        if not np.isfinite(clock).all() or (np.diff(clock) < 0).any():
            problems.append(("clock_s", clock.tolist(), "must be finite and non-decreasing [s]"))
        poses = np.asarray(self.poses_base, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[0] != e or poses.shape[2] != 7:
            problems.append(("poses_base", f"shape {poses.shape}", f"expected ({e}, N, 7)"))
        reach = np.asarray(self.reachable, dtype=bool)
        if poses.ndim == 3 and reach.shape != poses.shape[:2]:
            problems.append(("reachable", f"shape {reach.shape}", f"expected {poses.shape[:2]}"))
        desc = tuple(str(d) for d in self.descriptions)
        if len(desc) != e:
            problems.append(("descriptions", len(desc), f"expected {e} (one per row)"))
        lm = None if self.landmark_index is None else np.asarray(self.landmark_index, dtype=np.int64)
        if lm is not None and poses.ndim == 3 and (lm.shape != poses.shape[:2] or (lm < NO_LANDMARK).any()):
            problems.append(
                ("landmark_index", f"shape {lm.shape}", f"expected {poses.shape[:2]} of ints >= -1")
            )
        if problems:
            raise ValidationError.from_problems("edit timeline", problems)
        if lm is not None:
            object.__setattr__(self, "landmark_index", _frozen(lm))
        flat = as_pose_array(poses.reshape(-1, 7), where="edit timeline poses_base")
        object.__setattr__(self, "clock_s", _frozen(clock))
        object.__setattr__(self, "poses_base", _frozen(flat.reshape(poses.shape)))
        object.__setattr__(self, "reachable", _frozen(reach))
        object.__setattr__(self, "descriptions", desc)

    def __len__(self) -> int:
        return int(self.clock_s.shape[0])


@dataclass(frozen=True, slots=True)
class TableSurface:
    """The table top as a thin box: centre pose in the base frame, size (l, w, thickness) [m]."""

    pose_base: NDArray[np.float64]
    size_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        pose = as_pose_array(self.pose_base, where="table.pose_base")[0]
        size = np.asarray(self.size_m, dtype=np.float64)
        if size.shape != (3,) or not (np.isfinite(size).all() and (size > 0).all()):
            raise ValidationError.from_problems(
                "table", [("size_m", size.tolist(), "expected 3 sizes > 0 m")]
            )
        object.__setattr__(self, "pose_base", _frozen(pose))
        object.__setattr__(self, "size_m", _frozen(size))

    @classmethod
    def under(cls, landmarks: LandmarkBoxes, steps: StepTable) -> TableSurface:
        """A table under the landmarks when the scene names none.

        Decision: the top is at the lowest landmark bottom (boxes rest on it; their vertical
        extent taken as half the height, i.e. boxes assumed upright); it spans the landmarks and
        the steps in x, y plus a margin. Without landmarks the top is 5 cm under the lowest step.
        """
        if len(landmarks):
            centres = landmarks.poses_base[:, :3]
            top = float(np.min(centres[:, 2] - landmarks.dims_m[:, 2] / 2.0))
            pts = np.vstack([centres[:, :2], steps.poses_base[:, :2]]) if len(steps) else centres[:, :2]
        elif len(steps):
            top = float(np.min(steps.poses_base[:, 2])) - 0.05
            pts = steps.poses_base[:, :2]
        else:
            return cls(np.array([0.8, 0.0, 0.7, 0, 0, 0, 1.0]), np.array([0.8, 1.2, TABLE_THICKNESS_M]))
        lo = pts.min(axis=0) - TABLE_MARGIN_M
        hi = pts.max(axis=0) + TABLE_MARGIN_M
        centre = np.array(
            [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, top - TABLE_THICKNESS_M / 2, 0, 0, 0, 1.0]
        )
        return cls(centre, np.array([hi[0] - lo[0], hi[1] - lo[1], TABLE_THICKNESS_M]))


@dataclass(frozen=True, slots=True)
class RecordingScene:
    """Everything one `.rrd` shows.

    Attributes:
        recording_id: the id the recording is looked up under (a demonstration or execution id;
            any one-line string: files are named by its url-quoted form).
        kind: seed demonstration, crowd fix, success-test execution or any other demonstration.
        title: one line shown on top of the step list.
        steps: the steps as executed (for a fix: as submitted).
        landmarks: the scenario's landmarks.
        simulated: True when the data was produced by the simulator (labelled wherever shown).
        robot: joint angles per step, or None to draw the steps without a robot model.
        edits: the edit timeline of a fix or adaptation, or None.
        table: the table surface; None places one under the landmarks (`TableSurface.under`).
        outcome: for an execution, success / failure / unreachable; None when not judged.
        notes: extra lines for the step list (worker, confidence, score, scenario id, ...).
    """

    recording_id: str
    kind: RecordingKind
    title: str
    steps: StepTable
    landmarks: LandmarkBoxes = field(default_factory=LandmarkBoxes.empty)
    simulated: bool = False
    robot: RobotPosture | None = None
    edits: EditTimeline | None = None
    table: TableSurface | None = None
    outcome: Outcome | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        problems: list[tuple[str, object, str]] = []
        if (
            not isinstance(self.recording_id, str)
            or not self.recording_id.strip()
            or "\n" in self.recording_id
        ):
            problems.append(("recording_id", self.recording_id, "must be a non-empty one-line string"))
        if self.kind not in RECORDING_KINDS:
            problems.append(("kind", self.kind, f"expected one of {', '.join(RECORDING_KINDS)}"))
        n = len(self.steps)
        lm = self.steps.landmark_index
        if n and lm.max(initial=-1) >= len(self.landmarks):
            problems.append(("steps.landmark_index", lm.tolist(), f"only {len(self.landmarks)} landmarks"))
        if self.robot is not None and self.robot.positions.shape[0] != self.steps.n_ticks:
            problems.append(
                (
                    "robot.positions",
                    self.robot.positions.shape[0],
                    f"expected {self.steps.n_ticks} rows (one per tick of the step timeline)",
                )
            )
        e_lm = None if self.edits is None else self.edits.landmark_index
        if e_lm is not None and e_lm.size and e_lm.max() >= len(self.landmarks):
            problems.append(
                ("edits.landmark_index", int(e_lm.max()), f"only {len(self.landmarks)} landmarks")
            )
        if self.edits is not None and self.edits.poses_base.shape[1] != n:
            problems.append(
                (
                    "edits.poses_base",
                    self.edits.poses_base.shape[1],
                    f"expected {n} steps per edit (edits keep the step count)",
                )
            )
        if self.outcome is not None and self.outcome not in OUTCOMES:
            problems.append(("outcome", self.outcome, f"expected one of {', '.join(OUTCOMES)} or None"))
        if problems:
            raise ValidationError.from_problems(f"recording {self.recording_id!r}", problems)
        object.__setattr__(self, "notes", tuple(self.notes))
