"""Recording scenes from the domain: a `Demonstration` resolved in a `Scenario`, its reachability
and joint solutions from the kinematics engine, and (for a fix) its states edit by edit.

Reachability is batched: `ReachabilityJob` collects every (demonstration state, scenario) of many
recordings, `solve` calls the engine once per arm on all of their poses, and `scene` then cuts
the answer back per recording. Decisions:
- On the `step` timeline both arms advance together: tick k shows step k of each arm
  (`StepTable.ticks`), as the PR2 executed one recorded action step holding both arms' targets.
- The arm of an unreachable step holds the configuration of its last reachable step (before the
  first one: its first reachable step's; an arm with none at all rests at the middle of its
  limits); an arm past its last step holds it.
- Landmarks drawn are the demonstration's landmarks, at the scenario's pose when the scenario
  places them (else where they were recorded), with the recorded dimensions; a scenario landmark
  the demonstration does not know is drawn too, with the dimensions the caller passes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dashboards.recordings.robot import ros_package_root
from dashboards.recordings.scene import (
    EditTimeline,
    LandmarkBoxes,
    RecordingKind,
    RecordingScene,
    RobotPosture,
    StepTable,
)
from pbd_model.action import ARM_ORDER, Arm, Demonstration, FrameKind, Gripper, Scenario, resolve
from pbd_model.errors import ValidationError
from pbd_model.events.words import Outcome
from pbd_model.protocols import Reachability

if TYPE_CHECKING:
    from robots.kinematics import Robot

__all__ = ["EditSegment", "ReachabilityJob", "RobotModel", "landmark_boxes", "step_table"]

# (arm name, (N, 7) base-frame poses) -> (ok (N,), q (N, dof) with NaN rows where not ok)


@dataclass(frozen=True, slots=True)
class RobotModel:
    """What the recordings need of a robot: its URDF, arm joints, limits, torso and grippers.

    Build one with `RobotModel.from_robot(robots.kinematics.load_robot("pr2"))`.
    """

    name: str
    urdf_path: str
    arm_joints: Mapping[str, tuple[str, ...]]
    arm_rest: Mapping[str, NDArray[np.float64]]
    fixed_joints: Mapping[str, float]
    gripper_joints: tuple[tuple[Arm, str], ...]
    root_link: str = "base_link"

    @classmethod
    def from_robot(cls, robot: Robot) -> RobotModel:
        """From a `robots.kinematics.Robot` (its name, urdf, torso and arms)."""
        arms = robot.arms
        arm_joints = {name: tuple(arm.joint_names) for name, arm in arms.items()}
        rest = {
            name: np.where(np.asarray(arm.continuous), 0.0, (arm.lower + arm.upper) / 2.0)
            for name, arm in arms.items()
        }
        fixed: dict[str, float] = {}
        torso = robot.torso
        if torso is not None:
            fixed["torso_lift_joint"] = float(torso)
        grippers: list[tuple[Arm, str]] = []
        text = Path(robot.urdf).read_text(encoding="utf-8")
        for side, prefix in ((Arm.RIGHT, "r"), (Arm.LEFT, "l")):
            if side in arms and f'name="{prefix}_gripper_l_finger_joint"' in text:
                grippers.append((side, f"{prefix}_gripper_l_finger_joint"))
        base = next(iter(arms.values())).base_frame if arms else "base_link"
        return cls(robot.name, robot.urdf, arm_joints, rest, fixed, tuple(grippers), base)

    def posture(self, steps: StepTable, ok: NDArray[np.bool_], q: NDArray[np.float64]) -> RobotPosture:
        """Joint values at each tick of the `step` timeline (see the module's hold rules).

        Args:
            steps: the steps (arms and ticks).
            ok: (N,) reachable per step.
            q: (N, dof) joint solution per step (rows of unreachable steps ignored).
        """
        n = steps.n_ticks
        ticks = np.arange(n)
        names: list[str] = []
        columns: list[NDArray[np.float64]] = []
        for arm, joints in self.arm_joints.items():
            dof = len(joints)
            mask = steps.arm_mask(arm)
            arm_ok, arm_q = ok[mask], q[mask][:, :dof]
            if not arm_ok.any():
                values = np.broadcast_to(self.arm_rest[arm], (n, dof))
            else:
                k = np.minimum(ticks, arm_ok.size - 1)  # after its last step an arm holds it
                idx = np.where(arm_ok, np.arange(arm_ok.size), -1)
                last = np.maximum.accumulate(idx)  # last reachable step <= k
                src = np.where(last >= 0, last, int(np.argmax(arm_ok)))[k]
                values = arm_q[src]
            names.extend(joints)
            columns.append(np.asarray(values, dtype=np.float64))
        for joint, value in self.fixed_joints.items():
            names.append(joint)
            columns.append(np.full((n, 1), value))
        positions = np.concatenate(columns, axis=1) if columns else np.zeros((n, 0))
        return RobotPosture(
            urdf_path=self.urdf_path,
            package_root=str(ros_package_root(self.urdf_path)),
            joint_names=tuple(names),
            positions=positions,
            gripper_joints=self.gripper_joints,
            root_link=self.root_link,
        )


def landmark_boxes(
    demo: Demonstration, scenario: Scenario, extra_dims: Mapping[str, NDArray] | None = None
) -> LandmarkBoxes:
    """The landmarks to draw (see the module's decision), in a stable order: the demonstration's
    landmarks first, then scenario-only ones sorted by id."""
    placed = scenario.pose_arrays()
    extra_dims = dict(extra_dims or {})
    names: list[str] = []
    poses: list[NDArray] = []
    dims: list[NDArray] = []
    for lm in demo.landmarks:
        names.append(lm.id)
        poses.append(placed.get(lm.id, lm.pose.as_array()))
        d = np.asarray(extra_dims.get(lm.id, lm.dims), dtype=np.float64)
        dims.append(np.where(d > 0, d, 0.01))  # a placeholder landmark without dims: 1 cm
    for lid in sorted(set(placed) - set(names)):
        names.append(lid)
        poses.append(placed[lid])
        d = np.asarray(extra_dims.get(lid, np.full(3, 0.01)), dtype=np.float64)
        dims.append(np.where(d > 0, d, 0.01))
    if not names:
        return LandmarkBoxes.empty()
    return LandmarkBoxes(tuple(names), np.array(poses), np.array(dims))


def _landmark_indices(demo: Demonstration, names: Sequence[str]) -> NDArray[np.int64]:
    """(N,) index into `names` of each step's landmark frame, -1 for other frames (or a landmark
    not drawn)."""
    index = {name: i for i, name in enumerate(names)}
    return np.array(
        [index.get(s.frame.target, -1) if s.frame.kind is FrameKind.LANDMARK else -1 for s in demo.all_steps],
        dtype=np.int64,
    )


def step_table(
    demo: Demonstration, poses_base: NDArray, reachable: NDArray, landmarks: LandmarkBoxes
) -> StepTable:
    """The demonstration's steps (flattened order) with their resolved poses and reachability."""
    flat = demo.all_steps
    lm = _landmark_indices(demo, landmarks.names)
    counts: dict[str, int] = {}
    labels = []
    for s in flat:
        counts[str(s.arm)] = counts.get(str(s.arm), 0) + 1
        labels.append(f"{'R' if str(s.arm) == 'right' else 'L'}{counts[str(s.arm)]}")
    return StepTable(
        arms=tuple(s.arm for s in flat),
        poses_base=poses_base,
        reachable=reachable,
        gripper_open=[s.gripper is Gripper.OPEN for s in flat],
        landmark_index=lm,
        labels=tuple(labels),
    )


@dataclass(frozen=True, slots=True)
class EditSegment:
    """Consecutive states of a fix's edit timeline that share one frame structure (only poses
    differ between them): `demo`, the first of them (built, so validated, once), and `local`,
    (K, n, 7) the local poses T_frame_step of each of the K states, in `demo`'s flattened step
    order. A timeline is a new segment only where an edit changes a frame: a fix's states cost
    one (n, 7) row each, not a `Demonstration` each."""

    demo: Demonstration
    local: NDArray[np.float64]

    @classmethod
    def of(cls, demo: Demonstration) -> EditSegment:
        """The one state `demo`."""
        return cls(demo, demo.local_poses[None])

    def __len__(self) -> int:
        return int(self.local.shape[0])


@dataclass(slots=True)
class _Item:
    recording_id: str
    kind: RecordingKind
    title: str
    demo: Demonstration
    scenario: Scenario
    states: tuple[EditSegment, ...]
    clock_s: NDArray | None
    descriptions: tuple[str, ...]
    simulated: bool
    outcome: Outcome | None
    notes: tuple[str, ...]
    extra_dims: Mapping[str, NDArray]
    rows: slice = field(default_factory=lambda: slice(0, 0))  # rows of this item in the pose table


@dataclass(slots=True)
class ReachabilityJob:
    """Recordings to build together, so that the engine sees all of their poses at once.

    Usage: `job.add(...)` for each recording, `job.solve(reach)`, then `job.scenes(robot)`.
    """

    items: list[_Item] = field(default_factory=list)
    _arms: list[NDArray] = field(default_factory=list)
    _poses: list[NDArray] = field(default_factory=list)
    _ok: NDArray | None = None
    _q: NDArray | None = None
    _n: int = 0

    def add(
        self,
        recording_id: str,
        kind: RecordingKind,
        title: str,
        demo: Demonstration,
        scenario: Scenario,
        *,
        edit_states: Sequence[Demonstration | EditSegment] = (),
        clock_s: Sequence[float] | None = None,
        descriptions: Sequence[str] = (),
        simulated: bool = False,
        outcome: Outcome | None = None,
        notes: Sequence[str] = (),
        landmark_dims: Mapping[str, NDArray] | None = None,
    ) -> None:
        """Queue one recording: `demo` in `scenario`, and for a fix its states after each edit.

        Args:
            edit_states: the demonstration as the task opened it, then after each edit (E+1
                states, the last normally equal to `demo`), each a `Demonstration` or several
                at once as an `EditSegment`; empty for no edit timeline. Every state must have
                the same step ids in the same order as `demo`.
            clock_s: (E+1,) seconds since the task opened, one per state.
            descriptions: (E+1,) what each state's edit did.

        Raises:
            ValidationError: states whose steps differ from `demo`'s, or lengths that disagree.
        """
        states = tuple(st if isinstance(st, EditSegment) else EditSegment.of(st) for st in edit_states)
        problems: list[tuple[str, object, str]] = []
        n_states = sum(len(st) for st in states)
        for i, st in enumerate(states):
            if st.demo.step_ids != demo.step_ids:
                problems.append((f"edit_states[{i}]", st.demo.id, "steps differ from the demonstration's"))
            elif st.local.shape[1:] != (len(demo.step_ids), 7):
                problems.append((f"edit_states[{i}].local", st.local.shape, "expected (K, steps, 7)"))
        if states and (clock_s is None or len(clock_s) != n_states or len(descriptions) != n_states):
            problems.append(("clock_s/descriptions", len(states), "need one per edit state"))
        if problems:
            raise ValidationError.from_problems(f"recording {recording_id!r}", problems)
        item = _Item(
            recording_id,
            kind,
            title,
            demo,
            scenario,
            states,
            None if clock_s is None else np.asarray(clock_s, dtype=np.float64),
            tuple(descriptions),
            simulated,
            outcome,
            tuple(notes),
            dict(landmark_dims or {}),
        )
        poses = [resolve(demo, scenario)] + [
            resolve(st.demo, scenario, local=st.local).reshape(-1, 7) for st in states
        ]
        block = np.concatenate(poses, axis=0)
        arms = np.tile(np.array([str(s.arm) for s in demo.all_steps], dtype=object), 1 + n_states)
        item.rows = slice(self._n, self._n + block.shape[0])
        self._n += block.shape[0]
        self._poses.append(block)
        self._arms.append(arms)
        self.items.append(item)

    def solve(self, reach: Reachability, dof: int = 8) -> None:
        """Ask `reach` (a `pbd_model.protocols.Reachability`) once per arm about every queued
        pose (the engine deduplicates poses)."""
        if not self.items:
            self._ok, self._q = np.zeros(0, bool), np.zeros((0, dof))
            return
        poses = np.concatenate(self._poses, axis=0)
        arms = np.concatenate(self._arms)
        ok = np.zeros(len(poses), dtype=bool)
        q = np.full((len(poses), dof), np.nan)
        for arm in ARM_ORDER:
            mask = arms == str(arm)
            if mask.any():
                answer = reach.reach(str(arm), poses[mask])
                a_ok, a_q = answer.reachable, answer.joints
                ok[mask] = a_ok
                q[mask, : a_q.shape[1]] = a_q
        self._ok, self._q = ok, q

    def scenes(self, robot: RobotModel | None = None) -> list[RecordingScene]:
        """The queued recordings as scenes, in the order they were added (after `solve`)."""
        if self._ok is None or self._q is None:
            raise ValidationError("ReachabilityJob.scenes: call solve(reach) first")
        poses_all = np.concatenate(self._poses, axis=0) if self._poses else np.zeros((0, 7))
        out = []
        for it in self.items:
            n = len(it.demo.all_steps)
            poses = poses_all[it.rows].reshape(-1, n, 7)
            ok = self._ok[it.rows].reshape(-1, n)
            q = self._q[it.rows].reshape(-1, n, self._q.shape[1])
            boxes = landmark_boxes(it.demo, it.scenario, it.extra_dims)
            steps = step_table(it.demo, poses[0], ok[0], boxes)
            edits = None
            if it.states and it.clock_s is not None:  # (add() gives states a clock)
                lm = np.concatenate([
                    np.repeat(_landmark_indices(st.demo, boxes.names)[None], len(st), axis=0)
                    for st in it.states
                ])
                edits = EditTimeline(it.clock_s, poses[1:], ok[1:], it.descriptions, lm)
            posture = robot.posture(steps, ok[0], q[0]) if robot is not None else None
            out.append(
                RecordingScene(
                    recording_id=it.recording_id,
                    kind=it.kind,
                    title=it.title,
                    steps=steps,
                    landmarks=boxes,
                    simulated=it.simulated,
                    robot=posture,
                    edits=edits,
                    outcome=it.outcome,
                    notes=(f"scenario {it.scenario.id}", *it.notes),
                )
            )
        return out
