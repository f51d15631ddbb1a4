"""Query selection for a simulated study: a candidate pool, the paper's balanced batch, and
incremental selection in rounds.

Pool: `pbd_model.active`'s prior and discard rules (overlap, all reachable, none reachable), drawn
in batches until every difficulty level asked holds `per_level` candidates or `max_draws` ran out
(levels beyond an action's range are not collected: the paper asked 1-3 / 1-5).

Batch (the paper): `active.select_balanced` over the levels, W * K queries; sorted by difficulty
and dealt so that each worker's k-th task of an action comes from the k-th fifth of the
difficulty order (a worker's five scenarios range from easy to hard, as in the study).

Incremental (the paper's second limitation), in K rounds of W queries (a real crowd works in
parallel: one task per worker per round): each round picks, one after the other, the candidates
with the largest expected number of not-yet-covered targets under `active.pattern_generalisation`
(within a round each pick discounts what earlier picks are expected to cover); the round's W
workers fix them (the simulated crowd); the OBSERVED reachability of those fixes in the targets
updates the coverage before the next round; candidates whose own scenario is covered are not
asked. Targets are the pool's scenarios (a random subset of at most `max_targets`), never the
test scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pbd_model import active
from pbd_model.crowd import EditParameters, FixBatch, PoseOracle, SeedArrays, simulate_fixes
from pbd_model.errors import ValidationError

__all__ = [
    "QueryPool",
    "assign_batch",
    "fix_reachability",
    "incremental_queries",
    "sample_pool",
]


@dataclass(frozen=True, slots=True)
class QueryPool:
    """Candidates: (N, L, 7) landmark poses, (N, J) seed reachability, (N,) difficulty."""

    landmark_poses: np.ndarray
    seed_reachable: np.ndarray
    difficulty: np.ndarray
    n_drawn: int
    discarded: dict[str, int] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.difficulty.shape[0])


def _seed_reach(seed: SeedArrays, poses: np.ndarray, oracle: PoseOracle) -> np.ndarray:
    """(T, J) seed reachability; base-frame steps (equal in every scenario) asked once."""
    from pbd_model.crowd.worker import _seed_reachability

    return _seed_reachability(seed, seed.resolve(poses), oracle)


def sample_pool(
    seed: SeedArrays,
    landmark_dims: np.ndarray,
    settings: active.SamplerSettings,
    oracle: PoseOracle,
    levels: range,
    per_level: int,
    rng: np.random.Generator,
) -> QueryPool:
    """Draw candidates until each difficulty in `levels` holds `per_level` (module docstring)."""
    kept_p, kept_r, kept_d = [], [], []
    counts = dict.fromkeys(levels, 0)
    discarded = {r.value: 0 for r in active.DiscardReason}
    drawn = 0
    while drawn < settings.max_draws and min(counts.values()) < per_level:
        n = min(settings.batch_size, settings.max_draws - drawn)
        poses = active.sample_landmark_poses(settings, landmark_dims, n, rng)
        drawn += n
        overlap = active.landmarks_overlap(poses, landmark_dims)
        discarded["overlap"] += int(overlap.sum())
        ok = poses[~overlap]
        if ok.shape[0] == 0:
            continue
        reach = _seed_reach(seed, ok, oracle)
        why = active.classify_scenarios(np.zeros(ok.shape[0], bool), reach)
        for r in (active.DiscardReason.ALL_REACHABLE, active.DiscardReason.NONE_REACHABLE):
            discarded[r.value] += int((why == r).sum())
        diff = active.difficulty(reach)
        take = np.zeros(ok.shape[0], dtype=bool)
        for d in levels:  # a loop over <= 5 difficulty levels
            idx = np.flatnonzero((diff == d) & (why == None))  # noqa: E711 (object array)
            room = max(per_level - counts[d], 0)
            take[idx[:room]] = True
            counts[d] += min(room, idx.size)
        kept_p.append(ok[take])
        kept_r.append(reach[take])
        kept_d.append(diff[take])
    if not kept_p or sum(counts.values()) == 0:
        raise ValidationError.from_problems(
            "sample_pool", [("candidates", 0, f"no scenario of difficulty {list(levels)} in {drawn} draws")]
        )
    return QueryPool(
        np.concatenate(kept_p),
        np.concatenate(kept_r),
        np.concatenate(kept_d).astype(np.int64),
        drawn,
        discarded,
    )


def assign_batch(
    pool: QueryPool, workers: int, per_worker: int, levels: range, rng: np.random.Generator
) -> np.ndarray:
    """(W, K) pool indices: a balanced batch dealt to workers (module docstring).

    When the pool holds fewer candidates than W * K (sampling stopped at its draw limit), the
    balanced selection is repeated: several workers fix the same scenario.

    Raises:
        ValidationError: the pool holds no candidate of the levels.
    """
    budget = workers * per_worker
    chosen = active.select_balanced(pool.difficulty, budget, rng, levels=np.array(list(levels)))
    if chosen.size == 0:
        raise ValidationError.from_problems("assign_batch", [("candidates", 0, f"levels {list(levels)}")])
    if chosen.size < budget:
        reps = -(-budget // chosen.size)
        chosen = np.concatenate([rng.permutation(chosen) for _ in range(reps)])[:budget]
    order = chosen[np.argsort(pool.difficulty[chosen], kind="stable")]
    slots = order.reshape(per_worker, workers)  # slot k: the k-th fifth of the difficulty order
    return np.stack([rng.permutation(s) for s in slots], axis=1)  # (W, K)


def fix_reachability(
    seed: SeedArrays, fix_local: np.ndarray, targets: np.ndarray, oracle: PoseOracle
) -> np.ndarray:
    """(F, S) fix f reachable (every step) in target scenario s.

    A fix's base-frame steps are the same in every target: they are asked once per fix, and only
    fixes whose base steps are all reachable have their landmark-relative steps asked per target.
    """
    from pbd_model import geometry

    f_n = fix_local.shape[0]
    s_n = targets.shape[0]
    rel = seed.frame_landmark >= 0
    base = ~rel
    ok_base = np.ones(f_n, dtype=bool)
    if base.any():
        b = np.asarray(oracle(np.tile(seed.arm[base], f_n), fix_local[:, base].reshape(-1, 7)), dtype=bool)
        ok_base = b.reshape(f_n, -1).all(axis=1)
    out = np.zeros((f_n, s_n), dtype=bool)
    live = np.flatnonzero(ok_base)
    if not rel.any():
        out[live] = True
        return out
    if live.size == 0:
        return out
    lm = targets[:, seed.frame_landmark[rel]]  # (S, R, 7)
    poses = geometry.compose(lm[None], fix_local[live][:, None][:, :, rel])  # (F', S, R, 7)
    arm = np.tile(seed.arm[rel], live.size * s_n)
    ok = np.asarray(oracle(arm, poses.reshape(-1, 7)), dtype=bool)
    out[live] = ok.reshape(live.size, s_n, -1).all(axis=2)
    return out


@dataclass(frozen=True, slots=True)
class IncrementalResult:
    """Chosen (W, K) pool indices, the fixes (rows w * K + k), coverage after each query."""

    assignment: np.ndarray
    fixes: FixBatch
    coverage: np.ndarray
    targets: np.ndarray


def incremental_queries(
    seed: SeedArrays,
    pool: QueryPool,
    workers: int,
    per_worker: int,
    skill: np.ndarray,
    oracle: PoseOracle,
    shoulders_m: np.ndarray,
    params: EditParameters,
    rng: np.random.Generator,
    *,
    max_targets: int = 400,
) -> IncrementalResult:
    """K rounds of W queries chosen with the coverage model and answered by the simulated crowd."""
    n = pool.size
    if n < workers * per_worker:
        raise ValidationError.from_problems(
            "incremental_queries", [("candidates", n, f">= {workers * per_worker} needed")]
        )
    t_idx = np.sort(rng.permutation(n)[: min(max_targets, n)])
    targets = pool.landmark_poses[t_idx]
    unreach = ~pool.seed_reachable
    g = active.pattern_generalisation(unreach, unreach[t_idx])  # (N, Nt)
    target_of = np.full(n, -1, dtype=np.int64)
    target_of[t_idx] = np.arange(t_idx.size)
    covered = np.zeros(t_idx.size, dtype=bool)
    asked = np.zeros(n, dtype=bool)
    chosen = np.empty((per_worker, workers), dtype=np.int64)
    batches: list[FixBatch] = []
    curve = [0.0]
    for k in range(per_worker):  # K rounds (the crowd answers between rounds)
        weight = (~covered).astype(np.float64)
        solved = np.where(target_of >= 0, covered[np.maximum(target_of, 0)], False)
        free = ~asked & ~solved
        if free.sum() < workers:
            free = ~asked  # too few unsolved candidates left: allow solved ones
        for w in range(workers):  # greedy picks within a round, one matrix-vector product each
            gain = np.where(free, g @ weight, -np.inf)
            best = np.flatnonzero(gain == gain.max())
            q = int(best[rng.integers(best.size)])
            chosen[k, w] = q
            free[q] = False
            asked[q] = True
            weight *= 1.0 - g[q]
        qs = chosen[k]
        batch = simulate_fixes(seed, pool.landmark_poses[qs], skill, oracle, shoulders_m, params, rng)
        reach = fix_reachability(seed, batch.local, targets, oracle)  # (W, Nt)
        cum = np.logical_or.accumulate(reach, axis=0) | covered[None]
        curve.extend(cum.mean(axis=1).tolist())
        covered = cum[-1]
        batches.append(batch)
    # rows w * K + k: reorder the round-major fixes into worker-major
    stacked = FixBatch.concatenate(batches)  # row k * W + w
    order = (np.arange(per_worker)[None, :] * workers + np.arange(workers)[:, None]).reshape(-1)
    return IncrementalResult(chosen.T.copy(), stacked.take(order), np.asarray(curve), t_idx)
