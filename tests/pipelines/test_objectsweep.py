"""Orphan data objects of the object-store log: a writer killed between its uploads and its
commit record leaves them; `sweep_orphans` / `pbd events sweep` remove exactly the safe ones."""

from __future__ import annotations

import time

import pytest

from pbd.benchmarks.store import _answer
from pbd.cli import main
from pipelines.store import errors, objectlog
from pipelines.store.location import S3Location, parse_location
from pipelines.store.objectlog import ObjectStore
from pipelines.store.objectsweep import sweep_orphans
from pipelines.store.opening import open_store


def _s3(url: str) -> ObjectStore:
    loc = parse_location(url)
    assert isinstance(loc, S3Location)
    return ObjectStore(loc)


def _batch(tag: str, n: int, worker: str = "w-1"):
    return [_answer(worker, f"{tag}-{i}", i) for i in range(n)]


class _Killed(BaseException):
    """Stands for SIGKILL between the data objects' upload and the claim."""


def _killed_writer(url: str, batch) -> list[str]:
    """Append `batch` as a writer that dies just before its claim; its orphan keys."""
    store = open_store(url)
    assert isinstance(store, ObjectStore)
    before = set(store._list("events/"))

    def die(rel, data):
        raise _Killed

    store._put_new = die
    with pytest.raises(_Killed):
        store.append(batch)
    return sorted(set(store._list("events/")) - before)


def _data_keys(keys: dict, prefix: str) -> set[str]:
    return {k for k in keys if k.startswith(f"{prefix}/events/")}


def test_orphans_of_a_lost_commit_go_pending_ones_wait_for_the_grace(bucket, object_keys):
    url = f"s3://{bucket}/p"
    live = _s3(url)
    live.append(_batch("a", 5))
    dead = _killed_writer(url, _batch("k", 4, "w-2"))  # planned as seqs 6..9
    assert dead and all("part-000000000006-000000000009-" in k for k in dead)
    live.append(_batch("b", 3))  # record 2 takes seqs 6..8: the orphans can never commit
    pending = _killed_writer(url, _batch("q", 2, "w-3"))  # past the head (9..10): may be in flight
    assert pending
    events = [(e.seq, e.event_id) for e in open_store(url).read()]
    named = {rel for c in live.records() for rel in c.files}
    keys_before = object_keys(bucket)

    dry = sweep_orphans(_s3(url), dry_run=True)
    assert sorted(dry.dead) == dead and sorted(dry.young) == pending and not dry.pending
    assert object_keys(bucket) == keys_before  # a dry run removes nothing

    r = sweep_orphans(_s3(url))  # default grace: the young pending ones stay
    assert r.removed == len(dead) and r.named == len(named)
    left = _data_keys(object_keys(bucket), "p")
    assert left == {f"p/{k}" for k in named | set(pending)}
    assert [(e.seq, e.event_id) for e in open_store(url).read()] == events

    time.sleep(1.5)  # (LastModified has whole seconds)
    r = sweep_orphans(_s3(url), grace_s=0.5)
    assert sorted(r.pending) == pending and r.removed == len(pending)
    assert _data_keys(object_keys(bucket), "p") == {f"p/{k}" for k in named}
    fresh = open_store(url)
    assert [(e.seq, e.event_id) for e in fresh.read()] == events
    assert tuple(fresh.append(_batch("q", 2, "w-3"))) == (9, 10)  # the client's retry commits


def test_a_stalled_writer_does_not_claim_what_a_sweep_may_have_taken(bucket, object_keys,
                                                                     monkeypatch):
    """A batch whose first object is older than MAX_CLAIM_DELAY_S is not claimed: its objects
    are deleted and it is planned again (here every attempt stalls: StoreBusy, nothing left)."""
    url = f"s3://{bucket}/p"
    monkeypatch.setattr(objectlog, "MAX_CLAIM_DELAY_S", -1.0)
    store = ObjectStore(_s3(url).location, timeout_s=0.3)
    with pytest.raises(errors.StoreBusy):
        store.append(_batch("a", 3))
    assert object_keys(bucket) == {}


def test_a_stale_write_probe_is_swept(bucket, object_keys, local_s3):
    url = f"s3://{bucket}/p"
    open_store(url).append(_batch("a", 2))
    local_s3.client().put_object(Bucket=bucket, Key="p/store/probes/0123abcd", Body=b"probe\n")
    time.sleep(1.5)
    r = sweep_orphans(_s3(url), grace_s=0.5)
    assert r.probes == ["store/probes/0123abcd"] and r.removed == 1
    assert not [k for k in object_keys(bucket) if "/probes/" in k]
    assert len(open_store(url).read()) == 2


def test_pbd_events_sweep(bucket, tmp_path, capsys, object_keys):
    url = f"s3://{bucket}/p"
    open_store(url).append(_batch("a", 2))
    dead = _killed_writer(url, _batch("k", 2, "w-2"))
    open_store(url).append(_batch("b", 2))
    assert main(["events", "sweep", "--data", url, "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"{len(dead)} of lost commits" in out and f"would remove {len(dead)} objects" in out
    assert all(f"p/{k}" in object_keys(bucket) for k in dead)
    assert main(["events", "sweep", "--data", url]) == 0
    assert f"removed {len(dead)} objects" in capsys.readouterr().out
    assert not any(f"p/{k}" in object_keys(bucket) for k in dead)
    assert main(["events", "sweep", "--data", str(tmp_path)]) == 2  # a local directory
    assert "s3:// data directory" in capsys.readouterr().err
    assert main(["events", "sweep", "--data", url, "--grace", "-1"]) == 2
    assert "--grace -1" in capsys.readouterr().err
