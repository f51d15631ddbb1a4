"""The event log on an object store: the local store's guarantees from conditional puts."""

from __future__ import annotations

import json

import pytest
from botocore.exceptions import ClientError

from pbd.benchmarks.store import _answer, _study
from pipelines.store import EventValidationError, StreamVersionConflict
from pipelines.store.location import ObjectStoreError, S3Location, parse_location
from pipelines.store.objectlog import COMMITS_PREFIX, ObjectStore
from pipelines.store.opening import open_store


def _batch(tag: str, n: int, worker: str = "w-1"):
    return [_answer(worker, f"{tag}-{i}", i) for i in range(n)]


def test_the_test_server_refuses_a_second_conditional_put_of_a_key(local_s3, bucket):
    """The primitive the protocol needs: If-None-Match: * is honoured (412 the second time),
    as sent by boto3's `IfNoneMatch`."""
    c = local_s3.client()
    c.put_object(Bucket=bucket, Key="k", Body=b"first", IfNoneMatch="*")
    with pytest.raises(ClientError) as err:
        c.put_object(Bucket=bucket, Key="k", Body=b"second", IfNoneMatch="*")
    assert err.value.response["ResponseMetadata"]["HTTPStatusCode"] == 412
    assert c.get_object(Bucket=bucket, Key="k")["Body"].read() == b"first"


def test_appends_get_gap_free_seqs_and_a_repeated_id_is_a_no_op(bucket):
    store = open_store(f"s3://{bucket}/study")
    assert isinstance(store, ObjectStore)
    assert tuple(store.append(_batch("a", 10))) == (1, 10)
    again = store.append([*_batch("a", 15), _study("s-1", 1)])
    assert (again.first_seq, again.last_seq, again.appended) == (11, 16, 6)
    assert len(again.duplicates) == 10
    reader = open_store(f"s3://{bucket}/study")  # a fresh process's view: the records only
    recs = reader.read()
    assert [r.seq for r in recs] == list(range(1, 17))
    assert len({r.event_id for r in recs}) == 16
    assert reader.version("w-1") == 15 and reader.head() == 16
    assert reader.read_table("StudyDefined").num_rows == 1
    assert [r.seq for r in reader.read(as_of=12)] == list(range(1, 13))


def test_a_stale_writer_rechecks_ids_and_versions_against_the_winner(bucket):
    url = f"s3://{bucket}/p"
    a, b = open_store(url), open_store(url)
    a.append([]), b.append([])  # both have read the (empty) log
    a.append(_batch("x", 5))
    # b has not seen a's batch: its append of the same ids must skip them, its versions follow
    res = b.append(_batch("x", 8))
    assert (res.first_seq, res.last_seq, len(res.duplicates)) == (6, 8, 5)
    assert b.lost_races == 1  # it planned seq 1..8 on a stale view and lost commit 1
    # expected versions are checked against the current log, not the stale view
    a.append(_batch("y", 2, worker="w-2"))
    assert b.append([_answer("w-2", "z-1", 0)], expected_version=2).first_seq == 11
    with pytest.raises(StreamVersionConflict, match="expected version 1, current version 3"):
        a.append([_answer("w-2", "z-2", 0)], expected_version=1)
    recs = open_store(url).read()
    assert [r.seq for r in recs] == list(range(1, 12))
    assert [r.stream_version for r in recs if r.stream_id == "w-2"] == [1, 2, 3]


def test_the_loser_of_a_race_deletes_its_objects_and_commits_at_the_next_number(bucket, object_keys):
    url = f"s3://{bucket}/race"
    a, b = open_store(url), open_store(url)
    b.append([])
    real_write = b._write

    def racing_write(plan, n):  # another writer commits record n between b's plan and claim
        a.append(_batch("winner", 3))
        b._write = real_write
        return real_write(plan, n)

    b._write = racing_write
    res = b.append(_batch("loser", 4))
    assert tuple(res) == (4, 7) and b.lost_races == 1
    records = open_store(url).records()
    assert [(c.first, c.last) for c in records] == [(1, 3), (4, 7)]
    data = [k for k in object_keys(bucket) if "/events/" in k]
    assert len(data) == 2  # the lost attempt's object was deleted


def test_readers_see_only_objects_a_commit_record_names(bucket, local_s3):
    url = f"s3://{bucket}/p"
    store = open_store(url)
    store.append(_batch("a", 3))
    # a writer killed after its data object, before its claim: an orphan with seqs 4..5
    c = local_s3.client()
    body = c.get_object(Bucket=bucket, Key=f"p/{store.files()[0]}")["Body"].read()
    c.put_object(Bucket=bucket, Key="p/events/event_type=QuestionnaireAnswered/"
                 "part-000000000004-000000000005-deadbeefdeadbeef.parquet", Body=body)
    reader = open_store(url)
    assert reader.head() == 3 and len(reader.read()) == 3
    from pipelines.store import connect

    con = connect(url)
    assert con.execute("SELECT count(*), max(seq) FROM events").fetchone() == (3, 3)
    con.close()
    assert reader.append(_batch("b", 2)).first_seq == 4  # the orphan's seqs are free


def test_a_malformed_commit_record_is_reported_not_read_past(bucket, local_s3):
    url = f"s3://{bucket}/p"
    open_store(url).append(_batch("a", 2))
    local_s3.client().put_object(Bucket=bucket, Key=f"p/{COMMITS_PREFIX}{2:020d}.json",
                                 Body=json.dumps({"commit": 2, "first": 9, "last": 9,
                                                  "files": ["x"]}).encode())
    from pipelines.store import StoreCorrupted

    with pytest.raises(StoreCorrupted, match="not a valid commit record following seq 2"):
        open_store(url).head()


def test_a_bad_batch_writes_nothing(bucket, object_keys):
    url = f"s3://{bucket}/p"
    store = open_store(url)
    store.append(_batch("a", 2))
    before = object_keys(bucket)
    with pytest.raises(EventValidationError):
        store.append([_answer("w-1", "dup", 0), _answer("w-1", "dup", 1)])
    with pytest.raises(StreamVersionConflict):
        store.append(_batch("b", 2), expected_version=7)
    assert object_keys(bucket) == before


@pytest.mark.parametrize("url, why", [
    ("s3://", "bucket ''"),
    ("s3://ab/x", "bucket 'ab'"),
    ("s3://Upper/x", "bucket 'Upper'"),
    ("s3://bucket//x", "prefix segment ''"),
    ("s3://bucket/x/../y", "prefix segment '..'"),
    ("s3://bucket/x?versionId=1", "query or fragment"),
    ("gs://bucket/x", "scheme 'gs'"),
    ("s3:/bucket", None),
])
def test_a_malformed_url_is_refused_naming_it(url, why):
    if why is None:  # one slash: not a URL at all, a relative folder `s3:/bucket`
        assert parse_location(url).as_posix() == "s3:/bucket"
        return
    with pytest.raises(ObjectStoreError) as err:
        parse_location(url)
    assert repr(url) in str(err.value) and why in str(err.value)
    assert err.value.exit_code == 2


def test_locations_compose_like_paths():
    loc = parse_location("s3://my-bucket/a/b/")
    assert isinstance(loc, S3Location) and loc.url == "s3://my-bucket/a/b"
    report = loc / "reports" / "index.html"
    assert report.url == "s3://my-bucket/a/b/reports/index.html"
    assert (report.name, report.stem, report.parent.url) == ("index.html", "index",
                                                            "s3://my-bucket/a/b/reports")


@pytest.mark.slow
def test_four_writer_processes_sharing_only_the_endpoint_lose_and_duplicate_nothing(bucket, s3_env):
    """4 processes x 10,000 events, appended at once (batches of 500)."""
    from pbd.benchmarks.store_s3 import s3_concurrent

    out = s3_concurrent(f"s3://{bucket}/conc", s3_env, writers=4, events=10_000, batch=500)
    assert out["exit_codes"] == [0, 0, 0, 0]
    assert out["acknowledged_events"] == out["events"] == 40_000
    assert out["records"] == 80 and out["records_equal_acks"]
    for k in ("lost", "gaps", "seq_not_1_to_n", "duplicate_seqs", "duplicate_event_ids",
              "torn_records", "split_batches", "missing_objects"):
        assert out[k] == 0, (k, out)
    # the stream all four share has versions 1..k in seq order
    recs = open_store(f"s3://{bucket}/conc").read_table("QuestionnaireAnswered", stream="w-shared")
    assert recs.column("stream_version").to_pylist() == list(range(1, recs.num_rows + 1))
    assert recs.num_rows == 4 * (10_000 // 3)


@pytest.mark.slow
def test_sigkilled_writers_lose_nothing_acknowledged_and_no_batch_is_half_visible(bucket, s3_env):
    """12 kill -9 trials (100 in `pbd bench store-s3`), each next writer retrying the batch
    the kill interrupted."""
    from pbd.benchmarks.store_s3 import s3_crash_trials

    out = s3_crash_trials(f"s3://{bucket}", s3_env, 12, seed=3, per_prefix=6)
    assert out["trials"] == 12 and out["acknowledged_events"] > 0
    for k in ("lost", "gaps", "seq_not_1_to_n", "duplicate_seqs", "duplicate_event_ids",
              "torn_records", "split_batches", "missing_objects"):
        assert out[k] == 0, (k, out)


def test_a_claim_whose_answer_was_lost_is_recognised_as_committed(bucket):
    """The record's PUT reached the server but the answer did not (a timeout): the writer
    reads record n back, finds its own bytes and acknowledges."""
    url = f"s3://{bucket}/p"
    store = open_store(url)
    real = store._put_new

    def landed_then_lost(rel, data):
        real(rel, data)
        raise ObjectStoreError("cannot write to ...: the endpoint cannot be reached (timeout)")

    store._put_new = landed_then_lost
    assert tuple(store.append(_batch("a", 3))) == (1, 3)
    assert [(c.first, c.last) for c in open_store(url).records()] == [(1, 3)]


def test_a_claim_of_unknown_outcome_is_not_acknowledged_and_leaves_no_torn_batch(bucket, object_keys):
    url = f"s3://{bucket}/p"
    store = open_store(url)

    def never_arrives(rel, data):
        raise ObjectStoreError("cannot write to ...: the endpoint cannot be reached (timeout)")

    store._put_new = never_arrives
    with pytest.raises(ObjectStoreError, match=r"was not acknowledged.*re-append the same event ids"):
        store.append(_batch("a", 3))
    # its data object is kept (the claim might still land: then the batch is whole) but unseen
    assert [k for k in object_keys(bucket) if "/events/" in k]
    fresh = open_store(url)
    assert fresh.head() == 0
    assert tuple(fresh.append(_batch("a", 3))) == (1, 3)  # the client's retry commits it once
    assert len(open_store(url).read()) == 3
