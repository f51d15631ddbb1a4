"""Why a pose is unreachable: outside the arm's reach (by how many metres), or which joint limits
block it (and by how much).

`reachable(arm, poses, reasons=True)` fills a `Reasons` for every pose, from the engine's own
search state, for the poses it found no solution for:

- **reach** ("outside the arm's reach"): no shoulder pan (any angle), torso and elbow within the
  *hard* limits puts the wrist centre where the pose needs it (`closed_form.reach_gap`: the
  lift-axis-to-wrist distance the pose needs against the distances the elbow allows, over every
  pan and torso value). `reach_m` is the gap [m]: how far the wrist centre lies beyond the
  farthest (or inside the nearest) point the arm reaches. Orientation plays no part: such a pose
  is out of reach whatever the wrist does. The physical arm's reach, so relaxing no limit set
  would help.
- **limits** ("joint limits block it"): the wrist centre is within reach, and the pose has an
  exact IK solution once joint limits are relaxed. The engine keeps, per pose, the free values
  (roll, or pan, and Fetch's torso) of the nearest miss its search saw (smallest joint-limit
  violation); the closed form at those values with every joint unlimited, and at the pans that
  put the wrist centre mid-way in the elbow's range, gives candidate configurations that reach
  the pose exactly (each re-checked by FK within the engine's tolerance). Of those, the one with
  the smallest largest excess over the arm's limits is kept: `q_nearest`, and per joint
  `excess` [rad, or m], the distance beyond the arm's limit (0 inside). The joints with excess
  > 0 are the ones that block the pose: relaxing exactly those limits by those amounts makes it
  reachable (q_nearest is the certificate). It is the nearest the search found, not a proven
  minimum. `beyond_hard` tells, per joint, whether q_nearest is beyond the hard limit too (for
  an arm with the soft set: False means only the safety controller's soft limit blocks it).
- **unexplained**: neither (no exact relaxed configuration found, or one with no joint beyond a
  limit: the search's resolution missed a solution). Counted by the tests; rare.

Cost: the nearest-miss bookkeeping is a few O(K) array operations per closed-form evaluation,
and the explanation one batched evaluation of 8 relaxed branches at up to 7 free values per
unreachable pose; `pbd bench reachability` prints the ratio to the plain yes/no answer.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Final

import numpy as np
from numpy.typing import NDArray

from robots.kinematics import LIMIT_TOLERANCE, ArmChain
from robots.reachability.closed_form import (
    SOLVED,
    ArmGeometry,
    elbow_reach,
    evaluate,
    evaluate_pan,
    reach_gap,
)

__all__ = [
    "REASON_KINDS",
    "REASON_LIMITS",
    "REASON_REACH",
    "REASON_REACHABLE",
    "REASON_UNEXPLAINED",
    "Reasons",
]

FloatArray = NDArray[np.float64]
REASON_REACHABLE: Final = 0
REASON_REACH: Final = 1
REASON_LIMITS: Final = 2
REASON_UNEXPLAINED: Final = 3
REASON_KINDS: Final = ("reachable", "reach", "limits", "unexplained")  # by code
_TWO_PI: Final = 2.0 * np.pi
_CHECKS: Final = 3  # candidates FK-checked per pose, best first, before it counts as unexplained


@dataclass(frozen=True, slots=True, eq=False)
class Reasons:
    """Why each of N poses is unreachable (see the module docstring).

    Attributes:
        joint_names: the arm's joints (columns of `excess`, `beyond_hard`, `q_nearest`).
        limits: the arm's limit set ("soft" or "hard").
        kind: (N,) int8 code: REASON_REACHABLE, REASON_REACH, REASON_LIMITS, REASON_UNEXPLAINED.
        reach_m: (N,) [m] how far beyond the arm's reach the wrist centre lies (kind reach),
            else NaN.
        excess: (N, dof) per joint, how far q_nearest lies beyond the arm's limit [rad, or m]
            (0 inside; kind limits), else NaN.
        beyond_hard: (N, dof) q_nearest is beyond the joint's hard limit as well.
        q_nearest: (N, dof) the nearest configuration that reaches the pose with only the
            blocking joints beyond their limits (kind limits), else NaN.
    """

    joint_names: tuple[str, ...]
    limits: str
    kind: NDArray[np.int8]
    reach_m: FloatArray
    excess: FloatArray
    beyond_hard: NDArray[np.bool_]
    q_nearest: FloatArray

    def __len__(self) -> int:
        return len(self.kind)

    def kind_names(self) -> list[str]:
        """(N,) "reachable", "reach", "limits" or "unexplained"."""
        return [REASON_KINDS[k] for k in self.kind.tolist()]

    def blocking(self, i: int) -> tuple[str, ...]:
        """The joints whose limits block pose i, largest excess first (empty unless limits)."""
        if self.kind[i] != REASON_LIMITS:
            return ()
        e = self.excess[i]
        order = np.argsort(-e, kind="stable")
        return tuple(self.joint_names[j] for j in order if e[j] > LIMIT_TOLERANCE)

    def detail(self, i: int) -> str:
        """One line: '' (reachable); 'outside the arm's reach by 0.123 m'; 'joint limits block
        it: r_wrist_flex_joint +0.052 rad (soft), ...' (the set whose limit q_nearest is beyond:
        'soft' = inside the hard limit); or what the search could not tell."""
        k = int(self.kind[i])
        if k == REASON_REACHABLE:
            return ""
        if k == REASON_REACH:
            return f"outside the arm's reach by {self.reach_m[i]:.3g} m"
        if k == REASON_UNEXPLAINED:
            return "unreachable; the search found no blocking joint (below its resolution)"
        parts = []
        for name in self.blocking(i):
            j = self.joint_names.index(name)
            which = "hard" if self.beyond_hard[i, j] else self.limits
            unit = "m" if "torso" in name else "rad"
            parts.append(f"{name} +{self.excess[i, j]:.3f} {unit} ({which})")
        return "joint limits block it: " + ", ".join(parts)

    def blocking_all(self) -> list[tuple[str, ...]]:
        """`blocking(i)` of every pose, in one sort of the limit-blocked rows (the same order:
        a stable sort of each row's excess, largest first)."""
        out: list[tuple[str, ...]] = [()] * len(self)
        rows = np.flatnonzero(self.kind == REASON_LIMITS)
        if rows.size == 0:
            return out
        e = self.excess[rows]
        order = np.argsort(-e, axis=1, kind="stable")
        keep = np.take_along_axis(e, order, axis=1) > LIMIT_TOLERANCE
        names = self.joint_names
        for i, o, k in zip(rows.tolist(), order.tolist(), keep.tolist(), strict=True):
            out[i] = tuple(names[j] for j, kk in zip(o, k, strict=True) if kk)
        return out

    def details(self, blocking: list[tuple[str, ...]] | None = None) -> list[str]:
        """`detail(i)` of every pose (the same text), formatting only the unreachable ones;
        `blocking`: `blocking_all()` when the caller has it already."""
        kinds = self.kind.tolist()
        out = [""] * len(kinds)
        unexplained = "unreachable; the search found no blocking joint (below its resolution)"
        blocks = self.blocking_all() if blocking is None else blocking
        index = {name: j for j, name in enumerate(self.joint_names)}
        unit = {name: "m" if "torso" in name else "rad" for name in self.joint_names}
        for i in np.flatnonzero(self.kind != REASON_REACHABLE).tolist():
            k = kinds[i]
            if k == REASON_REACH:
                out[i] = f"outside the arm's reach by {self.reach_m[i]:.3g} m"
            elif k == REASON_UNEXPLAINED:
                out[i] = unexplained
            else:
                hard, ex = self.beyond_hard[i].tolist(), self.excess[i].tolist()
                out[i] = "joint limits block it: " + ", ".join(
                    f"{name} +{ex[index[name]]:.3f} {unit[name]} "
                    f"({'hard' if hard[index[name]] else self.limits})" for name in blocks[i])
        return out


def empty_reasons(arm: ArmChain, n: int) -> Reasons:
    """All-reachable reasons of n poses (filled in by the engine)."""
    return Reasons(arm.joint_names, arm.limits, np.zeros(n, np.int8), np.full(n, np.nan),
                   np.full((n, arm.dof), np.nan), np.zeros((n, arm.dof), bool),
                   np.full((n, arm.dof), np.nan))


def _beyond(arm: ArmChain, q: FloatArray, lo: FloatArray, hi: FloatArray
            ) -> tuple[FloatArray, FloatArray]:
    """Per joint, the representative of q (M, dof) nearest the range [lo, hi] (moved by whole
    turns for revolute joints), and its distance beyond it (0 inside; 0 for continuous joints)."""
    revolute = np.array([k[0] == "r" for k in arm.kinds]) & arm.limited
    prismatic = np.array([k[0] == "p" for k in arm.kinds])
    rep = lo + np.mod(q - lo + LIMIT_TOLERANCE, _TWO_PI) - LIMIT_TOLERANCE
    over = rep - hi
    under = lo + _TWO_PI - rep
    use_under = (over > LIMIT_TOLERANCE) & (under < over)
    rep = np.where(use_under, rep - _TWO_PI, rep)
    excess = np.where(over <= LIMIT_TOLERANCE, 0.0, np.where(use_under, under, over))
    lin = np.maximum(np.maximum(lo - q, q - hi), 0.0)
    rep = np.where(revolute, rep, q)
    excess = np.where(revolute, excess, np.where(prismatic, lin, 0.0))
    return rep, excess


def explain(arm: ArmChain, g: ArmGeometry, w: FloatArray, Rp: FloatArray, best_search: NDArray[np.int8],
            best_centre: FloatArray, pose_check) -> tuple[NDArray[np.int8], FloatArray, FloatArray,
                                                           NDArray[np.bool_], FloatArray]:
    """Reasons of K unsolved poses: wrist centres w (K, 3) and rotations Rp (K, 3, 3) in the pan
    frame, the search (0 roll, 1 pan, -1 none) and free values (K, D) of each one's nearest
    miss; `pose_check(idx, q)` -> (len(idx),) bool: FK of q (M, dof) reaches poses idx.

    Returns (kind, reach_m, excess, beyond_hard, q_nearest) for the K poses.
    """
    k_n = len(w)
    off = g.offset
    kind = np.full(k_n, REASON_UNEXPLAINED, np.int8)
    reach_m = np.full(k_n, np.nan)
    excess = np.full((k_n, arm.dof), np.nan)
    beyond_hard = np.zeros((k_n, arm.dof), bool)
    q_near = np.full((k_n, arm.dof), np.nan)
    if k_n == 0:
        return kind, reach_m, excess, beyond_hard, q_near
    lim7 = slice(off, off + 7)
    g_hard = replace(g, lower=arm.hard_lower[lim7].copy(), upper=arm.hard_upper[lim7].copy())
    torso = (float(arm.hard_lower[0]), float(arm.hard_upper[0])) if off else None
    gap = reach_gap(g_hard, w, torso)
    far = gap > 0.0
    kind[far] = REASON_REACH
    reach_m[far] = gap[far]
    idx = np.flatnonzero(~far)
    if idx.size == 0:
        return kind, reach_m, excess, beyond_hard, q_near
    g_free = replace(g, lower=np.full(7, -np.pi), upper=np.full(7, np.pi),
                     continuous=np.ones(7, bool))
    cand_pose, cand_q = [], []

    def add(rows: NDArray[np.intp], torso_v: FloatArray | None, q: FloatArray, v: FloatArray
            ) -> None:
        exact = (v <= SOLVED) & np.isfinite(q).all(axis=2)  # every branch that reaches exactly
        r, b = np.nonzero(exact)
        qq = q[r, b]
        if torso_v is not None:  # (a torso joint: `off`)
            qq = np.concatenate([torso_v[r, None], qq], axis=1)
        cand_pose.append(rows[r])
        cand_q.append(qq)

    # (a) the nearest miss of the search, relaxed
    for code, fn in ((0, evaluate), (1, evaluate_pan)):
        rows = idx[best_search[idx] == code]
        if rows.size:
            c = best_centre[rows]
            ww = w[rows].copy()
            t = None
            if off:
                t = c[:, 0]
                ww[:, 2] -= t
            q, v = fn(g_free, ww, Rp[rows], c[:, -1])
            add(rows, t, q, v)
    # (b) for poses (a) left without an exact branch: the pans towards and away from the wrist
    # centre and those that put it mid-way in the elbow's range (torso: nearest the wrist
    # height, or either end)
    have = np.zeros(k_n, bool)
    for rows_a in cand_pose:
        have[rows_a] = True
    rest = idx[~have[idx]]
    if rest.size:
        r_lo, r_hi = elbow_reach(g)
        d_mid = 0.5 * (r_lo + r_hi)
        ws = w[rest]
        torsos = [None] if torso is None else [np.clip(ws[:, 2], *torso), np.full(len(rest), torso[0]),
                                         np.full(len(rest), torso[1])]
        rho = np.maximum(np.hypot(ws[:, 0], ws[:, 1]), 1e-12)
        az = np.arctan2(ws[:, 1], ws[:, 0])
        all_rows, all_w, all_t, all_pan = [], [], [], []
        for t in torsos:
            ww = ws.copy()
            if t is not None:
                ww[:, 2] -= t
            dz2 = ww[:, 2] ** 2
            d_min = np.sqrt((rho - g.a1) ** 2 + dz2)
            d_max = np.sqrt((rho + g.a1) ** 2 + dz2)
            d = np.clip(d_mid, d_min, d_max)
            cos_phi = (rho * rho + g.a1 * g.a1 + dz2 - d * d) / (2 * rho * g.a1)
            phi = np.arccos(np.clip(cos_phi, -1.0, 1.0))
            for pan in (az, az + np.pi, az + phi, az - phi):  # towards, away, mid-way
                all_rows.append(rest)
                all_w.append(ww)
                all_t.append(np.zeros(len(rest)) if t is None else t)
                all_pan.append(pan)
        rows_b = np.concatenate(all_rows)
        q, v = evaluate_pan(g_free, np.concatenate(all_w), Rp[rows_b], np.concatenate(all_pan))
        add(rows_b, np.concatenate(all_t) if off else None, q, v)  # one batched evaluation
    if not cand_pose:
        return kind, reach_m, excess, beyond_hard, q_near
    rows = np.concatenate(cand_pose)
    qs = np.concatenate(cand_q)
    rep, ex = _beyond(arm, qs, arm.lower, arm.upper)
    score = ex.max(axis=1)
    order = np.lexsort((score, rows))
    rows, rep, ex, score = rows[order], rep[order], ex[order], score[order]
    # per pose, its candidates in order of largest excess; the first that FK confirms is kept
    # (the closed form is exact, so that is nearly always the first: check it alone, then the
    # next of those that failed, a few times)
    start = np.r_[True, rows[1:] != rows[:-1]]
    rank = np.arange(len(rows)) - np.maximum.accumulate(np.where(start, np.arange(len(rows)), 0))
    done = np.zeros(k_n, bool)
    chosen = np.full(k_n, -1, np.intp)
    for r in range(_CHECKS):
        pick = np.flatnonzero((rank == r) & ~done[rows])
        if pick.size == 0:
            break
        good = pick[pose_check(rows[pick], rep[pick])]
        chosen[rows[good]] = good
        done[rows[good]] = True
    sel = chosen[chosen >= 0]
    sel = sel[score[sel] > LIMIT_TOLERANCE]
    rows, rep, ex = rows[sel], rep[sel], ex[sel]
    kind[rows] = REASON_LIMITS
    excess[rows] = ex
    q_near[rows] = rep
    _, ex_hard = _beyond(arm, rep, arm.hard_lower, arm.hard_upper)
    beyond_hard[rows] = ex_hard > LIMIT_TOLERANCE
    return kind, reach_m, excess, beyond_hard, q_near
