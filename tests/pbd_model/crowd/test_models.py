from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pbd_model.crowd import (
    ConfidenceParameters,
    CrowdParameters,
    QuestionnaireParameters,
    TimeParameters,
    confidence_kind_probabilities,
    simulate_confidences,
    simulate_questionnaire,
    task_seconds,
)
from pbd_model.crowd.confidence import confidence_design
from pbd_model.errors import ValidationError


def test_confidences_are_percentages_with_the_modelled_share_of_0_and_100():
    params = ConfidenceParameters(zero_coef=(-1.0, 0.5, -2.0), full_coef=(1.0, -0.4, 1.0))
    rng = np.random.default_rng(0)
    n = 40_000
    diff = rng.integers(1, 6, n)
    comp = rng.random(n) < 0.7
    c = simulate_confidences(diff, comp, params, rng)
    assert ((c >= 0) & (c <= 100)).all()
    p = confidence_kind_probabilities(confidence_design(diff, comp), params)
    assert abs((c == 0).mean() - p[:, 0].mean()) < 0.01
    assert abs((c == 100).mean() - p[:, 2].mean()) < 0.01
    mid = c[(c > 0) & (c < 100)]
    assert (
        np.isclose(np.mod(mid, 5) == 0, True).mean() > 0.85
    )  # p_round5 = 0.9 plus integers that happen to be


def test_task_time_falls_with_practice_and_rises_on_a_switch_of_action():
    params = TimeParameters(
        intercept=4.0, per_marker=0.5, practice=-0.3, switch=0.4, worker_sd=0.0, residual_sd=0.01
    )
    rng = np.random.default_rng(1)
    pos = np.arange(1, 16)
    t = task_seconds(np.full(15, 2), pos, (pos - 1) % 5 == 0, np.zeros(15), params, rng)
    assert t[1] > t[3] > t[4]  # practice within an action
    assert t[5] > t[4]  # the spike on the first task of action 2


def test_questionnaire_answers_are_likert_and_follow_the_stated_means():
    params = QuestionnaireParameters(rho=0.0)
    rng = np.random.default_rng(2)
    w = 20_000
    ans = simulate_questionnaire(rng.random((w, 3)), rng.uniform(600, 6000, w), params, rng).answers
    assert ans.min() >= 1 and ans.max() <= 5
    means = np.array([i.mean for i in params.items])
    assert np.abs(ans.mean(axis=0) - means).max() < 0.15  # rounding and clipping shift means a little


def test_questionnaire_difficulty_items_follow_the_workers_unfinished_share():
    params = QuestionnaireParameters(rho=0.9)
    rng = np.random.default_rng(3)
    inc = rng.random((5000, 3))
    ans = simulate_questionnaire(inc, np.full(5000, 3000.0), params, rng).answers
    k = [i.item for i in params.items].index("action2")  # challenge: action2 (difficulty:2)
    assert np.corrcoef(inc[:, 1], ans[:, k])[0, 1] > 0.5


def test_parameters_round_trip_through_json_and_reject_bad_values_by_name():
    p = CrowdParameters(time=dataclasses.replace(TimeParameters(), practice=-0.2), fitted_on="test")
    assert CrowdParameters.from_json(p.to_json()) == p
    with pytest.raises(ValidationError, match="p_rotate"):
        dataclasses.replace(p.edit, p_rotate=1.5)
    with pytest.raises(ValidationError, match="keys"):
        CrowdParameters.from_record({"nonsense": 1})
