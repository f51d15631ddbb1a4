"""Simulate a complete crowd-fixes study and write it through the store.

What is written (one `StudyDefined` with `simulated = true` first; every reference points back):
seeds (LandmarksObserved, DemonstrationStarted, StepRecorded, DemonstrationCompleted), query
scenarios that were asked (ScenarioSampled, purpose query, with difficulty and the seed's
unreachable steps), test scenarios (purpose test), per worker a session with instructions,
TaskAssigned / TaskOpened per task, the fix (DemonstrationStarted with the seed as parent, one
StepMoved per gesture, DemonstrationCompleted, FixSubmitted with the confidence), the
questionnaire (QuestionnaireAnswered, instrument names prefixed `simulated:`), and success tests
(ExecutionFinished, source simulated) of the top demonstrations by s_o, s_d and s_c in 10 test
scenarios per action, executed by the simulated robot (`robots.executor`).

Decisions:
- Parameters: fitted to the 2014 workers experiment4..19 when the dataset is given (the fit runs
  in a few seconds), else `CrowdParameters()` (its defaults are that same fit's values).
- Seeds: the 2014 seeds when the dataset is given, else the built-in seeds (`seeds`).
- Scenarios: the prior's table rectangle is the range of landmark centres in the 2014 scenario
  files (x 0.400 .. 0.999 m, y -0.480 .. 0.570 m; `robots.scenes` documents the derivation),
  on the 2014 table height. Test scenarios: with the dataset, the paper's 100 per action (the
  first of each action in gentest_1..100; the reachability matrix grows with fixes x tests, so
  the full 500 would make a 100x crowd five times dearer to analyse); without, 100 per action
  drawn by the same sampler with another random stream, balanced over the action's difficulty
  levels.
- Success tests: 10 test scenarios per action balanced over difficulty as in the paper (action 1:
  5, 3, 2 of difficulty 1, 2, 3; actions 2-3: 2 of each of 1-5), top-5 for action 1 and top-1
  for actions 2-3 under each score, ties broken by s_d then randomly (`scoring.select_top_k`).
- Clocks: the study starts at `START` (fixed, so a seed reproduces the log byte for byte in
  content); all workers start together, 1 s apart; a worker's tasks follow each other with the
  simulated durations, the gestures of a task spread evenly within it.
- Ids: `<study_id>/...` paths; event ids `<study_id>:<EventType>:<path>` so rerunning the same
  seed appends nothing new.
"""

from __future__ import annotations

import datetime as dt
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np

from pbd_model import active, scoring
from pbd_model.crowd import CrowdParameters, GestureKind, SimulatedCrowd, simulate_crowd
from pbd_model.events import (
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    Envelope,
    Event,
    ExecutionFinished,
    FixSubmitted,
    InstructionsViewed,
    LandmarkPose,
    LandmarksObserved,
    QuestionnaireAnswered,
    ScenarioSampled,
    StepMoved,
    StepRecorded,
    StudyDefined,
    TaskAssigned,
    TaskOpened,
    WorkerSessionEnded,
    WorkerSessionStarted,
    pose_fields,
)
from pbd_model.events.words import ConfidenceScale, FrameKind, Gripper, Provider, Purpose
from pbd_model.protocols import EventStore
from pbd_model.queries import (
    QueryPool,
    assign_batch,
    fix_reachability,
    incremental_queries,
    sample_pool,
)
from pipelines.simulate.oracle import RobotOracle, robot_oracle
from pipelines.simulate.seeds import MAX_DIFFICULTY, StudySeed, builtin_seeds, seeds_2014

__all__ = ["START", "CrowdStudyConfig", "CrowdStudyReport", "plan_crowd_study", "simulate_crowd_study"]

START: Final = dt.datetime(2026, 1, 5, 9, 0, tzinfo=dt.UTC)
TABLE_CENTRES_X_M: Final = (0.400, 0.999)  # [m] landmark centres in the 2014 scenario files
TABLE_CENTRES_Y_M: Final = (-0.480, 0.570)
SUCCESS_TESTS: Final = {1: (5, 3, 2), 2: (2, 2, 2, 2, 2), 3: (2, 2, 2, 2, 2)}  # per difficulty 1..
TOP_K: Final = {1: 5, 2: 1, 3: 1}
SCORES: Final = ("s_o", "s_d", "s_c")
# Sampling stops after max(MIN_DRAWS, DRAWS_PER_CANDIDATE x candidates wanted per level) draws: a
# rare difficulty then holds fewer and the balanced batch gives its share to the others.
MIN_DRAWS: Final = 50_000
DRAWS_PER_CANDIDATE: Final = 30
_FIRST_CANDIDATES: Final = 64  # success tests: reachability checked for the best 64 first
_SYSTEM: Final = "crowd-simulator"

Progress = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class CrowdStudyConfig:
    """What determines a simulated crowd study (all of it recorded in `StudyDefined`)."""

    workers: int = 31
    seed: int = 0
    incremental: bool = False
    tasks_per_action: int = 5
    data_2014: Path | None = None
    params: CrowdParameters | None = None
    test_scenarios_per_action: int = 100
    study_id: str | None = None

    def resolved_study_id(self) -> str:
        mode = "incremental" if self.incremental else "batch"
        seeds = "2014" if self.data_2014 else "builtin"
        return self.study_id or f"sim-crowd-{seeds}-w{self.workers}-s{self.seed}-{mode}"


@dataclass(frozen=True, slots=True)
class CrowdStudyReport:
    """Counts and timings of a simulated study; `coverage` per action: queries -> share of the
    query pool's target scenarios some fix reaches (incremental selection and, on the same
    targets, the batch the paper would have asked)."""

    study_id: str
    events: int
    workers: int
    fixes: int
    executions: int
    seconds: dict[str, float]
    coverage: dict[int, dict[str, list[float]]] = field(default_factory=dict)
    parameters: CrowdParameters | None = None


def _lp(ids: Sequence[str], dims: np.ndarray, poses: np.ndarray) -> tuple[LandmarkPose, ...]:
    return tuple(
        LandmarkPose(i, *(float(v) for v in d), *(float(v) for v in p))
        for i, d, p in zip(ids, dims, poses, strict=True)
    )


class _Out:
    def __init__(self, study_id: str):
        self.study_id = study_id
        self.envelopes: list[Envelope] = []

    def emit(self, event: Event, source: str, when: dt.datetime, kind: ActorKind, actor: str) -> None:
        self.envelopes.append(
            Envelope(event, f"{self.study_id}:{event.event_type}:{source}", when, kind, actor)
        )


def _settings(seed: int, per_level: int) -> active.SamplerSettings:
    from robots.scenes import TABLE_2014_HEIGHT_M

    return active.SamplerSettings(
        x_min_m=TABLE_CENTRES_X_M[0],
        x_max_m=TABLE_CENTRES_X_M[1],
        y_min_m=TABLE_CENTRES_Y_M[0],
        y_max_m=TABLE_CENTRES_Y_M[1],
        table_height_m=TABLE_2014_HEIGHT_M,
        per_difficulty=per_level,
        random_seed=seed,
        max_draws=max(MIN_DRAWS, DRAWS_PER_CANDIDATE * per_level),
    )


@dataclass(frozen=True, slots=True)
class _Plan:
    seeds: tuple[StudySeed, ...]
    params: CrowdParameters
    query_idx: tuple[np.ndarray, ...]  # per action (W, K) pool rows
    pools: tuple[QueryPool, ...]
    tests: tuple[np.ndarray, ...]  # per action (S, L, 7)
    test_source: str
    crowd: SimulatedCrowd
    coverage: dict[int, dict[str, list[float]]]
    settings: tuple[active.SamplerSettings, ...]


def plan_crowd_study(
    cfg: CrowdStudyConfig, oracle: RobotOracle | None = None, progress: Progress | None = None
) -> _Plan:
    """Everything simulated (no events yet): seeds, parameters, queries, the crowd's work."""
    say = progress or (lambda _s: None)
    oracle = oracle or robot_oracle()
    root = Path(cfg.data_2014) if cfg.data_2014 else None
    ss = np.random.SeedSequence(cfg.seed)
    streams = [np.random.default_rng(s) for s in ss.spawn(6)]  # pool, batch, crowd, tests, scoring, inc
    if root is not None:
        from pipelines.simulate.validation import fit_2014

        say("fit: the 2014 workers experiment4..19")
        params = cfg.params or fit_2014(root, seed=cfg.seed, oracle=oracle).parameters
        seeds = seeds_2014(root)
    else:
        params = cfg.params or CrowdParameters()
        seeds = builtin_seeds()
    w_n, k_n = cfg.workers, cfg.tasks_per_action
    skill = streams[2].standard_normal(w_n)
    pools, idx, settings, fixes, coverage = [], [], [], [], {}
    for sd in seeds:
        levels = range(1, MAX_DIFFICULTY[sd.action] + 1)
        need = -(-w_n * k_n // len(levels))
        per_level = need * (2 if cfg.incremental else 1) + 2
        st = _settings(cfg.seed * 10 + sd.action, per_level)
        say(f"action {sd.action}: sampling query candidates ({per_level} per difficulty {list(levels)})")
        pool = sample_pool(sd.arrays, sd.landmark_dims, st, oracle, levels, per_level, streams[0])
        batch_idx = assign_batch(pool, w_n, k_n, levels, streams[1])
        if cfg.incremental:
            say(f"action {sd.action}: incremental selection in {k_n} rounds of {w_n}")
            res = incremental_queries(
                sd.arrays, pool, w_n, k_n, skill, oracle, oracle.shoulders_m, params.edit, streams[5]
            )
            idx.append(res.assignment)
            fixes.append(res.fixes)
            coverage[sd.action] = {
                "incremental": res.coverage.tolist(),
                "batch": _batch_coverage(sd, pool, batch_idx, res.targets, skill, oracle, params, streams[5]),
            }
        else:
            idx.append(batch_idx)
            fixes.append(None)
        pools.append(pool)
        settings.append(st)
    say(f"crowd: {w_n} workers x {k_n * len(seeds)} tasks")
    crowd = simulate_crowd(
        [sd.arrays for sd in seeds],
        [p.landmark_poses[i] for p, i in zip(pools, idx, strict=True)],
        oracle,
        oracle.shoulders_m,
        params,
        streams[2],
        action_numbers=[sd.action for sd in seeds],
        skill=skill,
        fixes=fixes,
    )
    if root is not None:
        from pipelines.simulate.data2014 import load_seeds, load_test_scenarios

        tests = load_test_scenarios(root, load_seeds(root), per_set=1)
        test_list = tuple(tests[sd.action] for sd in seeds)
        source = "crowd-pbd-2014 objects/test/gentest_1..100, first scenario of each action"
    else:
        test_list = tuple(_sample_tests(sd, oracle, cfg, streams[3]) for sd in seeds)
        source = "uniform-table"
    return _Plan(
        tuple(seeds), params, tuple(idx), tuple(pools), test_list, source, crowd, coverage, tuple(settings)
    )


def _batch_coverage(
    sd: StudySeed,
    pool: QueryPool,
    batch_idx: np.ndarray,
    targets: np.ndarray,
    skill: np.ndarray,
    oracle: RobotOracle,
    params: CrowdParameters,
    rng: np.random.Generator,
) -> list[float]:
    """Coverage of the incremental run's targets by the batch's fixes, in asking order."""
    from pbd_model.crowd import simulate_fixes

    k_n = batch_idx.shape[1]
    flat = batch_idx.T.reshape(-1)  # round-major, like the incremental run
    fx = simulate_fixes(
        sd.arrays,
        pool.landmark_poses[flat],
        np.tile(skill, k_n),
        oracle,
        oracle.shoulders_m,
        params.edit,
        rng,
    )
    reach = fix_reachability(sd.arrays, fx.local, pool.landmark_poses[targets], oracle)
    return [0.0, *np.logical_or.accumulate(reach, axis=0).mean(axis=1).tolist()]


def _sample_tests(
    sd: StudySeed, oracle: RobotOracle, cfg: CrowdStudyConfig, rng: np.random.Generator
) -> np.ndarray:
    levels = range(1, MAX_DIFFICULTY[sd.action] + 1)
    per = -(-cfg.test_scenarios_per_action // len(levels))
    pool = sample_pool(
        sd.arrays, sd.landmark_dims, _settings(cfg.seed * 10 + sd.action + 5, per), oracle, levels, per, rng
    )
    pick = active.select_balanced(
        pool.difficulty, cfg.test_scenarios_per_action, rng, levels=np.array(list(levels))
    )
    return pool.landmark_poses[np.sort(pick)]


def _top_reachable(
    seed,
    fix_local: np.ndarray,
    tests: np.ndarray,
    score: np.ndarray,
    tiebreak: np.ndarray,
    k: int,
    oracle: RobotOracle,
    rng: np.random.Generator,
) -> np.ndarray:
    """(S, k) the k best reachable fixes per test, as `scoring.select_top_k` over all fixes.

    Reachability is checked in order of (score, s_d tie-break), in chunks that double in size,
    and only in the tests that still lack k reachable fixes: only ties at the cut could differ
    from checking every fix, and with the continuous s_d as tie-break there are none in practice.
    """
    d_n, s_n = score.shape[0], tests.shape[0]
    key_s = np.where(np.isnan(score), -np.inf, score)
    key_t = np.where(np.isnan(tiebreak), -np.inf, tiebreak)
    order = np.lexsort((-key_t, -key_s))
    reach = np.zeros((d_n, s_n), dtype=bool)
    lo, size = 0, _FIRST_CANDIDATES
    while lo < d_n:
        need = np.flatnonzero(reach[order[:lo]].sum(axis=0) < k)
        if need.size == 0:
            break
        chunk = order[lo : lo + size]
        reach[np.ix_(chunk, need)] = fix_reachability(seed, fix_local[chunk], tests[need], oracle)
        lo += chunk.size
        size *= 2
    cand = order[:lo]
    top = scoring.select_top_k(score[cand], tiebreak[cand], reach[cand], k, rng)
    return np.where(top >= 0, cand[np.maximum(top, 0)], -1)


def _choose_success_tests(action: int, difficulty: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    out = []
    for d, n in enumerate(SUCCESS_TESTS[action], start=1):
        cand = np.flatnonzero(difficulty == d)
        out.extend(rng.permutation(cand)[:n].tolist())
    return np.asarray(out, dtype=np.int64)


def _events(
    cfg: CrowdStudyConfig, plan: _Plan, oracle: RobotOracle, say: Progress
) -> tuple[list[Envelope], int]:
    import robots
    from robots.executor import execute
    from robots.scenes import tabletop_2014

    pr2 = robots.load_robot("pr2")  # loaded once: loading by name per execution re-reads the model

    sid = cfg.resolved_study_id()
    out = _Out(sid)
    crowd, params = plan.crowd, plan.params
    w_n, k_n = cfg.workers, cfg.tasks_per_action
    description = json.dumps(
        {
            "simulator": "pbd_model.crowd v1",
            "workers": w_n,
            "seed": cfg.seed,
            "query_selection": "incremental" if cfg.incremental else "batch",
            "tasks_per_action": k_n,
            "seeds": [sd.provenance for sd in plan.seeds],
            "test_scenarios": plan.test_source,
            "parameters": params.as_record(),
            "goals": {sd.action: sd.goal.to_record() for sd in plan.seeds},
        },
        sort_keys=True,
    )
    out.emit(
        StudyDefined(
            study_id=sid,
            name=f"simulated crowd-fixes study ({w_n} workers, seed {cfg.seed})",
            robot="pr2",
            source=f"simulator:crowd-v1; parameters {params.fitted_on}",
            simulated=True,
            description=description,
        ),
        sid,
        START,
        ActorKind.SYSTEM,
        _SYSTEM,
    )
    sys_ = (ActorKind.SYSTEM, _SYSTEM)
    seed_ids, action_ids = {}, {}
    for sd in plan.seeds:
        a = sd.action
        action_ids[a] = f"{sid}/action{a}"
        seed_ids[a] = f"{sid}/action{a}/seed"
        scene = f"{seed_ids[a]}/scene"
        ar = sd.arrays
        out.emit(
            LandmarksObserved(
                scene_id=scene, landmarks=_lp(ar.landmark_ids, sd.landmark_dims, sd.scene_poses), study_id=sid
            ),
            scene,
            START,
            *sys_,
        )
        local = (ActorKind.LOCAL_USER, "seed-demonstrator")
        out.emit(
            DemonstrationStarted(
                demo_id=seed_ids[a],
                action_id=action_ids[a],
                robot="pr2",
                provider=Provider.LOCAL_USER,
                scene_id=scene,
                study_id=sid,
            ),
            seed_ids[a],
            START,
            *local,
        )
        for j, step in enumerate(ar.step_ids):
            f = ar.frame_landmark[j]
            jt = sd.joints[j]
            out.emit(
                StepRecorded(
                    demo_id=seed_ids[a],
                    step_id=step,
                    arm=ar.arm_names[ar.arm[j]],
                    frame=FrameKind.LANDMARK if f >= 0 else FrameKind.BASE,
                    frame_landmark_id=ar.landmark_ids[f] if f >= 0 else None,
                    **pose_fields(ar.local[j]),
                    gripper=Gripper.CLOSED if sd.grippers[j] else Gripper.OPEN,
                    joint_angles=tuple(float(v) for v in jt) if np.isfinite(jt).all() else None,
                ),
                f"{seed_ids[a]}/{step}",
                START,
                *local,
            )
        out.emit(DemonstrationCompleted(demo_id=seed_ids[a]), seed_ids[a], START, *local)
    # test scenarios
    test_ids: dict[int, list[str]] = {}
    test_diff: dict[int, np.ndarray] = {}
    for ai, sd in enumerate(plan.seeds):
        a, ar = sd.action, sd.arrays
        tests = plan.tests[ai]
        reach = oracle(np.tile(ar.arm, tests.shape[0]), ar.resolve(tests).reshape(-1, 7)).reshape(
            tests.shape[0], -1
        )
        test_diff[a] = (~reach).sum(1)
        test_ids[a] = [f"{sid}/action{a}/test/{i}" for i in range(tests.shape[0])]
        for i, tid in enumerate(test_ids[a]):
            out.emit(
                ScenarioSampled(
                    scenario_id=tid,
                    action_id=action_ids[a],
                    purpose=Purpose.TEST,
                    landmarks=_lp(ar.landmark_ids, sd.landmark_dims, tests[i]),
                    sampler=plan.test_source,
                    sampler_settings_json=json.dumps(plan.settings[ai].as_record()),
                    seed=cfg.seed,
                    seed_demo_id=seed_ids[a],
                    difficulty=int(test_diff[a][i]),
                    unreachable_step_ids=tuple(np.asarray(ar.step_ids)[~reach[i]].tolist()),
                    study_id=sid,
                ),
                tid,
                START,
                *sys_,
            )
    # workers
    say("events: workers")
    instr = params.time.instructions_s
    secs = np.stack(
        [crowd.seconds[ai].reshape(w_n, k_n) for ai in range(len(plan.seeds))], axis=1
    )  # (W, A, K)
    flat_secs = secs.reshape(w_n, -1)
    starts = np.cumsum(np.concatenate([np.zeros((w_n, 1)), flat_secs[:, :-1]], axis=1), axis=1)
    ends = starts[:, -1] + flat_secs[:, -1]
    gest_sorted = [crowd.fixes[ai].gestures.sorted_rows() for ai in range(len(plan.seeds))]
    gest_by_task = [
        np.searchsorted(crowd.fixes[ai].gestures.task[gest_sorted[ai]], np.arange(w_n * k_n + 1))
        for ai in range(len(plan.seeds))
    ]
    items = params.questionnaire.items
    for w in range(w_n):  # one worker's events at a time: building the log, not a numeric hot path
        wid = f"{sid}/worker{w + 1:05d}"
        sess = f"{wid}/session"
        t0 = START + dt.timedelta(seconds=w)
        who = (ActorKind.CROWD_WORKER, wid)
        out.emit(WorkerSessionStarted(session_id=sess, worker_id=wid, study_id=sid), sess, t0, *who)
        out.emit(
            InstructionsViewed(session_id=sess, page="instructions-and-videos", duration_s=instr),
            f"{sess}/instructions",
            t0,
            *who,
        )
        t_task0 = t0 + dt.timedelta(seconds=instr)
        for ai, sd in enumerate(plan.seeds):
            a, ar = sd.action, sd.arrays
            fx = crowd.fixes[ai]
            for k in range(k_n):
                row = w * k_n + k
                pos = ai * k_n + k
                qid = f"{sid}/action{a}/query/{wid.rsplit('/', 1)[1]}/{k + 1}"
                tid = f"{qid}/task"
                did = f"{qid}/fix"
                begin = t_task0 + dt.timedelta(seconds=float(starts[w, pos]))
                dur = float(flat_secs[w, pos])
                pool_row = plan.query_idx[ai][w, k]
                pool = plan.pools[ai]
                sr = pool.seed_reachable[pool_row]
                out.emit(
                    ScenarioSampled(
                        scenario_id=qid,
                        action_id=action_ids[a],
                        purpose=Purpose.QUERY,
                        landmarks=_lp(ar.landmark_ids, sd.landmark_dims, pool.landmark_poses[pool_row]),
                        sampler="uniform-table",
                        sampler_settings_json=json.dumps(plan.settings[ai].as_record()),
                        seed=cfg.seed,
                        seed_demo_id=seed_ids[a],
                        difficulty=int(pool.difficulty[pool_row]),
                        unreachable_step_ids=tuple(np.asarray(ar.step_ids)[~sr].tolist()),
                        study_id=sid,
                    ),
                    qid,
                    t0,
                    *sys_,
                )
                out.emit(
                    TaskAssigned(
                        task_id=tid, scenario_id=qid, worker_id=wid, demo_id=seed_ids[a], study_id=sid
                    ),
                    tid,
                    t0,
                    *sys_,
                )
                out.emit(TaskOpened(task_id=tid, session_id=sess), tid, begin, *who)
                out.emit(
                    DemonstrationStarted(
                        demo_id=did,
                        action_id=action_ids[a],
                        robot="pr2",
                        provider=Provider.CROWD_WORKER,
                        parent_demo_id=seed_ids[a],
                        task_id=tid,
                        study_id=sid,
                    ),
                    did,
                    begin,
                    *who,
                )
                g = fx.gestures
                rows = gest_sorted[ai][gest_by_task[ai][row] : gest_by_task[ai][row + 1]]
                for n, r in enumerate(rows):
                    when = begin + dt.timedelta(seconds=dur * (n + 1) / (len(rows) + 1))
                    step = ar.step_ids[g.step[r]]
                    gid = f"{did}/gesture{n + 1}-{GestureKind(int(g.kind[r])).name.lower()}"
                    out.emit(
                        StepMoved(demo_id=did, step_id=step, **pose_fields(g.local[r]), gesture_id=gid),
                        gid,
                        when,
                        *who,
                    )
                done = begin + dt.timedelta(seconds=dur)
                out.emit(DemonstrationCompleted(demo_id=did), did, done, *who)
                out.emit(
                    FixSubmitted(
                        task_id=tid,
                        demo_id=did,
                        confidence=float(crowd.confidence[ai][row]),
                        confidence_scale=ConfidenceScale.PERCENT,
                    ),
                    did,
                    done,
                    *who,
                )
        end = t_task0 + dt.timedelta(seconds=float(ends[w]))
        out.emit(WorkerSessionEnded(session_id=sess, reason="completed"), sess, end, *who)
        for i, item in enumerate(items):
            out.emit(
                QuestionnaireAnswered(
                    worker_id=wid,
                    instrument=f"simulated:{item.instrument}",
                    item=item.item,
                    value=float(crowd.questionnaire.answers[w, i]),
                    scale_min=1.0,
                    scale_max=5.0,
                    study_id=sid,
                ),
                f"{wid}/{item.instrument}/{item.item}",
                end,
                *who,
            )
    # success tests
    say("success tests: scoring and simulated executions")
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(6)[4])
    n_exec = 0
    t_exec = START + dt.timedelta(seconds=float(ends.max()) + instr + w_n + 3600)
    for ai, sd in enumerate(plan.seeds):
        a, ar = sd.action, sd.arrays
        fx = crowd.fixes[ai]
        chosen = _choose_success_tests(a, test_diff[a], rng)
        if chosen.size == 0:
            continue
        kinds = np.where(ar.frame_landmark >= 0, "landmark", "base")
        scores = {
            "s_o": scoring.s_o(crowd.confidence[ai]),
            "s_d": scoring.s_d(ar.local, fx.local, kinds),
            "s_c": scoring.s_c(fx.local, kinds),
        }
        for score in SCORES:
            top = _top_reachable(
                ar, fx.local, plan.tests[ai][chosen], scores[score], scores["s_d"], TOP_K[a], oracle, rng
            )  # (10, k)
            for ti, t in enumerate(chosen):
                tests = plan.tests[ai][t]
                scene = tabletop_2014(sd.scene_objects(tests), scene_id=test_ids[a][t])
                for rank, d in enumerate(top[ti], start=1):
                    if d < 0:
                        continue
                    w, k = divmod(int(d), k_n)
                    wid = f"worker{w + 1:05d}"
                    did = f"{sid}/action{a}/query/{wid}/{k + 1}/fix"
                    res = execute(
                        sd.demonstration(
                            did, fx.local[d], plan.pools[ai].landmark_poses[plan.query_idx[ai][w, k]]
                        ),
                        scene,
                        sd.goal,
                        pr2,
                    )
                    eid = f"{sid}/action{a}/success/{score}/test{ti + 1}/rank{rank}"
                    out.emit(
                        ExecutionFinished(
                            execution_id=eid,
                            demo_id=did,
                            scenario_id=test_ids[a][t],
                            outcome=res.outcome,
                            score=score,
                            rank=rank,
                            failure_reason=None if res.failure_reason is None else res.failure_reason.value,
                            source="simulated",
                            study_id=sid,
                        ),
                        eid,
                        t_exec,
                        ActorKind.ROBOT,
                        "pr2-simulated",
                    )
                    n_exec += 1
    return out.envelopes, n_exec


def simulate_crowd_study(
    store: EventStore, cfg: CrowdStudyConfig, *, progress: Progress | None = None, chunk: int = 100_000
) -> CrowdStudyReport:
    """Simulate the study of `cfg` and append it to `store` (a `Store` or `MemoryStore`).

    Everything is simulated and every event built (and validated) before the first append, so
    bad input never leaves half a study; appends go in chunks of `chunk` events in order.
    """
    say = progress or (lambda _s: None)
    times: dict[str, float] = {}
    t = time.perf_counter()
    oracle = robot_oracle()
    plan = plan_crowd_study(cfg, oracle, say)
    times["simulate"] = time.perf_counter() - t
    t = time.perf_counter()
    envelopes, n_exec = _events(cfg, plan, oracle, say)
    times["events"] = time.perf_counter() - t
    t = time.perf_counter()
    say(f"store: appending {len(envelopes)} events")
    for i in range(0, len(envelopes), chunk):
        store.append(envelopes[i : i + chunk])
    times["append"] = time.perf_counter() - t
    return CrowdStudyReport(
        study_id=cfg.resolved_study_id(),
        events=len(envelopes),
        workers=cfg.workers,
        fixes=sum(f.n_tasks for f in plan.crowd.fixes),
        executions=n_exec,
        seconds=times,
        coverage=plan.coverage,
        parameters=plan.params,
    )
