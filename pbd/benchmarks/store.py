"""`pbd bench store`: ingest rate, durable single-append latency, SIGKILL crash trials, SQL group-by.

Each figure comes with a baseline measured in the same run on the same disk:
- ingest: `Store.append` of pre-built, validated envelopes (StepRecorded) in batches of
  10,000, per wall-clock second and per CPU second of this process (the wall figure drops
  when other work shares the cores), vs writing the same Arrow rows with
  `pyarrow.parquet.write_table` + fsync (no seq, no checks, no manifest);
- single append: p50 / p99 of one-event `Store.append` (durable), its CPU (this thread's,
  user + system) and the fsyncs it makes, vs a bare write + fsync + rename + directory fsync
  of a tiny file; and two-type appends (an editor's undo / redo: two segments), their fsyncs
  and flush waits, p50 / p99 in turn in the same run: the protocol's one flush wait (segments
  and folders fsynced at once after the renames, `durable.fsync_commit`), the protocol before
  (`durable.ONE_FLUSH = False`: the segments at once, then the folders: two waits), and every
  fsync one after the other;
- crash trials (`--crash-trials`, default 1000; a fresh directory every 100): a child process
  first retries the batch the previous kill interrupted, then appends in a loop (batches of
  1..50, mixing two event types so that batches span two files) and is SIGKILLed at a random
  instant; afterwards every seq it reported as committed must be readable, every visible file
  readable, seq gap-free, no event id twice, and a new append must succeed;
- fault trials (`--fault-rounds`): ENOSPC and short writes injected at every commit step
  (`pipelines.store.durable.APPEND_STEPS`), one- and two-file batches: refused, no file changed, the
  retry commits each event once;
- recovery (`--recovery-events`): a child dies just before each commit step while appending a
  batch; a new writer's recovery + retry of it vs a first append of the same batch (<= 2x);
- compaction (`--compact-events`, `--compact-crash-trials`): `pbd events compact` of a log of
  small segments (events per merged-in second), vs the bare work it cannot avoid: reading the
  same files with pyarrow and writing them as one Parquet file + fsync; then SIGKILL trials at
  random instants of a compaction and at each of its steps, and ENOSPC / short writes at each
  step (`compact_crash_trials`, `compact_step_crashes`, `compact_fault_trials`);
- SQL: a group-by over N (default 10 million) events through `pbd sql`'s connection (views
  over the files) and through the `pbd sql` command (a fresh process), vs DuckDB over one
  `read_parquet` glob of the same files.
The crash and concurrency machinery is shared with tests/pipelines/test_store_durability.py.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from multiprocessing.context import ForkServerContext
from pathlib import Path

import numpy as np

__all__ = ["check_log", "compact_crash_trials", "compact_fault_trials", "compact_step_crashes",
           "compact_with_reader_process",
           "concurrent_appends", "crash_trials", "fault_trials", "recovery_bench", "register",
           "small_segment_log"]

_T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)
PARTS = ("ingest", "single", "crash", "faults", "recovery", "compact", "sql")  # `--only` chooses among them


def _ctx() -> ForkServerContext:
    """A forkserver context with the store pre-imported: children start in milliseconds, and no
    child is forked from a process whose thread pools (polars, Arrow) are already running."""
    ctx = mp.get_context("forkserver")  # (typed: the forkserver overload)
    # the modules themselves, not the package: `pipelines.store` exports its names lazily, so
    # preloading only the package would leave every child to import pyarrow and polars itself
    ctx.set_forkserver_preload(["pipelines.store.log", "pipelines.store.manifest",
                                "pipelines.store.layout", "pipelines.store.compact",
                                "pbd_model.events", "pbd.benchmarks.store"])
    return ctx


def _answer(worker: str, eid: str, i: int):
    from pbd_model.events import ActorKind, Envelope, QuestionnaireAnswered

    return Envelope(
        QuestionnaireAnswered(worker_id=worker, instrument="NASA-TLX", item=f"item-{i % 6}",
                              value=float(i % 101), scale_min=0.0, scale_max=100.0),
        eid, _T0 + timedelta(seconds=i), ActorKind.CROWD_WORKER, worker,
    )


def _study(eid: str, i: int):
    from pbd_model.events import ActorKind, Envelope, StudyDefined

    return Envelope(
        StudyDefined(study_id=f"study-{eid}", name="crash", robot="pr2", source="bench",
                     simulated=True),
        eid, _T0 + timedelta(seconds=i), ActorKind.SYSTEM, "bench",
    )


def _crash_batches(tag: str, seed: int):
    """The batches a crash child appends, in order: 1..50 events, every 7th a StudyDefined
    (so most batches span two files), deterministic in (tag, seed) so a retry can rebuild one."""
    rng = np.random.default_rng(seed)
    n = 0
    while True:
        size = int(rng.integers(1, 51))
        batch = []
        for _ in range(size):
            n += 1
            eid = f"{tag}-{n}"
            batch.append(_study(eid, n) if n % 7 == 0 else _answer(f"w-{tag}", eid, n))
        yield batch


def _crash_child(root: str, tag: str, seed: int, retry, conn) -> None:
    """Append forever, sending (first, last) after each append returns (= acknowledged).

    `retry` = (tag, seed, k): first re-append batch k of that earlier child, the one its kill
    interrupted (a client retrying an unacknowledged append: its ids must not go in twice)."""
    from pipelines.store import Store

    store = Store(root)
    retry_then_ready(store, retry, conn)
    for batch in _crash_batches(tag, seed):
        first, last = store.append(batch)
        conn.send((first, last))


def retry_then_ready(store, retry, conn) -> None:
    """A crash child's start: re-append batch k of `retry` = (tag, seed, k) (sending its ack
    when it appended anything), recover and catch up, then send `("ready", 0)`."""
    import itertools

    if retry is not None:
        r_tag, r_seed, k = retry
        res = store.append(next(itertools.islice(_crash_batches(r_tag, r_seed), k, None)))
        if res.appended:
            conn.send((res.first_seq, res.last_seq))
    store.append([])  # recover and catch up before the kill window opens
    conn.send(("ready", 0))


def kill_at_random(proc, parent, child, rng: np.random.Generator, max_delay_s: float, *,
                   start_s: float, first_ack_s: float,
                   before_kill: Callable[[], object] | None = None) -> tuple[list, int, float]:
    """Start a crash child (`proc`, sending on `child`: the ack of its retry if any, then
    `("ready",)`, then `(first, last)` per acknowledged append) and SIGKILL it at a random
    instant, up to `max_delay_s`, after its first acknowledged append (on a loaded machine a
    fixed delay from the start could end every trial before any commit).

    Returns:
        (every ack it sent, the retry's included; how many appends of its loop were
        acknowledged; the random delay before the kill [s]).
    """
    proc.start()
    child.close()
    acks: list = []
    while True:  # the retry's ack (if any), then ready
        if not parent.poll(start_s):
            proc.kill()
            raise RuntimeError("crash child did not start")
        msg = parent.recv()
        if msg[0] == "ready":
            break
        acks.append(msg)
    acked = 0
    if parent.poll(first_ack_s):
        acks.append(parent.recv())
        acked += 1
    delay = float(rng.uniform(0, max_delay_s))
    time.sleep(delay)
    if before_kill is not None:
        before_kill()
    proc.kill()  # SIGKILL
    proc.join()
    while True:
        try:
            msg = parent.recv()
        except (EOFError, OSError):
            break
        acks.append(msg)
        acked += 1
    parent.close()
    return acks, acked, delay


def check_log(root: str | os.PathLike[str], acknowledged: list[tuple[int, int]]) -> dict:
    """Check the invariants after crashes; return the counts (`lost`, `unreadable`, `gaps` ...).

    Runs one more append first (so a batch committed but not rolled forward is recovered, as
    any next writer would), then reads every file a DuckDB glob would see.
    """
    import duckdb
    import pyarrow.parquet as pq

    from pipelines.store import Store

    root = Path(root)
    unreadable = 0
    for p in sorted((root / "events").glob("**/*.parquet")):
        try:
            pq.read_table(p)
        except Exception:
            unreadable += 1
    store = Store(root)
    extra = store.append([_answer("w-check", f"check-{time.time_ns()}", 0)])
    store.close()
    con = duckdb.connect()
    glob = str(root / "events" / "**" / "*.parquet").replace("'", "''")
    cols = con.execute(
        f"SELECT seq, event_id FROM read_parquet('{glob}', hive_partitioning = true, "
        "union_by_name = true)").fetchnumpy()
    seqs = np.sort(np.asarray(cols["seq"]))
    n_ids = len(set(cols["event_id"].tolist()))
    con.close()
    present = set(seqs.tolist())
    lost = sum(1 for a, b in acknowledged for s in range(a, b + 1) if s not in present)
    head = int(seqs[-1]) if seqs.size else 0
    gaps = head - int(seqs.size) if seqs.size else 0
    duplicates = int(seqs.size - np.unique(seqs).size)
    return {"acknowledged_events": sum(b - a + 1 for a, b in acknowledged), "lost": lost,
            "unreadable_files": unreadable, "gaps": gaps, "duplicate_seqs": duplicates,
            "duplicate_event_ids": int(seqs.size - n_ids),
            "head": head, "append_after_crash_ok": extra.appended == 1}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds a live process has used so far (Linux /proc; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def crash_trials(root: str | os.PathLike[str], trials: int, *, seed: int = 0,
                 max_delay_s: float = 0.15, per_dir: int = 100) -> dict:
    """Run `trials` SIGKILL trials and check the log afterwards (a fresh data directory under
    `root` every `per_dir` trials, so a trial costs the same whatever `trials` is).

    Each trial starts a child that first retries the batch the previous kill interrupted, then
    appends in a loop; the kill lands at a random instant (up to `max_delay_s`) after its first
    acknowledged append.

    Also returns what a trial costs, to size a run (issue 12: 1,000 trials in <= 20 min):
    `trial_wall_s` (mean wall per trial, the checks included), `trial_cpu_s` (mean CPU per
    trial of this process and the child, read just before the kill) and `trial_wait_s` (the
    mean random delay before the kill, idle by design). Under load the wall grows with the
    other work; the CPU does not."""
    root = Path(root)
    ctx = _ctx()
    t_start, cpu_start, child_cpu = time.perf_counter(), time.process_time(), 0.0
    waited = 0.0
    rng = np.random.default_rng(seed)
    totals: dict = {}
    states = {"killed_mid_commit": 0, "killed_with_temporaries": 0, "killed_with_torn_manifest": 0}
    for block in range(0, trials, per_dir):
        d = root / f"block-{block // per_dir:04d}"
        d.mkdir(parents=True, exist_ok=True)
        acknowledged: list[tuple[int, int]] = []
        retry = None
        for t in range(block, min(trials, block + per_dir)):
            tag, child_seed = f"t{seed}-{t}", seed * 100003 + t
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_crash_child, args=(str(d), tag, child_seed, retry, child))
            cpu: list[float] = []
            acks, acked_batches, delay = kill_at_random(
                proc, parent, child, rng, max_delay_s, start_s=120, first_ack_s=60,
                before_kill=lambda p=proc, cpu=cpu: cpu.append(_cpu_s(p.pid) if p.pid else 0.0))
            acknowledged += acks
            waited += delay
            child_cpu += sum(cpu)
            _note_crash_state(d, states)
            retry = (tag, child_seed, acked_batches)
        result = check_log(d, acknowledged)
        for k, v in result.items():
            if k == "append_after_crash_ok":
                totals[k] = totals.get(k, True) and v
            elif k != "head":
                totals[k] = totals.get(k, 0) + v
        shutil.rmtree(d, ignore_errors=True)
    totals["trials"] = trials
    totals.update(states)
    if trials:
        totals["trial_wall_s"] = (time.perf_counter() - t_start) / trials
        totals["trial_cpu_s"] = (time.process_time() - cpu_start + child_cpu) / trials
        totals["trial_wait_s"] = waited / trials
        totals["1000_trials_min_at_this_wall"] = totals["trial_wall_s"] * 1000 / 60
        # a quiet machine: the CPU of a trial plus its idle wait (both cores free for it)
        totals["1000_trials_min_at_cpu_plus_wait"] = \
            (totals["trial_cpu_s"] + totals["trial_wait_s"]) * 1000 / 60
    return totals


def _note_crash_state(root: Path, states: dict) -> None:
    """What the kill left for the next writer to recover (counts which recovery paths ran)."""
    from pipelines.store.layout import Layout
    from pipelines.store.manifest import read_commits

    lay = Layout(root)
    commits = read_commits(lay.manifest)[0]
    if commits and not all((root / rel).exists() for rel in commits[-1].files):
        states["killed_mid_commit"] += 1  # a manifest line whose segments are not in place
    if lay.tmp.exists() and any(lay.tmp.iterdir()):
        states["killed_with_temporaries"] += 1
    if read_commits(lay.manifest)[2]:
        states["killed_with_torn_manifest"] += 1


class _Fault:
    """Fail one commit step once: ENOSPC, or (write steps) a short write then EFBIG."""

    def __init__(self, step: str, kind: str):
        self.step, self.kind, self.fired, self.cut = step, kind, False, False

    def hook(self, name: str) -> None:
        if name == self.step and not self.fired:
            self.fired = True
            if self.kind == "enospc":
                import errno

                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def write(self, fd: int, view) -> int:
        if self.fired and self.kind == "short":
            if not self.cut and len(view) > 1:
                self.cut = True
                return os.write(fd, view[: len(view) // 2])
            import errno

            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))
        return os.write(fd, view)


def _refused_under(root: Path, step: str, kind: str, act: Callable[[], object]) -> tuple[bool, bool]:
    """Run `act` (an append, a compaction) with a fault injected at `step`: (whether it was
    refused with `StoreUnavailable`, whether any file under `root` changed)."""
    from pipelines.store import durable
    from pipelines.store.errors import StoreUnavailable

    before = snapshot(root)
    fault = _Fault(step, kind)
    durable.inject(fault.hook, fault.write)
    try:
        act()
        refused = False
    except StoreUnavailable:
        refused = True
    finally:
        durable.inject()
    return refused, snapshot(root) != before


def fault_trials(root: str | os.PathLike[str], rounds: int = 3) -> dict:
    """Inject ENOSPC and short writes at every step of a commit, for one-file and two-file
    batches, `rounds` times each: the append must fail with StoreUnavailable, leave every file
    as it was, and its retry must commit each event once."""
    from pipelines.store import Store, durable

    root = Path(root)
    cases = [(multi, step, kind) for multi in (False, True) for step in durable.APPEND_STEPS
             for kind in ("enospc", "short") if kind == "enospc" or step.endswith("_write")]
    out = {"fault_trials": 0, "fault_not_refused": 0, "fault_changed_files": 0,
           "fault_lost": 0, "fault_duplicates": 0}
    store = Store(root)
    n = 0
    expected: list[str] = []
    for r in range(rounds):
        for multi, step, kind in cases:
            n += 1
            batch = [_answer("w-fault", f"f{n}-{i}", i) for i in range(1 + n % 20)]
            if multi:
                batch.append(_study(f"f{n}-s", n))
            refused, changed = _refused_under(root, step, kind, lambda b=batch: store.append(b))
            out["fault_trials"] += 1
            out["fault_not_refused"] += not refused
            out["fault_changed_files"] += changed
            retry = Store(root) if r % 2 else store  # a new writer, or the same long-lived one
            retry.append(batch)  # commits the batch, each event once
            if retry is not store:
                retry.close()
            expected += [e.event_id for e in batch]
    store.close()
    with Store(root) as s:
        ids = [rec.event_id for rec in s.read()]
    out["fault_lost"] = len(set(expected) - set(ids)) + len(set(ids) - set(expected))
    out["fault_duplicates"] = len(ids) - len(set(ids))
    return out


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under the data dir except the lock (the holder's pid), with its content."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "lock"}


def _crash_at_child(root: str, step: str, n: int, conn) -> None:
    """Append the recovery bench's batch and die (os._exit: no clean-up, like SIGKILL) just
    before `step`."""
    from pipelines.store import Store, durable

    batch = _recovery_batch(n)
    store = Store(root)
    store.append([])

    def die(name: str) -> None:
        if name == step:
            os._exit(9)

    conn.send("ready")
    durable.inject(die)
    store.append(batch)
    conn.send("no crash")


def _recovery_batch(n: int) -> list:
    out = [_answer(f"w-{i % 50}", f"r-{i}", i) for i in range(n)]
    return out + [_study(f"r-s{k}", k) for k in range(max(1, n // 100))]


def recovery_bench(root: str | os.PathLike[str], n: int = 10_000, prior: int = 20) -> dict:
    """Recovery after a crash at each commit step vs a first append of the same batch.

    A log of `prior` batches; then a batch of `n` two-type events appended by a new `Store`
    (the first append, catch-up included) vs: a child dies just before each commit step while
    appending it, and a new `Store` appends it again (recovery + retry, catch-up included).
    Each figure is the best of 3 runs, the first append's and every recovery's alike.
    """
    from pipelines.store import Store, durable

    root = Path(root)
    base = root / "base"
    with Store(base) as s:
        for b in range(prior):
            s.append([_answer(f"w-{i % 50}", f"p{b}-{i}", i) for i in range(n // 10)])
    batch = _recovery_batch(n)

    def first_append() -> float:
        d = root / "first"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(base, d)
        t = time.perf_counter()
        with Store(d) as s:
            s.append(batch)
        return time.perf_counter() - t

    first = min(first_append() for _ in range(3))
    ctx = _ctx()
    out: dict = {"recovery_batch_events": len(batch), "recovery_first_append_s": first}
    worst = 0.0
    for step in durable.APPEND_STEPS:
        times = []
        for attempt in range(3):  # the best of 3, as the first append: like is compared with like
            d = root / f"crash-{step}-{attempt}"
            shutil.copytree(base, d)
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_crash_at_child, args=(str(d), step, n, child))
            proc.start()
            child.close()
            parent.recv()
            proc.join()
            parent.close()
            t = time.perf_counter()
            with Store(d) as s:
                s.append(batch)
            times.append(time.perf_counter() - t)
            with Store(d) as s:
                ok = s.head() == prior * (n // 10) + len(batch)
            out["recovery_all_ok"] = out.get("recovery_all_ok", True) and ok and proc.exitcode == 9
            shutil.rmtree(d, ignore_errors=True)
        dt = min(times)
        out[f"recovery_after_{step}_s"] = dt
        worst = max(worst, dt)
    out["recovery_vs_first_append_max"] = worst / first
    return out


# --------------------------------------------------------------------------- compaction


def small_segment_log(root: str | os.PathLike[str], appends: int, *, seed: int = 0) -> list[str]:
    """A log of `appends` small appends through `Store.append` (1..4 events each; every 5th
    event a StudyDefined, so some batches span two files): the event ids in seq order."""
    from pipelines.store import Store

    rng = np.random.default_rng(seed)
    ids: list[str] = []
    with Store(root) as store:
        for b in range(appends):
            batch = []
            for _ in range(int(rng.integers(1, 5))):
                n = len(ids) + len(batch) + 1
                eid = f"c{seed}-{n}"
                batch.append(_study(eid, n) if n % 5 == 0 else _answer(f"w-{b % 7}", eid, n))
            store.append(batch)
            ids += [e.event_id for e in batch]
    return ids


_CRASH_MAX_BYTES = 40_000  # [bytes] small merged files: a compaction of the crash log is many runs


def _compact_child(root: str, die_at: tuple[str, int] | None, conn) -> None:
    """Compact `root` (a kill lands while it runs); `die_at` = (step, n): exit just before the
    n-th call of that durable step, or ("sweep", n) before the n-th removal of a merged file."""
    from pipelines.store import Store, durable
    from pipelines.store.compact import compact

    store = Store(root)
    store.append([])  # recover and catch up before the kill window opens
    if die_at is not None:
        step, nth = die_at
        seen = [0]

        def die(name: str) -> None:
            if name == step:
                seen[0] += 1
                if seen[0] >= nth:
                    os._exit(9)

        if step == "sweep":
            from pipelines.store import sweep

            real = sweep._unlink

            def unlink(p: Path) -> None:
                die("sweep")
                real(p)

            sweep._unlink = unlink
        else:
            durable.inject(die)
    conn.send("ready")
    t = time.perf_counter()
    compact(store, max_bytes=_CRASH_MAX_BYTES)
    conn.send(("done", time.perf_counter() - t))


def _compact_state(root: Path, states: dict) -> None:
    """Which window of a compaction the kill left (counts which recovery paths ran)."""
    from pipelines.store.layout import Layout
    from pipelines.store.manifest import Compaction, contained, read_commits

    lay = Layout(root)
    records = read_commits(lay.manifest)[0]
    done = sum(isinstance(r, Compaction) for r in records)
    if 0 < done < states["_merges_uncrashed"]:
        states["killed_partly_compacted"] += 1
    if records and isinstance(records[-1], Compaction) and not (root / records[-1].file).exists():
        states["killed_after_record_before_rename"] += 1
    if any(contained(p.name for p in d.iterdir())[1] for d in lay.events.glob("event_type=*")):
        states["killed_with_merged_segments_left"] += 1
    if lay.tmp.exists() and any(lay.tmp.iterdir()):
        states["killed_with_temporaries"] += 1
    if read_commits(lay.manifest)[2]:
        states["killed_with_torn_manifest"] += 1


def _check_compacted(root: Path, ids: list[str]) -> dict:
    """After a killed compaction: readers (before any writer) see every event once; every file
    in events/ is readable; the next append and the next compaction succeed, after which a
    glob over events/ sees every event once."""
    import duckdb
    import pyarrow.parquet as pq

    from pipelines.store import Store, connect
    from pipelines.store.compact import compact

    out = {"unreadable_files": 0, "reader_wrong": 0, "sql_wrong": 0, "append_failed": 0,
           "glob_wrong": 0, "compaction_failed": 0}
    for p in sorted((root / "events").glob("**/*.parquet")):
        try:
            pq.read_table(p)
        except Exception:
            out["unreadable_files"] += 1
    with Store(root) as s:
        if [r.event_id for r in s.read()] != ids or [r.seq for r in s.read()] != \
                list(range(1, len(ids) + 1)):
            out["reader_wrong"] += 1
    con = connect(root)
    if con.execute("SELECT count(*), count(DISTINCT event_id), max(seq) FROM events").fetchone() \
            != (len(ids), len(ids), len(ids)):
        out["sql_wrong"] += 1
    con.close()
    with Store(root) as s:
        extra = f"after-{time.time_ns()}"
        res = s.append([_answer("w-after", extra, 0)])
        if res.first_seq != len(ids) + 1:
            out["append_failed"] += 1
        try:
            compact(s, max_bytes=_CRASH_MAX_BYTES)
        except Exception:
            out["compaction_failed"] += 1
    glob = str(root / "events" / "**" / "*.parquet").replace("'", "''")
    con = duckdb.connect()
    got = con.execute(f"SELECT event_id FROM read_parquet('{glob}', union_by_name = true) "
                      "ORDER BY seq").fetchall()
    con.close()
    if [g[0] for g in got] != [*ids, extra]:
        out["glob_wrong"] += 1
    return out


def compact_crash_trials(root: str | os.PathLike[str], trials: int, *, appends: int = 120,
                         seed: int = 0) -> dict:
    """SIGKILL a compacting child at a random instant of its compaction, `trials` times, each
    on a fresh copy of one log of `appends` small appends; check every invariant after each
    (`_check_compacted`). The delays are drawn over the measured length of an uncrashed
    compaction, so the kills spread over all of it."""
    root = Path(root)
    template = root / "template"
    ids = small_segment_log(template, appends, seed=seed)
    ctx = _ctx()
    rng = np.random.default_rng(seed)
    totals: dict = {"trials": 0, "trials_killed_before_done": 0}
    states: dict[str, int] = dict.fromkeys(("killed_partly_compacted", "killed_after_record_before_rename",
                            "killed_with_merged_segments_left", "killed_with_temporaries",
                            "killed_with_torn_manifest"), 0)
    duration = None
    for t in range(trials + 1):  # trial 0 measures an uncrashed compaction
        d = root / f"trial-{t}"
        shutil.copytree(template, d)
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_compact_child, args=(str(d), None, child))
        proc.start()
        child.close()
        if not parent.poll(120) or parent.recv() != "ready":
            proc.kill()
            raise RuntimeError("compaction child did not start")
        if duration is None:
            msg = parent.recv()
            duration = msg[1]
            proc.join()
            from pipelines.store.layout import Layout
            from pipelines.store.manifest import Compaction, read_commits

            states["_merges_uncrashed"] = sum(
                isinstance(r, Compaction) for r in read_commits(Layout(d).manifest)[0])
        else:
            time.sleep(float(rng.uniform(0, 0.8 * duration)))  # (the load may change meanwhile)
            proc.kill()
            proc.join()
            try:
                done = parent.poll(0) and parent.recv()[0] == "done"
            except (EOFError, OSError):  # (a closed pipe polls readable)
                done = False
            totals["trials_killed_before_done"] += not done
            _compact_state(d, states)
        parent.close()
        for k, v in _check_compacted(d, ids).items():
            totals[k] = totals.get(k, 0) + v
        totals["trials"] += t > 0
        shutil.rmtree(d, ignore_errors=True)
    shutil.rmtree(template, ignore_errors=True)
    totals["uncrashed_merges"] = states.pop("_merges_uncrashed")
    totals.update(states)
    totals["uncrashed_compaction_s"] = duration
    return totals


def compact_step_crashes(root: str | os.PathLike[str], *, appends: int = 60, nth: int = 2) -> dict:
    """A child dies just before the `nth` call of each step of a compaction (each durable step,
    and the removal of a merged segment): the invariants of `_check_compacted` after each."""
    from pipelines.store import durable

    root = Path(root)
    template = root / "template"
    ids = small_segment_log(template, appends, seed=7)
    ctx = _ctx()
    totals: dict = {"step_crashes": 0, "step_crash_exit_9": 0}
    for step in (*durable.STEPS, "sweep"):
        d = root / f"step-{step}"
        shutil.copytree(template, d)
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_compact_child, args=(str(d), (step, nth), child))
        proc.start()
        child.close()
        parent.recv()
        proc.join()
        parent.close()
        totals["step_crashes"] += 1
        totals["step_crash_exit_9"] += proc.exitcode == 9
        for k, v in _check_compacted(d, ids).items():
            totals[k] = totals.get(k, 0) + v
        shutil.rmtree(d, ignore_errors=True)
    return totals


def compact_fault_trials(root: str | os.PathLike[str], *, appends: int = 40) -> dict:
    """ENOSPC, and short writes then EFBIG, at each durable step of a compaction: refused with
    `StoreUnavailable`, every file as it was; the retry compacts, every event once."""
    from pipelines.store import Store, durable
    from pipelines.store.compact import compact

    root = Path(root)
    template = root / "template"
    ids = small_segment_log(template, appends, seed=3)
    out = {"compact_fault_trials": 0, "compact_fault_not_refused": 0,
           "compact_fault_changed_files": 0, "compact_fault_wrong_after_retry": 0}
    cases = [(step, kind) for step in durable.STEPS for kind in ("enospc", "short")
             if kind == "enospc" or step.endswith("_write")]
    for i, (step, kind) in enumerate(cases):
        d = root / f"fault-{i}"
        shutil.copytree(template, d)
        with Store(d) as s:
            s.append([])
            refused, changed = _refused_under(d, step, kind,
                                              lambda s=s: compact(s, max_bytes=_CRASH_MAX_BYTES))
            out["compact_fault_trials"] += 1
            out["compact_fault_not_refused"] += not refused
            out["compact_fault_changed_files"] += changed
            retry = Store(d) if i % 2 else s  # a new writer, or the same long-lived one
            compact(retry, max_bytes=_CRASH_MAX_BYTES)
            ok = [r.event_id for r in retry.read()] == ids
            if retry is not s:
                retry.close()
        with Store(d) as s2:
            ok = ok and [r.event_id for r in s2.read()] == ids
        out["compact_fault_wrong_after_retry"] += not ok
        shutil.rmtree(d, ignore_errors=True)
    return out


def _reader_child(root: str, ids: list[str], stop, conn) -> None:
    """Read the whole log in a loop (a new `Store` each time, and one long-lived one) until
    `stop` is set; send (reads, wrong reads)."""
    from pipelines.store import Store

    long_lived = Store(root)
    reads = wrong = 0
    conn.send("reading")
    while not stop.is_set():
        for s in (Store(root), long_lived):
            got = [r.event_id for r in s.read()]
            reads += 1
            wrong += got != ids
    conn.send((reads, wrong))


def compact_with_reader_process(root: str | os.PathLike[str], appends: int = 80) -> dict:
    """A reader process reads the log in a loop while this process compacts it in many small
    merges: how many reads overlapped the compaction, how many saw an event missing or twice."""
    from pipelines.store import Store
    from pipelines.store.compact import compact

    root = Path(root)
    ids = small_segment_log(root, appends)
    ctx = _ctx()
    stop = ctx.Event()
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_reader_child, args=(str(root), ids, stop, child))
    proc.start()
    child.close()
    if parent.recv() != "reading":
        raise RuntimeError("reader child did not start")
    with Store(root) as s:
        merges = sum(r.merges for r in compact(s, max_bytes=20_000))
    stop.set()
    reads, wrong = parent.recv()
    proc.join()
    return {"reader_merges": merges, "reader_reads": reads, "reader_wrong_reads": wrong}


def _bench_compact(root: Path, n_events: int, file_rows: int, crash_trials: int) -> dict:
    """Compaction throughput vs the bare merge of the same files, then the crash trials."""
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    from pipelines.store import Store
    from pipelines.store.arrow import schema_for
    from pipelines.store.compact import compact

    log = root / "log"
    write_bench_log(log, n_events, file_rows=file_rows)
    files = sorted((log / "events").glob("**/*.parquet"))
    # baseline: read every file of a type and write them as one Parquet file + fsync
    t = time.perf_counter()
    for d in sorted((log / "events").glob("event_type=*")):
        paths = sorted(str(p) for p in d.glob("*.parquet"))
        schema = schema_for(d.name.removeprefix("event_type="))
        table = ds.dataset(paths, format="parquet", schema=schema).to_table()
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd", compression_level=1)
        with open(root / f"baseline-{d.name}.parquet", "wb") as f:
            f.write(sink.getvalue().to_pybytes())
            f.flush()
            os.fsync(f.fileno())
    base_s = time.perf_counter() - t
    with Store(log) as s:
        s.append([])  # the first look (catch-up) is not compaction
        t, c = time.perf_counter(), time.process_time()
        reports = compact(s)
        comp_s, comp_cpu = time.perf_counter() - t, time.process_time() - c
        with Store(log) as check:
            n_read = check.head()
    out = {"compact_events": n_events, "compact_files_before": len(files),
           "compact_files_after": sum(r.files_after for r in reports),
           "compact_merges": sum(r.merges for r in reports),
           "compact_events_per_s": n_events / comp_s, "compact_events_per_cpu_s": n_events / comp_cpu,
           "baseline_pyarrow_merge_events_per_s": n_events / base_s,
           "compact_vs_baseline": base_s / comp_s, "compact_head_ok": n_read == n_events}
    if crash_trials:
        out |= {f"compact_crash_{k}": v for k, v in compact_crash_trials(root / "crash",
                                                                          crash_trials).items()}
        out |= {f"compact_{k}": v for k, v in compact_step_crashes(root / "steps").items()}
        out |= compact_fault_trials(root / "faults")
        out |= {f"compact_{k}": v for k, v in compact_with_reader_process(root / "reader").items()}
    return out


def _concurrent_child(root: str, tag: str, batches: int, size: int, conn) -> None:
    from pipelines.store import Store

    store = Store(root)
    out = []
    n = 0
    for b in range(batches):
        batch = []
        for _ in range(size):
            n += 1
            # every process also writes to one shared stream, to exercise stream versions
            worker = "w-shared" if n % 3 == 0 else f"w-{tag}"
            batch.append(_answer(worker, f"{tag}-{n}", n))
        first, last = store.append(batch)
        out.append((first, last))
        if b % 2:
            time.sleep(0.001)
    conn.send(out)


def concurrent_appends(root: str | os.PathLike[str], processes: int, batches: int, size: int) -> dict:
    """`processes` processes append `batches` batches of `size` events each, at once."""
    ctx = _ctx()
    pipes, procs = [], []
    for p in range(processes):
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_concurrent_child, args=(str(root), f"p{p}", batches, size, child))
        procs.append(proc)
        pipes.append(parent)
    for proc in procs:
        proc.start()
    ranges = [r for parent in pipes for r in parent.recv()]
    for proc in procs:
        proc.join()
    return {"ranges": ranges, "exit_codes": [p.exitcode for p in procs]}


# --------------------------------------------------------------------------- benchmarks


def _percentile(ts: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(ts), q))


def _bench_ingest(root: Path, batches: int, batch_size: int) -> dict:
    import pyarrow.parquet as pq

    from pbd_model.events import ActorKind, DemonstrationStarted, Envelope, StepRecorded
    from pbd_model.events.words import Arm, FrameKind, Gripper, Provider
    from pipelines.store import Store
    from pipelines.store.arrow import table_for

    store = Store(root)
    demos_per_batch = max(1, batch_size // 100)
    starts = [Envelope(DemonstrationStarted(demo_id=f"d{b}-{k}", action_id="a", robot="pr2",
                                            provider=Provider.LOCAL_USER),
                       f"start-{b}-{k}", _T0, ActorKind.LOCAL_USER, "u")
              for b in range(batches) for k in range(demos_per_batch)]
    store.append(starts)
    t = time.perf_counter()
    prepared = []
    for b in range(batches):
        prepared.append([
            Envelope(StepRecorded(demo_id=f"d{b}-{i % demos_per_batch}", step_id=f"s{i}", arm=Arm.RIGHT,
                                  frame=FrameKind.BASE, frame_landmark_id=None, x=0.5, y=0.1 * (i % 7),
                                  z=0.8, qx=0.0, qy=0.0, qz=0.0, qw=1.0, gripper=Gripper.OPEN),
                     f"ev-{b}-{i}", _T0, ActorKind.LOCAL_USER, "u")
            for i in range(batch_size)
        ])
    build_s = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    for batch in prepared:
        store.append(batch)
    store_s, store_cpu_s = time.perf_counter() - t, time.process_time() - c
    store.close()
    # baseline: the same rows straight to Parquet + fsync
    base_dir = root / "baseline"
    base_dir.mkdir()
    t = time.perf_counter()
    for b, batch in enumerate(prepared):
        table = table_for("StepRecorded", batch, list(range(len(batch))), [1] * len(batch), _T0)
        with open(base_dir / f"{b}.parquet", "wb") as f:
            pq.write_table(table, f, compression="zstd", compression_level=1)
            f.flush()
            os.fsync(f.fileno())
    base_s = time.perf_counter() - t
    n = batches * batch_size
    return {"ingest_events_per_s": n / store_s, "ingest_batch_size": batch_size,
            "ingest_events_per_cpu_s": n / store_cpu_s,
            "ingest_events": n, "build_validated_events_per_s": n / build_s,
            "baseline_parquet_fsync_events_per_s": n / base_s,
            "ingest_vs_baseline": (n / store_s) / (n / base_s)}


def _bench_single(root: Path, n: int) -> dict:
    """One-event durable appends: wall p50/p99, CPU per append (this thread's: user + system,
    the fsyncs' kernel time included) and the fsyncs each commit makes (`durable`'s steps)."""
    from pipelines.store import Store, durable

    store = Store(root)
    store.append([_answer("w-warm", "warm", 0)])
    steps: list[str] = []
    durable.inject(steps.append)
    ts, cpu = [], []
    try:
        for i in range(n):
            ev = _answer("w-lat", f"lat-{i}", i)
            c, t = time.thread_time(), time.perf_counter()
            store.append([ev])
            ts.append(time.perf_counter() - t)
            cpu.append(time.thread_time() - c)
        fsyncs = sum(s.endswith("fsync") for s in steps) / max(n, 1)
        steps.clear()
        mixed = max(50, n // 4)  # two-type batches (an editor's undo / redo writes two types)
        two: dict[int, list[float]] = {0: [], 1: [], 2: [], 3: []}
        calls = waits = 0
        waits_two = 0
        # in turn: one flush wait (the protocol), two, serial fsyncs, one flush wait WITH the
        # segments' writeback started at their write (`durable.START_WRITEBACK`, off by default)
        for i in range(4 * mixed):
            kind = i % 4
            durable.ONE_FLUSH = kind in (0, 3)
            durable.START_WRITEBACK = kind == 3
            durable.CONCURRENT_FSYNCS = kind != 2
            steps.clear()
            w0 = durable.flush_waits
            t = time.perf_counter()
            store.append([_answer("w-mix", f"mix-{i}", i), _study(f"mix-s{i}", i)])
            two[kind].append(time.perf_counter() - t)
            if kind == 0:
                calls += sum(s.endswith("fsync") for s in steps)
                waits += durable.flush_waits - w0  # the fsyncs made at once are one wait
            elif kind == 1:
                waits_two += durable.flush_waits - w0
        mixed_fsyncs = calls / mixed
    finally:
        durable.CONCURRENT_FSYNCS = durable.ONE_FLUSH = True
        durable.START_WRITEBACK = False
        durable.inject()
    store.close()
    base = []
    d = root / "raw"
    d.mkdir()
    for i in range(n):
        t = time.perf_counter()
        tmp = d / f"{i}.tmp"
        with open(tmp, "wb") as f:
            f.write(b"x" * 4096)
            f.flush()
            os.fsync(f.fileno())
        os.rename(tmp, d / f"{i}.bin")
        fd = os.open(d, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
        base.append(time.perf_counter() - t)
    return {"single_append_p50_ms": _percentile(ts, 50) * 1e3,
            "single_append_p99_ms": _percentile(ts, 99) * 1e3, "single_appends": n,
            "single_append_cpu_p50_ms": _percentile(cpu, 50) * 1e3,
            "single_append_cpu_mean_ms": sum(cpu) / max(n, 1) * 1e3,
            "single_append_fsyncs": fsyncs, "two_type_append_fsyncs": mixed_fsyncs,
            "two_type_append_flush_waits": waits / mixed,
            "two_type_append_p50_ms": _percentile(two[0], 50) * 1e3,
            "two_type_append_p99_ms": _percentile(two[0], 99) * 1e3,
            "two_type_append_two_waits_flush_waits": waits_two / mixed,
            "two_type_append_two_waits_p50_ms": _percentile(two[1], 50) * 1e3,
            "two_type_append_two_waits_p99_ms": _percentile(two[1], 99) * 1e3,
            "two_type_append_serial_fsyncs_p50_ms": _percentile(two[2], 50) * 1e3,
            "two_type_append_serial_fsyncs_p99_ms": _percentile(two[2], 99) * 1e3,
            "two_type_append_early_writeback_p50_ms": _percentile(two[3], 50) * 1e3,
            "two_type_append_early_writeback_p99_ms": _percentile(two[3], 99) * 1e3,
            "baseline_fsync_rename_p50_ms": _percentile(base, 50) * 1e3,
            "baseline_fsync_rename_p99_ms": _percentile(base, 99) * 1e3}


def write_bench_log(root: Path, n_events: int, file_rows: int = 100_000) -> None:
    """A log of `n_events` QuestionnaireAnswered / TaskOpened events for the SQL benchmark,
    written in the store's exact layout (segments + manifest) with vectorised Arrow columns
    (building 10 million validated Python objects would measure the generator, not SQL)."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from pipelines.store.arrow import schema_for
    from pipelines.store.layout import Layout
    from pipelines.store.manifest import Commit, append_commit

    lay = Layout(root)
    lay.tmp.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    ts0 = np.datetime64(_T0.replace(tzinfo=None), "us")
    first = 1
    while first <= n_events:
        n = min(file_rows, n_events - first + 1)
        seq = np.arange(first, first + n, dtype=np.int64)
        workers = rng.integers(0, 1000, n)
        event_type = "QuestionnaireAnswered" if (first // file_rows) % 4 else "TaskOpened"
        schema = schema_for(event_type)
        # binary_join_element_wise exists at run time only (pyarrow.compute makes it on import)
        ids = pc.binary_join_element_wise("ev-", pc.cast(pa.array(seq), pa.string()), "")  # type: ignore[attr-defined]
        wid = pc.binary_join_element_wise("w-", pc.cast(pa.array(workers), pa.string()), "")  # type: ignore[attr-defined]
        occurred = pa.array(ts0 + seq.astype("timedelta64[s]")).cast(pa.timestamp("us", tz="UTC"))
        cols = {
            "seq": pa.array(seq), "event_id": ids, "event_type": pa.array([event_type] * n),
            "stream_id": wid, "stream_version": pa.array(seq // 1000 + 1),
            "occurred_at": occurred, "recorded_at": occurred,
            "actor_kind": pa.array(["crowd_worker"] * n), "actor_id": wid,
            "schema_version": pa.array(np.ones(n, dtype=np.int64)),
        }
        if event_type == "QuestionnaireAnswered":
            cols |= {"worker_id": wid, "instrument": pa.array(["NASA-TLX"] * n),
                     "item": pa.array(np.array(["mental", "physical", "temporal", "effort"])[workers % 4]),
                     "value": pa.array(rng.uniform(0, 100, n)), "scale_min": pa.array(np.zeros(n)),
                     "scale_max": pa.array(np.full(n, 100.0)), "study_id": pa.nulls(n, pa.string())}
        else:
            # (run time only, as above)
            tid = pc.binary_join_element_wise("t-", pc.cast(pa.array(workers), pa.string()), "")  # type: ignore[attr-defined]
            cols |= {"task_id": tid,
                     "session_id": pa.nulls(n, pa.string())}
        table = pa.Table.from_pydict(cols, schema=schema)
        last = first + n - 1
        final = lay.part(event_type, first, last)
        final.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, final, compression="zstd", compression_level=1)
        append_commit(lay.manifest, Commit(first, last, (lay.relative(final),)))
        first = last + 1


def _bench_sql(root: Path, n_events: int, cli: bool) -> dict:
    import duckdb

    from pbd.commands.sql import run_query

    t = time.perf_counter()
    write_bench_log(root, n_events)
    gen_s = time.perf_counter() - t
    query = ("SELECT worker_id, item, count(*) AS n, avg(value) AS mean_value "
             "FROM questionnaire_answered GROUP BY ALL ORDER BY n DESC LIMIT 5")
    query_events = "SELECT event_type, actor_kind, count(*) AS n, max(seq) FROM events GROUP BY ALL"
    out = {"sql_events": n_events, "sql_generate_s": gen_s}
    for name, q in (("sql_groupby_type_view_s", query), ("sql_groupby_events_view_s", query_events)):
        run_query(root, q)  # warm the page cache
        best = []
        for _ in range(3):
            t = time.perf_counter()
            run_query(root, q)
            best.append(time.perf_counter() - t)
        out[name] = min(best)
    glob = str(root / "events" / "**" / "*.parquet").replace("'", "''")
    con = duckdb.connect()
    base = []
    for _ in range(3):
        t = time.perf_counter()
        con.sql(f"SELECT event_type, actor_kind, count(*), max(seq) FROM read_parquet('{glob}', "
                "hive_partitioning = true, union_by_name = true) GROUP BY ALL").fetchall()
        base.append(time.perf_counter() - t)
    con.close()
    out["baseline_duckdb_glob_groupby_s"] = min(base)
    if cli:
        pbd = Path(sys.executable).with_name("pbd")
        cmd = [str(pbd)] if pbd.exists() else [sys.executable, "-m", "pbd.cli"]
        t = time.perf_counter()
        subprocess.run([*cmd, "sql", "--data", str(root), "--format", "csv", query_events],
                       check=True, capture_output=True)
        out["sql_cli_wall_s"] = time.perf_counter() - t
    return out


def _run(args: argparse.Namespace) -> int:
    work = Path(tempfile.mkdtemp(prefix="pbd-bench-store-", dir=args.dir))
    results: dict = {}
    try:
        def step(name: str, fn) -> None:
            d = work / name
            d.mkdir()
            t = time.perf_counter()
            results.update(fn(d))
            print(f"[{name}] done in {time.perf_counter() - t:.1f} s", file=sys.stderr, flush=True)

        only = set(args.only or PARTS)
        if "ingest" in only:
            step("ingest", lambda d: _bench_ingest(d, args.batches, 10_000))
        if "single" in only:
            step("single", lambda d: _bench_single(d, args.single))
        if args.crash_trials and "crash" in only:
            step("crash", lambda d: {f"crash_{k}": v for k, v in crash_trials(d, args.crash_trials).items()})
        if args.fault_rounds and "faults" in only:
            step("faults", lambda d: fault_trials(d, args.fault_rounds))
        if args.recovery_events and "recovery" in only:
            step("recovery", lambda d: recovery_bench(d, args.recovery_events))
        if args.compact_events and "compact" in only:
            step("compact", lambda d: _bench_compact(d, args.compact_events, args.compact_file_rows,
                                                     args.compact_crash_trials))
        if args.sql_events and "sql" in only:
            step("sql", lambda d: _bench_sql(d, args.sql_events, cli=True))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    targets = {
        "ingest_events_per_s": (">=", 200_000),
        "single_append_p99_ms": ("<=", 10.0),
        "single_append_cpu_mean_ms": ("<=", 2.0),
        "crash_trials": (">=", 1000),
        "crash_1000_trials_min_at_this_wall": ("<=", 20.0),
        "crash_lost": ("<=", 0),
        "crash_unreadable_files": ("<=", 0),
        "crash_duplicate_seqs": ("<=", 0),
        "crash_duplicate_event_ids": ("<=", 0),
        "crash_gaps": ("<=", 0),
        "fault_not_refused": ("<=", 0),
        "fault_changed_files": ("<=", 0),
        "fault_lost": ("<=", 0),
        "fault_duplicates": ("<=", 0),
        "recovery_vs_first_append_max": ("<=", 2.0),
        "sql_groupby_events_view_s": ("<=", 1.0),
        "compact_crash_unreadable_files": ("<=", 0),
        "compact_crash_reader_wrong": ("<=", 0),
        "compact_crash_glob_wrong": ("<=", 0),
        "compact_crash_append_failed": ("<=", 0),
        "compact_crash_compaction_failed": ("<=", 0),
        "compact_fault_not_refused": ("<=", 0),
        "compact_fault_changed_files": ("<=", 0),
        "compact_fault_wrong_after_retry": ("<=", 0),
        "compact_reader_wrong_reads": ("<=", 0),
        "sql_groupby_type_view_s": ("<=", 1.0),
    }
    for k, v in results.items():
        tgt = targets.get(k)
        mark = ""
        if tgt is not None:
            ok = v >= tgt[1] if tgt[0] == ">=" else v <= tgt[1]
            mark = f"   target {tgt[0]} {tgt[1]:g}: {'ok' if ok else 'MISSED'}"
        print(f"{k:40s} {v:.4g}{mark}" if isinstance(v, float) else f"{k:40s} {v}{mark}")
    results["note"] = "2-core shared machine; timings are noisy"
    if args.json:
        print(json.dumps(results))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "store", help="event store: ingest, durable append latency, crash trials, compaction, "
                      "SQL group-by",
        description="Example: pbd bench store --crash-trials 1000 --sql-events 10000000 --json",
    )
    p.add_argument("--crash-trials", type=int, default=1000,
                   help="SIGKILL trials on the append path (default 1000; 0 skips them)")
    p.add_argument("--fault-rounds", type=int, default=3,
                   help="rounds of injected ENOSPC / short writes at every commit step (default 3)")
    p.add_argument("--recovery-events", type=int, default=10_000,
                   help="batch size of the recovery-vs-first-append comparison (default 10000)")
    p.add_argument("--batches", type=int, default=20, help="ingest batches of 10,000 (default 20)")
    p.add_argument("--single", type=int, default=1000, help="single-event appends timed (default 1000)")
    p.add_argument("--sql-events", type=int, default=10_000_000,
                   help="events for the SQL group-by (default 10,000,000)")
    p.add_argument("--compact-events", type=int, default=1_000_000,
                   help="events of the compaction benchmark's log (default 1,000,000; 0 skips it)")
    p.add_argument("--compact-file-rows", type=int, default=1000,
                   help="events per segment of that log (default 1000)")
    p.add_argument("--compact-crash-trials", type=int, default=100,
                   help="SIGKILL trials at random instants of a compaction (default 100)")
    p.add_argument("--dir", help="where to make the scratch data directories (default: $TMPDIR)")
    p.add_argument("--only", nargs="+", choices=PARTS, metavar="PART",
                   help=f"run only these parts ({', '.join(PARTS)}), e.g. --only sql crash "
                        "(default: every part)")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    p.set_defaults(func=_run)
