"""The reachability engine against exhaustive and reference solvers, on mixed targets."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.errors import ValidationError
from robots import fk, load_robot, reachable
from robots.kinematics import Arm, within_limits
from robots.reachability.closed_form import SOLVED, arm_geometry, evaluate, wrist_targets
from robots.reachability.reference import pin_pose_errors, reference_reachable
from robots.reachability.targets import mixed_targets

ARMS = [("pr2", "right"), ("pr2", "left"), ("fetch", "right")]


def _arm(robot: str, side: str) -> Arm:
    return load_robot(robot).arms[side]


def _exhaustive(arm: Arm, poses: np.ndarray, n_roll: int, n_torso: int) -> np.ndarray:
    """Reachable by a dense closed-form sweep over every free value (vectorised, exact)."""
    from pbd_model import geometry

    g = arm_geometry(arm)
    k = g.offset + 2
    rolls = arm.lower[k] + (np.arange(n_roll) + 0.5) / n_roll * (arm.upper[k] - arm.lower[k])
    torsos = (arm.lower[0] + (np.arange(n_torso) + 0.5) / n_torso * (arm.upper[0] - arm.lower[0])
              if g.offset else np.zeros(1))
    w, Rp = wrist_targets(g, geometry.quat_to_matrix(poses[:, 3:]), poses[:, :3])
    found = np.zeros(len(poses), bool)
    for t in torsos:
        for block in np.array_split(np.arange(len(poses)), max(1, len(poses) // 200)):
            ii = np.repeat(block, len(rolls))
            ww = w[ii]
            ww[:, 2] -= t
            _, v = evaluate(g, ww, Rp[ii], np.tile(rolls, len(block)))
            hit = (v <= SOLVED).any(axis=1)
            found[block[np.unique(np.flatnonzero(hit) // len(rolls))]] = True
    return found


def _assert_certified(arm: Arm, poses: np.ndarray, ok: np.ndarray, q: np.ndarray) -> None:
    """Zero false positives: every reported solution checked by Pinocchio's FK and the limits."""
    assert np.isnan(q[~ok]).all()
    assert np.isfinite(q[ok]).all()
    assert within_limits(arm, q[ok], tol=0.0).all()
    cont = np.asarray(arm.continuous)
    assert (np.abs(q[ok][:, cont]) <= np.pi).all()
    perr, rerr = pin_pose_errors(arm, q[ok], poses[ok])
    assert perr.max(initial=0.0) <= 1e-3 and rerr.max(initial=0.0) <= 0.01


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_engine_agrees_with_an_exhaustive_sweep_and_has_no_false_positive(robot, side) -> None:
    arm = _arm(robot, side)
    pr2 = robot == "pr2"
    poses, from_fk, _ = mixed_targets(arm, 3000 if pr2 else 1500, np.random.default_rng(11))
    ok, q = reachable(arm, poses)
    _assert_certified(arm, poses, ok, q)
    truth = _exhaustive(arm, poses, 512 if pr2 else 128, 1 if pr2 else 12)
    truth |= ok  # a certified engine solution is a proof of reachability
    assert ok[from_fk].mean() >= 0.999
    assert (ok == truth).mean() >= 0.999
    assert 0.05 < (~ok).mean() < 0.5  # the mix really has unreachable poses


@pytest.mark.slow
@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_engine_agrees_with_the_multistart_clik_reference(robot, side) -> None:
    arm = _arm(robot, side)
    poses, _, _ = mixed_targets(arm, 150, np.random.default_rng(5))
    ok, q = reachable(arm, poses)
    ref_ok, _ = reference_reachable(arm, poses, np.random.default_rng(6), restarts=10,
                                    dense_roll=512, dense_torso=16)
    _assert_certified(arm, poses, ok, q)
    assert not (ok & ~ref_ok).any() or within_limits(arm, q[ok & ~ref_ok]).all()
    assert (ok == ref_ok).mean() >= 0.99


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_chunking_gives_the_same_answer_as_one_batch(robot, side) -> None:
    arm = _arm(robot, side)
    poses, _, _ = mixed_targets(arm, 700, np.random.default_rng(2))
    ok1, q1 = reachable(arm, poses, chunk=100_000, workers=1)
    ok2, q2 = reachable(arm, poses, chunk=64, workers=2)
    assert (ok1 == ok2).all()
    np.testing.assert_array_equal(q1, q2)


def test_continuous_joints_beyond_one_turn_are_solved_and_reported_wrapped() -> None:
    arm = _arm("pr2", "right")
    rng = np.random.default_rng(4)
    q = rng.uniform(arm.lower, arm.upper, (300, 7))
    q[:, [4, 6]] = rng.uniform(-20.0, 20.0, (300, 2))
    poses = fk(arm, q)
    ok, sol = reachable(arm, poses)
    assert ok.mean() >= 0.995
    _assert_certified(arm, poses, ok, sol)


def test_identical_poses_get_identical_answers() -> None:
    arm = _arm("pr2", "left")
    poses, _, _ = mixed_targets(arm, 200, np.random.default_rng(8))
    doubled = np.concatenate([poses, poses[::-1]])
    ok, q = reachable(arm, doubled)
    assert (ok[:200] == ok[200:][::-1]).all()
    np.testing.assert_array_equal(q[:200], q[200:][::-1])


def test_a_seed_pulls_the_solution_towards_it() -> None:
    arm = _arm("pr2", "right")
    rng = np.random.default_rng(9)
    q = rng.uniform(arm.lower, arm.upper, (400, 7))
    poses = fk(arm, q)
    _, q_free = reachable(arm, poses)
    ok_seed, q_seed = reachable(arm, poses, seeds=q)
    assert ok_seed.all()
    near = np.linalg.norm(np.angle(np.exp(1j * (q_seed - q))), axis=1)
    free = np.linalg.norm(np.angle(np.exp(1j * (q_free - q))), axis=1)
    assert np.median(near) < 1e-6  # the seed itself is a solution, and it is found
    assert np.median(free) > 0.1


def test_bad_input_is_rejected_naming_the_row() -> None:
    arm = _arm("pr2", "right")
    good = fk(arm, np.zeros((3, 7)))
    bad = good.copy()
    bad[1, 6] = 3.0
    with pytest.raises(ValidationError, match="1"):
        reachable(arm, bad)
    nan = good.copy()
    nan[2, 0] = np.nan
    with pytest.raises(ValidationError):
        reachable(arm, nan)
    with pytest.raises(ValidationError, match="seeds"):
        reachable(arm, good, seeds=np.zeros((3, 6)))
    ok, q = reachable(arm, np.zeros((0, 7)))
    assert ok.shape == (0,) and q.shape == (0, 7)


def test_a_pose_just_past_full_extension_is_reachable_within_tolerance() -> None:
    """No exact branch exists 0.5 mm beyond a straight elbow; the tolerance (1 mm) makes it
    reachable, and the engine's final polish finds it (the CLIK reference does too). The elbow
    straightens only within the hard limits (its soft upper limit is -0.15 rad)."""
    arm = load_robot("pr2", limits="hard").arm("right")
    rng = np.random.default_rng(21)
    q = rng.uniform(arm.lower, arm.upper, (200, 7))
    q[:, 3] = 0.0  # elbow straight, at its limit
    poses = fk(arm, q)
    g = arm_geometry(arm)
    # push the target outward along the lift-axis-to-wrist direction by 0.5 mm
    from robots.kinematics import fk_matrices

    R, p = fk_matrices(arm, q)
    w_base = p - g.d_ee * R[:, :, 0]
    c0, s0 = np.cos(q[:, 0]), np.sin(q[:, 0])
    lift = g.p_base_pan + (np.stack([g.a1 * c0, g.a1 * s0, np.full(len(q), g.h)], 1)
                           @ g.R_base_pan.T)
    out = (w_base - lift) / np.linalg.norm(w_base - lift, axis=1)[:, None]
    poses[:, :3] += 0.0005 * out
    ok, sol = reachable(arm, poses)
    _assert_certified(arm, poses, ok, sol)
    assert ok.mean() >= 0.95


@pytest.mark.parametrize(("robot", "side"), ARMS)
def test_the_out_of_reach_bound_never_rejects_a_reachable_pose(robot, side) -> None:
    from pbd_model import geometry
    from robots.reachability.closed_form import out_of_reach

    arm = _arm(robot, side)
    g = arm_geometry(arm)
    q = np.random.default_rng(13).uniform(arm.lower, arm.upper, (20_000, arm.dof))
    poses = fk(arm, q)
    w, _ = wrist_targets(g, geometry.quat_to_matrix(poses[:, 3:]), poses[:, :3])
    torso = (arm.lower[0], arm.upper[0]) if g.offset else None
    assert not out_of_reach(g, w, torso, margin=0.0).any()
    far = w.copy()
    far[:, :2] *= 3.0  # three times as far from the pan axis: beyond a2 + a3 + a1
    assert out_of_reach(g, far, torso, margin=0.0)[np.hypot(w[:, 0], w[:, 1]) > 0.5].all()
