"""The engine's path for a few poses (the web's crowd edit: one or a few new poses per call).

The batched search (`engine`) costs numpy's fixed per-call price (~1.5-8 us a call here) on
arrays of one row: ~4.5 ms of CPU for one reachable pose, ~600 numpy calls. Most single poses
are settled by the first steps of that search: the seed's free values and the pose library's
guesses (one closed-form evaluation each; ~9 in 10 reachable poses), or the reach test (a wrist
centre no pan, torso and elbow can place). This module runs exactly those steps on Python
floats: the same closed form (`closed_form.evaluate` / `evaluate_pan`) written per branch, the
same candidate order and the same FK and limit check, so a pose it solves gets the same joints
as the batched search would give it. What it cannot settle (a pose the guesses leave unsolved,
which needs the grid search, the polish and perhaps a joint-limit reason) it returns as
undecided, and the engine solves those in its batched search (the search is per pose: a pose's
answer does not depend on the other poses of the batch).

Exactness: +, -, *, /, sqrt, sin and cos are the same in Python's `math` and numpy (IEEE
arithmetic; numpy's float64 sin/cos are libm's); np.maximum / np.minimum / np.clip keep numpy's
tie rules (`_max`, `_min`, `_clip`); atan2, arcsin and hypot differ in the last bit between libm
and numpy's SIMD loops, so they are numpy calls, batched per evaluation (a length-1 call gives
the same bits as a long array). `tests/robots/test_small_path.py` checks the joints bit for bit
against the batched search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Final

import numpy as np

from robots.kinematics import LIMIT_TOLERANCE, ArmChain
from robots.reachability.closed_form import (
    POSITION_SCALE,
    SOLVED,
    ArmGeometry,
    _signs,
    elbow_reach,
)
from robots.reachability.library import VOXEL_M, PoseLibrary

__all__ = ["SmallArm", "small_arm", "solve_one"]

_TWO_PI: Final = 2.0 * np.pi
_FOUR_PI: Final = 2.0 * _TWO_PI
_PI: Final = float(np.pi)
_SINGULAR: Final = 1e-9  # as closed_form._SINGULAR
_atan2 = np.arctan2
_hypot = np.hypot
_arcsin = np.arcsin
_arccos = np.arccos


def _max(a: float, b: float) -> float:
    """np.maximum(a, b) for non-NaN floats (x86 max: b unless a > b)."""
    return a if a > b else b


def _min(a: float, b: float) -> float:
    """np.minimum(a, b) for non-NaN floats (b unless a < b)."""
    return a if a < b else b


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip(x, lo, hi) for non-NaN floats (x kept on ties)."""
    t = lo if lo > x else x
    return hi if hi < t else t


@dataclass(frozen=True, slots=True, eq=False)
class SmallArm:
    """An arm's numbers as Python floats, for `solve_one` (see `small_arm`)."""

    g: ArmGeometry
    dof: int
    offset: int
    a1: float
    h: float
    a2: float
    a3: float
    d_ee: float
    p_pan: tuple[float, float, float]
    lo7: tuple[float, ...]  # the 7 arm joints' limits (torso excluded)
    hi7: tuple[float, ...]
    cont7: tuple[bool, ...]
    wrap7: tuple[tuple[bool, float, float, float], ...]  # (continuous, lo, hi, lo + 2 pi)
    signs3: tuple[float, ...]
    signs5: tuple[float, ...]
    reach: tuple[float, float]  # elbow_reach (the arm's limits)
    reach_hard: tuple[float, float]  # elbow_reach (hard limits)
    torso: tuple[float, float] | None
    torso_hard: tuple[float, float] | None
    # FK: per joint (kind letter, axis, the placement's non-zero translations (axis, metres)),
    # then the end effector's placement; the limited joints' (column, lower, upper)
    fk_steps: tuple[tuple[str, int, tuple[tuple[int, float], ...]], ...]
    limits_fk: tuple[tuple[int, float, float], ...]
    # searches: (name, lo, hi, columns) of roll and pan, as in engine._searches
    searches: tuple[tuple[str, tuple[float, ...], tuple[float, ...], tuple[int, ...]], ...]


def small_arm(arm: ArmChain, g: ArmGeometry, searches: tuple) -> SmallArm | None:
    """The floats of `arm`, or None where this path does not apply (a rotated placement, which
    the batched FK multiplies by einsum, or a pan frame rotated in the base)."""
    eye = np.eye(3)
    if not all((T[:3, :3] == eye).all() for T in [*arm.placements, arm.ee_placement]):
        return None
    if not (g.R_base_pan == eye).all():
        return None
    off = g.offset
    lim7 = slice(off, off + 7)
    g_hard = replace(g, lower=arm.hard_lower[lim7].copy(), upper=arm.hard_upper[lim7].copy())
    axis = {"x": 0, "y": 1, "z": 2}
    return SmallArm(
        g=g, dof=arm.dof, offset=off, a1=g.a1, h=g.h, a2=g.a2, a3=g.a3, d_ee=g.d_ee,
        p_pan=(float(g.p_base_pan[0]), float(g.p_base_pan[1]), float(g.p_base_pan[2])),
        lo7=tuple(float(v) for v in g.lower), hi7=tuple(float(v) for v in g.upper),
        cont7=tuple(bool(c) for c in g.continuous),
        wrap7=tuple((bool(c), float(lo), float(hi), float(lo + _TWO_PI))
                    for c, lo, hi in zip(g.continuous, g.lower, g.upper, strict=True)),
        signs3=_signs(g, 3), signs5=_signs(g, 5),
        reach=elbow_reach(g), reach_hard=elbow_reach(g_hard),
        torso=(float(arm.lower[0]), float(arm.upper[0])) if off else None,
        torso_hard=(float(arm.hard_lower[0]), float(arm.hard_upper[0])) if off else None,
        fk_steps=tuple((k, ax, tuple((b, float(T[b, 3])) for b in range(3) if T[b, 3] != 0.0))
                       for k, ax, T in [*((k[0], axis[k[1]], T) for k, T in
                                          zip(arm.kinds, arm.placements, strict=True)),
                                        ("ee", 0, arm.ee_placement)]),
        limits_fk=tuple((j, float(arm.lower[j]), float(arm.upper[j])) for j in range(arm.dof)
                        if not arm.continuous[j]),
        searches=tuple((s.name, tuple(float(v) for v in s.lo), tuple(float(v) for v in s.hi),
                        s.columns) for s in searches),
    )


def _wrap(a: SmallArm, k: int, q: float) -> tuple[float, float]:
    """closed_form._wrap_to_limits of one angle (its operations, in its order)."""
    cont, lo, hi, lo_turn = a.wrap7[k]
    if cont:
        x = q + _PI
    else:
        x = q - lo
        x += LIMIT_TOLERANCE
    # _mod_2pi
    if x >= -_TWO_PI and x < _FOUR_PI:
        rep = (_TWO_PI + x) if x < 0.0 else ((-_TWO_PI + x) if x >= _TWO_PI else 0.0 + x)
    else:
        rep = x % _TWO_PI
    if cont:
        return rep - _PI, 0.0
    rep += lo
    rep -= LIMIT_TOLERANCE
    over = rep - hi
    if over <= LIMIT_TOLERANCE:
        viol = 0.0
    else:
        under = lo_turn - rep
        viol = over if over < under else under
    t = lo if lo > rep else rep
    return (hi if hi < t else t), viol


def _difference(ax: float, ay: float, bx: float, by: float) -> tuple[float, float]:
    n = _max(math.sqrt((ax * ax + ay * ay) * (bx * bx + by * by)), 1e-300)
    return (ax * bx + ay * by) / n, (ay * bx - ax * by) / n


Branch = tuple[list[float], float]  # the 7 arm joints (NaN wrist where pruned), violation


def _wrists(a: SmallArm, R: tuple[float, ...], arms: list[tuple[tuple, tuple, float]],
            prune: float) -> list[Branch]:
    """closed_form._Branches.add of every shoulder/elbow solution in `arms` (trig, q_arm,
    v_arm), in order: one branch per allowed sign of q5 each, the wrist's atan2 in one call."""
    signs5 = a.signs5
    out: list[Branch] = []
    ys: list[float] = []
    xs: list[float] = []
    pend: list[tuple[int, bool, float, float, float, float, float]] = []
    for trig, q_arm, v_arm in arms:
        if not v_arm <= prune:
            nan = math.nan
            for _ in signs5:
                out.append(([q_arm[0], q_arm[1], q_arm[2], q_arm[3], nan, nan, nan], v_arm))
            continue
        c0, s0, c1, s1, c2, s2, c3, s3 = trig
        xx, xy, xz = c3 * c1 - s3 * s1 * c2, s3 * s2, -c3 * s1 - s3 * c1 * c2
        yx, yy, yz = s1 * s2, c2, c1 * s2
        zx, zy, zz = s3 * c1 + c3 * s1 * c2, -c3 * s2, -s3 * s1 + c3 * c1 * c2
        u0 = (c0 * xx - s0 * xy, s0 * xx + c0 * xy, xz)
        u1 = (c0 * yx - s0 * yy, s0 * yx + c0 * yy, yz)
        u2 = (c0 * zx - s0 * zy, s0 * zx + c0 * zy, zz)
        # R is row-major: R[3 a + b]
        m00 = u0[0] * R[0] + u0[1] * R[3] + u0[2] * R[6]
        m10 = u1[0] * R[0] + u1[1] * R[3] + u1[2] * R[6]
        m20 = u2[0] * R[0] + u2[1] * R[3] + u2[2] * R[6]
        m01 = u0[0] * R[1] + u0[1] * R[4] + u0[2] * R[7]
        m02 = u0[0] * R[2] + u0[1] * R[5] + u0[2] * R[8]
        c5 = _clip(m00, -1.0, 1.0)
        sn5 = math.sqrt(_max(0.0, 1.0 - c5 * c5))
        for sg5 in signs5:
            s5 = sg5 * sn5
            singular = abs(s5) < _SINGULAR
            safe = 1.0 if singular else s5
            ys += (s5, m10 / safe, m01 / safe)
            xs += (c5, -m20 / safe, m02 / safe)
            if singular:  # q6 from (M21, M11)
                m21 = u2[0] * R[1] + u2[1] * R[4] + u2[2] * R[7]
                m11 = u1[0] * R[1] + u1[1] * R[4] + u1[2] * R[7]
                ys.append(m21)
                xs.append(m11)
            pend.append((len(out), singular, q_arm[0], q_arm[1], q_arm[2], q_arm[3], v_arm))
            out.append(([], 0.0))
    if not pend:
        return out
    t = _atan2(ys, xs).tolist()
    i = 0
    for slot, singular, q0, q1, q2, q3, v_arm in pend:
        q5r, q4r, q6r = t[i], t[i + 1], t[i + 2]
        i += 3
        if singular:
            q4r, q6r = 0.0, t[i]
            i += 1
        q5, v5 = _wrap(a, 5, q5r)
        q4, v4 = _wrap(a, 4, q4r)
        q6, v6 = _wrap(a, 6, q6r)
        out[slot] = ([q0, q1, q2, q3, q4, q5, q6], _max(_max(v_arm, v5), _max(v4, v6)))
    return out


def _evaluate_roll(a: SmallArm, w: tuple[float, float, float], R: tuple[float, ...], q2: float,
                   prune: float) -> list[Branch]:
    """closed_form.evaluate of one (wrist centre, rotation, roll)."""
    a1, a2, a3 = a.a1, a.a2, a.a3
    wx, wy, wz = w
    rho2 = _max(wx * wx + wy * wy, 1e-18)
    s2 = math.sin(q2)
    c2 = math.cos(q2)
    B0 = (rho2 + wz * wz + a1 * a1 - a2 * a2 - a3 * a3) / (2.0 * a1)
    B1 = -a2 * a3 / a1
    k2 = (s2 * a3) * (s2 * a3)
    A = B1 * B1 - k2
    Bq = 2.0 * B0 * B1
    C = B0 * B0 - rho2 + k2
    sq = math.sqrt(_max(Bq * Bq - 4.0 * A * C, 0.0))
    rho = math.sqrt(rho2)
    combos = []
    ys: list[float] = []
    xs: list[float] = []
    for root in (1.0, -1.0):
        c3 = _clip((-Bq + root * sq) / (2.0 * A), -1.0, 1.0)
        r = B0 + B1 * c3
        sn3 = math.sqrt(_max(0.0, 1.0 - c3 * c3))
        for sg3 in a.signs3:
            s3 = sg3 * sn3
            py = s2 * a3 * s3
            x0, y0 = r * wx + py * wy, r * wy - py * wx
            ax, ay, bx, by = a2 + a3 * c3, -c2 * a3 * s3, r - a1, wz
            ys += (s3, y0, ay, by)
            xs += (c3, x0, ax, bx)
            combos.append((c3, s3, r, py, x0, y0, ax, ay, bx, by))
    t = _atan2(ys, xs).tolist()
    n0s = _hypot([c[4] for c in combos], [c[5] for c in combos]).tolist()
    arms = []
    for i, (c3, s3, r, py, x0, y0, ax, ay, bx, by) in enumerate(combos):
        miss = abs(math.sqrt(r * r + py * py) - rho) / POSITION_SCALE
        q3, v3 = _wrap(a, 3, t[4 * i])
        q0, v0 = _wrap(a, 0, t[4 * i + 1])
        q1, v1 = _wrap(a, 1, t[4 * i + 2] - t[4 * i + 3])
        v_arm = _max(_max(miss, v0), _max(v1, v3))
        n0 = _max(n0s[i], 1e-300)
        c1, s1 = _difference(ax, ay, bx, by)
        arms.append(((x0 / n0, y0 / n0, c1, s1, c2, s2, c3, s3), (q0, q1, q2, q3), v_arm))
    return _wrists(a, R, arms, prune)


def _evaluate_pan(a: SmallArm, w: tuple[float, float, float], R: tuple[float, ...], q0: float,
                  prune: float) -> list[Branch]:
    """closed_form.evaluate_pan of one (wrist centre, rotation, pan)."""
    a1, a2, a3 = a.a1, a.a2, a.a3
    wx, wy, wz = w
    c0, s0 = math.cos(q0), math.sin(q0)
    px = c0 * wx + s0 * wy - a1
    py = -s0 * wx + c0 * wy
    d = math.sqrt(px * px + py * py + wz * wz)
    d_in = _clip(d, abs(a2 - a3), a2 + a3)
    miss_d = abs(d - d_in) / POSITION_SCALE
    c3 = _clip((d_in * d_in - a2 * a2 - a3 * a3) / (2.0 * a2 * a3), -1.0, 1.0)
    sn3 = math.sqrt(_max(0.0, 1.0 - c3 * c3))
    q0w, v0 = _wrap(a, 0, q0)
    vx = a2 + a3 * c3
    per3 = []
    ys: list[float] = []
    xs: list[float] = []
    s2s: list[float] = []
    for sg3 in a.signs3:
        s3 = sg3 * sn3
        den = a3 * s3
        safe = 1e-12 if abs(den) < 1e-12 else den
        s2_raw = py / safe
        s2 = _clip(s2_raw, -1.0, 1.0)
        miss = _max(miss_d, _max(abs(s2_raw) - 1.0, 0.0) * abs(den) / POSITION_SCALE)
        cn2 = math.sqrt(_max(0.0, 1.0 - s2 * s2))
        vz = -a3 * s3
        ays = (cn2 * vz, -cn2 * vz)
        ys += (s3, ays[0], wz, ays[1], wz)
        xs += (c3, vx, px, vx, px)
        s2s.append(s2)
        per3.append((s3, s2, miss, cn2, ays))
    t = _atan2(ys, xs).tolist()
    asins = _arcsin(s2s).tolist()
    arms = []
    for i, (s3, s2, miss, cn2, ays) in enumerate(per3):
        q3, v3 = _wrap(a, 3, t[5 * i])
        a_s2 = asins[i]
        for j, (q2_raw, c2) in enumerate(((a_s2, cn2), (np.pi - a_s2, -cn2))):
            q2, v2 = _wrap(a, 2, q2_raw)
            ay = ays[j]
            q1, v1 = _wrap(a, 1, t[5 * i + 1 + 2 * j] - t[5 * i + 2 + 2 * j])
            v_arm = _max(_max(miss, _max(v0, v1)), _max(v2, v3))
            c1, s1 = _difference(vx, ay, px, wz)
            arms.append(((c0, s0, c1, s1, c2, s2, c3, s3), (q0w, q1, q2, q3), v_arm))
    return _wrists(a, R, arms, prune)


def _reach_gap(a: SmallArm, w: tuple[float, float, float], hard: bool) -> float:
    """closed_form.reach_gap of one wrist centre (the arm's limits, or the hard ones)."""
    rho = float(_hypot(w[0], w[1]))
    torso = a.torso_hard if hard else a.torso
    if torso is None:
        dz_min = dz_max = abs(w[2])
    else:
        t_lo, t_hi = torso
        dz_min = abs(w[2] - _clip(w[2], t_lo, t_hi))
        dz_max = _max(abs(w[2] - t_lo), abs(w[2] - t_hi))
    d = _hypot([rho - a.a1, rho + a.a1], [dz_min, dz_max]).tolist()
    r_lo, r_hi = a.reach_hard if hard else a.reach
    return _max(d[0] - r_hi, r_lo - d[1])


def _fk_ok(a: SmallArm, q: list[float], R_t: tuple[float, ...], p_t: tuple[float, ...],
           pos_tol: float, rot_tol: float) -> bool:
    """engine.pose_errors within the tolerances and within_limits(tol=0) of one configuration
    (kinematics.fk_matrices' arithmetic, in its order; R held by columns x, y, z)."""
    for j, lo, hi in a.limits_fk:
        if not (lo <= q[j] <= hi):  # also False for NaN
            return False
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0 = p1 = p2 = 0.0
    for j, (kind, ax, nz) in enumerate(a.fk_steps):
        if nz:  # place(): p += sum(column b * t_b over the non-zero t_b), from 0
            s0 = s1 = s2 = 0
            cols = ((x0, x1, x2), (y0, y1, y2), (z0, z1, z2))
            for b, tb in nz:
                cb = cols[b]
                s0 = s0 + cb[0] * tb
                s1 = s1 + cb[1] * tb
                s2 = s2 + cb[2] * tb
            p0 += s0
            p1 += s1
            p2 += s2
        if j == a.dof:  # the end effector's placement
            break
        qj = q[j]
        if kind == "r":
            c, s = math.cos(qj), math.sin(qj)
            if ax == 0:  # columns i = y, k = z
                y0, y1, y2, z0, z1, z2 = (c * y0 + s * z0, c * y1 + s * z1, c * y2 + s * z2,
                                          c * z0 - s * y0, c * z1 - s * y1, c * z2 - s * y2)
            elif ax == 1:  # i = z, k = x
                z0, z1, z2, x0, x1, x2 = (c * z0 + s * x0, c * z1 + s * x1, c * z2 + s * x2,
                                          c * x0 - s * z0, c * x1 - s * z1, c * x2 - s * z2)
            else:  # i = x, k = y
                x0, x1, x2, y0, y1, y2 = (c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2,
                                          c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2)
        else:
            col = ((x0, x1, x2), (y0, y1, y2), (z0, z1, z2))[ax]
            p0 += col[0] * qj
            p1 += col[1] * qj
            p2 += col[2] * qj
    dx, dy, dz = p0 - p_t[0], p1 - p_t[1], p2 - p_t[2]
    if not math.sqrt(dx * dx + dy * dy + dz * dz) <= pos_tol:
        return False
    # trace(R^T R_t), R[r, b] = column b's r
    tr = (x0 * R_t[0] + y0 * R_t[1] + z0 * R_t[2] + x1 * R_t[3] + y1 * R_t[4] + z1 * R_t[5]
          + x2 * R_t[6] + y2 * R_t[7] + z2 * R_t[8])
    return float(_arccos(_clip((tr - 1.0) * 0.5, -1.0, 1.0))) <= rot_tol


def _quat_to_matrix(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """geometry.quat_to_matrix of one quaternion, row-major."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy))


Guessed = tuple[float, float, "list[float] | None"]  # best, closest miss's violation and q


def solve_one(a: SmallArm, lib: PoseLibrary | None, library_k: int, pose: list[float],
              seed: list[float] | None, margin: float, accept: float,
              pos_tol: float, rot_tol: float, polish_below: float, reasons: bool,
              distance) -> tuple[int, list[float] | None, float, Guessed]:
    """One validated pose (7 floats) through the seed, the library and the reach test.

    Returns (state, q, reach_m, guessed): state 1 solved (q the joints), 0 unreachable and
    settled (outside the reach shell; with `reasons`, reach_m > 0 the hard-limit gap), -1
    undecided: the batched search must go on from `guessed`, what the engine's chunk state holds
    after these steps (the smallest violation seen, and the closest miss below `polish_below`
    with its q: `_Chunk.best`, `closest_v`, `closest_q`). `distance(q_rows, seed)` gives
    engine._wrapped_distance of candidate rows to the seed (the seed phase's order among
    several candidates).
    """
    inf = math.inf
    R = _quat_to_matrix(pose[3], pose[4], pose[5], pose[6])
    p_t = (pose[0], pose[1], pose[2])
    d_ee = a.d_ee
    pw = (p_t[0] - d_ee * R[0], p_t[1] - d_ee * R[3], p_t[2] - d_ee * R[6])
    w = (pw[0] - a.p_pan[0], pw[1] - a.p_pan[1], pw[2] - a.p_pan[2] - a.h)
    if _reach_gap(a, w, hard=False) > margin:  # not live: never searched
        if not reasons:
            return 0, None, math.nan, (inf, inf, None)
        gap = _reach_gap(a, w, hard=True)
        return (0 if gap > 0.0 else -1), None, (gap if gap > 0.0 else math.nan), (inf, inf, None)
    off = a.offset
    prune = SOLVED  # _evaluate's max(threshold 0, SOLVED) outside the grids
    state = [inf, inf, None]  # as _Chunk's best, closest_v, closest_q

    def branches(search: int, centre: list[float]) -> tuple[list[Branch], list[float], float]:
        """The branches, and the first least one's q and violation (np.argmin), kept as
        _Chunk._evaluate keeps them (np.minimum.at of best; _keep_closest)."""
        ww = (w[0], w[1], w[2] - centre[0]) if off else w
        fn = _evaluate_roll if search == 0 else _evaluate_pan
        bs = fn(a, ww, R, centre[-1], prune)
        b = min(range(len(bs)), key=lambda i: bs[i][1])
        q7, v = bs[b]
        best = state[0]
        state[0] = best if best < v else v
        if SOLVED < v < polish_below and math.isfinite(q7[4]) and v < state[1]:
            state[1], state[2] = v, full(centre, q7)
        return bs, q7, v

    def full(centre: list[float], q7: list[float]) -> list[float]:
        return [centre[0], *q7] if off else q7

    if seed is not None and all(math.isfinite(v) for v in seed):
        for si, (_, lo, hi, cols) in enumerate(a.searches):
            centre = [_clip(seed[c], lo[d], hi[d]) for d, c in enumerate(cols)]
            cands = [(v > SOLVED, full(centre, q7)) for q7, v in branches(si, centre)[0]
                     if v <= accept]
            if len(cands) > 1:  # exact before approximate, then nearest the seed (stable)
                d = distance([q for _, q in cands], seed)
                order = sorted(range(len(cands)), key=lambda i: (cands[i][0], d[i]))
                cands = [cands[i] for i in order]
            for _, q in cands:
                if _fk_ok(a, q, R, p_t, pos_tol, rot_tol):
                    return 1, q, math.nan, (inf, inf, None)
    if lib is not None and library_k:
        k = min(library_k, lib.table.shape[0])
        shape = lib.table.shape[1:]
        ijk = [math.floor((pw[i] - float(lib.origin[i])) / VOXEL_M) for i in range(3)]
        inside = all(0 <= ijk[i] < shape[i] for i in range(3))
        ijk = [min(max(ijk[i], 0), shape[i] - 1) for i in range(3)]
        columns = sorted({c for _, _, _, cols in a.searches for c in cols})
        for j in range(k):
            entry = int(lib.table[j, ijk[0], ijk[1], ijk[2]])
            if not (inside and entry >= 0):
                continue  # NaN guess: neither search evaluates it
            free = lib.free[entry].tolist()
            for si, (_, _, _, cols) in enumerate(a.searches):
                centre = [free[columns.index(c)] for c in cols]
                if not all(math.isfinite(v) for v in centre):
                    continue
                _, q7, v = branches(si, centre)
                if v <= accept and _fk_ok(a, full(centre, q7), R, p_t, pos_tol, rot_tol):
                    return 1, full(centre, q7), math.nan, (inf, inf, None)
    return -1, None, math.nan, (state[0], state[1], state[2])
