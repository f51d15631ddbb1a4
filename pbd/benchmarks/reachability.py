"""`pbd bench reachability`: the reachability engine against the naive per-pose Pinocchio loop.

Builds a mixed target set (`robots.reachability.targets.mixed_targets`: about two thirds FK of
random valid configurations, the rest perturbed out of reach) and runs the engine on all of it:
after one small warm-up call that builds the arm's pose library (a once-per-process cost,
reported separately), `--repeat` times, the fastest run counting. On subsamples in the same run
it times the naive per-pose Pinocchio CLIK loop a user would write, and runs the reference solver
(multi-start CLIK, then a dense closed-form sweep). Prints queries/s of engine and naive loop,
their ratio, agreement with the reference and false positives (engine solutions that fail
Pinocchio's own FK check or the limits: all of them are checked, not just a subsample). Wall and
CPU time are both reported: on a shared machine the CPU share (CPU s / wall s, up to the thread
count) shows how much of the cores the run had. With --json the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np

from pbd.benchmarks.peers import run_peers
from pbd.benchmarks.peers import table as peers_table
from robots import ROBOT_NAMES, load_robot, reachable
from robots.descriptions import DEFAULT_LIMITS, LIMIT_SETS
from robots.kinematics import within_limits
from robots.reachability import POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD, search_plan
from robots.reachability.reference import naive_reachable, pin_pose_errors, reference_reachable
from robots.reachability.targets import mixed_targets

__all__ = ["TARGETS", "register", "run"]

TARGETS = {  # issue 17's targets on this machine's 2 cores at N = 100,000 (soft limits)
    "pr2": {"queries_per_s": 300_000, "agreement": 0.999, "false_positives": 0, "ratio": 150,
            "reasons_ratio": 1.2},
    "fetch": {"queries_per_s": 60_000, "agreement": 0.999, "false_positives": 0,
              "reasons_ratio": 1.2},
}


def run(robot: str, arm_name: str, n: int, naive_n: int, reference_n: int, seed: int,
        repeat: int = 3, peers_n: int = 0, peer_budget_s: float = 60.0,
        limits: str = DEFAULT_LIMITS, single_n: int = 2000) -> dict:
    """Run the benchmark and return its figures (engine time: the fastest of `repeat` runs).

    With peers_n > 0, the IK libraries of `pbd.benchmarks.peers` run on a random subsample of
    peers_n of the same targets, beside the engine's answers from its timed run."""
    arm = load_robot(robot, limits=limits).arm(arm_name)
    rng = np.random.default_rng(seed)
    poses, from_fk, _ = mixed_targets(arm, n, rng)
    t = time.perf_counter()
    reachable(arm, poses[:64])
    warmup_s = time.perf_counter() - t
    walls, cpus = [], []
    for _ in range(max(1, repeat)):
        t, c = time.perf_counter(), time.process_time()
        ok, q = reachable(arm, poses)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    best = int(np.argmin(walls))
    engine_s, engine_cpu_s = walls[best], cpus[best]
    reasons = _reasons_cost(arm, poses, ok, repeat, engine_s, engine_cpu_s)
    single = _single_pose(arm, poses[:single_n], ok[:single_n], q[:single_n])
    perr, rerr = pin_pose_errors(arm, q[ok], poses[ok])
    certified = (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)
    certified &= within_limits(arm, q[ok], tol=0.0)
    false_positives = int((~certified).sum())
    sub_rng = np.random.default_rng(seed + 1)
    naive_idx = sub_rng.choice(n, size=min(naive_n, n), replace=False)
    t, c = time.perf_counter(), time.process_time()
    naive_ok, _ = naive_reachable(arm, poses[naive_idx], np.random.default_rng(seed + 2))
    naive_s, naive_cpu_s = time.perf_counter() - t, time.process_time() - c
    ref_idx = sub_rng.choice(n, size=min(reference_n, n), replace=False)
    dense = {"dense_roll": 2048, "dense_torso": 1} if arm.torso is not None else \
        {"dense_roll": 512, "dense_torso": 24}
    t = time.perf_counter()
    ref_ok, _ = reference_reachable(arm, poses[ref_idx], np.random.default_rng(seed + 3), **dense)
    reference_s = time.perf_counter() - t
    engine_qps = n / engine_s
    naive_qps = len(naive_idx) / naive_s
    agree = ok[ref_idx] == ref_ok
    figures = {
        "benchmark": "reachability",
        "robot": robot,
        "arm": arm.name,
        "n": n,
        "cpus": os.cpu_count(),
        "engine_s": round(engine_s, 4),
        "engine_s_all_runs": [round(w, 4) for w in walls],
        "engine_queries_per_s": round(engine_qps, 1),
        "engine_cpu_s": round(engine_cpu_s, 4),
        "engine_cpu_share": round(engine_cpu_s / engine_s, 2),
        "engine_warmup_s": round(warmup_s, 4),
        "engine_reachable_share": round(float(ok.mean()), 5),
        "engine_reachable_share_of_fk_targets": round(float(ok[from_fk].mean()), 5),
        "naive_n": len(naive_idx),
        "naive_queries_per_s": round(naive_qps, 2),
        "naive_cpu_s": round(naive_cpu_s, 4),
        "ratio_engine_to_naive": round(engine_qps / naive_qps, 1),
        "ratio_engine_to_naive_cpu": round((n / engine_cpu_s) / (len(naive_idx) / naive_cpu_s), 1),
        "reference_n": len(ref_idx),
        "reference_s": round(reference_s, 2),
        "agreement_with_reference": round(float(agree.mean()), 5),
        "engine_misses_vs_reference": int((ref_ok & ~ok[ref_idx]).sum()),
        "engine_only_vs_reference": int((ok[ref_idx] & ~ref_ok).sum()),
        "false_positives": false_positives,
        "naive_reachable_share": round(float(naive_ok.mean()), 4),
        "plan": repr(search_plan(arm)),
        "limits": arm.limits,
        **reasons,
        **single,
        "targets": TARGETS[robot],
    }
    if peers_n > 0:
        peer_idx = np.random.default_rng(seed + 4).choice(n, size=min(peers_n, n), replace=False)
        figures["peers"] = run_peers(arm, poses[peer_idx], ok[peer_idx], q[peer_idx], engine_qps,
                                     n / engine_cpu_s, rng=np.random.default_rng(seed + 5),
                                     budget_s=peer_budget_s)
    return figures


def _reasons_cost(arm, poses: np.ndarray, ok: np.ndarray, repeat: int, engine_s: float,
                  engine_cpu_s: float) -> dict:
    """The same targets with `reasons=True` (why each unreachable one is): the fastest of
    `repeat` runs, its ratio to the plain answer's, and the reason kinds found."""
    walls, cpus = [], []
    for _ in range(max(1, repeat)):
        t, c = time.perf_counter(), time.process_time()
        ok_r, _, why = reachable(arm, poses, reasons=True)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    kinds = why.kind_names()
    return {
        "reasons_s": round(min(walls), 4),
        "reasons_cpu_s": round(cpus[int(np.argmin(walls))], 4),
        "reasons_ratio": round(min(walls) / engine_s, 3),
        "reasons_ratio_cpu": round(cpus[int(np.argmin(walls))] / engine_cpu_s, 3),
        "reasons_same_answer": bool((ok_r == ok).all()),
        "reasons_kinds": {k: kinds.count(k) for k in ("reach", "limits", "unexplained")},
    }


def _single_pose(arm, poses: np.ndarray, ok: np.ndarray, q: np.ndarray) -> dict:
    """One pose per call, as the web's crowd edit asks (`pbd.web.reach.StepChecker`: one
    thread, reasons, a NaN seed row): CPU microseconds per call (process time, p50 / p99 /
    mean) with the default plan (the few-pose path first) and, in the same run, with that path
    off (plan.few = 0: every pose through the batched search, the engine before it); both must
    give the batched run's answers."""
    if len(poses) == 0:
        return {}
    nan_seed = np.full((1, arm.dof), np.nan)
    out: dict = {"single_n": len(poses)}
    for name, plan in (("single", search_plan(arm)),
                       ("single_batched_path", replace(search_plan(arm), few=0))):
        us = np.empty(len(poses))
        same = True
        for i in range(len(poses)):
            c = time.process_time()
            ok_i, q_i, _ = reachable(arm, poses[i:i + 1], nan_seed, workers=1, plan=plan,
                                     reasons=True)
            us[i] = (time.process_time() - c) * 1e6
            same &= bool(ok_i[0] == ok[i]) and np.array_equal(q_i[0], q[i], equal_nan=True)
        out[f"{name}_us_p50"] = round(float(np.percentile(us, 50)), 1)
        out[f"{name}_us_p99"] = round(float(np.percentile(us, 99)), 1)
        out[f"{name}_us_mean"] = round(float(us.mean()), 1)
        out[f"{name}_us_mean_reachable"] = round(float(us[ok].mean()), 1) if ok.any() else None
        out[f"{name}_us_mean_unreachable"] = round(float(us[~ok].mean()), 1) if (~ok).any() \
            else None
        out[f"{name}_same_answer"] = same
    return out


def _run(args: argparse.Namespace) -> int:
    if args.single_n < 0:
        print(f"pbd bench reachability: error: --single-n {args.single_n}: must be >= 0",
              file=sys.stderr)
        return 2
    if args.peers_n < 1 or args.peer_budget_s <= 0:
        bad = ("--peers-n", args.peers_n) if args.peers_n < 1 else ("--peer-budget-s",
                                                                       args.peer_budget_s)
        print(f"pbd bench reachability: error: {bad[0]} {bad[1]}: must be > 0", file=sys.stderr)
        return 2
    r = run(args.robot, args.arm, args.n, args.naive_n, args.reference_n, args.seed, args.repeat,
            peers_n=args.peers_n if args.peers else 0, peer_budget_s=args.peer_budget_s,
            limits=args.limits, single_n=args.single_n)
    target = r["targets"]
    lines = [
        f"reachability benchmark: {r['robot']} {r['arm']} arm ({r['limits']} limits), "
        f"N = {r['n']:,} mixed targets "
        f"({r['engine_reachable_share']:.1%} reachable)",
        f"  engine        {r['engine_queries_per_s']:>12,.0f} queries/s  "
        f"(best of {len(r['engine_s_all_runs'])}: {r['engine_s']:.3f} s wall, "
        f"{r['engine_cpu_s']:.3f} s CPU; one-time warm-up "
        f"{r['engine_warmup_s']:.3f} s)   target >= {target['queries_per_s']:,}",
        f"  naive loop    {r['naive_queries_per_s']:>12,.1f} queries/s  "
        f"(Pinocchio CLIK per pose, {r['naive_n']} poses)",
        f"  ratio         {r['ratio_engine_to_naive']:>12,.1f} x  "
        f"(by CPU time {r['ratio_engine_to_naive_cpu']:,.1f} x)"
        + (f"   target >= {target['ratio']}" if "ratio" in target else ""),
        f"  agreement     {r['agreement_with_reference']:>12.3%}  with the reference on "
        f"{r['reference_n']} poses ({r['engine_misses_vs_reference']} missed, "
        f"{r['engine_only_vs_reference']} found only by the engine)   target >= "
        f"{target['agreement']:.1%}",
        f"  false positives {r['false_positives']:>10d}  (all {int(r['engine_reachable_share'] * r['n'])}"
        f" engine solutions checked by Pinocchio FK and limits)   target 0",
        f"  with reasons  {r['reasons_ratio']:>12.3f} x the plain answer's time (by CPU "
        f"{r['reasons_ratio_cpu']:.3f} x; {r['reasons_kinds']})   target <= "
        f"{target['reasons_ratio']}",
    ]
    if "single_n" in r:
        lines.append(
            f"  single pose   p50 {r['single_us_p50']:>8,.0f} us  p99 {r['single_us_p99']:,.0f} us"
            f"  mean {r['single_us_mean']:,.0f} us CPU per call ({r['single_n']} calls of one "
            f"pose, reasons, as the web asks); batched path alone: p50 "
            f"{r['single_batched_path_us_p50']:,.0f} us, p99 "
            f"{r['single_batched_path_us_p99']:,.0f} us, mean "
            f"{r['single_batched_path_us_mean']:,.0f} us; same answers: "
            f"{r['single_same_answer'] and r['single_batched_path_same_answer']}")
    if "peers" in r:
        lines.append(peers_table(r["peers"]))
    print("\n".join(lines))
    if args.json:
        print(json.dumps(r))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reachability",
        help="reachability engine vs the naive per-pose Pinocchio loop and the reference",
        description="Example: pbd bench reachability --robot pr2 --n 100000 --json",
    )
    p.add_argument("--robot", choices=ROBOT_NAMES, default="pr2", help="the robot")
    p.add_argument("--arm", default="right", help="the arm (Fetch's single arm is 'right')")
    p.add_argument("--limits", choices=LIMIT_SETS, default=DEFAULT_LIMITS,
                   help="joint-limit set (default soft: the PR2's safety-controller limits)")
    p.add_argument("--n", type=int, default=100_000, help="targets for the engine (default 100000)")
    p.add_argument("--naive-n", type=int, default=200, help="subsample for the naive loop")
    p.add_argument("--reference-n", type=int, default=1000, help="subsample for the reference")
    p.add_argument("--seed", type=int, default=2014, help="random seed of the targets")
    p.add_argument("--repeat", type=int, default=3, help="engine runs; the fastest is reported")
    p.add_argument("--single-n", type=int, default=2000,
                   help="targets timed one per call (the web's single-pose latency); 0: none")
    p.add_argument("--peers", action="store_true",
                   help="also run TRAC-IK, ikpy and the CLIK loops on a shared subsample")
    p.add_argument("--peers-n", type=int, default=2000, help="shared subsample for the peers")
    p.add_argument("--peer-budget-s", type=float, default=60.0,
                   help="wall-clock budget per peer [s]; a peer stops there (its row says how far)")
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.set_defaults(func=_run)
