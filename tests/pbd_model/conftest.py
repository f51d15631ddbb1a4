"""Hypothesis strategies for poses shared by the domain tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from pbd_model.geometry import canonical


@st.composite
def unit_quaternions(draw) -> np.ndarray:
    v = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    n = np.linalg.norm(v)
    if n < 1e-3:
        v, n = np.array([0.0, 0.0, 0.0, 1.0]), 1.0
    return canonical(v / n)


@st.composite
def poses(draw, max_xyz: float = 2.0) -> np.ndarray:
    p = np.array(draw(st.lists(st.floats(-max_xyz, max_xyz), min_size=3, max_size=3)))
    return np.concatenate([p, draw(unit_quaternions())])


@st.composite
def pose_batches(draw, min_size: int = 1, max_size: int = 8) -> np.ndarray:
    n = draw(st.integers(min_size, max_size))
    return np.stack([draw(poses()) for _ in range(n)])
