"""The event store: round trips, idempotency, stream versions, bad input, time travel, SQL views."""

from __future__ import annotations

import os
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pbd_model.events import (
    EVENT_TYPES,
    ActorKind,
    Envelope,
    EventValidationError,
    StepRecorded,
    example_event,
    example_study,
)
from pipelines.store import MemoryStore, Store, StreamVersionConflict, connect
from pipelines.store.manifest import Commit, append_commit

T0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)


def envelope(event, eid, i=0, **kw):
    return Envelope(event, eid, T0 + timedelta(seconds=i), ActorKind.CROWD_WORKER, "w-1", **kw)


def answer(eid, worker="w-1", value=10.0, **kw):
    ev = example_event("QuestionnaireAnswered", worker_id=worker, value=value, study_id=None)
    return envelope(ev, eid, **kw)


@pytest.fixture(params=["file", "memory"])
def store(request, tmp_path):
    s = Store(tmp_path / "data") if request.param == "file" else MemoryStore()
    yield s
    if isinstance(s, Store):
        s.close()


def snapshot(root: Path) -> list[tuple[str, int]]:
    """Every file under the data dir (except the lock) with its size."""
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*")
                  if p.is_file() and p.name != "lock")


def test_every_event_type_round_trips_through_parquet(tmp_path):
    study = example_study()
    assert {e.event_type for e in study} == set(EVENT_TYPES)
    with Store(tmp_path) as s:
        first, last = s.append(study)
        assert (first, last) == (1, len(study))
        back = s.read()
    assert [r.seq for r in back] == list(range(1, len(study) + 1))
    for env, rec in zip(study, back, strict=True):
        assert rec.event == env.event
        assert (rec.event_id, rec.stream_id, rec.actor_kind, rec.actor_id) == (
            env.event_id, env.stream_id, env.actor_kind, env.actor_id)
        assert rec.occurred_at == env.occurred_at
    # one dataset per type, hive partitioned, no temporary file under the glob root
    parts = sorted(p.parent.name for p in (tmp_path / "events").glob("**/*.parquet"))
    assert set(parts) == {f"event_type={t}" for t in EVENT_TYPES}
    assert not [p for p in (tmp_path / "events").rglob("*") if p.is_file() and p.suffix != ".parquet"]


def test_parquet_columns_are_typed_poses_and_lists(tmp_path):
    with Store(tmp_path) as s:
        s.append(example_study())
    t = pq.read_table(next((tmp_path / "events" / "event_type=StepRecorded").glob("*.parquet")))
    assert t.schema.field("qw").type == pa.float64()
    assert t.schema.field("joint_angles").type == pa.list_(pa.float64())
    t = pq.read_table(next((tmp_path / "events" / "event_type=ScenarioSampled").glob("*.parquet")))
    assert t.schema.field("landmarks").type.value_type.field("dim_z").type == pa.float64()


def test_seq_is_global_and_stream_versions_count_per_stream(store):
    store.append([answer("a1", "w-1"), answer("a2", "w-2"), answer("a3", "w-1")])
    store.append([answer("a4", "w-2")])
    recs = store.read()
    assert [r.seq for r in recs] == [1, 2, 3, 4]
    assert [(r.stream_id, r.stream_version) for r in recs] == [
        ("w-1", 1), ("w-2", 1), ("w-1", 2), ("w-2", 2)]
    assert store.version("w-1") == 2 and store.version("nobody") == 0
    assert store.head() == 4


def test_reappending_an_event_id_is_a_no_op(store):
    assert tuple(store.append([answer("a1"), answer("a2")])) == (1, 2)
    again = store.append([answer("a1"), answer("a2")])
    assert again.appended == 0 and again.duplicates == ("a1", "a2") and again.first_seq is None
    mixed = store.append([answer("a2"), answer("a3")])
    assert (mixed.first_seq, mixed.last_seq, mixed.duplicates) == (3, 3, ("a2",))
    assert [r.event_id for r in store.read()] == ["a1", "a2", "a3"]


def test_duplicates_are_found_by_a_new_store_on_the_same_directory(tmp_path):
    with Store(tmp_path) as s:
        s.append([answer("a1"), answer("a2")])
    with Store(tmp_path) as s:
        r = s.append([answer("a2"), answer("a3")])
        assert (r.first_seq, r.duplicates) == (3, ("a2",))
        assert s.version("w-1") == 3


def test_an_id_repeated_within_one_batch_is_refused(store):
    with pytest.raises(EventValidationError, match="event_id repeated in the batch"):
        store.append([answer("a1"), answer("a1")])
    assert store.head() == 0


def test_expected_version_conflict_names_the_current_version_and_writes_nothing(store):
    store.append([answer("a1"), answer("a2")])
    with pytest.raises(StreamVersionConflict, match=r"expected version 1, current version 2") as err:
        store.append([answer("a3")], expected_version=1)
    assert err.value.conflicts == [("w-1", 1, 2)]
    with pytest.raises(StreamVersionConflict, match="current version 2"):
        store.append([answer("a3", expected_version=5)])
    with pytest.raises(StreamVersionConflict):
        store.append([answer("b1", "w-2"), answer("a3")], expected_version={"w-1": 0})
    assert store.head() == 2
    assert tuple(store.append([answer("a3")], expected_version=2)) == (3, 3)
    assert tuple(store.append([answer("b1", "w-new", expected_version=0)])) == (4, 4)


def test_an_int_expected_version_needs_a_single_stream_batch(store):
    with pytest.raises(EventValidationError, match="single-stream"):
        store.append([answer("a1", "w-1"), answer("b1", "w-2")], expected_version=0)


@pytest.mark.parametrize("make, field", [
    (lambda: example_event("TaskAssigned", scenario_id="no-such-scenario"), "scenario_id"),
    (lambda: example_event("StepMoved", demo_id="demo-seed", step_id="s-missing"), "step_id"),
    (lambda: example_event("FixSubmitted", demo_id="nope"), "demo_id"),
    (lambda: example_event("StepRecorded", step_id="s1"), "step_id"),  # already exists
    (lambda: example_event("StepsReordered", demo_id="demo-seed", step_ids=("s1",)), "step_ids"),
    (lambda: example_event("DemonstrationStarted"), "demo_id"),  # already exists
])
def test_bad_references_are_refused_naming_event_field_and_value(store, make, field, tmp_path):
    store.append(example_study())
    before = snapshot(store.root) if isinstance(store, Store) else None
    head = store.head()
    with pytest.raises(EventValidationError) as err:
        store.append([answer("ok-1"), envelope(make(), "bad-1")], labels=["line 1", "line 2"])
    msg = str(err.value)
    assert "line 2" in msg and field in msg and "bad-1" in msg
    assert store.head() == head
    if before is not None:
        assert snapshot(store.root) == before
    assert store.append([answer("ok-1")]).appended == 1  # nothing of the batch was kept


def test_references_created_earlier_in_the_same_batch_count(store):
    seed = [e for e in example_study()][:7]
    assert store.append(seed).appended == 7


def test_a_fix_copies_the_parent_steps_and_deleted_steps_cannot_be_edited(store):
    study = example_study()
    store.append(study)
    with pytest.raises(EventValidationError, match="no step 's1-copy'"):
        store.append([envelope(example_event("StepMoved", step_id="s1-copy"), "x1")])
    # a fix started from the seed can move the seed's steps, including the left arm's
    store.append([
        envelope(example_event("DemonstrationStarted", demo_id="demo-fix-2", parent_demo_id="demo-seed",
                               provider="adaptation"), "x2"),
        envelope(example_event("StepMoved", demo_id="demo-fix-2", step_id="l1"), "x3"),
    ])


def test_time_travel_reads_the_log_as_of_a_seq(store):
    store.append([answer("a1", value=1.0)])
    store.append([answer("a2", value=2.0), answer("a3", value=3.0)])
    assert [r.event.value for r in store.read(as_of=2)] == [1.0, 2.0]
    assert [r.event_id for r in store.read(event_type="questionnaire_answered", as_of=1)] == ["a1"]
    assert store.read(stream="w-1", as_of=0) == []


def test_unknown_event_type_is_refused(store):
    with pytest.raises(EventValidationError, match="unknown"):
        store.read(event_type="NoSuchThing")


def test_bare_events_get_an_id_and_the_system_actor(store):
    first, last = store.append([example_event("StudyDefined")])
    rec = store.read()[0]
    assert rec.actor_kind is ActorKind.SYSTEM and rec.event_id.startswith("ev-") and first == last == 1


def test_memory_store_and_file_store_agree(tmp_path):
    mem, disk = MemoryStore(), Store(tmp_path)
    for s in (mem, disk):
        s.append(example_study()[:10])
        s.append(example_study())
    strip = [(r.seq, r.event_id, r.stream_id, r.stream_version, r.event) for r in mem.read()]
    assert strip == [(r.seq, r.event_id, r.stream_id, r.stream_version, r.event) for r in disk.read()]
    disk.close()


def test_readers_ignore_a_batch_whose_files_are_not_in_place(tmp_path):
    with Store(tmp_path) as s:
        s.append([answer("a1")])
    # simulate a writer killed after its commit line, before renaming its segment into place
    from pipelines.store.arrow import table_for
    from pipelines.store.layout import Layout

    lay = Layout(tmp_path)
    final = lay.part("QuestionnaireAnswered", 2, 2)
    rel = lay.relative(final)
    tmp = lay.tmp / (rel.replace("/", "__") + ".tmp")
    pq.write_table(table_for("QuestionnaireAnswered", [answer("a2")], [2], [2], T0), tmp)
    append_commit(lay.manifest, Commit(2, 2, (rel,)))
    reader = Store(tmp_path)
    assert reader.head() == 1 and [r.event_id for r in reader.read()] == ["a1"]
    assert connect(tmp_path).execute("SELECT count(*) FROM events").fetchall() == [(1,)]
    # the next writer rolls the committed batch forward, then appends after it
    r = reader.append([answer("a3")])
    assert (r.first_seq, reader.head()) == (3, 3)
    assert [x.event_id for x in reader.read()] == ["a1", "a2", "a3"]
    reader.close()


def test_a_torn_manifest_line_is_a_batch_that_never_happened(tmp_path):
    with Store(tmp_path) as s:
        s.append([answer("a1")])
    with open(tmp_path / "store" / "manifest.log", "ab") as f:
        f.write(b'{"first":2,"last":9,"files":["x"]}\t0000')  # no newline, bad checksum
    (tmp_path / "store" / "tmp" / "junk.parquet.tmp").write_bytes(b"PAR1")
    with Store(tmp_path) as s:
        assert s.head() == 1
        assert tuple(s.append([answer("a2")])) == (2, 2)
    assert not list((tmp_path / "store" / "tmp").iterdir())


def test_sql_views_cover_events_types_and_derived_tables(tmp_path):
    with Store(tmp_path) as s:
        s.append(example_study())
    (tmp_path / "derived").mkdir()
    pq.write_table(pa.table({"demo_id": ["demo-fix"], "reachable": [True]}),
                   tmp_path / "derived" / "reachability_matrix.parquet")
    con = connect(tmp_path)
    assert con.execute("SELECT count(*) FROM events").fetchall() == [(len(example_study()),)]
    q = "SELECT count(*) FROM step_recorded WHERE demo_id = ?"
    assert con.execute(q, ["demo-seed"]).fetchall() == [(4,)]
    assert con.execute("SELECT count(*) FROM fix_submitted").fetchall() == [(1,)]
    assert con.execute("SELECT reachable FROM reachability_matrix").fetchall() == [(True,)]
    lm = con.sql("SELECT lm.landmark_id, lm.dim_z FROM "
                 "(SELECT unnest(landmarks) AS lm FROM scenario_sampled)")
    assert lm.fetchall() == [("thing0", 0.2)]
    # the documented external query works from any DuckDB client (not from the locked one)
    import duckdb

    glob = str(tmp_path / "events" / "**" / "*.parquet")
    q = f"SELECT count(*) FROM read_parquet('{glob}', hive_partitioning = true, union_by_name = true)"
    assert duckdb.connect().sql(q).fetchall()[0] == (len(example_study()),)
    with pytest.raises(duckdb.PermissionException):
        con.sql(q)
    assert connect(tmp_path, as_of=3).execute("SELECT max(seq) FROM events").fetchall() == [(3,)]


def test_sql_views_exist_and_are_empty_on_an_empty_directory(tmp_path):
    con = connect(tmp_path)
    assert con.execute("SELECT count(*) FROM events").fetchall() == [(0,)]
    assert "qw" in [d[0] for d in con.sql("SELECT * FROM step_recorded").description]


def test_appends_leave_no_temporary_files_visible(tmp_path):
    with Store(tmp_path) as s:
        for i in range(5):
            s.append([answer(f"a{i}")])
    names = [p.name for p in (tmp_path / "events").rglob("*") if p.is_file()]
    assert all(n.endswith(".parquet") and not n.startswith(".") for n in names)
    assert not os.listdir(tmp_path / "store" / "tmp")


def _rename_without_manifest_line(tmp_path, eid, seq):
    """A single-segment batch renamed into place (its commit point) whose writer died before
    writing the manifest line; returns the segment's relative path."""
    from pipelines.store.arrow import table_for
    from pipelines.store.layout import Layout

    lay = Layout(tmp_path)
    final = lay.part("QuestionnaireAnswered", seq, seq)
    pq.write_table(table_for("QuestionnaireAnswered", [answer(eid)], [seq], [seq], T0), final)
    return lay.relative(final)


def test_a_long_lived_store_never_overwrites_a_segment_past_the_manifest(tmp_path):
    s = Store(tmp_path)
    s.append([answer("a1")])
    _rename_without_manifest_line(tmp_path, "a2", 2)  # where this store's next segment goes
    assert s.head() == 1  # readers: not visible until its line exists
    r = s.append([answer("a3")])  # the link into place fails; the store re-reads and adopts it
    assert r.first_seq == 3
    assert [x.event_id for x in s.read()] == ["a1", "a2", "a3"]
    assert [x.stream_version for x in s.read()] == [1, 2, 3]
    s.close()


def test_a_new_store_finds_renamed_segments_missing_from_the_manifest(tmp_path):
    with Store(tmp_path) as s:
        s.append([answer("a1")])
    _rename_without_manifest_line(tmp_path, "a2", 2)  # e.g. a power loss dropped the line
    with Store(tmp_path) as s:
        assert tuple(s.append([answer("a3")])) == (3, 3)
        assert s.append([answer("a2")]).duplicates == ("a2",)
        assert s.head() == 3


def test_re_appending_a_committed_file_reads_only_the_segments_holding_its_ids(tmp_path, monkeypatch):
    """Issue 12: each duplicate batch used to rescan every segment (50.6 s vs 4.8 s)."""
    import pipelines.store.log as log

    batches = [[answer(f"e-{b}-{i}", worker=f"w-{i % 7}") for i in range(200)] for b in range(30)]
    with Store(tmp_path) as s:
        for b in batches:
            s.append(b)
    read: list[int] = []
    real = log.ds.dataset

    def counting(paths, *a, **k):
        read.append(len(paths) if isinstance(paths, list) else 1)
        return real(paths, *a, **k)

    with Store(tmp_path) as s:
        s.append([])  # the catch-up reads every segment once
        monkeypatch.setattr(log.ds, "dataset", counting)
        for b in batches:
            assert s.append(b).duplicates == tuple(e.event_id for e in b)
        assert s.append([answer("new"), *batches[3][:5]]).first_seq == 30 * 200 + 1
    assert max(read) == 1 and len(read) == 31  # one segment per duplicate batch


def test_a_quaternion_within_tolerance_is_stored_normalised(store):
    """The README's promise (issue 12 found it stored un-normalised)."""
    import math

    study = example_study()
    store.append(study)  # the seed demonstration exists (the study holds every type)
    q = (0.0, 0.7075, 0.0, 0.7075)  # norm 1.0006: within 1e-3, accepted
    ev = example_event("StepRecorded", step_id="s-q", qx=q[0], qy=q[1], qz=q[2], qw=q[3])
    store.append([envelope(ev, "q-1")])
    rec = store.read(event_type="StepRecorded")[-1].event
    assert isinstance(rec, StepRecorded)
    norm = math.sqrt(rec.qx**2 + rec.qy**2 + rec.qz**2 + rec.qw**2)
    assert abs(norm - 1.0) < 1e-15 and rec.qy == rec.qw == pytest.approx(0.7071067811865476)
    # already unit (to float precision): left bit for bit, so a read-back never changes it
    unit = example_event("StepRecorded")
    assert isinstance(unit, StepRecorded) and unit.qw == 0.7071067811865476


def test_the_small_batch_table_and_the_columnar_table_are_equal_for_every_event_type():
    """`table_for` converts up to `_SMALL_BATCH` events row-wise (one `pa.array` call) and more
    column by column: both give the same table, nulls, timestamps and landmark lists included."""
    from pipelines.store import arrow

    study = example_study()
    by_type: dict[str, list[Envelope]] = {}
    for env in study:
        by_type.setdefault(env.event.event_type, []).append(env)
    assert set(by_type) == set(EVENT_TYPES)
    recorded = datetime(2026, 1, 2, 3, 4, 5, 678901, tzinfo=timezone(timedelta(hours=2)))
    for t, envs in by_type.items():
        envs = (envs * arrow._SMALL_BATCH)[: arrow._SMALL_BATCH]
        seqs, versions = list(range(7, 7 + len(envs))), list(range(1, 1 + len(envs)))
        small = arrow._small_table_for(t, envs, seqs, versions, recorded)
        k = arrow._SMALL_SEGMENT // len(envs) + 1  # a column-wise, compressed segment
        big = arrow.table_for(t, envs * k, seqs * k, versions * k, recorded)
        assert big.num_rows > arrow._SMALL_SEGMENT
        assert arrow.table_for(t, envs, seqs, versions, recorded).equals(small)
        assert small.schema == arrow.schema_for(t)
        assert small.equals(big.slice(0, len(envs))), t
        # and through a Parquet file, small (plain) and large (zstd) segments alike
        for tbl in (small, big):
            back = pq.read_table(pa.BufferReader(arrow.segment_bytes(t, tbl)), schema=arrow.schema_for(t))
            assert back.equals(tbl), t


def test_an_id_hashes_the_same_alone_and_in_a_column():
    """The duplicate check hashes a few ids in Python and a column of many vectorised: an id
    appended in a big batch and retried alone (or the other way round) must hash the same,
    or the retry would not be found a duplicate."""
    import random

    import polars as pl

    from pipelines.store.ids import _FEW, _LONG, hash_ids

    rng = random.Random(7)
    alphabet = "abcXYZ019-_:\u00e9\u6f22\U0001f600\x00"
    ids = ["", "a", "a\x00", "ev-1", "x" * 8, "x" * 9, "y" * (_LONG + 5)]
    ids += ["".join(rng.choice(alphabet) for _ in range(rng.randint(0, 90))) for _ in range(2000)]
    ids += [f"web:c:{rng.getrandbits(128):032x}:{k}" for k in range(300)]  # one length, many ids
    alone = np.concatenate([hash_ids([i]) for i in ids])
    assert len(ids) > _FEW
    for column in (hash_ids(ids), hash_ids(pa.array(ids)), hash_ids(pa.array(ids, pa.large_string())),
                   hash_ids(pl.Series(ids, dtype=pl.String)),
                   hash_ids(pa.chunked_array([pa.array(ids[:100]), pa.array(ids[100:])]))):
        assert column.dtype == np.uint64
        assert np.array_equal(column, alone)
    sliced = pa.array(ids).slice(3, 500)  # an Arrow slice keeps the parent's buffers
    assert np.array_equal(hash_ids(sliced), alone[3:503])
    distinct = set(ids)
    assert len(set(alone.tolist())) == len(distinct)  # (no collision among these)
