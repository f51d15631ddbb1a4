"""A quaternion-aware assertion for tests: q and -q are the same rotation."""

from __future__ import annotations

import numpy as np

from pbd_model.geometry import angle_between


def assert_poses_close(a, b, atol_m: float = 1e-9, atol_rad: float = 1e-9) -> None:
    """Assert pose arrays (..., 7) are equal as transforms (positions and rotations)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, f"shapes differ: {a.shape} vs {b.shape}"
    dp = np.abs(a[..., :3] - b[..., :3]).max(initial=0.0)
    da = np.asarray(angle_between(a[..., 3:], b[..., 3:])).max(initial=0.0)
    assert dp <= atol_m, f"positions differ by {dp:.3g} m > {atol_m:g}"
    assert da <= atol_rad, f"rotations differ by {da:.3g} rad > {atol_rad:g}"
