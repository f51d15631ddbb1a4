"""Options several commands share, spelled once: the data directory and the 2014 dataset.

Every command that reads or writes a data directory takes `--data DIR` (else `$PBD_DATA`, else
`./data`: `pipelines.paths.resolve_data_dir`); every command that reads the 2014 study takes
`--dataset-2014 DIR` (else `$CROWD_PBD_2014`, else `../shared/datasets/crowd-pbd-2014` beside
the repository: `pipelines.paths.dataset_2014_dir`). Both are resolved when the command runs,
so the help shows where the default comes from, not a path of the machine that built it.
"""

from __future__ import annotations

import argparse

__all__ = ["DATASET_2014_HELP", "DATA_HELP", "add_data_option", "add_dataset_option"]

DATA_HELP = "data directory: the event log and everything derived from it (default: $PBD_DATA, else ./data)"
DATASET_2014_HELP = (
    "the 2014 study's data folder, pr2_pbd_interaction/data of mbforbes/pr2_pbd branch da "
    "(default: $CROWD_PBD_2014, else ../shared/datasets/crowd-pbd-2014 beside the repository)"
)


def add_data_option(parser: argparse.ArgumentParser, help: str = DATA_HELP) -> None:
    """`--data DIR` (default None: resolved by `resolve_data_dir` when the command runs)."""
    parser.add_argument("--data", metavar="DIR", default=None, help=help)


def add_dataset_option(parser: argparse.ArgumentParser) -> None:
    """`--dataset-2014 DIR` (default None: resolved by `dataset_2014_dir` when the command runs)."""
    parser.add_argument("--dataset-2014", dest="dataset_2014", metavar="DIR", default=None,
                        help=DATASET_2014_HELP)
