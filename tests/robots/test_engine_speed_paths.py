"""The engine's faster paths compute what the slower ones did: the one-turn remainder (bit for
bit), the dedupe comparing whole rows only where sort keys tie, the threads' split of a batch
smaller than a chunk (the same answer as one thread)."""

from __future__ import annotations

import numpy as np

from robots import load_robot, reachable
from robots.reachability.closed_form import _mod_2pi
from robots.reachability.engine import MIN_SPLIT, _unique_rows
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
