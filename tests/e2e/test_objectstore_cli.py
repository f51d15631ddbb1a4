"""The `pbd` command on an `s3://bucket/prefix` data directory (a loopback moto server), and its
bad inputs: a malformed URL, an unreachable endpoint, missing credentials, no write permission."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from pbd.cli import main
from pbd_model.events import example_study, record_of
from pbd_model.events.envelope import RecordedEvent

pytestmark = pytest.mark.e2e


def _study_file(tmp_path) -> tuple[str, int]:
    lines = []
    for i, env in enumerate(example_study(), start=1):
        d = record_of(RecordedEvent(i, env.event_id, env.stream_id, 1, env.occurred_at,
                                    env.occurred_at, env.actor_kind, env.actor_id, 1, env.event))
        lines.append(json.dumps(d))
    path = tmp_path / "study.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return str(path), len(lines)


@pytest.fixture
def dagster_home(tmp_path, monkeypatch):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "dagster"))
    (tmp_path / "dagster").mkdir()


def test_append_log_and_sql_on_an_s3_data_directory(tmp_path, bucket, dagster_home, capsys):
    src, n = _study_file(tmp_path)
    url = f"s3://{bucket}/study"
    assert main(["events", "append", "--data", url, "--batch", "10", src]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "committed 1 10" and out[-1] == f"committed {n - (n - 1) % 10} {n}"
    assert main(["events", "append", "--data", url, src]) == 0  # again: every id a no-op
    assert capsys.readouterr().out.strip() == f"skipped {n} duplicate events (already committed)"
    assert main(["events", "log", "--data", url]) == 0
    logged = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["seq"] for r in logged] == list(range(1, n + 1))
    # the same file appended to a local directory gives the same log (but recorded_at)
    local = tmp_path / "local"
    assert main(["events", "append", "--data", str(local), "--batch", "10", src]) == 0
    assert main(["events", "log", "--data", str(local)]) == 0
    capsys.readouterr()
    assert main(["sql", "--data", url, "--format", "json",
                 "SELECT event_type, count(*) AS n, max(seq) AS last FROM events GROUP BY 1 ORDER BY 1"]) == 0
    remote_rows = json.loads(capsys.readouterr().out)
    assert main(["sql", "--data", str(local), "--format", "json",
                 "SELECT event_type, count(*) AS n, max(seq) AS last FROM events GROUP BY 1 ORDER BY 1"]) == 0
    assert remote_rows == json.loads(capsys.readouterr().out)
    assert sum(r["n"] for r in remote_rows) == n


def test_sql_on_s3_is_read_only_by_construction(bucket, dagster_home, tmp_path, capsys, object_keys):
    src, _ = _study_file(tmp_path)
    url = f"s3://{bucket}/p"
    assert main(["events", "append", "--data", url, src]) == 0
    before = object_keys(bucket)
    capsys.readouterr()
    assert main(["sql", "--data", url, "SELECT * FROM read_csv('/etc/hostname')"]) == 2
    assert "disabled" in capsys.readouterr().err.lower()
    assert object_keys(bucket) == before


def _denied(msg: str, url: str) -> None:
    assert url in msg, msg
    assert "Traceback" not in msg


@pytest.mark.parametrize("url", ["s3://ab/x", "s3://bucket//x", "gs://bucket/x", "s3://Bucket"])
def test_a_malformed_url_is_exit_2_naming_it(url, tmp_path, capsys):
    src, _ = _study_file(tmp_path)
    for argv in (["events", "append", "--data", url, src], ["sql", "--data", url, "SELECT 1"],
                 ["events", "log", "--data", url]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        _denied(err, url)
        assert "not a valid object-store URL" in err


def test_an_unreachable_endpoint_is_exit_2_naming_the_url(tmp_path, s3_env, monkeypatch, capsys):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{port}")
    monkeypatch.setenv("PBD_S3_MAX_ATTEMPTS", "1")
    src, _ = _study_file(tmp_path)
    url = "s3://some-bucket/study"
    for argv in (["events", "append", "--data", url, src], ["sql", "--data", url, "SELECT 1"],
                 ["import", "crowd-pbd-2014", "--data", url, str(tmp_path)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        _denied(err, url)
        assert "cannot be reached" in err and f"127.0.0.1:{port}" in err


def test_missing_credentials_are_exit_2_and_write_nothing(tmp_path, bucket, monkeypatch, capsys,
                                                          object_keys):
    monkeypatch.delenv("AWS_ACCESS_KEY_ID")
    monkeypatch.delenv("AWS_SECRET_ACCESS_KEY")
    src, _ = _study_file(tmp_path)
    url = f"s3://{bucket}/study"
    assert main(["events", "append", "--data", url, src]) == 2
    err = capsys.readouterr().err
    _denied(err, url)
    assert "no AWS credentials" in err
    assert object_keys(bucket) == {}


def test_a_bucket_without_write_permission_is_exit_2_and_nothing_is_written(
        tmp_path, bucket, local_s3, dagster_home, capsys, object_keys):
    src, _ = _study_file(tmp_path)
    url = f"s3://{bucket}/study"
    head = tmp_path / "head.jsonl"
    head.write_text("".join(Path(src).read_text().splitlines(keepends=True)[:5]))
    assert main(["events", "append", "--data", url, str(head)]) == 0  # some history
    before = object_keys(bucket)
    policy = {"Version": "2012-10-17", "Statement": [{
        "Effect": "Deny", "Principal": "*", "Action": "s3:PutObject",
        "Resource": f"arn:aws:s3:::{bucket}/*"}]}
    local_s3.client().put_bucket_policy(Bucket=bucket, Policy=json.dumps(policy))
    capsys.readouterr()
    try:
        assert main(["events", "append", "--data", url, src]) == 2  # the rest of the study
    finally:
        local_s3.client().delete_bucket_policy(Bucket=bucket)
    err = capsys.readouterr().err
    _denied(err, url)
    assert "access denied" in err and "nothing was written" in err
    assert object_keys(bucket) == before
