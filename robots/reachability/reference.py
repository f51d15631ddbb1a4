"""The reference solver (tests and benchmarks only) and the naive per-pose loop it is compared to.

`reference_reachable` decides each pose on its own, by two independent methods, and says
reachable if either finds a solution (each certified by Pinocchio's own FK and the limits):
1. multi-start CLIK in Pinocchio (`clik`): damped least squares on the SE(3) log error with the
   frame Jacobian, limited joints clamped, from `restarts` random starts;
2. for poses CLIK does not solve, an exhaustive dense sweep of the closed form over the free
   values (`dense_roll` x `dense_torso` values): exact for every sampled value.
`naive_reachable` is the loop a user would write: per pose, CLIK from a mid-range start and then
a few random restarts.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from pbd_model import geometry
from robots.kinematics import ArmChain, pin_model, to_pin_configuration, within_limits
from robots.reachability.closed_form import SOLVED, arm_geometry, evaluate, wrist_targets
from robots.reachability.engine import POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD

__all__ = ["clik", "naive_reachable", "pin_pose_errors", "reference_reachable"]

FloatArray = NDArray[np.float64]
_DAMPING: Final = 1e-4
_STEP: Final = 1.0
_CONVERGED: Final = 1e-8  # |log6 error| at which CLIK stops


def _from_pin(arm: ArmChain, x: FloatArray) -> FloatArray:
    """Pinocchio configuration -> joint values (angles for continuous joints)."""
    out, i = [], 0
    for cont in arm.continuous:
        if cont:
            out.append(np.arctan2(x[i + 1], x[i]))
            i += 2
        else:
            out.append(x[i])
            i += 1
    return np.array(out)


def pin_pose_errors(arm: ArmChain, q: ArrayLike, poses: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Position [m] and rotation [rad] errors of Pinocchio's FK of q (N, dof) against poses."""
    model, fid, T_ub = pin_model(arm)
    data = model.createData()
    Q = to_pin_configuration(arm, q)
    P = geometry.as_pose_array(poses)
    perr = np.empty(len(P))
    rerr = np.empty(len(P))
    for i, x in enumerate(Q):
        pin.framesForwardKinematics(model, data, x)
        T = T_ub.inverse() * data.oMf[fid]
        perr[i] = np.linalg.norm(T.translation - P[i, :3])
        Rt = geometry.quat_to_matrix(P[i, 3:])
        rerr[i] = np.linalg.norm(pin.log3(Rt.T @ T.rotation))
    return perr, rerr


def clik(arm: ArmChain, pose: ArrayLike, starts: FloatArray, iterations: int = 100
         ) -> FloatArray | None:
    """Pinocchio CLIK towards one pose (7,) from each start (S, dof) in turn.

    Returns:
        The first solution (dof,) within limits whose FK is within tolerance, or None.
    """
    model, fid, T_ub = pin_model(arm)
    data = model.createData()
    P = np.asarray(pose, dtype=np.float64)
    T_target = T_ub * pin.SE3(geometry.quat_to_matrix(P[3:]), P[:3])
    lim = [model.idx_qs[j + 1] for j, c in enumerate(arm.continuous) if not c]
    lo = model.lowerPositionLimit[lim]
    hi = model.upperPositionLimit[lim]
    eye6 = np.eye(6)
    for x in to_pin_configuration(arm, starts):
        for _ in range(iterations):
            pin.framesForwardKinematics(model, data, x)
            err = pin.log6(T_target.actInv(data.oMf[fid])).vector
            if err @ err < _CONVERGED**2:
                break
            J = pin.computeFrameJacobian(model, data, x, fid, pin.LOCAL)
            dv = -J.T @ np.linalg.solve(J @ J.T + _DAMPING * eye6, err)
            x = pin.integrate(model, x, _STEP * dv)
            x[lim] = np.clip(x[lim], lo, hi)
        pin.framesForwardKinematics(model, data, x)
        T = data.oMf[fid]
        perr = np.linalg.norm(T.translation - T_target.translation)
        rerr = np.linalg.norm(pin.log3(T_target.rotation.T @ T.rotation))
        q = _from_pin(arm, x)
        if (perr <= POSITION_TOLERANCE_M and rerr <= ROTATION_TOLERANCE_RAD
                and within_limits(arm, q[None], tol=0.0)[0]):
            return q
    return None


def _random_starts(arm: ArmChain, rng: np.random.Generator, n: int) -> FloatArray:
    return rng.uniform(arm.lower, arm.upper, (n, arm.dof))


def _dense(arm: ArmChain, pose: FloatArray, dense_roll: int, dense_torso: int) -> FloatArray | None:
    g = arm_geometry(arm)
    k = g.offset + 2
    rolls = arm.lower[k] + (np.arange(dense_roll) + 0.5) / dense_roll * (arm.upper[k] - arm.lower[k])
    if g.offset:
        torsos = arm.lower[0] + (np.arange(dense_torso) + 0.5) / dense_torso * (
            arm.upper[0] - arm.lower[0])
    else:
        torsos = np.zeros(1)
    R = geometry.quat_to_matrix(pose[None, 3:])
    w, Rp = wrist_targets(g, R, pose[None, :3])
    for t in torsos:
        ww = np.repeat(w, len(rolls), axis=0)
        ww[:, 2] -= t
        q, v = evaluate(g, ww, np.repeat(Rp, len(rolls), axis=0), rolls)
        hit = np.argwhere(v <= SOLVED)
        if hit.size:
            qa = q[hit[0, 0], hit[0, 1]]
            return np.r_[t, qa] if g.offset else qa
    return None


def reference_reachable(arm: ArmChain, poses: ArrayLike, rng: np.random.Generator, *,
                        restarts: int = 20, iterations: int = 100, dense_roll: int = 2048,
                        dense_torso: int = 48) -> tuple[NDArray[np.bool_], FloatArray]:
    """Per-pose reference: multi-start CLIK, then (if CLIK fails) the dense closed-form sweep.

    Every reported solution is certified by Pinocchio's FK (<= 1 mm, <= 0.01 rad) and the limits.
    Slow by design (a Python loop over poses); for tests and benchmarks.
    """
    P = geometry.as_pose_array(poses)
    ok = np.zeros(len(P), bool)
    q = np.full((len(P), arm.dof), np.nan)
    for i, pose in enumerate(P):
        sol = clik(arm, pose, _random_starts(arm, rng, restarts), iterations)
        if sol is None:
            sol = _dense(arm, pose, dense_roll, dense_torso)
        if sol is not None:
            perr, rerr = pin_pose_errors(arm, sol[None], pose[None])
            if (perr[0] <= POSITION_TOLERANCE_M and rerr[0] <= ROTATION_TOLERANCE_RAD
                    and within_limits(arm, sol[None], tol=0.0)[0]):
                ok[i], q[i] = True, sol
    return ok, q


def naive_reachable(arm: ArmChain, poses: ArrayLike, rng: np.random.Generator, *,
                    restarts: int = 5, iterations: int = 100
                    ) -> tuple[NDArray[np.bool_], FloatArray]:
    """The per-pose Pinocchio loop a user would write: CLIK from the middle of the joint ranges,
    then up to `restarts` random starts."""
    P = geometry.as_pose_array(poses)
    mid = 0.5 * (arm.lower + arm.upper)
    ok = np.zeros(len(P), bool)
    q = np.full((len(P), arm.dof), np.nan)
    for i, pose in enumerate(P):
        starts = np.vstack([mid, _random_starts(arm, rng, restarts)])
        sol = clik(arm, pose, starts, iterations)
        if sol is not None:
            ok[i], q[i] = True, sol
    return ok, q
