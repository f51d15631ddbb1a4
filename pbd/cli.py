"""The `pbd` command.

Each subcommand lives in its own module under `pbd/commands/` and each benchmark under
`pbd/benchmarks/`; a module there defines `register(subparsers)` which adds its parser and sets
`func` (a callable taking the parsed args and returning an exit code). Modules are discovered,
so adding a command never edits this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from pbd_model.errors import PbdError

__all__ = ["EXIT_BAD_INPUT", "main"]

EXIT_BAD_INPUT = 2  # exit code of every command on bad input (argparse uses it too)


def _register_package(package_name: str, subparsers: argparse._SubParsersAction) -> None:
    package = importlib.import_module(package_name)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{package_name}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(subparsers)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("crowd-pbd")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pbd",
        description="crowd-pbd: programming by demonstration with crowd fixes and adaptation.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _register_package("pbd.commands", sub)
    bench = sub.add_parser(
        "bench",
        help="benchmarks of the hot paths, each against a baseline measured in the same run",
        description="Example: pbd bench reachability --robot pr2 --n 100000",
    )
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCHMARK")
    _register_package("pbd.benchmarks", bench_sub)
    bench.set_defaults(func=lambda args: (bench.print_help(), EXIT_BAD_INPUT)[1])
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return int(func(args) or 0)
    except PbdError as err:
        print(f"pbd {args.command}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (`pbd events log | head`): stop quietly; point stdout at devnull
        # so the interpreter's final flush does not raise again.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
