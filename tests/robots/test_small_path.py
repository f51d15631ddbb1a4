"""The few-pose path (`robots.reachability.small`, taken for calls of up to `plan.few` poses)
gives the batched search's answers bit for bit: ok, joints and every field of the reasons, with
and without seeds, for single poses and for small batches with repeated rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pbd_model import geometry
from pbd_model.errors import ValidationError
from robots import load_robot, reachable
from robots.reachability import search_plan
from robots.reachability import small as small_path
from robots.reachability.engine import (
    ACCEPT,
    POLISH_BELOW,
    POSITION_TOLERANCE_M,
    ROTATION_TOLERANCE_RAD,
    _as_poses,
    _setup,
)
from robots.reachability.library import pose_library
from robots.reachability.targets import mixed_targets

ARMS = [("pr2", "right"), ("pr2", "left"), ("fetch", "right")]


def _bits(a: np.ndarray) -> np.ndarray:
    """Exact comparison keys (NaN equal to NaN, -0.0 apart from 0.0)."""
    a = np.asarray(a, np.float64)
    return np.where(np.isnan(a), 0, a.view(np.int64))


def _assert_same(got: tuple, want: tuple, rows: slice | np.ndarray) -> None:
    ok, q, why = got
    ok_w, q_w, why_w = want
    np.testing.assert_array_equal(ok, ok_w[rows])
    np.testing.assert_array_equal(_bits(q), _bits(q_w[rows]))
    np.testing.assert_array_equal(why.kind, why_w.kind[rows])
    for field in ("reach_m", "excess", "q_nearest"):
        np.testing.assert_array_equal(_bits(getattr(why, field)), _bits(getattr(why_w, field)[rows]))
    np.testing.assert_array_equal(why.beyond_hard, why_w.beyond_hard[rows])


def _seeds(arm, poses: np.ndarray) -> np.ndarray:
    """Seeds as the web gives them: near a solution, random within limits, or none (NaN)."""
    rng = np.random.default_rng(3)
    ok, q = reachable(arm, poses)
    s = np.where(ok[:, None], q + rng.normal(scale=0.2, size=q.shape), np.nan)
    s[::3] = rng.uniform(arm.lower, arm.upper, (len(s[::3]), arm.dof))
    s[1::5] = np.nan
    return s


@pytest.mark.parametrize(("robot", "side", "limits"), [(r, s, "soft") for r, s in ARMS]
                         + [("pr2", "right", "hard"), ("fetch", "right", "hard")])
@pytest.mark.parametrize("with_seeds", [False, True])
def test_one_pose_per_call_gives_the_batched_answer_bit_for_bit(robot, side, limits,
                                                                 with_seeds) -> None:
    arm = load_robot(robot, limits=limits).arm(side)
    poses, _, _ = mixed_targets(arm, 240, np.random.default_rng(17))
    S = _seeds(arm, poses) if with_seeds else None
    want = reachable(arm, poses, S, reasons=True)  # 240 poses: the batched search
    assert want[0].any() and (~want[0]).any()
    kinds = set(want[2].kind_names())
    assert {"reachable", "reach"} <= kinds  # the ways out of the few-pose path (and, for the
    assert robot != "pr2" or "limits" in kinds  # PR2, poses it hands to the batched search)
    for i in range(len(poses)):
        got = reachable(arm, poses[i:i + 1], None if S is None else S[i:i + 1], workers=1,
                        reasons=True)
        _assert_same(got, want, slice(i, i + 1))
        ok_plain, q_plain = reachable(arm, poses[i:i + 1], None if S is None else S[i:i + 1])
        assert ok_plain[0] == want[0][i]
        np.testing.assert_array_equal(_bits(q_plain[0]), _bits(want[1][i]))


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_a_small_batch_with_repeated_poses_gives_the_batched_answer(robot, side) -> None:
    arm = load_robot(robot).arm(side)
    poses, _, _ = mixed_targets(arm, 12, np.random.default_rng(23))
    P = poses[[0, 1, 2, 1, 3, 4, 5, 0, 6, 7, 8, 9, 10, 11, 3, 2]]  # 16 rows, 12 unique
    S = _seeds(arm, P)
    plan = search_plan(arm)
    assert len(P) <= plan.few
    off = dataclasses.replace(plan, few=0)  # every pose through the batched search
    for seeds in (None, S):
        _assert_same(reachable(arm, P, seeds, reasons=True),
                     reachable(arm, P, seeds, plan=off, reasons=True), slice(None))


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_the_few_pose_path_settles_most_poses_itself(robot, side) -> None:
    """Without this the tests above would pass with every pose handed to the batched search."""
    arm = load_robot(robot).arm(side)
    poses, _, _ = mixed_targets(arm, 300, np.random.default_rng(29))
    ok, _ = reachable(arm, poses)
    g, searches, small = _setup(arm)
    assert small is not None
    plan = search_plan(arm)
    cols = tuple(sorted({c for sr in searches for c in sr.columns}))
    lib = pose_library(arm, cols, g.d_ee)
    margin = POSITION_TOLERANCE_M + ROTATION_TOLERANCE_RAD * g.d_ee + 1e-3
    state = np.array([small_path.solve_one(small, lib, plan.library_k, p, None, margin, ACCEPT,
                                           POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD,
                                           POLISH_BELOW, True, None)[0]
                      for p in _as_poses(poses).tolist()])
    assert (state == 1).sum() >= 0.85 * ok.sum()  # solved by the seed or a library guess
    assert not (state == 1)[~ok].any()  # (never a pose the batched search calls unreachable)
    assert (state == 0).any() and not (state == 0)[ok].any()


def test_few_pose_validation_is_as_pose_arrays_bit_for_bit_and_errors_alike() -> None:
    rng = np.random.default_rng(41)
    for k in (1, 2, 7, 64):
        P = rng.normal(size=(k, 7))
        P[:, 3:] /= np.linalg.norm(P[:, 3:], axis=1)[:, None]
        P[:, 3:] *= 1.0 + rng.uniform(-9e-4, 9e-4, (k, 1))
        np.testing.assert_array_equal(_bits(_as_poses(P)), _bits(geometry.as_pose_array(P)))
    np.testing.assert_array_equal(_bits(_as_poses(P[0])), _bits(geometry.as_pose_array(P[0])))
    arm = load_robot("pr2").arm("right")
    for bad, text in ((np.array([[0.5, 0.0, 0.8, 0.0, 0.0, 0.0, 2.0]]), "quaternion norm"),
                      (np.array([[np.nan, 0.0, 0.8, 0.0, 0.0, 0.0, 1.0]]), "must be finite"),
                      (np.zeros((1, 6)), "expected shape")):
        with pytest.raises(ValidationError, match=text):
            reachable(arm, bad)
