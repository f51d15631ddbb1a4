"""Where things are on disk: the data directory and the 2014 dataset, resolved in one place."""

from __future__ import annotations

import os
from pathlib import Path

from pipelines.store.location import S3Location, parse_location

__all__ = ["DAGSTER_DIR", "REPO_ROOT", "dagster_home", "dataset_2014_dir", "resolve_data_dir"]

DAGSTER_DIR = ".dagster"  # the Dagster instance's home under the data directory

REPO_ROOT = Path(__file__).resolve().parent.parent
_DEFAULT_2014 = REPO_ROOT.parent / "shared" / "datasets" / "crowd-pbd-2014"


def resolve_data_dir(arg: str | os.PathLike[str] | S3Location | None = None) -> Path | S3Location:
    """The data directory: `--data` if given, else `$PBD_DATA`, else `./data`; an
    `s3://bucket/prefix` URL is an `S3Location` (`pipelines.store.location`; a malformed URL
    raises `ObjectStoreError`, exit 2, naming it)."""
    if isinstance(arg, S3Location):
        return arg
    value = arg or os.environ.get("PBD_DATA") or "data"
    return parse_location(value)


def dagster_home(data_dir: str | os.PathLike[str] | S3Location | None = None) -> Path:
    """The Dagster instance's home: `$DAGSTER_HOME` if set, else `<data>/.dagster` (absolute;
    for an `s3://` data directory `~/.cache/pbd/dagster/<bucket>/<prefix>`), so
    `pbd materialize` and `make ui` on the same data directory share one persistent instance."""
    env = os.environ.get("DAGSTER_HOME")
    if env:
        return Path(env)
    root = resolve_data_dir(data_dir)
    if isinstance(root, S3Location):  # Dagster's instance is local: one per URL on this machine
        return (Path.home() / ".cache" / "pbd" / "dagster" / root.bucket / root.prefix).resolve()
    return (root / DAGSTER_DIR).resolve()


def dataset_2014_dir() -> Path:
    """The 2014 study's folder: `$CROWD_PBD_2014`, default `../shared/datasets/crowd-pbd-2014`
    beside this repository (it may not exist; callers say so clearly)."""
    env = os.environ.get("CROWD_PBD_2014")
    return Path(env) if env else _DEFAULT_2014
