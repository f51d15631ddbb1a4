"""The crowd-fixes analyses on the reachability matrix (Figs. 4, 5, 6 and 9): thin table work in
polars around `pbd_model.analysis` and `pbd_model.scoring`.

Crowd demonstrations are the action's demonstrations provided by crowd workers (fixes); seeds,
local users' and adaptation sessions are not part of these figures. Figures use every
test scenario (`test_set = "all"`; see `assets.reachability` on the 2014 test strata), grouped by
the difficulty the engine computes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import polars as pl

from pbd_model import scoring
from pbd_model.analysis import confidence_histogram, coverage_by_difficulty, generalization_curve
from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS, Provider, Purpose

__all__ = [
    "CURVE_RESAMPLES",
    "CURVE_SEED",
    "FIGURE_COLUMNS",
    "RANKING_SEED",
    "ReachByAction",
    "build_confidence_vs_difficulty",
    "build_coverage",
    "build_generalization_curve",
    "build_score_ranking",
    "build_success_tests",
    "crowd_matrix",
]

CURVE_RESAMPLES = 100  # the paper's 100 random draws
CURVE_SEED = 20140301  # explicit seed of the curve's Generator (reproducible figures)
RANKING_SEED = 6  # explicit seed of the random tie-break key of the score rankings
TEST_SETS = ("all",)  # the column stays so that subsets can be added without a schema change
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
SCORE_DEMO_COLUMNS = ("action_id", "demo_id", "arm", "step_index", "step_id", "frame", *POSE)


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
    reach: pl.DataFrame, action_id: str, test_set: str
) -> tuple[list, list, np.ndarray, np.ndarray]:
    """(demo ids, scenario ids, (D, T) bool reachable, (T,) difficulty) of the crowd
    demonstrations of one action on its test scenarios of `test_set`; scenarios of difficulty 0
    (the seed already reaches them; the paper's sampler discards these) are left out."""
    r = reach.filter(
        (pl.col("action_id") == action_id)
        & (pl.col("purpose") == Purpose.TEST)
        & ~pl.col("is_seed")
        & (pl.col("provider") == Provider.CROWD_WORKER)
        & (pl.col("difficulty") > 0)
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


def build_generalization_curve(
    reach: Reach, *, resamples: int = CURVE_RESAMPLES, seed: int = CURVE_SEED
) -> pl.DataFrame:
    """Fig. 4: one row per (action, test set, difficulty, n) with mean and std over resamples.
    `reach`: the table, or a `ReachByAction` reading one action at a time (same result)."""
    frames = []
    for a_i, action, part in _by_action(reach):
        for t_i, test_set in enumerate(TEST_SETS):
            demos, _s, mat, diff = crowd_matrix(part, action, test_set)
            if t_i == len(TEST_SETS) - 1:
                del part  # (the next action's slice is read without this one held)
            if not demos or mat.shape[1] == 0:
                continue
            rng = np.random.default_rng([seed, a_i, t_i])
            c = generalization_curve(mat, diff, resamples=resamples, rng=rng)
            g, n = c.mean.shape
            frames.append(
                pl.DataFrame(
                    {
                        "action_id": action,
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
    """Fig. 5: per (action, test set, difficulty) the share of test scenarios reachable by the
    full crowd data, and the per-scenario share of crowd demonstrations reachable (mean, std).
    `reach`: the table, or a `ReachByAction` reading one action at a time (same result)."""
    rows = []
    for _a_i, action, part in _by_action(reach):
        for t_i, test_set in enumerate(TEST_SETS):
            demos, _s, mat, diff = crowd_matrix(part, action, test_set)
            if t_i == len(TEST_SETS) - 1:
                del part  # (the next action's slice is read without this one held)
            if not demos or mat.shape[1] == 0:
                continue
            c = coverage_by_difficulty(mat, diff)
            for i, d in enumerate(c.difficulties):
                rows.append(
                    {
                        "action_id": action,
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


def _demo_scores(
    demos: pl.DataFrame, fixes: pl.DataFrame, action: str, seed_id: str, crowd: list[str]
) -> dict:
    """s_o, s_d, s_c of each crowd demonstration (scenario-independent: they read relative poses)."""
    d = demos.filter(pl.col("action_id") == action)
    seed = d.filter(pl.col("demo_id") == seed_id).sort("arm", "step_index")
    seed_ids = seed["step_id"].to_list()
    k = len(seed_ids)
    n = len(crowd)
    demo_poses = np.full((n, k, 7), np.nan)
    present = np.zeros((n, k), dtype=bool)
    n_added = np.zeros(n, dtype=np.int64)
    sc_poses = np.full((n, max(1, d.group_by("demo_id").len()["len"].max() or 1), 7), np.nan)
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
    s_d = scoring.s_d(
        seed.select(POSE).to_numpy(),
        demo_poses,
        np.array([_frame_kind(f) for f in seed["frame"].to_list()]),
        present=present,
        n_added=n_added,
    )
    s_c = scoring.s_c(
        np.nan_to_num(sc_poses, nan=0.0) + np.where(sc_present[..., None], 0, [0, 0, 0, 0, 0, 0, 1.0]),
        sc_kinds.astype(str),
        present=sc_present,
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


def build_score_ranking(
    reach: Reach,
    demos: pl.DataFrame | Callable[[str], pl.DataFrame],
    fixes: pl.DataFrame,
    *,
    seed: int = RANKING_SEED,
) -> pl.DataFrame:
    """Every reachable (crowd demonstration, test scenario) pair with s_o, s_d, s_c and the rank
    1 .. of the demonstration in the scenario under each score (`pbd_model.scoring.select_top_k`:
    higher first, ties by s_d, then a random key from a Generator seeded with `seed`).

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
        crowd, scen, mat, diff = crowd_matrix(part, action, "all")
        del part
        if not crowd:
            continue
        strata = dict(r.filter(pl.col("is_seed")).select("scenario_id", "test_stratum").iter_rows())
        del r
        action_demos = demos if isinstance(demos, pl.DataFrame) else demos(action)
        scores = _demo_scores(action_demos, fixes, action, seeds[0], crowd)
        del action_demos
        ranks = {}
        for s_i, name in enumerate(("s_o", "s_d", "s_c")):
            rng = np.random.default_rng([seed, a_i, s_i])
            top = scoring.select_top_k(scores[name], scores["s_d"], mat, len(crowd), rng)  # (S, D)
            rank = np.zeros_like(mat, dtype=np.int64)  # (D, S); 0 = not reachable
            srow, pos = np.nonzero(top >= 0)
            rank[top[srow, pos], srow] = pos + 1
            ranks[name] = rank
        di, si = np.nonzero(mat)
        frames.append(
            pl.DataFrame(
                {
                    "action_id": action,
                    "scenario_id": np.array(scen, dtype=object)[si],
                    "demo_id": np.array(crowd, dtype=object)[di],
                    "difficulty": diff[si],
                    "test_stratum": [strata.get(x) for x in np.array(scen, dtype=object)[si]],
                    **{name: scores[name][di] for name in ("s_o", "s_d", "s_c")},
                    **{f"rank_{name}": ranks[name][di, si] for name in ("s_o", "s_d", "s_c")},
                }
            )
        )
    schema = {
        "action_id": pl.String,
        "scenario_id": pl.String,
        "demo_id": pl.String,
        "difficulty": pl.Int64,
        "test_stratum": pl.Int64,
        "s_o": pl.Float64,
        "s_d": pl.Float64,
        "s_c": pl.Float64,
        "rank_s_o": pl.Int64,
        "rank_s_d": pl.Int64,
        "rank_s_c": pl.Int64,
    }
    return pl.concat(frames).cast(schema) if frames else pl.DataFrame(schema=schema)


SUCCESS_COLUMNS = {
    "action_id": pl.String,
    "scenario_id": pl.String,
    "test_id": pl.String,
    "score": pl.String,
    "rank": pl.Int64,
    "demo_id": pl.String,
    "outcome": pl.String,
    "success": pl.Boolean,
    "source": pl.String,
    "difficulty": pl.Int64,
    "our_rank": pl.Int64,
}


def build_success_tests(
    executions: pl.DataFrame, ranking: pl.DataFrame, scenarios: pl.DataFrame
) -> pl.DataFrame:
    """Fig. 6: every recorded execution chosen by a score (physical success tests, simulated
    executions), with its action and test, and the rank our ranking gives the same
    demonstration in the same scenario under the same score (null when the execution does not
    name them, as in the 2014 files, or when the pair is not reachable for us).

    `action_id` is the execution's own when the event carries one, else its scenario's;
    `test_id` its `test_number` when carried, else its scenario id (one test = one scenario,
    ranks 1 .. 5 within it)."""
    if executions.height == 0:
        return pl.DataFrame(schema=SUCCESS_COLUMNS)
    e = executions.filter(pl.col("score").is_in(["s_o", "s_d", "s_c"]))
    if "action_id" not in e.columns:
        e = e.with_columns(action_id=pl.lit(None, dtype=pl.String))
    if "test_number" not in e.columns:
        e = e.with_columns(test_number=pl.lit(None, dtype=pl.Int64))
    act = scenarios.unique("scenario_id").select("scenario_id", scenario_action=pl.col("action_id"))
    long = ranking.unpivot(
        index=["scenario_id", "demo_id", "difficulty"],
        on=["rank_s_o", "rank_s_d", "rank_s_c"],
        variable_name="score",
        value_name="our_rank",
    ).with_columns(pl.col("score").str.replace("rank_", ""))
    out = (
        e.join(act, on="scenario_id", how="left")
        .join(long, on=["scenario_id", "demo_id", "score"], how="left")
        .with_columns(
            action_id=pl.coalesce("action_id", "scenario_action"),
            test_id=pl.coalesce(pl.col("test_number").cast(pl.String), "scenario_id"),
            success=pl.col("outcome") == "success",
        )
    )
    return out.select([pl.col(c).cast(t) for c, t in SUCCESS_COLUMNS.items()]).sort(
        "action_id", "score", "test_id", "rank"
    )


def build_confidence_vs_difficulty(
    fixes: pl.DataFrame, tasks: pl.DataFrame, reach: pl.DataFrame, scenarios: pl.DataFrame
) -> pl.DataFrame:
    """Fig. 9: fixes per (action, difficulty of the query scenario, confidence bin of 10 %).

    Difficulty is the seed's unreachable steps in the fix's query scenario from our engine,
    falling back to the recorded difficulty; ordinal confidences are mapped by s_o to percent."""
    schema = {
        "action_id": pl.String,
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
        .filter(pl.col("difficulty").is_not_null())
    )
    rows = []
    for (action, scale), part in f.group_by(["action_id", "confidence_scale"]):
        pct = scoring.s_o(part["confidence"].to_numpy(), scale) * 100.0
        ok = np.isfinite(pct)
        levels, counts = confidence_histogram(part["difficulty"].to_numpy()[ok], pct[ok])
        for gi, lvl in enumerate(levels):
            for b in range(10):
                rows.append(
                    {
                        "action_id": action,
                        "difficulty": int(lvl),
                        "bin_low": 10.0 * b,
                        "bin_high": 10.0 * (b + 1),
                        "fixes": int(counts[gi, b]),
                    }
                )
    out = pl.DataFrame(rows, schema=schema)
    return (
        out.group_by("action_id", "difficulty", "bin_low", "bin_high")
        .agg(pl.col("fixes").sum())
        .sort("action_id", "difficulty", "bin_low")
    )
