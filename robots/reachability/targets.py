"""Mixed reachability targets for the benchmark and tests: reachable and (mostly) unreachable.

About two thirds are FK of random valid configurations (uniform within the joint limits,
continuous joints as angles in [-pi, pi)), so each has a known solution; the rest are such poses
perturbed out of reach: moved by 5-30 cm in a random direction and turned by 0.3-1.5 rad about a
random axis. Some perturbed poses stay reachable; the reference solver, not this generator,
decides which.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pbd_model import geometry
from robots.kinematics import ArmChain, fk

__all__ = ["mixed_targets"]


def mixed_targets(arm: ArmChain, n: int, rng: np.random.Generator, reachable_share: float = 2 / 3
                  ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """n targets (N, 7) in the arm's base frame, a mask of those made by FK (known reachable),
    and the configurations (N, dof) they were made from (before any perturbation).

    The order is shuffled, so the perturbed poses are spread through the batch.
    """
    q = rng.uniform(arm.lower, arm.upper, (n, arm.dof))
    poses = fk(arm, q)
    n_fk = round(reachable_share * n)
    from_fk = np.zeros(n, bool)
    from_fk[:n_fk] = True
    m = n - n_fk
    if m:
        d = rng.normal(size=(m, 3))
        d *= (rng.uniform(0.05, 0.30, m) / np.linalg.norm(d, axis=1))[:, None]
        axis = rng.normal(size=(m, 3))
        axis /= np.linalg.norm(axis, axis=1)[:, None]
        half = 0.5 * rng.uniform(0.3, 1.5, m)
        turn = np.concatenate([np.sin(half)[:, None] * axis, np.cos(half)[:, None]], axis=1)
        poses[n_fk:, :3] += d
        poses[n_fk:, 3:] = geometry.quat_multiply(turn, poses[n_fk:, 3:])
    order = rng.permutation(n)
    return poses[order], from_fk[order], q[order]
