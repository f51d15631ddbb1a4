"""A toy world for the crowd model's tests: a seed of one arm, and a reachability oracle that is
a shell around the shoulder (reachable iff 0.3 m <= |p - shoulder| <= 0.8 m), fast and exact."""

from __future__ import annotations

import numpy as np

from pbd_model.crowd import SeedArrays

SHOULDERS = np.array([[0.0, -0.2, 0.75], [0.0, 0.2, 0.75]])
R_MIN, R_MAX = 0.3, 0.8  # [m]


def shell_oracle(arm: np.ndarray, poses: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(poses[:, :3] - SHOULDERS[arm], axis=1)
    return (d >= R_MIN) & (d <= R_MAX)


def toy_seed() -> SeedArrays:
    """Right arm: base step, three steps relative to landmark 0 (pre-grasp, grasp, lift), a base
    step; left arm: one base step."""
    down = [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    local = np.array(
        [
            [0.3, -0.3, 0.95, *down],
            [0.12, 0.0, 0.30, *down],
            [0.12, 0.0, 0.20, *down],
            [0.12, 0.0, 0.35, *down],
            [0.4, -0.4, 0.95, *down],
            [0.3, 0.4, 0.95, 0.0, 0.0, 0.0, 1.0],
        ]
    )
    return SeedArrays(
        ("right/0", "right/1", "right/2", "right/3", "right/4", "left/0"),
        ("right", "left"),
        np.array([0, 0, 0, 0, 0, 1]),
        ("thing0",),
        np.array([-1, 0, 0, 0, -1, -1]),
        local,
    )


def scenarios(n: int, rng: np.random.Generator, x=(0.3, 1.1), y=(-0.6, 0.6)) -> np.ndarray:
    """(n, 1, 7) landmark poses on a table at z 0.6 with random yaw."""
    out = np.zeros((n, 1, 7))
    out[:, 0, 0] = rng.uniform(*x, n)
    out[:, 0, 1] = rng.uniform(*y, n)
    out[:, 0, 2] = 0.6
    yaw = rng.uniform(-np.pi, np.pi, n)
    out[:, 0, 5] = np.sin(yaw / 2)
    out[:, 0, 6] = np.cos(yaw / 2)
    return out
