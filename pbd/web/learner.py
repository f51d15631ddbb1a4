"""The robot learns while the crowd works: live coverage of an action's test scenarios and the
next query scenarios, chosen by `pbd_model.active`'s incremental strategy.

Per action of a published study (`ActionLearner`):
- candidates: a query pool drawn from the prior with the paper's discard rules
  (`pbd_model.queries.sample_pool`, settings stored in `StudyPublished`, so a restarted
  server draws the same pool);
- targets: the action's test scenarios (ScenarioSampled, purpose test);
- the model: `active.pattern_generalisation` of the seed's unreachable-step patterns;
- coverage: a test scenario is covered once some submitted fix is reachable in it (every step),
  checked for all test scenarios at once with the batched engine (`fix_reachability`), asked
  only about the steps the fix moved (the unmoved ones have the seed's answer);
- choosing: `active.next_query` on the model weighted by what is not covered yet and not
  expected from the tasks already handed out and still open (each open task q discounts the
  targets by 1 - g[q], as the simulator's rounds do); a candidate is asked once while unasked
  candidates remain, then the least-asked ones again (a candidate chosen for an entrant whose
  tasks are not in the log yet is held: counted as asked and open).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from pbd_model import active
from pbd_model.action import Demonstration, Scenario
from pbd_model.crowd import SeedArrays
from pbd_model.errors import ValidationError
from pbd_model.queries import QueryPool, fix_reachability, sample_pool
from pipelines.simulate.crowd_study import TABLE_CENTRES_X_M, TABLE_CENTRES_Y_M
from pipelines.simulate.oracle import RobotOracle
from robots.scenes import TABLE_2014_HEIGHT_M

__all__ = ["DEFAULT_PER_LEVEL", "ActionLearner", "default_settings", "pool_for"]

DEFAULT_PER_LEVEL: Final = 40  # candidates wanted per difficulty level
DEFAULT_MAX_DRAWS: Final = 20_000  # scenarios drawn at most per action (rare levels hold fewer)
MAX_LEVEL: Final = 5  # difficulties 1..5 asked (the paper: 1-3 for action 1, 1-5 for 2 and 3)

_POOLS: dict[tuple[str, str, bytes], QueryPool] = {}
_POOLS_LOCK = threading.Lock()


def default_settings(
    random_seed: int, per_level: int = DEFAULT_PER_LEVEL, max_draws: int = DEFAULT_MAX_DRAWS
) -> active.SamplerSettings:
    """The 2014 table rectangle of landmark centres and table height, as the simulator uses."""
    return active.SamplerSettings(
        x_min_m=TABLE_CENTRES_X_M[0],
        x_max_m=TABLE_CENTRES_X_M[1],
        y_min_m=TABLE_CENTRES_Y_M[0],
        y_max_m=TABLE_CENTRES_Y_M[1],
        table_height_m=TABLE_2014_HEIGHT_M,
        per_difficulty=per_level,
        random_seed=random_seed,
        max_draws=max_draws,
    )


def _levels(n_steps: int) -> range:
    return range(1, max(2, min(n_steps, MAX_LEVEL + 1)))


def pool_for(
    seed_id: str, arrays: SeedArrays, dims: np.ndarray, settings: active.SamplerSettings, oracle: RobotOracle
) -> QueryPool:
    """The candidate pool of a seed under `settings` (drawn once per process, then cached)."""
    key = (seed_id, json.dumps(settings.as_record(), sort_keys=True), arrays.local.tobytes())
    with _POOLS_LOCK:
        hit = _POOLS.get(key)
    if hit is not None:
        return hit
    pool = sample_pool(
        arrays, dims, settings, oracle, _levels(arrays.n_steps), settings.per_difficulty, settings.generator()
    )
    with _POOLS_LOCK:
        _POOLS[key] = pool
    return pool


@dataclass(frozen=True, slots=True)
class Candidate:
    """A query candidate: its index, landmark poses (L, 7), difficulty and unreachable steps."""

    index: int
    landmark_poses: np.ndarray
    difficulty: int
    unreachable_step_ids: tuple[str, ...]


class ActionLearner:
    """Live coverage and query choice for one action of a study (module docstring).

    Args:
        action: 1-based action number in the study.
        seed: the seed demonstration (steps relative to the base or a landmark).
        tests: the action's test scenarios.
        settings: the candidate sampler's settings.
        oracle: the batched engine over the robot's arms.

    Raises:
        ValidationError: a seed with step-relative frames, or no candidate in the draws.
    """

    def __init__(
        self,
        action: int,
        seed: Demonstration,
        tests: list[Scenario],
        settings: active.SamplerSettings,
        oracle: RobotOracle,
    ):
        self.action = action
        self.seed = seed
        self.arrays = SeedArrays.from_demonstration(seed, oracle.arm_names)
        self.dims = np.array([seed.landmark(lid).dims for lid in self.arrays.landmark_ids]).reshape(-1, 3)
        self.settings = settings
        self.oracle = oracle
        self.pool = pool_for(seed.id, self.arrays, self.dims, settings, oracle)
        self.test_ids = [t.id for t in tests]
        self.tests = self._poses(tests)
        if self.tests.shape[0]:
            r = oracle(
                np.tile(self.arrays.arm, self.tests.shape[0]), self.arrays.resolve(self.tests).reshape(-1, 7)
            )
            self.test_seed_reachable = np.asarray(r, dtype=bool).reshape(self.tests.shape[0], -1)
        else:
            self.test_seed_reachable = np.zeros((0, self.arrays.n_steps), dtype=bool)
        self.g = active.pattern_generalisation(~self.pool.seed_reachable, ~self.test_seed_reachable)
        self.covered = np.zeros(len(self.test_ids), dtype=bool)
        self.asked = np.zeros(self.pool.size, dtype=np.int64)
        self.open: dict[str, int] = {}  # task id -> candidate, while the task is not answered
        self._held: dict[str, int] = {}  # task id -> candidate chosen for it, not yet in the log
        self.fixes_checked = 0
        self._lock = threading.Lock()

    def _poses(self, scenarios: list[Scenario]) -> np.ndarray:
        out = np.zeros((len(scenarios), len(self.arrays.landmark_ids), 7))
        for i, sc in enumerate(scenarios):
            arrays = sc.pose_arrays()
            for k, lid in enumerate(self.arrays.landmark_ids):
                if lid not in arrays:
                    raise ValidationError.from_problems(
                        f"test scenario {sc.id!r}", [("landmarks", sorted(arrays), f"lacks {lid!r}")]
                    )
                out[i, k] = arrays[lid]
        return out

    # ------------------------------------------------------------------ choosing

    def candidate(self, index: int) -> Candidate:
        reach = self.pool.seed_reachable[index]
        ids = tuple(np.asarray(self.arrays.step_ids)[~reach].tolist())
        return Candidate(index, self.pool.landmark_poses[index], int(self.pool.difficulty[index]), ids)

    def choose(self, k: int, rng: np.random.Generator, hold: Sequence[str] | None = None) -> list[int]:
        """`k` candidates for the next worker. Not marked as asked (`mark_asked` does that when
        the task's events are applied), unless `hold` gives the `k` task ids they are for: then
        each is held for its task at once, counted as asked and open, within the same lock, so
        a second worker entering before the first's tasks are in the log is not given the same
        candidates (the module docstring's rule: a candidate is asked once while unasked ones
        remain); `mark_asked` of the task turns its hold into the mark, `release` drops it."""
        if hold is not None and len(hold) != k:
            raise ValueError(f"hold: {len(hold)} task ids for {k} candidates")
        with self._lock:
            weight = (~self.covered).astype(np.float64)
            for q in self.open.values():
                weight *= 1.0 - self.g[q]
            asked = self.asked.copy()
            picks: list[int] = []
            for _ in range(k):
                # the least-asked candidates, never one already picked for this worker while
                # the pool has others (a worker sees each of its scenarios once)
                other = np.ones(asked.size, dtype=bool)
                other[picks] = False
                if not other.any():
                    other[:] = True
                free = other & (asked == asked[other].min())
                q = active.next_query(self.g * weight[None, :], np.zeros_like(self.covered), free, rng)
                if q is None:  # no target at all: the least-asked candidates, uniformly
                    q = int(rng.choice(np.flatnonzero(free)))
                picks.append(q)
                asked[q] += 1
                weight = weight * (1.0 - self.g[q])
            for task_id, q in zip(hold or (), picks, strict=False):
                self._mark(task_id, q)
                self._held[task_id] = q
            return picks

    def _mark(self, task_id: str, index: int) -> None:
        self.asked[index] += 1
        self.open[task_id] = index

    def mark_asked(self, task_id: str, index: int) -> None:
        """The task's `TaskAssigned` applied: candidate `index` asked, the task open (once: a
        candidate `choose` held for this task is already counted)."""
        with self._lock:
            held = self._held.pop(task_id, None)
            if held == index:
                return
            if held is not None:  # (not the candidate held: count the one in the log)
                self.asked[held] -= 1
            self._mark(task_id, index)

    def release(self, task_id: str) -> None:
        """Drop the hold of a task whose events were not appended (no-op once marked)."""
        with self._lock:
            q = self._held.pop(task_id, None)
            if q is not None:
                self.asked[q] -= 1
                self.open.pop(task_id, None)

    def task_closed(self, task_id: str) -> None:
        with self._lock:
            self.open.pop(task_id, None)

    # ------------------------------------------------------------------ coverage

    def fix_coverage(self, fix: Demonstration) -> np.ndarray:
        """(T,) bool: the fix reachable (every step) in each test scenario (batched engine)."""
        if fix.step_ids != self.arrays.step_ids:
            raise ValidationError.from_problems(
                f"fix {fix.id!r}", [("step_ids", list(fix.step_ids), "differ from the seed's")]
            )
        if not self.test_ids:
            return np.zeros(0, dtype=bool)
        local = fix.local_poses
        # a step the fix left as in the seed (the same pose in the same frame, bit for bit) has
        # the seed's base-frame pose in every test scenario, so the seed's answer there
        # (`test_seed_reachable`, the same engine); the engine is asked only for the moved
        # steps, and only in the scenarios where every unmoved step is reachable
        same = (local == self.arrays.local).all(axis=1)
        live: np.ndarray = np.asarray(self.test_seed_reachable[:, same].all(axis=1))
        if same.all() or not live.any():
            return live
        a = self.arrays
        moved = SeedArrays(
            tuple(np.asarray(a.step_ids)[~same].tolist()),
            a.arm_names,
            a.arm[~same],
            a.landmark_ids,
            a.frame_landmark[~same],
            a.local[~same],
        )
        out = np.zeros(len(self.test_ids), dtype=bool)
        out[live] = fix_reachability(moved, local[~same][None], self.tests[live], self.oracle)[0]
        return out

    def add_coverage(self, reach: np.ndarray) -> None:
        with self._lock:
            self.covered |= reach
            self.fixes_checked += 1

    def coverage_by_difficulty(self) -> dict[int, tuple[int, int]]:
        """difficulty -> (covered, total) over the test scenarios."""
        diff = (~self.test_seed_reachable).sum(axis=1) if self.test_ids else np.zeros(0, np.int64)
        out = {}
        for d in sorted(set(diff.tolist())):
            m = diff == d
            out[int(d)] = (int(self.covered[m].sum()), int(m.sum()))
        return out
