"""`pbd study simulate|validate-crowd`: simulated studies, and how well the simulated crowd fits.

`pbd study simulate [--data DIR] [--study crowd|pbda|both] [--workers 31] [--seed 0]
[--incremental]` writes a complete simulated study through the store (`StudyDefined` with
`simulated = true`); the asset graph then derives every figure from it. The crowd study uses the
2014 seeds and a crowd fitted to experiment4..19 when the 2014 dataset is present
(`$CROWD_PBD_2014`, `--dataset-2014`), else the built-in PR2 seeds and the default parameters
(`--builtin-seeds` forces that). `--study pbda|both` also runs the PbD+A study of
`pipelines.simulate.pbda` (the robot side's scripted users).

`pbd study validate-crowd [--test-sets 100] [--seed 0] [--json]` prints the fitted parameters
and the validation table on held-out workers experiment20..34.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pbd.commands._options import add_data_option, add_dataset_option
from pbd_model.errors import ValidationError
from pipelines.paths import dataset_2014_dir, resolve_data_dir

__all__ = ["register", "run_simulate", "run_validate"]


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 0") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 0")
    return v


def _dataset(args: argparse.Namespace) -> Path | None:
    if getattr(args, "builtin_seeds", False):
        return None
    root = Path(args.dataset_2014) if args.dataset_2014 else dataset_2014_dir()
    if args.dataset_2014 and not root.is_dir():
        raise ValidationError(f"--dataset-2014={root}: not a folder")
    return root if root.is_dir() else None


def run_simulate(args: argparse.Namespace) -> int:
    from pipelines.simulate.crowd_study import CrowdStudyConfig, simulate_crowd_study
    from pipelines.store.opening import open_store

    data = resolve_data_dir(args.data)
    t0 = time.perf_counter()

    from pbd.progress import bar

    stage = bar(desc="simulate", unit="stage")

    def say(line: str) -> None:  # a bar on a terminal; quiet in a log or a pipe
        stage.update(1)
        stage.set_postfix_str(f"{time.perf_counter() - t0:7.1f} s {line}"[:120])

    lines = []
    with open_store(data) as store:
        if args.study in ("crowd", "both"):
            root = _dataset(args)
            cfg = CrowdStudyConfig(
                workers=args.workers, seed=args.seed, incremental=args.incremental, data_2014=root
            )
            rep = simulate_crowd_study(store, cfg, progress=say)
            lines += [
                f"simulated crowd study {rep.study_id} into {data}: {rep.events} events "
                f"({rep.workers} workers, {rep.fixes} fixes, {rep.executions} simulated executions)",
                f"seeds: {'crowd-pbd-2014' if root else 'built-in PR2 seeds'}; parameters: "
                f"{rep.parameters.fitted_on if rep.parameters else '?'}",
                "seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in rep.seconds.items()),
            ]
            for action, cov in sorted(rep.coverage.items()):
                inc, bat = cov["incremental"], cov["batch"]
                level = 0.9 * max(bat[-1], 1e-9)
                q_inc = next((i for i, c in enumerate(inc) if c >= level), None)
                q_bat = next((i for i, c in enumerate(bat) if c >= level), None)
                lines.append(
                    f"action {action}: coverage of the query pool after {len(inc) - 1} queries: incremental "
                    f"{inc[-1]:.3f}, batch {bat[-1]:.3f}; queries to reach {level:.3f} "
                    "(90% of the batch's final): "
                    f"incremental {q_inc}, batch {q_bat}"
                )
        if args.study in ("pbda", "both"):
            try:
                from pipelines.simulate import pbda
            except ImportError as err:
                raise ValidationError(
                    f"--study {args.study}: the PbD+A simulation is not available ({err})"
                ) from err
            runner = getattr(pbda, "simulate_pbda_study", None)
            if runner is None:
                raise ValidationError("--study pbda: pipelines.simulate.pbda has no simulate_pbda_study")
            result = runner(store, seed=args.seed)
            lines.append(f"simulated PbD+A study: {result}")
    stage.close()
    print("\n".join(lines))
    return 0


def run_validate(args: argparse.Namespace) -> int:
    from pipelines.simulate.validation import crowd_validation

    root = Path(args.dataset_2014) if args.dataset_2014 else dataset_2014_dir()
    if not root.is_dir():
        raise ValidationError(f"2014 dataset={root}: not a folder (set $CROWD_PBD_2014 or --dataset-2014)")
    if args.test_sets > 100:
        raise ValidationError(f"--test-sets={args.test_sets}: the data has 100 test sets")
    v = crowd_validation(root, seed=args.seed, test_sets=args.test_sets)
    if args.json:
        print(
            json.dumps(
                {
                    "parameters": v.fit.parameters.as_record(),
                    "fit": {
                        "fixes": v.fit.n_fixes,
                        "workers": v.fit.n_workers,
                        "timed_tasks": v.fit.n_timed_tasks,
                        "time_r2": v.fit.time_r2,
                    },
                    "validation": [r.as_record() for r in v.rows],
                }
            )
        )
        return 0
    print(
        f"fit: {v.fit.parameters.fitted_on}: {v.fit.n_fixes} fixes of {v.fit.n_workers} workers, "
        f"{v.fit.n_timed_tasks} timed tasks (time model R^2 {v.fit.time_r2:.2f})"
    )
    for r in v.fit.summary_rows():
        print(f"  {r['group']:<11} {r['parameter']:<22} {r['value']}")
    from pbd_model.crowd.validation import judge

    print(f"validation on experiment20..34 ({v.test_sets} test sets), observed vs simulated:")
    print(
        f"  {'quantity':<34} {'act':>3} {'n_obs':>5} {'n_sim':>5} {'observed':>9} {'simulated':>9}  "
        f"{'distance':<32} {'threshold':>9}  verdict"
    )
    judged = [(r, *judge(r)) for r in v.rows]
    for r, limit, ok, _why in judged:
        print(
            f"  {r.quantity:<34} {r.action:>3} {r.n_observed:>5} {r.n_simulated:>5} {r.observed:>9.3f} "
            f"{r.simulated:>9.3f}  {f'{r.distance} = {r.value:.3f}':<32} {limit:>9.3f}  "
            f"{'within' if ok else 'OUTSIDE'}"
        )
    print("act: the 2014 action (0 = all); observed: held-out workers 20..34; simulated: the crowd "
          "fitted to workers 4..19, one simulated worker per held-out worker in the same scenarios; "
          "observed/simulated are medians for KS rows, means otherwise.")
    for name, why in sorted({r.distance.split(" [")[0]: w for r, _l, _o, w in judged}.items()):
        print(f"  {name}: {why}")
    failed = [r for r, _l, ok, _w in judged if not ok]
    verdict = (
        f"verdict: the simulated crowd fits: all {len(judged)} rows within their thresholds"
        if not failed
        else f"verdict: the simulated crowd differs on {len(failed)} of {len(judged)} rows: "
        + "; ".join(f"{r.quantity} (action {r.action})" for r in failed)
    )
    print(verdict)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    study = subparsers.add_parser(
        "study",
        help="simulated studies and the simulated crowd's fit",
        description="Example: pbd study simulate --data data --study crowd --workers 31 --seed 0",
    )
    sub = study.add_subparsers(dest="study_command", metavar="SUBCOMMAND")
    sim = sub.add_parser(
        "simulate",
        help="write a complete simulated study (StudyDefined simulated=true) into the store",
        description="Example: pbd study simulate --data data --study crowd --workers 31 --seed 0 "
        "--incremental",
    )
    add_data_option(sim)
    sim.add_argument("--study", choices=("crowd", "pbda", "both"), default="crowd",
                     help="which study: the crowd-fixes study, the PbD+A (adaptation) study, or both")
    sim.add_argument("--workers", type=_positive, default=31, help="simulated crowd workers (default 31)")
    sim.add_argument("--seed", type=_seed, default=0, help="random seed: the same seed gives the same study")
    sim.add_argument(
        "--incremental",
        action="store_true",
        help="choose queries incrementally in rounds (default: the paper's balanced batch)",
    )
    add_dataset_option(sim)
    sim.add_argument(
        "--builtin-seeds",
        action="store_true",
        help="use the built-in PR2 seeds and default parameters even when the 2014 data is present",
    )
    sim.set_defaults(func=run_simulate)
    val = sub.add_parser(
        "validate-crowd",
        help="fit the crowd to experiment4..19 and compare with experiment20..34",
        description="Example: pbd study validate-crowd --test-sets 100 --seed 0",
    )
    add_dataset_option(val)
    val.add_argument("--test-sets", type=_positive, default=100, help="gentest folders used (default 100)")
    val.add_argument("--seed", type=_seed, default=0,
                     help="random seed of the simulated crowd: the same seed gives the same table")
    val.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    val.set_defaults(func=run_validate)
    study.set_defaults(func=lambda args: (study.print_help(), 2)[1])
