"""The reachability matrix of one action, resolved once and solved once, in process or on Dask.

One pass over the action's (demonstration, scenario) pairs makes both tables that hold the
engine's answer: `reachability` (pair counts, `assets.reachability`) and `step_reachability`
(per step, with the reason, `assets.step_reachability`). Each pair's steps are resolved to base-
frame poses once (`projections.resolved_parts`, arrays per demonstration) and each distinct pose
is solved once, with its reason (`robots.reachable(..., reasons=True)`: the yes/no answer is the
same with or without reasons), so no asset asks the engine again for what another already asked.
The batch is solved on arrays (`_solve_parts`): a fix's unmoved step is the seed's pose bit for
bit and takes the seed's answer there; pair counts by `np.bincount`; only the rows the step table
keeps become a frame (the same tables as solving every resolved row, tested).

Partitioning: by action (the Dagster partition), and within an action by batches of whole
demonstrations (`plan_tasks`, about `TASK_ROWS` resolved step rows each). A task resolves its
demonstrations in every scenario of the matrix, solves them and reduces them to the pair counts
and the kept step rows; the tables are sorted after the tasks are gathered, so they do not
depend on how the demonstrations were batched nor on which process solved a batch.

In process (`client=None`), the batches share one `ReasonCache` across the action (a fix's
unmoved steps are the seed's exact poses: answered without the engine). On Dask, each task has
its own cache (the seed-like poses of its demonstrations are solved once per task: some
thousand poses, against a million rows a task), the action's tables are scattered to the
workers once, and the driver gathers the tasks' results in order. On this machine's cores
(`LocalPool`, the asset's default without Dask: `$PBD_MATRIX_WORKERS` processes, else min(2,
CPU count)), an action of at least `POOL_MIN_ROWS` rows is split into `POOL_TASKS_PER_WORKER`
tasks a worker process or more (at most `POOL_TASK_ROWS` rows a task: a task's step rows come back
whole, and the caller drops each task's once written), each process keeping one cache for the
action across its tasks, and the
next action's tasks are queued behind the current one's (`LocalPool.next_action`). Why
processes and not threads: the engine spreads a large call over threads, but the matrix ran on
one core (CPU = wall) as its resolution, reason cache, reason texts and the engine's own
per-call bookkeeping hold the GIL. The engine is deterministic per pose, so all three give the
same tables bit for bit (`tests/assets/test_matrix_dask.py`; the 2014 study's with
`pbd bench study --compare`).
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from assets import projections
from assets import reachability as reach_table
from assets import step_reachability as step_table
from pbd_model.events.words import Purpose

__all__ = [
    "MATRIX_WORKERS_ENV",
    "TASK_ROWS",
    "LocalPool",
    "MatrixTables",
    "StreamedAction",
    "plan_tasks",
    "solve_action",
    "solve_task",
    "stream_action",
    "worker_usage",
]

TASK_ROWS = projections.BATCH_ROWS  # resolved step rows per task (a task's working set follows it)


@dataclass(frozen=True, slots=True)
class MatrixTables:
    """One action's `reachability` and `step_reachability` tables, and how many distinct poses
    the engine was asked about (`solved`) in how many tasks."""

    reachability: pl.DataFrame
    step_reachability: pl.DataFrame
    solved: int
    tasks: int


def _own_scenarios(demos: pl.DataFrame) -> pl.DataFrame:
    """(demo_id, _own): the query scenario each demonstration was made in (null for none)."""
    return demos.select("demo_id", _own="task_scenario_id").unique("demo_id")


def _demo_rows(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str) -> list[tuple[str, int]]:
    """(demo_id, resolved step rows of the matrix) of the action's demonstrations with any, in
    demo id order: the seed's steps in every scenario, every other's in the test scenarios and
    its own."""
    d = demos.filter(pl.col("action_id") == action_id)
    sc = scenarios.filter(pl.col("action_id") == action_id).unique("scenario_id", keep="first")
    if d.height == 0 or sc.height == 0:
        return []
    seed = reach_table.seed_of_action(demos, scenarios, action_id)
    n_all, n_test = sc.height, sc.filter(pl.col("purpose") == Purpose.TEST).height
    ids = set(sc["scenario_id"].to_list())
    steps = d.group_by("demo_id").agg(n=pl.len(), own=pl.col("task_scenario_id").first()).sort("demo_id")
    out = []
    for demo_id, n, own in steps.iter_rows():
        m = n_all if demo_id == seed else n_test + (1 if own in ids else 0)
        if m:
            out.append((demo_id, n * m))
    return out


def plan_tasks(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str,
               task_rows: int = TASK_ROWS) -> list[list[str]]:
    """The action's demonstrations in batches of whole demonstrations, in demo id order, each of
    about `task_rows` resolved step rows of the matrix (at least one demonstration a batch): the
    seed's steps in every scenario, every other's in the test scenarios and its own."""
    return _split(_demo_rows(demos, scenarios, action_id), task_rows)


def _split(demo_rows: list[tuple[str, int]], task_rows: int) -> list[list[str]]:
    out: list[list[str]] = []
    batch: list[str] = []
    rows = 0
    for demo_id, n in demo_rows:
        batch.append(demo_id)
        rows += n
        if rows >= task_rows:
            out.append(batch)
            batch, rows = [], 0
    if batch:
        out.append(batch)
    return out


_ARMS = ("left", "right")  # arm codes of `projections.ResolvedPart`


class _SeedAnswers:
    """The engine's answers (through the cache) for the seed's steps resolved in the action's
    scenarios, by (scenario position, seed step column), asked as they are first needed: a
    fix's unmoved step resolves to the seed's pose bit for bit (`ResolvedPart.seed_col`), so its
    answer is the seed's there, taken without hashing the row again."""

    def __init__(self, frame: projections.ResolvedAction, cache: step_table.ReasonCache) -> None:
        self.frame, self.cache = frame, cache
        shape = (0, 0) if frame.seed_abs is None else frame.seed_abs.shape[:2]
        self.n = shape[1]
        self.known = np.zeros(shape, bool)
        self.ok = np.zeros(shape, bool)
        self.kind = np.full(shape, None, dtype=object)
        self.detail = np.full(shape, None, dtype=object)
        self.blocking = np.full(shape, None, dtype=object)
        self.reach_m = np.full(shape, np.nan)

    def ensure(self, scen: np.ndarray, col: np.ndarray) -> None:
        need = ~self.known[scen, col]
        if not need.any():
            return
        assert self.frame.seed_abs is not None
        flat = np.unique(scen[need] * self.n + col[need])
        ss, cc = flat // self.n, flat % self.n
        arms = self.frame.seed_arms[cc]
        for a, name in enumerate(_ARMS):
            sel = np.flatnonzero(arms == a)
            if not sel.size:
                continue
            s_, c_ = ss[sel], cc[sel]
            poses = np.ascontiguousarray(self.frame.seed_abs[s_, c_], dtype=np.float64)
            c, pos = self.cache.lookup(name, poses)
            self.ok[s_, c_] = c["ok"][pos]
            self.kind[s_, c_] = c["kind"][pos]
            self.detail[s_, c_] = c["detail"][pos]
            self.blocking[s_, c_] = c["blocking"][pos]
            self.reach_m[s_, c_] = c["reach_m"][pos]
            self.known[s_, c_] = True


def _solve_parts(frame: projections.ResolvedAction, batches: Iterator[list[projections.ResolvedPart]],
                 cache: step_table.ReasonCache, ids: tuple, own: dict[str, str | None], seed: str | None,
                 scenarios: pl.DataFrame, action_id: str,
                 on_batch: Callable[[int], None] | None = None
                 ) -> Iterator[tuple[pl.DataFrame, pl.DataFrame]]:
    """(pair counts, step rows sorted as the table) of each batch of resolved demonstrations, as
    the batches come (one batch alive), on arrays: each row's answer is the seed's at its
    (scenario, column) when the row is the seed's pose (`_SeedAnswers`), else the cache's
    (`ReasonCache.lookup`, each distinct pose solved once); pair counts by `np.bincount`; only
    the rows the step table keeps (the seed's and each fix's in its own scenario whole, the
    unreachable ones of the others) are made into a frame. The same tables as resolving the
    rows (`projections.resolved_batches`) and solving them row by row, bit for bit."""
    seed_answers = _SeedAnswers(frame, cache)
    scenario_series = pl.Series(frame.scenario_ids, dtype=pl.String)
    arm_series = pl.Series(list(_ARMS), dtype=pl.String)
    position = {sid: i for i, sid in enumerate(frame.scenario_ids)}
    for batch in batches:
        if not batch:
            continue
        sizes = [len(b.idx) * len(b.step_ids) for b in batch]
        pose = np.concatenate([b.absolute.reshape(-1, 7) for b in batch])
        arm = np.concatenate([np.tile(b.arms, len(b.idx)) for b in batch])
        col = np.concatenate([np.tile(b.seed_col, len(b.idx)) for b in batch])
        scen = np.concatenate([np.repeat(b.idx, len(b.step_ids)) for b in batch])
        n_rows = len(pose)
        ok = np.zeros(n_rows, bool)
        kind = np.full(n_rows, None, dtype=object)
        detail = np.full(n_rows, None, dtype=object)
        blocking = np.full(n_rows, None, dtype=object)
        reach_m = np.full(n_rows, np.nan)
        shared = col >= 0
        if shared.any():
            rows = np.flatnonzero(shared)
            s_, c_ = scen[rows], col[rows]
            seed_answers.ensure(s_, c_)
            ok[rows] = seed_answers.ok[s_, c_]
            miss = rows[~ok[rows]]
            sm, cm = scen[miss], col[miss]
            kind[miss] = seed_answers.kind[sm, cm]
            detail[miss] = seed_answers.detail[sm, cm]
            blocking[miss] = seed_answers.blocking[sm, cm]
            reach_m[miss] = seed_answers.reach_m[sm, cm]
        other = np.flatnonzero(~shared)
        for a, name in enumerate(_ARMS):
            rows = other[arm[other] == a]
            if not rows.size:
                continue
            c, pos = cache.lookup(name, np.ascontiguousarray(pose[rows], dtype=np.float64))
            hit = c["ok"][pos]
            ok[rows] = hit
            miss, mpos = rows[~hit], pos[~hit]
            kind[miss] = c["kind"][mpos]
            detail[miss] = c["detail"][mpos]
            blocking[miss] = c["blocking"][mpos]
            reach_m[miss] = c["reach_m"][mpos]
        del pose
        # pairs: demonstration k of the batch in its scenario i (rows i * n .. i * n + n - 1)
        m_of = np.array([len(b.idx) for b in batch])
        n_of = np.array([len(b.step_ids) for b in batch])
        pair0 = np.r_[0, np.cumsum(m_of)[:-1]]
        pair = np.concatenate([np.repeat(np.arange(p0, p0 + m), n) for p0, m, n in
                               zip(pair0.tolist(), m_of.tolist(), n_of.tolist(), strict=True)])
        n_pairs = int(m_of.sum())
        miss_all = ~ok
        left = np.bincount(pair, weights=miss_all & (arm == 0), minlength=n_pairs).astype(np.int64)
        right = np.bincount(pair, weights=miss_all & (arm == 1), minlength=n_pairs).astype(np.int64)
        demo_names = pl.Series([b.demo_id for b in batch], dtype=pl.String)
        pair_demo = np.repeat(np.arange(len(batch)), m_of)
        pair_scen = np.concatenate([b.idx for b in batch])
        counts = pl.DataFrame({
            "demo_id": demo_names.gather(pl.Series(pair_demo)).cast(ids[0]),
            "scenario_id": scenario_series.gather(pl.Series(pair_scen)).cast(ids[1]),
            "unreachable_left": left,
            "unreachable_right": right,
            "unreachable_total": left + right,
        })
        # kept rows: the seed's and each fix's in its own scenario whole, the others' misses
        whole = np.concatenate([
            np.full(size, True) if b.demo_id == seed
            else np.repeat(b.idx == position.get(own.get(b.demo_id) or "", -1), len(b.step_ids))
            for b, size in zip(batch, sizes, strict=True)])
        keep = np.flatnonzero(whole | miss_all)
        demo_k = np.repeat(np.arange(len(batch)), sizes)[keep]
        step0 = np.r_[0, np.cumsum(n_of)[:-1]]
        step_code = np.concatenate([np.tile(np.arange(s0, s0 + len(b.step_ids)), len(b.idx))
                                    for s0, b in zip(step0.tolist(), batch, strict=True)])[keep]
        index_in_arm = np.concatenate([np.tile(b.index_in_arm, len(b.idx)) for b in batch])[keep]
        step_names = pl.Series([i for b in batch for i in b.step_ids], dtype=pl.String)
        whole_k = whole[keep]
        demo_col = demo_names.gather(pl.Series(demo_k))
        steps = pl.DataFrame({
            "action_id": pl.repeat(action_id, len(keep), dtype=pl.String, eager=True),
            "demo_id": demo_col,
            "scenario_id": scenario_series.gather(pl.Series(scen[keep])),
            "arm": arm_series.gather(pl.Series(arm[keep])),
            "step_index": pl.Series(index_in_arm, dtype=pl.Int64),
            "step_id": step_names.gather(pl.Series(step_code)),
            "reachable": pl.Series(ok[keep]),
            "reason_kind": pl.Series(kind[keep].tolist(), dtype=pl.String),
            "reason_detail": pl.Series(detail[keep].tolist(), dtype=pl.String),
            "reach_m": pl.Series(reach_m[keep], dtype=pl.Float64).fill_nan(None),
            "blocking_joints": pl.Series(blocking[keep].tolist(), dtype=pl.String),
            "grain": pl.Series(np.where(~whole_k, "unreachable", np.where(
                (demo_col == (seed or "")).to_numpy(), "seed", "own_scenario")), dtype=pl.String),
        })
        del ok, kind, detail, blocking, reach_m, whole, keep
        if on_batch is not None:
            on_batch(counts.height)
        yield counts, step_table.step_table([steps], scenarios, action_id, seed)


@dataclass(frozen=True, slots=True)
class _Portable:
    """A Dagster resource as its class and field values: Dagster's resources do not survive a
    pickle round trip (their config `Shape`), so the task carries these and rebuilds it."""

    cls: type
    fields: dict[str, Any]

    @classmethod
    def of(cls, resource: Any) -> _Portable:
        names = getattr(type(resource), "model_fields", {})
        return cls(type(resource), {k: getattr(resource, k) for k in names})

    def make(self) -> Any:
        return self.cls(**self.fields)


def solve_task(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, demo_ids: Sequence[str],
               robots: Any, robot: str) -> tuple[pl.DataFrame, pl.DataFrame, int]:
    """One Dask task: the pair counts and kept step rows of `demo_ids` (whole demonstrations of
    the action) and the distinct poses it solved. `robots` is the `RobotsResource` (its
    `reasons(robot, arm, poses)` is the engine; a stand-in robot overrides it)."""
    if isinstance(robots, _Portable):
        robots = robots.make()
    cache = step_table.ReasonCache(lambda arm, p: robots.reasons(robot, arm, p))
    return (*_task_tables(demos, scenarios, action_id, demo_ids, cache), cache.solved)


def _task_tables(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, demo_ids: Sequence[str],
                 cache: step_table.ReasonCache) -> tuple[pl.DataFrame, pl.DataFrame]:
    d = demos.filter(pl.col("action_id") == action_id)
    counts, steps = [], []
    for c, st in _action_batches(d, scenarios, action_id, cache, demo_ids):
        counts.append(c)
        steps.append(st)  # sorted per batch
    c = pl.concat(counts) if counts else pl.DataFrame()
    s = pl.concat(steps) if steps else pl.DataFrame()
    return c, s


def _action_batches(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str,
                    cache: step_table.ReasonCache, demo_ids: Sequence[str] | None = None,
                    on_batch: Callable[[int], None] | None = None
                    ) -> Iterator[tuple[pl.DataFrame, pl.DataFrame]]:
    """(pair counts, sorted step rows) per batch of the action's demonstrations (`demo_ids`, or
    all), resolved (`projections.resolved_parts`) and solved (`_solve_parts`)."""
    ids = reach_table.action_ids(demos, scenarios, action_id)
    seed = reach_table.seed_of_action(demos, scenarios, action_id)
    frame, batches = projections.resolved_parts(demos, scenarios, action_id, pairs="matrix",
                                                demo_ids=demo_ids)
    if frame is None:
        return
    d = demos.filter(pl.col("action_id") == action_id)
    own = dict(_own_scenarios(d).iter_rows())
    yield from _solve_parts(frame, batches, cache, ids, own, seed, scenarios, action_id, on_batch)


# ---------------------------------------------------------------- on this machine's other cores

MATRIX_WORKERS_ENV = "PBD_MATRIX_WORKERS"  # worker processes of `LocalPool` (1: in this process)
POOL_MIN_ROWS = 300_000  # resolved step rows below which an action is solved in this process
POOL_TASKS_PER_WORKER = 2  # tasks per worker process and action at least: the engine is cheaper
# per pose in larger calls (see robots.reachability.engine), and the last task's wait is short
POOL_TASK_ROWS = 2 * TASK_ROWS  # resolved step rows per pool task at most: a task's step rows
# travel back whole (at 3,100 workers a quarter of an action's was ~300 MB, held by the caller
# for every task of the action at once: 3.8 GB); each process keeps its cache across the
# action's tasks, so more tasks cost little

_WORKER_CACHE: dict[tuple[str, str, str], step_table.ReasonCache] = {}  # in a pool's process


def _pool_task(token: str, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str,
               demo_ids: Sequence[str], robots: _Portable, robot: str
               ) -> tuple[pl.DataFrame, pl.DataFrame, int]:
    """`solve_task` in a `LocalPool` process, with one `ReasonCache` per (pool, action, robot)
    kept across the action's tasks in this process (a fix's unmoved steps are the seed's poses:
    solved once per process, not once per task); the cache of an earlier action is dropped."""
    key = (token, action_id, robot)
    cache = _WORKER_CACHE.get(key)
    if cache is None:
        _WORKER_CACHE.clear()
        if "workers" in robots.fields:  # one engine thread: the pool's processes use the cores
            robots = _Portable(robots.cls, {**robots.fields, "workers": 1})
        engine = robots.make()
        cache = _WORKER_CACHE[key] = step_table.ReasonCache(lambda arm, p: engine.reasons(robot, arm, p))
    before = cache.solved
    return (*_task_tables(demos, scenarios, action_id, demo_ids, cache), cache.solved - before)


class LocalPool:
    """Worker processes on this machine for the matrix (`stream_action(..., pool=...)`): spawned
    (not forked: the caller has threads) when an action first needs them, shut down by `close`.
    The engine releases the GIL only inside its numpy calls, and the resolution, the cache and
    the reasons' texts hold it, so threads would not use a second core; processes do. Each
    worker gets tasks of whole demonstrations (`plan_tasks`) as Dask's do, so the tables are the
    same bit for bit as in this process.

    Args:
        workers: processes (default `$PBD_MATRIX_WORKERS`, else min(2, CPU count)); 1: none,
            everything in the caller's process.
    """

    def __init__(self, workers: int | None = None) -> None:
        if workers is None:
            env = os.environ.get(MATRIX_WORKERS_ENV, "").strip()
            if env and (not env.isdigit() or int(env) < 1):
                from pbd_model.errors import ValidationError

                raise ValidationError.from_problems(
                    "matrix", [(MATRIX_WORKERS_ENV, env, "must be a whole number >= 1")])
            workers = int(env) if env else min(2, os.cpu_count() or 1)
        self.workers = max(1, int(workers))
        self.token = f"{os.getpid()}-{id(self)}-{time.time_ns()}"
        self._ex: Any = None
        self.pending: dict[str, list[Any]] = {}  # futures of actions submitted ahead
        self.then: tuple[pl.DataFrame, pl.DataFrame, str, Any, str] | None = None

    def next_action(self, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, robots: Any,
                    robot: str) -> None:
        """Name the action the caller solves next (its inputs as for `stream_action`): its tasks
        are submitted as soon as the current action's are, so the workers go on to it without
        waiting for the current action's last task. The tables do not depend on it."""
        self.then = (demos, scenarios, action_id, robots, robot)

    def executor(self) -> Any:
        """The `ProcessPoolExecutor`, started on first use."""
        if self._ex is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._ex = ProcessPoolExecutor(max_workers=self.workers,
                                           mp_context=multiprocessing.get_context("spawn"))
        return self._ex

    def close(self) -> None:
        self.pending.clear()
        self.then = None
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _pool_plan(pool: LocalPool, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str
               ) -> list[list[str]] | None:
    """The action's tasks on the pool (`POOL_TASKS_PER_WORKER` a worker), or None when the action
    is too small for the pool (or the pool has one worker)."""
    demo_rows = _demo_rows(demos, scenarios, action_id)
    total = sum(n for _, n in demo_rows)
    if pool.workers < 2 or total < POOL_MIN_ROWS:
        return None
    per_task = min(POOL_TASK_ROWS, -(-total // (pool.workers * POOL_TASKS_PER_WORKER)))
    plan = _split(demo_rows, max(1, per_task))
    return plan if len(plan) >= 2 else None


def _pool_submit(pool: LocalPool, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str,
                 robots: Any, robot: str) -> list[Any] | None:
    """The futures of the action's tasks in plan order (submitted now), or None (see `_pool_plan`).
    `demos` and `scenarios` are the action's rows (as `stream_action` filters them)."""
    plan = _pool_plan(pool, demos, scenarios, action_id)
    if plan is None:
        return None
    ex = pool.executor()
    portable = _Portable.of(robots)
    return [ex.submit(_pool_task, pool.token, demos, scenarios, action_id, part, portable, robot)
            for part in plan]


def _pool_results(pool: LocalPool, demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str,
                  robots: Any, robot: str, on_pairs: Callable[[int], None] | None,
                  counter: dict[str, int]) -> Iterator[tuple[pl.DataFrame, pl.DataFrame]] | None:
    """`_results` on the pool's processes, or None when the action is too small for them. Then
    the action `pool.then` names (the caller's next one) is submitted behind this one's tasks, so
    the workers do not wait at the end of an action for the last task of the other one."""
    futures = pool.pending.pop(action_id, None)
    if futures is None:
        futures = _pool_submit(pool, demos, scenarios, action_id, robots, robot)
    nxt, pool.then = pool.then, None
    if nxt is not None and nxt[2] != action_id and nxt[2] not in pool.pending:
        d_n, sc_n = (f.filter(pl.col("action_id") == nxt[2]) for f in nxt[:2])
        ahead = _pool_submit(pool, d_n, sc_n, nxt[2], nxt[3], nxt[4])
        if ahead is not None:
            pool.pending[nxt[2]] = ahead
    if futures is None:
        return None
    counter["tasks"] = len(futures)

    def run() -> Iterator[tuple[pl.DataFrame, pl.DataFrame]]:
        try:
            for k in range(len(futures)):  # in plan order: the table's order
                fut, futures[k] = futures[k], None  # its result is dropped once taken
                c, st, solved = fut.result()
                del fut
                counter["solved"] += solved
                if on_pairs is not None and c.height:
                    on_pairs(c.height)
                yield c, st
                del c, st
        finally:
            for fut in futures:
                if fut is not None:
                    fut.cancel()

    return run()


@dataclass(slots=True)
class StreamedAction:
    """One action's matrix, streamed: `reachability` as slices (`reach_table.reachability_slices`,
    in table order) once the step rows are all written, in table order, to `steps_path` as
    row groups of one batch each; `rows` of `reachability`, `step_rows` written."""

    reachability: Iterator[pl.DataFrame]
    rows: int
    step_rows: int
    solved: int
    tasks: int


def _results(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, robots: Any, robot: str,
             client: Any, on_pairs: Callable[[int], None] | None, task_rows: int,
             counter: dict[str, int], pool: LocalPool | None = None
             ) -> Iterator[tuple[pl.DataFrame, pl.DataFrame]]:
    """(pair counts, step rows sorted as the table) per batch (in process) or per task (Dask),
    in demo id order: the batches and the tasks are whole demonstrations in demo id order, so
    their rows in this order are the table's order."""
    if client is None and pool is not None:
        pooled = _pool_results(pool, demos, scenarios, action_id, robots, robot, on_pairs, counter)
        if pooled is not None:
            yield from pooled
            return
    if client is None:
        cache = step_table.ReasonCache(lambda arm, p: robots.reasons(robot, arm, p))
        for counts, steps in _action_batches(demos, scenarios, action_id, cache, on_batch=on_pairs):
            yield counts, steps
            counter["solved"] = cache.solved
        counter["tasks"] = 1
        return
    from distributed import as_completed

    plan = plan_tasks(demos, scenarios, action_id, task_rows)
    d_f, sc_f = client.scatter([demos, scenarios], broadcast=True)
    portable = _Portable.of(robots)
    futures = [client.submit(solve_task, d_f, sc_f, action_id, part, portable, robot, pure=False)
               for part in plan]
    order = {f.key: k for k, f in enumerate(futures)}
    waiting: dict[int, Any] = {}
    next_k = 0
    counter["tasks"] = len(plan)
    for fut in as_completed(futures):
        k = order[fut.key]
        waiting[k] = fut.result()
        fut.release()
        if on_pairs is not None and waiting[k][0].height:
            on_pairs(waiting[k][0].height)
        while next_k in waiting:  # in plan order: a finished task waits for the ones before it
            c, st, solved = waiting.pop(next_k)
            counter["solved"] += solved
            next_k += 1
            yield c, st


def stream_action(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, robots: Any, robot: str,
                  steps_path: Any, *, client: Any = None, on_pairs: Callable[[int], None] | None = None,
                  task_rows: int = TASK_ROWS, pool: LocalPool | None = None) -> StreamedAction:
    """Solve the action's matrix, writing its `step_reachability` rows to the Parquet file
    `steps_path` as they come (a row group a batch: one batch's rows alive, not the action's),
    and keep its pair counts (Enum ids and three integers a pair) for `reachability`, which is
    built in slices when iterated (`reachability_slices`). In this process (`client=None`) or as
    Dask tasks of `plan_tasks` on `client`, or (no client) as tasks on the `LocalPool` `pool`
    when the action is large enough for it; the same tables either way."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ids = reach_table.action_ids(demos, scenarios, action_id)
    d = demos.filter(pl.col("action_id") == action_id)
    sc = scenarios.filter(pl.col("action_id") == action_id)
    counter = {"solved": 0, "tasks": 0}
    counts: list[pl.DataFrame] = []
    schema = pl.DataFrame(schema=step_table.STEP_REACHABILITY_COLUMNS).to_arrow().schema
    n_steps = 0
    with pq.ParquetWriter(str(steps_path), schema, compression="lz4") as writer:
        for c, st in _results(d, sc, action_id, robots, robot, client, on_pairs, task_rows, counter, pool):
            counts.append(c)
            if st.height:
                table = st.to_arrow()
                writer.write_table(table if table.schema == schema else table.cast(schema))
                n_steps += st.height
            del c, st
        if n_steps == 0:
            writer.write_table(pa.Table.from_pylist([], schema=schema))
    rows = sum(c.height for c in counts)
    return StreamedAction(reach_table.reachability_slices(counts, d, sc, action_id, ids), rows, n_steps,
                          counter["solved"], counter["tasks"])


def solve_action(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, robots: Any, robot: str,
                 *, client: Any = None, on_pairs: Callable[[int], None] | None = None,
                 task_rows: int = TASK_ROWS, pool: LocalPool | None = None) -> MatrixTables:
    """Both tables of the action, whole (`stream_action` through a temporary file); in this
    process (`client=None`) or as Dask tasks of `plan_tasks` on `client` (a
    `distributed.Client`). `on_pairs(n)`: n more pairs done."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory(prefix="pbd-matrix-") as tmp:
        path = Path(tmp) / "steps.parquet"
        m = stream_action(demos, scenarios, action_id, robots, robot, path, client=client,
                          on_pairs=on_pairs, task_rows=task_rows, pool=pool)
        parts = list(m.reachability)
        reach = pl.concat(parts) if parts else pl.DataFrame(schema=reach_table.REACHABILITY_COLUMNS)
        step = pl.read_parquet(path)
    return MatrixTables(reach, step, m.solved, m.tasks)


def worker_usage() -> dict[str, float]:
    """This process's CPU seconds, peak and current RSS [MB] (what a Dask worker reports)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    try:
        with open("/proc/self/statm") as fh:
            now = int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, IndexError, ValueError):
        now = float("nan")
    return {"cpu_s": time.process_time(), "peak_rss_mb": peak, "rss_mb": now,
            "pid": float(os.getpid())}

