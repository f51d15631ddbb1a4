"""validate-crowd's thresholds: every distance has one, and a row passes only within it."""

from __future__ import annotations

import pytest

from pbd_model.crowd.validation import ValidationRow, judge


@pytest.mark.parametrize(
    ("distance", "value", "observed", "passes"),
    [
        ("KS", 0.10, 60.0, True),  # critical value for 200 vs 200 is 0.136
        ("KS", 0.20, 60.0, False),
        ("Wasserstein [s]", 14.0, 60.0, True),  # within 25 % of 60 s
        ("Wasserstein [s]", 16.0, 60.0, False),
        ("absolute difference", 0.09, 0.5, True),
        ("absolute difference", 0.11, 0.5, False),
        ("mean |curve difference|", 0.05, 0.8, True),
    ],
)
def test_each_row_is_judged_against_its_threshold(distance, value, observed, passes):
    row = ValidationRow("q", 1, 200, 200, observed, observed, distance, value)
    limit, ok, why = judge(row)
    assert ok is passes and limit > 0 and why
    if distance == "KS":
        assert limit == pytest.approx(1.36 * (400 / 200**2) ** 0.5)
