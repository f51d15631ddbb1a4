"""A complete simulated crowd study through the store: labelled simulated, reproducible from its
seed, every reference valid (the store checks), and incremental queries beat the batch."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.crowd import CrowdParameters
from pbd_model.queries import assign_batch, fix_reachability, incremental_queries, sample_pool
from pipelines.simulate.crowd_study import CrowdStudyConfig, simulate_crowd_study
from pipelines.simulate.oracle import robot_oracle
from pipelines.simulate.seeds import builtin_seeds
from pipelines.store import MemoryStore


def _payloads(store: MemoryStore) -> list[tuple]:
    return [(r.event_id, r.event_type, r.occurred_at, repr(r.event)) for r in store.read()]


@pytest.fixture(scope="module")
def study():
    store = MemoryStore()
    cfg = CrowdStudyConfig(workers=2, seed=5, test_scenarios_per_action=20)
    return store, cfg, simulate_crowd_study(store, cfg)


@pytest.mark.slow
def test_the_study_is_defined_simulated_and_complete(study):
    store, _, report = study
    defined = store.read("StudyDefined")
    assert len(defined) == 1 and defined[0].event.simulated is True
    counts = {}
    for r in store.read():
        counts[r.event_type] = counts.get(r.event_type, 0) + 1
    assert counts["FixSubmitted"] == counts["TaskAssigned"] == 2 * 15 == report.fixes
    assert counts["DemonstrationStarted"] == 3 + 30
    assert counts["ScenarioSampled"] == 30 + 60
    assert counts["QuestionnaireAnswered"] == 2 * 11
    assert counts["WorkerSessionEnded"] == 2
    assert counts.get("ExecutionFinished", 0) == report.executions > 0
    assert all(r.event.source == "simulated" for r in store.read("ExecutionFinished"))
    assert all(r.event.instrument.startswith("simulated:") for r in store.read("QuestionnaireAnswered"))
    assert counts["StepMoved"] > 0


@pytest.mark.slow
def test_the_same_seed_gives_the_same_study_and_rerunning_appends_nothing(study):
    store, cfg, _ = study
    other = MemoryStore()
    simulate_crowd_study(other, cfg)
    assert _payloads(other) == _payloads(store)
    before = len(store.read())
    simulate_crowd_study(store, cfg)
    assert len(store.read()) == before


@pytest.mark.slow
def test_another_seed_gives_another_crowd(study):
    store, _, _ = study
    other = MemoryStore()
    simulate_crowd_study(other, CrowdStudyConfig(workers=2, seed=6, test_scenarios_per_action=20))
    conf = [r.event.confidence for r in store.read("FixSubmitted")]
    conf2 = [r.event.confidence for r in other.read("FixSubmitted")]
    assert conf != conf2


@pytest.mark.slow
def test_incremental_selection_reaches_a_coverage_level_with_fewer_queries_than_the_batch():
    seed = builtin_seeds()[1]  # action 2: five difficulty levels
    oracle = robot_oracle()
    params = CrowdParameters()
    rng = np.random.default_rng(0)
    from pipelines.simulate.crowd_study import _settings

    levels = range(1, 6)
    pool = sample_pool(seed.arrays, seed.landmark_dims, _settings(3, 40), oracle, levels, 40, rng)
    w, k = 10, 5
    skill = rng.standard_normal(w)
    inc = incremental_queries(
        seed.arrays, pool, w, k, skill, oracle, oracle.shoulders_m, params.edit, rng, max_targets=150
    )
    batch = assign_batch(pool, w, k, levels, rng)
    from pbd_model.crowd import simulate_fixes

    flat = batch.T.reshape(-1)
    fx = simulate_fixes(
        seed.arrays,
        pool.landmark_poses[flat],
        np.tile(skill, k),
        oracle,
        oracle.shoulders_m,
        params.edit,
        rng,
    )
    reach = fix_reachability(seed.arrays, fx.local, pool.landmark_poses[inc.targets], oracle)
    batch_curve = np.r_[0.0, np.logical_or.accumulate(reach, axis=0).mean(axis=1)]
    level = 0.9 * batch_curve[-1]
    q_inc = int(np.argmax(inc.coverage >= level))
    q_batch = int(np.argmax(batch_curve >= level))
    print(
        f"coverage level {level:.3f}: incremental after {q_inc} queries, batch after {q_batch} "
        f"(of {w * k}); final {inc.coverage[-1]:.3f} vs {batch_curve[-1]:.3f}"
    )
    assert inc.coverage[-1] >= level
    assert q_inc < q_batch
