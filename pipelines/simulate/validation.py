"""The fit of the simulated crowd and its validation on held-out 2014 workers.

`crowd_validation` fits `CrowdParameters` to experiment4..19, simulates one worker per held-out
worker (experiment20..34) in that worker's own 15 query scenarios, and compares the two crowds
(`pbd_model.crowd.validation_table`): time per task, confidence, shares of 0 / 100 answers and of
complete fixes, markers edited, and, per action, the generalization curve of Fig. 4 over the
2014 test scenarios (reachability of every observed and simulated fix in every test scenario,
the test difficulty from the seed's reachability there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbd_model.crowd import CrowdFit, ValidationRow, fit_parameters, simulate_crowd, validation_table
from pbd_model.queries import fix_reachability
from pipelines.simulate.data2014 import (
    FIT_WORKERS,
    HELD_OUT_WORKERS,
    load_seeds,
    load_test_scenarios,
    load_worker_fixes,
    observations_2014,
)
from pipelines.simulate.oracle import RobotOracle, robot_oracle

__all__ = ["CrowdValidation", "crowd_validation", "fit_2014", "select_drag_end"]


@dataclass(frozen=True, slots=True)
class CrowdValidation:
    fit: CrowdFit
    rows: tuple[ValidationRow, ...]
    test_sets: int


def crowd_validation(
    root: str | Path,
    *,
    seed: int = 0,
    test_sets: int = 100,
    fit_workers: tuple[int, ...] = FIT_WORKERS,
    held_out: tuple[int, ...] = HELD_OUT_WORKERS,
    oracle: RobotOracle | None = None,
) -> CrowdValidation:
    """Fit on `fit_workers`, validate on `held_out` with `test_sets` gentest folders (<= 100)."""
    oracle = oracle or robot_oracle()
    seeds = load_seeds(root)
    fit = fit_2014(root, fit_workers=fit_workers, seed=seed, oracle=oracle)
    hx = load_worker_fixes(root, seeds, held_out)
    hobs = observations_2014(seeds, hx, oracle)
    actions = sorted(hx)
    n_w = len(held_out)
    q = [hx[s].scenarios.reshape(n_w, -1, *hx[s].scenarios.shape[1:]) for s in actions]
    rng = np.random.default_rng(seed)
    sim = simulate_crowd(
        [seeds[s].arrays for s in actions],
        q,
        oracle,
        oracle.shoulders_m,
        fit.parameters,
        rng,
        action_numbers=actions,
    )
    tests = load_test_scenarios(root, seeds, test_sets)
    curves = {}
    for ai, s in enumerate(actions):
        sa = seeds[s].arrays
        t = tests[s]
        seed_reach = oracle(np.tile(sa.arm, t.shape[0]), sa.resolve(t).reshape(-1, 7)).reshape(t.shape[0], -1)
        diff = (~seed_reach).sum(1)
        keep = diff > 0  # the paper's test scenarios all need a fix
        ro = fix_reachability(sa, hx[s].fix_local, t[keep], oracle)
        rs = fix_reachability(sa, sim.fixes[ai].local, t[keep], oracle)
        curves[s] = (ro, rs, diff[keep])
    rows = validation_table(hobs, sim.observations, curves, rng=rng)
    return CrowdValidation(fit, tuple(rows), test_sets)


def select_drag_end(
    root: str | Path,
    fit: CrowdFit,
    *,
    seed: int = 0,
    test_sets: int = 20,
    fit_workers: tuple[int, ...] = FIT_WORKERS,
    oracle: RobotOracle | None = None,
) -> tuple[str, dict[str, float]]:
    """Choose `EditParameters.drag_end` on the FIT workers (never the held-out ones).

    Each variant simulates one worker per fit worker in that worker's own query scenarios; the
    criterion is the mean over actions of |observed - simulated| per-demonstration reachable
    share in the first `test_sets` test sets ("which fixes became reachable in test scenarios").

    Returns:
        (the chosen variant, criterion per variant).
    """
    from dataclasses import replace

    from pbd_model.crowd.params import DRAG_ENDS

    oracle = oracle or robot_oracle()
    seeds = load_seeds(root)
    fx = load_worker_fixes(root, seeds, fit_workers)
    tests = load_test_scenarios(root, seeds, test_sets)
    actions = sorted(fx)
    n_w = len(fit_workers)
    q = [fx[s].scenarios.reshape(n_w, -1, *fx[s].scenarios.shape[1:]) for s in actions]
    observed = {}
    for s in actions:
        sa = seeds[s].arrays
        t = tests[s]
        seed_reach = oracle(np.tile(sa.arm, t.shape[0]), sa.resolve(t).reshape(-1, 7)).reshape(t.shape[0], -1)
        tests[s] = t[(~seed_reach).sum(1) > 0]
        observed[s] = float(fix_reachability(sa, fx[s].fix_local, tests[s], oracle).mean())
    score = {}
    for variant in DRAG_ENDS:
        params = replace(fit.parameters, edit=replace(fit.parameters.edit, drag_end=variant))
        sim = simulate_crowd(
            [seeds[s].arrays for s in actions],
            q,
            oracle,
            oracle.shoulders_m,
            params,
            np.random.default_rng(seed),
            action_numbers=actions,
        )
        score[variant] = float(
            np.mean(
                [
                    abs(
                        observed[s]
                        - float(
                            fix_reachability(seeds[s].arrays, sim.fixes[ai].local, tests[s], oracle).mean()
                        )
                    )
                    for ai, s in enumerate(actions)
                ]
            )
        )
    return min(score, key=lambda v: (score[v], DRAG_ENDS.index(v))), score


def fit_2014(
    root: str | Path,
    *,
    fit_workers: tuple[int, ...] = FIT_WORKERS,
    seed: int = 0,
    oracle: RobotOracle | None = None,
) -> CrowdFit:
    """`fit_parameters` on the fit workers, then `drag_end` selected on the same workers."""
    from dataclasses import replace

    oracle = oracle or robot_oracle()
    seeds = load_seeds(root)
    fit = fit_parameters(
        observations_2014(seeds, load_worker_fixes(root, seeds, fit_workers), oracle),
        fitted_on=f"crowd-pbd-2014 experiment{fit_workers[0]}..{fit_workers[-1]}",
    )
    variant, _ = select_drag_end(root, fit, seed=seed, fit_workers=fit_workers, oracle=oracle)
    params = replace(fit.parameters, edit=replace(fit.parameters.edit, drag_end=variant))
    return replace(fit, parameters=params)
