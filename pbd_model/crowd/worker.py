"""The simulated crowd worker: fixes a seed in query scenarios the way a person does in the GUI.

What the worker sees (the crowd-fixes paper's GUI): the seed resolved in the query scenario, the
unreachable markers grey, and after every change the colours again - a reachability oracle
passed in as a callable, `oracle(arm_index (N,), T_base_gripper (N, 7)) -> (N,) bool`. What the
worker does, in this order, for every task at once (vectorised over tasks and steps; the only
Python loops are over attempt rounds, a handful):

1. Approach (with chance `p_approach` per task): turn every step relative to the landmark of
   the first unreachable landmark-relative step about that landmark's vertical axis, to the one
   of `approach_candidates` yaws that turns the most markers reachable (kept only if it helps):
   the paper's "changing the approach direction to an object".
2. Drag rounds (at most `max_attempts`): each unreachable marker is dragged toward the arm's
   shoulder (a person sees where the robot is) with direction noise, by a LogNormal length,
   sometimes also turned about one of its own axes (the GUI's rings); the colour is checked at
   `drag_increments` points along the drag; the worker stops at the first reachable one
   (`drag_end="first"`) or finishes the drag when its end is reachable (`"full"`, else backs off
   to the first reachable point).
   Before starting on a marker the worker may give up on the task (chance from
   `give_up_logit` + `give_up_skill` * skill): the rest stays unreachable, as the paper allowed.
3. Neighbours (chance `p_neighbour` per fixed marker): the adjacent steps of the same arm and
   frame get the same displacement (pre-grasp / lift follow the grasp), checked again; one that
   turns grey is fixed in the next round like any other.
4. Nudges (chance `p_other` per remaining step): a small random drag of a reachable step, kept
   only if it stays reachable (the paper: workers "may choose to modify other poses").

Frames: poses are moved in the base frame and stored back in each step's own frame
(T_landmark_gripper for landmark-relative steps), exactly as the GUI edits a step in its frame.
Every change is one gesture (`GestureLog`), so the event log gets one `StepMoved` per gesture.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model import geometry
from pbd_model.action import Demonstration, FrameKind
from pbd_model.crowd.params import EditParameters
from pbd_model.errors import ValidationError

__all__ = [
    "FixBatch",
    "GestureKind",
    "GestureLog",
    "PoseOracle",
    "SeedArrays",
    "simulate_fixes",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

PoseOracle = Callable[[IntArray, FloatArray], ArrayLike]
"""oracle(arm_index (N,) int, T_base_gripper (N, 7)) -> (N,) bool: reachable (the GUI's colour)."""

_BASE: Final = -1


class GestureKind(IntEnum):
    """What a gesture was (stored as the gesture id's suffix)."""

    APPROACH = 0
    DRAG = 1
    NEIGHBOUR = 2
    NUDGE = 3


def _frozen(a: ArrayLike, dtype: type | None = None) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class SeedArrays:
    """A seed as arrays: what the simulator needs, in the demonstration's flattened step order.

    Attributes:
        step_ids: (J,) step ids.
        arm_names: names of the arms, indexed by `arm`.
        arm: (J,) index into `arm_names`.
        landmark_ids: ids of the landmarks, indexed by `frame_landmark`.
        frame_landmark: (J,) landmark index of a landmark-relative step, -1 for the base frame.
        local: (J, 7) T_frame_gripper.

    Raises:
        ValidationError: inconsistent shapes or indices (named).
    """

    step_ids: tuple[str, ...]
    arm_names: tuple[str, ...]
    arm: IntArray
    landmark_ids: tuple[str, ...]
    frame_landmark: IntArray
    local: FloatArray

    def __post_init__(self) -> None:
        j = len(self.step_ids)
        arm = np.asarray(self.arm, dtype=np.int64)
        fl = np.asarray(self.frame_landmark, dtype=np.int64)
        local = geometry.as_pose_array(self.local, where="SeedArrays.local") if j else np.zeros((0, 7))
        problems: list[tuple[str, object, str]] = []
        if j == 0:
            problems.append(("step_ids", (), "a seed needs at least one step"))
        if arm.shape != (j,) or (j and (arm.min() < 0 or arm.max() >= len(self.arm_names))):
            problems.append(("arm", arm.tolist(), f"expected ({j},) indices into {self.arm_names}"))
        if fl.shape != (j,) or (j and (fl.min() < -1 or fl.max() >= len(self.landmark_ids))):
            problems.append(
                ("frame_landmark", fl.tolist(), f"expected ({j},) in -1..{len(self.landmark_ids) - 1}")
            )
        if local.shape != (j, 7):
            problems.append(("local.shape", local.shape, f"expected ({j}, 7)"))
        if problems:
            raise ValidationError.from_problems("SeedArrays", problems)
        object.__setattr__(self, "step_ids", tuple(self.step_ids))
        object.__setattr__(self, "arm", _frozen(arm))
        object.__setattr__(self, "frame_landmark", _frozen(fl))
        object.__setattr__(self, "local", _frozen(local))

    @property
    def n_steps(self) -> int:
        return len(self.step_ids)

    @classmethod
    def from_demonstration(
        cls, demo: Demonstration, arm_names: Sequence[str] = ("right", "left")
    ) -> SeedArrays:
        """From a `Demonstration` whose steps are relative to the base or a landmark.

        Raises:
            ValidationError: a step relative to another step (the 2014 GUI had no such frame).
        """
        steps = demo.all_steps
        bad = [s.id for s in steps if s.frame.kind is FrameKind.STEP]
        if bad:
            raise ValidationError.from_problems(
                f"seed {demo.id!r}",
                [("steps", bad, "step-relative frames are not simulated by the crowd model")],
            )
        lm_ids = tuple(demo.referenced_landmark_ids)
        names = tuple(arm_names)
        return cls(
            step_ids=demo.step_ids,
            arm_names=names,
            arm=np.array([names.index(s.arm.value) for s in steps]),
            landmark_ids=lm_ids,
            frame_landmark=np.array(
                [lm_ids.index(s.frame.target) if s.frame.kind is FrameKind.LANDMARK else -1 for s in steps]
            ),
            local=demo.local_poses,
        )

    def neighbours(self) -> tuple[IntArray, IntArray]:
        """(J,) index of the previous and next step of the same arm and frame, -1 if none."""
        j = self.n_steps
        prev = np.full(j, -1, dtype=np.int64)
        nxt = np.full(j, -1, dtype=np.int64)
        idx = np.arange(j)
        for a in np.unique(self.arm):  # a loop over the (at most two) arms
            rows = idx[self.arm == a]
            same = self.frame_landmark[rows[1:]] == self.frame_landmark[rows[:-1]]
            prev[rows[1:][same]] = rows[:-1][same]
            nxt[rows[:-1][same]] = rows[1:][same]
        return prev, nxt

    def resolve(self, landmark_poses: ArrayLike) -> FloatArray:
        """(T, J, 7) T_base_gripper of every step in T scenarios given (T, L, 7) landmark poses."""
        lm = _landmarks(landmark_poses, len(self.landmark_ids))
        t = lm.shape[0]
        out = np.broadcast_to(self.local, (t, self.n_steps, 7)).copy()
        rel = self.frame_landmark >= 0
        if rel.any():
            out[:, rel] = geometry.compose(lm[:, self.frame_landmark[rel]], self.local[rel][None])
        return out

    def to_local(
        self, landmark_poses: FloatArray, T_base_gripper: FloatArray, task: IntArray, step: IntArray
    ) -> FloatArray:
        """(N, 7) T_frame_gripper of base-frame poses of (task, step) pairs."""
        out = np.array(T_base_gripper, dtype=np.float64, copy=True)
        f = self.frame_landmark[step]
        rel = f >= 0
        if rel.any():
            out[rel] = geometry.relative(landmark_poses[task[rel], f[rel]], out[rel])
        return out


def _landmarks(landmark_poses: ArrayLike, n_l: int) -> FloatArray:
    lm = np.asarray(landmark_poses, dtype=np.float64)
    if lm.ndim != 3 or lm.shape[1:] != (n_l, 7):
        raise ValidationError.from_problems(
            "landmark_poses", [("shape", lm.shape, f"expected (T, {n_l}, 7) in the base frame")]
        )
    return lm


@dataclass(frozen=True, slots=True)
class GestureLog:
    """Every gesture of every task, one row each, in no particular order.

    Attributes:
        task, step: (G,) the task (row of the batch) and step index the gesture moved.
        order: (G,) order of the gesture within its task (sort by (task, order, step)).
        kind: (G,) `GestureKind`.
        local: (G, 7) the step's pose in its own frame after the gesture.
    """

    task: IntArray
    step: IntArray
    order: IntArray
    kind: IntArray
    local: FloatArray

    def sorted_rows(self) -> IntArray:
        """Row indices ordered by (task, order, step)."""
        return np.lexsort((self.step, self.order, self.task))


@dataclass(frozen=True, slots=True)
class FixBatch:
    """The outcome of `simulate_fixes` for T tasks of one seed.

    Attributes:
        local: (T, J, 7) the fixed demonstration's poses in each step's frame.
        seed_reachable: (T, J) the seed's reachability in each query scenario (its difficulty is
            the count of False).
        reachable: (T, J) the fix's reachability in its own query scenario.
        moved: (T, J) steps some gesture moved.
        gave_up: (T,) the worker gave up before every marker was reachable.
        gestures: the gesture log.
        oracle_poses: poses sent to the oracle (a cost figure).
    """

    local: FloatArray
    seed_reachable: BoolArray
    reachable: BoolArray
    moved: BoolArray
    gave_up: BoolArray
    gestures: GestureLog
    oracle_poses: int

    @property
    def difficulty(self) -> IntArray:
        return (~self.seed_reachable).sum(axis=1)

    @property
    def complete(self) -> BoolArray:
        """(T,) every step reachable in the query scenario."""
        return np.asarray(self.reachable.all(axis=1))

    @property
    def markers_edited(self) -> IntArray:
        return self.moved.sum(axis=1)

    @property
    def n_tasks(self) -> int:
        return int(self.local.shape[0])

    @staticmethod
    def concatenate(batches: Sequence[FixBatch]) -> FixBatch:
        """The tasks of several batches, in order (gesture task indices shifted)."""
        if not batches:
            raise ValidationError.from_problems("FixBatch.concatenate", [("batches", [], "at least one")])
        offs = np.cumsum([0] + [b.n_tasks for b in batches[:-1]])
        g = [b.gestures for b in batches]
        log = GestureLog(
            np.concatenate([x.task + o for x, o in zip(g, offs, strict=True)]),
            np.concatenate([x.step for x in g]),
            np.concatenate([x.order for x in g]),
            np.concatenate([x.kind for x in g]),
            np.concatenate([x.local for x in g]),
        )
        return FixBatch(
            local=np.concatenate([b.local for b in batches]),
            seed_reachable=np.concatenate([b.seed_reachable for b in batches]),
            reachable=np.concatenate([b.reachable for b in batches]),
            moved=np.concatenate([b.moved for b in batches]),
            gave_up=np.concatenate([b.gave_up for b in batches]),
            gestures=log,
            oracle_poses=sum(b.oracle_poses for b in batches),
        )

    def take(self, rows: ArrayLike) -> FixBatch:
        """The tasks `rows` (indices, in that order; gesture task indices renumbered)."""
        idx = np.asarray(rows, dtype=np.int64)
        pos = np.full(self.n_tasks, -1, dtype=np.int64)
        pos[idx] = np.arange(idx.size)
        keep = pos[self.gestures.task] >= 0
        g = self.gestures
        log = GestureLog(pos[g.task[keep]], g.step[keep], g.order[keep], g.kind[keep], g.local[keep])
        return FixBatch(
            self.local[idx],
            self.seed_reachable[idx],
            self.reachable[idx],
            self.moved[idx],
            self.gave_up[idx],
            log,
            self.oracle_poses,
        )


class _Oracle:
    """Counts poses and checks the oracle's answers."""

    def __init__(self, fn: PoseOracle):
        self.fn = fn
        self.poses = 0

    def __call__(self, arm: IntArray, poses: FloatArray) -> BoolArray:
        n = poses.shape[0]
        if n == 0:
            return np.zeros(0, dtype=bool)
        got = np.asarray(self.fn(arm, poses))
        if got.shape != (n,) or got.dtype != np.bool_:
            raise ValidationError.from_problems(
                "oracle", [("result", f"{got.dtype}{got.shape}", f"expected ({n},) bool")]
            )
        self.poses += n
        return got


def _axis_angle(axis: FloatArray, angle: FloatArray) -> FloatArray:
    half = 0.5 * angle[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _sigmoid(x: FloatArray) -> FloatArray:
    return 1.0 / (1.0 + np.exp(-x))


def _seed_reachability(seed: SeedArrays, T_abs: FloatArray, call: PoseOracle) -> BoolArray:
    """(T, J) reachability of resolved seed poses (T, J, 7): base-frame steps are the same in
    every scenario, so they are asked once, the landmark-relative ones per scenario."""
    t_n, j_n = T_abs.shape[:2]
    out = np.empty((t_n, j_n), dtype=bool)
    base = seed.frame_landmark < 0
    if base.any():
        out[:, base] = np.asarray(call(seed.arm[base], seed.local[base]), dtype=bool)[None]
    rel = ~base
    if rel.any():
        out[:, rel] = np.asarray(
            call(np.tile(seed.arm[rel], t_n), T_abs[:, rel].reshape(-1, 7)), dtype=bool
        ).reshape(t_n, -1)
    return out


class _Log:
    def __init__(self) -> None:
        self.parts: list[tuple[IntArray, IntArray, IntArray, IntArray, FloatArray]] = []

    def add(self, task: IntArray, step: IntArray, order: int, kind: GestureKind, local: FloatArray) -> None:
        if task.size:
            self.parts.append(
                (
                    task.astype(np.int64),
                    step.astype(np.int64),
                    np.full(task.size, order, dtype=np.int64),
                    np.full(task.size, int(kind), dtype=np.int64),
                    local,
                )
            )

    def build(self) -> GestureLog:
        if not self.parts:
            z = np.zeros(0, dtype=np.int64)
            return GestureLog(z, z, z, z, np.zeros((0, 7)))
        cols = list(zip(*self.parts, strict=True))
        return GestureLog(*(np.concatenate(c) for c in cols))


def simulate_fixes(
    seed: SeedArrays,
    landmark_poses: ArrayLike,
    skill: ArrayLike,
    oracle: PoseOracle,
    shoulders_m: ArrayLike,
    params: EditParameters,
    rng: np.random.Generator,
) -> FixBatch:
    """Simulate T workers' fixes of `seed`, one task per row (see the module docstring).

    Args:
        seed: the seed as arrays.
        landmark_poses: (T, L, 7) each task's query scenario (T_base_landmark).
        skill: (T,) the skill of the worker doing each task (standard normal across workers).
        oracle: the reachability the GUI shows (called with batches of many poses).
        shoulders_m: (A, 3) a point of each arm the worker drags toward [m, base frame]: the
            shoulder, which the GUI shows with the robot.
        params: the edit parameters.
        rng: the only source of randomness.

    Returns:
        The fixes, their reachability and every gesture.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValidationError.from_problems(
            "simulate_fixes", [("rng", type(rng).__name__, "a numpy Generator")]
        )
    lm = _landmarks(landmark_poses, len(seed.landmark_ids))
    t_n, j_n = lm.shape[0], seed.n_steps
    sk = np.asarray(skill, dtype=np.float64)
    sh = np.asarray(shoulders_m, dtype=np.float64)
    problems = []
    if sk.shape != (t_n,) or not np.isfinite(sk).all():
        problems.append(("skill", sk.shape, f"expected ({t_n},) finite"))
    if sh.shape != (len(seed.arm_names), 3) or not np.isfinite(sh).all():
        problems.append(("shoulders_m", sh.shape, f"expected ({len(seed.arm_names)}, 3) finite"))
    if problems:
        raise ValidationError.from_problems("simulate_fixes", problems)
    call = _Oracle(oracle)
    log = _Log()
    arm = seed.arm
    T_abs = seed.resolve(lm)
    reach0 = _seed_reachability(seed, T_abs, call)
    reach = reach0.copy()
    moved = np.zeros((t_n, j_n), dtype=bool)

    # 1. approach direction -----------------------------------------------------------------
    rel_steps = seed.frame_landmark >= 0
    un_rel = ~reach & rel_steps[None]
    do_app = (rng.random(t_n) < params.p_approach) & un_rel.any(axis=1)
    ti = np.flatnonzero(do_app)
    if ti.size and len(seed.landmark_ids):
        lm_of = seed.frame_landmark[np.argmax(un_rel[ti], axis=1)]
        group = seed.frame_landmark[None, :] == lm_of[:, None]  # (n, J)
        k = params.approach_candidates
        yaw = 2.0 * np.pi * np.arange(1, k) / k if k > 1 else np.zeros(0)
        if yaw.size:
            rz = _axis_angle(np.array([0.0, 0.0, 1.0]), yaw)  # (K-1, 4)
            rz_pose = np.concatenate([np.zeros((yaw.size, 3)), rz], axis=1)
            L = lm[ti[:, None], np.maximum(seed.frame_landmark, 0)[None]]  # (n, J, 7)
            local_in_l = geometry.relative(L, T_abs[ti])  # (n, J, 7)
            cand = geometry.compose(L[:, None], geometry.compose(rz_pose[None, :, None], local_in_l[:, None]))
            gi, gj = np.nonzero(group)
            ci = np.repeat(gi, yaw.size)
            ck = np.tile(np.arange(yaw.size), gi.size)
            cj = np.repeat(gj, yaw.size)
            ok = call(arm[cj], cand[ci, ck, cj])
            rc = np.broadcast_to(reach[ti][:, None, :], (ti.size, yaw.size, j_n)).copy()
            rc[ci, ck, cj] = ok
            count = rc.sum(axis=2)
            best = np.argmax(count, axis=1)
            better = count[np.arange(ti.size), best] > reach[ti].sum(axis=1)
            for_rows = np.flatnonzero(better)
            if for_rows.size:
                sel = group[for_rows]
                rr, jj = np.nonzero(sel)
                tt = ti[for_rows][rr]
                newp = cand[for_rows[rr], best[for_rows][rr], jj]
                T_abs[tt, jj] = newp
                reach[tt, jj] = rc[for_rows[rr], best[for_rows][rr], jj]
                moved[tt, jj] = True
                log.add(tt, jj, 0, GestureKind.APPROACH, seed.to_local(lm, newp, tt, jj))

    # 2. drag rounds ------------------------------------------------------------------------
    prev, nxt = seed.neighbours()
    active = np.ones(t_n, dtype=bool)
    attempted = np.zeros((t_n, j_n), dtype=bool)
    p_give = _sigmoid(params.give_up_logit + params.give_up_skill * sk)
    n_inc = params.drag_increments
    frac = np.arange(1, n_inc + 1) / n_inc
    for a in range(params.max_attempts):
        todo = ~reach & active[:, None]
        starting = todo & ~attempted
        n_start = starting.sum(axis=1)
        quit_ = (n_start > 0) & (rng.random(t_n) < 1.0 - (1.0 - p_give) ** n_start)
        active &= ~quit_
        todo &= active[:, None]
        attempted |= todo
        tt, jj = np.nonzero(todo)
        m = tt.size
        if m == 0:
            continue
        p0 = T_abs[tt, jj]
        direction = _unit(
            _unit(sh[arm[jj]] - p0[:, :3]) + params.direction_noise * rng.standard_normal((m, 3))
        )
        length = np.exp(params.drag_log_mean_m + params.drag_log_sd_m * rng.standard_normal(m))
        turn = rng.random(m) < params.p_rotate
        axis = np.eye(3)[rng.integers(0, 3, m)]
        angle = np.where(
            turn, np.exp(params.rotate_log_mean_rad + params.rotate_log_sd_rad * rng.standard_normal(m)), 0.0
        )
        angle *= rng.choice([-1.0, 1.0], m)
        cand = np.empty((m, n_inc, 7))
        cand[..., :3] = p0[:, None, :3] + frac[None, :, None] * (
            length[:, None, None] * direction[:, None, :]
        )
        rot = _axis_angle(axis[:, None, :], frac[None, :] * angle[:, None])  # (m, n, 4)
        cand[..., 3:] = geometry.quat_multiply(np.broadcast_to(p0[:, None, 3:], (m, n_inc, 4)), rot)
        ok = call(np.repeat(arm[jj], n_inc), cand.reshape(-1, 7)).reshape(m, n_inc)
        hit = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        if (
            params.drag_end == "full"
        ):  # finish the drag if it ends reachable, else back to the first good point
            stop = np.where(ok[:, -1], n_inc - 1, np.where(hit, first, n_inc - 1))
        else:  # "first": stop as soon as the colour turns
            stop = np.where(hit, first, n_inc - 1)
        newp = cand[np.arange(m), stop]
        T_abs[tt, jj] = newp
        reach[tt, jj] = hit
        moved[tt, jj] = True
        log.add(tt, jj, 1 + 3 * a, GestureKind.DRAG, seed.to_local(lm, newp, tt, jj))
        # 3. neighbours follow a fixed marker
        fixed = np.flatnonzero(hit & (rng.random(m) < params.p_neighbour))
        if fixed.size:
            delta_p = newp[fixed, :3] - p0[fixed, :3]
            delta_q = geometry.quat_multiply(geometry.quat_conjugate(p0[fixed, 3:]), newp[fixed, 3:])
            nb_t, nb_j, nb_dp, nb_dq = [], [], [], []
            for nb in (prev, nxt):  # two directions, not a loop over poses
                j2 = nb[jj[fixed]]
                okn = j2 >= 0
                okn[okn] &= ~todo[tt[fixed][okn], j2[okn]]
                nb_t.append(tt[fixed][okn])
                nb_j.append(j2[okn])
                nb_dp.append(delta_p[okn])
                nb_dq.append(delta_q[okn])
            nt, nj = np.concatenate(nb_t), np.concatenate(nb_j)
            if nt.size:
                key = np.unique(nt * j_n + nj, return_index=True)[1]
                nt, nj = nt[key], nj[key]
                dp, dq = np.concatenate(nb_dp)[key], np.concatenate(nb_dq)[key]
                q_old = T_abs[nt, nj]
                newn = np.concatenate([q_old[:, :3] + dp, geometry.quat_multiply(q_old[:, 3:], dq)], axis=1)
                T_abs[nt, nj] = newn
                reach[nt, nj] = call(arm[nj], newn)
                moved[nt, nj] = True
                log.add(nt, nj, 2 + 3 * a, GestureKind.NEIGHBOUR, seed.to_local(lm, newn, nt, nj))

    # 4. nudges of other steps (kept only if still reachable) ---------------------------------
    others = reach & ~moved & (rng.random((t_n, j_n)) < params.p_other)
    tt, jj = np.nonzero(others)
    if tt.size:
        m = tt.size
        d = _unit(rng.standard_normal((m, 3)))
        length = np.exp(params.drag_log_mean_m + params.drag_log_sd_m * rng.standard_normal(m))
        newp = T_abs[tt, jj].copy()
        newp[:, :3] += length[:, None] * d
        ok = call(arm[jj], newp)
        tt, jj, newp = tt[ok], jj[ok], newp[ok]
        T_abs[tt, jj] = newp
        moved[tt, jj] = True
        log.add(tt, jj, 1 + 3 * params.max_attempts, GestureKind.NUDGE, seed.to_local(lm, newp, tt, jj))

    all_t = np.repeat(np.arange(t_n), j_n)
    all_j = np.tile(np.arange(j_n), t_n)
    local = seed.to_local(lm, T_abs.reshape(-1, 7), all_t, all_j).reshape(t_n, j_n, 7)
    return FixBatch(
        local=local,
        seed_reachable=reach0,
        reachable=reach,
        moved=moved,
        gave_up=~active,
        gestures=log.build(),
        oracle_poses=call.poses,
    )
