"""The reachability the simulated worker's GUI shows: the batched engine of `robots/`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

import robots
from pbd_model.crowd.worker import PoseOracle

__all__ = ["RobotOracle", "robot_oracle"]


class RobotOracle:
    """`oracle(arm_index (N,), poses (N, 7)) -> (N,) bool` over named arms of a robot; one engine
    call per arm per batch. `shoulders_m` is each arm's first joint position in the base frame."""

    def __init__(self, robot: str, arm_names: Sequence[str]):
        r = robots.load_robot(robot)
        self.robot = robot
        self.arm_names = tuple(arm_names)
        self.arms = [r.arm(a) for a in self.arm_names]
        self.shoulders_m = np.array([a.placements[0][:3, 3] for a in self.arms])
        self.poses = 0

    def __call__(self, arm: np.ndarray, poses: np.ndarray) -> np.ndarray:
        out = np.zeros(poses.shape[0], dtype=bool)
        for k, a in enumerate(self.arms):  # one batched call per arm
            rows = np.flatnonzero(arm == k)
            if rows.size:
                out[rows] = robots.reachable(a, poses[rows])[0]
        self.poses += poses.shape[0]
        return out

    def as_oracle(self) -> PoseOracle:
        return self


def robot_oracle(robot: str = "pr2", arm_names: Sequence[str] = ("right", "left")) -> RobotOracle:
    return RobotOracle(robot, arm_names)
