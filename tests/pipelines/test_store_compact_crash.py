"""kill -9 during `pbd events compact` (issue 16, item 6), as the append path's crash tests do:
forkserver children with the store's modules preloaded (`pbd.benchmarks.store._ctx`), killed
at random instants of a compaction and just before each of its steps; ENOSPC and short writes
injected at each step. After each: every file in events/ readable, readers (before any
writer) see every event exactly once in seq order, the next append and the next compaction
succeed, and then a plain glob over events/ sees every event once."""

from __future__ import annotations

import pytest

from pbd.benchmarks.store import (
    compact_crash_trials,
    compact_fault_trials,
    compact_step_crashes,
    compact_with_reader_process,
)

pytestmark = pytest.mark.slow

_BAD = ("unreadable_files", "reader_wrong", "sql_wrong", "append_failed", "glob_wrong",
        "compaction_failed")


def test_sigkill_at_random_instants_of_a_compaction_leaves_every_event_once(tmp_path):
    result = compact_crash_trials(tmp_path, trials=30, appends=40, seed=5)
    assert result["trials"] == 30
    assert {k: result[k] for k in _BAD} == dict.fromkeys(_BAD, 0)
    # the kills landed inside compactions of several merged files, most of them midway
    # (the narrow windows, e.g. between the record and the rename, are each hit by
    # test_a_kill_just_before_each_step_of_a_compaction_is_recovered)
    assert result["uncrashed_merges"] >= 5
    assert result["trials_killed_before_done"] >= 15, result
    assert result["killed_partly_compacted"] >= 8, result


def test_a_kill_just_before_each_step_of_a_compaction_is_recovered(tmp_path):
    result = compact_step_crashes(tmp_path, appends=30)
    assert result["step_crashes"] == 8  # the 7 durable steps and the removal of merged segments
    assert result["step_crash_exit_9"] == 8  # each child died where it was told to
    assert {k: result[k] for k in _BAD} == dict.fromkeys(_BAD, 0)


def test_enospc_and_short_writes_at_each_step_change_nothing_and_the_retry_compacts(tmp_path):
    result = compact_fault_trials(tmp_path, appends=30)
    assert result["compact_fault_trials"] == 9
    assert result["compact_fault_not_refused"] == 0
    assert result["compact_fault_changed_files"] == 0
    assert result["compact_fault_wrong_after_retry"] == 0


def test_a_reader_process_never_sees_an_event_missing_or_twice_during_a_compaction(tmp_path):
    result = compact_with_reader_process(tmp_path, appends=80)
    assert result["reader_merges"] >= 8
    assert result["reader_reads"] >= 2  # reads overlapped the compaction (the thread test:
    # tests/pipelines/test_store_compact.py, many more)
    assert result["reader_wrong_reads"] == 0
