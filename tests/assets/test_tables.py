"""Table builders on small frames: Table I grouping from PbD+A session ids, crowd-less studies."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import polars as pl

from assets import crowd, people

T0 = datetime(2024, 1, 1, tzinfo=UTC)


def _ts(seconds: list[float]) -> list[datetime]:
    return [T0 + timedelta(seconds=s) for s in seconds]


def test_table_one_rows_from_pbda_session_ids():
    demo = "sim/pbda/s1/target/pbda/expert/t2"
    started = pl.DataFrame(
        {
            "demo_id": [demo, "seed/1/Action1"],
            "study_id": ["sim", "c"],
            "action_id": ["a", "b"],
            "provider": ["adaptation", "local_user"],
            "actor_id": ["expert", "author"],
            "occurred_at": _ts([0, 0]),
        }
    )
    moved = pl.DataFrame(
        {"demo_id": [demo] * 3, "gesture_id": ["g1", "g1", "g2"], "occurred_at": _ts([5, 6, 29])}
    )
    recorded = pl.DataFrame({"demo_id": ["seed/1/Action1"] * 2, "occurred_at": _ts([3, 9])})
    eff = people.build_adaptation_effort(
        {"demonstration_started": started, "step_moved": moved, "step_recorded": recorded}
    )
    row = eff.filter(pl.col("demo_id") == demo).row(0, named=True)
    assert (row["scenario"], row["phase"], row["system"], row["user_group"], row["trial"]) == (
        1,
        "target",
        "pbda",
        "expert",
        2,
    )
    assert (row["demo_gestures"], row["mod_gestures"], row["seconds"]) == (0, 2, 29.0)
    seed = eff.filter(pl.col("demo_id") == "seed/1/Action1").row(0, named=True)
    assert seed["system"] is None and seed["demo_gestures"] == 2 and seed["seconds"] == 9.0


def test_a_study_without_crowd_fixes_gives_empty_crowd_tables():
    reach = pl.DataFrame(
        {
            "action_id": ["a"] * 2,
            "demo_id": ["seed", "other"],
            "scenario_id": ["t1"] * 2,
            "purpose": ["test"] * 2,
            "is_seed": [True, False],
            "provider": ["local_user", "adaptation"],
            "reachable": [False, True],
            "difficulty": [1, 1],
            "test_stratum": [1, 1],
        }
    )
    assert crowd.build_coverage(reach).height == 0
    assert crowd.build_generalization_curve(reach).height == 0
