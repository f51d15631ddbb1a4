"""The fit recovers the parameters of a crowd simulated with known ones (parameter recovery)."""

from __future__ import annotations

import dataclasses

import numpy as np

from pbd_model.crowd import (
    ConfidenceParameters,
    CrowdParameters,
    EditParameters,
    TimeParameters,
    fit_parameters,
    simulate_crowd,
    validation_table,
)

from .factories import SHOULDERS, scenarios, shell_oracle, toy_seed


def _crowd(params: CrowdParameters, workers: int, seed: int):
    rng = np.random.default_rng(seed)
    q = scenarios(workers * 5, np.random.default_rng(seed + 100)).reshape(workers, 5, 1, 7)
    return simulate_crowd([toy_seed(), toy_seed()], [q, q[::-1]], shell_oracle, SHOULDERS, params, rng)


TRUE = CrowdParameters(
    edit=dataclasses.replace(EditParameters(), give_up_logit=-2.0, give_up_skill=0.0, p_approach=0.0),
    time=TimeParameters(
        intercept=4.0, per_marker=0.6, practice=-0.25, switch=0.35, worker_sd=0.3, residual_sd=0.5
    ),
    confidence=ConfidenceParameters(zero_coef=(-1.0, 0.3, -1.0), full_coef=(0.5, -0.3, 0.5)),
)


def test_the_fit_recovers_time_and_confidence_parameters_of_a_simulated_crowd():
    sim = _crowd(TRUE, 300, 0)
    fit = fit_parameters(sim.observations, fitted_on="simulated")
    t = fit.parameters.time
    assert abs(t.per_marker - 0.6) < 0.08
    assert abs(t.practice - (-0.25)) < 0.06
    assert abs(t.switch - 0.35) < 0.08
    assert abs(t.residual_sd - 0.5) < 0.05
    assert abs(t.worker_sd - 0.3) < 0.08
    c = fit.parameters.confidence
    assert np.allclose(c.full_coef, TRUE.confidence.full_coef, atol=0.35)
    assert fit.n_workers == 300


def test_validation_distances_are_small_for_two_crowds_of_the_same_model_and_larger_for_another():
    same = validation_table(
        _crowd(TRUE, 200, 1).observations, _crowd(TRUE, 200, 2).observations, rng=np.random.default_rng(0)
    )
    slow = dataclasses.replace(TRUE, time=dataclasses.replace(TRUE.time, intercept=5.0))
    other = validation_table(
        _crowd(TRUE, 200, 1).observations, _crowd(slow, 200, 2).observations, rng=np.random.default_rng(0)
    )

    def ks(rows):
        return next(
            r.value for r in rows if r.quantity == "seconds per task" and r.action == 0 and r.distance == "KS"
        )

    assert ks(same) < 0.08
    assert ks(other) > 0.3
