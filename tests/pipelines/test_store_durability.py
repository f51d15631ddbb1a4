"""Crash safety (SIGKILL at random instants) and concurrent appends from several processes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pbd.benchmarks.store import check_log, concurrent_appends, crash_trials, fault_trials, recovery_bench
from pipelines.store import Store

pytestmark = pytest.mark.slow


def test_sigkilled_appender_loses_no_acknowledged_event_and_leaves_nothing_unreadable(tmp_path):
    """50 kill -9 trials, each child first retrying the batch the previous kill interrupted."""
    result = crash_trials(tmp_path, trials=50, seed=4, max_delay_s=0.08, per_dir=25)
    assert result["trials"] == 50
    assert result["acknowledged_events"] > 0  # the kills landed while appending
    assert result["lost"] == 0
    assert result["unreadable_files"] == 0
    assert result["gaps"] == 0 and result["duplicate_seqs"] == 0
    assert result["duplicate_event_ids"] == 0
    assert result["append_after_crash_ok"]


def test_injected_faults_at_every_commit_step_are_refused_change_nothing_and_retry_once(tmp_path):
    result = fault_trials(tmp_path, rounds=2)
    assert result["fault_trials"] == 28  # 2 rounds of 7 steps x kinds, one- and two-file
    assert result["fault_not_refused"] == 0 and result["fault_changed_files"] == 0
    assert result["fault_lost"] == 0 and result["fault_duplicates"] == 0


def test_a_crash_at_any_commit_step_is_recovered_and_the_retry_commits_the_batch_once(tmp_path):
    result = recovery_bench(tmp_path, n=500, prior=3)
    assert result["recovery_all_ok"]  # each child died at its step; the log is whole after


def test_four_processes_appending_at_once_lose_and_duplicate_nothing(tmp_path):
    processes, batches, size = 4, 15, 20
    out = concurrent_appends(tmp_path, processes, batches, size)
    assert out["exit_codes"] == [0] * processes
    ranges = sorted(out["ranges"])
    assert len(ranges) == processes * batches
    # acknowledged ranges tile 1..N with no overlap and no hole
    assert ranges[0][0] == 1
    assert all(b[0] == a[1] + 1 for a, b in itertools.pairwise(ranges))
    n = processes * batches * size
    with Store(tmp_path) as s:
        recs = s.read()
    assert [r.seq for r in recs] == list(range(1, n + 1))
    assert len({r.event_id for r in recs}) == n
    # every stream's versions are 1..k, including the stream all four processes share
    for stream in {r.stream_id for r in recs}:
        versions = [r.stream_version for r in recs if r.stream_id == stream]
        assert versions == list(range(1, len(versions) + 1)), stream
    assert sum(r.stream_id == "w-shared" for r in recs) == n // 3
    assert check_log(tmp_path, [])["gaps"] == 0


def test_check_log_detects_a_lost_event(tmp_path):
    from datetime import UTC, datetime

    from pbd_model.events import ActorKind, Envelope, QuestionnaireAnswered

    answer = QuestionnaireAnswered(worker_id="w", instrument="NASA-TLX", item="item-1", value=1.0,
                                   scale_min=0.0, scale_max=100.0)
    with Store(tmp_path) as s:
        s.append([Envelope(answer, "a1", datetime(2014, 2, 28, tzinfo=UTC), ActorKind.CROWD_WORKER, "w")])
    result = check_log(tmp_path, [(1, 1), (5, 5)])  # seq 5 was never written
    assert result["lost"] == 1
    assert np.isfinite(result["head"])
