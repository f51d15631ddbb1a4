"""The built-in PR2 seeds of a simulated crowd study, as data: three seeds of the crowd-fixes
paper's three actions, written for this project (not copied from the 2014 data).

Provenance: written by the simulation engineer from the crowd-fixes paper's description of the
actions; every number below is a design choice, checked by `tests/pipelines/test_simulate_seeds.py`
to be reachable with the PR2 model and to succeed in its own scene under the simulated robot's
success check (the goals and the scene objects, which need `robots`' types, are made in
`pipelines.simulate.seeds`).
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
the tool point is `PR2_TOOL_OFFSET_M` ahead along the wrist's x axis. The objects stand on a
table whose height the caller gives (the 2014 table: `robots.scenes.TABLE_2014_HEIGHT_M`).

Pure data and policy: numpy only, no file, no robot model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from pbd_model import geometry
from pbd_model.crowd.worker import SeedArrays

__all__ = [
    "ACTION_NAMES",
    "GOAL_TOLERANCE_M",
    "MAX_DIFFICULTY",
    "PR2_TOOL_OFFSET_M",
    "SeedSpec",
    "builtin_seed_specs",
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
class SeedSpec:
    """One built-in seed as data (no goal: the goal is derived by executing it).

    Attributes:
        action: 1, 2 or 3.
        arrays: the seed as arrays (steps right arm then left arm, ids "right/0", ...).
        grippers: (J,) True where the gripper is closed after the step.
        landmark_dims: (L, 3) [m]; scene_poses: (L, 7) the scene it was written in.
    """

    action: int
    arrays: SeedArrays
    grippers: np.ndarray
    landmark_dims: np.ndarray
    scene_poses: np.ndarray


_DOWN = geometry.quat_from_rpy(0.0, np.pi / 2, 0.0)  # wrist x axis pointing down (top grasp)
_FRONT_VERTICAL = geometry.quat_from_rpy(np.pi / 2, 0.0, 0.0)  # x forward, fingers closing vertically
_LEFT_SIDE: Final = [0.35, 0.55, 0.95, *geometry.quat_from_rpy(0.0, 0.0, 0.0)]  # left arm out of the way
_RIGHT_SIDE: Final = [0.35, -0.55, 0.95, *geometry.quat_from_rpy(0.0, 0.0, 0.0)]


def _top(x: float, y: float, tool_z: float) -> list[float]:
    """Wrist pose for a top grasp with the tool point at (x, y, tool_z)."""
    return [x, y, tool_z + PR2_TOOL_OFFSET_M, *_DOWN]


def _specs(table_m: float) -> list[
    tuple[int, list[tuple[str, int, list[float], bool]], list[str], np.ndarray, np.ndarray]
]:
    """(action, steps (arm, landmark index or -1, pose in that frame, closed), landmark ids, dims, scene)."""

    def object_pose(x: float, y: float, h: float, yaw: float = 0.0) -> np.ndarray:
        return np.array([x, y, table_m + h / 2, *geometry.quat_from_rpy(0.0, 0.0, yaw)])

    specs = []
    # action 1: block at (0.65, -0.10); tool 2 cm below its top: z_tool (block frame) = h/2 - 0.02
    d1 = np.array([[0.12, 0.06, 0.08]])
    s1 = np.stack([object_pose(0.65, -0.10, 0.08)])
    tz = 0.08 / 2 - 0.02
    place = (0.60, -0.35, table_m + 0.08 - 0.02)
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
    s2 = np.stack([object_pose(0.62, 0.0, 0.03)])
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
        ("right", -1, front(0.62 + edge, table_m + 0.015 + 0.10), True),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M, -0.20, table_m + 0.015 + 0.10, *_FRONT_VERTICAL],
            True,
        ),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M, -0.20, table_m + 0.02, *_FRONT_VERTICAL],
            False,
        ),
        (
            "right",
            -1,
            [0.68 + edge - PR2_TOOL_OFFSET_M - 0.04, -0.20, table_m + 0.08, *_FRONT_VERTICAL],
            False,
        ),
    ]
    specs.append((2, steps2, ["thing0"], d2, s2))
    # action 3: big box, toy, small box; drops 10 cm above the big box's rim (big box frame)
    d3 = np.array([[0.26, 0.26, 0.15], [0.05, 0.05, 0.10], [0.05, 0.04, 0.03]])
    s3 = np.stack(
        [object_pose(0.62, 0.22, 0.15), object_pose(0.55, -0.15, 0.10), object_pose(0.50, 0.0, 0.03)]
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


def builtin_seed_specs(table_height_m: float) -> tuple[SeedSpec, ...]:
    """The three built-in seeds (module docstring) on a table `table_height_m` [m] high."""
    out = []
    for action, steps, lm_ids, dims, scene in _specs(table_height_m):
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
        out.append(SeedSpec(action, arrays, np.array([s[3] for s in steps]), dims, scene))
    return tuple(out)
