"""The seeds of a simulated crowd study: the 2014 seeds when the dataset is present, otherwise
three built-in PR2 seeds of the same three actions.

Built-in seeds (provenance: written for this project by the simulation engineer from the
crowd-fixes paper's description of the actions, not copied from the data; every number below is
a design choice, checked by `tests/pipelines/test_simulate_seeds.py` to be reachable with the
PR2 model and to succeed in its own scene under the simulated robot's success check):
- action 1, pick-up-and-place: a foam block (12 x 6 x 8 cm) picked from the top by the right
  gripper (pre-grasp, grasp, lift relative to the block) and put down 25 cm to the right (base
  frame); the left arm holds a side pose.
- action 2, constrained pick-up-and-place: a plate (20 x 15 x 3 cm); the left gripper, closed
  throughout, presses on its far-left part (relative to the plate) while the right gripper
  takes the near edge from the front with its fingers closing vertically (relative to the
  plate), lifts it and puts it down 20 cm to the right and 6 cm further out (base frame: within
  the soft joint limits, as a real PR2 would; directly in front of the shoulder it was not).
- action 3, multi-object pick-up-and-place: a toy (5 x 5 x 10 cm) and a small box (5 x 4 x 3 cm)
  picked by the right gripper and dropped into a large box (26 x 26 x 15 cm): grasp steps
  relative to each object, drop steps relative to the large box.
Poses are of `r_wrist_roll_link` / `l_wrist_roll_link` in `base_link` (the 2014 convention):
the tool point is `PR2_TOOL_OFFSET_M` ahead along the wrist's x axis.

Goals (stored with the action): the final object centres the seed reaches in its own scene,
executed by the simulated robot, +- `GOAL_TOLERANCE_M`: in the base frame for actions 1-2 (the
paper: "moves it to a specific location on the table"), relative to the large box's initial
position for action 3 ("places them into a larger cardboard box").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from pbd_model import geometry
from pbd_model.action import Arm, Demonstration, FrameRef, Gripper, Step
from pbd_model.crowd import SeedArrays
from pbd_model.errors import ValidationError
from pbd_model.landmarks import Landmark
from robots.executor import Goal, ObjectGoal, Region, RegionFrame
from robots.scenes import TABLE_2014_HEIGHT_M, SceneObject

__all__ = [
    "GOAL_TOLERANCE_M",
    "MAX_DIFFICULTY",
    "PR2_TOOL_OFFSET_M",
    "StudySeed",
    "builtin_seeds",
    "seed_demonstration",
    "seeds_2014",
]

PR2_TOOL_OFFSET_M: Final = 0.18  # [m] r_gripper_tool_frame ahead of r_wrist_roll_link
GOAL_TOLERANCE_M: Final = 0.05  # [m] half extent of a goal region around the seed's result (stated)
# Difficulty levels asked and tested per action: the paper's test sets had 1-3 unreachable seed
# poses for action 1 and 1-5 for actions 2 and 3 (Metrics, Reachability).
MAX_DIFFICULTY: Final = {1: 3, 2: 5, 3: 5}
ACTION_NAMES: Final = {
    1: "pick-up-and-place",
    2: "constrained pick-up-and-place",
    3: "multi-object pick-up-and-place",
}


@dataclass(frozen=True, slots=True)
class StudySeed:
    """One seed of a study.

    Attributes:
        action: 1, 2 or 3.
        arrays: the seed as arrays (steps right arm then left arm).
        grippers: (J,) True where the gripper is closed after the step.
        joints: (J, 7) recorded joint angles [rad], NaN rows when none.
        landmark_dims: (L, 3) [m]; scene_poses: (L, 7) the recorded scene.
        goal: the action's goal.
        provenance: where the seed comes from.
    """

    action: int
    arrays: SeedArrays
    grippers: np.ndarray
    joints: np.ndarray
    landmark_dims: np.ndarray
    scene_poses: np.ndarray
    goal: Goal
    provenance: str

    def demonstration(
        self, demo_id: str, local: np.ndarray | None = None, scene_poses: np.ndarray | None = None
    ) -> Demonstration:
        """As a `Demonstration` (optionally with other local poses (J, 7) and scene)."""
        return seed_demonstration(
            self,
            demo_id,
            self.arrays.local if local is None else local,
            self.scene_poses if scene_poses is None else scene_poses,
        )

    def scene_objects(self, poses: np.ndarray) -> tuple[SceneObject, ...]:
        return tuple(
            SceneObject(lid, self.landmark_dims[i], poses[i])
            for i, lid in enumerate(self.arrays.landmark_ids)
        )


def seed_demonstration(
    seed: StudySeed, demo_id: str, local: np.ndarray, scene_poses: np.ndarray
) -> Demonstration:
    a = seed.arrays
    steps = []
    for j, sid in enumerate(a.step_ids):  # building a domain object of <= 28 steps, not a hot path
        f = a.frame_landmark[j]
        frame = FrameRef.landmark(a.landmark_ids[f]) if f >= 0 else FrameRef.base()
        jt = seed.joints[j]
        steps.append(
            Step(
                sid,
                Arm(a.arm_names[a.arm[j]]),
                local[j],
                frame,
                Gripper.CLOSED if seed.grippers[j] else Gripper.OPEN,
                None if not np.isfinite(jt).all() else tuple(float(v) for v in jt),
            )
        )
    lms = tuple(Landmark(lid, seed.landmark_dims[i], scene_poses[i]) for i, lid in enumerate(a.landmark_ids))
    return Demonstration(demo_id, steps, lms)


def _derive_goal(
    action: int, arrays: SeedArrays, grippers: np.ndarray, dims: np.ndarray, scene: np.ndarray
) -> Goal:
    """Where the seed puts its objects in its own scene (module docstring), by the grasp rule of
    the simulated robot: an object grasped when a gripper closes on a step relative to it (or
    nearest to the tool point) moves rigidly with the wrist until that gripper opens."""
    T = arrays.resolve(scene[None])[0]
    tool = T[:, :3] + geometry.quat_rotate(T[:, 3:], np.array([PR2_TOOL_OFFSET_M, 0.0, 0.0]))
    final = scene.copy()
    for a in np.unique(arrays.arm):  # the (at most two) arms, then each arm's <= 14 steps
        rows = np.flatnonzero(arrays.arm == a)
        held, grasp_row = -1, -1
        for i, r in enumerate(rows):
            closing = grippers[r] and (i == 0 or not grippers[rows[i - 1]])
            opening = not grippers[r] and i > 0 and grippers[rows[i - 1]]
            if closing and i > 0:
                f = arrays.frame_landmark[r]
                held = f if f >= 0 else int(np.argmin(np.linalg.norm(scene[:, :3] - tool[r], axis=1)))
                grasp_row = r
            elif opening and held >= 0:
                final[held] = geometry.compose(T[r], geometry.relative(T[grasp_row], final[held]))
                held = -1
    ids = arrays.landmark_ids
    moved = [i for i in range(len(ids)) if np.linalg.norm(final[i, :2] - scene[i, :2]) > GOAL_TOLERANCE_M]
    if not moved:
        raise ValidationError(f"seed of action {action}: moves no object by more than {GOAL_TOLERANCE_M} m")
    tol = np.array([GOAL_TOLERANCE_M, GOAL_TOLERANCE_M, 0.25])  # z: wherever it comes to rest
    if action == 3:
        objs = tuple(
            ObjectGoal(ids[i], Region(RegionFrame.INITIAL, final[i, :3] - scene[0, :3], tol, ids[0]))
            for i in moved
        )
    else:
        objs = tuple(ObjectGoal(ids[i], Region(RegionFrame.BASE, final[i, :3], tol)) for i in moved)
    return Goal(objs)


def seeds_2014(root: str | Path) -> tuple[StudySeed, ...]:
    """The three 2014 seeds (landmarks at their recovered demonstration-time poses)."""
    from pipelines.simulate.data2014 import load_seeds

    out = []
    for s, seed in load_seeds(root).items():
        states = [step.arm(arm) for arm in (Arm.RIGHT, Arm.LEFT) for step in seed.bag.steps]
        grippers = np.array([int(st.gripper) == 1 for st in states])
        joints = np.array([st.joint_pose for st in states])
        goal = _derive_goal(s, seed.arrays, grippers, seed.landmark_dims, seed.scene_poses)
        out.append(
            StudySeed(
                s,
                seed.arrays,
                grippers,
                joints,
                seed.landmark_dims,
                seed.scene_poses,
                goal,
                f"crowd-pbd-2014 seed/1/Action{s}.bag",
            )
        )
    return tuple(out)


# --------------------------------------------------------------------------- built-in seeds

_DOWN = geometry.quat_from_rpy(0.0, np.pi / 2, 0.0)  # wrist x axis pointing down (top grasp)
_FRONT_VERTICAL = geometry.quat_from_rpy(np.pi / 2, 0.0, 0.0)  # x forward, fingers closing vertically


def _top(x: float, y: float, tool_z: float) -> list[float]:
    """Wrist pose for a top grasp with the tool point at (x, y, tool_z)."""
    return [x, y, tool_z + PR2_TOOL_OFFSET_M, *_DOWN]


def _object_pose(x: float, y: float, h: float, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, TABLE_2014_HEIGHT_M + h / 2, *geometry.quat_from_rpy(0.0, 0.0, yaw)])


_LEFT_SIDE: Final = [0.35, 0.55, 0.95, *geometry.quat_from_rpy(0.0, 0.0, 0.0)]  # left arm out of the way
_RIGHT_SIDE: Final = [0.35, -0.55, 0.95, *geometry.quat_from_rpy(0.0, 0.0, 0.0)]


def _builtin_specs() -> list[
    tuple[int, list[tuple[str, int, list[float], bool]], list[str], np.ndarray, np.ndarray]
]:
    """(action, steps (arm, landmark index or -1, pose in that frame, closed), landmark ids, dims, scene)."""
    specs = []
    # action 1: block at (0.65, -0.10); tool 2 cm below its top: z_tool (block frame) = h/2 - 0.02
    d1 = np.array([[0.12, 0.06, 0.08]])
    s1 = np.stack([_object_pose(0.65, -0.10, 0.08)])
    tz = 0.08 / 2 - 0.02
    place = (0.60, -0.35, TABLE_2014_HEIGHT_M + 0.08 - 0.02)
    steps1 = [
        ("right", 0, _top(0.0, 0.0, tz + 0.10), False),
        ("right", 0, _top(0.0, 0.0, tz), True),
        ("right", 0, _top(0.0, 0.0, tz + 0.12), True),
        ("right", -1, _top(place[0], place[1], place[2] + 0.12), True),
        ("right", -1, _top(place[0], place[1], place[2] + 0.005), False),
        ("right", -1, _top(place[0], place[1], place[2] + 0.12), False),
        ("left", -1, _LEFT_SIDE, False),
    ]
    specs.append((1, steps1, ["thing0"], d1, s1))
    # action 2: plate at (0.62, 0.0); left presses at its far-left quarter, right takes the near edge
    d2 = np.array([[0.20, 0.15, 0.03]])
    s2 = np.stack([_object_pose(0.62, 0.0, 0.03)])
    edge = -0.10 + 0.035  # tool point 3.5 cm inside the near edge (plate frame x)
    front = lambda x, z: [x - PR2_TOOL_OFFSET_M, 0.0, z, *_FRONT_VERTICAL]  # noqa: E731
    steps2 = [
        ("left", 0, _top(0.05, 0.05, 0.015 + 0.08), True),
        ("left", 0, _top(0.05, 0.05, 0.015 + 0.01), True),
        ("left", 0, _top(0.05, 0.05, 0.015 + 0.01), True),
        ("left", 0, _top(0.05, 0.05, 0.015 + 0.10), True),
        ("left", -1, _LEFT_SIDE, True),
        ("right", 0, front(edge - 0.04, 0.0), False),
        ("right", 0, front(edge, 0.0), False),
        ("right", 0, front(edge, 0.0), True),
        ("right", 0, front(edge, 0.10), True),
        ("right", -1, front(0.62 + edge, TABLE_2014_HEIGHT_M + 0.015 + 0.10), True),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M, -0.20, TABLE_2014_HEIGHT_M + 0.015 + 0.10, *_FRONT_VERTICAL],
            True,
        ),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M, -0.20, TABLE_2014_HEIGHT_M + 0.02, *_FRONT_VERTICAL],
            False,
        ),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M - 0.04, -0.20, TABLE_2014_HEIGHT_M + 0.08, *_FRONT_VERTICAL],
            False,
        ),
    ]
    specs.append((2, steps2, ["thing0"], d2, s2))
    # action 3: big box, toy, small box; drops 10 cm above the big box's rim (big box frame)
    d3 = np.array([[0.26, 0.26, 0.15], [0.05, 0.05, 0.10], [0.05, 0.04, 0.03]])
    s3 = np.stack(
        [_object_pose(0.62, 0.22, 0.15), _object_pose(0.55, -0.15, 0.10), _object_pose(0.50, 0.0, 0.03)]
    )
    drop = 0.15 / 2 + 0.06
    steps3 = [
        ("right", 1, _top(0.0, 0.0, 0.05 - 0.025 + 0.10), False),
        ("right", 1, _top(0.0, 0.0, 0.05 - 0.025), True),
        ("right", 1, _top(0.0, 0.0, 0.05 - 0.025 + 0.15), True),
        ("right", 0, _top(-0.05, -0.05, drop), True),
        ("right", 0, _top(-0.05, -0.05, drop), False),
        ("right", 2, _top(0.0, 0.0, -0.005 + 0.10), False),
        ("right", 2, _top(0.0, 0.0, -0.005), True),
        ("right", 2, _top(0.0, 0.0, -0.005 + 0.15), True),
        ("right", 0, _top(0.0, -0.09, drop), True),
        ("right", 0, _top(0.0, -0.09, drop), False),
        ("right", -1, _RIGHT_SIDE, False),
        ("left", -1, _LEFT_SIDE, False),
    ]
    specs.append((3, steps3, ["thing0", "thing1", "thing2"], d3, s3))
    return specs


def builtin_seeds() -> tuple[StudySeed, ...]:
    """The three built-in seeds (module docstring), their goals derived by execution.

    Raises:
        ValidationError: a seed that does not execute in its own scene (a broken model or seed).
    """
    out = []
    for action, steps, lm_ids, dims, scene in _builtin_specs():
        steps = sorted(steps, key=lambda s: 0 if s[0] == "right" else 1)  # right arm first (stable)
        counters = {"right": 0, "left": 0}
        ids = []
        for arm, _, _, _ in steps:
            ids.append(f"{arm}/{counters[arm]}")
            counters[arm] += 1
        arrays = SeedArrays(
            step_ids=tuple(ids),
            arm_names=("right", "left"),
            arm=np.array([0 if s[0] == "right" else 1 for s in steps]),
            landmark_ids=tuple(lm_ids),
            frame_landmark=np.array([s[1] for s in steps]),
            local=np.array([s[2] for s in steps], dtype=float),
        )
        grippers = np.array([s[3] for s in steps])
        joints = np.full((len(steps), 7), np.nan)
        goal = _derive_goal(action, arrays, grippers, dims, scene)
        out.append(
            StudySeed(
                action,
                arrays,
                grippers,
                joints,
                dims,
                scene,
                goal,
                f"built-in PR2 seed of action {action} ({ACTION_NAMES[action]}), pipelines/simulate/seeds.py",
            )
        )
    return tuple(out)
