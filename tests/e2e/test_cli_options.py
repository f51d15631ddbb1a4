"""Every option of every command has help that shows its default, and the shared options are
spelled once (issue 16, item 5): `--data DIR` (else $PBD_DATA, else ./data) for the data
directory and `--dataset-2014 DIR` (else $CROWD_PBD_2014) for the 2014 study, everywhere."""

from __future__ import annotations

import argparse

import pytest

from pbd.cli import build_parser
from pbd.commands._options import DATA_HELP, DATASET_2014_HELP

pytestmark = pytest.mark.e2e


def _walk(parser: argparse.ArgumentParser, path: str = "pbd"):
    """(command path, parser) of every parser and subparser, the benchmarks' included."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, f"{path} {name}")


PARSERS = list(_walk(build_parser(benchmarks=True)))
OPTIONS = [(path, a) for path, p in PARSERS for a in p._actions
           if not isinstance(a, argparse._HelpAction | argparse._SubParsersAction)
           and a.option_strings != ["--version"]]


def _label(item) -> str:
    path, action = item
    return f"{path} {'/'.join(action.option_strings) or action.dest}"


def test_the_walk_reaches_every_command() -> None:
    paths = {path for path, _ in PARSERS}
    assert {"pbd sql", "pbd reach", "pbd import crowd-pbd-2014", "pbd events append",
            "pbd bench store", "pbd study simulate", "pbd serve"} <= paths
    assert len(OPTIONS) > 60


@pytest.mark.parametrize("item", OPTIONS, ids=_label)
def test_every_option_has_help_showing_its_default(item) -> None:
    _path, action = item
    assert action.help and action.help != argparse.SUPPRESS, "no help text"
    if action.required or not action.option_strings:
        return  # a required option or a positional argument has no default to show
    text = action.help % {"default": action.default, "prog": "pbd"}
    assert "default" in text.lower(), f"help does not show the default: {text!r}"
    if action.default not in (None, False, True, argparse.SUPPRESS, []) and not action.choices:
        d = action.default
        shown = {str(d), f"{d:,}" if isinstance(d, int) else str(d),
                 f"{d:g}" if isinstance(d, float) else str(d)}
        assert any(f"default: {x}" in text or f"default {x}" in text for x in shown), \
            f"help names a default other than {d!r}: {text!r}"


def test_the_data_directory_and_the_2014_dataset_are_spelled_once() -> None:
    for path, parser in PARSERS:
        by_dest = {a.dest: a for a in parser._actions}
        data = by_dest.get("data")
        if data is not None and path != "pbd bench study":
            assert data.option_strings == ["--data"] and data.default is None, path
            assert data.help == DATA_HELP, path
        for a in parser._actions:
            words = " ".join(a.option_strings)
            if "dataset" in words or ("2014" in words and a.nargs != 0):
                assert a.option_strings == ["--dataset-2014"], (path, a.option_strings)
                assert a.help == DATASET_2014_HELP, path
