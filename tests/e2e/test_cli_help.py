"""`pbd --help` starts fast (issue 16: <= 0.5 s; it took 3.2 s and 343 MB when every command
module imported NumPy, polars, DuckDB, Dagster and Pinocchio at its top): the help of the
command line and of each command imports none of the heavy libraries. Not a timed test (a timing
on a shared machine cannot fail honestly); the imports are what made it slow."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pbd.cli import build_parser

pytestmark = pytest.mark.e2e

HEAVY = ("numpy", "scipy", "pandas", "polars", "pyarrow", "duckdb", "dagster", "pinocchio", "rerun")

_PROBE = """
import json, sys
from pbd.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
heavy = sorted({m.split(".")[0] for m in sys.modules} & set(json.loads(sys.stdin.read())))
print(json.dumps(heavy), file=sys.stderr)
"""


def _heavy_imports(*argv: str) -> list[str]:
    run = subprocess.run([sys.executable, "-c", _PROBE, *argv], input=json.dumps(HEAVY),
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(run.stderr.strip().splitlines()[-1])


def _commands() -> list[str]:
    parser = build_parser(benchmarks=False)
    sub = next(a for a in parser._actions if a.dest == "command")
    return sorted(n for n in sub.choices if n != "bench")


def test_pbd_help_imports_no_heavy_library() -> None:
    assert _heavy_imports("--help") == []


def test_pbd_version_imports_no_heavy_library() -> None:
    assert _heavy_imports("--version") == []


@pytest.mark.parametrize("command", _commands())
def test_each_command_help_imports_no_heavy_library(command: str) -> None:
    assert _heavy_imports(command, "--help") == []


def test_the_benchmarks_are_listed_under_bench_when_named() -> None:
    with_bench = build_parser(benchmarks=True)
    sub = next(a for a in with_bench._actions if a.dest == "command")
    bench = sub.choices["bench"]
    names = next(a for a in bench._actions if a.dest == "bench").choices
    assert {"reachability", "store", "study"} <= set(names)
