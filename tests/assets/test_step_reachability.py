"""`step_reachability`: per step reachable or not and why (the grain on the constructed study:
`test_matrix_dask.py`); the cache of answers with reasons."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from assets.step_reachability import STEP_REACHABILITY_COLUMNS, step_table


def _ball(arm: str, poses: np.ndarray):
    """Reachable within 1 m of the origin; beyond, 'reach' by the distance past 1 m."""
    d = np.linalg.norm(poses[:, :3], axis=1)
    ok = d <= 1.0
    kind = ["reachable" if o else "reach" for o in ok]
    detail = ["" if o else f"outside the arm's reach by {x - 1:.3g} m" for o, x in zip(ok, d, strict=True)]
    return ok, kind, detail, np.where(ok, np.nan, d - 1.0), [() for _ in ok]


def test_nothing_to_solve_gives_an_empty_table_of_the_schema() -> None:
    out = step_table([], pl.DataFrame({"scenario_id": [], "purpose": []},
                                      schema={"scenario_id": pl.String, "purpose": pl.String}), "a1", None)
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
