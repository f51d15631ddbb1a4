"""The seeds of a simulated crowd study: the 2014 seeds when the dataset is present, otherwise
three built-in PR2 seeds of the same three actions.

The built-in seeds' poses, scenes and grippers are data of the domain:
`pbd_model.builtin_seeds` (their provenance and design there). This module makes `StudySeed`s of
them and of the 2014 seeds, with what needs `robots`' types: the goal (`robots.executor.Goal`)
and the scene objects (`robots.scenes.SceneObject`), on the 2014 table
(`robots.scenes.TABLE_2014_HEIGHT_M`). Each built-in seed is checked by
`tests/pipelines/test_simulate_seeds.py` to be reachable with the PR2 model and to succeed in its
own scene under the simulated robot's success check.

Goals (stored with the action): the final object centres the seed reaches in its own scene,
executed by the simulated robot, +- `GOAL_TOLERANCE_M`: in the base frame for actions 1-2 (the
paper: "moves it to a specific location on the table"), relative to the large box's initial
position for action 3 ("places them into a larger cardboard box").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbd_model import geometry
from pbd_model.action import Arm, Demonstration, FrameRef, Gripper, Step
from pbd_model.builtin_seeds import (
    ACTION_NAMES,
    GOAL_TOLERANCE_M,
    MAX_DIFFICULTY,
    PR2_TOOL_OFFSET_M,
    builtin_seed_specs,
)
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

def builtin_seeds() -> tuple[StudySeed, ...]:
    """The three built-in seeds (module docstring), their goals derived by execution.

    Raises:
        ValidationError: a seed that does not execute in its own scene (a broken model or seed).
    """
    out = []
    for spec in builtin_seed_specs(TABLE_2014_HEIGHT_M):
        action, arrays, grippers = spec.action, spec.arrays, spec.grippers
        dims, scene = spec.landmark_dims, spec.scene_poses
        joints = np.full((len(grippers), 7), np.nan)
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
