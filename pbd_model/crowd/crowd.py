"""A whole simulated crowd: W workers, each fixing the seed of every action in their tasks, with
times, confidences and questionnaire answers.

Decisions: a worker does the actions in order (all tasks of action 1, then 2, ...) and each
action's tasks in the order given, one visit each (the 2014 workers sometimes went back to a
scenario; the fitted time per task is the sum over visits, which is what is reproduced here).
A worker's skill z ~ N(0, 1) drives both their speed (log-time effect -z * worker_sd) and their
chance to give up (`give_up_skill`). Random draws happen in a fixed order from one Generator, so
the crowd is reproducible from the seed of that Generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.crowd.confidence import simulate_confidences
from pbd_model.crowd.observations import CrowdObservations, observe_steps
from pbd_model.crowd.params import CrowdParameters
from pbd_model.crowd.questionnaire import QuestionnaireAnswers, simulate_questionnaire
from pbd_model.crowd.timing import task_seconds
from pbd_model.crowd.worker import FixBatch, PoseOracle, SeedArrays, simulate_fixes
from pbd_model.errors import ValidationError

__all__ = ["SimulatedCrowd", "simulate_crowd"]


@dataclass(frozen=True, slots=True)
class SimulatedCrowd:
    """The simulated crowd's work, per action (index a into the actions given).

    Attributes:
        skill: (W,) worker skill.
        fixes: per action, the `FixBatch` of its W * K_a tasks, task row = w * K_a + i.
        task_worker, task_index: per action, (W * K_a,) worker and task number within the action.
        position: per action, (W * K_a,) 1-based position in the worker's whole sequence.
        seconds, confidence: per action, (W * K_a,).
        questionnaire: the answers (W, items).
        observations: the same as `CrowdObservations` (worker keys "w<index>").
    """

    skill: NDArray[np.float64]
    fixes: tuple[FixBatch, ...]
    task_worker: tuple[NDArray[np.int64], ...]
    task_index: tuple[NDArray[np.int64], ...]
    position: tuple[NDArray[np.int64], ...]
    seconds: tuple[NDArray[np.float64], ...]
    confidence: tuple[NDArray[np.float64], ...]
    questionnaire: QuestionnaireAnswers
    observations: CrowdObservations


def simulate_crowd(
    seeds: Sequence[SeedArrays],
    query_scenarios: Sequence[ArrayLike],
    oracle: PoseOracle,
    shoulders_m: ArrayLike,
    params: CrowdParameters,
    rng: np.random.Generator,
    *,
    action_numbers: Sequence[int] | None = None,
    skill: ArrayLike | None = None,
    fixes: Sequence[FixBatch | None] | None = None,
) -> SimulatedCrowd:
    """Simulate W workers.

    Args:
        seeds: one seed per action.
        query_scenarios: per action, (W, K_a, L_a, 7): worker w's K_a query scenarios.
        oracle, shoulders_m: see `simulate_fixes`.
        params: all crowd parameters.
        rng: the only source of randomness.
        action_numbers: the action number stored in the observations (default 1, 2, ...).
        skill: (W,) the workers' skills (default: drawn from `rng`, standard normal).
        fixes: per action, fixes already simulated for these tasks (rows w * K_a + i), e.g. by
            incremental query selection, which needs each answer before the next query; None
            entries are simulated here.
    """
    if len(seeds) != len(query_scenarios) or not seeds:
        raise ValidationError.from_problems(
            "simulate_crowd",
            [("query_scenarios", len(query_scenarios), f"one array per seed ({len(seeds)})")],
        )
    qs = [np.asarray(q, dtype=np.float64) for q in query_scenarios]
    w_n = qs[0].shape[0]
    bad = [
        (f"query_scenarios[{a}]", q.shape, f"(W={w_n}, K, L, 7)")
        for a, q in enumerate(qs)
        if q.ndim != 4 or q.shape[0] != w_n
    ]
    if bad:
        raise ValidationError.from_problems("simulate_crowd", bad)
    numbers = list(action_numbers or range(1, len(seeds) + 1))
    skill = rng.standard_normal(w_n) if skill is None else np.asarray(skill, dtype=np.float64)
    if skill.shape != (w_n,):
        raise ValidationError.from_problems("simulate_crowd", [("skill", skill.shape, f"expected ({w_n},)")])
    given = list(fixes) if fixes is not None else [None] * len(seeds)
    speed = -skill * params.time.worker_sd
    fixes, tw, ti, pos, secs, confs, obs_parts = [], [], [], [], [], [], []
    offset = 0
    for a, (seed, q) in enumerate(zip(seeds, qs, strict=True)):
        k_n = q.shape[1]
        worker = np.repeat(np.arange(w_n), k_n)
        index = np.tile(np.arange(k_n), w_n)
        flat = q.reshape(w_n * k_n, *q.shape[2:])
        batch = given[a]
        if batch is None:
            batch = simulate_fixes(seed, flat, skill[worker], oracle, shoulders_m, params.edit, rng)
        elif batch.n_tasks != w_n * k_n:
            raise ValidationError.from_problems(
                "simulate_crowd", [(f"fixes[{a}]", batch.n_tasks, f"expected {w_n * k_n} tasks")]
            )
        position = offset + index + 1
        switch = index == 0
        sec = task_seconds(batch.markers_edited, position, switch, speed[worker], params.time, rng)
        conf = simulate_confidences(batch.difficulty, batch.complete, params.confidence, rng)
        steps = observe_steps(seed, flat, batch.local, batch.seed_reachable, shoulders_m)
        obs_parts.append(
            CrowdObservations(
                worker=np.char.add("w", worker.astype(str)),
                action=np.full(worker.size, numbers[a], dtype=np.int64),
                position=position,
                seconds=sec,
                difficulty=batch.difficulty,
                markers_edited=batch.markers_edited,
                complete=batch.complete,
                confidence=conf,
                steps=steps,
            )
        )
        fixes.append(batch)
        tw.append(worker)
        ti.append(index)
        pos.append(position)
        secs.append(sec)
        confs.append(conf)
        offset += k_n
    incomplete = np.stack(
        [
            np.bincount(tw[a], weights=(~fixes[a].complete).astype(float), minlength=w_n)
            / np.maximum(np.bincount(tw[a], minlength=w_n), 1)
            for a in range(len(seeds))
        ],
        axis=1,
    )
    total = np.sum([np.bincount(tw[a], weights=secs[a], minlength=w_n) for a in range(len(seeds))], axis=0)
    answers = simulate_questionnaire(incomplete, total, params.questionnaire, rng, action_numbers=numbers)
    return SimulatedCrowd(
        skill=skill,
        fixes=tuple(fixes),
        task_worker=tuple(tw),
        task_index=tuple(ti),
        position=tuple(pos),
        seconds=tuple(secs),
        confidence=tuple(confs),
        questionnaire=answers,
        observations=CrowdObservations.concatenate(obs_parts),
    )
