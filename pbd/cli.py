"""The `pbd` command.

Each subcommand lives in its own module under `pbd/commands/` and each benchmark under
`pbd/benchmarks/`; a module there defines `register(subparsers)` which adds its parser and sets
`func` (a callable taking the parsed args and returning an exit code). Modules are discovered,
so adding a command never edits this file.

`pbd --help` must start fast (issue 16: <= 0.5 s): a command module imports only the standard
library and light modules at its top and imports NumPy, Arrow, DuckDB, polars, Dagster and the
kinematics inside the function that runs the command; the benchmarks are registered only when
the command line names `bench`, and the version is looked up only for `--version`
(`tests/e2e/test_cli_help.py` checks what `--help` imports).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from pbd_model.errors import PbdError  # the domain's errors only: pbd_model imports lazily

__all__ = ["EXIT_BAD_INPUT", "EXIT_ENVIRONMENT", "exit_code_of", "main"]

EXIT_BAD_INPUT = 2  # exit code of every command on bad input (argparse uses it too)
EXIT_ENVIRONMENT = 1  # the environment failed: busy, damaged, read-only or full data directory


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


class _VersionAction(argparse.Action):
    """`--version`: looks the installed version up only when asked (importlib.metadata costs
    ~0.1 s that every other command would pay)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="print the installed version and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(f"{parser.prog} {_version()}\n")  # stdout, as argparse's version action
        parser.exit()


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    """Append `(default: X)` to the help of every option (of `parser` and its subparsers) whose
    help does not say its default, X taken from the option itself (`off` for a flag), so the
    shown default is the one that applies. An option whose default is None must say in its own
    words what happens without it (`tests/e2e/test_cli_options.py` checks every option)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _show_defaults(sub)
            continue
        if (not action.option_strings or action.required or not action.help
                or action.help == argparse.SUPPRESS or "default" in action.help.lower()):
            continue
        if isinstance(action, argparse._StoreTrueAction):
            action.help += " (default: off)"
        elif isinstance(action, argparse._StoreFalseAction):
            action.help += " (default: on)"
        elif action.default is not None and action.default != argparse.SUPPRESS:
            shown = ", ".join(map(str, action.default)) if isinstance(action.default, list | tuple) \
                else action.default
            action.help += f" (default: {shown})"


def build_parser(*, benchmarks: bool = True) -> argparse.ArgumentParser:
    """The whole command line. `benchmarks=False` leaves the benchmarks' own parsers out
    (`main` does when the command line does not name `bench`: they import NumPy and Pinocchio);
    `pbd bench` is listed either way."""
    parser = argparse.ArgumentParser(
        prog="pbd",
        description="crowd-pbd: programming by demonstration with crowd fixes and adaptation.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _register_package("pbd.commands", sub)
    bench = sub.add_parser(
        "bench",
        help="benchmarks of the hot paths, each against a baseline measured in the same run",
        description="Example: pbd bench reachability --robot pr2 --n 100000",
    )
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCHMARK")
    if benchmarks:
        _register_package("pbd.benchmarks", bench_sub)
    bench.set_defaults(func=lambda args: (bench.print_help(), EXIT_BAD_INPUT)[1])
    _show_defaults(parser)
    return parser


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


def exit_code_of(err: BaseException) -> int:
    """The exit code for an error a command raised: its `exit_code` (2 for bad input, the
    default of `PbdError`; 1 for the environment: busy, damaged, read-only or full store), 1 for
    any other failure of the environment (`OSError`, `MemoryError`)."""
    if isinstance(err, PbdError):
        return int(getattr(err, "exit_code", EXIT_BAD_INPUT))
    return EXIT_ENVIRONMENT


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. Every failure becomes one line on stderr and an exit code, never a
    traceback: 2 for bad input (a `PbdError`, naming the field and value), 1 for the
    environment (a busy, damaged, read-only or full data directory, an unreadable file) or an
    internal error (`PBD_DEBUG=1` shows its traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(benchmarks="bench" in argv)
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    name = f"pbd {args.command}"
    try:
        return int(func(args) or 0)
    except PbdError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return exit_code_of(err)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `pbd sql ... | head`: the reader left; not an error of ours
        # point stdout's descriptor at devnull so the interpreter's final flush does not raise
        # again (no new Python file object: nothing left unclosed)
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        return 0
    except (OSError, MemoryError) as err:
        print(f"{name}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except Exception as err:
        if os.environ.get("PBD_DEBUG"):
            raise
        print(f"{name}: internal error: {type(err).__name__}: {_one_line(err)[:500]} "
              "(set PBD_DEBUG=1 for the traceback)", file=sys.stderr)
        return EXIT_ENVIRONMENT


if __name__ == "__main__":
    sys.exit(main())
