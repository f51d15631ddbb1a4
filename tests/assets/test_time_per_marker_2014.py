"""Time per marker: the 2014 protocol divides a query scenario's time by its file's target."""

from __future__ import annotations

import datetime as dt

import polars as pl

from assets import people


def test_seconds_per_marker_divides_by_the_files_target_and_ours_by_our_difficulty():
    t0 = dt.datetime(2014, 3, 1, tzinfo=dt.UTC)
    opened = pl.DataFrame(
        {"task_id": ["t9", "t4", "tx"], "occurred_at": [t0, t0 + dt.timedelta(seconds=100),
                                                        t0 + dt.timedelta(seconds=160)]}
    )
    tasks = pl.DataFrame(
        {
            "task_id": ["t9", "t4", "tx"],
            "worker_id": ["w", "w", "w"],
            # file 9 (seed 2) was generated for 5 unreachable poses, file 4 (seed 1) for 1
            "scenario_id": ["experiment5/objects/Action9", "experiment5/objects/Action4", "sim/q/1"],
        }
    )
    reach = pl.DataFrame(
        {
            "scenario_id": ["experiment5/objects/Action9", "experiment5/objects/Action4", "sim/q/1"],
            "is_seed": [True, True, True],
            "difficulty": [4, 2, 3],  # our engine disagrees with the targets here
        }
    )
    scen = pl.DataFrame(
        {
            "scenario_id": ["experiment5/objects/Action9", "experiment5/objects/Action4", "sim/q/1"],
            "action_id": ["a2", "a1", "s"],
            "difficulty_recorded": pl.Series([None, None, None], dtype=pl.Int64),
        }
    )
    w = people.build_worker_times(opened, tasks, reach, scen).sort("position")
    assert w["stratum_2014"].to_list() == [5, 1, None]
    assert w["markers"].to_list() == [5, 1, 3]
    assert w["seconds_per_marker"].to_list()[:2] == [100 / 5, 60 / 1]
    assert w["seconds_per_marker_difficulty"].to_list()[:2] == [100 / 4, 60 / 2]
