"""The batched reachability engine: does each of N end-effector poses have an IK solution within
joint limits, and which one.

Method (both robots; the geometry is in `closed_form`). An arm of the PR2 layout has a
closed-form IK once its redundancy is fixed: one free value for the PR2 (the upper-arm roll, or
the shoulder pan), two for Fetch (the torso lift, and the roll or the pan). The engine searches
that small free space per pose, for all poses at once, in numpy:
1. identical poses are solved once (rows grouped exactly, `_unique_rows`), and poses whose wrist
   centre is out of reach of every pan, torso and elbow angle (`closed_form.out_of_reach`, a
   necessary condition with the tolerance as margin) are unreachable without a search;
2. seeds first: a given seed's free values (a demonstration's recorded joint pose, or the
   solution of a neighbouring step) are evaluated before anything else, and among solutions the
   one nearest the seed is kept;
3. the pose library (`library`): the free values of up to three random configurations whose
   wrist centre lies in the target's 3 cm voxel, one closed-form evaluation each, tried in turn
   (the first alone solves ~90 % of reachable targets);
4. the roll search: a coarse grid of roll values (cells), every closed-form branch of every cell
   evaluated in one vectorised pass and scored by its joint-limit violation (0 = solution);
   cells whose best violation is small enough that a solution may lie inside them (violation <
   LIPSCHITZ x half-width) are split, the best BEAM per pose, for a few levels; poses with no
   such cell leave the search early (that is what makes unreachable poses cheap);
5. the pan search, the same with the shoulder pan free, for the poses left whose wrist centre is
   near the pan axis or which the roll search nearly solved (where the roll form is
   ill-conditioned);
6. a final polish, once over all chunks: a few batched damped-least-squares steps (limits held
   by an active set) from the closest miss of each pose still unsolved that came within
   POLISH_BELOW: reachable means within tolerance, and a target up to 1 mm past a straight
   elbow has no exact branch at all.
Every solution reported is re-checked by float64 FK against its target (<= 1 mm,
<= 0.01 rad) and against the joint limits: no false positive by construction. Branches within
ACCEPT of an exact solution (a joint up to 3.3 mrad past a limit, clipped to it, or a wrist
centre up to 1 mm out of reach) are candidates too; the FK check decides, exact ones preferred.
A pose the search misses (a feasible set narrower than the finest cell, or a violation rising
faster than LIPSCHITZ allows) is a false negative; the benchmark and the tests measure how often
that happens against the reference solver and an exhaustive sweep.

Fetch: closed form, not iterative IK. Fetch's wrist is spherical and its torso moves along the
pan axis, so the closed form applies with the torso as one more free value. Measured on 20,000
mixed Fetch targets (single thread, CPU time, shared machine): batched DLS (40 iterations, from
the same pose library's full configurations) ran at 5.6k queries/s and found 60 % of the targets
known to be reachable; the closed-form search ran at 23k queries/s and found 100 % of them, and
proves the rest unreachable up to its resolution instead of giving up after N iterations.

Limits: the arm's own set (`ArmChain.lower`/`upper`: the soft, safety-controller limits by default),
in the search's ranges, the pose library's samples, the closed form's branch choice and the final
check. Reasons (`reasons=True`, `robots.reachability.reasons`): each unsolved pose is outside the
arm's reach by so many metres, or blocked by named joint limits (the nearest miss of the grid
search, relaxed), at the cost of a little bookkeeping in the grids and one batched evaluation.

A few poses per call (up to `SearchPlan.few`, the web's crowd edit asks for one or a few): each
goes through steps 1-3 on Python floats first (`robots.reachability.small`, the same arithmetic,
bit for bit), and only the poses those steps leave unsettled go through the batched search (a
pose's answer never depends on the other poses of a call; an undecided pose goes on from the
state its guesses left, not from the start). Measured (`pbd bench reachability --robot pr2`,
2,000 calls of one pose with reasons, as `pbd.web.reach` asks; CPU per call, load ~8): p50
366 us, mean 1.14 ms, against 4.1 ms and 4.7 ms through the batched search alone in the same
run (~600 numpy calls on one-row arrays); p99 20.7 ms against 28.2 ms: the ~5 % of poses the
guesses leave to the grids, the polish and the reasons, which stay numpy calls on a few rows.

Poses are processed in chunks (`chunk` unique poses at a time; memory is bounded by chunk x
cells x branches, ~100 MB at the defaults) on a few threads (numpy releases the GIL).

Where the time goes, and the limit now (issue 17; PR2 right arm, soft limits, 100,000 mixed
targets of `pbd bench reachability`, seed 2014; CPU seconds on the shared 2-core machine under a
load of 15-170, so wall figures there are meaningless and CPU ones noisy by ~15 %):
- Work: 3.15 closed-form rows per pose (guesses 106k roll + 26k pan rows, grids 138k roll +
  45k pan), 93k FK-checked candidates for 89,205 reachable poses, 742 polished near misses (66
  solved). The first library guess solves 86 % of the reachable poses.
- Profile (cProfile with a process-time clock, one thread, at chunk 32768): closed form
  (`evaluate` 30 %, `evaluate_pan` 12 %), the candidates' FK check 17 %, the DLS polish 14 %,
  the search's bookkeeping (argmin, minimum.at, the beam's lexsort) ~10 %, targets, library
  and dedupe ~10 %.
- The limit is numpy's per-call cost (dispatch and a fresh temporary per operation), not memory
  bandwidth and not the candidate count: the same work in smaller chunks (more calls on
  cache-resident arrays) costs much more, CPU s at chunk 2048 / 4096 / 8192 / 16384 / 100000:
  3.7-3.8 / 2.1-2.8 / 1.6-2.0 / 1.3-1.6 / 1.14 (one thread); the closed form costs 1.75 us per
  row in numpy against ~0.14 us for its transcendental functions (14 atan2 at 6.5 ns, sin, cos:
  ~120 array passes per call); np.mod (28 ns per element) and sin/cos (25 ns, not vectorised
  in float64) were the costliest single operations (np.mod is replaced by `_mod_2pi`).
- A compiled kernel was tried and not adopted: numba 0.68 running the same arithmetic row by
  row was 2x faster on the closed form alone (86 against 175 ms per 100k rows: libm's scalar
  atan2 is slower than numpy's SIMD one) and on the FK check (71 against 142 ms), 10-15 % on
  the whole run, for 10-46 s of first compile (and ~1 s of import) per fresh cache: no clear win.
- Soft against hard limits: 315k against 279k closed-form rows (+13 %), 742 against 588 polished
  poses; the engine before the soft limits (e6cbce6) took 1.7-1.8 CPU s on the same hard-limit
  targets against 1.35-1.41 s now. So neither the soft limits nor the last changes cost a factor
  2.5; 221,600 queries/s (0.45 s wall) is not reachable from ~1.3 CPU s on 2 cores.
- Re-profiled (cProfile, process time, one thread, 100k targets, load ~8): PR2 1.0-1.5 CPU s,
  of it the closed form ~42 % (`evaluate` + its wrist `_Branches.add` 0.43-0.51 s, `evaluate_pan`
  0.19-0.21 s), the candidates' FK check (`_record`) 0.24-0.30 s, the polish ~0.13 s, library
  guesses 0.06-0.09 s, dedupe 0.06 s; Fetch 3.0 CPU s, of it the grid search 2.0 s (`add` 1.09 s,
  `_wrap_to_limits` 0.64 s of which `_mod_2pi` 0.31 s). Each of those is a chain of elementwise
  passes at ~0.8 ns per element per pass on this machine (`_mod_2pi`: 6.6 ns per element for
  its 8; masked `np.add(..., where=)` or `np.where` versions of it cost 4-6x more): the work is
  the number of passes per row times the rows, and only fusing passes (a compiled kernel) or
  fewer rows would move it by the factor 2-3 issue 17 asks for. Storing branches branch-major
  and gathering the live rotations as contiguous rows (`_Branches`) took Fetch from 3.36-3.44 to
  2.87-2.97 CPU s (PR2 unchanged within the noise), with bit-identical answers.
- Issue 17, seventh session (same answers, bit for bit: ok, q and every reasons array on the
  benchmark's 100k PR2 and Fetch targets, and the 2014 study's matrix tables equal to main's by
  `pbd bench study --compare`): the closed form and the FK check run in blocks of BLOCK /
  FK_BLOCK rows (their temporaries stay in L2), the library's 2nd and 3rd guesses are looked
  up only for the poses the 1st left, `_mod_2pi`'s range check and its turn test are settled
  per call from the input's span, continuous joints' zero violations are not materialised,
  the two-branch pick is a comparison. PR2 CPU per 100k targets 1.68 -> 1.21 s in one
  session's two runs of the benchmark (loads 13-20: noisy by ~15 %; interleaved A/B runs of
  the engine alone at load ~17 put the blocking alone at ~2 %). Still bound by numpy passes:
  the 3x the 300,000 target needs is not in reach of this engine (see the numba branch
  `engine6` and issue 17's note for the compiled alternative and why it was not merged).
- What would move it: fewer, larger numpy calls (larger chunks already: 12-15 % less CPU for the
  PR2 and 30-35 % for Fetch than 16384 / 4096), fewer rows for the poses that end unreachable
  (their level-0 grid is ~90k of the 183k grid rows), and a cheaper polish (its 12 steps of
  ~60 calls each on 742 rows are nearly all per-call cost).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Final, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model import geometry
from pbd_model.errors import ValidationError
from pbd_model.events.words import QUATERNION_NORM_TOLERANCE
from robots.kinematics import ArmChain, fk_jacobian, fk_matrices, within_limits
from robots.reachability.closed_form import (
    POSITION_SCALE,
    SOLVED,
    ArmGeometry,
    arm_geometry,
    evaluate,
    evaluate_pan,
    out_of_reach,
    wrist_targets,
)
from robots.reachability.library import pose_library
from robots.reachability.reasons import REASON_REACH, Reasons, empty_reasons, explain
from robots.reachability.small import SmallArm, small_arm, solve_one

__all__ = [
    "POSITION_TOLERANCE_M",
    "ROTATION_TOLERANCE_RAD",
    "SearchPlan",
    "pose_errors",
    "reachable",
    "search_plan",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

POSITION_TOLERANCE_M: Final = 1e-3  # [m] a solution's FK must be this close to the target
ROTATION_TOLERANCE_RAD: Final = 0.01  # [rad] ... and this close in orientation
# [rad-eq] branches this close to a solution are FK-checked as candidates (a position miss of
# one POSITION_TOLERANCE_M, or a joint that far past a limit)
ACCEPT: Final = POSITION_TOLERANCE_M / POSITION_SCALE
POLISH_BELOW: Final = 0.05  # [rad-eq] closest misses below this get the final DLS polish
POLISH_STEPS: Final = 12
POLISH_DAMPING: Final = 1e-6  # [m^2] DLS damping (the start is within a few cm and mrad)
TORSO_SCALE: Final = 1.0 / 0.3  # [rad/m] a torso step of 0.3 m moves joints like 1 rad
FK_BLOCK: Final = 8192  # rows FK-checked per pass (`pose_errors`)
MIN_SPLIT: Final = 4096  # unique poses per thread below which a batch is not split over threads


@dataclass(frozen=True, slots=True)
class SearchPlan:
    """How the free values are searched.

    Attributes:
        grid: level-0 cells per free dimension of the roll search (PR2: roll; Fetch: torso,
            roll).
        pan_grid: the same for the pan search, run on the poses the roll search leaves.
        split: children per dimension when a cell is refined.
        levels: refinement levels after level 0.
        beam: cells kept per pose per level.
        lipschitz: a cell is refined when its violation < lipschitz x its half-width
            (radian-equivalent; torso metres scaled by TORSO_SCALE).
        library_k: pose-library guesses (entries of the target's voxel in independent tables)
            tried one after the other, each in both searches, before the grids (measured on
            100k Fetch targets: closed-form evaluations per pose 10.3 with 1 guess, 7.0 with 3).
        chunk: unique poses per chunk at most, by default. The search is bound by numpy's
            per-call cost (see the module docstring), so larger chunks are cheaper: measured
            (CPU s, 2 threads, same answers) PR2 100k targets 1.38-1.50 at 16384, 1.22-1.25 at
            25000 or 50000; Fetch 30k targets 1.73 at 4096 (the old default), 1.34 at 8192,
            1.13 at 15000; 60k 2.20 at 15000, 2.04 at 30000 (peak memory +83 MB with reasons).
            A batch of at least MIN_SPLIT x threads poses is split over the threads even when
            it is smaller than one chunk.
        pan_radius: [m] the pan search runs only where the wrist centre is this close to the
            pan axis, or where the roll search came within `pan_near_miss` [rad-eq] of a
            solution. Measured (soft limits, 100k mixed targets, seeds 2014, 7, 99): every pose
            the PR2's pan search rescued was within 0.27 m or a near miss, so 0.3 m (it ran on
            38 % fewer poses than with 0.55, for the same answers; the pan grid was 23 % of all
            evaluated rows for ~20 poses); Fetch's rescues reach 0.48 m, so 0.55 there.
        few: calls of at most this many poses try each pose on Python floats first
            (`robots.reachability.small`: the seed, the pose library, the reach test; the same
            answers), and search only the poses left; 0 turns that off.
    """

    grid: tuple[int, ...]
    pan_grid: tuple[int, ...]
    split: tuple[int, ...]
    levels: int
    beam: int
    lipschitz: float
    library_k: int = 3
    pan_radius: float = 0.55
    pan_near_miss: float = 0.05
    chunk: int = 32768
    few: int = 16


def search_plan(arm: ArmChain) -> SearchPlan:
    """The plan used for `arm` (measured against the reference solver; see the benchmark)."""
    if arm.kinds[0] == "pz":  # Fetch: torso x roll
        return SearchPlan(grid=(3, 8), pan_grid=(3, 6), split=(3, 3), levels=4, beam=6,
                          lipschitz=3.0)
    return SearchPlan(grid=(8,), pan_grid=(6,), split=(4,), levels=4, beam=5, lipschitz=2.0,
                      pan_radius=0.3)


@dataclass(frozen=True, slots=True)
class _Search:
    """One parameterisation of the free values: per dimension the range and scale, the q
    columns they are, and the closed form that takes them (its last free value)."""

    name: str
    lo: FloatArray
    hi: FloatArray
    scale: FloatArray
    torso: bool
    columns: tuple[int, ...]
    solve: Callable[..., tuple[FloatArray, FloatArray]]


_SETUPS: dict[ArmChain, tuple[ArmGeometry, tuple[_Search, _Search], SmallArm | None]] = {}
_SETUPS_MAX = 64  # arms remembered (an ArmChain is frozen: its geometry never changes)


def _setup(arm: ArmChain) -> tuple[ArmGeometry, tuple[_Search, _Search], SmallArm | None]:
    """The closed form's geometry and searches of an arm, worked out once per arm object (the
    checks of `arm_geometry` cost more than solving a few poses)."""
    hit = _SETUPS.get(arm)
    if hit is None:
        g = arm_geometry(arm)
        searches = _searches(arm, g)
        hit = (g, searches, small_arm(arm, g, searches))
        if len(_SETUPS) >= _SETUPS_MAX:
            _SETUPS.pop(next(iter(_SETUPS)), None)
        _SETUPS[arm] = hit
    return hit


def _searches(arm: ArmChain, g: ArmGeometry) -> tuple[_Search, _Search]:
    out = []
    for name, k, fn in (("roll", g.offset + 2, evaluate), ("pan", g.offset, evaluate_pan)):
        if g.offset:
            out.append(_Search(name, np.array([arm.lower[0], arm.lower[k]]),
                               np.array([arm.upper[0], arm.upper[k]]),
                               np.array([TORSO_SCALE, 1.0]), True, (0, k), fn))
        else:
            out.append(_Search(name, np.array([arm.lower[k]]), np.array([arm.upper[k]]),
                               np.array([1.0]), False, (k,), fn))
    return out[0], out[1]


def pose_errors(arm: ArmChain, q: ArrayLike, R_target: FloatArray, p_target: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Position [m] and rotation [rad] errors of FK(q) against targets (R (N,3,3), p (N,3)).

    Evaluated FK_BLOCK rows at a time (per row independent, so the same bits as one pass; the
    FK's (3, 3, N) arrays of a block stay in the L2 cache: ~1/3 less CPU at 25,000 rows)."""
    q = np.asarray(q, dtype=np.float64)
    n = len(q) if q.ndim == 2 else 1
    if n <= FK_BLOCK:
        return _pose_errors(arm, q, R_target, p_target)
    perr, rerr = np.empty(n), np.empty(n)
    for i in range(0, n, FK_BLOCK):
        j = min(i + FK_BLOCK, n)
        perr[i:j], rerr[i:j] = _pose_errors(arm, q[i:j], R_target[i:j], p_target[i:j])
    return perr, rerr


def _pose_errors(arm: ArmChain, q: ArrayLike, R_target: FloatArray, p_target: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
    R, p = fk_matrices(arm, q)
    perr = np.linalg.norm(p - p_target, axis=1)
    cos = (np.einsum("nij,nij->n", R, R_target) - 1.0) * 0.5
    return perr, np.arccos(np.clip(cos, -1.0, 1.0))


def _wrapped_distance(arm: ArmChain, a: FloatArray, b: FloatArray) -> FloatArray:
    d = a - b
    cont = np.asarray(arm.continuous)
    d[:, cont] = np.mod(d[:, cont] + np.pi, 2 * np.pi) - np.pi
    return np.sqrt(np.nansum(d * d, axis=1))


class _Chunk:
    """The search state of one chunk of unique poses."""

    def __init__(self, arm: ArmChain, g: ArmGeometry, searches: tuple[_Search, _Search],
                 plan: SearchPlan, poses: FloatArray, seeds: FloatArray | None,
                 track: bool = False, guessed: tuple[FloatArray, FloatArray, FloatArray] | None
                 = None):
        self.arm, self.g, self.searches, self.plan = arm, g, searches, plan
        n = len(poses)
        self.R = geometry.quat_to_matrix(poses[:, 3:])
        self.p = poses[:, :3].copy()
        self.w, self.Rp = wrist_targets(g, self.R, self.p)
        self.seeds = seeds
        self.ok = np.zeros(n, bool)
        self.q = np.full((n, arm.dof), np.nan)
        # poses whose wrist centre no pan, torso and elbow can place are not searched at all;
        # the margin covers the tolerance (1 mm, plus 0.01 rad over the wrist-to-tool offset)
        margin = POSITION_TOLERANCE_M + ROTATION_TOLERANCE_RAD * g.d_ee + 1e-3
        torso = (float(arm.lower[0]), float(arm.upper[0])) if g.offset else None
        self.live = ~out_of_reach(g, self.w, torso, margin)
        self.best = np.full(n, np.inf)  # smallest violation seen per pose
        self.closest_v = np.full(n, np.inf)  # closest miss below POLISH_BELOW, and its q
        self.closest_q = np.full((n, arm.dof), np.nan)
        # `guessed`: the seed and library steps were run already (`small.solve_one`, on these
        # poses, none solved): their best, closest_v and closest_q; `run` goes on from there
        self.guessed = guessed is not None
        if guessed is not None:
            self.best, self.closest_v, self.closest_q = (x.copy() for x in guessed)
        # with `track` (reasons asked for): the search and free values of each pose's best grid
        # cell (the grids see every pose that the seed and library guesses leave unsolved)
        self.track = track
        if track:
            self.grid_best = np.full(n, np.inf)
            self.best_search = np.full(n, -1, np.int8)
            self.best_centre = np.full((n, len(searches[0].lo)), np.nan)

    def run(self) -> None:
        plan = self.plan
        if self.seeds is not None and not self.guessed:
            has = np.flatnonzero(np.isfinite(self.seeds).all(axis=1) & self.live)
            for sr in self.searches:
                has = has[~self.ok[has]]
                if has.size:
                    vals = np.clip(self.seeds[has][:, list(sr.columns)], sr.lo, sr.hi)
                    self._evaluate(sr, has, vals, refine_half=None, all_branches=True)
        if plan.library_k and not self.guessed:
            columns = tuple(sorted({c for sr in self.searches for c in sr.columns}))
            lib = pose_library(self.arm, columns, self.g.d_ee)
            todo = np.flatnonzero(~self.ok & self.live)
            vox = lib.voxels(self.R[todo], self.p[todo])
            # guess by guess, each tried in both searches, each only where still unsolved (a
            # guess looked up only for the poses the earlier ones left)
            for j in range(min(plan.library_k, lib.table.shape[0])):
                rows = np.flatnonzero(~self.ok[todo])
                if rows.size == 0:
                    break
                guess = lib.guess(vox, j, rows)
                for sr in self.searches:
                    left = ~self.ok[todo[rows]]
                    if not left.any():
                        break
                    pick = [columns.index(c) for c in sr.columns]
                    cells = guess[left][:, pick]
                    known = np.isfinite(cells).all(axis=1)
                    self._evaluate(sr, todo[rows][left][known], cells[known], refine_half=None)
        for sr, grid_size in zip(self.searches, (plan.grid, plan.pan_grid), strict=True):
            todo = np.flatnonzero(~self.ok & self.live)
            if sr.name == "pan":
                # the pan search is for wrist centres near the pan axis, where the roll search
                # is ill-conditioned (q0 moves ~1/rho as fast as q2), and for near misses of
                # the roll search (e.g. an elbow straight at its limit, where the roll does
                # not move the wrist centre and the pan form's nearest miss is the exact one)
                near = np.hypot(self.w[todo, 0], self.w[todo, 1]) < plan.pan_radius
                todo = todo[near | (self.best[todo] < plan.pan_near_miss)]
            if todo.size == 0:
                continue
            self._grid_search(sr, todo, grid_size)

    def _grid_search(self, sr: _Search, todo: NDArray[np.intp], grid_size: tuple[int, ...]
                     ) -> None:
        """Level 0: a regular grid of cell centres; then refine the promising cells."""
        plan = self.plan
        axes = [sr.lo[d] + (np.arange(k) + 0.5) / k * (sr.hi[d] - sr.lo[d])
                for d, k in enumerate(grid_size)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
        half = (sr.hi - sr.lo) / (2.0 * np.asarray(grid_size))
        cell_pose = np.repeat(todo, len(grid))
        centres = np.tile(grid, (len(todo), 1))
        split = np.asarray(plan.split)
        offs = [(np.arange(k) + 0.5) / k * 2.0 - 1.0 for k in split]
        sub = np.stack(np.meshgrid(*offs, indexing="ij"), axis=-1).reshape(-1, len(offs))
        for level in range(plan.levels + 1):
            keep = self._evaluate(sr, cell_pose, centres, refine_half=half)
            if level == plan.levels or keep is None:
                break
            cell_pose, centres = cell_pose[keep], centres[keep]
            # children: split each kept cell into prod(split) sub-cells
            centres = (centres[:, None, :] + sub[None, :, :] * half).reshape(-1, len(offs))
            cell_pose = np.repeat(cell_pose, len(sub))
            half = half / split

    def _evaluate(self, sr: _Search, cell_pose: NDArray[np.intp], centres: FloatArray,
                  refine_half: FloatArray | None, all_branches: bool = False
                  ) -> NDArray[np.intp] | None:
        """Evaluate cells; record solutions; return the cells to refine (None: none).

        A cell records its best branch; with `all_branches` (the seed's own free values) every
        branch that solves it, so the one nearest the seed wins (at a seed's free values
        several branches can be exact: elbow up / down, wrist flipped)."""
        plan = self.plan
        w = self.w[cell_pose]
        if sr.torso:
            w[:, 2] -= centres[:, 0]
        threshold = 0.0 if refine_half is None else \
            plan.lipschitz * float(np.max(refine_half * sr.scale))
        q, v = sr.solve(self.g, w, self.Rp, centres[:, -1], prune=max(threshold, SOLVED),
                        rows=cell_pose)
        rows = np.arange(len(v))
        if v.shape[1] == 2:  # np.argmin's answer (the first minimum, NaN first) in 3 passes
            v0, v1 = v[:, 0], v[:, 1]  # (contiguous rows of the branch-major storage)
            b = (~(v0 <= v1) & ~np.isnan(v0)).astype(np.intp)
            vmin = np.minimum(v0, v1)  # = v[rows, b]: violations are >= +0 or NaN
        else:
            b = np.argmin(v, axis=1)
            vmin = v[rows, b]
        np.minimum.at(self.best, cell_pose, vmin)
        if self.track and refine_half is not None:  # the grids cover every unsolved pose
            np.minimum.at(self.grid_best, cell_pose, vmin)
            hit = np.flatnonzero(vmin <= self.grid_best[cell_pose])
            self.best_search[cell_pose[hit]] = 0 if sr.name == "roll" else 1
            self.best_centre[cell_pose[hit]] = centres[hit]
        close = np.flatnonzero((vmin < POLISH_BELOW) & (vmin > SOLVED))
        close = close[np.isfinite(q[close, b[close], 4])]  # wrist evaluated (not pruned)
        if close.size:
            self._keep_closest(cell_pose[close], centres[close], q[close, b[close]], vmin[close])
        if all_branches:
            ci, bi = np.nonzero(v <= ACCEPT)
            if ci.size:
                self._record(cell_pose[ci], centres[ci], q[ci, bi], v[ci, bi] > SOLVED)
        else:
            solved = vmin <= ACCEPT
            if solved.any():
                self._record(cell_pose[solved], centres[solved], q[rows[solved], b[solved]],
                             vmin[solved] > SOLVED)
        if refine_half is None:
            return None
        live = (~self.ok[cell_pose]) & (vmin < threshold)
        idx = np.flatnonzero(live)
        if idx.size == 0:
            return None
        # best `beam` cells per pose
        order = idx[np.lexsort((vmin[idx], cell_pose[idx]))]
        poses_sorted = cell_pose[order]
        first = np.r_[0, np.flatnonzero(np.diff(poses_sorted)) + 1]
        rank = np.arange(len(order)) - np.repeat(first, np.diff(np.r_[first, len(order)]))
        return order[rank < plan.beam]

    def _keep_closest(self, cell_pose: NDArray[np.intp], centres: FloatArray,
                      q_arm: FloatArray, v: FloatArray) -> None:
        """Remember each pose's closest miss so far (for the final polish)."""
        order = np.lexsort((v, cell_pose))
        cp = cell_pose[order]
        first = order[np.r_[True, cp[1:] != cp[:-1]]]
        better = v[first] < self.closest_v[cell_pose[first]]
        first = first[better]
        q = q_arm[first]
        if self.g.offset:
            q = np.concatenate([centres[first, :1], q], axis=1)
        self.closest_v[cell_pose[first]] = v[first]
        self.closest_q[cell_pose[first]] = q

    def polish_inputs(self) -> tuple[NDArray[np.intp], FloatArray]:
        """The still-unsolved poses that came within POLISH_BELOW, and their closest misses."""
        todo = np.flatnonzero(~self.ok & np.isfinite(self.closest_v))
        return todo, self.closest_q[todo]

    def _record(self, cell_pose: NDArray[np.intp], centres: FloatArray, q_arm: FloatArray,
                approximate: BoolArray, q_full: FloatArray | None = None) -> None:
        """Keep, per pose, the first candidate (exact before approximate, then nearest the
        seed, then in cell order) that passes the FK and limit check."""
        arm, g = self.arm, self.g
        if q_full is not None:
            q = q_full
        else:
            q = np.concatenate([centres[:, :1], q_arm], axis=1) if g.offset else q_arm
        fresh = ~self.ok[cell_pose]
        cell_pose, q, approximate = cell_pose[fresh], q[fresh], approximate[fresh]
        if cell_pose.size == 0:
            return
        if self.seeds is not None:
            d = _wrapped_distance(arm, q, self.seeds[cell_pose])
            d = np.where(np.isfinite(d), d, 0.0)
            order = np.lexsort((d, approximate, cell_pose))
            cell_pose, q = cell_pose[order], q[order]
        elif approximate.any() or np.any(np.diff(cell_pose) < 0):
            order = np.lexsort((approximate, cell_pose))
            cell_pose, q = cell_pose[order], q[order]
        # every candidate of a pose in preference order; take the first that passes the FK check
        perr, rerr = pose_errors(arm, q, self.R[cell_pose], self.p[cell_pose])
        good = (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)
        good &= within_limits(arm, q, tol=0.0)
        idx = np.flatnonzero(good)
        if idx.size == 0:
            return
        cp = cell_pose[idx]
        first = np.r_[True, cp[1:] != cp[:-1]]
        self.ok[cp[first]] = True
        self.q[cp[first]] = q[idx[first]]


    def unsolved_state(self) -> tuple[NDArray[np.intp], FloatArray, FloatArray, FloatArray,
                                      FloatArray, NDArray[np.int8], FloatArray]:
        """The unsolved poses (indices into the chunk) and what `reasons.explain` needs of them:
        wrist centres and rotations in the pan frame, targets (R, p), and each one's nearest
        grid miss (search code, free values)."""
        u = np.flatnonzero(~self.ok)
        return (u, self.w[u], self.Rp[u], self.R[u], self.p[u], self.best_search[u],
                self.best_centre[u])


def _explain_all(arm: ArmChain, g: ArmGeometry, state: list[tuple[int, tuple]], n: int,
                 nw: int) -> tuple[NDArray[np.int8], FloatArray, FloatArray, BoolArray, FloatArray]:
    """Reasons (kind, reach_m, excess, beyond_hard, q_nearest) of n unique poses, from the
    unsolved-pose states of all chunks (offsets into the n poses first): one `explain` over all
    of them (per row independent; split over the threads), not one per chunk, as its cost is
    mostly numpy's per-call overhead on small arrays (the same reason as for the polish)."""
    kind = np.zeros(n, np.int8)
    reach_m = np.full(n, np.nan)
    excess = np.full((n, arm.dof), np.nan)
    beyond_hard = np.zeros((n, arm.dof), bool)
    q_near = np.full((n, arm.dof), np.nan)
    u = np.concatenate([lo + st[0] for lo, st in state])
    w, Rp, R_t, p_t, best_search, best_centre = (
        np.concatenate([st[k] for _, st in state]) for k in range(1, 7))
    if u.size == 0:
        return kind, reach_m, excess, beyond_hard, q_near
    split = np.array_split(np.arange(len(u)), nw if len(u) >= 256 * nw else 1)

    def part(rows: NDArray[np.intp]) -> tuple:
        def check(idx: NDArray[np.intp], q: FloatArray) -> BoolArray:
            perr, rerr = pose_errors(arm, q, R_t[rows[idx]], p_t[rows[idx]])
            return (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)

        return explain(arm, g, w[rows], Rp[rows], best_search[rows], best_centre[rows], check)

    if len(split) > 1:
        with ThreadPoolExecutor(max_workers=nw) as ex:
            outs = list(ex.map(part, split))
    else:
        outs = [part(split[0])]
    for full, k in zip((kind, reach_m, excess, beyond_hard, q_near), range(5), strict=True):
        full[u] = np.concatenate([o[k] for o in outs])
    return kind, reach_m, excess, beyond_hard, q_near


def _polish(arm: ArmChain, q: FloatArray, R_t: FloatArray, p_t: FloatArray
            ) -> tuple[BoolArray, FloatArray]:
    """Damped least squares from the closest misses q (K, dof) of still-unsolved poses.

    The closed form is exact, but reachable means within tolerance: a wrist centre just past
    full extension (< 1 mm) is reachable with the elbow straight at its limit, and no exact
    branch exists. A few batched DLS steps with limits clamped settle such poses; the FK check
    decides as for every other candidate. Run once over the misses of all chunks (per row
    independent: one call instead of one per chunk, as its cost is numpy's per-call overhead).

    Returns:
        (ok, q): ok (K,) where the polished q passes the FK and limit check.
    """
    lim = arm.limited
    lo = np.where(lim, arm.lower, -np.inf)
    hi = np.where(lim, arm.upper, np.inf)
    q = q.copy()
    for _ in range(POLISH_STEPS):
        R, p, J = fk_jacobian(arm, q)
        e = np.concatenate([p_t - p, _rotation_error(R_t, R)], axis=1)
        step = _dls_step(J, e)
        # joints at a limit that the step pushes outward are held (active set), so the
        # others do the work instead of fighting the clamp
        held = ((q <= lo) & (step < 0.0)) | ((q >= hi) & (step > 0.0))
        h = np.flatnonzero(held.any(axis=1))
        if h.size:  # re-solved only where a joint is held (each row's solve is its own)
            step[h] = _dls_step(J[h] * ~held[h, None, :], e[h])
        q = np.clip(q + step, lo, hi)
    cont = np.asarray(arm.continuous)
    q[:, cont] = np.mod(q[:, cont] + np.pi, 2 * np.pi) - np.pi
    perr, rerr = pose_errors(arm, q, R_t, p_t)
    good = (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)
    return good & within_limits(arm, q, tol=0.0), q


def _dls_step(J: FloatArray, e: FloatArray) -> FloatArray:
    """Damped least-squares joint steps (N, dof) for Jacobians (N, 6, dof), errors (N, 6)."""
    Jt = J.transpose(0, 2, 1)
    JJt = J @ Jt + POLISH_DAMPING * np.eye(6)
    return (Jt @ np.linalg.solve(JJt, e[:, :, None]))[:, :, 0]


def _rotation_error(R_target: FloatArray, R: FloatArray) -> FloatArray:
    """(N, 3) rotation vectors [rad] of R_target R^T (base frame)."""
    quat = geometry.quat_from_matrix(R_target @ R.transpose(0, 2, 1))
    v = quat[:, :3]
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, quat[:, 3])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return v * scale[:, None]


def _validate_seeds(arm: ArmChain, seeds: ArrayLike | None, n: int) -> FloatArray | None:
    if seeds is None:
        return None
    s = np.asarray(seeds, dtype=np.float64)
    if s.shape != (n, arm.dof):
        raise ValidationError.from_problems(
            "seeds", [("shape", s.shape, f"expected ({n}, {arm.dof}), NaN rows for no seed")])
    return s


def _unique_rows(P: FloatArray) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.intp]]:
    """Identical rows grouped: (unique rows, index of each one's first row, inverse map).

    Sorting by a random projection (equal rows project equally) and comparing neighbours
    exactly is 30x faster than `np.unique(axis=0)`; a projection tie between different rows
    only leaves them as separate groups.
    """
    key = P @ np.array([0.7548776662, 0.5698402910, 0.4301597090, 0.3247179572,
                        0.2451223338, 0.1850404160, 0.1396818124])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    tie = np.flatnonzero(same)
    if tie.size:  # whole rows compared only where the keys tie (gathering all of P cost 40 %)
        same[tie] = (P[order[tie + 1]] == P[order[tie]]).all(axis=1)
    start = np.r_[True, ~same]
    gid = np.cumsum(start) - 1
    inverse = np.empty(len(P), np.intp)
    inverse[order] = gid
    first = order[start]
    return P[first], first, inverse


@overload
def reachable(arm: ArmChain, poses: ArrayLike, seeds: ArrayLike | None = None, *,
              chunk: int | None = None, workers: int | None = None,
              plan: SearchPlan | None = None, reasons: Literal[False] = False
              ) -> tuple[BoolArray, FloatArray]: ...
@overload
def reachable(arm: ArmChain, poses: ArrayLike, seeds: ArrayLike | None = None, *,
              chunk: int | None = None, workers: int | None = None,
              plan: SearchPlan | None = None, reasons: Literal[True]
              ) -> tuple[BoolArray, FloatArray, Reasons]: ...
def reachable(arm: ArmChain, poses: ArrayLike, seeds: ArrayLike | None = None, *,
              chunk: int | None = None, workers: int | None = None,
              plan: SearchPlan | None = None, reasons: bool = False
              ) -> tuple[BoolArray, FloatArray] | tuple[BoolArray, FloatArray, Reasons]:
    """Which poses the arm can reach within joint limits, with one joint solution each, and on
    request why the others are not reachable.

    Args:
        arm: an arm of `robots.load_robot(...)`.
        poses: (N, 7) end-effector targets in `arm.base_frame`: x, y, z [m], qx, qy, qz, qw.
        seeds: optional (N, arm.dof) joint values near which a solution is preferred (a recorded
            joint pose, a neighbouring step's solution); NaN rows mean no seed. Of identical
            poses, the first one's seed is used.
        chunk: unique poses solved at a time (bounds memory; the answer does not depend on
            it); default: the plan's.
        workers: threads (default: min(2, CPU count)).
        plan: search plan (default `search_plan(arm)`).
        reasons: also return a `Reasons` (robots.reachability.reasons): for each unreachable
            pose, outside the arm's reach by how many metres, or the joint limits that block
            it. ok and q are the same either way.

    Returns:
        (ok, q): ok (N,) bool; q (N, arm.dof) a solution within limits whose FK matches the
        target within 1 mm and 0.01 rad (re-checked in float64), NaN rows where ok is False.
        Continuous joints are reported in [-pi, pi). With `reasons`: (ok, q, Reasons).

    Raises:
        ValidationError: poses not (N, 7), non-finite, or with non-unit quaternions (every bad
            row named); seeds of the wrong shape.
    """
    P = _as_poses(poses)
    n = len(P)
    S = _validate_seeds(arm, seeds, n)
    plan = plan or search_plan(arm)
    chunk = plan.chunk if chunk is None else chunk
    if chunk < 1:
        raise ValidationError.from_problems("reachable", [("chunk", chunk, "must be >= 1")])
    if n == 0:
        empty = (np.zeros(0, bool), np.zeros((0, arm.dof)))
        return (*empty, empty_reasons(arm, 0)) if reasons else empty
    g, searches, small = _setup(arm)
    nw = workers or min(2, os.cpu_count() or 1)
    if n <= plan.few and small is not None:
        uniq, first, inverse = _unique_few(P)
        S_u = None if S is None else S[first]
        ok_u, q_u, why_u = _few(arm, g, searches, small, plan, uniq, S_u, chunk, nw, reasons)
    else:
        uniq, first, inverse = _unique_rows(P)
        S_u = None if S is None else S[first]
        ok_u, q_u, why_u = _batched(arm, g, searches, plan, uniq, S_u, chunk, nw, reasons)
    if why_u is None:
        return ok_u[inverse], q_u[inverse]
    kind, reach_m, excess, beyond_hard, q_near = why_u
    return ok_u[inverse], q_u[inverse], Reasons(arm.joint_names, arm.limits, kind[inverse],
                                                reach_m[inverse], excess[inverse],
                                                beyond_hard[inverse], q_near[inverse])


_Why = tuple[NDArray[np.int8], FloatArray, FloatArray, BoolArray, FloatArray]
_FEW_ROWS: Final = 64  # rows up to which poses are validated on Python floats


def _as_poses(poses: ArrayLike) -> FloatArray:
    """geometry.as_pose_array(poses, where="poses"), the same bits, on Python floats for a few
    valid rows of a float64 array (its numpy calls cost more than one pose's search); anything
    else, and every invalid input (for its error message), goes to as_pose_array itself."""
    if (isinstance(poses, np.ndarray) and poses.dtype == np.float64 and poses.ndim in (1, 2)
            and poses.shape[-1] == 7 and 0 < poses.size <= 7 * _FEW_ROWS):
        out = []
        for r in poses.reshape(-1, 7).tolist():
            x, y, z, w = r[3], r[4], r[5], r[6]
            norm = math.sqrt(x * x + y * y + z * z + w * w)  # np.linalg.norm's order
            if not (all(math.isfinite(v) for v in r) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
                return geometry.as_pose_array(poses, where="poses")
            out.append([r[0], r[1], r[2], x / norm, y / norm, z / norm, w / norm])
        return np.array(out)
    return geometry.as_pose_array(poses, where="poses")


def _unique_few(P: FloatArray) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.intp]]:
    """`_unique_rows` of a few rows, by a dict of their values (groups in order of first
    appearance; the answer of a group does not depend on the order)."""
    seen: dict[tuple[float, ...], int] = {}
    inverse = [seen.setdefault(tuple(row), len(seen)) for row in P.tolist()]
    if len(seen) == len(P):
        return P, np.arange(len(P)), np.arange(len(P))
    first = np.zeros(len(seen), np.intp)
    for i in range(len(P) - 1, -1, -1):
        first[inverse[i]] = i
    return P[first], first, np.asarray(inverse, np.intp)


def _few(arm: ArmChain, g: ArmGeometry, searches: tuple[_Search, _Search], small: SmallArm,
         plan: SearchPlan, uniq: FloatArray, S_u: FloatArray | None, chunk: int, nw: int,
         reasons: bool) -> tuple[BoolArray, FloatArray, _Why | None]:
    """A few unique poses: each through `small.solve_one` (the seed, the pose library and the
    reach test on Python floats), the ones it leaves undecided through `_batched` (the same
    answers as `_batched` on all of them: the search is per pose)."""
    n = len(uniq)
    ok = np.zeros(n, bool)
    q = np.full((n, arm.dof), np.nan)
    kind = np.zeros(n, np.int8)
    reach_m = np.full(n, np.nan)
    lib = None
    if plan.library_k:
        columns = tuple(sorted({c for sr in searches for c in sr.columns}))
        lib = pose_library(arm, columns, g.d_ee)
    margin = POSITION_TOLERANCE_M + ROTATION_TOLERANCE_RAD * g.d_ee + 1e-3  # as _Chunk's

    def distance(qs: list[list[float]], seed: list[float]) -> list[float]:
        d = _wrapped_distance(arm, np.array(qs), np.array([seed] * len(qs)))
        return np.where(np.isfinite(d), d, 0.0).tolist()

    seeds = None if S_u is None else S_u.tolist()
    rest = []
    guessed = []
    for i, pose in enumerate(uniq.tolist()):
        state, qi, gap, guess = solve_one(small, lib, plan.library_k, pose,
                                          None if seeds is None else seeds[i], margin, ACCEPT,
                                          POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD,
                                          POLISH_BELOW, reasons, distance)
        if state == 1:
            ok[i] = True
            q[i] = qi
        elif state == 0:
            if reasons:
                kind[i] = REASON_REACH
                reach_m[i] = gap
        else:
            rest.append(i)
            guessed.append(guess)
    why: _Why | None = None
    if reasons:
        why = (kind, reach_m, np.full((n, arm.dof), np.nan), np.zeros((n, arm.dof), bool),
               np.full((n, arm.dof), np.nan))
    if rest:
        r = np.asarray(rest, np.intp)
        cq = np.full((len(r), arm.dof), np.nan)
        for k, (_, _, q_close) in enumerate(guessed):
            if q_close is not None:
                cq[k] = q_close
        start = (np.array([b for b, _, _ in guessed]), np.array([v for _, v, _ in guessed]), cq)
        ok_r, q_r, why_r = _batched(arm, g, searches, plan, uniq[r], None if S_u is None else
                                    S_u[r], chunk, nw, reasons, guessed=start)
        ok[r], q[r] = ok_r, q_r
        if why is not None and why_r is not None:
            for full, part in zip(why, why_r, strict=True):
                full[r] = part
    return ok, q, why


def _batched(arm: ArmChain, g: ArmGeometry, searches: tuple[_Search, _Search],
             plan: SearchPlan, uniq: FloatArray, S_u: FloatArray | None, chunk: int, nw: int,
             reasons: bool, guessed: tuple[FloatArray, FloatArray, FloatArray] | None = None
             ) -> tuple[BoolArray, FloatArray, _Why | None]:
    """The batched search of unique poses: (ok, q, the reasons' arrays or None); `guessed`:
    the poses went through the seed and library steps already (see `_Chunk`)."""
    # equal chunks, as many as a multiple of the threads (7 chunks on 2 threads would leave one
    # thread idle for the last); none larger than `chunk`, and one per thread at least when
    # each gets MIN_SPLIT poses
    n_chunks = -(-len(uniq) // chunk)
    if nw > 1 and len(uniq) >= MIN_SPLIT * nw:
        n_chunks = max(n_chunks, nw)
    if nw > 1 and n_chunks > 1:
        n_chunks = -(-n_chunks // nw) * nw
    size = -(-len(uniq) // n_chunks)
    bounds = [(i, min(i + size, len(uniq))) for i in range(0, len(uniq), size)]

    def solve_chunk(b: tuple[int, int]) -> tuple:
        c = _Chunk(arm, g, searches, plan, uniq[b[0]:b[1]], None if S_u is None else S_u[b[0]:b[1]],
                   track=reasons, guessed=None if guessed is None else
                   (guessed[0][b[0]:b[1]], guessed[1][b[0]:b[1]], guessed[2][b[0]:b[1]]))
        c.run()
        todo, q0 = c.polish_inputs()
        # the chunk itself only when reasons are asked for (they are explained after the polish)
        return c.ok, c.q, todo + b[0], q0, (c if reasons else None)

    if nw > 1 and len(bounds) > 1:
        with ThreadPoolExecutor(max_workers=nw) as ex:
            parts = list(ex.map(solve_chunk, bounds))
    else:
        parts = [solve_chunk(b) for b in bounds]
    ok_u = np.concatenate([p[0] for p in parts])
    q_u = np.concatenate([p[1] for p in parts])
    todo = np.concatenate([p[2] for p in parts])
    if todo.size:
        q0 = np.concatenate([p[3] for p in parts])
        R_t = geometry.quat_to_matrix(uniq[todo, 3:])
        p_t = uniq[todo, :3]
        split = np.array_split(np.arange(len(todo)), nw if len(todo) >= 64 * nw else 1)

        def polish(rows: NDArray[np.intp]) -> tuple[BoolArray, FloatArray]:
            return _polish(arm, q0[rows], R_t[rows], p_t[rows])

        if len(split) > 1:
            with ThreadPoolExecutor(max_workers=nw) as ex:
                pol = list(ex.map(polish, split))
        else:
            pol = [polish(split[0])]
        good = np.concatenate([g_ for g_, _ in pol])
        q_pol = np.concatenate([q_ for _, q_ in pol])
        ok_u[todo[good]] = True
        q_u[todo[good]] = q_pol[good]
    if not reasons:
        return ok_u, q_u, None
    state = []
    for (lo, hi), p in zip(bounds, parts, strict=True):
        c = p[4]
        c.ok = ok_u[lo:hi]  # the polish's solutions are not explained
        state.append((lo, c.unsolved_state()))
    return ok_u, q_u, _explain_all(arm, g, state, len(uniq), nw)
