"""Where things are on disk: the data directory and the 2014 dataset, resolved in one place."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["DAGSTER_DIR", "REPO_ROOT", "dagster_home", "dataset_2014_dir", "resolve_data_dir"]

DAGSTER_DIR = ".dagster"  # the Dagster instance's home under the data directory

REPO_ROOT = Path(__file__).resolve().parent.parent
_DEFAULT_2014 = REPO_ROOT.parent / "shared" / "datasets" / "crowd-pbd-2014"


def resolve_data_dir(arg: str | os.PathLike[str] | None = None) -> Path:
    """The data directory: `--data` if given, else `$PBD_DATA`, else `./data`."""
    if arg:
        return Path(arg)
    env = os.environ.get("PBD_DATA")
    return Path(env) if env else Path("data")


def dagster_home(data_dir: str | os.PathLike[str] | None = None) -> Path:
    """The Dagster instance's home: `$DAGSTER_HOME` if set, else `<data>/.dagster` (absolute), so
    `pbd materialize` and `make ui` on the same data directory share one persistent instance."""
    env = os.environ.get("DAGSTER_HOME")
    return Path(env) if env else (resolve_data_dir(data_dir) / DAGSTER_DIR).resolve()


def dataset_2014_dir() -> Path:
    """The 2014 study's folder: `$CROWD_PBD_2014`, default `../shared/datasets/crowd-pbd-2014`
    beside this repository (it may not exist; callers say so clearly)."""
    env = os.environ.get("CROWD_PBD_2014")
    return Path(env) if env else _DEFAULT_2014
