"""The load run of `pbd bench serve`, small: simulated workers (the fitted crowd simulator) drive
the real server over loopback HTTP through the whole task, concurrently; nothing acknowledged is
missing from the log afterwards and seq is gap-free."""

from __future__ import annotations

import pytest

from pbd.benchmarks.serve import run

pytestmark = pytest.mark.slow


def test_ten_simulated_workers_complete_the_task_and_every_acknowledged_event_is_in_the_log(tmp_path):
    r = run(workers=10, concurrency=10, tasks_per_action=1, think=0.05, timeout=240.0, seed=3,
            root=tmp_path, with_2014=None)
    assert r["workers_run"] == 10
    assert r["errors"] == 0, r["first_errors"]
    assert r["completed"] == 10, "every worker received the completion code"
    assert r["edits"] > 0 and r["acknowledged"] > r["edits"]
    assert r["missing"] == 0
    assert r["gap_free"]
    # the server child's breakdown of each edit's time: every edit answered, phases within it
    ph = r["server_edit_phases"]
    assert ph["n"] == r["server_times"]["edit"]["n"] == r["edits"]
    parts = ("before", "lock_wait", "reach_ahead", "commit", "drain", "view", "after")  # disjoint
    for k in parts:
        assert 0 <= ph[k]["p50_ms"] <= ph[k]["p99_ms"], k
    assert sum(ph[k]["slowest_1pct_mean_ms"] for k in parts) <= ph["wall"]["slowest_1pct_mean_ms"] * 1.01
    assert ph["cpu"]["p50_ms"] > 0 and ph["in_flight"]["p99_ms"] >= 0
