"""`pbd materialize`: materialize the analysis graph in this process, with progress, and print a
summary table (asset, rows, seconds).

The run uses the persistent Dagster instance of the data directory (`$DAGSTER_HOME`, default
`<data>/.dagster`, the one `make ui` opens), so the UI shows what the command materialized.
Every action in the store is registered as a partition and the run covers all of them.
`--select` takes Dagster's selection syntax (`reachability+`, `+coverage`, `group:analyses`),
several values or comma-separated ones OR-ed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pbd.commands._options import add_data_option
from pbd_model.errors import PbdError
from pipelines.paths import resolve_data_dir
from pipelines.store.location import S3Location, polars_source

__all__ = ["MaterializeSummary", "key_figures", "materialize", "recording_lines", "register", "run_analyses"]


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
    data_dir: str | os.PathLike[str] | S3Location | None = None,
    select: Sequence[str] | None = None,
    *,
    resources: dict | None = None,
    progress: Callable[[str, int, float], None] | None = None,
    on_tick: Callable[[str, int, str], None] | None = None,
) -> MaterializeSummary:
    """Materialize `select` (asset names; default every asset) and their checks in-process.

    Args:
        data_dir: the data directory (`--data`, else `$PBD_DATA`, else `./data`).
        select: Dagster selections (asset names, `name+` downstream, `+name` upstream, ...);
            one that matches nothing is an error naming it and the known assets. Default: every
            asset the `materialize_everything` job runs, the rerun recordings included.
        resources: overrides of the Definitions' resources (tests pass a stand-in robot).
        progress: called with (asset, rows, seconds) as each asset finishes.
        on_tick: called with (asset, units done, unit) during a long asset (reachability pairs).

    Raises:
        PbdError: unknown asset names; MaterializeFailed when a step fails.
    """
    import dagster as dg

    from assets.definitions import (
        build_definitions,
        instance_for,
        register_partitions,
        resolve_selection,
        run_tags_for_actions,
    )
    from assets.defs import ACTION_PARTITIONS_NAME
    from assets.memory import frozen_heap
    from assets.progress import listening

    defs = build_definitions(data_dir)
    known = sorted(k.to_user_string() for k in defs.resolve_asset_graph().get_all_asset_keys())
    wanted = resolve_selection(defs, select) if select else [n for n in known if n != "events"]
    res = {**(defs.resources or {}), **(resources or {})}
    store = res["store"]
    with instance_for(store.data_dir) as instance:
        actions = store.action_ids()
        register_partitions(instance, actions)
        parts = [p for p in instance.get_dynamic_partitions(ACTION_PARTITIONS_NAME) if p in set(actions)]
        tags = run_tags_for_actions(parts) if parts else {}
        selection = [dg.AssetKey(n) for n in wanted]
        if not parts:
            selection = [k for k in selection if k.to_user_string() not in
                         ("reachability", "step_reachability")]
        done: list[tuple[str, int, float]] = []

        def on_done(asset: str, rows: int, seconds: float) -> None:
            done.append((asset, rows, seconds))
            if progress is not None:
                progress(asset, rows, seconds)

        # the events AssetSpec and every AssetsDefinition (the project defines no other kind)
        assets_defs = [a for a in defs.assets or [] if isinstance(a, dg.AssetsDefinition | dg.AssetSpec)]
        t0 = time.perf_counter()
        with listening(on_done, on_tick), frozen_heap():
            result = dg.materialize(
                [*assets_defs, *(defs.asset_checks or ())],
                # the event log's own check runs with every run (its asset is not materialized)
                selection=dg.AssetSelection.assets(*selection)
                | dg.AssetSelection.checks_for_assets(dg.AssetKey("events")),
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
            str(error.message).strip()
            for e in result.all_events
            if e.event_type_value == "STEP_FAILURE"
            and (error := getattr(e.event_specific_data, "error", None)) is not None
        ]
        raise MaterializeFailed(f"materialize failed in {failed}: {' | '.join(msgs)[:2000]}")
    return MaterializeSummary(tuple(done), checks, seconds, store.root)  # a folder or an S3Location


def _run(args: argparse.Namespace) -> int:
    from pbd.progress import bar

    with bar(desc="materialize", unit="asset") as assets_bar:
        rates: dict[str, tuple[int, float]] = {}

        def show(asset: str, rows: int, seconds: float) -> None:
            assets_bar.update(1)
            assets_bar.set_postfix_str(f"done {asset} ({rows} rows, {seconds:.1f} s)")

        def on_tick(asset: str, done: int, unit: str) -> None:
            n, t0 = rates.get(asset, (0, time.perf_counter()))
            n += done
            rates[asset] = (n, t0)
            rate = n / max(time.perf_counter() - t0, 1e-9)
            assets_bar.set_postfix_str(f"{asset}: {n:,} {unit} ({rate:,.0f} {unit}/s)")

        summary = materialize(args.data, args.select or None, progress=show, on_tick=on_tick)
    print(summary.table())
    print(f"derived tables: {summary.data_dir / 'derived'}")
    report = summary.data_dir / "reports" / "index.html"
    if report.exists():
        print(f"report: {report}")
    for line in recording_lines(summary.data_dir):
        print(line)
    for line in key_figures(summary.data_dir):
        print(f"  {line}")
    return 0 if all(ok for _, ok in summary.checks) else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "materialize",
        help="materialize the analysis graph in-process and print rows and seconds per asset",
        description="Example: pbd materialize --data data --select reachability+,recordings",
    )
    add_data_option(p)
    p.add_argument(
        "--select",
        nargs="+",
        metavar="SELECTION",
        help="assets in Dagster's selection syntax, e.g. reachability+ (it and what depends on it), "
        "+coverage, a,b (default: every asset of the Dagster job materialize_everything, the "
        "rerun recordings included)",
    )
    p.set_defaults(func=_run)


def _simulated_studies(data_dir: Path | S3Location) -> set[str]:
    """Ids of the studies whose `StudyDefined` says simulated (read from the event files)."""
    import polars as pl

    if isinstance(data_dir, S3Location):  # the committed objects, through the log
        from pipelines.store.opening import open_store

        studies = pl.from_arrow(open_store(data_dir).read_table("StudyDefined"))
        assert isinstance(studies, pl.DataFrame)  # (a Table gives a DataFrame)
        return set(studies.filter(pl.col("simulated"))["study_id"].to_list())

    files = sorted((data_dir / "events" / "event_type=StudyDefined").glob("*.parquet"))
    if not files:
        return set()
    studies = pl.concat([pl.read_parquet(f, columns=["study_id", "simulated"]) for f in files])
    return set(studies.filter(pl.col("simulated"))["study_id"].to_list())


def key_figures(data_dir: str | os.PathLike[str] | S3Location) -> list[str]:
    """One line per headline number of the derived tables (for `pbd demo` and the CLI summary)."""
    import polars as pl

    from pbd_model.events.words import Purpose

    root = resolve_data_dir(data_dir) / "derived"  # a folder or an s3:// S3Location

    def table(name: str) -> pl.DataFrame:
        p = root / f"{name}.parquet"
        source, opts = polars_source(p)
        return pl.read_parquet(source, **opts) if p.is_file() else pl.DataFrame()

    simulated = _simulated_studies(resolve_data_dir(data_dir))

    def tag(action_id: str) -> str:
        """The action id, marked SIMULATED when its study is (ids are `<study>/<action>`)."""
        return f"SIMULATED {action_id}" if action_id.rsplit("/", 1)[0] in simulated else action_id

    pooled_tag = "SIMULATED (pooled) " if simulated else ""  # figures pooled over every study
    lines: list[str] = []
    if simulated:
        lines.append(f"SIMULATED studies (numbers below marked so): {', '.join(sorted(simulated))}")
    reach = table("reachability")
    if reach.height:
        pairs = reach.filter(pl.col("purpose") == Purpose.TEST)
        lines.append(
            f"reachability: {reach.height} (demonstration, scenario) pairs, {pairs.height} on test scenarios"
        )
        own = reach.filter((pl.col("purpose") == Purpose.QUERY) & ~pl.col("is_seed"))
        if own.height:
            lines.append(
                f"fixes reachable in the query scenario they were made in: {int(own['reachable'].sum())} "
                f"of {own.height}"
            )
    def default_protocol(frame: pl.DataFrame) -> pl.DataFrame:
        """Each action's rows of its default protocol: the 2014 one where computed, else ours."""
        if "protocol" not in frame.columns:
            return frame.with_columns(protocol=pl.lit("ours"))
        first = pl.when(pl.col("protocol") == "study_2014").then(0).otherwise(1)
        return frame.filter(first == first.min().over("action_id"))

    group = {"study_2014": "stratum", "ours": "difficulty"}
    cov = table("coverage")
    if cov.height:
        big = default_protocol(cov).filter(pl.col("scenarios") >= 10)  # a handful of tests says little
        top = big.filter(pl.col("difficulty") == pl.col("difficulty").max().over("action_id"))
        for a, p, d, s in top.sort("action_id").select(
            "action_id", "protocol", "difficulty", "covered_share"
        ).iter_rows():
            lines.append(
                f"coverage (Fig. 5, {p}): {tag(a)} at {group.get(p, p)} {d}: {100 * s:.0f} % of test "
                "scenarios reachable"
            )
    curve = table("generalization_curve")
    if curve.height:
        hit = (
            default_protocol(curve)
            .filter((pl.col("difficulty") == 1) & (pl.col("mean") >= 0.95))
            .group_by("action_id", "protocol")
            .agg(pl.col("n").min())
        )
        for a, p, n in hit.sort("action_id").iter_rows():
            lines.append(
                f"generalization (Fig. 4, {p}): {tag(a)}: {n} crowd demos reach 95 % of "
                f"{group.get(p, p)}-1 tests"
            )
    fits = table("learning_effect")
    pooled = (
        fits.filter((pl.col("scope") == "all") & (pl.col("measure") == "seconds_per_marker"))
        if fits.height
        else fits
    )
    if pooled.height:
        r = pooled.row(0, named=True)
        lines.append(
            f"{pooled_tag}learning effect (Fig. 8): T = {r['a']:.0f} s * n^-{r['b']:.2f} per marker, "
            f"b in [{r['b_low']:.2f}, {r['b_high']:.2f}]"
        )
    effort = table("adaptation_effort")
    if effort.height and effort["system"].drop_nulls().len():
        lines.append(f"{pooled_tag}Table I: {effort['system'].drop_nulls().len()} PbD+A study sessions")
    return lines


def recording_lines(data_dir: str | os.PathLike[str] | S3Location,
                    kinds: tuple[str, ...] = ("seed",)) -> list[str]:
    """Where the recordings of `kinds` are and how to open them (from `derived/recordings.parquet`)."""
    import polars as pl

    root = resolve_data_dir(data_dir)  # a folder or an s3:// S3Location
    path = root / "derived" / "recordings.parquet"
    if not path.is_file():
        return []
    source, opts = polars_source(path)
    index = pl.read_parquet(source, **opts)
    written = index.filter(pl.col("status") == "written")
    shown = written.filter(pl.col("kind").is_in(list(kinds))).sort("recording_id")
    mb = float(written["bytes"].sum() or 0) / 1e6
    lines = [
        f"recordings:    {written.height} rerun files ({mb:.1f} MB) under {root / 'recordings'}"
    ]
    for rid, rel in shown.select("recording_id", "path").iter_rows():
        lines.append(f"  {rid}: rerun {root / rel}")
    if shown.height:
        first = shown["recording_id"][0]
        lines.append(f"  (or: pbd replay --data {data_dir} {first} --spawn; any fix id works too)")
    return lines


def run_analyses(
    data_dir: str | os.PathLike[str] | None = None,
    *,
    dataset: str | os.PathLike[str] | None = None,
    simulate_if_missing: bool = True,
    out=sys.stdout,
) -> int:
    """What `pbd demo` runs for the analyses: import the 2014 study when its folder is there, else
    say so (and, with `simulate_if_missing`, write a simulated crowd + PbD+A study instead, seed
    0, labelled simulated everywhere); materialize the graph; print where the report, the SQL
    views and the Dagster UI are, with the key figures. Returns an exit code (1: a check failed)."""
    from pbd.cli import main as pbd_main
    from pipelines.paths import dataset_2014_dir, resolve_data_dir

    data = resolve_data_dir(data_dir)  # a folder or an s3:// S3Location
    folder = Path(dataset) if dataset else dataset_2014_dir()
    if (folder / "seed" / "1" / "Action1.bag").is_file():
        print(f"importing the 2014 study from {folder} ...", file=out, flush=True)
        code = pbd_main(["import", "crowd-pbd-2014", "--data", str(data), str(folder)])
        if code != 0:
            return code
    else:
        print(
            f"the 2014 study is not at {folder}: set $CROWD_PBD_2014 to the folder "
            "pr2_pbd_interaction/data of mbforbes/pr2_pbd (branch da) to analyse the real data",
            file=out,
        )
        if simulate_if_missing:
            print(
                "writing a SIMULATED study instead (pbd study simulate --study both --seed 0) ...", file=out
            )
            code = pbd_main(["study", "simulate", "--data", str(data), "--study", "both", "--seed", "0"])
            if code != 0:
                return code
    summary = materialize(
        data, progress=lambda a, r, s: print(f"  done {a:<26} {r:>10} rows {s:>7.2f} s", file=out, flush=True)
    )
    print(summary.table(), file=out)
    print(f"report:        {(data / 'reports' / 'index.html').resolve()}", file=out)
    print(
        f'SQL views:     pbd sql --data {data} "SELECT * FROM coverage"  (one view per derived table)',
        file=out,
    )
    print(f"Dagster UI:    PBD_DATA={data} make ui   (then http://127.0.0.1:3000)", file=out)
    for line in recording_lines(data):
        print(line, file=out)
    for line in key_figures(data):
        print(f"  {line}", file=out)
    return 0 if all(ok for _n, ok in summary.checks) else 1
