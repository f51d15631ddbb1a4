"""`pbd replay`: write or open the rerun recording of a demonstration, crowd fix or execution.

The recording is built on demand from the event log (`assets.recordings_build.replay_from_events`:
the events of that demonstration and its ancestors, folded as the `demonstrations` asset does;
no materialized table is needed) and written to `<data>/recordings/<ID>.rrd` (the file the
`recordings` asset writes, "/" in an id as folders), or to `--save FILE`. With `--scenario` the
demonstration is recorded in that scenario instead (`<data>/recordings/adhoc/<ID>@<SCENARIO>.rrd`);
a scenario of another action than the demonstration's is allowed, with a warning.

`--spawn` starts the rerun viewer on the file; it needs a display (DISPLAY or WAYLAND_DISPLAY)
and the `rerun` executable that rerun-sdk installs. Without them it fails with a message saying
so (write the file with `--save` and open it elsewhere with `rerun FILE`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from pbd.commands._options import add_data_option
from pbd_model.errors import PbdError

__all__ = ["NoViewer", "register"]

EXAMPLE_FIX = "experiment7/Action4"  # a crowd fix of the 2014 study (seed 1, worker 7)


class NoViewer(PbdError):
    """`--spawn` was asked for where no rerun viewer can open."""


def _viewer() -> str:
    """The rerun executable, or NoViewer saying why the viewer cannot open here."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).is_file():
        raise NoViewer("cannot open the rerun viewer: no `rerun` executable (it comes with rerun-sdk)")
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise NoViewer(
            "cannot open the rerun viewer: no display (DISPLAY and WAYLAND_DISPLAY are unset); "
            "write the file with --save FILE and open it where there is a display: rerun FILE"
        )
    return exe


def _run(args: argparse.Namespace) -> int:
    from assets.recordings_build import replay_from_events
    from pipelines.event_frames import EventLogReader
    from pipelines.paths import resolve_data_dir
    from pipelines.store.location import S3Location

    data = resolve_data_dir(args.data)
    save = Path(args.save) if args.save else None
    exe = _viewer() if args.spawn else None  # fail before writing anything
    if exe is not None and save is None and isinstance(data, S3Location):
        raise NoViewer(f"--spawn: the recording would be an object under {data.url}, which the "
                       "rerun viewer cannot open; write a local file with --save FILE")
    with EventLogReader(data) as store:
        row = replay_from_events(
            store, args.id, scenario_id=args.scenario, target=save, with_robot=not args.no_robot
        )
    for message in row["warnings"]:
        print(f"pbd replay: warning: {message}", file=sys.stderr)
    path = row["path"]  # a local file, or `s3://...` (an object-store data directory)
    print(
        f"{row['kind']} {row['recording_id']}: {row['n_steps']} steps, {row['n_unreachable']} unreachable, "
        f"{row['n_edits']} edits"
    )
    print(f"recording: {path} ({(row['bytes'] or 0) / 1e3:.0f} kB)")
    if exe is not None:
        subprocess.Popen([exe, path], start_new_session=True)
        print("opened in the rerun viewer")
    elif path.startswith("s3://"):
        print(f"open it with: aws s3 cp {path} rec.rrd && rerun rec.rrd")
    else:
        print(f"open it with: rerun {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="write or open the rerun recording of a demonstration, crowd fix or execution",
        description=(
            f"Example: pbd replay --data data {EXAMPLE_FIX} --save /tmp/fix.rrd\n"
            "         pbd replay --data data seed/1/Action1 --scenario test/gentest_1/test1\n"
            "ID is a demonstration id (a seed, a crowd fix, an adaptation) or an execution id "
            "from the event log (`pbd sql \"SELECT demo_id, provider FROM demonstration_started\"`); "
            "the recording is built from the events in a few seconds, no `pbd materialize` needed. "
            "A fix shows its edit timeline; --scenario records ID in another scenario. "
            "--spawn opens the rerun viewer (needs a display)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("id", metavar="ID", help="demonstration id or execution id")
    add_data_option(p)
    p.add_argument(
        "--scenario", metavar="SCENARIO_ID", help="record ID in this scenario (default: its own)"
    )
    p.add_argument(
        "--save",
        metavar="FILE",
        help="write the recording to FILE (.rrd) (default: <data>/recordings/<ID>.rrd)",
    )
    p.add_argument("--spawn", action="store_true", help="open the file in the rerun viewer (default: off)")
    p.add_argument("--no-robot", action="store_true", help="leave the robot model out (default: drawn)")
    p.set_defaults(func=_run)
