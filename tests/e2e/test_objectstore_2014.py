"""The 2014 study on an object store: imported into s3://..., materialized in this process,
report and recordings written there, `pbd sql` over it - the same tables as the local run."""

from __future__ import annotations

import json

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from dashboards.recordings import read_recording
from pbd.cli import main
from pipelines.store.location import parse_location

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.realdata]


def test_the_2014_study_on_s3_gives_the_tables_of_the_local_run(
        import_plan_2014, bucket, tmp_path, monkeypatch, capsys, object_keys, request):
    from pipelines.store.opening import open_store

    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "dagster"))
    # the matrix on the local pool's two processes (the suite's default is one, tests/conftest.py):
    # its tables must equal those of the in-process local run bit for bit
    from assets.matrix import MATRIX_WORKERS_ENV

    monkeypatch.setenv(MATRIX_WORKERS_ENV, "2")
    (tmp_path / "dagster").mkdir()
    url = f"s3://{bucket}/study2014"
    # the events `pbd import` appends (one batch), from the session's import plan
    with open_store(url) as store:
        assert store.append(import_plan_2014.envelopes).appended == len(import_plan_2014.envelopes)
    assert main(["materialize", "--data", url]) == 0
    # The local run, asked for only now: under xdist this test runs on its own worker
    # (tests/conftest.py, OWN_GROUP) while the other builds the local one (shared on disk).
    materialized_2014 = request.getfixturevalue("materialized_2014")
    loc = parse_location(url)
    local_tables = sorted((materialized_2014 / "derived").rglob("*.parquet"))
    assert len(local_tables) >= 10
    differing = []
    for path in local_tables:
        rel = path.relative_to(materialized_2014).as_posix()
        local = pl.read_parquet(path)
        remote = pl.read_parquet((loc / rel).url, storage_options=loc.storage_options())
        if rel == "derived/recordings.parquet":
            # An .rrd is not byte-reproducible: rerun writes random row and chunk ids and the
            # start time into the stream, and its batcher cuts chunks on a timer, so two writes
            # of one scene differ by tens to hundreds of bytes, more under load. The index's
            # sizes must be the true sizes of each side's files; what the recordings show is
            # compared below; every other column exactly.
            recordings = (local, remote)
            local, remote = local.drop("bytes"), remote.drop("bytes")
        try:
            assert_frame_equal(local, remote)
        except AssertionError as err:
            differing.append(f"{rel}: {str(err).splitlines()[0]}")
    assert differing == []
    local_index, remote_index = recordings
    written = remote_index.filter(pl.col("status") == "written")
    for row in local_index.filter(pl.col("status") == "written").iter_rows(named=True):
        assert (materialized_2014 / row["path"]).stat().st_size == row["bytes"], row["path"]
    sizes = {o.relative_to(loc).as_posix(): o.stat().st_size for o in (loc / "recordings").keys(".rrd")}
    assert all(sizes[p] == b for p, b in written.select("path", "bytes").iter_rows()), "index sizes"
    # The first two recordings of each kind (seed, fix, execution, ...) show the same content.
    sample = written.group_by("kind", maintain_order=True).head(2)
    assert set(sample["kind"]) == set(written["kind"]) and sample.height >= 4
    for rel in sample["path"]:
        here = tmp_path / "s3-copy.rrd"
        here.write_bytes((loc / rel).read_bytes())
        there = read_recording(materialized_2014 / rel).content()
        assert read_recording(here).content() == there, rel
    keys = set(object_keys(bucket))
    assert "study2014/reports/index.html" in keys
    local_rrd = {p.relative_to(materialized_2014).as_posix()
                 for p in (materialized_2014 / "recordings").rglob("*.rrd")
                 if p.relative_to(materialized_2014 / "recordings").parts[0] != "adhoc"}
    assert local_rrd and {f"study2014/{r}" for r in local_rrd} == {
        k for k in keys if k.endswith(".rrd")}
    capsys.readouterr()
    for query in ("SELECT event_type, count(*) AS n, min(seq) AS a, max(seq) AS b FROM events "
                  "GROUP BY 1 ORDER BY 1",
                  "SELECT * FROM coverage ORDER BY ALL",
                  "SELECT count(*) AS n, sum(reachable::INT) AS r FROM reachability"):
        answers = []
        for data in (str(materialized_2014), url):
            assert main(["sql", "--data", data, "--format", "json", query]) == 0
            answers.append(json.loads(capsys.readouterr().out))
        assert answers[0] == answers[1] and answers[0], query
