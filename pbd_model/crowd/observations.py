"""What a crowd did, as arrays: the same table for the 2014 workers and for simulated ones, so the
fit reads one and the validation compares both with the same code.

Per fix (row i): worker, action, position in the worker's order, seconds spent, difficulty (seed
steps unreachable in its query scenario), markers edited, complete (every step reachable in the
query scenario), confidence [percent], whether the approach direction was turned
(at least two landmark-relative steps whose position AND orientation turned about the landmark's
vertical axis by the same angle, more than `APPROACH_MIN_YAW_RAD`: what `worker` does).
Per step of a fix (row k, `step_fix[k]` = its fix): was the seed step unreachable, is it adjacent
(same arm and frame, next to) a seed-unreachable step, did it move, by how much (translation [m]
in the base frame, rotation [rad]) and at what angle to the direction toward its arm's shoulder.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from pbd_model import geometry
from pbd_model.crowd.worker import SeedArrays
from pbd_model.errors import ValidationError

__all__ = [
    "APPROACH_MIN_YAW_RAD",
    "MOVE_EPS_M",
    "ROTATION_EPS_RAD",
    "CrowdObservations",
    "StepObservations",
    "observe_steps",
]

MOVE_EPS_M = 1e-6  # [m] smaller position changes are round-off of the GUI, not edits
ROTATION_EPS_RAD = 1e-3  # [rad] a moved step "turned" when its orientation changed by more
APPROACH_MIN_YAW_RAD = 0.5  # [rad] landmark-relative positions turned this far about the landmark z
_APPROACH_MIN_RADIUS_M = 0.05  # [m] positions this close to the landmark axis say nothing about yaw
_APPROACH_MATCH_RAD = 0.3  # [rad] the orientation turned about z with the position, within this


def _frozen(a: ArrayLike, dtype: DTypeLike) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class StepObservations:
    """Per-step edit observations (see the module docstring); all (M,)."""

    step_fix: NDArray[np.int64]
    seed_unreachable: NDArray[np.bool_]
    adjacent: NDArray[np.bool_]
    moved: NDArray[np.bool_]
    translation_m: NDArray[np.float64]
    rotation_rad: NDArray[np.float64]
    shoulder_angle_rad: NDArray[np.float64]
    approach_changed_fix: NDArray[np.bool_]  # (T,) per fix, not per step

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            object.__setattr__(self, f.name, _frozen(v, np.asarray(v).dtype))


def observe_steps(
    seed: SeedArrays,
    landmark_poses: ArrayLike,
    fix_local: ArrayLike,
    seed_reachable: ArrayLike,
    shoulders_m: ArrayLike,
) -> StepObservations:
    """Edit observations of T fixes of one seed.

    Args:
        seed: the seed.
        landmark_poses: (T, L, 7) each fix's query scenario.
        fix_local: (T, J, 7) the fixes' poses in each step's frame (same frames as the seed).
        seed_reachable: (T, J) the seed's reachability in each query scenario.
        shoulders_m: (A, 3) each arm's shoulder point [m, base frame].
    """
    lm = np.asarray(landmark_poses, dtype=np.float64)
    fl = np.asarray(fix_local, dtype=np.float64)
    sr = np.asarray(seed_reachable, dtype=bool)
    t_n, j_n = sr.shape
    if fl.shape != (t_n, j_n, 7) or lm.shape[0] != t_n:
        raise ValidationError.from_problems(
            "observe_steps", [("shapes", (lm.shape, fl.shape, sr.shape), "(T, L, 7), (T, J, 7), (T, J)")]
        )
    seed_abs = seed.resolve(lm)
    tt = np.repeat(np.arange(t_n), j_n)
    jj = np.tile(np.arange(j_n), t_n)
    fix_abs = fl.copy()
    rel = seed.frame_landmark[jj] >= 0
    fix_abs_flat = fix_abs.reshape(-1, 7)
    fix_abs_flat[rel] = geometry.compose(lm[tt[rel], seed.frame_landmark[jj[rel]]], fl.reshape(-1, 7)[rel])
    sa = seed_abs.reshape(-1, 7)
    d = fix_abs_flat[:, :3] - sa[:, :3]
    trans = np.linalg.norm(d, axis=1)
    rot = geometry.angle_between(fix_abs_flat[:, 3:], sa[:, 3:])
    moved = (trans > MOVE_EPS_M) | (rot > ROTATION_EPS_RAD)
    to_sh = np.asarray(shoulders_m, dtype=np.float64)[seed.arm[jj]] - sa[:, :3]
    cos = (d * to_sh).sum(1) / np.maximum(trans * np.linalg.norm(to_sh, axis=1), 1e-12)
    ang = np.where(trans > MOVE_EPS_M, np.arccos(np.clip(cos, -1, 1)), np.nan)
    prev, nxt = seed.neighbours()
    un = ~sr
    adj = np.zeros((t_n, j_n), dtype=bool)
    for nb in (prev, nxt):
        has = nb >= 0
        adj[:, has] |= un[:, nb[has]]
    adj &= ~un
    # approach: landmark-relative positions turned about the landmark's z
    local_seed = np.broadcast_to(seed.local, (t_n, j_n, 7))
    ang_seed = np.arctan2(local_seed[..., 1], local_seed[..., 0])
    ang_fix = np.arctan2(fl[..., 1], fl[..., 0])
    signed = np.angle(np.exp(1j * (ang_fix - ang_seed)))
    radius = np.minimum(np.hypot(local_seed[..., 0], local_seed[..., 1]), np.hypot(fl[..., 0], fl[..., 1]))
    # ... and the orientation turned with them: the change is a rotation about z by the same angle
    q_rel = geometry.quat_multiply(fl[..., 3:], geometry.quat_conjugate(local_seed[..., 3:]))
    rpy = geometry.quat_to_rpy(q_rel)
    about_z = (np.abs(rpy[..., 0]) < _APPROACH_MATCH_RAD) & (np.abs(rpy[..., 1]) < _APPROACH_MATCH_RAD)
    same = np.abs(np.angle(np.exp(1j * (rpy[..., 2] - signed)))) < _APPROACH_MATCH_RAD
    turned = (
        (np.abs(signed) > APPROACH_MIN_YAW_RAD)
        & (radius > _APPROACH_MIN_RADIUS_M)
        & about_z
        & same
        & (seed.frame_landmark >= 0)[None]
    )
    approach = turned.sum(axis=1) >= 2
    return StepObservations(
        step_fix=tt.astype(np.int64),
        seed_unreachable=un.reshape(-1),
        adjacent=adj.reshape(-1),
        moved=moved,
        translation_m=trans,
        rotation_rad=rot,
        shoulder_angle_rad=ang,
        approach_changed_fix=approach,
    )


@dataclass(frozen=True, slots=True)
class CrowdObservations:
    """Per-fix observations (all (N,)), plus the per-step ones (`steps`, fix index = row here).

    `seconds` is NaN where unknown (a task never opened, or the last of a session without an
    end); `confidence` NaN where not given.
    """

    worker: NDArray[np.str_]
    action: NDArray[np.int64]
    position: NDArray[np.int64]
    seconds: NDArray[np.float64]
    difficulty: NDArray[np.int64]
    markers_edited: NDArray[np.int64]
    complete: NDArray[np.bool_]
    confidence: NDArray[np.float64]
    steps: StepObservations

    def __post_init__(self) -> None:
        n = np.asarray(self.worker).shape[0]
        problems = []
        for f in fields(self):
            if f.name == "steps":
                continue
            v = np.asarray(getattr(self, f.name))
            if v.shape != (n,):
                problems.append((f.name, v.shape, f"expected ({n},)"))
            object.__setattr__(self, f.name, _frozen(v, v.dtype))
        if self.steps.approach_changed_fix.shape != (n,):
            problems.append(
                ("steps.approach_changed_fix", self.steps.approach_changed_fix.shape, f"expected ({n},)")
            )
        if problems:
            raise ValidationError.from_problems("CrowdObservations", problems)

    @property
    def n_fixes(self) -> int:
        return int(self.worker.shape[0])

    def switch(self) -> NDArray[np.bool_]:
        """(N,) first task of a new action in the worker's order (rows need not be sorted)."""
        order = np.lexsort((self.position, self.worker))
        out = np.empty(self.n_fixes, dtype=bool)
        a, w = self.action[order], self.worker[order]
        s = np.ones(self.n_fixes, dtype=bool)
        if self.n_fixes > 1:
            s[1:] = (a[1:] != a[:-1]) | (w[1:] != w[:-1])
        out[order] = s
        return out

    def subset(self, rows: ArrayLike) -> CrowdObservations:
        """The observations of some fixes (boolean mask or indices), steps re-indexed."""
        idx = np.arange(self.n_fixes)[np.asarray(rows)]
        remap = np.full(self.n_fixes, -1, dtype=np.int64)
        remap[idx] = np.arange(idx.size)
        keep = remap[self.steps.step_fix] >= 0
        st = self.steps
        steps = StepObservations(
            step_fix=remap[st.step_fix[keep]],
            seed_unreachable=st.seed_unreachable[keep],
            adjacent=st.adjacent[keep],
            moved=st.moved[keep],
            translation_m=st.translation_m[keep],
            rotation_rad=st.rotation_rad[keep],
            shoulder_angle_rad=st.shoulder_angle_rad[keep],
            approach_changed_fix=st.approach_changed_fix[idx],
        )
        return CrowdObservations(
            worker=self.worker[idx],
            action=self.action[idx],
            position=self.position[idx],
            seconds=self.seconds[idx],
            difficulty=self.difficulty[idx],
            markers_edited=self.markers_edited[idx],
            complete=self.complete[idx],
            confidence=self.confidence[idx],
            steps=steps,
        )

    @staticmethod
    def concatenate(parts: list[CrowdObservations]) -> CrowdObservations:
        """Stack observations (e.g. of the three actions)."""
        if not parts:
            raise ValidationError.from_problems(
                "CrowdObservations.concatenate", [("parts", [], "at least one")]
            )
        offs = np.cumsum([0] + [p.n_fixes for p in parts[:-1]])
        st = [p.steps for p in parts]
        steps = StepObservations(
            step_fix=np.concatenate([s.step_fix + o for s, o in zip(st, offs, strict=True)]),
            **{
                f.name: np.concatenate([getattr(s, f.name) for s in st])
                for f in fields(StepObservations)
                if f.name != "step_fix"
            },
        )
        return CrowdObservations(
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(CrowdObservations)
                if f.name != "steps"
            },
            steps=steps,
        )
