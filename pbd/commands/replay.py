"""`pbd replay`: write or open the rerun recording of a demonstration, crowd fix or execution.

Without `--scenario` the recording comes from the `recordings` asset (`<data>/recordings/`,
indexed by `derived/recordings.parquet`). With `--scenario` the demonstration ID is recorded in
that scenario on demand (from the derived `demonstrations` and `scenarios` tables) and written
to `--save FILE`, else to `<data>/recordings/adhoc/<ID>@<SCENARIO>.rrd`.

`--spawn` starts the rerun viewer on the file; it needs a display (DISPLAY or WAYLAND_DISPLAY)
and the `rerun` executable that rerun-sdk installs. Without them it fails with a message saying
so (write the file with `--save` and open it elsewhere with `rerun FILE`).
"""

from __future__ import annotations

import argparse
import difflib
import os
import shutil
import subprocess
import sys
from pathlib import Path

from pbd_model.errors import PbdError
from pipelines.paths import resolve_data_dir

__all__ = ["NoViewer", "UnknownRecording", "register"]

_INDEX = Path("derived") / "recordings.parquet"


class UnknownRecording(PbdError):
    """An id (or scenario id) that names no recording, demonstration or scenario."""


class NoViewer(PbdError):
    """`--spawn` was asked for where no rerun viewer can open."""


def _close_matches(word: str, known: list[str], what: str) -> str:
    close = difflib.get_close_matches(word, known, n=5, cutoff=0.5)
    if close:
        return f"unknown {what} {word!r}; did you mean: {', '.join(close)}?"
    sample = ", ".join(sorted(known)[:5])
    return f"unknown {what} {word!r}; {len(known)} known" + (f", e.g. {sample}" if known else "")


def _read_table(data: Path, name: str):
    import polars as pl

    path = data / "derived" / f"{name}.parquet"
    if not path.is_file():
        raise UnknownRecording(
            f"no {name} table at {path}: materialize the asset graph first (pbd materialize --data {data})"
        )
    return pl.read_parquet(path)


def _from_index(data: Path, recording_id: str) -> tuple[Path, dict]:
    index = _read_table(data, "recordings")
    rows = index.filter(index["recording_id"] == recording_id).to_dicts()
    if not rows:
        raise UnknownRecording(_close_matches(recording_id, index["recording_id"].to_list(), "recording id"))
    row = rows[0]
    if row["status"] != "written":
        raise UnknownRecording(f"recording {recording_id!r} was not written: {row['note']}")
    path = data / row["path"]
    if not path.is_file():
        raise UnknownRecording(f"recording {recording_id!r} is indexed but its file is missing: {path}")
    return path, row


def _on_demand(
    data: Path, demo_id: str, scenario_id: str, target: Path | None, with_robot: bool
) -> tuple[Path, dict]:
    from assets.recordings import recording_file_name, scene_for
    from dashboards.recordings import write_recording

    demos = _read_table(data, "demonstrations")
    scenarios = _read_table(data, "scenarios")
    problems = []
    if demo_id not in set(demos["demo_id"].to_list()):
        problems.append(_close_matches(demo_id, demos["demo_id"].unique().to_list(), "demonstration id"))
    if scenario_id not in set(scenarios["scenario_id"].to_list()):
        problems.append(
            _close_matches(scenario_id, scenarios["scenario_id"].unique().to_list(), "scenario id")
        )
    if problems:
        raise UnknownRecording("; ".join(problems))
    scene = scene_for(demos, scenarios, demo_id, scenario_id, with_robot=with_robot)
    path = target or data / "recordings" / "adhoc" / recording_file_name(f"{demo_id}@{scenario_id}")
    write_recording(scene, path)
    row = {
        "recording_id": scene.recording_id,
        "kind": scene.kind,
        "n_steps": len(scene.steps),
        "n_unreachable": int((~scene.steps.reachable).sum()),
        "n_edits": 0,
    }
    return path, row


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


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".partial")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _run(args: argparse.Namespace) -> int:
    data = resolve_data_dir(args.data)
    save = Path(args.save) if args.save else None
    exe = _viewer() if args.spawn else None  # fail before writing anything
    if args.scenario:
        path, row = _on_demand(data, args.id, args.scenario, save, not args.no_robot)
    else:
        path, row = _from_index(data, args.id)
        if save is not None:
            _copy(path, save)
            path = save
    print(
        f"{row['kind']} {row['recording_id']}: {row['n_steps']} steps, {row['n_unreachable']} unreachable, "
        f"{row['n_edits']} edits"
    )
    print(f"recording: {path}")
    if exe is not None:
        subprocess.Popen([exe, str(path)], start_new_session=True)
        print("opened in the rerun viewer")
    elif save is None:
        print(f"open it with: rerun {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="write or open the rerun recording of a demonstration, crowd fix or execution",
        description=(
            "Example: pbd replay --data data fix-exp7-a4 --save /tmp/fix.rrd\n"
            "ID is a recording id of the `recordings` asset (a seed or fix demonstration id, an "
            'execution id; see `pbd sql "SELECT recording_id, kind FROM recordings"`). With '
            "--scenario, ID is any demonstration id, recorded on demand in that scenario. "
            "--spawn opens the rerun viewer (needs a display)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("id", metavar="ID", help="recording id (or, with --scenario, a demonstration id)")
    p.add_argument("--data", help="data directory (default $PBD_DATA, else ./data)")
    p.add_argument("--scenario", metavar="SCENARIO_ID", help="record demonstration ID in this scenario")
    p.add_argument("--save", metavar="FILE", help="write the recording to FILE (.rrd)")
    p.add_argument("--spawn", action="store_true", help="open the recording in the rerun viewer")
    p.add_argument("--no-robot", action="store_true", help="with --scenario: leave the robot model out")
    p.set_defaults(func=_run)
