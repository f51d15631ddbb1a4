"""The recordings of a study's fixes: every fix of a real study, a bounded deterministic sample of
a simulated one's (the others indexed `on_demand`), and the edit timeline folded in one pass with
the same bits as building every state."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import polars as pl
import pytest

pytest.importorskip("robots.reachability")

from assets.recordings_build import (
    _edit_states,
    build_recordings,
    recording_file_name,
    sample_fixes,
    top_fix_counts,
)
from pbd_model.action import resolve
from pbd_model.errors import ValidationError
from pbd_model.projection import DemonstrationFold

_spec = importlib.util.spec_from_file_location("study_factory", Path(__file__).with_name("study_factory.py"))
study_factory = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study_factory)

N_FIXES = 30


def _study(simulated: bool):
    """The factory's study with `N_FIXES` copies of its fix (own ids and tasks, one edit each),
    and its `StudyDefined` saying `simulated`."""
    demos, scenarios, events = study_factory.study_tables()
    fix = demos.filter(pl.col("demo_id") == "fix-1")
    ids = [f"fix-{i:03d}" for i in range(N_FIXES)]
    copies = [fix.with_columns(demo_id=pl.lit(d), task_id=pl.lit(f"task-{d}")) for d in ids]
    demos = pl.concat([demos.filter(pl.col("demo_id") != "fix-1"), *copies])
    ev = dict(events)
    ev["demonstration_started"] = pl.DataFrame(
        {"demo_id": ["seed-1", *ids], "scene_id": ["scene-1"] + [None] * N_FIXES}
    )
    ev["task_assigned"] = pl.DataFrame(
        {"task_id": [f"task-{d}" for d in ids], "scenario_id": ["query-1"] * N_FIXES}
    )
    ev["task_opened"] = ev["task_opened"].select(
        task_id=pl.Series([f"task-{d}" for d in ids]),
        occurred_at=pl.repeat(ev["task_opened"]["occurred_at"][0], N_FIXES),
    )
    ev["fix_submitted"] = pl.DataFrame({"demo_id": ids, "confidence": [80.0] * N_FIXES})
    move = events["step_moved"]
    ev["step_moved"] = pl.concat(
        [move.with_columns(demo_id=pl.lit(d), seq=pl.lit(10 + i, dtype=pl.Int64)) for i, d in enumerate(ids)]
    )
    ev["execution_finished"] = (
        events["execution_finished"]
        .filter(pl.col("execution_id") == "exec-1")
        .with_columns(demo_id=pl.lit("fix-017"))
    )
    ev["study_defined"] = pl.DataFrame({"study_id": ["s"], "simulated": [simulated]})
    return demos, scenarios, ev, ids


def test_a_real_study_writes_the_recording_of_every_fix(tmp_path):
    demos, scenarios, events, _ids = _study(simulated=False)
    index = build_recordings(
        demos, scenarios, events, tmp_path, workers=1, with_robot=False, simulated_sample=4
    )
    fixes = index.filter(pl.col("kind") == "fix")
    assert fixes.height == N_FIXES and set(fixes["status"]) == {"written"}
    assert not fixes["simulated"].any()
    assert all((tmp_path / p).is_file() for p in fixes["path"])


def test_a_simulated_study_writes_a_deterministic_sample_and_lists_the_others_on_demand(tmp_path):
    demos, scenarios, events, _ids = _study(simulated=True)
    ranking = pl.DataFrame(
        {
            "demo_id": ["fix-021", "fix-021", "fix-005"],
            "rank_s_o": [1, 1, 2],
            "rank_s_d": [3, 1, 1],
            "rank_s_c": [2, 2, 2],
        }
    )
    assert top_fix_counts(ranking) == {"fix-021": 3, "fix-005": 1}
    index = build_recordings(
        demos, scenarios, events, tmp_path, workers=1, with_robot=False, ranking=ranking, simulated_sample=6
    )
    fixes = index.filter(pl.col("kind") == "fix")
    written = fixes.filter(pl.col("status") == "written")
    on_demand = fixes.filter(pl.col("status") == "on_demand")
    assert written.height == 6 and on_demand.height == N_FIXES - 6
    assert {"fix-021", "fix-005"} <= set(written["recording_id"])  # the top-scored first
    assert fixes["simulated"].all()  # a simulated fix is labelled so, written or not
    assert on_demand["path"].is_null().all() and (on_demand["n_edits"] == 1).all()
    assert (on_demand["n_steps"] == 3).all()
    note = on_demand["note"][0]
    assert "simulated study" in note and f"pbd replay {on_demand['recording_id'][0]}" in note
    files = sorted(
        p.relative_to(tmp_path / "recordings").as_posix() for p in (tmp_path / "recordings").rglob("*.rrd")
    )
    assert files == sorted(
        [recording_file_name(r) for r in written["recording_id"]]
        + [recording_file_name("seed-1"), recording_file_name("exec-1")]
    )
    # The execution of an unsampled fix is still recorded (executions are not sampled).
    assert index.filter(pl.col("recording_id") == "exec-1")["status"][0] == "written"
    again = build_recordings(
        demos,
        scenarios,
        events,
        tmp_path / "again",
        workers=1,
        with_robot=False,
        ranking=ranking,
        simulated_sample=6,
    )
    assert set(again.filter(pl.col("status") == "written")["recording_id"]) == set(
        index.filter(pl.col("status") == "written")["recording_id"]
    )
    every = build_recordings(
        demos, scenarios, events, tmp_path / "all", workers=1, with_robot=False, simulated_sample=None
    )
    assert set(every.filter(pl.col("kind") == "fix")["status"]) == {"written"}


def test_the_sample_takes_half_top_scored_then_seeded_random_per_action():
    fixes = {"a": [f"a{i:02d}" for i in range(40)], "b": [f"b{i:02d}" for i in range(3)]}
    tops = {"a05": 9, "a07": 9, "a30": 2, "a31": 1, "b01": 4}
    got = sample_fixes(fixes, tops, per_action=6, seed=0)
    assert {"a05", "a07", "a30"} <= got  # (6 + 1) // 2 top-scored, ties by id
    assert sum(f.startswith("a") for f in got) == 6 and {f for f in got if f.startswith("b")} == set(
        fixes["b"]
    )
    assert got == sample_fixes(fixes, tops, per_action=6, seed=0)
    assert got != sample_fixes(fixes, tops, per_action=6, seed=1)
    # Adding fixes to an action does not change which of the old ones the random part drew
    # unless a new one draws lower: the old sample's survivors are a subset.
    grown = sample_fixes({"a": fixes["a"] + [f"a{i:02d}" for i in range(40, 80)]}, tops, per_action=6)
    assert {f for f in grown if f in set(fixes["a"])} <= got


def test_the_edit_states_of_one_pass_are_the_states_built_after_every_edit_bit_for_bit():
    from assets.projections import demonstration_objects

    demos, scenarios, events = study_factory.study_tables()
    objs = demonstration_objects(demos)
    seed, fix = objs["seed-1"], objs["fix-1"]
    scen = pl.DataFrame(scenarios)
    from assets.recordings_build import _scenarios

    scenario, _dims = _scenarios(scen)["query-1"]
    moved = events["step_moved"].row(0, named=True)
    s2_base = resolve(seed, {"thing0": study_factory.T_BASE_BOX})[1]
    rows = [
        (10, "step_moved", moved),
        (
            11,
            "step_frame_changed",
            {
                "step_id": "s2",
                "frame": "base",
                "frame_landmark_id": None,
                "frame_step_id": None,
                **dict(zip(study_factory.POSE, s2_base, strict=True)),
            },
        ),
        (12, "step_moved", {**moved, "step_id": "s3", "x": 0.5}),
        (13, "step_moved", {**moved, "step_id": "s1", "x": 0.1}),
    ]
    got = _edit_states(fix, seed, rows)
    assert not isinstance(got, str)
    segments, seqs, descriptions = got
    assert [len(s) for s in segments] == [2, 3] and seqs == [10, 11, 12, 13]
    assert descriptions[2] == "changed the frame of R2 to base"
    poses = np.concatenate([resolve(s.demo, scenario, local=s.local) for s in segments])
    fold = DemonstrationFold("fix-1", seed.steps, seed.landmarks)
    expected = [resolve(fold.build(), scenario)]
    for _seq, view, r in rows:
        fold.apply(view, r)
        expected.append(resolve(fold.build(), scenario))
    assert poses.shape == (5, 3, 7)
    assert np.array_equal(poses, np.stack(expected))  # the same bits


def test_resolve_with_local_poses_of_the_wrong_shape_names_the_field():
    demos, _scenarios, _events = study_factory.study_tables()
    from assets.projections import demonstration_objects

    seed = demonstration_objects(demos)["seed-1"]
    with pytest.raises(ValidationError, match="local"):
        resolve(seed, {"thing0": study_factory.T_BASE_BOX}, local=np.zeros((2, 5, 7)))


def test_an_execution_id_equal_to_a_demonstration_id_is_refused_naming_it(tmp_path):
    demos, scenarios, events = study_factory.study_tables()
    events = dict(events)
    events["execution_finished"] = events["execution_finished"].with_columns(
        execution_id=pl.Series(["fix-1", "exec-2"])
    )
    with pytest.raises(ValidationError, match=r"recording_id.*fix-1"):
        build_recordings(demos, scenarios, events, tmp_path, workers=1, with_robot=False)
    assert not list(tmp_path.rglob("*.rrd"))  # nothing half written
