"""Shared fixtures: the 2014 dataset location (skipped with the reason when it is absent); a
loopback S3 server (moto, started by the tests themselves) for the object-store data directory."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from pipelines.paths import dataset_2014_dir

# Hypothesis' per-example deadline (200 ms) and its "input generation is slow" health check
# measure the machine's load, not the code: on the shared 2-core machine
# test_compose_is_associative missed the deadline by 170 ms and test_compose_with_inverse_is_identity
# drew 3 inputs in 1 s. Every example still runs; only the wall-clock limits are off.
settings.register_profile("crowd-pbd", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("crowd-pbd")


@pytest.fixture(scope="session")
def dataset_2014() -> Path:
    """The 2014 crowd-PbD study folder, from `$CROWD_PBD_2014` or `../shared/datasets/...`."""
    path = dataset_2014_dir()
    if not (path / "seed" / "1" / "Action1.bag").is_file():
        pytest.skip(
            f"the 2014 crowd-PbD dataset is missing at {path} "
            "(set CROWD_PBD_2014 to the folder pr2_pbd_interaction/data of mbforbes/pr2_pbd, branch da)"
        )
    return path


@pytest.fixture(scope="session")
def pr2_fk():
    """Forward kinematics of the PR2's arms, `(arm, q) -> poses` (loaded once per session)."""
    from robots.kinematics import fk, load_robot

    robot = load_robot("pr2")
    return lambda arm, q: fk(robot.arm(arm), q)


@pytest.fixture(scope="session")
def import_plan_2014(dataset_2014: Path, pr2_fk):
    """The 2014 study's import plan (every envelope), built once per session: tests read it,
    never change it."""
    from pipelines.importers.crowd2014.importer import build_import

    return build_import(dataset_2014, pr2_fk)


@pytest.fixture(scope="session")
def pbda_study():
    """The simulated PbD+A study (envelopes, sessions), built once per session (seed 0)."""
    from pipelines.simulate.pbda import pbda_events

    return pbda_events()


@pytest.fixture(scope="session")
def materialized_2014(tmp_path_factory, dataset_2014: Path) -> Path:
    """A data directory holding the 2014 study imported by `pbd import` and the whole graph
    materialized by `pbd materialize` (exit 0: every asset check passed), built once per
    session. Tests read it; the recordings tests add `.rrd` files under `recordings/`."""
    from pbd.cli import main

    data = tmp_path_factory.mktemp("pbd2014")
    assert main(["import", "crowd-pbd-2014", "--data", str(data), str(dataset_2014)]) == 0
    assert main(["materialize", "--data", str(data)]) == 0
    return data


# --------------------------------------------------------------------------- object store


@pytest.fixture(scope="session")
def local_s3():
    """One moto S3 server on 127.0.0.1 for the session."""
    from pipelines.store.locals3 import LocalS3

    with LocalS3() as server:
        yield server


@pytest.fixture
def s3_env(local_s3, monkeypatch) -> dict[str, str]:
    """Point this test's AWS environment at the local server (and nowhere else)."""
    env = local_s3.environ()
    for k in ("AWS_ENDPOINT_URL_S3", "AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_REGION"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", "/nonexistent/credentials")
    monkeypatch.setenv("AWS_CONFIG_FILE", "/nonexistent/config")
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return env


@pytest.fixture
def bucket(local_s3, s3_env) -> str:
    """A fresh bucket on the local server."""
    name = f"pbd-{uuid.uuid4().hex[:12]}"
    local_s3.create_bucket(name)
    return name


@pytest.fixture
def object_keys(local_s3):
    """`object_keys(bucket)`: key -> ETag of every object in a bucket of the local server."""

    def keys(bucket: str) -> dict[str, str]:
        out = {}
        for page in local_s3.client().get_paginator("list_objects_v2").paginate(Bucket=bucket):
            out.update({o["Key"]: o["ETag"] for o in page.get("Contents", [])})
        return out

    return keys
