"""Shared fixtures: the 2014 dataset location (skipped with the reason when it is absent)."""

from __future__ import annotations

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
