"""`step_reachability`: per step reachable or not and why, at the documented grain."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from assets.projections import RESOLVED_COLUMNS
from assets.step_reachability import STEP_REACHABILITY_COLUMNS, build_step_reachability


def _ball(arm: str, poses: np.ndarray):
    """Reachable within 1 m of the origin; beyond, 'reach' by the distance past 1 m."""
    d = np.linalg.norm(poses[:, :3], axis=1)
    ok = d <= 1.0
    kind = ["reachable" if o else "reach" for o in ok]
    detail = ["" if o else f"outside the arm's reach by {x - 1:.3g} m" for o, x in zip(ok, d, strict=True)]
    return ok, kind, detail, np.where(ok, np.nan, d - 1.0), [() for _ in ok]


def _rows(demo: str, scenario: str, xs: list[float]) -> pl.DataFrame:
    n = len(xs)
    return pl.DataFrame({
        "action_id": ["a1"] * n, "demo_id": [demo] * n, "scenario_id": [scenario] * n,
        "arm": ["right"] * n, "step_index": list(range(n)), "step_id": [f"right/{i}" for i in range(n)],
        "x": xs, "y": [0.0] * n, "z": [0.0] * n, "qx": [0.0] * n, "qy": [0.0] * n, "qz": [0.0] * n,
        "qw": [1.0] * n,
    }).select([pl.col(c).cast(t) for c, t in RESOLVED_COLUMNS.items()])


def test_the_grain_is_seed_everywhere_fix_in_its_scenario_and_only_misses_elsewhere() -> None:
    scenarios = pl.DataFrame({"scenario_id": ["t1", "t2", "q1"], "purpose": ["test", "test", "query"]})
    figures = pl.concat([
        _rows("seed", "t1", [0.5, 1.5]), _rows("seed", "t2", [0.5, 0.9]), _rows("seed", "q1", [2.0, 0.1]),
        _rows("fix", "q1", [0.2, 1.2]),
    ])
    matrix = [pl.concat([_rows("seed", "t1", [0.5, 1.5]), _rows("fix", "t1", [1.1, 0.3]),
                         _rows("fix", "t2", [0.3, 0.4]), _rows("fix", "q1", [0.2, 1.2])])]
    out = build_step_reachability(figures, matrix, pl.DataFrame(), scenarios, "a1", "seed", _ball)
    assert out.schema == pl.Schema(STEP_REACHABILITY_COLUMNS)
    grains = dict(out.group_by("grain").len().iter_rows())
    assert grains == {"seed": 6, "own_scenario": 2, "unreachable": 1}
    miss = out.filter(pl.col("grain") == "unreachable").row(0, named=True)
    assert (miss["demo_id"], miss["scenario_id"], miss["step_id"], miss["reachable"]) == \
        ("fix", "t1", "right/0", False)
    assert miss["reason_kind"] == "reach" and abs(miss["reach_m"] - 0.1) < 1e-9
    assert "0.1 m" in miss["reason_detail"]
    ok_rows = out.filter(pl.col("reachable"))
    assert ok_rows["reason_kind"].null_count() == ok_rows.height
    assert ok_rows["reach_m"].null_count() == ok_rows.height
    seed = out.filter(pl.col("grain") == "seed")
    assert seed["is_seed"].all() and not out.filter(pl.col("demo_id") == "fix")["is_seed"].any()
    # the seed's misses per test scenario are its difficulty
    diff = dict(seed.filter(pl.col("purpose") == "test").group_by("scenario_id")
                .agg((~pl.col("reachable")).sum()).iter_rows())
    assert diff == {"t1": 1, "t2": 0}


def test_nothing_to_solve_gives_an_empty_table_of_the_schema() -> None:
    empty = pl.DataFrame(schema=RESOLVED_COLUMNS)
    out = build_step_reachability(empty, (), pl.DataFrame(), pl.DataFrame(
        {"scenario_id": [], "purpose": []}, schema={"scenario_id": pl.String, "purpose": pl.String}),
        "a1", None, _ball)
    assert out.height == 0 and out.schema == pl.Schema(STEP_REACHABILITY_COLUMNS)


def test_a_pose_seen_before_is_not_solved_again() -> None:
    from assets.step_reachability import ReasonCache

    calls = []

    def counting(arm, poses):
        calls.append(len(poses))
        return _ball(arm, poses)

    cache = ReasonCache(counting)
    p = np.array([[0.5, 0, 0, 0, 0, 0, 1], [1.5, 0, 0, 0, 0, 0, 1], [0.5, 0, 0, 0, 0, 0, 1]])
    c, pos = cache.lookup("right", p)
    assert calls == [2] and c["ok"][pos].tolist() == [True, False, True]
    q = np.array([[1.5, 0, 0, 0, 0, 0, 1], [2.5, 0, 0, 0, 0, 0, 1]])
    c, pos = cache.lookup("right", q)
    assert calls == [2, 1] and c["ok"][pos].tolist() == [False, False]
    assert c["reach_m"][pos] == pytest.approx([0.5, 1.5])
    small = ReasonCache(counting, cap=1)  # beyond the cap: answered, not remembered
    c, pos = small.lookup("right", p)
    assert c["ok"][pos].tolist() == [True, False, True]


def test_reachability_counts_spare_the_solve_of_steps_they_prove_reachable() -> None:
    scenarios = pl.DataFrame({"scenario_id": ["t1", "t2"], "purpose": ["test", "test"]})
    figures = pl.concat([_rows("seed", "t1", [0.5, 1.5]), _rows("seed", "t2", [0.5, 0.9])])
    # fix moved step 0; step 1 is the seed's pose (known)
    matrix = [pl.concat([_rows("fix", "t1", [0.7, 1.5]), _rows("fix", "t2", [1.3, 0.9])])]
    counts = pl.DataFrame({"demo_id": ["fix", "fix"], "scenario_id": ["t1", "t2"],
                           "unreachable_left": [0, 0], "unreachable_right": [1, 1]})
    solved = []

    def counting(arm, poses):
        solved.extend(poses[:, 0].tolist())
        return _ball(arm, poses)

    plain = build_step_reachability(figures, matrix, pl.DataFrame(), scenarios, "a1", "seed", _ball)
    fast = build_step_reachability(figures, matrix, pl.DataFrame(), scenarios, "a1", "seed", counting,
                                   counts)
    assert fast.equals(plain)
    assert 0.7 not in solved and 1.3 in solved  # t1's count is met by the known miss (1.5)
