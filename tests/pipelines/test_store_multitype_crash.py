"""A batch of three event types (three segments and three folders, fsynced at once after the
renames: the append's one flush wait) killed by SIGKILL at every instant of its commit: before
each step of each file, and while the concurrent fsyncs are in flight. After each kill the batch
is whole or absent, nothing unreadable is visible, and re-appending it commits each event
exactly once. (The power loss the one flush wait allows, a rename and the line durable before
the segment's data, is simulated in `test_store_faults.py`.)"""

from __future__ import annotations

import os
import signal
import threading
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pbd.benchmarks.store import _ctx, check_log
from pbd_model.events import ActorKind, Envelope, example_event
from pipelines.store import Store, connect, durable

pytestmark = pytest.mark.slow  # (a forkserver child per kill)

T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)
TYPES = ("QuestionnaireAnswered", "StudyDefined", "QuestionnaireTextAnswered")


def _batch(tag: str) -> list[Envelope]:
    out = []
    for i in range(3):
        out.append(Envelope(example_event("QuestionnaireAnswered", worker_id="w-1", value=float(i),
                                          study_id=None), f"{tag}-a{i}", T0 + timedelta(seconds=i),
                            ActorKind.CROWD_WORKER, "w-1"))
    out.append(Envelope(example_event("StudyDefined", study_id=f"study-{tag}"), f"{tag}-s", T0,
                        ActorKind.SYSTEM, "test"))
    out.append(Envelope(example_event("QuestionnaireTextAnswered", worker_id="w-1", study_id=None),
                        f"{tag}-t", T0, ActorKind.CROWD_WORKER, "w-1"))
    return out


def _child(root: str, step: str, nth: int, conn) -> None:
    """Commit one batch, then append the next and die by SIGKILL at the `nth` call of `step`
    (`in_flight`: inside an fsync thread, after its own fsync returned, while the others of the
    same `fsync_commit` may still be running)."""
    store = Store(root)
    store.append(_batch("before"))
    seen = 0

    def die(name: str) -> None:
        nonlocal seen
        if name == step:
            seen += 1
            if seen == nth:
                os.kill(os.getpid(), signal.SIGKILL)

    if step == "in_flight":
        real = os.fsync
        armed = {"on": False}

        def hook(name: str) -> None:
            armed["on"] = armed["on"] or name in ("segment_fsync", "dir_fsync")

        def fsync(fd: int) -> None:
            real(fd)
            if armed["on"] and threading.current_thread().name.startswith("pbd-fsync"):
                os.kill(os.getpid(), signal.SIGKILL)

        os.fsync = fsync
        durable.inject(hook)
    else:
        durable.inject(die)
    conn.send("ready")
    store.append(_batch("killed"))
    conn.send("no crash")


# in the order of the protocol (`durable.APPEND_STEPS`): segment_fsync and dir_fsync are announced
# after the renames, before the one `fsync_commit`; in_flight: inside it
KILLS = [(s, n) for s in ("segment_write", "rename", "segment_fsync", "dir_fsync") for n in (1, 2, 3)]
KILLS += [("manifest_write", 1), ("in_flight", 1)]


@pytest.mark.parametrize("step, nth", KILLS, ids=[f"{s}-{n}" for s, n in KILLS])
def test_a_three_type_append_killed_anywhere_is_whole_or_absent_and_retries_once(tmp_path, step, nth):
    root = tmp_path / "d"
    ctx = _ctx()
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_child, args=(str(root), step, nth, child))
    proc.start()
    child.close()
    assert parent.poll(60) and parent.recv() == "ready"
    proc.join(60)
    assert proc.exitcode == -signal.SIGKILL, f"the child was not killed at {step} #{nth}"
    try:
        msg = parent.recv()
    except EOFError:  # the pipe closed by the kill
        msg = None
    assert msg is None  # it never acknowledged the killed batch
    killed = [e.event_id for e in _batch("killed")]
    before = [e.event_id for e in _batch("before")]
    # a reader before any writer recovers: the first batch whole, the killed one whole or absent
    with Store(root) as s:
        seen = [r.event_id for r in s.read()]
    assert seen[: len(before)] == before
    assert seen[len(before):] in ([], killed)
    # the next writer recovers; the retry commits every event of the batch exactly once
    with Store(root) as s:
        r = s.append(_batch("killed"))
        assert r.appended + len(r.duplicates) == len(killed)
        recs = s.read()
    assert sorted(r.event_id for r in recs) == sorted(before + killed)
    assert [r.seq for r in recs] == list(range(1, len(recs) + 1))
    assert {r.event_type for r in recs} == set(TYPES)
    for p in (root / "events").rglob("*.parquet"):
        pq.read_table(p)
    assert connect(root).execute("SELECT count(*), count(DISTINCT event_id) FROM events").fetchall() \
        == [(len(recs), len(recs))]
    out = check_log(root, [(1, len(before))])
    assert out["lost"] == 0 and out["gaps"] == 0 and out["unreadable_files"] == 0
    assert not any(Path(root, "store", "tmp").iterdir())  # no temporary left behind


def test_a_child_forked_after_the_parent_fsynced_at_once_commits_multi_type_batches(tmp_path):
    """The fsync threads are the parent's: a forked child makes its own (else it would queue
    fsyncs that no thread runs, and hang)."""
    import multiprocessing as mp

    with Store(tmp_path / "parent") as s:
        s.append(_batch("p"))  # the parent's fsync threads exist now
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    proc = ctx.Process(target=_fork_child, args=(str(tmp_path / "child"), q))
    proc.start()
    proc.join(60)
    if proc.is_alive():
        proc.kill()
        pytest.fail("the forked child hung in its multi-type append")
    assert proc.exitcode == 0 and q.get(timeout=5) == len(_batch("c"))


def _fork_child(root: str, q) -> None:
    with Store(root) as s:
        q.put(s.append(_batch("c")).appended)
