"""`EngineReachability`: the batched IK engine (`reachable`) as a `pbd_model.protocols.
Reachability` for one robot, in chunks of poses (bounded memory for any N)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pbd_model.protocols import ReachAnswer
from robots.kinematics import Robot
from robots.reachability.engine import reachable

__all__ = ["EngineReachability"]


class EngineReachability:
    """The engine for `robot`'s arms; `reasons` are not given (the engine answers yes / no)."""

    def __init__(self, robot: Robot, chunk: int = 200_000) -> None:
        self.robot = robot
        self.chunk = chunk
        self.dof = max(a.dof for a in robot.arms.values())

    def reach(self, arm: str, poses: NDArray[np.float64]) -> ReachAnswer:
        chain = self.robot.arm(arm)
        poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 7)
        oks, qs = [np.zeros(0, dtype=bool)], [np.zeros((0, chain.dof))]
        for i in range(0, len(poses), self.chunk):  # chunks of poses, not a loop over poses
            a_ok, a_q = reachable(chain, poses[i : i + self.chunk])
            oks.append(np.asarray(a_ok, dtype=bool))
            qs.append(np.asarray(a_q, dtype=np.float64))
        return ReachAnswer(np.concatenate(oks), np.concatenate(qs))
