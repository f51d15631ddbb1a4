"""`pbd import crowd-pbd-2014 [--data DIR] [--skip-bad] PATH`: the 2014 study into the event log.

Verifies the copy against the published files' sha256 (`crowd2014/dataset.sha256`: each
differing, missing or extra file is reported; `--require-checksums` refuses a modified copy),
then reads and checks every file of the study (`pipelines.importers.crowd2014.build_import`),
then appends all its events as one atomic batch: a strict import writes everything or nothing,
and importing twice adds nothing (the event ids derive from the source paths). Progress goes to
stderr; the closing report (events per type, workers, fixes, scenarios, what was skipped or not
imported and why) to stdout. docs/crowd2014.md describes the mapping from files to events.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pbd.cli import EXIT_BAD_INPUT
from pbd.commands._options import add_data_option, add_dataset_option
from pipelines.paths import dataset_2014_dir, resolve_data_dir

if TYPE_CHECKING:  # the importer and the store are imported where used: `pbd --help` stays fast
    from pipelines.importers.crowd2014.importer import ImportPlan
    from pipelines.store.location import S3Location

__all__ = ["register", "run_crowd2014"]

_MAX_NOTES = 12


def _pr2_fk():
    """FK of the PR2 arms with the torso fitted to the 2014 data (robots/calibration.py)."""
    from robots.kinematics import fk, load_robot

    robot = load_robot("pr2")
    return lambda arm, q: fk(robot.arm(arm), q)


def _edits_line(plan: ImportPlan, counts: dict[str, int]) -> str:
    moves = len(plan.move_shifts_m)
    if not moves:
        return "derived edits: no step moved"
    import numpy as np

    shift, turn = np.median(plan.move_shifts_m), np.median(plan.move_turns_rad)
    return (f"derived edits: {moves} steps moved (median {shift:.3f} m, {turn:.3f} rad; "
            f"max {max(plan.move_shifts_m):.3f} m), "
            f"{counts.get('StepFrameChanged', 0)} frame changes")


def _report(plan: ImportPlan, result, data: Path | S3Location, root: Path, seconds: float) -> str:
    counts = plan.counts_by_type()
    width = max(len(name) for name in counts)
    new = result.appended
    present = len(result.duplicates)
    span = f" (seq {result.first_seq}..{result.last_seq})" if new else ""
    lines = [
        f"imported crowd-pbd-2014 from {root} into {data}: {new} new events{span}, "
        f"{present} already present",
        "events per type:",
        *(f"  {name:<{width}} {n:>6}" for name, n in counts.items()),
        f"  {'total':<{width}} {sum(counts.values()):>6}",
        f"seeds: {plan.seeds}   workers: {plan.workers}   fixes: {plan.fixes}",
        f"scenarios: {plan.query_scenarios} query, {plan.test_scenarios} test",
        f"success tests: {plan.executions} physical executions",
        _edits_line(plan, counts),
        "seed landmarks at demonstration time (recovered from the joint angles; the bags' "
        "stored poses are off by):",
        *(f"  seed {seed} {lm.name}: {lm.offset_m * 1000:5.0f} mm, {lm.offset_rad:.3f} rad "
          f"(from {lm.n_states} steps, spread {lm.spread_m * 1000:.2f} mm)"
          for seed, lm in plan.landmarks),
        "not imported:",
        *(f"  {folder}: {why}" for folder, why in plan.not_imported),
    ]
    lines.append(f"skipped: {len(plan.skipped)}" + ("" if plan.skipped else " (none)"))
    lines += [f"  {s.path}: {s.reason}" for s in plan.skipped]
    if plan.notes:
        lines.append(f"notes: {len(plan.notes)}")
        lines += [f"  {note}" for note in plan.notes[:_MAX_NOTES]]
        if len(plan.notes) > _MAX_NOTES:
            lines.append(f"  ... and {len(plan.notes) - _MAX_NOTES} more")
    lines.append(f"time: {seconds:.1f} s")
    return "\n".join(lines)


_MARKER = Path("seed") / "1" / "Action1.bag"  # the first seed: in every copy of the study


def _is_study_folder(folder: Path) -> bool:
    """The 2014 study's data folder holds `seed/` or a worker's `experiment<N>/` (a partial copy
    is the study's folder too: its missing files are reported file by file)."""
    from pipelines.importers.crowd2014.layout import WORKER_EXPERIMENTS

    return (folder / "seed").is_dir() or any(
        (folder / f"experiment{n}").is_dir() for n in WORKER_EXPERIMENTS)


def _below(folder: Path, depth: int = 3) -> Path | None:
    """A study folder below `folder` (its parent, or a clone of the repository), if any."""
    try:
        children = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    except OSError:
        return None
    for child in children:
        if (child / _MARKER).is_file():
            return child
    if depth > 1:
        for child in children:
            found = _below(child, depth - 1)
            if found is not None:
                return found
    return None


def wrong_folder(folder: Path) -> str | None:
    """Why `folder` is not the 2014 study's data folder (what was expected, what is there, and
    where the study is if it is near), or None when it is the study's folder."""
    if _is_study_folder(folder):
        return None
    try:
        entries = sorted(folder.iterdir())
    except OSError as err:
        return f"{folder} cannot be read ({err.strerror})"
    dirs = [p.name + "/" for p in entries if p.is_dir()]
    files = [p.name for p in entries if not p.is_dir()]
    shown = ", ".join((dirs + files)[:8]) + (", ..." if len(entries) > 8 else "")
    found = (f"found {len(dirs)} folder(s) and {len(files)} file(s)"
             + (f": {shown}" if entries else " (it is empty)"))
    lines = [
        f"{folder} is not the 2014 study's data folder: expected seed/1/Action1..3.bag and the "
        "workers' folders experiment4..34/ (the folder pr2_pbd_interaction/data of "
        f"github.com/mbforbes/pr2_pbd, branch da); {found}"]
    for up in (folder.parent, folder.parent.parent):
        if up != folder and _is_study_folder(up):
            lines.append(f"it is a folder inside the study's data folder: did you mean {up}?")
            break
    else:
        below = _below(folder)
        if below is not None:
            lines.append(f"the study's data folder is below it: did you mean {below}?")
    lines.append("nothing was written")
    return "\n  ".join(lines)


def run_crowd2014(args: argparse.Namespace) -> int:
    """The command's body (also used by tests)."""
    from pipelines.importers.crowd2014.checksums import verify_checksums
    from pipelines.importers.crowd2014.importer import StudyImportError, build_import
    from pipelines.store.location import S3Location
    from pipelines.store.opening import open_store

    start = time.perf_counter()
    if args.path and args.dataset_2014 and Path(args.path) != Path(args.dataset_2014):
        print(f"pbd import: error: PATH {args.path} and --dataset-2014 {args.dataset_2014} name "
              "two folders; give one", file=sys.stderr)
        return EXIT_BAD_INPUT
    root = Path(args.path or args.dataset_2014 or dataset_2014_dir())
    data = resolve_data_dir(args.data)

    from pbd.progress import bar

    stage = bar(desc="import", unit="stage")

    def progress(line: str) -> None:  # a bar on a terminal; quiet in a log or a pipe
        stage.update(1)
        stage.set_postfix_str(f"{time.perf_counter() - start:5.1f} s {line}"[:120])

    if not root.is_dir():
        print(f"pbd import: error: {root} is not a folder (the study's data folder)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(data, S3Location):  # an unusable bucket fails now, not after the long read
        with open_store(data) as store:
            store.check_writable()
    why = wrong_folder(root)
    if why is not None:
        print(f"pbd import: error: {why}", file=sys.stderr)
        return EXIT_BAD_INPUT
    checks = verify_checksums(root)
    progress(checks.lines(1)[0])
    if not checks.ok:
        for line in checks.lines()[1:]:
            print(f"pbd import: warning: {line.strip()}", file=sys.stderr)
        if args.require_checksums:
            print(f"pbd import: error: {root} is not the published dataset (--require-checksums); "
                  "nothing was written", file=sys.stderr)
            return EXIT_BAD_INPUT
    try:
        plan = build_import(root, _pr2_fk(), skip_bad=args.skip_bad, progress=progress)
    except StudyImportError as err:
        print(f"pbd import: error: {len(err.problems)} bad file(s) in {root}; nothing was "
              "written (use --skip-bad to import the rest):", file=sys.stderr)
        for path, message, _ in err.problems:
            print(f"  {path}: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    progress(f"appending {len(plan.envelopes)} events to {data} as one batch")
    with open_store(data) as store:
        result = store.append(plan.envelopes)
    progress("committed" if result.appended else "nothing new to commit")
    from assets.partitions import sync_partitions  # new actions become Dagster partitions now

    sync_partitions(data)
    stage.close()
    print("\n".join(checks.lines()))
    print(_report(plan, result, data, root, time.perf_counter() - start))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import",
        help="import a study's raw data into the event log",
        description="Example: pbd import crowd-pbd-2014 --data data "
                    "../shared/datasets/crowd-pbd-2014",
    )
    sources = parser.add_subparsers(dest="source", metavar="SOURCE")
    crowd = sources.add_parser(
        "crowd-pbd-2014",
        help="the 2014 crowd-fixes study (mbforbes/pr2_pbd, branch da)",
        description="Example: pbd import crowd-pbd-2014 --data data "
                    "../shared/datasets/crowd-pbd-2014  (PATH or --dataset-2014: the folder "
                    "pr2_pbd_interaction/data of github.com/mbforbes/pr2_pbd, branch da; "
                    "default $CROWD_PBD_2014)",
    )
    crowd.add_argument("path", metavar="PATH", nargs="?", default=None,
                       help="the study's data folder, as --dataset-2014 (default: --dataset-2014)")
    add_dataset_option(crowd)
    add_data_option(crowd)
    crowd.add_argument("--skip-bad", action="store_true",
                       help="leave bad files out (listed in the report) instead of failing")
    crowd.add_argument("--require-checksums", action="store_true",
                       help="refuse a copy whose files differ from the published dataset's "
                            "sha256 (default: report each difference and import)")
    crowd.set_defaults(func=run_crowd2014)

    def _no_source(args: argparse.Namespace) -> int:
        parser.print_help()
        return EXIT_BAD_INPUT

    parser.set_defaults(func=_no_source)
