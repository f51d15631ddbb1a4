"""The crowd-fixes analyses on the reachability matrix (Figs. 4, 5, 6 and 9): thin table work in
polars around `pbd_model.analysis` and `pbd_model.scoring`.

Crowd demonstrations are the action's demonstrations provided by crowd workers (fixes); seeds,
local users' and adaptation sessions are not part of these figures.

Two protocols (column `protocol`), issue 11:
- `study_2014` (the default for the 2014 study; computed for every action whose test scenarios
  are 2014 files, `test/gentest_N/ActionK`): test scenarios grouped by their file's stratum
  (`robots.scenes.stratum_2014(K)`, the number of unreachable seed poses the 2014 generator
  re-sampled the file for), all 500 per action; Fig. 4 drawn as the 2014 analysis did
  (`pbd_model.analysis.generalization_curve_2014`: 10 sizes, a subset per test scenario). In
  these rows the column `difficulty` holds the stratum.
- `ours`: test scenarios grouped by the difficulty our engine computes, those the seed reaches
  (difficulty 0) left out; Fig. 4 with one draw order per resample at every n.
Scores: `score_ranking` uses `pbd_model.scoring.STUDY_CODE_2014` for the 2014 study's actions
(`SCORE_FUNCTION_OF_STUDY`) and `PAPER_EQUATIONS` elsewhere, and names the variant in the
column `score_function`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
import polars as pl

from pbd_model import scoring
from pbd_model.analysis import (
    confidence_histogram,
    coverage_by_difficulty,
    generalization_curve,
    generalization_curve_2014,
)
from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS, Provider, Purpose
from robots.scenes import stratum_2014

__all__ = [
    "CURVE_RESAMPLES",
    "CURVE_SEED",
    "FIGURE_COLUMNS",
    "PROTOCOL_2014",
    "PROTOCOL_OURS",
    "RANKING_SEED",
    "SCORE_FUNCTION_OF_STUDY",
    "ReachByAction",
    "build_confidence_vs_difficulty",
    "build_coverage",
    "build_generalization_curve",
    "build_score_ranking",
    "build_success_tests",
    "crowd_matrix",
    "execution_agreement",
    "report_summaries",
    "scenario_stratum_2014",
    "strata_agreement",
    "top1_ties",
]

CURVE_RESAMPLES = 100  # the paper's 100 random draws
CURVE_SEED = 20140301  # explicit seed of the curve's Generator (reproducible figures)
RANKING_SEED = 6  # explicit seed of the random tie-break key of the score rankings
TEST_SETS = ("all",)  # the column stays so that subsets can be added without a schema change
PROTOCOL_2014 = "study_2014"  # strata of the 2014 files, the 2014 analysis' Fig. 4 draws
PROTOCOL_OURS = "ours"  # our engine's difficulty, difficulty 0 left out, one draw order
SCORE_FUNCTION_OF_STUDY = {"crowd-pbd-2014": scoring.STUDY_CODE_2014}  # else PAPER_EQUATIONS
_FILE_INDEX_2014 = re.compile(r"(?:^|/)(?:test/gentest_\d+|experiment\d+/objects)/Action(\d+)$")


def scenario_stratum_2014(scenario_id: str | None) -> int | None:
    """The 2014 generator's target for a 2014 scenario file id (`test/gentest_N/ActionK`,
    `experimentN/objects/ActionK`): `robots.scenes.stratum_2014(K)`; None for other ids."""
    m = _FILE_INDEX_2014.search(scenario_id or "")
    if m is None or not 1 <= int(m[1]) <= 15:
        return None
    return stratum_2014(int(m[1]))
POSE = list(POSE_COLUMNS)
# The columns of `reachability` the figures read (`ReachByAction` readers need no others).
FIGURE_COLUMNS = (
    "action_id",
    "demo_id",
    "scenario_id",
    "purpose",
    "is_seed",
    "provider",
    "reachable",
    "difficulty",
    "test_stratum",
)
# The columns of `demonstrations` the scores read.
SCORE_DEMO_COLUMNS = ("action_id", "demo_id", "study_id", "arm", "step_index", "step_id", "frame", *POSE)


@dataclass(frozen=True, slots=True)
class ReachByAction:
    """The reachability table read one action at a time (bounded memory at 100x the crowd).

    Attributes:
        actions: the action ids, in the order the builders number them (sorted, as
            `_actions` sorts a whole table's: the seeded generators are keyed by that index).
        load: action id -> that action's rows (at least `FIGURE_COLUMNS`).
    """

    actions: tuple[str, ...]
    load: Callable[[str], pl.DataFrame]


Reach = pl.DataFrame | ReachByAction


def _by_action(reach: Reach) -> Iterator[tuple[int, str, pl.DataFrame]]:
    """(index, action id, the action's rows) for a whole table or a `ReachByAction`; each
    slice is loaded when its turn comes and dropped by the caller before the next."""
    if isinstance(reach, ReachByAction):
        for a_i, action in enumerate(reach.actions):
            yield a_i, action, reach.load(action)
        return
    for a_i, action in enumerate(_actions(reach)):
        yield a_i, action, reach.filter(pl.col("action_id") == action)


def crowd_matrix(
    reach: pl.DataFrame, action_id: str, test_set: str, *, keep_seed_reachable: bool = False
) -> tuple[list, list, np.ndarray, np.ndarray]:
    """(demo ids, scenario ids, (D, T) bool reachable, (T,) difficulty) of the crowd
    demonstrations of one action on its test scenarios of `test_set`; scenarios of difficulty 0
    (the seed already reaches them; the paper's sampler discards these) are left out unless
    `keep_seed_reachable` (the 2014 protocol keeps every file: each was generated with >= 1)."""
    r = reach.filter(
        (pl.col("action_id") == action_id)
        & (pl.col("purpose") == Purpose.TEST)
        & ~pl.col("is_seed")
        & (pl.col("provider") == Provider.CROWD_WORKER)
        & ((pl.col("difficulty") > 0) | keep_seed_reachable)
    )
    if test_set != "all":
        raise ValidationError(f"test_set={test_set!r}: only 'all' is defined")
    if r.height == 0:
        return [], [], np.zeros((0, 0), dtype=bool), np.zeros(0, dtype=np.int64)
    demos = r["demo_id"].unique().sort().to_list()
    scen = r.select("scenario_id", "difficulty").unique("scenario_id").sort("scenario_id")
    di = {d: i for i, d in enumerate(demos)}
    si = {s: i for i, s in enumerate(scen["scenario_id"].to_list())}
    mat = np.zeros((len(demos), len(si)), dtype=bool)
    rows = r["demo_id"].replace_strict(di, return_dtype=pl.Int64).to_numpy()
    cols = r["scenario_id"].replace_strict(si, return_dtype=pl.Int64).to_numpy()
    mat[rows, cols] = r["reachable"].to_numpy()
    return demos, list(si), mat, scen["difficulty"].to_numpy()


def _actions(reach: pl.DataFrame) -> list[str]:
    return reach["action_id"].unique().sort().to_list() if reach.height else []


def _strata(scenario_ids: list) -> np.ndarray | None:
    """(T,) the 2014 strata of the scenarios, or None unless every one is a 2014 file."""
    got = [scenario_stratum_2014(x) for x in scenario_ids]
    return None if not got or any(g is None for g in got) else np.array(got, dtype=np.int64)


def _protocol_matrices(part: pl.DataFrame, action: str, test_set: str):
    """(protocol, demo ids, scenario ids, (D, T) reachable, (T,) groups) for each protocol
    that applies to the action: `study_2014` first when its test scenarios are 2014 files."""
    out = []
    demos, scen, mat, _diff = crowd_matrix(part, action, test_set, keep_seed_reachable=True)
    strata = _strata(scen)
    if demos and strata is not None:
        out.append((PROTOCOL_2014, demos, scen, mat, strata))
    demos, scen, mat, diff = crowd_matrix(part, action, test_set)
    if demos and mat.shape[1]:
        out.append((PROTOCOL_OURS, demos, scen, mat, diff))
    return out


def build_generalization_curve(
    reach: Reach, *, resamples: int = CURVE_RESAMPLES, seed: int = CURVE_SEED
) -> pl.DataFrame:
    """Fig. 4: one row per (action, protocol, test set, group, n) with mean and std over
    resamples (module docstring: `study_2014` rows at the 2014 analysis' 10 sizes, grouped by
    stratum; `ours` at every n, grouped by our difficulty).
    `reach`: the table, or a `ReachByAction` reading one action at a time (same result)."""
    frames = []
    for a_i, action, part in _by_action(reach):
        for t_i, test_set in enumerate(TEST_SETS):
            matrices = _protocol_matrices(part, action, test_set)
            if t_i == len(TEST_SETS) - 1:
                del part  # (the next action's slice is read without this one held)
            for protocol, _demos, _scen, mat, groups in matrices:
                if protocol == PROTOCOL_2014:
                    rng = np.random.default_rng([seed, a_i, t_i, 2014])
                    c = generalization_curve_2014(mat, groups, runs=resamples, rng=rng)
                else:
                    rng = np.random.default_rng([seed, a_i, t_i])
                    c = generalization_curve(mat, groups, resamples=resamples, rng=rng)
                g, n = c.mean.shape
                frames.append(
                    pl.DataFrame(
                        {
                            "action_id": action,
                            "protocol": protocol,
                            "test_set": test_set,
                            "difficulty": np.repeat(c.difficulties, n),
                            "scenarios": np.repeat(c.scenarios, n),
                            "n": np.tile(c.n, g),
                            "mean": c.mean.ravel(),
                            "std": c.std.ravel(),
                            "resamples": resamples,
                            "seed": seed,
                        }
                    )
                )
    schema = {
        "action_id": pl.String,
        "protocol": pl.String,
        "test_set": pl.String,
        "difficulty": pl.Int64,
        "scenarios": pl.Int64,
        "n": pl.Int64,
        "mean": pl.Float64,
        "std": pl.Float64,
        "resamples": pl.Int64,
        "seed": pl.Int64,
    }
    return pl.concat(frames).cast(schema) if frames else pl.DataFrame(schema=schema)


def build_coverage(reach: Reach) -> pl.DataFrame:
    """Fig. 5: per (action, protocol, test set, group) the share of test scenarios reachable by
    the full crowd data, and the per-scenario share of crowd demonstrations reachable (mean,
    std); groups are strata (`study_2014`) or our difficulty (`ours`), module docstring.
    `reach`: the table, or a `ReachByAction` reading one action at a time (same result)."""
    rows = []
    for _a_i, action, part in _by_action(reach):
        for t_i, test_set in enumerate(TEST_SETS):
            matrices = _protocol_matrices(part, action, test_set)
            if t_i == len(TEST_SETS) - 1:
                del part  # (the next action's slice is read without this one held)
            for protocol, demos, _scen, mat, groups in matrices:
                c = coverage_by_difficulty(mat, groups)
                for i, d in enumerate(c.difficulties):
                    rows.append(
                        {
                            "action_id": action,
                            "protocol": protocol,
                            "test_set": test_set,
                            "difficulty": int(d),
                            "scenarios": int(c.scenarios[i]),
                            "demonstrations": len(demos),
                            "covered_share": float(c.covered_share[i]),
                            "demo_share_mean": float(c.demo_share_mean[i]),
                            "demo_share_std": float(c.demo_share_std[i]),
                        }
                    )
    schema = {
        "action_id": pl.String,
        "protocol": pl.String,
        "test_set": pl.String,
        "difficulty": pl.Int64,
        "scenarios": pl.Int64,
        "demonstrations": pl.Int64,
        "covered_share": pl.Float64,
        "demo_share_mean": pl.Float64,
        "demo_share_std": pl.Float64,
    }
    return pl.DataFrame(rows, schema=schema)


def _frame_kind(frame: str) -> str:
    return {"previous": "step"}.get(frame, frame)


def score_function_of(demos: pl.DataFrame) -> scoring.ScoreFunction:
    """The score variant for an action's demonstrations: its study's (`SCORE_FUNCTION_OF_STUDY`),
    else `PAPER_EQUATIONS`."""
    if "study_id" in demos.columns:
        for study in demos["study_id"].drop_nulls().unique().sort().to_list():
            if study in SCORE_FUNCTION_OF_STUDY:
                return SCORE_FUNCTION_OF_STUDY[study]
    return scoring.PAPER_EQUATIONS


def _demo_scores(
    demos: pl.DataFrame,
    fixes: pl.DataFrame,
    action: str,
    seed_id: str,
    crowd: list[str],
    fn: scoring.ScoreFunction = scoring.PAPER_EQUATIONS,
) -> dict:
    """s_o, s_d, s_c of each crowd demonstration under the variant `fn` (in its orientation;
    scenario-independent: they read relative poses)."""
    d = demos.filter(pl.col("action_id") == action)
    seed = d.filter(pl.col("demo_id") == seed_id).sort("arm", "step_index")
    seed_ids = seed["step_id"].to_list()
    k = len(seed_ids)
    n = len(crowd)
    demo_poses = np.full((n, k, 7), np.nan)
    present = np.zeros((n, k), dtype=bool)
    n_added = np.zeros(n, dtype=np.int64)
    widest = cast("int | None", d.group_by("demo_id").len()["len"].max())  # steps of one demonstration
    sc_poses = np.full((n, max(1, widest or 1), 7), np.nan)
    sc_kinds = np.full(sc_poses.shape[:2], "base", dtype=object)
    sc_present = np.zeros(sc_poses.shape[:2], dtype=bool)
    seed_frames = dict(zip(seed["step_id"].to_list(), seed["frame"].to_list(), strict=True))
    # one sorted frame sliced per demonstration (not a polars group per demonstration, whose
    # per-frame overhead is gigabytes for a 100x crowd)
    mine = d.filter(pl.col("demo_id").is_in(crowd)).sort("demo_id", "arm", "step_index")
    all_ids = mine["demo_id"].to_numpy()
    starts = np.searchsorted(all_ids, np.array(crowd, dtype=object), side="left")
    ends = np.searchsorted(all_ids, np.array(crowd, dtype=object), side="right")
    step_col, frame_col = mine["step_id"].to_list(), mine["frame"].to_list()
    pose_all = mine.select(POSE).to_numpy()
    for i, (a, b) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        ids = step_col[a:b]
        arr = pose_all[a:b]
        frames = frame_col[a:b]
        pos = {s: j for j, s in enumerate(ids)}
        for j, sid in enumerate(seed_ids):
            if sid in pos and frames[pos[sid]] == seed_frames[sid]:  # a re-framed step counts as unmatched
                demo_poses[i, j] = arr[pos[sid]]
                present[i, j] = True
        n_added[i] = sum(1 for s in ids if s not in seed_frames)
        sc_poses[i, : len(ids)] = arr
        sc_kinds[i, : len(ids)] = [_frame_kind(f) for f in frames]
        sc_present[i, : len(ids)] = True
    s_d, s_c = fn.scores(
        seed.select(POSE).to_numpy(),
        demo_poses,
        np.array([_frame_kind(f) for f in seed["frame"].to_list()]),
        present=present,
        n_added=n_added,
        sc_poses=np.nan_to_num(sc_poses, nan=0.0)
        + np.where(sc_present[..., None], 0, [0, 0, 0, 0, 0, 0, 1.0]),
        sc_kinds=sc_kinds.astype(str),
        sc_present=sc_present,
    )
    s_o = np.full(n, np.nan)
    if fixes.height:
        where = {x: i for i, x in enumerate(crowd)}  # (not list.index: quadratic in the crowd)
        f = fixes.filter(pl.col("demo_id").is_in(crowd)).unique("demo_id", keep="last")
        for (scale,), part in f.group_by(["confidence_scale"]):
            vals = scoring.s_o(part["confidence"].to_numpy(), scale)
            idx = [where[x] for x in part["demo_id"].to_list()]
            s_o[idx] = vals
    return {"s_o": s_o, "s_d": s_d, "s_c": s_c}


SCORE_NAMES = ("s_o", "s_d", "s_c")
RANKING_COLUMNS = {
    "action_id": pl.String,
    "scenario_id": pl.String,
    "demo_id": pl.String,
    "difficulty": pl.Int64,
    "test_stratum": pl.Int64,
    "stratum_2014": pl.Int64,
    "score_function": pl.String,
    "s_o": pl.Float64,
    "s_d": pl.Float64,
    "s_c": pl.Float64,
    "rank_s_o": pl.Int64,
    "rank_s_d": pl.Int64,
    "rank_s_c": pl.Int64,
    "tie_s_o": pl.Int64,
    "tie_s_d": pl.Int64,
    "tie_s_c": pl.Int64,
}


def _tie_sizes(values: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """(D, S) for each reachable pair, how many demonstrations reachable in that scenario share
    the demonstration's exact score (1 = no tie; NaN scores tie with each other)."""
    key = np.unique(np.nan_to_num(values, nan=np.inf), return_inverse=True)[1]  # (D,)
    onehot = np.zeros((len(values), key.max(initial=-1) + 1))
    onehot[np.arange(len(values)), key] = 1.0
    per_value = onehot.T @ mat.astype(np.float64)  # (V, S) reachable demos per score value
    return np.where(mat, per_value[key], 0).astype(np.int64)


def build_score_ranking(
    reach: Reach,
    demos: pl.DataFrame | Callable[[str], pl.DataFrame],
    fixes: pl.DataFrame,
    *,
    seed: int = RANKING_SEED,
) -> pl.DataFrame:
    """Every reachable (crowd demonstration, test scenario) pair with s_o, s_d, s_c and the rank
    1 .. of the demonstration in the scenario under each score, in the action's score variant
    (`score_function`: `STUDY_CODE_2014` for the 2014 study, lower s_d / s_c = better, ties at
    random; else `PAPER_EQUATIONS`, higher = better, s_o's ties by s_d), remaining ties by a
    random key from a Generator seeded with `seed` (`pbd_model.scoring.select_top_k`).
    `tie_<score>` counts the demonstrations reachable in the scenario with the same score (> 1:
    the rank among them was drawn at random).

    Args:
        reach: the table, or a `ReachByAction` reading one action at a time (same result).
        demos: the `demonstrations` table (at least `SCORE_DEMO_COLUMNS`), or action id -> that
            action's rows (read when the action's turn comes).
        fixes: the `FixSubmitted` events (confidence for s_o).
    """
    frames = []
    for a_i, action, part in _by_action(reach):
        r = part.filter((pl.col("action_id") == action) & (pl.col("purpose") == Purpose.TEST))
        seeds = r.filter(pl.col("is_seed"))["demo_id"].unique().to_list()
        if not seeds:
            continue
        # the 2014 files: every test scenario (each was generated with >= 1 unreachable seed
        # pose, and a physical test may be one the seed reaches by our engine); else those the
        # seed does not reach
        crowd, scen, mat, diff = crowd_matrix(part, action, "all", keep_seed_reachable=True)
        if _strata(scen) is None:
            crowd, scen, mat, diff = crowd_matrix(part, action, "all")
        del part
        if not crowd:
            continue
        strata = dict(r.filter(pl.col("is_seed")).select("scenario_id", "test_stratum").iter_rows())
        del r
        action_demos = demos if isinstance(demos, pl.DataFrame) else demos(action)
        fn = score_function_of(action_demos.filter(pl.col("action_id") == action))
        scores = _demo_scores(action_demos, fixes, action, seeds[0], crowd, fn)
        del action_demos
        ranks, ties = {}, {}
        for s_i, name in enumerate(SCORE_NAMES):
            rng = np.random.default_rng([seed, a_i, s_i])
            key = fn.ranking_key(scores[name], name)
            top = scoring.select_top_k(key, fn.tiebreak(name, scores["s_d"]), mat, len(crowd), rng)  # (S, D)
            rank = np.zeros_like(mat, dtype=np.int64)  # (D, S); 0 = not reachable
            srow, pos = np.nonzero(top >= 0)
            rank[top[srow, pos], srow] = pos + 1
            ranks[name] = rank
            ties[name] = _tie_sizes(scores[name], mat)
        di, si = np.nonzero(mat)
        sid = np.array(scen, dtype=object)[si]
        frames.append(
            pl.DataFrame(
                {
                    "action_id": action,
                    "scenario_id": sid,
                    "demo_id": np.array(crowd, dtype=object)[di],
                    "difficulty": diff[si],
                    "test_stratum": [strata.get(x) for x in sid],
                    "stratum_2014": [scenario_stratum_2014(x) for x in sid],
                    "score_function": fn.name,
                    **{name: scores[name][di] for name in SCORE_NAMES},
                    **{f"rank_{name}": ranks[name][di, si] for name in SCORE_NAMES},
                    **{f"tie_{name}": ties[name][di, si] for name in SCORE_NAMES},
                },
                schema_overrides={"stratum_2014": pl.Int64, "test_stratum": pl.Int64},
            )
        )
    schema = RANKING_COLUMNS
    return pl.concat(frames).cast(schema) if frames else pl.DataFrame(schema=schema)


def top1_ties(ranking: pl.DataFrame, scenario_ids: list[str] | None = None) -> pl.DataFrame:
    """Per (action, score): test scenarios with a reachable demonstration, and how many of them
    had their top-1 pick tied with another reachable demonstration (drawn at random among them);
    over `scenario_ids` only when given (e.g. the physical tests' scenarios)."""
    schema = {"action_id": pl.String, "score": pl.String, "scenarios": pl.Int64, "tied_top1": pl.Int64}
    if ranking.height == 0:
        return pl.DataFrame(schema=schema)
    r = ranking if scenario_ids is None else ranking.filter(pl.col("scenario_id").is_in(scenario_ids))
    parts = [
        r.filter(pl.col(f"rank_{name}") == 1)
        .group_by("action_id")
        .agg(scenarios=pl.len(), tied_top1=(pl.col(f"tie_{name}") > 1).sum())
        .with_columns(score=pl.lit(name))
        for name in SCORE_NAMES
    ]
    return pl.concat(parts).select([pl.col(c).cast(t) for c, t in schema.items()]).sort("action_id", "score")


SUCCESS_COLUMNS = {
    "action_id": pl.String,
    "scenario_id": pl.String,
    "test_id": pl.String,
    "score": pl.String,
    "rank": pl.Int64,
    "demo_id": pl.String,
    "demo_source": pl.String,
    "tied": pl.Int64,
    "reachable_demos": pl.Int64,
    "score_function": pl.String,
    "outcome": pl.String,
    "success": pl.Boolean,
    "source": pl.String,
    "difficulty": pl.Int64,
    "stratum_2014": pl.Int64,
    "our_rank": pl.Int64,
}


def build_success_tests(
    executions: pl.DataFrame, ranking: pl.DataFrame, scenarios: pl.DataFrame
) -> pl.DataFrame:
    """Fig. 6: every recorded execution chosen by a score (physical success tests, simulated
    executions), with its action, test and scenario, and the demonstration it executed.

    `demo_id` is the execution's own when recorded (`demo_source = "recorded"`); the 2014
    physical tests do not record it, so it is reconstructed (`"reconstructed"`) as the 2014 code
    chose it: the demonstrations reachable in the test's scenario ranked by the score (our
    `score_ranking`, in the action's score variant), the rank-r execution ran the r-th. `tied`
    is the number of reachable demonstrations sharing that one's score: above 1 the 2014 code
    drew among them at random and the reconstruction is one of `tied` equally likely picks.
    Null `demo_source`: fewer than r demonstrations reachable by our engine (or no scenario).
    `our_rank` is our rank of the executed demonstration under the same score.

    `action_id` is the execution's own when the event carries one, else its scenario's;
    `test_id` its `test_number` when carried, else its scenario id (one test = one scenario,
    ranks 1 .. 5 within it)."""
    if executions.height == 0:
        return pl.DataFrame(schema=SUCCESS_COLUMNS)
    e = executions.filter(pl.col("score").is_in(list(SCORE_NAMES)))
    for name, dtype in (("action_id", pl.String), ("test_number", pl.Int64), ("demo_id", pl.String)):
        if name not in e.columns:
            e = e.with_columns(pl.lit(None, dtype=dtype).alias(name))
    act = scenarios.unique("scenario_id").select("scenario_id", scenario_action=pl.col("action_id"))
    if ranking.height == 0:
        ranking = pl.DataFrame(schema=RANKING_COLUMNS)
    if "score_function" not in ranking.columns:
        ranking = ranking.with_columns(score_function=pl.lit(None, dtype=pl.String))
    long = pl.concat(
        [
            ranking.select(
                "scenario_id",
                "demo_id",
                "difficulty",
                "score_function",
                score=pl.lit(name),
                our_rank=pl.col(f"rank_{name}"),
                tied=pl.col(f"tie_{name}") if f"tie_{name}" in ranking.columns else pl.lit(None, pl.Int64),
            )
            for name in SCORE_NAMES
        ]
    )
    per_scenario = ranking.group_by("scenario_id").agg(
        reachable_demos=pl.len(), scenario_difficulty=pl.col("difficulty").first()
    )
    chosen = long.select(
        "scenario_id", "score", rank="our_rank", chosen_demo="demo_id", chosen_tied="tied",
        chosen_fn="score_function",
    )
    out = (
        e.join(act, on="scenario_id", how="left")
        .join(chosen, on=["scenario_id", "score", "rank"], how="left")
        .with_columns(
            demo_source=pl.when(pl.col("demo_id").is_not_null())
            .then(pl.lit("recorded"))
            .when(pl.col("chosen_demo").is_not_null())
            .then(pl.lit("reconstructed")),
            demo_id=pl.coalesce("demo_id", "chosen_demo"),
        )
        .join(long.drop("difficulty"), on=["scenario_id", "demo_id", "score"], how="left")
        .join(per_scenario, on="scenario_id", how="left")
        .with_columns(
            action_id=pl.coalesce("action_id", "scenario_action"),
            test_id=pl.coalesce(pl.col("test_number").cast(pl.String), "scenario_id"),
            success=pl.col("outcome") == "success",
            difficulty=pl.col("scenario_difficulty"),
            score_function=pl.coalesce("score_function", "chosen_fn"),
            stratum_2014=pl.col("scenario_id").map_elements(scenario_stratum_2014, return_dtype=pl.Int64),
            reachable_demos=pl.col("reachable_demos").fill_null(0),
        )
    )
    return out.select([pl.col(c).cast(t) for c, t in SUCCESS_COLUMNS.items()]).sort(
        "action_id", "score", "test_id", "rank"
    )


AGREEMENT_COLUMNS = {
    "action_id": pl.String,
    "which": pl.String,
    "repeated": pl.Int64,
    "agreements": pl.Int64,
    "conflicts": pl.Int64,
}


def execution_agreement(tests: pl.DataFrame) -> pl.DataFrame:
    """Per action: demonstrations executed more than once in one test (in two or more score
    blocks, or ranks), how many of them had the same outcome every time (agreements) and how
    many did not (conflicts): a check of the reconstruction, since one demonstration in one
    layout should succeed or fail alike. `which`: "all" executions with a demonstration, or
    "untied" (only reconstructions whose pick was not a random draw among tied scores)."""
    if tests.height == 0:
        return pl.DataFrame(schema=AGREEMENT_COLUMNS)
    parts = []
    for which, rows in (
        ("all", tests.filter(pl.col("demo_id").is_not_null())),
        ("untied", tests.filter(pl.col("demo_id").is_not_null() & (pl.col("tied").fill_null(1) == 1))),
    ):
        rep = (
            rows.group_by("action_id", "test_id", "demo_id")
            .agg(n=pl.len(), outcomes=pl.col("outcome").n_unique())
            .filter(pl.col("n") > 1)
        )
        parts.append(
            rep.group_by("action_id").agg(
                repeated=pl.len(),
                agreements=(pl.col("outcomes") == 1).sum(),
                conflicts=(pl.col("outcomes") > 1).sum(),
            ).with_columns(which=pl.lit(which))
        )
    out = pl.concat(parts)
    return out.select([pl.col(c).cast(t) for c, t in AGREEMENT_COLUMNS.items()]).sort("action_id", "which")


def build_confidence_vs_difficulty(
    fixes: pl.DataFrame, tasks: pl.DataFrame, reach: pl.DataFrame, scenarios: pl.DataFrame
) -> pl.DataFrame:
    """Fig. 9: fixes per (action, protocol, difficulty of the query scenario, confidence bin of 10 %).

    Two protocols, as Figs. 4 and 5: `study_2014` groups a fix by its query file's stratum
    (`experimentN/objects/ActionK` copies a generated file of target `stratum_2014(K)`: the
    2014 analysis' "start number of unreachable poses"); `ours` by the seed's unreachable steps
    in the query scenario from our engine, falling back to the recorded difficulty. Fixes whose
    scenario is not a 2014 file have no `study_2014` row. Ordinal confidences are mapped by s_o
    to percent."""
    schema = {
        "action_id": pl.String,
        "protocol": pl.String,
        "difficulty": pl.Int64,
        "bin_low": pl.Float64,
        "bin_high": pl.Float64,
        "fixes": pl.Int64,
    }
    if fixes.height == 0 or tasks.height == 0:
        return pl.DataFrame(schema=schema)
    seed_diff = reach.filter(pl.col("is_seed")).select("scenario_id", "difficulty")
    scen = scenarios.unique("scenario_id").select("scenario_id", "action_id", "difficulty_recorded")
    f = (
        fixes.select("task_id", "demo_id", "confidence", "confidence_scale")
        .join(tasks.select("task_id", "scenario_id"), on="task_id", how="left")
        .join(scen, on="scenario_id", how="left")
        .join(seed_diff, on="scenario_id", how="left")
        .with_columns(difficulty=pl.coalesce("difficulty", "difficulty_recorded"))
    )
    strata = f.with_columns(
        difficulty=pl.col("scenario_id").map_elements(scenario_stratum_2014, return_dtype=pl.Int64),
        protocol=pl.lit(PROTOCOL_2014),
    )
    both = pl.concat([strata, f.with_columns(protocol=pl.lit(PROTOCOL_OURS))], how="diagonal_relaxed")
    rows = []
    for (action, protocol, scale), part in both.filter(pl.col("difficulty").is_not_null()).group_by(
        ["action_id", "protocol", "confidence_scale"]
    ):
        pct = scoring.s_o(part["confidence"].to_numpy(), scale) * 100.0
        ok = np.isfinite(pct)
        levels, counts = confidence_histogram(part["difficulty"].to_numpy()[ok], pct[ok])
        for gi, lvl in enumerate(levels):
            for b in range(10):
                rows.append(
                    {
                        "action_id": action,
                        "protocol": protocol,
                        "difficulty": int(lvl),
                        "bin_low": 10.0 * b,
                        "bin_high": 10.0 * (b + 1),
                        "fixes": int(counts[gi, b]),
                    }
                )
    out = pl.DataFrame(rows, schema=schema)
    return (
        out.group_by("action_id", "protocol", "difficulty", "bin_low", "bin_high")
        .agg(pl.col("fixes").sum())
        .sort("action_id", "protocol", "difficulty", "bin_low")
    )


def strata_agreement(reach: pl.DataFrame) -> pl.DataFrame:
    """Per action: test scenarios that are 2014 files (`tests`), of them those whose seed
    difficulty by our engine equals the file's target (`equal`), and the seed-reachable ones.
    `reach`: at least action_id, scenario_id, purpose, is_seed, difficulty."""
    schema = {"action_id": pl.String, "tests": pl.Int64, "equal": pl.Int64, "seed_reachable": pl.Int64}
    if reach.height == 0:
        return pl.DataFrame(schema=schema)
    seeds = reach.filter((pl.col("purpose") == "test") & pl.col("is_seed")).unique("scenario_id")
    seeds = seeds.with_columns(
        target=pl.col("scenario_id").map_elements(scenario_stratum_2014, return_dtype=pl.Int64)
    ).filter(pl.col("target").is_not_null())
    out = seeds.group_by("action_id").agg(
        tests=pl.len(),
        equal=(pl.col("difficulty") == pl.col("target")).sum(),
        seed_reachable=(pl.col("difficulty") == 0).sum(),
    )
    return out.select([pl.col(c).cast(t) for c, t in schema.items()]).sort("action_id")


def report_summaries(tables: dict[str, pl.DataFrame]) -> dict[str, pl.DataFrame]:
    """The summaries the report shows beside the derived tables: `execution_agreement` and
    `top1_ties` (over the physical tests' scenarios when there are any) of `success_tests` and
    `score_ranking`, `strata_agreement` of `reachability`; missing inputs give no summary."""
    out: dict[str, pl.DataFrame] = {}
    tests = tables.get("success_tests")
    if tests is not None and tests.height and "demo_source" in tests.columns:
        out["execution_agreement"] = execution_agreement(tests)
    ranking = tables.get("score_ranking")
    if ranking is not None and ranking.height and "tie_s_o" in ranking.columns:
        phys = (
            tests.filter(pl.col("source") == "physical")["scenario_id"].drop_nulls().unique().to_list()
            if tests is not None and tests.height
            else []
        )
        out["top1_ties"] = top1_ties(ranking, phys) if phys else top1_ties(ranking)
    reach = tables.get("reachability")
    if reach is not None and reach.height:
        out["strata_agreement"] = strata_agreement(reach)
    return out
