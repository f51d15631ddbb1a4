"""The crowd's fit to the 2014 data: recomputed on a small subset, the defaults are the full fit,
and the validation on held-out workers runs and stays within bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbd_model.crowd import CrowdParameters, confidence_kind_probabilities, fit_parameters
from pbd_model.crowd.confidence import confidence_design
from pipelines.simulate.data2014 import FIT_WORKERS, load_seeds, load_worker_fixes, observations_2014
from pipelines.simulate.oracle import robot_oracle

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def world(dataset_2014):
    return dataset_2014, load_seeds(dataset_2014), robot_oracle()


def test_the_fit_is_recomputed_on_a_small_subset_of_workers(world):
    root, seeds, oracle = world
    obs = observations_2014(seeds, load_worker_fixes(root, seeds, (4, 5, 6, 7)), oracle)
    assert obs.n_fixes == 4 * 15
    fit = fit_parameters(obs, fitted_on="experiment4..7")
    again = fit_parameters(obs, fitted_on="experiment4..7")
    assert fit.parameters == again.parameters  # deterministic
    p = fit.parameters
    assert fit.n_workers == 4 and fit.time_r2 > 0
    assert p.time.per_marker > 0  # more markers edited, more time
    assert 0 < p.edit.p_rotate < 1 and math.exp(p.edit.drag_log_mean_m) < 0.5
    # in sample, the confidence model reproduces the share of 0 and 100 answers
    probs = confidence_kind_probabilities(confidence_design(obs.difficulty, obs.complete), p.confidence)
    assert abs(probs[:, 0].mean() - (obs.confidence == 0).mean()) < 0.05
    assert abs(probs[:, 2].mean() - (obs.confidence == 100).mean()) < 0.05


@pytest.mark.slow
def test_the_default_parameters_are_the_fit_on_experiment4_to_19(world):
    root, seeds, oracle = world
    obs = observations_2014(seeds, load_worker_fixes(root, seeds, FIT_WORKERS), oracle)
    fitted = fit_parameters(obs, fitted_on="x").parameters.as_record()
    defaults = CrowdParameters().as_record()
    for group in ("edit", "time", "confidence"):
        for name, value in defaults[group].items():
            got = fitted[group][name]
            if isinstance(value, str):
                continue  # drag_end: a selection, checked in the validation test
            assert np.allclose(got, value, rtol=0.02, atol=0.02), (group, name, got, value)


@pytest.mark.slow
def test_the_validation_on_held_out_workers_reports_every_distance(world):
    from pipelines.simulate.validation import crowd_validation

    root, _, oracle = world
    v = crowd_validation(root, test_sets=5, oracle=oracle)
    quantities = {r.quantity for r in v.rows}
    assert {"seconds per task", "confidence", "generalization curve", "share of complete fixes"} <= quantities
    assert all(math.isfinite(r.value) for r in v.rows)
    assert v.fit.parameters.edit.drag_end == CrowdParameters().edit.drag_end  # selected on the fit workers
    ks_time = next(
        r.value for r in v.rows if r.quantity == "seconds per task" and r.action == 0 and r.distance == "KS"
    )
    assert ks_time < 0.3
    assert {r.action for r in v.rows if r.quantity == "generalization curve"} == {1, 2, 3}
