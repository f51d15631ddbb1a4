"""Shared fixtures: the 2014 dataset location (skipped with the reason when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.paths import dataset_2014_dir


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
