"""A precomputed pose library per arm: FK of random joint configurations, looked up by nearest
neighbour to give each target a first guess of the free values (pan, roll, and Fetch's torso).

The library is a pure function of the arm and a fixed seed, built on first use (~50 ms):
LIBRARY_SIZE configurations uniform within the joint limits (continuous joints as angles in
[-pi, pi)), indexed by their wrist centre [m] (see `features`). A neighbour's free values are
only a guess: the closed form at those values is exact, and a miss falls through to the grid
search.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from robots.kinematics import Arm, fk_matrices

__all__ = ["LIBRARY_SIZE", "PoseLibrary", "features", "pose_library"]

LIBRARY_SIZE: Final = 50_000
_SEED: Final = 20140228  # fixed: the library is the same on every run
FloatArray = NDArray[np.float64]


def features(R: FloatArray, p: FloatArray, d_ee: float) -> FloatArray:
    """(N, 3) lookup features: the wrist centres [m] of end-effector rotations (N, 3, 3) and
    positions (N, 3). Adding orientation axes raised the hit rate by 1-2 points at 3-4x the
    lookup cost (measured on the benchmark mix), so position alone it is."""
    return p - d_ee * R[:, :, 0]


@dataclass(frozen=True, slots=True, eq=False)
class PoseLibrary:
    """Random reachable configurations of one arm, indexed by pose features."""

    tree: cKDTree
    free: FloatArray  # (LIBRARY_SIZE, D) free values of each entry
    d_ee: float

    def guesses(self, R: FloatArray, p: FloatArray, k: int) -> FloatArray:
        """(N, k, D) free values of the k library entries nearest to each target."""
        _, idx = self.tree.query(features(R, p, self.d_ee), k=k)
        idx = np.asarray(idx).reshape(len(p), k)
        return self.free[idx]


_CACHE: dict[int, PoseLibrary] = {}
_LOCK = threading.Lock()


def pose_library(arm: Arm, free_columns: tuple[int, ...], d_ee: float) -> PoseLibrary:
    """The (cached) library of `arm`; `free_columns` are the q columns of the free values."""
    with _LOCK:
        lib = _CACHE.get(id(arm))
        if lib is not None:
            return lib
        rng = np.random.default_rng(_SEED)
        q = rng.uniform(arm.lower, arm.upper, (LIBRARY_SIZE, arm.dof))
        R, p = fk_matrices(arm, q)
        lib = PoseLibrary(cKDTree(features(R, p, d_ee)), q[:, list(free_columns)].copy(), d_ee)
        _CACHE[id(arm)] = lib
        return lib
