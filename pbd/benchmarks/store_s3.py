"""`pbd bench store-s3`: the event log on an object store, several writer processes at once.

The writers are separate processes that share nothing but the S3 endpoint (no file, no lock,
no pipe between them; each opens `s3://bucket/prefix` from the standard AWS variables), against
a loopback moto server this command starts (`pipelines.store.locals3`), or against the endpoint
in `$AWS_ENDPOINT_URL` with `--s3-url`.

- concurrent: `--s3-writers` (default 4) processes append `--s3-events` (default 10,000) events
  each in batches of `--s3-batch` (500); reported: wall time, events/s over all writers, commit
  races lost; checked: every acknowledged range readable, seqs 1..N without a gap, no event id
  twice, each batch in exactly one commit record (all-or-nothing);
- crash: `--s3-crash-trials` (default 100) SIGKILLs of a writer at a random instant during its
  appends; the next writer first re-appends the batch the kill interrupted (a client retrying an
  unacknowledged append); afterwards the same checks, plus every client batch's ids in one
  record (a half-visible batch would show as its ids split over two records) and the orphan
  data objects a kill left (written before the claim: never visible); then those orphans are
  swept (`pipelines.store.objectsweep`, default grace) and the log checked again: every orphan
  of a lost commit removed, nothing else changed (`changed_by_sweep` 0).
The machinery is shared with tests/pipelines/test_objectlog.py.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
import uuid
from collections import Counter
from multiprocessing.context import ForkServerContext

import numpy as np

from pbd.benchmarks.store import _answer, _crash_batches, kill_at_random, retry_then_ready

__all__ = ["check_s3_log", "register_s3_arguments", "run_s3", "s3_concurrent", "s3_crash_trials"]


def _ctx() -> ForkServerContext:
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["pipelines.store.objectlog", "pbd.benchmarks.store_s3", "boto3"])
    return ctx


def _writer(url: str, environ: dict, tag: str, events: int, batch: int, conn) -> None:
    """One writer process: its own ObjectStore of `url`, nothing shared with the others."""
    os.environ.update(environ)
    from pbd_model.errors import PbdError
    from pipelines.store.objectlog import ObjectStore
    from pipelines.store.opening import open_store

    store = open_store(url)
    if not isinstance(store, ObjectStore):
        raise PbdError(f"store-s3 writer: {url!r} is not an s3:// URL")
    store.append([])  # connect and catch up before the start signal
    conn.send(("ready", 0, 0))
    conn.recv()
    acked, n, t0 = [], 0, time.perf_counter()
    while n < events:
        size = min(batch, events - n)
        items = []
        for _ in range(size):
            n += 1
            worker = "w-shared" if n % 3 == 0 else f"w-{tag}"  # one stream every writer shares
            items.append(_answer(worker, f"{tag}-{n}", n))
        r = store.append(items)
        acked.append((r.first_seq, r.last_seq, [e.event_id for e in items]))
    conn.send(("done", time.perf_counter() - t0, acked, store.lost_races))


def check_s3_log(url: str, acknowledged: list[tuple[int, int]],
                 client_batches: list[list[str]] | None = None) -> dict:
    """The invariants of the log at `url` as a fresh reader sees them (counts; all 0 is right).

    Args:
        acknowledged: the (first, last) seq ranges appends returned.
        client_batches: event ids of each batch a client sent (each must lie in one record).
    """
    from pipelines.store.objectlog import ObjectStore
    from pipelines.store.opening import open_store

    store = open_store(url)
    assert isinstance(store, ObjectStore)
    records = store.records()
    tables = [store.read_table(t) for t in ("QuestionnaireAnswered", "StudyDefined")]
    seqs = np.concatenate([t.column("seq").to_numpy() for t in tables]) if tables else np.zeros(0)
    ids = [i for t in tables for i in t.column("event_id").to_pylist()]
    order = np.argsort(seqs, kind="stable")
    seqs = seqs[order]
    ids = [ids[i] for i in order]
    head = records[-1].last if records else 0
    present = set(seqs.tolist())
    record_of = {}  # seq -> record number
    torn = 0
    for n, c in enumerate(records, 1):
        got = int(np.count_nonzero((seqs >= c.first) & (seqs <= c.last)))
        torn += got != c.last - c.first + 1
        record_of.update({s: n for s in range(c.first, c.last + 1)})
    split = 0
    if client_batches:
        seq_of = dict(zip(ids, seqs.tolist(), strict=True))
        for batch in client_batches:
            where = {record_of.get(seq_of.get(i)) for i in batch if i in seq_of}
            split += len(where) > 1
    listed = set(store._list("events/"))
    referenced = {rel for c in records for rel in c.files}
    return {
        "acknowledged_events": sum(b - a + 1 for a, b in acknowledged),
        "events": int(seqs.size),
        "records": len(records),
        "lost": sum(1 for a, b in acknowledged for s in range(a, b + 1) if s not in present),
        "gaps": head - len(present),
        "seq_not_1_to_n": int(seqs.size > 0 and (seqs[0] != 1 or seqs[-1] != seqs.size)),
        "duplicate_seqs": int(seqs.size - np.unique(seqs).size),
        "duplicate_event_ids": int(len(ids) - len(set(ids))),
        "torn_records": torn,
        "split_batches": split,
        "orphan_objects": len(listed - referenced),
        "missing_objects": len(referenced - listed),
    }


def s3_concurrent(url: str, environ: dict, writers: int = 4, events: int = 10_000,
                  batch: int = 200) -> dict:
    """`writers` processes append `events` each at once; the figures and `check_s3_log`."""
    ctx = _ctx()
    pipes, procs = [], []
    for w in range(writers):
        parent, child = ctx.Pipe()
        tag = f"p{w}-{uuid.uuid4().hex[:6]}"
        procs.append(ctx.Process(target=_writer, args=(url, environ, tag, events, batch, child)))
        pipes.append(parent)
    for p in procs:
        p.start()
    for parent in pipes:
        if not parent.poll(180):
            for p in procs:
                p.kill()
            raise RuntimeError("an S3 writer did not start")
        parent.recv()
    t0 = time.perf_counter()
    for parent in pipes:
        parent.send("go")
    results, failed = [], 0
    for parent in pipes:
        try:
            results.append(parent.recv())
        except EOFError:  # the writer died (its traceback is on stderr)
            failed += 1
    wall = time.perf_counter() - t0
    for p in procs:
        p.join()
    if failed:
        raise RuntimeError(f"{failed} of {writers} S3 writers failed (see their errors above)")
    acked = [(a, b) for _, _, r, _ in results for a, b, _ in r]
    batches = [ids for _, _, r, _ in results for _, _, ids in r]
    out = check_s3_log(url, acked, batches)
    out.update(writers=writers, events_per_writer=events, batch=batch, wall_s=round(wall, 2),
               events_per_s=round(writers * events / wall, 1),
               per_writer_events_per_s=[round(events / s, 1) for _, s, _, _ in results],
               exit_codes=[p.exitcode for p in procs],
               lost_races=sum(lost for _, _, _, lost in results))
    out["records_equal_acks"] = out["records"] == len(acked)
    return out


def _crash_writer(url: str, environ: dict, tag: str, seed: int, retry, conn) -> None:
    os.environ.update(environ)

    from pipelines.store.opening import open_store

    store = open_store(url)
    retry_then_ready(store, retry, conn)
    for batch in _crash_batches(tag, seed):
        first, last = store.append(batch)
        conn.send((first, last))


def s3_crash_trials(url_base: str, environ: dict, trials: int, *, seed: int = 0,
                    max_delay_s: float = 0.4, per_prefix: int = 10) -> dict:
    """`trials` SIGKILLs of a writer mid-append; the log checked per prefix of `per_prefix`."""
    import itertools

    ctx = _ctx()
    rng = np.random.default_rng(seed)
    totals: Counter = Counter()
    for block in range(0, trials, per_prefix):
        url = f"{url_base}/crash-{seed}-{block // per_prefix:04d}"
        acknowledged: list[tuple[int, int]] = []
        sent: list[list[str]] = []
        retry: tuple[str, int, int] | None = None
        for t in range(block, min(trials, block + per_prefix)):
            tag, child_seed = f"t{seed}-{t}", seed * 100003 + t
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_crash_writer,
                               args=(url, environ, tag, child_seed, retry, child))
            acks, acked, _ = kill_at_random(proc, parent, child, rng, max_delay_s,
                                            start_s=180, first_ack_s=120)
            acknowledged += acks
            # the batches this writer sent: the acknowledged ones and the one the kill cut
            sent += [[e.event_id for e in b]
                     for b in itertools.islice(_crash_batches(tag, child_seed), acked + 1)]
            retry = (tag, child_seed, acked)
        # a last writer retries the interrupted batch, as a client would
        from pipelines.store.opening import open_store

        assert retry is not None  # the block ran at least one trial (block < trials)
        last = open_store(url).append(
            next(itertools.islice(_crash_batches(*retry[:2]), retry[2], None)))
        if last.first_seq is not None and last.last_seq is not None:  # (some event appended)
            acknowledged.append((last.first_seq, last.last_seq))
        before = check_s3_log(url, acknowledged, sent)
        totals.update(before)
        # the orphans the kills left, swept (default grace: only those that can never be
        # committed go), and the log checked again: nothing named may go
        from pipelines.store.objectlog import ObjectStore
        from pipelines.store.objectsweep import sweep_orphans

        store = open_store(url)
        assert isinstance(store, ObjectStore)
        swept = sweep_orphans(store)
        after = check_s3_log(url, acknowledged, sent)
        totals["swept_objects"] += swept.removed
        totals["orphans_kept_by_sweep"] += len(swept.young)
        totals["orphan_objects_after_sweep"] += after["orphan_objects"]
        totals["changed_by_sweep"] += sum(
            after[k] != before[k] for k in before if k != "orphan_objects")
    out = dict(totals)
    out["trials"] = trials
    return out


def run_s3(args: argparse.Namespace) -> int:
    """`pbd bench store-s3`."""
    from pipelines.store.locals3 import LocalS3

    server = None
    if args.s3_url:
        url, environ = args.s3_url.rstrip("/"), {}
    else:
        server = LocalS3().start()
        environ = server.environ()
        server.create_bucket("pbd-bench")
        url = f"s3://pbd-bench/run-{uuid.uuid4().hex[:8]}"
        print(f"[s3] local moto server at {server.endpoint}", file=sys.stderr, flush=True)
    os.environ.update(environ)
    results: dict = {}
    try:
        t = time.perf_counter()
        conc = s3_concurrent(f"{url}/concurrent", environ, args.s3_writers, args.s3_events,
                             args.s3_batch)
        results.update({f"concurrent_{k}": v for k, v in conc.items()})
        print(f"[s3 concurrent] done in {time.perf_counter() - t:.1f} s", file=sys.stderr)
        if args.s3_crash_trials:
            t = time.perf_counter()
            crash = s3_crash_trials(url, environ, args.s3_crash_trials)
            results.update({f"crash_{k}": v for k, v in crash.items()})
            print(f"[s3 crash] done in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    finally:
        if server is not None:
            server.stop()
    zero = ("lost", "gaps", "seq_not_1_to_n", "duplicate_seqs", "duplicate_event_ids",
            "torn_records", "split_batches", "missing_objects", "changed_by_sweep")
    for k, v in results.items():
        mark = ""
        if k.split("_", 1)[1] in zero:
            mark = f"   target 0: {'ok' if v == 0 else 'MISSED'}"
        print(f"{k:40s} {v}{mark}")
    results["note"] = ("moto server on the loopback interface of a shared 2-core machine: "
                       "throughput is the server's, not S3's")
    if args.json:
        print(json.dumps(results))
    bad = any(results.get(f"{p}_{k}", 0) for p in ("concurrent", "crash") for k in zero)
    return 1 if bad else 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "store-s3", help="event log on S3: concurrent writer processes, kill -9 trials",
        description="Example: pbd bench store-s3 --s3-writers 4 --s3-events 10000 "
                    "--s3-crash-trials 100 --json")
    register_s3_arguments(p)
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    p.set_defaults(func=run_s3)


def register_s3_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--s3-url", help="s3://bucket/prefix on $AWS_ENDPOINT_URL (default: a local "
                                    "moto server started by the benchmark)")
    p.add_argument("--s3-writers", type=int, default=4, help="writer processes (default 4)")
    p.add_argument("--s3-events", type=int, default=10_000, help="events per writer (10000)")
    p.add_argument("--s3-batch", type=int, default=500, help="events per append (500)")
    p.add_argument("--s3-crash-trials", type=int, default=100,
                   help="SIGKILL trials of a writer mid-append (default 100; 0 skips them)")
