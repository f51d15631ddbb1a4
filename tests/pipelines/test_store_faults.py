"""Torn commits, injected faults at every commit step, recovery, and the lock (issue 12)."""

from __future__ import annotations

import errno
import os
import resource
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pbd.benchmarks.store import snapshot
from pbd_model.events import ActorKind, Envelope, example_event
from pipelines.store import Store, StoreCorrupted, connect, durable
from pipelines.store.arrow import table_for
from pipelines.store.errors import StoreBusy, StoreUnavailable
from pipelines.store.layout import Layout
from pipelines.store.manifest import Commit, append_commit

T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)


def answer(eid: str, worker: str = "w-1", i: int = 0) -> Envelope:
    ev = example_event("QuestionnaireAnswered", worker_id=worker, value=float(i % 100), study_id=None)
    return Envelope(ev, eid, T0 + timedelta(seconds=i), ActorKind.CROWD_WORKER, worker)


def study(eid: str) -> Envelope:
    return Envelope(example_event("StudyDefined", study_id=f"study-{eid}"), eid, T0,
                    ActorKind.SYSTEM, "test")


def batch(tag: str, n: int, multi: bool) -> list[Envelope]:
    out = [answer(f"{tag}-{i}", i=i) for i in range(n)]
    if multi:  # two event types: two segments, the manifest line is the commit point
        out.append(study(f"{tag}-s"))
    return out


def check(root: Path, expected_ids: list[str]) -> None:
    """The log holds exactly `expected_ids`, in order, seq 1..n, every file readable."""
    with Store(root) as s:
        recs = s.read()
    assert [r.event_id for r in recs] == expected_ids
    assert [r.seq for r in recs] == list(range(1, len(recs) + 1))
    for p in (root / "events").rglob("*.parquet"):
        pq.read_table(p)
    assert connect(root).execute("SELECT count(*), count(DISTINCT event_id) FROM events").fetchall() \
        == [(len(expected_ids), len(expected_ids))]


class Fault:
    """Fail the n-th call of `step` (ENOSPC, or a short write then EFBIG as under ulimit -f)."""

    def __init__(self, step: str, kind: str = "enospc", nth: int = 1, rollback_fails: bool = False):
        self.step, self.kind, self.nth, self.rollback_fails = step, kind, nth, rollback_fails
        self.seen = 0
        self.fired = False
        self._armed_write = False

    def hook(self, name: str) -> None:
        if name != self.step or self.fired:
            return
        self.seen += 1
        if self.seen < self.nth:
            return
        self.fired = True
        if self.kind == "short" and name.endswith("_write"):
            self._armed_write = True
            return
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def write(self, fd: int, view: memoryview) -> int:
        if self._armed_write:
            if len(view) > 1 and not getattr(self, "_cut", False):
                self._cut = True
                return os.write(fd, view[: len(view) // 2])  # a short write ...
            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))  # ... then the limit
        return os.write(fd, view)

    def install(self) -> None:
        durable.inject(self.hook, self.write)


FAULTS = [pytest.param(multi, step, kind, id=f"{'multi' if multi else 'one'}-file-{step}-{kind}")
          for multi in (False, True) for step in durable.APPEND_STEPS
          for kind in (("enospc", "short") if step.endswith("_write") else ("enospc",))]


@pytest.mark.parametrize("multi, step, kind", FAULTS)
def test_a_fault_at_any_commit_step_writes_nothing_and_the_retry_commits_once(
        tmp_path, multi, step, kind):
    root = tmp_path / "d"
    first = batch("a", 3, multi)
    s = Store(root)
    s.append(first)
    before = snapshot(root)
    second = batch("b", 4, multi)
    fault = Fault(step, kind)
    fault.install()
    with pytest.raises(StoreUnavailable, match="nothing of it was written"):
        s.append(second)
    durable.inject()
    assert fault.fired
    assert snapshot(root) == before  # no byte of the failed batch anywhere, manifest included
    assert Store(root).head() == len(first)
    # the same (long-lived) store and a new one both go on; the retry commits each id once
    r = s.append(second)
    assert (r.first_seq, r.last_seq) == (len(first) + 1, len(first) + len(second))
    assert Store(root).append(second).appended == 0
    s.close()
    check(root, [e.event_id for e in first + second])


@pytest.mark.parametrize("step", ["manifest_write", "rename", "dir_fsync"])
def test_a_fault_whose_roll_back_also_fails_leaves_all_or_nothing_for_the_next_writer(
        tmp_path, step, monkeypatch):
    root = tmp_path / "d"
    s = Store(root)
    s.append(batch("a", 2, True))
    fault = Fault(step)
    fault.install()
    real_rename, real_open = os.rename, open

    def failing_rename(a, b):
        raise OSError(errno.EIO, "rollback rename fails")

    monkeypatch.setattr(os, "rename", failing_rename)
    import builtins

    def failing_open(path, mode="r", *a, **k):
        if str(path).endswith("manifest.log") and "+" in mode:
            raise OSError(errno.EIO, "rollback truncate fails")
        return real_open(path, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", failing_open)
    second = batch("b", 3, True)
    with pytest.raises(StoreUnavailable, match="next append finishes or drops it"):
        s.append(second)
    monkeypatch.undo()
    durable.inject()
    # a reader sees the first batch, and the second whole or not at all
    seen = [r.event_id for r in Store(root).read()]
    ids1, ids2 = [e.event_id for e in batch("a", 2, True)], [e.event_id for e in second]
    assert seen in (ids1, ids1 + ids2)
    Store(root).append(second)  # recovery, then the retry adds only what is missing
    s.append([answer("c-1")])
    check(root, ids1 + ids2 + ["c-1"])
    assert real_rename is os.rename


def test_a_short_write_under_a_file_size_limit_is_never_acknowledged(tmp_path):
    """The issue's `ulimit -f 48` run: the manifest hits the limit mid-line."""
    root = tmp_path / "d"
    src = tmp_path / "in.jsonl"
    import json

    from pbd_model.events import record_of
    from pbd_model.events.envelope import RecordedEvent

    lines = []
    for i in range(300):
        env = answer(f"e-{i}", worker=f"w-{i % 3}", i=i)
        d = record_of(RecordedEvent(1, env.event_id, env.stream_id, 1, env.occurred_at,
                                    env.occurred_at, env.actor_kind, env.actor_id, 1, env.event))
        lines.append(json.dumps({k: v for k, v in d.items()
                                 if k not in ("seq", "stream_version", "recorded_at")}))
    src.write_text("\n".join(lines) + "\n")
    with Store(root) as s:
        s.append([answer(f"pre-{i}") for i in range(1)])
        for i in range(150):
            s.append([answer(f"pad-{i}", i=i)])
    limit = (root / "store" / "manifest.log").stat().st_size + 2000

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    cmd = [sys.executable, "-m", "pbd.cli", "events", "append", "--data", str(root),
           "--batch", "10", str(src)]
    out = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=cap, cwd=Path.cwd(),
                         timeout=300)
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr and "nothing of it was written" in out.stderr
    acked = [tuple(map(int, line.split()[1:])) for line in out.stdout.splitlines()
             if line.startswith("committed")]
    assert acked  # some batches fitted under the limit
    with Store(root) as s:
        seqs = {r.seq for r in s.read()}
    assert all(q in seqs for a, b in acked for q in range(a, b + 1))  # every ack readable
    # without the limit, re-appending the whole file adds each id exactly once
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=Path.cwd(), timeout=300)
    assert out.returncode == 0, out.stderr
    ids = ["pre-0"] + [f"pad-{i}" for i in range(150)] + [f"e-{i}" for i in range(300)]
    check(root, ids)


def _orphan(root: Path, event_type: str, envelopes, first: int, last: int, seqs, versions):
    lay = Layout(root)
    final = lay.part(event_type, first, last)
    final.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table_for(event_type, envelopes, seqs, versions, T0), final)
    return final


def test_a_torn_multi_file_batch_is_adopted_whole_or_quarantined(tmp_path):
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])
    # a two-file batch 2..3 whose files are in place but whose line was lost (power loss)
    _orphan(root, "QuestionnaireAnswered", [answer("a2")], 2, 3, [2], [2])
    _orphan(root, "StudyDefined", [study("s3")], 2, 3, [3], [1])
    with Store(root) as s:
        assert s.append([answer("a4")]).first_seq == 4
    check(root, ["a1", "a2", "s3", "a4"])
    # the same with one of its two files missing: never half a batch; the ids stay appendable
    root2 = tmp_path / "d2"
    with Store(root2) as s:
        s.append([answer("a1")])
    _orphan(root2, "QuestionnaireAnswered", [answer("a2")], 2, 3, [2], [2])
    with Store(root2) as s:
        assert s.append([answer("a2"), study("s3")]).first_seq == 2
    check(root2, ["a1", "a2", "s3"])
    assert "seqs are not exactly 2..3" in (root2 / "store" / "quarantine" / "README.txt").read_text()


def test_an_orphan_holding_an_id_already_in_the_log_is_never_adopted(tmp_path):
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1"), answer("a2")])
    _orphan(root, "QuestionnaireAnswered", [answer("a1")], 3, 3, [3], [3])  # a1 again
    with Store(root) as s:
        s.append([answer("a3")])
    check(root, ["a1", "a2", "a3"])
    assert "already in the log" in (root / "store" / "quarantine" / "README.txt").read_text()


def test_a_damaged_manifest_is_reported_and_never_truncated(tmp_path):
    root = tmp_path / "d"
    with Store(root) as s:
        for i in range(3):
            s.append([answer(f"a{i}")])
    m = root / "store" / "manifest.log"
    data = bytearray(m.read_bytes())
    data[5] ^= 0xFF  # the first line's json, with two good lines after it
    m.write_bytes(bytes(data))
    with Store(root) as s, pytest.raises(StoreCorrupted, match="restore the file"):
        s.append([answer("x")])
    assert m.read_bytes() == bytes(data)


def test_a_second_writer_waits_then_names_the_holder(tmp_path):
    root = tmp_path / "d"
    holder = Store(root)
    holder.append([answer("a1")])
    started = threading.Event()
    release = threading.Event()

    def hold():
        with holder._mutex, holder._locked():
            started.set()
            release.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    started.wait(5)
    waiting = Store(root, lock_timeout_s=0.3)
    t0 = time.monotonic()
    with pytest.raises(StoreBusy, match=rf"locked by another writer \(pid {os.getpid()}\)"):
        waiting.append([answer("a2")])
    assert time.monotonic() - t0 >= 0.3
    release.set()
    t.join()
    assert waiting.append([answer("a2")]).first_seq == 2


def test_garbage_in_the_lock_file_changes_nothing(tmp_path):
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])
    (root / "store" / "lock").write_bytes(b"\xff\x00garbage 1 2 x\n" * 100)
    with Store(root) as s:
        assert s.append([answer("a2")]).first_seq == 2
    check(root, ["a1", "a2"])


def _writer(root: str, tag: str, n: int) -> None:
    with Store(root) as s:
        for i in range(n):
            s.append([answer(f"{tag}-{i}-{k}", worker=f"w-{tag}", i=k) for k in range(5)]
                     + ([study(f"{tag}-{i}-s")] if i % 3 == 0 else []))


def test_deleting_the_lock_file_under_live_writers_loses_and_duplicates_nothing(tmp_path):
    import multiprocessing as mp

    root = tmp_path / "d"
    Store(root).append([answer("first")])
    ctx = mp.get_context("forkserver")
    procs = [ctx.Process(target=_writer, args=(str(root), f"p{p}", 30)) for p in range(3)]
    for p in procs:
        p.start()
    deleted = 0
    while any(p.is_alive() for p in procs):
        for name in ("lock", "tmp"):  # what an operator "cleaning a stale lock" removes
            target = root / "store" / name
            if name == "lock" and target.exists():
                target.unlink(missing_ok=True)
                deleted += 1
        time.sleep(0.002)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    assert deleted > 0
    expected = {"first"} | {f"p{p}-{i}-{k}" for p in range(3) for i in range(30) for k in range(5)} \
        | {f"p{p}-{i}-s" for p in range(3) for i in range(0, 30, 3)}
    with Store(root) as s:
        recs = s.read()
    assert len(recs) == len(expected) and {r.event_id for r in recs} == expected
    assert [r.seq for r in recs] == list(range(1, len(expected) + 1))
    for stream in {r.stream_id for r in recs}:
        v = [r.stream_version for r in recs if r.stream_id == stream]
        assert v == list(range(1, len(v) + 1))


@pytest.mark.parametrize("fresh", [True, False], ids=["new-directory", "existing-log"])
def test_a_read_only_data_directory_is_a_one_line_error_with_exit_1(tmp_path, monkeypatch, capsys,
                                                                     fresh, read_only):
    """EROFS from every call that creates or writes (we run as root, so chmod cannot show it)."""
    from pbd.cli import main

    root = tmp_path / "d"
    if not fresh:
        Store(root).append([answer("a1")])
    before = snapshot(root) if root.exists() else {}
    read_only(root)
    src = tmp_path / "in.jsonl"
    src.write_text('{"event_type": "StudyDefined", "event_id": "x", "occurred_at": '
                   '"2014-02-28T13:46:06Z", "actor_kind": "system", "actor_id": "t", '
                   '"study_id": "s", "name": "n", "robot": "pr2", "source": "t", "simulated": true}\n')
    assert main(["events", "append", "--data", str(root), str(src)]) == 1
    err = capsys.readouterr().err
    assert "Read-only file system" in err and "Traceback" not in err and len(err.splitlines()) == 1
    monkeypatch.undo()
    assert (snapshot(root) if root.exists() else {}) == before


def test_removing_store_tmp_under_a_long_lived_writer_is_harmless(tmp_path):
    import shutil

    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])
        shutil.rmtree(root / "store" / "tmp")
        s.append([answer("a2"), study("s3")])
    check(root, ["a1", "a2", "s3"])


def test_a_power_loss_that_kept_a_two_file_batchs_line_but_not_all_its_renames_drops_it_whole(
        tmp_path):
    """An append's commit point is its durable renames (the manifest line is not fsynced, nor
    `store/tmp/`): after a power loss the line of a batch may survive with one segment in place
    and the other nowhere. That batch was never acknowledged: its line goes, its segment in
    place is quarantined, and its retry appends it once."""
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])
    lay = Layout(root)
    in_place = _orphan(root, "QuestionnaireAnswered", [answer("a2")], 2, 3, [2], [2])
    append_commit(lay.manifest, Commit(2, 3, (lay.relative(in_place),
                                              lay.relative(lay.part("StudyDefined", 2, 3)))))
    with Store(root) as s:
        assert s.head() == 1  # a reader never sees half of it
        assert s.append([answer("a2"), study("s3")]).first_seq == 2
    check(root, ["a1", "a2", "s3"])
    assert "never acknowledged" in (root / "store" / "quarantine" / "README.txt").read_text()


class _Death(BaseException):
    """Not an OSError: the writer stops where it is, nothing rolled back (as under SIGKILL)."""


@pytest.mark.parametrize("damage", ["empty", "short", "same_size"])
def test_a_power_loss_that_kept_a_batchs_renames_but_not_a_segments_data_drops_it_whole(
        tmp_path, damage):
    """The one flush wait (`durable.fsync_commit`: segments and folders fsynced at once after
    the renames) lets a power loss keep a rename, and the line, whose segment's data never
    reached the disk: an empty file (ext4's delayed allocation), a short one, or (another file
    system) garbage of the right size. That batch was never acknowledged: a reader does not see
    a file of the wrong size, the next writer checks the last batch's recorded sizes and crc32,
    drops the line, quarantines the files, and the retry appends the batch once."""
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])
        s.append([answer("a2"), study("s3")])
    seg = Layout(root).part("StudyDefined", 2, 3)
    data = seg.read_bytes()
    torn = {"empty": b"", "short": data[: len(data) // 2],
            "same_size": data[:100] + bytes(len(data) - 200) + data[-100:]}[damage]
    seg.write_bytes(torn)
    with Store(root) as s:
        if damage != "same_size":
            assert s.head() == 1  # a reader never sees a file of the wrong size
        r = s.append([answer("a2"), study("s3")])
        assert (r.first_seq, r.appended, r.duplicates) == (2, 2, ())
    check(root, ["a1", "a2", "s3"])
    readme = (root / "store" / "quarantine" / "README.txt").read_text()
    assert "StudyDefined" in readme and "never became durable whole" in readme


def test_a_batch_whose_writer_died_before_its_flush_is_made_durable_by_the_next_writer(tmp_path):
    """A writer killed after its renames and before its one flush wait leaves a whole batch
    (its line, its files in place) that is not durable: the next writer fsyncs its files and
    folders (`recovery_fsync`) before it builds on it."""
    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1")])

    def die(name: str) -> None:
        if name == "segment_fsync":
            raise _Death(name)

    durable.inject(die)
    try:
        with Store(root) as s, pytest.raises(_Death):
            s.append([answer("a2"), study("s3")])
    finally:
        durable.inject()
    steps: list[str] = []
    durable.inject(steps.append)
    try:
        with Store(root) as s:
            s.append([answer("a4")])
    finally:
        durable.inject()
    assert steps.count("recovery_fsync") == 4  # its two segments and their two folders
    assert steps.index("recovery_fsync") < steps.index("segment_write")  # before our own batch
    check(root, ["a1", "a2", "s3", "a4"])


def test_manifest_lines_carry_sizes_and_crcs_and_older_lines_still_read(tmp_path):
    from pipelines.store.manifest import read_commits

    root = tmp_path / "d"
    with Store(root) as s:
        s.append([answer("a1"), study("s2")])
    (c,), _, torn = read_commits(Layout(root).manifest)
    assert isinstance(c, Commit)
    assert not torn and len(c.sizes) == len(c.crcs) == len(c.files) == 2
    assert [(root / f).stat().st_size for f in c.files] == list(c.sizes)
    old = tmp_path / "old.log"
    append_commit(old, Commit(1, 1, ("events/event_type=StudyDefined/x.parquet",)))
    (o,), _, torn = read_commits(old)
    assert isinstance(o, Commit)
    assert not torn and o.sizes == () and o.crcs == ()
    bad = tmp_path / "bad.log"  # sizes for two files, one file: not a valid line (torn)
    append_commit(bad, Commit(1, 1, ("events/event_type=StudyDefined/x.parquet",), (1, 2), (3, 4)))
    assert read_commits(bad)[0] == [] and read_commits(bad)[2]
