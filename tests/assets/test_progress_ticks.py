"""Reachability reports its (demonstration, scenario) pairs while it runs (the progress bar's
pairs per second)."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_materialize_reports_reachability_pairs_as_they_are_done(study_dir, ball_robots):
    from pbd.commands.materialize import materialize

    ticks = []
    summary = materialize(
        study_dir,
        ["+reachability"],  # with its inputs
        resources={"robots": ball_robots},
        on_tick=lambda asset, n, unit: ticks.append((asset, n, unit)),
    )
    rows = dict((a, r) for a, r, _s in summary.assets)
    assert ticks and {(a, u) for a, _n, u in ticks} == {("reachability", "pairs")}
    assert sum(n for _a, n, _u in ticks) == rows["reachability"]  # every pair reported once
