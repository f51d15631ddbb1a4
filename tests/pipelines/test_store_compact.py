"""`pbd events compact` (issue 16, item 6): the same answers before and after, for every
reader, time travel and the duplicate check; readers and appends running during a compaction;
recovery from each state a crash can leave; bad input at the command."""

from __future__ import annotations

import errno
import importlib.util
import json
import os
import re
import threading
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest

from pbd.benchmarks.store import _answer, _study, small_segment_log, snapshot
from pbd.cli import main
from pbd_model.events import example_study
from pipelines.store import Store, connect, durable
from pipelines.store.compact import compact
from pipelines.store.errors import StoreUnavailable
from pipelines.store.layout import Layout
from pipelines.store.manifest import Commit, Compaction, contained, read_commits

REPO = Path(__file__).resolve().parents[2]


def one_by_one(root: Path) -> list[str]:
    """The example study (every event type, references between them) one append per event,
    then a few two-type batches: many small segments."""
    with Store(root) as s:
        events = example_study()
        for e in events:
            s.append([e])
        for k in range(4):
            s.append([_answer("w-x", f"x-{k}", k), _study(f"xs-{k}", k)])
        return [r.event_id for r in s.read()]


def parts(root: Path) -> list[Path]:
    return sorted((root / "events").glob("**/*.parquet"))


def answers(root: Path, as_ofs: list[int]) -> dict:
    """What every reader of the store says: events, per type, SQL, time travel."""
    with Store(root) as s:
        out: dict = {"read": [(r.seq, r.event_id, r.event_type, r.stream_version, r.event)
                              for r in s.read()]}
        for k in as_ofs:
            out[f"read@{k}"] = [(r.seq, r.event_id) for r in s.read(as_of=k)]
        for t in ("StepRecorded", "QuestionnaireAnswered", "StudyDefined"):
            out[f"table:{t}"] = s.read_table(t).to_pylist()
        out["version"] = s.version("w-x")
    for k in (None, *as_ofs):
        con = connect(root, as_of=k)
        out[f"sql@{k}"] = con.execute("SELECT * FROM events ORDER BY seq").fetchall()
        out[f"sql-steps@{k}"] = con.execute("SELECT * FROM step_recorded ORDER BY seq").fetchall()
        con.close()
    return out


def test_every_reader_and_time_travel_answer_the_same_after_compaction(tmp_path, capsys):
    root = tmp_path / "d"
    ids = one_by_one(root)
    n = len(ids)
    before_files = parts(root)
    as_ofs = [0, 1, 5, n // 2, n - 3, n]
    before = answers(root, as_ofs)
    assert main(["events", "log", "--data", str(root), "--as-of", str(n // 2)]) == 0
    log_before = capsys.readouterr().out
    with Store(root) as s:
        reports = compact(s)
    after_files = parts(root)
    assert answers(root, as_ofs) == before
    assert main(["events", "log", "--data", str(root), "--as-of", str(n // 2)]) == 0
    assert capsys.readouterr().out == log_before
    # one file per type, the old segments gone, nothing left in store/tmp
    types = {p.parent.name for p in before_files}
    assert len(after_files) == len(types) < len(before_files)
    assert not any((root / "store" / "tmp").iterdir())
    merged = {r.event_type: r for r in reports if r.merges}
    assert merged["StudyDefined"].files_before > 1 and merged["StudyDefined"].files_after == 1
    assert sum(r.events for r in reports) == n - sum(1 for r in reports if r.files_before == 1)
    # the manifest says so: one compaction record per merged type
    records = read_commits(Layout(root).manifest)[0]
    assert sorted(r.event_type for r in records if isinstance(r, Compaction)) == sorted(merged)


def test_duplicate_ids_stream_versions_and_the_next_compaction_after_one(tmp_path):
    root = tmp_path / "d"
    ids = one_by_one(root)
    n = len(ids)
    long_lived = Store(root)
    long_lived.append([])  # a writer that read the log before the compaction
    with Store(root) as s:
        compact(s)
    events = example_study()
    for writer in (long_lived, Store(root)):  # it catches up with the record; a new one reads it
        res = writer.append(events[:5])
        assert res.appended == 0 and res.duplicates == tuple(e.event_id for e in events[:5])
    v = long_lived.version("w-x")
    res = long_lived.append([_answer("w-x", "after-1", 1)], expected_version=v)
    assert (res.first_seq, res.last_seq) == (n + 1, n + 1)
    assert Store(root).read(stream="w-x")[-1].stream_version == v + 1
    for k in range(3):
        Store(root).append([_answer("w-x", f"after-{k + 2}", k), _study(f"after-s{k}", k)])
    with Store(root) as s:
        compact(s)
        assert [r.event_id for r in s.read()] == [*ids, "after-1", "after-2", "after-s0",
                                                   "after-3", "after-s1", "after-4", "after-s2"]
    qa = sorted((root / "events" / "event_type=QuestionnaireAnswered").iterdir())
    assert len(qa) == 1  # the merged file and the new segments, merged again
    long_lived.close()


def test_a_size_bound_gives_several_files_and_a_second_pass_merges_them(tmp_path):
    root = tmp_path / "d"
    ids = small_segment_log(root, 60)
    qa = root / "events" / "event_type=QuestionnaireAnswered"
    sizes = [p.stat().st_size for p in qa.iterdir()]
    bound = 6 * max(sizes)
    with Store(root) as s:
        report = {r.event_type: r for r in compact(s, ["QuestionnaireAnswered"], max_bytes=bound)}
        first = sorted(qa.iterdir())
        assert 1 < len(first) < len(sizes)
        assert report["QuestionnaireAnswered"].files_after == len(first)
        assert [r.event_id for r in s.read()] == ids
        # each merged file holds at most `bound` bytes of input: ~<= 6 segments' events
        for p in first:
            assert pq.ParquetFile(p).metadata.num_rows <= 6 * 4
        compact(s, ["QuestionnaireAnswered"], max_bytes=bound)
        assert len(list(qa.iterdir())) < len(first)
        assert [r.event_id for r in s.read()] == ids
    # the other type was left alone
    assert len(list((root / "events" / "event_type=StudyDefined").iterdir())) > 1


def test_readers_during_a_compaction_never_see_an_event_missing_or_twice(tmp_path):
    root = tmp_path / "d"
    ids = small_segment_log(root, 80)
    stop = threading.Event()
    reads = {"fresh": 0, "long": 0, "sql": 0}
    wrong: list[str] = []

    def fresh_reader() -> None:
        while not stop.is_set():
            got = [r.event_id for r in Store(root).read()]
            reads["fresh"] += 1
            if got != ids:
                wrong.append(f"fresh read: {len(got)} events")

    def long_reader() -> None:
        s = Store(root)
        want = [i for i, e in zip(ids, Store(root).read(), strict=True)
                if e.event_type == "QuestionnaireAnswered"]
        while not stop.is_set():
            got = s.read_table("QuestionnaireAnswered").column("event_id").to_pylist()
            reads["long"] += 1
            if got != want:
                wrong.append(f"read_table: {len(got)} of {len(want)}")

    def sql_reader() -> None:
        while not stop.is_set():
            files = [str(p) for p in Store(root).files()]
            con = duckdb.connect()
            try:
                n, distinct = con.execute("SELECT count(*), count(DISTINCT event_id) FROM "
                                          "read_parquet(?, union_by_name = true)",
                                          [files]).fetchone() or (0, 0)
            except duckdb.IOException:  # a file removed between the listing and the read
                continue
            finally:
                con.close()
            reads["sql"] += 1
            if (n, distinct) != (len(ids), len(ids)):
                wrong.append(f"files(): {n} rows, {distinct} ids")

    threads = [threading.Thread(target=f) for f in (fresh_reader, long_reader, sql_reader)]
    for t in threads:
        t.start()
    try:
        with Store(root) as s:
            reports = compact(s, max_bytes=20_000)  # many small merges: many windows
    finally:
        stop.set()
        for t in threads:
            t.join()
    assert sum(r.merges for r in reports) >= 8
    assert min(reads.values()) >= 3, reads
    assert wrong == []


def test_appends_during_a_compaction_wait_for_the_lock_and_lose_nothing(tmp_path):
    root = tmp_path / "d"
    ids = small_segment_log(root, 60)
    added: list[str] = []
    errors: list[BaseException] = []
    compacting = threading.Event()

    def appender() -> None:
        try:
            compacting.wait(10)
            with Store(root) as w:  # another writer: its own lock file descriptor
                for k in range(30):
                    batch = [_answer("w-app", f"app-{k}", k)]
                    batch += [_study(f"app-s{k}", k)] if k % 3 == 0 else []
                    w.append(batch)
                    added.extend(e.event_id for e in batch)
        except BaseException as err:  # pragma: no cover - reported below
            errors.append(err)

    t = threading.Thread(target=appender)
    t.start()
    with Store(root) as s:
        compacting.set()
        compact(s, max_bytes=20_000)
    t.join()
    assert errors == []
    with Store(root) as s:
        recs = s.read()
        assert [r.event_id for r in recs] == ids + added
        assert [r.seq for r in recs] == list(range(1, len(recs) + 1))
        compact(s)
        assert [r.event_id for r in s.read()] == ids + added
    for d in (root / "events").iterdir():
        assert contained(p.name for p in d.iterdir())[1] == []
        assert len(list(d.iterdir())) == 1


# ------------------------------------------------------------------ recovery, state by state


class _Crash(BaseException):
    """Stands for a kill: raised at a step, nothing after it runs (not an OSError: no roll-back)."""


def _crash_at(step: str, nth: int = 1):
    seen = [0]

    def hook(name: str) -> None:
        if name == step:
            seen[0] += 1
            if seen[0] == nth:
                raise _Crash(step)

    durable.inject(hook)


def _glob_ids(root: Path) -> list[str]:
    glob = str(root / "events" / "**" / "*.parquet").replace("'", "''")
    con = duckdb.connect()
    try:
        return [r[0] for r in con.execute(f"SELECT event_id FROM read_parquet('{glob}', "
                                          "union_by_name = true) ORDER BY seq").fetchall()]
    finally:
        con.close()


@pytest.mark.parametrize("step", ["manifest_fsync", "rename", "dir_fsync"])
def test_a_crash_after_the_record_is_finished_by_the_next_writer(tmp_path, step):
    root = tmp_path / "d"
    ids = small_segment_log(root, 20)
    _crash_at(step)
    with Store(root) as s, pytest.raises(_Crash):
        compact(s, ["QuestionnaireAnswered"])
    durable.inject()
    last = read_commits(Layout(root).manifest)[0][-1]
    assert isinstance(last, Compaction)
    assert [r.event_id for r in Store(root).read()] == ids  # readers, before any writer
    with Store(root) as s:
        s.append([])  # the next writer rolls it forward and removes the merged segments
    qa = list((root / "events" / "event_type=QuestionnaireAnswered").iterdir())
    assert [p.name for p in qa] == [Path(last.file).name]
    assert _glob_ids(root) == ids
    assert not any((root / "store" / "tmp").iterdir())


def test_a_record_whose_merged_file_is_gone_is_dropped_and_the_segments_stay(tmp_path):
    root = tmp_path / "d"
    ids = small_segment_log(root, 20)
    before = sorted(p.name for p in parts(root))
    _crash_at("rename")
    with Store(root) as s, pytest.raises(_Crash):
        compact(s, ["QuestionnaireAnswered"])
    durable.inject()
    for p in (root / "store" / "tmp").iterdir():
        p.unlink()  # the temporary file lost (never fsynced into place)
    with Store(root) as s:
        s.append([])
        assert [r.event_id for r in s.read()] == ids
    assert not any(isinstance(r, Compaction) for r in read_commits(Layout(root).manifest)[0])
    assert sorted(p.name for p in parts(root)) == before


def test_merged_segments_left_by_a_crash_are_never_read_twice_and_the_next_writer_removes_them(
        tmp_path, monkeypatch):
    from pipelines.store import sweep

    root = tmp_path / "d"
    ids = small_segment_log(root, 20)

    def crash(p: Path) -> None:
        raise _Crash("sweep")

    monkeypatch.setattr(sweep, "_unlink", crash)
    with Store(root) as s, pytest.raises(_Crash):
        compact(s, ["QuestionnaireAnswered"])
    monkeypatch.undo()
    qa = root / "events" / "event_type=QuestionnaireAnswered"
    assert len(contained(p.name for p in qa.iterdir())[1]) > 1  # both, side by side
    assert [r.event_id for r in Store(root).read()] == ids
    assert connect(root).execute("SELECT count(*), count(DISTINCT event_id) FROM events") \
        .fetchone() == (len(ids), len(ids))
    assert len(_glob_ids(root)) > len(ids)  # what the docs say a glob sees until then
    with Store(root) as s:
        s.append([])
    assert _glob_ids(root) == ids


def test_the_record_round_trips_and_a_torn_one_is_dropped(tmp_path):
    from pipelines.store.manifest import _decode, _encode, append_commit

    c = Compaction("StepRecorded", 3, 90, 12)
    assert _decode(_encode(c)[:-1]) == c
    assert c.file == "events/event_type=StepRecorded/part-000000000003-000000000090.parquet"
    for bad in ({"compact": "StepRecorded", "first": 5, "last": 5, "events": 1},
                {"compact": "StepRecorded", "first": 1, "last": 5, "events": 6},
                {"compact": "../x", "first": 1, "last": 5, "events": 1}):
        body = json.dumps(bad).encode()
        import zlib
        assert _decode(body + b"\t" + f"{zlib.crc32(body):08x}".encode()) is None
    root = tmp_path / "d"
    ids = small_segment_log(root, 10)
    lay = Layout(root)
    size = lay.manifest.stat().st_size
    append_commit(lay.manifest, Compaction("QuestionnaireAnswered", 1, 5, 3))
    with open(lay.manifest, "rb+") as f:  # torn: the last line cut short
        f.truncate(lay.manifest.stat().st_size - 4)
    with Store(root) as s:
        s.append([])
        assert [r.event_id for r in s.read()] == ids
    assert lay.manifest.stat().st_size == size
    assert all(isinstance(r, Commit) for r in read_commits(lay.manifest)[0])


def test_the_head_survives_a_compaction_of_the_last_batch(tmp_path):
    root = tmp_path / "d"
    ids = small_segment_log(root, 12)
    with Store(root) as s:
        compact(s)
        assert s.head() == len(ids)
        assert len(s.read()) == len(ids)


# ------------------------------------------------------------------ plain tools


def _readme_one_liners() -> list[tuple[str, str]]:
    spec = importlib.util.spec_from_file_location(
        "readme_one_liners", REPO / "tests" / "e2e" / "test_readme_one_liners.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod._one_liners()


@pytest.mark.parametrize(("kind", "code"), _readme_one_liners(), ids=lambda x: x[:40])
def test_the_readmes_one_liners_give_every_event_once_after_a_compaction(tmp_path, monkeypatch,
                                                                          kind, code):
    import glob

    import polars as pl

    root = tmp_path / "data"
    one_by_one(root)
    assert main(["events", "compact", "--data", str(root)]) == 0
    monkeypatch.chdir(tmp_path)
    with Store(root) as s:
        events = s.read()
    if kind == "sql":
        con = duckdb.connect()
        frame = con.sql(code).pl()
        con.close()
    else:
        frame = eval(code, {"pl": pl, "glob": glob})
    if "event_type=" in code:
        wanted = code.split("event_type=", 1)[1].split("/", 1)[0]
        events = [e for e in events if e.event_type == wanted]
    assert sorted(frame["seq"].to_list()) == [e.seq for e in events]
    assert frame["event_id"].n_unique() == frame.height == len(events)


def test_the_readme_and_docs_say_what_a_glob_sees_and_that_the_store_needs_flock():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    docs = (REPO / "docs" / "events.md").read_text(encoding="utf-8")
    assert "pbd events compact" in readme and "flock" in readme
    assert re.search(r"glob", docs) and '"compact"' in docs


# ------------------------------------------------------------------ the command


def test_the_command_prints_files_bytes_and_seconds_per_type(tmp_path, capsys):
    root = tmp_path / "d"
    small_segment_log(root, 20)
    before = len(list((root / "events" / "event_type=QuestionnaireAnswered").iterdir()))
    assert main(["events", "compact", "--data", str(root), "--type", "questionnaire_answered"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and out[-1].startswith("total")
    m = re.match(r"QuestionnaireAnswered\s+files\s+(\d+) -> 1\s+bytes\s+([\d,]+) -> ([\d,]+)\s+"
                 r"([\d.]+) s\s+\(1 merged file, (\d+) events rewritten\)", out[0])
    assert m, out[0]
    assert int(m.group(1)) == before
    assert int(m.group(3).replace(",", "")) < int(m.group(2).replace(",", ""))
    assert main(["events", "compact", "--data", str(root), "--type", "QuestionnaireAnswered"]) == 0
    assert "nothing to merge" in capsys.readouterr().out


def test_an_unknown_type_is_exit_2_naming_it_with_did_you_mean(tmp_path, capsys):
    root = tmp_path / "d"
    small_segment_log(root, 3)
    before = snapshot(root)
    assert main(["events", "compact", "--data", str(root), "--type", "StepRecord"]) == 2
    err = capsys.readouterr().err
    assert "'StepRecord'" in err and "did you mean StepRecorded" in err
    assert snapshot(root) == before


def test_an_s3_data_directory_is_refused_naming_the_url(capsys):
    assert main(["events", "compact", "--data", "s3://bucket/study"]) == 2
    err = capsys.readouterr().err
    assert "s3://bucket/study" in err and "local data directory only" in err


def test_a_missing_data_directory_and_a_bad_bound_are_exit_2(tmp_path, capsys):
    assert main(["events", "compact", "--data", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["events", "compact", "--data", str(tmp_path), "--max-mb", "0"]) == 2
    assert "--max-mb 0: must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "store").exists()


def test_a_read_only_data_directory_is_exit_1_one_line_nothing_changed(tmp_path, monkeypatch,
                                                                       capsys, read_only):
    """EROFS from every call that creates or writes (we run as root: chmod cannot show it)."""
    root = tmp_path / "d"
    small_segment_log(root, 10)
    before = snapshot(root)
    read_only(root)
    assert main(["events", "compact", "--data", str(root)]) == 1
    err = capsys.readouterr().err
    monkeypatch.undo()
    assert "Read-only file system" in err and "nothing was changed" in err
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert snapshot(root) == before


@pytest.mark.parametrize("step", ["segment_write", "manifest_write"])
def test_a_full_disk_is_exit_1_one_line_nothing_changed(tmp_path, capsys, step):
    root = tmp_path / "d"
    ids = small_segment_log(root, 10)
    Store(root).append([])
    before = snapshot(root)

    def full(name: str) -> None:
        if name == step:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    durable.inject(full)
    assert main(["events", "compact", "--data", str(root)]) == 1
    durable.inject()
    err = capsys.readouterr().err
    assert "No space left on device" in err and "nothing was changed" in err
    assert len(err.splitlines()) == 1
    assert snapshot(root) == before
    assert main(["events", "compact", "--data", str(root)]) == 0
    assert [r.event_id for r in Store(root).read()] == ids


def test_compact_raises_store_unavailable_not_os_error(tmp_path):
    root = tmp_path / "d"
    small_segment_log(root, 6)
    durable.inject(lambda name: (_ for _ in ()).throw(OSError(errno.EIO, "I/O error"))
                   if name == "rename" else None)
    with Store(root) as s, pytest.raises(StoreUnavailable, match="nothing was changed"):
        compact(s)


def test_the_sensors_count_of_new_events_per_type_is_the_same_after_compaction(tmp_path):
    from pipelines.resources import EventStoreResource

    root = tmp_path / "d"
    ids = small_segment_log(root, 30)
    res = EventStoreResource(data_dir=str(root))
    cursors = [0, 7, len(ids) // 2, len(ids) - 2, len(ids)]
    before = {c: res.event_types_since(c) for c in cursors}
    stats = res.envelope_stats()
    with Store(root) as s:
        compact(s)
    assert {c: res.event_types_since(c) for c in cursors} == before
    assert res.envelope_stats() == stats
