"""Group commit: concurrent appends of one process share one commit (one set of fsyncs), each
planned on its own and acknowledged only after the fsyncs that cover it; a crash or a failed
commit takes the whole group or nothing of it."""

from __future__ import annotations

import errno
import multiprocessing as mp
import os
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from pbd_model.events import ActorKind, Envelope, example_event
from pipelines.store import Store, StreamVersionConflict, durable
from pipelines.store.errors import StoreUnavailable
from pipelines.store.manifest import read_commits

T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)


def answer(eid: str, worker: str = "w-1", i: int = 0, version: int | None = None) -> Envelope:
    ev = example_event("QuestionnaireAnswered", worker_id=worker, value=float(i % 100), study_id=None)
    return Envelope(ev, eid, T0 + timedelta(seconds=i), ActorKind.CROWD_WORKER, worker,
                    expected_version=version)


def study(eid: str) -> Envelope:
    return Envelope(example_event("StudyDefined", study_id=f"study-{eid}"), eid, T0, ActorKind.SYSTEM, "t")


def commits(root: Path):
    return read_commits(root / "store" / "manifest.log")[0]


@pytest.fixture(autouse=True)
def _no_faults_after():
    yield
    durable.inject()


def test_queued_appends_share_one_commit_and_each_gets_its_own_range(tmp_path):
    s = Store(tmp_path)
    s.append([answer("first")])
    fsyncs = []
    durable.inject(lambda step: fsyncs.append(step) if step.endswith("fsync") else None)
    pending = [s.submit([answer(f"r{k}-{i}", worker=f"w{k}", i=i) for i in range(k + 1)])
               for k in range(5)]
    results = [p.result() for p in pending]  # the first result() leads the whole group
    durable.inject()
    assert [(r.first_seq, r.last_seq) for r in results] == [(2, 2), (3, 4), (5, 7), (8, 11), (12, 16)]
    assert all(p.done() for p in pending)
    assert len(commits(tmp_path)) == 2  # one line for the first append, one for the group
    assert fsyncs == ["segment_fsync", "dir_fsync"]  # one type: the two fsyncs of one append
    recs = Store(tmp_path).read()
    assert [r.seq for r in recs] == list(range(1, 17))


def test_each_request_of_a_group_is_checked_on_its_own(tmp_path):
    s = Store(tmp_path)
    ok = s.submit([answer("a", worker="w-a", version=0)])
    stale = s.submit([answer("b", worker="w-a", version=0)])  # planned after "a": w-a is at 1
    dup_of_group = s.submit([answer("a", worker="w-a")])  # the id "a" of the request before
    repeated = s.submit([answer("c"), answer("c")])  # refused: an id twice in one batch
    mixed = s.submit([answer("a", worker="w-a"), answer("d", worker="w-d"), study("e")])
    assert ok.result().first_seq == 1
    with pytest.raises(StreamVersionConflict, match="expected version 0, current version 1"):
        stale.result()
    r = dup_of_group.result()
    assert r.appended == 0 and r.duplicates == ("a",)
    with pytest.raises(Exception, match="repeated"):
        repeated.result()
    r = mixed.result()
    assert (r.first_seq, r.last_seq, r.duplicates) == (2, 3, ("a",))
    recs = Store(tmp_path).read()
    assert [r.event_id for r in recs] == ["a", "d", "e"]
    assert len(commits(tmp_path)) == 1  # the two requests with events: one multi-file batch


def test_a_failed_group_commit_fails_every_waiter_and_writes_nothing(tmp_path):
    s = Store(tmp_path)
    s.append([answer("first")])
    before = sorted(p.name for p in tmp_path.rglob("*.parquet"))

    def fail(step: str) -> None:
        if step == "dir_fsync":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    durable.inject(fail)
    pending = [s.submit([answer(f"x{k}", worker=f"w{k}")]) for k in range(3)]
    for p in pending:
        with pytest.raises(StoreUnavailable, match="nothing of it was written"):
            p.result()
    durable.inject()
    assert sorted(p.name for p in tmp_path.rglob("*.parquet")) == before
    assert Store(tmp_path).head() == 1
    # the same long-lived store goes on: the group's plans were forgotten with the commit
    assert [tuple(s.append([answer(f"x{k}", worker=f"w{k}")])) for k in range(3)] == [(2, 2), (3, 3), (4, 4)]


def test_threads_appending_at_once_are_grouped_lose_nothing_and_stay_gap_free(tmp_path):
    s = Store(tmp_path)
    threads, per_thread = 8, 12
    acked: dict[str, tuple[int, int]] = {}
    errors: list[BaseException] = []
    lock = threading.Lock()

    def slow_fsync(step: str) -> None:  # a slow disk: requests queue while the leader writes
        if step == "segment_fsync":
            time.sleep(0.01)

    durable.inject(slow_fsync)

    def work(k: int) -> None:
        try:
            for i in range(per_thread):
                eid = f"t{k}-{i}"
                r = s.append([answer(eid, worker=f"w{k}", i=i, version=i)])
                with lock:
                    acked[eid] = (r.first_seq, r.last_seq)
        except BaseException as err:  # reported below
            errors.append(err)

    ts = [threading.Thread(target=work, args=(k,)) for k in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(120)
    durable.inject()
    assert not errors
    n = threads * per_thread
    assert len(acked) == n
    recs = Store(tmp_path).read()
    assert [r.seq for r in recs] == list(range(1, n + 1))
    assert {r.event_id: (r.seq, r.seq) for r in recs} == acked
    for k in range(threads):  # every worker's versions 1..12, in its own order
        assert [r.stream_version for r in recs if r.actor_id == f"w{k}"] == list(range(1, per_thread + 1))
    assert len(commits(tmp_path)) < n  # appends were grouped


# ---------------------------------------------------------------------- kill -9 during groups


def _threaded_child(root: str, tag: str, conn) -> None:
    """Threads append single events in a loop; each acknowledgement is reported at once."""
    s = Store(root)
    out = threading.Lock()

    def work(k: int) -> None:
        for i in range(10_000):
            eid = f"{tag}-{k}-{i}"
            r = s.append([answer(eid, worker=f"{tag}-w{k}", i=i)])
            with out:
                conn.send((eid, r.first_seq))

    ts = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(6)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


@pytest.mark.slow
def test_sigkill_during_group_commits_loses_no_acknowledged_event(tmp_path):
    ctx = mp.get_context("spawn")
    acked: dict[str, int] = {}
    for trial in range(6):
        recv, send = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_threaded_child, args=(str(tmp_path), f"k{trial}", send))
        p.start()
        send.close()
        deadline = time.monotonic() + 60
        got = 0
        while got < 20 + 15 * trial and time.monotonic() < deadline:  # kill mid-stream
            if recv.poll(0.5):
                eid, seq = recv.recv()
                acked[eid] = seq
                got += 1
        p.kill()
        p.join()
        while recv.poll():  # acknowledgements sent before the kill
            try:
                eid, seq = recv.recv()
            except EOFError:
                break
            acked[eid] = seq
        recv.close()
        assert got > 0, "the child appended before it was killed"
    with Store(tmp_path) as s:
        # recover first, as any next writer does: a kill between a batch's manifest line and its
        # rename leaves a batch a reader does not see yet and the next append rolls forward
        s.append([])
        recs = s.read()
        assert s.append([answer("after")]).first_seq == len(recs) + 1
    seqs = [r.seq for r in recs]
    assert seqs == list(range(1, len(recs) + 1))
    ids = {r.event_id: r.seq for r in recs}
    assert len(ids) == len(recs)
    missing = {e: q for e, q in acked.items() if ids.get(e) != q}
    assert not missing, f"acknowledged but not in the log at its seq: {list(missing.items())[:5]}"
