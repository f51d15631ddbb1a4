"""`pbd replay` and `pbd serve` on an `s3://bucket/prefix` data directory (a loopback moto
server): recordings written as objects, and their bad inputs (exit 2 naming the URL, nothing
written)."""

from __future__ import annotations

import json
import socket

import pytest

from pbd.cli import main
from pbd_model.events import example_study

pytestmark = pytest.mark.e2e


def _study(url: str) -> None:
    from pipelines.store.opening import open_store

    with open_store(url) as store:
        store.append(list(example_study()))


def test_replay_writes_the_recording_as_an_object_and_to_save(bucket, tmp_path, capsys, object_keys):
    url = f"s3://{bucket}/study"
    _study(url)
    assert main(["replay", "--data", url, "demo-fix"]) == 0
    out = capsys.readouterr().out
    key = "study/recordings/demo-fix.rrd"
    assert f"recording: s3://{bucket}/{key}" in out
    keys = object_keys(bucket)
    assert key in keys
    save = tmp_path / "fix.rrd"
    assert main(["replay", "--data", url, "demo-fix", "--save", str(save)]) == 0
    assert f"recording: {save}" in capsys.readouterr().out
    assert save.stat().st_size > 10_000
    assert object_keys(bucket) == keys  # --save writes the local file only
    from pipelines.store.location import parse_location

    obj = parse_location(f"s3://{bucket}/{key}")
    assert obj.read_bytes() == save.read_bytes() or obj.stat().st_size == pytest.approx(
        save.stat().st_size, rel=0.05)  # (rerun's random ids make the bytes differ)
    scenario = next(e.event.scenario_id for e in example_study()
                    if type(e.event).__name__ == "ScenarioSampled")
    assert main(["replay", "--data", url, "demo-seed", "--scenario", scenario]) == 0
    out = capsys.readouterr().out
    assert f"s3://{bucket}/study/recordings/adhoc/" in out
    assert any(k.startswith("study/recordings/adhoc/") for k in object_keys(bucket))


def _unreachable(monkeypatch) -> int:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{port}")
    monkeypatch.setenv("PBD_S3_MAX_ATTEMPTS", "1")
    return port


def test_replay_bad_inputs_are_exit_2_naming_the_url(bucket, local_s3, monkeypatch, capsys,
                                                     object_keys):
    url = f"s3://{bucket}/study"
    _study(url)
    before = object_keys(bucket)
    # a bucket that refuses writes: the recording cannot be uploaded
    policy = {"Version": "2012-10-17", "Statement": [{
        "Effect": "Deny", "Principal": "*", "Action": "s3:PutObject",
        "Resource": f"arn:aws:s3:::{bucket}/*"}]}
    local_s3.client().put_bucket_policy(Bucket=bucket, Policy=json.dumps(policy))
    try:
        assert main(["replay", "--data", url, "demo-fix"]) == 2
    finally:
        local_s3.client().delete_bucket_policy(Bucket=bucket)
    err = capsys.readouterr().err
    assert url in err and "access denied" in err and "Traceback" not in err
    assert object_keys(bucket) == before
    with monkeypatch.context() as m:
        m.delenv("AWS_ACCESS_KEY_ID")
        m.delenv("AWS_SECRET_ACCESS_KEY")
        assert main(["replay", "--data", url, "demo-fix"]) == 2
        err = capsys.readouterr().err
        assert url in err and "no AWS credentials" in err
    port = _unreachable(monkeypatch)
    assert main(["replay", "--data", url, "demo-fix"]) == 2
    err = capsys.readouterr().err
    assert url in err and "cannot be reached" in err and f"127.0.0.1:{port}" in err
