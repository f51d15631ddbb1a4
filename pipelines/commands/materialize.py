"""`pbd materialize`: materialize the analysis graph in this process, with progress, and print a
summary table (asset, rows, seconds).

The run uses the Dagster instance of `$DAGSTER_HOME` when it is set (so `dagster dev` with the
same home shows the materializations), else an ephemeral one. Every action in the store is
registered as a partition and the run covers all of them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pbd_model.errors import PbdError

__all__ = ["MaterializeSummary", "materialize", "register"]


class MaterializeFailed(PbdError):
    """The Dagster run failed (the message names the failed steps and checks)."""


@dataclass(frozen=True, slots=True)
class MaterializeSummary:
    """What one run did: per asset (rows, seconds) in completion order, the failed checks, the
    total wall time [s] and where the data directory is."""

    assets: tuple[tuple[str, int, float], ...]
    checks: tuple[tuple[str, bool], ...]
    seconds: float
    data_dir: Path

    def table(self) -> str:
        w = max([len("asset"), *(len(a) for a, _, _ in self.assets)])
        lines = [f"{'asset':<{w}}  {'rows':>10}  {'seconds':>8}"]
        lines += [f"{a:<{w}}  {r:>10}  {s:>8.2f}" for a, r, s in self.assets]
        lines.append(f"{'total':<{w}}  {'':>10}  {self.seconds:>8.2f}")
        for name, ok in self.checks:
            lines.append(f"check {name}: {'passed' if ok else 'FAILED'}")
        return "\n".join(lines)


def materialize(
    data_dir: str | os.PathLike[str] | None = None,
    select: Sequence[str] | None = None,
    *,
    resources: dict | None = None,
    progress: Callable[[str, int, float], None] | None = None,
) -> MaterializeSummary:
    """Materialize `select` (asset names; default every asset) and their checks in-process.

    Args:
        data_dir: the data directory (`--data`, else `$PBD_DATA`, else `./data`).
        select: asset names; unknown names are an error naming them and the known ones. Default:
            every asset except `OPT_IN_ASSETS` (the rerun recordings: `--select recordings`).
        resources: overrides of the Definitions' resources (tests pass a stand-in robot).
        progress: called with (asset, rows, seconds) as each asset finishes.

    Raises:
        PbdError: unknown asset names; MaterializeFailed when a step fails.
    """
    import dagster as dg

    from assets._progress import listening
    from assets.defs import ACTION_PARTITIONS
    from pipelines.definitions import ASSETS, OPT_IN_ASSETS, build_definitions, run_tags_for_actions

    defs = build_definitions(data_dir)
    known = sorted(a.key.to_user_string() for a in ASSETS)
    wanted = list(select) if select else [n for n in known if n not in OPT_IN_ASSETS]
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise PbdError(f"--select: unknown assets {unknown}; known: {', '.join(known)}")
    res = {**defs.resources, **(resources or {})}
    store = res["store"]
    instance_cm = (
        dg.DagsterInstance.get() if os.environ.get("DAGSTER_HOME") else dg.DagsterInstance.ephemeral()
    )
    with instance_cm as instance:
        actions = store.action_ids()
        known_parts = set(instance.get_dynamic_partitions(ACTION_PARTITIONS.name))
        new = [a for a in actions if a not in known_parts]
        if new:
            instance.add_dynamic_partitions(ACTION_PARTITIONS.name, new)
        parts = [p for p in instance.get_dynamic_partitions(ACTION_PARTITIONS.name) if p in set(actions)]
        tags = run_tags_for_actions(parts) if parts else {}
        selection = [dg.AssetKey(n) for n in wanted]
        if not parts:
            selection = [k for k in selection if k.to_user_string() not in ("resolved_poses", "reachability")]
        done: list[tuple[str, int, float]] = []

        def on_done(asset: str, rows: int, seconds: float) -> None:
            done.append((asset, rows, seconds))
            if progress is not None:
                progress(asset, rows, seconds)

        assets_defs = list(defs.assets or [])  # the events AssetSpec and every AssetsDefinition
        t0 = time.perf_counter()
        with listening(on_done):
            result = dg.materialize(
                [*assets_defs, *defs.asset_checks],
                selection=selection,
                resources=res,
                instance=instance,
                tags=tags,
                raise_on_error=False,
                run_config={"loggers": {"console": {"config": {"log_level": "WARNING"}}}},
            )
    seconds = time.perf_counter() - t0
    checks = tuple(
        (e.asset_check_evaluation_data.check_name, bool(e.asset_check_evaluation_data.passed))
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
    )
    if not result.success:
        failed = [e.step_key for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
        msgs = [
            str(e.event_specific_data.error.message).strip()
            for e in result.all_events
            if e.event_type_value == "STEP_FAILURE" and e.event_specific_data is not None
        ]
        raise MaterializeFailed(f"materialize failed in {failed}: {' | '.join(msgs)[:2000]}")
    return MaterializeSummary(tuple(done), checks, seconds, Path(store.data_dir))


def _run(args: argparse.Namespace) -> int:
    def show(asset: str, rows: int, seconds: float) -> None:
        print(f"  done {asset:<26} {rows:>10} rows {seconds:>7.2f} s", file=sys.stderr, flush=True)

    print("materializing the analysis graph ...", file=sys.stderr, flush=True)
    summary = materialize(args.data, args.select or None, progress=show)
    print(summary.table())
    print(f"derived tables: {summary.data_dir / 'derived'}")
    report = summary.data_dir / "reports" / "index.html"
    if report.exists():
        print(f"report: {report}")
    return 0 if all(ok for _, ok in summary.checks) else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "materialize",
        help="materialize the analysis graph in-process and print rows and seconds per asset",
        description="Example: pbd materialize --data data --select reachability generalization_curve",
    )
    p.add_argument("--data", help="data directory (default $PBD_DATA, else ./data)")
    p.add_argument("--select", nargs="+", metavar="ASSET", help="asset names (default: every asset)")
    p.set_defaults(func=_run)
