"""The 2014 study's files as the arrays the crowd model is fitted to and validated on.

Reads with `pipelines.importers.crowd2014` (the strict parsers), never through the event log, so
the fit can run without an import. Seeds are flattened right arm then left arm, step ids
`right/<i>`, `left/<i>` (the importer's ids). A fix's steps are resolved in its query scenario
with its own frames, then expressed in the seed's frames (a worker who changed a step's frame
still moved the same step). Reachability comes from the oracle passed in (`robots`' engine).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

import robots
from pbd_model import geometry
from pbd_model.analysis import scenario_times
from pbd_model.crowd import CrowdObservations, SeedArrays, observe_steps
from pbd_model.errors import ValidationError
from pbd_model.events.words import Arm
from pipelines.importers.crowd2014 import (
    ARMS,
    BagAction,
    BagArmState,
    RefFrame,
    read_action_bag,
    read_action_log,
    read_scenario,
    read_user_confidences,
)
from pipelines.importers.crowd2014.layout import (
    ACTIONS_PER_SEED,
    N_TEST_SETS,
    SEEDS,
    StudyLayout,
    seed_of_fix,
)
from pipelines.importers.crowd2014.seed_landmarks import recover_landmarks
from pipelines.simulate.oracle import RobotOracle

__all__ = [
    "FIT_WORKERS",
    "HELD_OUT_WORKERS",
    "Seed2014",
    "WorkerFixes",
    "load_seeds",
    "load_test_scenarios",
    "load_worker_fixes",
    "observations_2014",
]

FIT_WORKERS: Final = tuple(range(4, 20))  # experiment4 .. experiment19: the fit
HELD_OUT_WORKERS: Final = tuple(range(20, 35))  # experiment20 .. experiment34: the validation


@dataclass(frozen=True, slots=True)
class Seed2014:
    """One seed: its arrays, landmark dims (L, 3) and demonstration-time landmark poses (L, 7)."""

    seed: int
    arrays: SeedArrays
    landmark_dims: np.ndarray
    scene_poses: np.ndarray
    bag: BagAction


def _flat_states(bag: BagAction) -> list[tuple[Arm, int, BagArmState]]:
    return [(arm, step.index, step.arm(arm)) for arm in ARMS for step in bag.steps]


def _pr2_fk(arm: str, q: np.ndarray) -> np.ndarray:
    return robots.fk(robots.load_robot("pr2").arm(arm), q)


def load_seeds(root: str | Path) -> dict[int, Seed2014]:
    """The three seeds, with landmarks recovered at demonstration time (`seed_landmarks`)."""
    lay = StudyLayout(Path(root))
    out = {}
    for s in SEEDS:
        bag = read_action_bag(lay.seed_bag(s))
        rec = recover_landmarks(bag, _pr2_fk)
        names = tuple(lm.name for lm in rec)
        states = _flat_states(bag)
        arrays = SeedArrays(
            step_ids=tuple(f"{arm}/{i}" for arm, i, _ in states),
            arm_names=ARMS,
            arm=np.array([ARMS.index(arm) for arm, _, _ in states]),
            landmark_ids=names,
            frame_landmark=np.array(
                [
                    names.index(st.ref_object.name)
                    if st.ref_frame == RefFrame.OBJECT and st.ref_object else -1
                    for _, _, st in states
                ]
            ),
            local=np.array([st.ee_pose for _, _, st in states]),
        )
        out[s] = Seed2014(
            s, arrays, np.array([lm.dims for lm in rec]), np.array([lm.pose for lm in rec]), bag
        )
    return out


def _fix_local(bag: BagAction, seed: SeedArrays, scenario: np.ndarray) -> np.ndarray:
    """(J, 7) the fix's poses in the seed's frames, resolved in its query scenario (L, 7)."""
    states = _flat_states(bag)
    if len(states) != seed.n_steps:
        raise ValidationError.from_problems(
            str(bag.path), [("steps", len(states) // 2, f"expected {seed.n_steps // 2} like the seed")]
        )
    absolute = np.empty((seed.n_steps, 7))
    for j, (_, _, st) in enumerate(states):  # a 2014 file of <= 28 arm states: I/O, not a hot path
        if st.ref_frame == RefFrame.OBJECT and st.ref_object:  # (an OBJECT frame names its object)
            absolute[j] = geometry.compose(scenario[seed.landmark_ids.index(st.ref_object.name)], st.ee_pose)
        else:
            absolute[j] = st.ee_pose
    rel = seed.frame_landmark >= 0
    out = absolute.copy()
    out[rel] = geometry.relative(scenario[seed.frame_landmark[rel]], absolute[rel])
    return out


@dataclass(frozen=True, slots=True)
class WorkerFixes:
    """The fixes of some workers for one seed: (T,) rows of worker, task number k (1-15),
    position (1-based order of first opening), seconds (NaN: open-ended or never opened),
    confidence [%], and the (T, L, 7) query scenarios and (T, J, 7) fixes in seed frames."""

    seed: int
    worker: np.ndarray
    k: np.ndarray
    position: np.ndarray
    seconds: np.ndarray
    confidence: np.ndarray
    scenarios: np.ndarray
    fix_local: np.ndarray


def _local_s(t: dt.datetime) -> float:
    return t.timestamp()


def load_worker_fixes(
    root: str | Path, seeds: dict[int, Seed2014], experiments: Sequence[int]
) -> dict[int, WorkerFixes]:
    """Every fix of the given workers, per seed."""
    lay = StudyLayout(Path(root))
    conf = read_user_confidences(lay.user_confidences)
    rows: dict[int, list[tuple]] = {s: [] for s in seeds}
    for e in experiments:
        log = read_action_log(lay.action_log(e))
        st = scenario_times([e] * len(log), [x.scenario for x in log], [_local_s(x.local_time) for x in log])
        pos = {int(st.scenarios[i]): int(st.position[j]) for j, i in enumerate(st.scenario)}
        sec = {
            int(st.scenarios[i]): (np.nan if st.open_ended[j] else float(st.seconds[j]))
            for j, i in enumerate(st.scenario)
        }
        c = conf.get(e)
        for k in range(1, 3 * ACTIONS_PER_SEED + 1):
            s = seed_of_fix(k)
            if s not in seeds:
                continue
            scen = read_scenario(lay.query_scenario(e, k)).poses
            bag = read_action_bag(lay.fix_bag(e, k))
            rows[s].append(
                (
                    f"experiment{e}",
                    k,
                    pos.get(k, k),
                    sec.get(k, np.nan),
                    np.nan if c is None else float(c.confidences[k - 1]),
                    scen,
                    _fix_local(bag, seeds[s].arrays, scen),
                )
            )
    out = {}
    for s, r in rows.items():
        if not r:
            continue
        cols = list(zip(*r, strict=True))
        out[s] = WorkerFixes(
            s,
            np.array(cols[0]),
            np.array(cols[1]),
            np.array(cols[2], dtype=np.int64),
            np.array(cols[3], dtype=np.float64),
            np.array(cols[4], dtype=np.float64),
            np.stack(cols[5]),
            np.stack(cols[6]),
        )
    return out


def observations_2014(
    seeds: dict[int, Seed2014], fixes: dict[int, WorkerFixes], oracle: RobotOracle
) -> CrowdObservations:
    """`CrowdObservations` of the loaded fixes (reachability from `oracle`, two batched calls per seed)."""
    parts = []
    for s, f in fixes.items():
        seed = seeds[s].arrays
        t_n, j_n = f.fix_local.shape[:2]
        arm = np.tile(seed.arm, t_n)
        seed_abs = seed.resolve(f.scenarios).reshape(-1, 7)
        sr = oracle(arm, seed_abs).reshape(t_n, j_n)
        fix_abs = _abs(seed, f.scenarios, f.fix_local)
        fr = oracle(arm, fix_abs.reshape(-1, 7)).reshape(t_n, j_n)
        steps = observe_steps(seed, f.scenarios, f.fix_local, sr, oracle.shoulders_m)
        moved = steps.moved.reshape(t_n, j_n)
        parts.append(
            CrowdObservations(
                worker=f.worker,
                action=np.full(t_n, s, dtype=np.int64),
                position=f.position,
                seconds=f.seconds,
                difficulty=(~sr).sum(1),
                markers_edited=moved.sum(1),
                complete=np.asarray(fr.all(1)),
                confidence=f.confidence,
                steps=steps,
            )
        )
    return CrowdObservations.concatenate(parts)


def _abs(seed: SeedArrays, scenarios: np.ndarray, local: np.ndarray) -> np.ndarray:
    out = local.copy()
    rel = seed.frame_landmark >= 0
    out[:, rel] = geometry.compose(scenarios[:, seed.frame_landmark[rel]], local[:, rel])
    return out


def load_test_scenarios(
    root: str | Path, seeds: dict[int, Seed2014], sets: int = N_TEST_SETS, *, per_set: int = ACTIONS_PER_SEED
) -> dict[int, np.ndarray]:
    """Per seed, the (S, L, 7) test scenarios of gentest_1..sets: the first `per_set` of the 5
    per set and seed (1: the paper's 100 test scenarios per action)."""
    lay = StudyLayout(Path(root))
    out = {}
    for s in seeds:
        first = (s - 1) * ACTIONS_PER_SEED + 1
        ks = range(first, first + per_set)
        out[s] = np.stack(
            [read_scenario(lay.test_scenario(t, k)).poses for t in range(1, sets + 1) for k in ks]
        )
    return out
