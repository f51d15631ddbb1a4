"""Closed-form inverse kinematics of a 7-DoF arm with the PR2 layout, for a given redundant value.

The layout (PR2 arms, and the Fetch arm, whose prismatic torso moves along the pan axis):
shoulder pan (z), shoulder lift (y) offset from the pan axis by `a1` (and by `h` along it),
upper-arm roll (x) about the upper arm, elbow flex (y) at distance `a2` from the lift axis,
forearm roll (x), wrist flex (y) at distance `a3` from the elbow, wrist roll (x). The last three
axes meet at the wrist centre; the end effector sits `d_ee` along the wrist-roll x axis.

`evaluate`: the upper-arm roll q2 is the free value (as in ROS's pr2_arm_kinematics, whose
geometry this follows: Chitta's pr2_arm_ik). The wrist-centre position w (pan frame, the lift's
z offset removed) then decouples:
- its projection r = w . (cos q0, sin q0, 0) is linear in cos q3: 2 a1 r = |w|^2 + a1^2 - a2^2
  - a3^2 - 2 a2 a3 cos q3, and its orthogonal part is a3 sin q2 sin q3, so r^2 + (a3 sin q2
  sin q3)^2 = wx^2 + wy^2 is a quadratic in cos q3 (two roots, and the signs of q3 the elbow's
  limits allow);
- q0 follows from (r, a3 sin q2 sin q3) by a 2x2 solve, and q1 from one atan2;
- the wrist angles are the X-Y-X Euler angles of R_03^T R_target (the signs of q5 allowed).
`evaluate_pan`: the shoulder pan is the free value instead (better conditioned where the wrist
centre is near the pan axis). Both return every branch with its joint-limit violation (0 for a
solution within limits), so a search can tell near misses from hopeless values.
Derivation and vectorisation are this project's own (numpy over all pairs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pbd_model.errors import PbdError
from robots.kinematics import LIMIT_TOLERANCE, ArmChain

__all__ = [
    "POSITION_SCALE",
    "SOLVED",
    "ArmGeometry",
    "NotThisLayout",
    "arm_geometry",
    "elbow_reach",
    "evaluate",
    "evaluate_pan",
    "n_branches",
    "out_of_reach",
    "reach_gap",
    "wrist_targets",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
_LAYOUT: Final = ("rz", "ry", "rx", "ry", "rx", "ry", "rx")
_TWO_PI: Final = 2.0 * np.pi
_SINGULAR: Final = 1e-9  # [-] |sin q5| below which the wrist is singular (q4 + q6 alone matters)


class NotThisLayout(PbdError):
    """The arm's chain does not have the layout the closed form assumes."""


@dataclass(frozen=True, slots=True)
class ArmGeometry:
    """The numbers of the closed form, read from an `ArmChain`'s chain.

    Attributes:
        R_base_pan, p_base_pan: pan joint frame in the base (torso at 0 when it is variable).
        a1, h: shoulder lift offset from the pan axis, and along it [m].
        a2: lift axis to elbow axis [m]; a3: elbow axis to wrist centre [m].
        d_ee: wrist centre to end-effector origin along the wrist-roll x axis [m].
        offset: column of the shoulder pan in q (1 when the torso is joint 0, else 0).
        lower, upper, continuous: limits of the 7 arm joints (torso excluded).
    """

    R_base_pan: FloatArray
    p_base_pan: FloatArray
    a1: float
    h: float
    a2: float
    a3: float
    d_ee: float
    offset: int
    lower: FloatArray
    upper: FloatArray
    continuous: NDArray[np.bool_]


def arm_geometry(arm: ArmChain) -> ArmGeometry:
    """Read the closed form's numbers from `arm`, checking every assumption it makes.

    Raises:
        NotThisLayout: the chain is not pan-lift-roll-elbow-roll-flex-roll with pure offsets
            along the arm (and, with a torso joint, a torso moving along the pan axis).
    """
    kinds = arm.kinds
    off = 1 if kinds[0] == "pz" else 0
    if tuple(kinds[off:]) != _LAYOUT or len(kinds) != 7 + off:
        raise NotThisLayout(f"{arm.robot} {arm.name}: joint kinds {kinds}, expected {_LAYOUT}")
    P = arm.placements
    T_base_pan = P[0] @ P[1] if off else P[0]
    R_bp = T_base_pan[:3, :3]
    if off and not np.allclose(R_bp.T @ P[0][:3, 2], [0.0, 0.0, 1.0], atol=1e-12):
        raise NotThisLayout(f"{arm.robot}: the torso does not move along the shoulder pan axis")
    eye = np.eye(3)
    rest = [P[off + k] for k in range(1, 7)] + [arm.ee_placement]
    for k, T in enumerate(rest):
        if not np.allclose(T[:3, :3], eye, atol=1e-12):
            raise NotThisLayout(f"{arm.robot}: joint {off + k + 1} placement is rotated")
        if k > 0 and not np.allclose(T[1:3, 3], 0.0, atol=1e-12):
            raise NotThisLayout(f"{arm.robot}: joint {off + k + 1} offset is not along the arm")
    t = [T[:3, 3] for T in rest]
    if abs(t[0][1]) > 1e-12:
        raise NotThisLayout(f"{arm.robot}: shoulder lift offset has a y component")
    lim = slice(off, off + 7)
    return ArmGeometry(
        R_base_pan=R_bp.copy(), p_base_pan=T_base_pan[:3, 3].copy(),
        a1=float(t[0][0]), h=float(t[0][2]), a2=float(t[1][0] + t[2][0]),
        a3=float(t[3][0] + t[4][0]), d_ee=float(t[5][0] + t[6][0]), offset=off,
        lower=arm.lower[lim].copy(), upper=arm.upper[lim].copy(),
        continuous=np.asarray(arm.continuous[lim]),
    )


def wrist_targets(g: ArmGeometry, R_target: FloatArray, p_target: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    """Wrist centres (N, 3) in the pan frame (lift z offset removed, torso at 0) and target
    rotations (N, 3, 3) in the pan frame, of end-effector targets given in the base."""
    p_w = p_target - g.d_ee * R_target[:, :, 0]
    if (g.R_base_pan == np.eye(3)).all():  # both robots: the same numbers, without the products
        w = p_w - g.p_base_pan
        R = R_target.copy()
    else:
        w = (p_w - g.p_base_pan) @ g.R_base_pan
        R = np.einsum("ji,njk->nik", g.R_base_pan, R_target)
    w[:, 2] -= g.h
    return w, R


def _mod_2pi(x: FloatArray, in_range: bool = False, above: bool = True) -> FloatArray:
    """np.mod(x, 2 pi), bit for bit, at a third of its cost: for x in [-2 pi, 4 pi) (every use
    here: angles from atan2 or within limits, shifted by a limit) the remainder is x plus or
    minus one turn, both exact (fmod is exact, and so is x - 2 pi there, by Sterbenz), and x + 0
    is x (-0 becomes +0, as np.mod makes it); anything else falls back to np.mod. `in_range`:
    the caller knows x is in [-2 pi, 4 pi) or NaN (NaN stays NaN either way), so the check is
    skipped; `above=False`: it knows x < 2 pi, so no turn is taken off (0 + x's bits without
    the passes that find none)."""
    if not in_range and x.size and not (x.min() >= -_TWO_PI and x.max() < 2.0 * _TWO_PI):
        return np.mod(x, _TWO_PI)  # also NaN: min/max propagate it
    turn = (x < 0.0) * np.float64(_TWO_PI)  # (float64 either way; numpy's stubs say floating)
    if above or not in_range:
        turn -= (x >= _TWO_PI) * _TWO_PI
    turn += x
    return turn


_MARGIN: Final = 1e-6  # [rad] slack of the range proofs below (atan2 is within ulps of [-pi, pi])


def _wrap_to_limits(g: ArmGeometry, k: int, q: FloatArray, span: float | None = None
                    ) -> tuple[FloatArray, FloatArray | None]:
    """Representative of angle q for joint k and how far [rad] it lies outside the joint's range.

    Continuous joints are wrapped into [-pi, pi) and never violate (violation None: zero). A
    limited joint's angle is moved by whole turns into [lower, lower + 2 pi); the violation is
    the angular distance to the nearer end of [lower, upper] (0 inside, up to the tolerance, and
    then clipped into it). `span`: every q is within [-span, span] or NaN (pi: atan2's; 2 pi: a
    difference of two), from which `_mod_2pi`'s range check (and, for a limited joint whose
    lower limit is above -pi, the test for a turn to take off) is settled once per call, not
    per element.
    """
    if g.continuous[k]:
        x = q + np.pi
        rep = _mod_2pi(x, in_range=span is not None and span <= _TWO_PI)
        rep -= np.pi
        return rep, None
    lo, hi = g.lower[k], g.upper[k]
    x = q - lo
    x += LIMIT_TOLERANCE
    if span is None:
        rep = _mod_2pi(x)
    else:
        x_lo = -span - _MARGIN - lo + LIMIT_TOLERANCE  # x_lo <= x <= x_hi
        x_hi = span + _MARGIN - lo + LIMIT_TOLERANCE
        rep = _mod_2pi(x, in_range=x_lo >= -_TWO_PI and x_hi < 2.0 * _TWO_PI,
                       above=x_hi >= _TWO_PI)
    rep += lo
    rep -= LIMIT_TOLERANCE
    over = rep - hi
    viol = np.minimum(over, (lo + _TWO_PI) - rep)
    np.copyto(viol, 0.0, where=over <= LIMIT_TOLERANCE)
    np.clip(rep, lo, hi, out=rep)
    return rep, viol


def _vmax(*vs: FloatArray | None) -> FloatArray:
    """Elementwise maximum of violations (None: a continuous joint's zero). Violations are >= +0
    or NaN, and np.maximum is exact and propagates NaN, so any grouping gives the same bits and a
    zero operand changes nothing."""
    arrays = [v for v in vs if v is not None]
    out = arrays[0]
    for i, v in enumerate(arrays[1:]):
        out = np.maximum(out, v) if i == 0 else np.maximum(out, v, out=out)
    return out


def _cos_range(g: ArmGeometry, k: int) -> tuple[float, float]:
    """Smallest and largest cos q over joint k's range."""
    lo, hi = float(g.lower[k]), float(g.upper[k])
    if g.continuous[k] or hi - lo >= _TWO_PI:
        return -1.0, 1.0
    def has(a: float) -> bool:  # some a + 2 pi k in [lo, hi]
        return lo + np.mod(a - lo, _TWO_PI) <= hi
    ends = (np.cos(lo), np.cos(hi))
    return (-1.0 if has(np.pi) else min(ends)), (1.0 if has(0.0) else max(ends))


def reach_gap(g: ArmGeometry, w: FloatArray, torso: tuple[float, float] | None) -> FloatArray:
    """(K,) [m] how far the wrist centre w lies outside what any pan, torso and elbow angle
    within limits can place it at (<= 0: inside that shell; see `out_of_reach`)."""
    rho = np.hypot(w[:, 0], w[:, 1])
    if torso is None:
        dz_min = dz_max = np.abs(w[:, 2])
    else:
        t_lo, t_hi = torso
        dz_min = np.abs(w[:, 2] - np.clip(w[:, 2], t_lo, t_hi))
        dz_max = np.maximum(np.abs(w[:, 2] - t_lo), np.abs(w[:, 2] - t_hi))
    d_min = np.hypot(rho - g.a1, dz_min)
    d_max = np.hypot(rho + g.a1, dz_max)
    r_lo, r_hi = elbow_reach(g)
    return np.maximum(d_min - r_hi, r_lo - d_max)


def elbow_reach(g: ArmGeometry) -> tuple[float, float]:
    """[m] the smallest and largest lift-axis-to-wrist-centre distance the elbow's limits allow."""
    c_lo, c_hi = _cos_range(g, 3)
    base = g.a2 * g.a2 + g.a3 * g.a3
    r_lo = float(np.sqrt(max(base + 2.0 * g.a2 * g.a3 * c_lo, 0.0)))
    r_hi = float(np.sqrt(max(base + 2.0 * g.a2 * g.a3 * c_hi, 0.0)))
    return r_lo, r_hi


def out_of_reach(g: ArmGeometry, w: FloatArray, torso: tuple[float, float] | None,
                 margin: float) -> NDArray[np.bool_]:
    """(K,) True where no pan, torso and elbow angle within limits puts the wrist centre at w.

    The lift axis passes through (a1 cos q0, a1 sin q0, t) in the pan frame (w as from
    `wrist_targets`, torso at 0), so over all pans and torso values its distance to w spans
    [sqrt((rho - a1)^2 + dz_min^2), sqrt((rho + a1)^2 + dz_max^2)]; the elbow allows distances
    sqrt(a2^2 + a3^2 + 2 a2 a3 cos q3) for q3 within its limits. No overlap (by more than
    `margin` [m]) means unreachable whatever the orientation: a necessary condition only, so a
    pose it rejects is certainly unreachable, and the others go on to the search.
    """
    return reach_gap(g, w, torso) > margin


def _signs(g: ArmGeometry, k: int) -> tuple[float, ...]:
    """Signs of the acos branches of joint k that its limits allow."""
    if g.continuous[k]:
        return (1.0, -1.0)
    out = []
    if g.upper[k] > 0.0:
        out.append(1.0)
    if g.lower[k] < 0.0:
        out.append(-1.0)
    return tuple(out) or (1.0,)


def n_branches(g: ArmGeometry) -> int:
    """Closed-form branches per (pose, free value): 2 elbow roots x elbow signs x wrist signs."""
    return 2 * len(_signs(g, 3)) * len(_signs(g, 5))


SOLVED: Final = 1e-7  # [rad] violation below which a branch is a solution (re-checked by FK)
POSITION_SCALE: Final = 0.3  # [m/rad] a position miss of 0.3 m counts like 1 rad of violation


BLOCK: Final = 8192  # rows evaluated per pass of the closed form (see `_blocked`)


def _blocked(block: Callable[..., None], g: ArmGeometry, w: FloatArray, R: FloatArray,
             free: FloatArray, prune: float, rows: IntArray | None
             ) -> tuple[FloatArray, FloatArray]:
    """Run a closed form's `block` over rows [i, i + BLOCK) at a time, into one preallocated
    output. Every operation is elementwise per row, so the answer is the same bits as one
    pass over all rows; the blocks' arrays stay in the core's L2 cache (~70 passes over
    (K,) temporaries: at K = 25,000, 25 MB of traffic per evaluation otherwise)."""
    k = len(w)
    out = _Branches(g, k, 2 * len(_signs(g, 3)), R, rows)
    if k <= BLOCK:
        block(g, w, free, prune, out)
        return out.q, out.v
    for i in range(0, k, BLOCK):
        j = min(i + BLOCK, k)
        part = out.block(i, j, R if rows is not None else R[i:j],
                         None if rows is None else rows[i:j])
        block(g, w[i:j], free[i:j], prune, part)
    return out.q, out.v


def evaluate(g: ArmGeometry, w: FloatArray, R: FloatArray, q2: FloatArray,
             prune: float = np.inf, rows: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Every closed-form branch of K (wrist centre, rotation, upper-arm roll) triples.

    Args:
        g: the arm geometry.
        w: (K, 3) wrist centres in the pan frame (see `wrist_targets`; with a variable torso,
            the torso value already subtracted from z).
        R: (K, 3, 3) end-effector rotations in the pan frame.
        q2: (K,) upper-arm roll values [rad], inside their limits.
        prune: branches whose shoulder/elbow violation already exceeds this skip the wrist
            (their q4..q6 are NaN and their violation is the shoulder/elbow one).
        rows: optional (K,) indices into R: R is then (M, 3, 3) and triple k uses R[rows[k]]
            (only the rows whose wrist is evaluated are gathered).

    Returns:
        (q, violation): q (K, B, 7) the arm joints of each branch (limited joints moved by whole
        turns into, and clipped to, their range; continuous ones wrapped into [-pi, pi)), and
        violation (K, B) >= 0: ~0 (<= SOLVED) for an exact solution within limits, else the
        largest joint-limit excess [rad] or position miss / POSITION_SCALE, whichever is larger.
        Where the wrist centre is out of reach for this roll, the branch is the nearest miss, so
        the violation varies continuously with the roll: a search refines where it is small.
    """
    return _blocked(_evaluate_block, g, w, R, q2, prune, rows)


def _evaluate_block(g: ArmGeometry, w: FloatArray, q2: FloatArray, prune: float,
                    out: _Branches) -> None:
    a1, a2, a3 = g.a1, g.a2, g.a3
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    rho2 = np.maximum(wx * wx + wy * wy, 1e-18)
    s2 = np.sin(q2)
    c2 = np.cos(q2)
    B0 = (rho2 + wz * wz + a1 * a1 - a2 * a2 - a3 * a3) / (2.0 * a1)
    B1 = -a2 * a3 / a1
    k2 = (s2 * a3) ** 2
    A = B1 * B1 - k2  # > 0 whenever a2 > a1, as on both robots
    Bq = 2.0 * B0 * B1
    C = B0 * B0 - rho2 + k2
    sq = np.sqrt(np.maximum(Bq * Bq - 4.0 * A * C, 0.0))
    rho = np.sqrt(rho2)
    for root in (1.0, -1.0):
        c3 = np.clip((-Bq + root * sq) / (2.0 * A), -1.0, 1.0)
        r = B0 + B1 * c3
        sn3 = np.sqrt(np.maximum(0.0, 1.0 - c3 * c3))
        for sg3 in _signs(g, 3):
            s3 = sg3 * sn3
            py = s2 * a3 * s3
            miss = np.abs(np.sqrt(r * r + py * py) - rho) / POSITION_SCALE
            q3, v3 = _wrap_to_limits(g, 3, np.arctan2(s3, c3), span=np.pi)
            x0, y0 = r * wx + py * wy, r * wy - py * wx
            q0, v0 = _wrap_to_limits(g, 0, np.arctan2(y0, x0), span=np.pi)
            ax, ay, bx, by = a2 + a3 * c3, -c2 * a3 * s3, r - a1, wz
            q1, v1 = _wrap_to_limits(g, 1, np.arctan2(ay, ax) - np.arctan2(by, bx),
                                      span=_TWO_PI)
            v_arm = _vmax(miss, v0, v1, v3)
            n0 = np.maximum(np.hypot(x0, y0), 1e-300)
            c1, s1 = _difference(ax, ay, bx, by)
            trig = (x0 / n0, y0 / n0, c1, s1, c2, s2, c3, s3)
            out.add(trig, (q0, q1, q2, q3), v_arm, prune)


def evaluate_pan(g: ArmGeometry, w: FloatArray, R: FloatArray, q0: FloatArray,
                 prune: float = np.inf, rows: IntArray | None = None
                 ) -> tuple[FloatArray, FloatArray]:
    """As `evaluate`, with the shoulder pan q0 (K,) as the free value instead of the roll.

    With the pan fixed the lift axis is known: the wrist centre's distance from it gives cos q3,
    its offset from the lift's xz plane gives sin q2 = P_y / (a3 sin q3) (two roll branches), and
    q1 one atan2. This parameterisation is well conditioned exactly where the roll one is not
    (wrist centre near the pan axis, where q0 moves fast with q2), so the engine uses both.
    """
    return _blocked(_evaluate_pan_block, g, w, R, q0, prune, rows)


def _evaluate_pan_block(g: ArmGeometry, w: FloatArray, q0: FloatArray, prune: float,
                        out: _Branches) -> None:
    a1, a2, a3 = g.a1, g.a2, g.a3
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    c0, s0 = np.cos(q0), np.sin(q0)
    px = c0 * wx + s0 * wy - a1
    py = -s0 * wx + c0 * wy
    d = np.sqrt(px * px + py * py + wz * wz)
    d_in = np.clip(d, abs(a2 - a3), a2 + a3)
    miss_d = np.abs(d - d_in) / POSITION_SCALE
    c3 = np.clip((d_in * d_in - a2 * a2 - a3 * a3) / (2.0 * a2 * a3), -1.0, 1.0)
    sn3 = np.sqrt(np.maximum(0.0, 1.0 - c3 * c3))
    q0w, v0 = _wrap_to_limits(g, 0, q0)
    for sg3 in _signs(g, 3):
        s3 = sg3 * sn3
        q3, v3 = _wrap_to_limits(g, 3, np.arctan2(s3, c3), span=np.pi)
        den = a3 * s3
        safe = np.where(np.abs(den) < 1e-12, 1e-12, den)
        s2_raw = py / safe
        s2 = np.clip(s2_raw, -1.0, 1.0)
        miss = np.maximum(miss_d, (np.abs(s2_raw) - 1.0).clip(0.0) * np.abs(den) / POSITION_SCALE)
        a_s2 = np.arcsin(s2)
        cn2 = np.sqrt(np.maximum(0.0, 1.0 - s2 * s2))
        vx = a2 + a3 * c3
        vz = -a3 * s3
        for q2_raw, c2 in ((a_s2, cn2), (np.pi - a_s2, -cn2)):
            q2, v2 = _wrap_to_limits(g, 2, q2_raw, span=_TWO_PI)
            ay = c2 * vz
            q1, v1 = _wrap_to_limits(g, 1, np.arctan2(ay, vx) - np.arctan2(wz, px),
                                      span=_TWO_PI)
            v_arm = _vmax(miss, v0, v1, v2, v3)
            c1, s1 = _difference(vx, ay, px, wz)
            trig = (c0, s0, c1, s1, c2, s2, c3, s3)
            out.add(trig, (q0w, q1, q2, q3), v_arm, prune)


def _difference(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """cos and sin of atan2(ay, ax) - atan2(by, bx), without trigonometric calls."""
    n = np.maximum(np.sqrt((ax * ax + ay * ay) * (bx * bx + by * by)), 1e-300)
    return (ax * bx + ay * by) / n, (ay * bx - ax * by) / n


class _Branches:
    """The (K, B, 7) joints and (K, B) violations of one evaluation, filled in branch order
    (preallocated: no per-branch arrays to stack)."""

    def __init__(self, g: ArmGeometry, k: int, arm_branches: int, R: FloatArray,
                 rows: IntArray | None):
        self.g, self.R, self.rows = g, R, rows
        self.signs5 = _signs(g, 5)
        # stored branch-major, (B, 7, K) and (B, K): every write below is a contiguous (K,) row;
        # `q` and `v` are the (K, B, 7) and (K, B) views of them
        b = arm_branches * len(self.signs5)
        self._q = np.empty((b, 7, k))  # every branch is written by `add` (NaN wrists there)
        self._v = np.empty((b, k))
        self.q = self._q.transpose(2, 0, 1)
        self.v = self._v.T
        self.n = 0

    def block(self, i: int, j: int, R: FloatArray, rows: IntArray | None) -> _Branches:
        """A view of rows [i, j): its writes go to this one's arrays (R and rows as for
        those rows: R[i:j] without rows, else the full R and rows[i:j])."""
        part = object.__new__(_Branches)
        part.g, part.R, part.rows, part.signs5 = self.g, R, rows, self.signs5
        part._q, part._v = self._q[:, :, i:j], self._v[:, i:j]
        part.q, part.v = part._q.transpose(2, 0, 1), part._v.T
        part.n = 0
        return part

    def add(self, trig: tuple[FloatArray, ...],
            q_arm: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
            v_arm: FloatArray, prune: float) -> None:
        """Add the wrist branches (one per allowed sign of q5) of shoulder/elbow solutions.

        `trig` holds cos and sin of q0..q3 (as computed, before clipping to limits: they only
        differ where the branch already violates a limit); `q_arm` the reported angles.
        """
        g, signs5, base = self.g, self.signs5, self.n
        self.n += len(signs5)
        live = np.flatnonzero(v_arm <= prune)
        for b in range(len(signs5)):
            qk = self._q[base + b]
            qk[0], qk[1], qk[2], qk[3] = q_arm
            if live.size < len(v_arm):  # pruned rows' wrists are NaN
                qk[4:] = np.nan
            self._v[base + b] = v_arm
        if live.size == 0:
            return
        # M = R_03^T R = Rx(q4) Ry(q5) Rx(q6): only its first row and column (and M11, M21 at
        # the singularity sin q5 = 0) are needed; M[a, b] = (column a of R_03) . (column b of R).
        c0, s0, c1, s1, c2, s2, c3, s3 = (t[live] for t in trig)
        # the live rows' rotations as 9 contiguous (L,) rows: Rt[3 a + b] = R[:, a, b]
        Rt = np.ascontiguousarray(
            self.R.reshape(-1, 9)[live if self.rows is None else self.rows[live]].T)
        # B = Ry(q1) Rx(q2): columns bx = (c1, 0, -s1), by = (s1 s2, c2, c1 s2), bz = (s1 c2,
        # -s2, c1 c2); R_13 = B Ry(q3): x = c3 bx - s3 bz, y = by, z = s3 bx + c3 bz;
        # R_03 = Rz(q0) R_13.
        xx, xy, xz = c3 * c1 - s3 * s1 * c2, s3 * s2, -c3 * s1 - s3 * c1 * c2
        yx, yy, yz = s1 * s2, c2, c1 * s2
        zx, zy, zz = s3 * c1 + c3 * s1 * c2, -c3 * s2, -s3 * s1 + c3 * c1 * c2
        cols = []
        for vx_, vy_, vz_ in ((xx, xy, xz), (yx, yy, yz), (zx, zy, zz)):
            cols.append((c0 * vx_ - s0 * vy_, s0 * vx_ + c0 * vy_, vz_))

        def dot(a: int, b: int) -> FloatArray:
            u = cols[a]
            return u[0] * Rt[b] + u[1] * Rt[3 + b] + u[2] * Rt[6 + b]

        m00, m10, m20, m01, m02 = dot(0, 0), dot(1, 0), dot(2, 0), dot(0, 1), dot(0, 2)
        c5 = np.clip(m00, -1.0, 1.0)
        sn5 = np.sqrt(np.maximum(0.0, 1.0 - c5 * c5))
        for b, sg5 in enumerate(signs5):
            s5 = sg5 * sn5
            q5, v5 = _wrap_to_limits(g, 5, np.arctan2(s5, c5), span=np.pi)
            singular = np.abs(s5) < _SINGULAR
            safe = np.where(singular, 1.0, s5)
            q4 = np.where(singular, 0.0, np.arctan2(m10 / safe, -m20 / safe))
            q6 = np.arctan2(m01 / safe, m02 / safe)
            if singular.any():
                q6 = np.where(singular, np.arctan2(dot(2, 1), dot(1, 1)), q6)
            q4, v4 = _wrap_to_limits(g, 4, q4, span=np.pi)
            q6, v6 = _wrap_to_limits(g, 6, q6, span=np.pi)
            qk = self._q[base + b]
            qk[4, live], qk[5, live], qk[6, live] = q4, q5, q6
            self._v[base + b, live] = _vmax(v_arm[live], v5, v4, v6)
