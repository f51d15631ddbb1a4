"""The 2014 study on an object store: imported into s3://..., materialized in this process,
report and recordings written there, `pbd sql` over it - the same tables as the local run."""

from __future__ import annotations

import json

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from pbd.cli import main
from pipelines.store.location import parse_location

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.realdata]


def test_the_2014_study_on_s3_gives_the_tables_of_the_local_run(
        materialized_2014, import_plan_2014, bucket, tmp_path, monkeypatch, capsys, object_keys):
    from pipelines.store.opening import open_store

    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "dagster"))
    (tmp_path / "dagster").mkdir()
    url = f"s3://{bucket}/study2014"
    # the events `pbd import` appends (one batch), from the session's import plan
    with open_store(url) as store:
        assert store.append(import_plan_2014.envelopes).appended == len(import_plan_2014.envelopes)
    assert main(["materialize", "--data", url]) == 0
    loc = parse_location(url)
    local_tables = sorted((materialized_2014 / "derived").rglob("*.parquet"))
    assert len(local_tables) >= 10
    differing = []
    for path in local_tables:
        rel = path.relative_to(materialized_2014).as_posix()
        local = pl.read_parquet(path)
        remote = pl.read_parquet((loc / rel).url, storage_options=loc.storage_options())
        if rel == "derived/recordings.parquet":
            # An .rrd is not byte-reproducible: rerun writes its store info (recording start time,
            # ids) into the stream, so two writes of one scene differ by a few bytes (58,822 vs
            # 58,812 measured). The index's sizes must agree within 0.1 % + 64 bytes; every other
            # column exactly.
            lb, rb = local["bytes"].to_numpy(), remote["bytes"].to_numpy()
            if len(lb) != len(rb) or (abs(lb - rb) > 64 + lb // 1000).any():
                differing.append(f"{rel}: recording sizes differ beyond the store info's bytes")
            local, remote = local.drop("bytes"), remote.drop("bytes")
        try:
            assert_frame_equal(local, remote)
        except AssertionError as err:
            differing.append(f"{rel}: {str(err).splitlines()[0]}")
    assert differing == []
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
