"""`pbd bench study`: import the 2014 study and materialize the whole analysis graph on it, timed
per asset, against the target (<= 60 s for import + graph on 2 cores).

With `--workers N ...`: for each crowd size, a simulated crowd study (`pbd study simulate --study
crowd --workers N`) then the whole graph, each in a fresh child process, reporting wall and CPU
seconds and peak RSS for the simulation, per asset and in total, against issue 7's scale target
(3,100 workers: simulate + materialize <= 10 min on 2 cores, peak memory <= 4 GB, cost linear
in workers: CPU seconds per worker printed for each size). Per-asset peak RSS is the
materializing process's high-water mark when the asset finished (a running maximum: an asset
that raises it is the one that needed the memory).

Baseline measured in the same run: resolving steps one (demonstration, scenario) pair at a time
with `pbd_model.action.resolve` (the loop a user would write) on a random sample of pairs,
extrapolated to the full matrix, against the batched resolution of the same matrix
(`assets.projections.resolved_batches`, what `reachability` streams). Wall and CPU
seconds are both reported: the wall figure grows when other work shares the cores.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["compare_derived", "register", "run_study_benchmark"]

TARGET_S = 60.0  # [s] import + materialize on 2 cores (issue 6)
SCALE_TARGET_S = 600.0  # [s] simulate + materialize 3,100 workers on 2 cores (issue 7)
SCALE_TARGET_RSS_MB = 4096.0  # [MB] peak memory of either process (issue 7)
SCALE_TARGET_WORKERS = 3100
MATERIALIZE_TARGET_S = 300.0  # [s] materialize 3,100 workers on this machine (issue 17)
MATERIALIZE_TARGET_RSS_MB = 2560.0  # [MB] peak memory of the materializing process (issue 17)
DASK_WORKER_TARGET_RSS_MB = 2048.0  # [MB] peak memory per Dask worker (issue 18)
BASELINE_PAIRS = 300  # (demonstration, scenario) pairs resolved one at a time for the baseline


def _cpu() -> float:
    """CPU seconds of this process and of its finished children: the recordings asset writes
    its files in spawned processes (`RecordingsConfig.workers`), whose CPU this process's clock
    does not see (an asset's pool is shut down, its processes reaped, before the asset ends)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _load() -> float:
    """The 1-minute load average (other work sharing the cores; 0.0 where it is unknown)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return 0.0


def _resolution_loop_baseline(data: Path, pairs: int, rng: np.random.Generator) -> tuple[float, int]:
    """Seconds per pair of the per-pair loop, and the number of pairs of the full matrix."""
    import polars as pl

    from assets.projections import demonstration_objects
    from pbd_model.action import resolve
    from pbd_model.events.words import POSE_COLUMNS
    from pipelines.resources import EventStoreResource

    store = EventStoreResource(data_dir=str(data))
    demos, scen = store.read_derived("demonstrations"), store.read_derived("scenarios")
    objects = demonstration_objects(demos)
    demo_action = dict(demos.select("demo_id", "action_id").unique().iter_rows())
    by_action = {a: part for (a,), part in scen.group_by(["action_id"])}
    total = store.read_derived("reachability").height  # the pairs the batched asset resolved
    ids = list(objects)
    t0 = time.perf_counter()
    for _ in range(pairs):  # the baseline loop, on purpose
        demo_id = ids[int(rng.integers(len(ids)))]
        part = by_action[demo_action[demo_id]]
        sid = part["scenario_id"][int(rng.integers(part.height))]
        rows = part.filter(pl.col("scenario_id") == sid)
        lms = {
            r["landmark_id"]: np.array([r[c] for c in POSE_COLUMNS])
            for r in rows.iter_rows(named=True)
        }
        resolve(objects[demo_id], lms)
    return (time.perf_counter() - t0) / pairs, total


def _batched_resolution_s(data: Path) -> float:
    """Seconds to resolve the full matrix (every pair `reachability` holds) with the batched
    `assets.projections.resolved_batches`, the batches consumed and dropped as the asset does."""
    from assets.projections import resolved_batches
    from pipelines.resources import EventStoreResource

    store = EventStoreResource(data_dir=str(data))
    demos, scen = store.read_derived("demonstrations"), store.read_derived("scenarios")
    t0 = time.perf_counter()
    for action in store.action_ids():
        for _batch in resolved_batches(demos, scen, action, pairs="matrix"):
            pass
    return time.perf_counter() - t0


def run_study_benchmark(dataset: Path, data: Path | None = None, *, seed: int = 0) -> dict:
    """Import + materialize into `data` (a fresh temporary folder by default) and time it."""
    from pbd.cli import main as pbd_main
    from pbd.commands.materialize import materialize

    own = data is None
    data = Path(tempfile.mkdtemp(prefix="pbd-bench-study-")) if own else data
    try:
        load_start = _load()
        w0, c0 = time.perf_counter(), _cpu()
        with contextlib.redirect_stdout(sys.stderr):
            code = pbd_main(["import", "crowd-pbd-2014", "--data", str(data), str(dataset)])
        if code != 0:
            raise SystemExit(f"pbd bench study: the import failed with exit code {code}")
        import_wall, import_cpu = time.perf_counter() - w0, _cpu() - c0
        w1, c1 = time.perf_counter(), _cpu()
        cpu_at = [c1]
        cpu_of: dict[str, float] = {}

        def progress(a: str, r: int, s: float) -> None:
            c = _cpu()
            cpu_of[a] = c - cpu_at[0]  # CPU (with reaped children) since the previous asset finished
            cpu_at[0] = c
            print(f"  {a:<26} {r:>10} rows {s:>7.2f} s {cpu_of[a]:>7.2f} s cpu", file=sys.stderr, flush=True)

        summary = materialize(data, progress=progress)
        mat_wall, mat_cpu = time.perf_counter() - w1, _cpu() - c1
        per_pair, pairs = _resolution_loop_baseline(data, BASELINE_PAIRS, np.random.default_rng(seed))
        resolved_s = _batched_resolution_s(data)
        total = import_wall + mat_wall
        total_cpu = import_cpu + mat_cpu
        cores = os.cpu_count() or 1
        return {
            "load_average_start": load_start,
            "load_average_end": _load(),
            "total_cpu_s": round(total_cpu, 2),
            # no wall on `cores` idle cores can be below CPU / cores: under load the CPU seconds
            # are the honest figure, and this the best a quiet machine could do with them
            "quiet_wall_lower_bound_s": round(total_cpu / cores, 2),
            "cores": cores,
            "import_s": round(import_wall, 2),
            "import_cpu_s": round(import_cpu, 2),
            "materialize_s": round(mat_wall, 2),
            "materialize_cpu_s": round(mat_cpu, 2),
            "total_s": round(total, 2),
            "target_s": TARGET_S,
            "meets_target": total <= TARGET_S,
            "assets": {a: {"rows": r, "seconds": round(s, 3), "cpu_s": round(cpu_of.get(a, 0.0), 3)}
                       for a, r, s in summary.assets},
            "checks_passed": all(ok for _n, ok in summary.checks),
            "baseline_loop_resolution_s_extrapolated": round(per_pair * pairs, 1),
            "batched_resolution_s": round(resolved_s, 2),
            "resolution_speedup_vs_loop": round(per_pair * pairs / resolved_s, 1) if resolved_s else None,
            "matrix_pairs": pairs,
        }
    finally:
        if own:
            shutil.rmtree(data, ignore_errors=True)


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def _rss_mb() -> float | None:
    """The resident set now [MB] (Linux /proc; None elsewhere): what the allocators kept."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _child_main(argv: list[str]) -> int:
    """`python -m pbd.benchmarks.study simulate|materialize DATA OUT.json [WORKERS SEED]`: one timed
    step in its own process (its own peak RSS), figures written to OUT.json."""
    kind, data, out = argv[0], Path(argv[1]), Path(argv[2])
    w0, c0 = time.perf_counter(), _cpu()
    result: dict = {}
    if kind == "simulate":
        from pbd.cli import main as pbd_main

        with contextlib.redirect_stdout(sys.stderr):
            code = pbd_main(
                [
                    "study",
                    "simulate",
                    "--data",
                    str(data),
                    "--study",
                    "crowd",
                    "--workers",
                    argv[3],
                    "--seed",
                    argv[4],
                ]
            )
        if code != 0:
            return code
    else:
        from pbd.commands.materialize import materialize

        last = [w0, c0]
        assets = []

        def progress(asset: str, rows: int, seconds: float) -> None:
            w, c = time.perf_counter(), _cpu()
            assets.append(
                {
                    "asset": asset,
                    "rows": rows,
                    "seconds": round(seconds, 3),
                    "cpu_s": round(c - last[1], 3),
                    "peak_rss_mb": round(_peak_rss_mb(), 1),
                    "rss_mb": None if (now := _rss_mb()) is None else round(now, 1),
                }
            )
            last[:] = [w, c]
            print(f"  {asset:<26} {rows:>10} rows {seconds:>7.2f} s", file=sys.stderr, flush=True)

        from assets.progress import computing

        computed: list[dict] = []
        with computing(lambda asset, info: computed.append({"asset": asset, **info})):
            summary = materialize(data, progress=progress)
        result["assets"] = assets
        result["checks_passed"] = all(ok for _n, ok in summary.checks)
        result["compute"] = computed
        if len(argv) > 3:  # a reference folder: the matrix tables must equal it bit for bit
            result["identical_to_reference"] = _same_tables(data, Path(argv[3]))
    from assets.memory import jemalloc_return_at_once

    result.update(
        jemalloc_return_at_once=jemalloc_return_at_once(),
        wall_s=round(time.perf_counter() - w0, 2),
        cpu_s=round(_cpu() - c0, 2),
        peak_rss_mb=round(_peak_rss_mb(), 1),
    )
    out.write_text(json.dumps(result))
    return 0


MATRIX_TABLES = ("reachability", "step_reachability")


# columns a table may differ in between two runs of the same code on the same events
VARYING_COLUMNS = {"recordings": ("bytes",)}  # rerun's file header varies


def compare_derived(a: Path, b: Path) -> dict[str, str]:
    """{table: "equal" or why not} for every derived Parquet table of data directories `a` and
    `b` (either side): same schema and the same rows once both are sorted by every sortable
    column (`VARYING_COLUMNS` left out). The check that a change kept the outputs."""
    import polars as pl

    da, db = a / "derived", b / "derived"
    names = sorted({p.stem for p in da.glob("*.parquet")} | {p.stem for p in db.glob("*.parquet")})
    out: dict[str, str] = {}
    for name in names:
        pa_, pb_ = da / f"{name}.parquet", db / f"{name}.parquet"
        if not (pa_.is_file() and pb_.is_file()):
            out[name] = f"missing in {a if not pa_.is_file() else b}"
            continue
        x, y = pl.read_parquet(pa_), pl.read_parquet(pb_)
        drop = VARYING_COLUMNS.get(name, ())
        x, y = x.drop(drop, strict=False), y.drop(drop, strict=False)
        if x.schema != y.schema:
            out[name] = f"schemas differ: {dict(x.schema)} vs {dict(y.schema)}"
            continue
        nested = pl.List | pl.Struct | pl.Array | pl.Object
        keys = [c for c, t in x.schema.items() if not isinstance(t, nested)]
        same = x.sort(keys, nulls_last=True, maintain_order=True).equals(
            y.sort(keys, nulls_last=True, maintain_order=True))
        out[name] = "equal" if same else f"rows differ ({x.height} vs {y.height} rows)"
    return out


def _same_tables(data: Path, reference: Path) -> dict[str, bool]:
    """{table: equal to the reference folder's copy, values, order and types} of the matrix."""
    import polars as pl

    out = {}
    for name in MATRIX_TABLES:
        a = pl.read_parquet(data / "derived" / f"{name}.parquet")
        b = pl.read_parquet(reference / f"{name}.parquet")
        out[name] = a.schema == b.schema and a.equals(b)
    return out


def _child(args: list[str], env_extra: dict[str, str] | None = None) -> dict:
    """Run one step as `python -m pbd.benchmarks.study ...` and read its figures. The child's
    polars jemalloc returns freed pages at once (`assets.memory.JEMALLOC_RETURN_AT_ONCE`,
    appended to the variable in its environment, read when polars loads): the graph runs in one
    process, and pages an asset freed but jemalloc kept (polars' default decay is 0.5 s and
    runs only while jemalloc allocates) would add to the next asset's peak."""
    import subprocess

    from assets.memory import JEMALLOC_CONF_VAR, JEMALLOC_RETURN_AT_ONCE

    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = Path(f.name)
    try:
        cmd = [sys.executable, "-m", "pbd.benchmarks.study", args[0], args[1], str(out), *args[2:]]
        env = {**os.environ, **(env_extra or {})}
        # polars' own default (set in this process's environment when it was imported here)
        # stays in front; jemalloc lets the last setting of an option win
        env[JEMALLOC_CONF_VAR] = ",".join(filter(None, [env.get(JEMALLOC_CONF_VAR), JEMALLOC_RETURN_AT_ONCE]))
        proc = subprocess.run(cmd, stdout=sys.stderr, check=False, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"pbd bench study: {' '.join(args[:1])} failed with exit code {proc.returncode}")
        return json.loads(out.read_text())
    finally:
        out.unlink(missing_ok=True)


def _dask_runs(data: Path, dask: list[int]) -> list[dict]:
    """The graph materialized again on `data` with a local Dask cluster of each N of `dask`
    (`PBD_DASK=local:N`, a fresh child each), the matrix tables compared with the in-process run's."""
    from pipelines.compute import DASK_ENV

    ref = Path(tempfile.mkdtemp(prefix="pbd-bench-ref-"))
    try:
        for name in MATRIX_TABLES:
            shutil.copy2(data / "derived" / f"{name}.parquet", ref / f"{name}.parquet")
        runs = []
        for n in dask:
            print(f"materializing on a local Dask cluster of {n} workers ...",
                  file=sys.stderr, flush=True)
            env = {DASK_ENV: f"local:{n}"}
            runs.append({"dask_workers": n, "materialize": _child(["materialize", str(data), str(ref)], env)})
        return runs
    finally:
        shutil.rmtree(ref, ignore_errors=True)


def _matrix_figures(mat: dict) -> dict:
    """The matrix asset's wall seconds (both its tables), its driver CPU and the Dask workers'
    CPU and peak RSS (from the run's compute report)."""
    by = {a["asset"]: a for a in mat["assets"]}
    wall = sum(by[n]["seconds"] for n in MATRIX_TABLES if n in by)
    cpu = sum(by[n]["cpu_s"] for n in MATRIX_TABLES if n in by)
    workers = [w for c in mat.get("compute", []) for w in c.get("workers", {}).values()]
    return {
        "matrix_wall_s": round(wall, 2),
        "matrix_driver_cpu_s": round(cpu, 2),
        "worker_cpu_s": [round(w["cpu_s"], 2) for w in workers],
        "worker_peak_rss_mb": [round(w["peak_rss_mb"], 1) for w in workers],
        "matrix_cpu_s": round(cpu + sum(w["cpu_s"] for w in workers), 2),
    }


def simulated_study_pattern(workers: int, seed: int) -> str:
    """The ids `pbd study simulate --study crowd --workers N --seed S` gives its study (any seed
    demonstrations, batch mode: `CrowdStudyConfig.resolved_study_id`), as a regular expression."""
    return rf"sim-crowd-[a-z0-9]+-w{workers}-s{seed}-batch"


def kept_study(data: Path, workers: int, seed: int) -> bool:
    """Whether `data` holds the events of the simulated study of `workers` and `seed` (and
    nothing else): a `pbd bench study --workers N --data DIR` run kept them, so a later run can
    skip the simulation. Exits 2 (naming the folder and the ids) for a folder with other events."""
    if not (data / "events").is_dir():
        return False
    from pipelines.resources import EventStoreResource

    defined = EventStoreResource(data_dir=str(data)).events("study_defined")
    ids = sorted(set(defined["study_id"].to_list())) if defined.height else []
    import re

    want = simulated_study_pattern(workers, seed)
    if len(ids) != 1 or not re.fullmatch(want, ids[0]):
        print(f"pbd bench study: --data: {data} holds the events of {ids or 'no study'}, not of "
              f"the simulated study of --workers {workers} --seed {seed} (an id matching {want}); "
              "give an empty folder or the one a run with these options kept", file=sys.stderr)
        raise SystemExit(2)
    return True


def run_scale_benchmark(
    workers: list[int], *, seed: int = 0, keep: Path | None = None, dask: list[int] | None = None
) -> dict:
    """Simulate + materialize for each crowd size in fresh folders (under `keep` when given, else
    temporary and removed), each step in a child process; the figures per size. With `dask`,
    the graph is materialized again on a local Dask cluster of each N workers, beside the
    in-process run, and the matrix tables compared with it.

    A folder `keep/workers-N` that holds that study's events already (kept by an earlier run
    with the same `--workers` and `--seed`) is reused: the simulation is skipped (said on
    stderr and as `simulate.reused` in the figures; its seconds are 0), the derived tables
    are removed and the graph is materialized again from the kept events."""
    sizes = []
    for n in workers:
        data = (keep / f"workers-{n}") if keep else Path(tempfile.mkdtemp(prefix=f"pbd-bench-{n}-"))
        reuse = bool(keep) and kept_study(data, n, seed)
        if keep and data.exists() and not reuse:
            shutil.rmtree(data)
        try:
            if reuse:
                print(f"{n} workers: reusing the simulated events kept in {data} (simulation skipped; "
                      "derived tables removed)", file=sys.stderr, flush=True)
                shutil.rmtree(data / "derived", ignore_errors=True)
                sim = {"reused": str(data), "wall_s": 0.0, "cpu_s": 0.0, "peak_rss_mb": 0.0}
            else:
                print(f"{n} workers: simulating ...", file=sys.stderr, flush=True)
                sim = _child(["simulate", str(data), str(n), str(seed)])
            print(f"{n} workers: materializing ...", file=sys.stderr, flush=True)
            mat = _child(["materialize", str(data)])
            runs = _dask_runs(data, dask) if dask else []
            pairs = _matrix_pairs(data)
        finally:
            if not keep:
                shutil.rmtree(data, ignore_errors=True)
        total_wall = sim["wall_s"] + mat["wall_s"]
        total_cpu = sim["cpu_s"] + mat["cpu_s"]
        peak = max(sim["peak_rss_mb"], mat["peak_rss_mb"])
        sizes.append(
            {
                "workers": n,
                "simulate": sim,
                "materialize": mat,
                "total_wall_s": round(total_wall, 2),
                "total_cpu_s": round(total_cpu, 2),
                "cpu_s_per_worker": round(total_cpu / n, 4),
                "peak_rss_mb": peak,
                "meets_target": (total_wall <= SCALE_TARGET_S and peak <= SCALE_TARGET_RSS_MB)
                if n >= SCALE_TARGET_WORKERS and not sim.get("reused")
                else None,
                "meets_materialize_target": (mat["wall_s"] <= MATERIALIZE_TARGET_S
                                             and mat["peak_rss_mb"] <= MATERIALIZE_TARGET_RSS_MB)
                if n >= SCALE_TARGET_WORKERS else None,
                "matrix_pairs": pairs,
                "in_process": _matrix_figures(mat),
                "dask": [{**r, **_matrix_figures(r["materialize"])} for r in runs],
            }
        )
    return {
        "target_s": SCALE_TARGET_S,
        "target_rss_mb": SCALE_TARGET_RSS_MB,
        "target_workers": SCALE_TARGET_WORKERS,
        "sizes": sizes,
    }


def _matrix_pairs(data: Path) -> int:
    import pyarrow.parquet as pq

    return pq.ParquetFile(data / "derived" / "reachability.parquet").metadata.num_rows


PROJECT_WORKERS = 31_000  # the crowd size the closing note projects to
PROJECT_WALL_S = 600.0  # [s] the wall time a projected cluster should finish the matrix in


def _print_dask(z: dict) -> None:
    """Per Dask run: wall, CPU, peak memory per worker, the scaling against the in-process run,
    and the 31,000-worker projection from the measured per-pair cost."""
    base = z["in_process"]
    pairs = z["matrix_pairs"]
    print(f"  reachability matrix ({pairs:,} pairs): in process {base['matrix_wall_s']:8.2f} s wall "
          f"{base['matrix_cpu_s']:8.2f} s cpu")
    for r in z["dask"]:
        mat = r["materialize"]
        same = mat.get("identical_to_reference", {})
        per = ", ".join(f"{c:.1f} s cpu / {m:.0f} MB peak" for c, m in
                        zip(r["worker_cpu_s"], r["worker_peak_rss_mb"], strict=True))
        print(f"  dask {r['dask_workers']} workers: materialize {mat['wall_s']:8.2f} s wall "
              f"{mat['cpu_s']:8.2f} s driver cpu {mat['peak_rss_mb']:8.0f} MB driver peak")
        speed = base["matrix_wall_s"] / max(r["matrix_wall_s"], 1e-9)
        print(f"    matrix {r['matrix_wall_s']:8.2f} s wall ({speed:.2f}x in-process), "
              f"{r['matrix_cpu_s']:8.2f} s cpu in all; per worker: {per}")
        print("    tables equal to the in-process run: "
              + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in same.items()))
        worst = max(r["worker_peak_rss_mb"] or [0.0])
        here = z["materialize"]["wall_s"]
        print(f"    targets: wall no worse than in process ({mat['wall_s']:.2f} vs {here:.2f} s: "
              f"{'met' if mat['wall_s'] <= here else 'NOT met'}), "
              f"<= {DASK_WORKER_TARGET_RSS_MB:.0f} MB a worker ({worst:.0f} MB: "
              f"{'met' if worst <= DASK_WORKER_TARGET_RSS_MB else 'NOT met'})")
    if len(z["dask"]) >= 2:
        a, b = z["dask"][0], z["dask"][-1]
        print(f"  scaling {a['dask_workers']} -> {b['dask_workers']} Dask workers: "
              f"{a['matrix_wall_s'] / max(b['matrix_wall_s'], 1e-9):.2f}x on the matrix (ideal "
              f"{b['dask_workers'] / a['dask_workers']:.1f}x; this machine has {os.cpu_count()} cores, "
              "shared)")
    # projection: pairs grow with workers (each fix meets every test scenario), so does the cost
    runs = [base, *z["dask"]]
    per_pair = min(r["matrix_cpu_s"] for r in runs) / max(pairs, 1)
    scale = PROJECT_WORKERS / z["workers"]
    p_pairs = pairs * scale
    p_cpu = per_pair * p_pairs
    peak = max([m for r in z["dask"] for m in r["worker_peak_rss_mb"]] or [0.0])
    need = int(-(-p_cpu // PROJECT_WALL_S))
    print(f"  projection to {PROJECT_WORKERS:,} workers: {per_pair * 1e6:.1f} cpu us per pair (measured, "
          f"the cheapest run) x {p_pairs:,.0f} pairs ({scale:.0f}x) = {p_cpu:,.0f} cpu s; on one core "
          f"{p_cpu / 3600:.1f} h; in <= {PROJECT_WALL_S:.0f} s: >= {need} Dask worker cores at the measured "
          f"per-pair cost (perfect scaling), each ~{peak:.0f} MB peak (a task's working set is one "
          f"batch of demonstrations, not the crowd); the driver holds the pair counts of one action "
          f"(~{p_pairs / 3:,.0f} rows)")


def _print_scale(out: dict) -> None:
    for z in out["sizes"]:
        sim, mat = z["simulate"], z["materialize"]
        print(f"workers {z['workers']}")
        if sim.get("reused"):
            print(f"  simulate      skipped: the events kept in {sim['reused']} were reused "
                  "(the totals are the materialize's)")
        else:
            print(
                f"  simulate      {sim['wall_s']:8.2f} s wall {sim['cpu_s']:8.2f} s cpu "
                f"{sim['peak_rss_mb']:8.0f} MB peak"
            )
        print(
            f"  materialize   {mat['wall_s']:8.2f} s wall {mat['cpu_s']:8.2f} s cpu "
            f"{mat['peak_rss_mb']:8.0f} MB peak"
        )
        for a in mat["assets"]:
            print(
                f"    {a['asset']:<26} {a['rows']:>10} rows {a['seconds']:>8.2f} s {a['cpu_s']:>8.2f} s cpu "
                f"{a['peak_rss_mb']:>7.0f} MB peak {a.get('rss_mb') or 0:>7.0f} MB now"
            )
        verdict = (
            ""
            if z["meets_target"] is None
            else (
                f" (target <= {out['target_s']:.0f} s and <= {out['target_rss_mb']:.0f} MB: "
                f"{'met' if z['meets_target'] else 'NOT met'})"
            )
        )
        print(
            f"  total         {z['total_wall_s']:8.2f} s wall {z['total_cpu_s']:8.2f} s cpu "
            f"{z['peak_rss_mb']:8.0f} MB peak, {z['cpu_s_per_worker']:.4f} cpu s per worker{verdict}"
        )
        if z.get("meets_materialize_target") is not None:
            print(f"  materialize target <= {MATERIALIZE_TARGET_S:.0f} s wall and <= "
                  f"{MATERIALIZE_TARGET_RSS_MB:.0f} MB peak: "
                  f"{'met' if z['meets_materialize_target'] else 'NOT met'}")
        if z.get("dask"):
            _print_dask(z)


def _run(args: argparse.Namespace) -> int:
    from pipelines.paths import dataset_2014_dir

    if args.compare:
        a, b = (Path(x) for x in args.compare)
        missing = [str(x) for x in (a, b) if not (x / "derived").is_dir()]
        if missing:
            print(f"pbd bench study: --compare: no derived tables in {', '.join(missing)}", file=sys.stderr)
            return 2
        result = compare_derived(a, b)
        for name, verdict in result.items():
            print(f"  {name:<26} {verdict}")
        same = all(v == "equal" for v in result.values())
        print(f"{len(result)} derived tables: {'all equal' if same else 'DIFFERENT'}")
        if args.json:
            print(json.dumps(result))
        return 0 if same else 1

    if args.dask and not args.workers:
        print("pbd bench study: --dask needs --workers (the simulated crowd study)", file=sys.stderr)
        return 2
    if args.dask and min(args.dask) < 1:
        print(f"pbd bench study: --dask {min(args.dask)}: a local cluster needs N >= 1 workers",
              file=sys.stderr)
        return 2
    if args.workers:
        out = run_scale_benchmark(args.workers, seed=args.seed, keep=Path(args.data) if args.data else None,
                                  dask=args.dask)
        _print_scale(out)
        if args.json:
            print(json.dumps(out))
        return 0 if all(z["meets_target"] is not False for z in out["sizes"]) else 1

    dataset = Path(args.dataset_2014) if args.dataset_2014 else dataset_2014_dir()
    if not (dataset / "seed" / "1" / "Action1.bag").is_file():
        print(f"pbd bench study: the 2014 dataset is not at {dataset} (set $CROWD_PBD_2014)", file=sys.stderr)
        return 2
    out = run_study_benchmark(dataset, Path(args.data) if args.data else None)
    print(f"import            {out['import_s']:7.2f} s wall  {out['import_cpu_s']:7.2f} s cpu")
    print(f"materialize       {out['materialize_s']:7.2f} s wall  {out['materialize_cpu_s']:7.2f} s cpu")
    for a, v in out["assets"].items():
        print(f"  {a:<26} {v['rows']:>10} rows {v['seconds']:>8.2f} s {v['cpu_s']:>8.2f} s cpu")
    print(
        f"total             {out['total_s']:7.2f} s wall  {out['total_cpu_s']:7.2f} s cpu (target <= "
        f"{TARGET_S:.0f} s wall: {'met' if out['meets_target'] else 'NOT met'})"
    )
    print(
        f"load average {out['load_average_start']:.2f} at the start, {out['load_average_end']:.2f} at "
        f"the end; cpu includes the recordings' writer processes; on {out['cores']} idle cores the "
        f"wall cannot be below {out['quiet_wall_lower_bound_s']:.2f} s (cpu / cores)"
    )
    print(
        f"resolution: batched {out['batched_resolution_s']:.2f} s vs per-pair loop "
        f"{out['baseline_loop_resolution_s_extrapolated']:.1f} s (extrapolated from {BASELINE_PAIRS} of "
        f"{out['matrix_pairs']} pairs): {out['resolution_speedup_vs_loop']}x"
    )
    if args.json:
        print(json.dumps(out))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "study",
        help="import the 2014 study and materialize every analysis, timed per asset",
        description="Example: pbd bench study --json; pbd bench study --workers 31 310 3100",
    )
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    from pbd.commands._options import add_dataset_option

    add_dataset_option(p)
    p.add_argument("--data", help="data directory to fill (default: a temporary folder, removed after); "
                   "with --workers N, the study is kept in DATA/workers-N, and a later run with the "
                   "same --workers and --seed reuses its events (no simulation) and materializes again")
    p.add_argument(
        "--workers",
        type=int,
        nargs="+",
        metavar="N",
        help="simulated crowd sizes instead of the 2014 import (e.g. 31 310 3100; issue 7's scale "
        "target) (default: none, the 2014 import)",
    )
    p.add_argument("--seed", type=int, default=0, help="simulation seed with --workers")
    p.add_argument(
        "--dask",
        type=int,
        nargs="+",
        metavar="N",
        help="with --workers: materialize again on a local Dask cluster of N worker processes for "
        "each N (e.g. 1 2), beside the in-process run: wall, CPU and peak memory per Dask worker, "
        "the scaling, identical tables, and the 31,000-worker projection (default: in-process only)",
    )
    p.add_argument(
        "--compare",
        nargs=2,
        metavar=("DATA_A", "DATA_B"),
        help="instead of timing: compare every derived table of two data directories (e.g. one "
        "materialized by main's code, one by a branch's), sorted, the recordings without their "
        "`bytes`; exit 1 when any differs (default: off, time the study)",
    )
    p.set_defaults(func=_run)


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
