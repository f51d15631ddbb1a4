"""Reachability of a fix's steps for the task page: the batched engine, a per-pose cache, and
the reason a step is unreachable.

`StepChecker.check(arms, poses, seeds)` answers every step of a fix in its scenario. Results are
cached per (arm, exact pose): an edit moves one step (and, through step frames, its dependents),
so only those poses miss the cache and reach the engine, in one batched call per arm that also
gives the reasons (one search, not a second one for the unreachable poses). No lock is held
while the engine runs.

Reasons: the engine's own (`robots.reachability.reachable(..., reasons=True)`): outside the
arm's reach by how many metres, or the joint limits that block the pose, named.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

import robots
from pbd_model import geometry
from robots.reachability import reachable
from robots.reachability.closed_form import arm_geometry

__all__ = ["CACHE_SIZE", "StepChecker", "StepReach", "reason_beyond_reach"]

CACHE_SIZE: Final = 200_000  # poses kept (about 200 B each)


@dataclass(frozen=True, slots=True)
class StepReach:
    """One step's answer: reachable, a joint solution [rad] (or None) and the reason (or None)."""

    reachable: bool
    joints: tuple[float, ...] | None
    reason: dict[str, Any] | None


def reason_beyond_reach(arm: robots.ArmChain, poses: np.ndarray) -> np.ndarray:
    """(N,) metres by which each pose's wrist centre lies beyond the arm's reach (<= 0: within).

    The wrist centre is `d_ee` behind the end-effector along its x axis; the arm reaches at most
    `a2 + a3` from the shoulder lift axis, which circles the pan axis at radius `a1`, height `h`.
    """
    g = _geometry(arm)
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
    x_axis = geometry.quat_to_matrix(P[:, 3:])[:, :, 0]
    wrist = P[:, :3] - g.d_ee * x_axis
    w = (wrist - g.p_base_pan) @ g.R_base_pan  # in the pan frame
    radial = np.hypot(w[:, 0], w[:, 1])
    return np.hypot(radial - g.a1, w[:, 2] - g.h) - (g.a2 + g.a3)


_GEOMETRY: dict[tuple[str, str], Any] = {}


def _geometry(arm: robots.ArmChain):
    key = (arm.robot, arm.name)
    g = _GEOMETRY.get(key)
    if g is None:
        g = _GEOMETRY[key] = arm_geometry(arm)
    return g


def _reasons(arm: robots.ArmChain, poses: np.ndarray) -> list[dict[str, Any]]:
    """The engine's reasons (`robots.reachability.reachable(..., reasons=True)`) as the task
    page's records: `beyond_reach` with the metres, `joint_limit` naming the blocking joints."""
    if len(poses) == 0:
        return []
    _, _, why = reachable(arm, poses, reasons=True)
    return _records(arm, why, range(len(poses)))


def _records(arm: robots.ArmChain, why, rows) -> list[dict[str, Any]]:
    """The page's reason records of `rows` of a `Reasons`."""
    names = why.kind_names()
    out: list[dict[str, Any]] = []
    for i in rows:
        kind = names[i]
        text = why.detail(i)
        if kind == "reach":
            out.append({"kind": "beyond_reach", "by_m": round(float(why.reach_m[i]), 3),
                        "text": f"beyond the {arm.name} arm's reach by {why.reach_m[i]:.2f} m"})
        elif kind == "limits":
            out.append({"kind": "joint_limit", "joints": list(why.blocking(i)), "text": text})
        elif kind == "unexplained":
            out.append({"kind": "unexplained", "text": text})
        else:  # solved on this call (the search is deterministic per pose; kept for safety)
            out.append({"kind": "joint_limit", "joints": [], "text": "at the edge of the joint limits"})
    return out


class StepChecker:
    """Reachability of steps with a bounded per-pose cache (thread-safe).

    Args:
        robot: robot name (`robots.load_robot`).
        cache_size: poses remembered.
    """

    def __init__(self, robot: str = "pr2", cache_size: int = CACHE_SIZE):
        self.robot = robots.load_robot(robot)
        self._cache: OrderedDict[tuple[str, bytes], StepReach] = OrderedDict()
        self._size = cache_size
        self._lock = threading.Lock()
        self.solved = 0  # poses sent to the engine (for tests and the benchmark)

    def check(
        self, arms: Sequence[str], poses: np.ndarray, seeds: Sequence[tuple[float, ...] | None] | None = None
    ) -> list[StepReach]:
        """Every step's answer; `poses` (N, 7) base frame, `arms` (N,) arm names."""
        P = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 7))
        keys = [(a, P[i].tobytes()) for i, a in enumerate(arms)]
        out: list[StepReach | None] = [None] * len(keys)
        with self._lock:
            for i, k in enumerate(keys):
                hit = self._cache.get(k)
                if hit is not None:
                    self._cache.move_to_end(k)
                    out[i] = hit
        missing = [i for i, r in enumerate(out) if r is None]
        by_arm: dict[str, list[int]] = {}
        for i in missing:
            by_arm.setdefault(arms[i], []).append(i)
        solved: dict[int, StepReach] = {}
        for name, rows in by_arm.items():
            arm = self.robot.arm(name)
            S = None
            if seeds is not None:
                S = np.full((len(rows), arm.dof), np.nan)
                for k, i in enumerate(rows):
                    s = seeds[i]
                    if s is not None and len(s) == arm.dof:
                        S[k] = s
            ok, q, why = reachable(arm, P[rows], S, workers=1, reasons=True)
            bad = [k for k in range(len(rows)) if not ok[k]]
            it = iter(_records(arm, why, bad) if bad else [])
            for k, i in enumerate(rows):
                if ok[k]:
                    solved[i] = StepReach(True, tuple(float(v) for v in q[k]), None)
                else:
                    solved[i] = StepReach(False, None, next(it))
            self.solved += len(rows)
        with self._lock:
            for i, r in solved.items():
                out[i] = r
                self._cache[keys[i]] = r
            while len(self._cache) > self._size:
                self._cache.popitem(last=False)
        return out  # type: ignore[return-value]  # every slot is filled: a cache hit or a solve
