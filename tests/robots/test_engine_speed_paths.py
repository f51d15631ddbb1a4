"""The engine's faster paths compute what the slower ones did: the one-turn remainder (bit for
bit, also with its range settled per call), the dedupe comparing whole rows only where sort keys
tie, the threads' split of a batch smaller than a chunk (the same answer as one thread), the
closed form in cache-sized blocks, the library looked up per still-unsolved row, the two-branch
pick."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model import geometry
from robots import load_robot, reachable
from robots.reachability import closed_form
from robots.reachability.closed_form import (
    SOLVED,
    _mod_2pi,
    _vmax,
    _wrap_to_limits,
    arm_geometry,
    evaluate,
    evaluate_pan,
    wrist_targets,
)
from robots.reachability.engine import MIN_SPLIT, _unique_rows
from robots.reachability.library import pose_library
from robots.reachability.targets import mixed_targets

TWO_PI = 2.0 * np.pi


def _bits(a: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(a), 0, a.view(np.int64))


def test_the_one_turn_remainder_is_np_mod_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    edges = [-0.0, 0.0, TWO_PI, -TWO_PI, -1e-300, -1e-17, np.nextafter(TWO_PI, 0.0),
             np.nextafter(-TWO_PI, 0.0), 2.0 * TWO_PI - 1e-15, np.pi, -np.pi]
    inside = np.concatenate([rng.uniform(-TWO_PI, 2.0 * TWO_PI, 200_000), edges])
    assert (_bits(_mod_2pi(inside)) == _bits(np.mod(inside, TWO_PI))).all()
    # outside [-2 pi, 4 pi), and NaN, it falls back to np.mod itself
    outside = np.concatenate([inside, [-7.0, 13.0, 1e6, np.nan]])
    got, want = _mod_2pi(outside), np.mod(outside, TWO_PI)
    assert (_bits(got) == _bits(want)).all() and np.isnan(got[-1])


def test_dedupe_groups_equal_rows_and_only_equal_rows() -> None:
    rng = np.random.default_rng(6)
    base = rng.normal(size=(300, 7))
    P = base[rng.integers(0, 300, 2000)]
    uniq, first, inverse = _unique_rows(P)
    assert (uniq[inverse] == P).all()  # every row maps to a group equal to it
    assert len(np.unique(uniq, axis=0)) == len(uniq) == len(np.unique(P, axis=0))
    # each group's representative is its first row (a seed of identical poses is the first's)
    assert (first == np.array([np.flatnonzero((u == P).all(axis=1))[0] for u in uniq])).all()
    # a row one bit away from another (their sort keys may tie) is never merged with it (equal
    # rows interleaved with it may then stay separate groups: solved twice, the same answer)
    near = P[:2].copy()
    near[1, 3] = np.nextafter(near[0, 3], np.inf)
    near[1, :3], near[1, 4:] = near[0, :3], near[0, 4:]
    rows = np.concatenate([near, near])
    u, _, inv = _unique_rows(rows)
    assert (u[inv] == rows).all()
    assert inv[0] != inv[1] and inv[2] != inv[3]


def test_a_batch_smaller_than_a_chunk_is_split_over_the_threads_with_the_same_answer() -> None:
    arm = load_robot("pr2").arm("right")
    poses, _, _ = mixed_targets(arm, 2 * MIN_SPLIT, np.random.default_rng(8))
    ok1, q1 = reachable(arm, poses, workers=1)
    ok2, q2 = reachable(arm, poses, workers=2)
    assert ok1.any() and (~ok1).any()
    assert (ok1 == ok2).all()
    assert np.array_equal(q1, q2, equal_nan=True)


def test_the_remainder_without_its_range_check_is_np_mod_where_the_range_is_known() -> None:
    """`in_range` / `above=False` skip passes only; where their premise holds (x in [-2 pi,
    4 pi), resp. also x < 2 pi) the bits are np.mod's, NaN included."""
    rng = np.random.default_rng(9)
    edges = [-0.0, 0.0, -TWO_PI, np.nextafter(TWO_PI, 0.0), -1e-300, np.nan]
    x = np.concatenate([rng.uniform(-TWO_PI, 2.0 * TWO_PI, 100_000), edges, [TWO_PI]])
    assert (_bits(_mod_2pi(x, in_range=True)) == _bits(np.mod(x, TWO_PI))).all()
    below = np.concatenate([rng.uniform(-TWO_PI, TWO_PI, 100_000), edges])
    assert (_bits(_mod_2pi(below, in_range=True, above=False))
            == _bits(np.mod(below, TWO_PI))).all()


@pytest.mark.parametrize("robot", ["pr2", "fetch"])
def test_the_wrap_settled_per_call_is_the_checked_wrap(robot: str) -> None:
    """The span-based wrap (atan2's pi, a difference's 2 pi) gives the per-element checked
    wrap's bits for every joint of both robots, angles at the span's ends included."""
    g = arm_geometry(load_robot(robot).arm("right"))
    rng = np.random.default_rng(10)
    for span in (np.pi, TWO_PI):
        q = np.concatenate([rng.uniform(-span, span, 50_000), [-span, span, 0.0, -0.0, np.nan]])
        for k in range(7):
            rep, viol = _wrap_to_limits(g, k, q, span=span)
            rep0, viol0 = _wrap_to_limits(g, k, q)
            assert (_bits(rep) == _bits(rep0)).all()
            assert (viol is None) == (viol0 is None) == bool(g.continuous[k])
            if viol is not None and viol0 is not None:
                assert (_bits(viol) == _bits(viol0)).all()


def test_vmax_is_the_nested_maximum_with_zeros_for_none() -> None:
    rng = np.random.default_rng(11)
    a, b, c = (np.abs(rng.normal(size=1000)) for _ in range(3))
    a[3], b[7] = np.nan, np.nan
    want = np.maximum(np.maximum(a, b), np.maximum(c, np.zeros(1000)))
    got = _vmax(a, None, b, c, None)
    assert (_bits(got) == _bits(want)).all()
    assert got is not a and (_bits(a) == _bits(np.abs(a))).all()  # inputs untouched


@pytest.mark.parametrize("robot", ["pr2", "fetch"])
def test_the_closed_form_in_blocks_is_one_pass_bit_for_bit(robot: str,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """`evaluate` / `evaluate_pan` over K rows in blocks of BLOCK (here 1000, and with gathered
    rotation rows) return the bits of one pass over all rows."""
    arm = load_robot(robot).arm("right")
    g = arm_geometry(arm)
    poses, _, _ = mixed_targets(arm, 2500, np.random.default_rng(12))
    R = geometry.quat_to_matrix(poses[:, 3:])
    w, Rp = wrist_targets(g, R, poses[:, :3])
    rows = np.random.default_rng(13).integers(0, len(w), 3100)
    free = np.random.default_rng(14).uniform(-2.0, 0.5, len(rows))
    for fn in (evaluate, evaluate_pan):
        for prune in (np.inf, 0.2, SOLVED):
            monkeypatch.setattr(closed_form, "BLOCK", 10**9)
            q1, v1 = fn(g, w[rows], Rp, free, prune=prune, rows=rows)
            q1b, v1b = fn(g, w[rows], Rp[rows], free, prune=prune)
            monkeypatch.setattr(closed_form, "BLOCK", 1000)
            q2, v2 = fn(g, w[rows], Rp, free, prune=prune, rows=rows)
            q2b, v2b = fn(g, w[rows], Rp[rows], free, prune=prune)
            for x, y in ((q1, q2), (v1, v2), (q1b, q2b), (v1b, v2b), (q1, q1b)):
                assert (_bits(x) == _bits(y)).all()
            assert np.isfinite(q1[..., 4]).any() and (prune == np.inf or np.isnan(q1[..., 4]).any())


def test_the_library_guesses_looked_up_per_row_are_the_full_lookup() -> None:
    arm = load_robot("pr2").arm("right")
    g = arm_geometry(arm)
    lib = pose_library(arm, (0, 2), g.d_ee)
    poses, _, _ = mixed_targets(arm, 3000, np.random.default_rng(15))
    R = geometry.quat_to_matrix(poses[:, 3:])
    full = lib.guesses(R, poses[:, :3], 3)
    vox = lib.voxels(R, poses[:, :3])
    rows = np.flatnonzero(np.random.default_rng(16).random(len(poses)) < 0.3)
    for j in range(3):
        assert np.array_equal(lib.guess(vox, j, rows), full[rows, j], equal_nan=True)
    assert np.isfinite(full).any() and np.isnan(full).any()


def test_the_best_of_two_branches_is_argmin_with_nan() -> None:
    """The engine's two-branch pick: np.argmin's index (first minimum, NaN first) and value."""
    rng = np.random.default_rng(17)
    v = rng.integers(0, 3, (5000, 2)).astype(float)
    v[rng.random((5000, 2)) < 0.1] = np.nan
    v0, v1 = v[:, 0], v[:, 1]
    b = (~(v0 <= v1) & ~np.isnan(v0)).astype(np.intp)
    assert (b == np.argmin(v, axis=1)).all()
    assert (_bits(np.minimum(v0, v1)) == _bits(v[np.arange(len(v)), b])).all()
