"""The PbD+A study's scripted users: Table I's DEMO / MOD counts, the target actions succeed."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.adaptation import Delete, Duplicate, count_gestures
from pbd_model.pbda_study import (
    TABLE_I,
    DemoGesture,
    ModGesture,
    fit_operator_model,
    program_scenario,
    program_study,
    table_i_counts,
)
from robots import pbda
from robots.executor import execute


@pytest.fixture(scope="module")
def programs():
    return program_study(pbda.layout())


def test_table_i_counts_are_reproduced_row_by_row(programs):
    got = table_i_counts(programs)
    want = [(r.scenario, r.phase, r.system, r.demo, r.mod) for r in TABLE_I]
    assert got == want


def test_mod_counts_count_gestures_not_edits(programs):
    s1_target = next(p for p in programs if (p.scenario, p.phase, p.system) == (1, "target", "pbda"))
    edits = s1_target.edits
    assert len(edits) == 2 * (1 + 3 + 1)  # per copy: duplicate, three frame changes, one move
    assert count_gestures(edits) == 6
    for g in s1_target.gestures:
        assert isinstance(g, ModGesture) and {e.gesture_id for e in g.edits} == {g.gesture_id}
    # gesture ids are unique across the program
    ids = [g.gesture_id for g in s1_target.gestures]
    assert len(set(ids)) == len(ids)


def test_the_baseline_only_records_and_deletes(programs):
    for p in programs:
        if p.system == "baseline":
            assert all(isinstance(g, DemoGesture) or all(isinstance(e, Delete) for e in g.edits)
                       for g in p.gestures)


def test_targets_build_on_their_source_where_the_paper_says(programs):
    by = {(p.scenario, p.phase, p.system): p for p in programs}
    assert by[(1, "target", "baseline")].parent is by[(1, "source", "baseline")]
    assert by[(2, "target", "baseline")].parent is None
    for s in (1, 2, 3, 4):
        assert by[(s, "target", "pbda")].parent is by[(s, "source", "pbda")]
    s3 = by[(3, "source", "pbda")]
    assert any(isinstance(e, Duplicate) and len(e.step_ids) == 7 for e in s3.edits)


@pytest.mark.parametrize("scenario", [1, 2, 3, 4])
@pytest.mark.parametrize("system", ["baseline", "pbda"])
def test_every_program_reaches_its_goal_in_the_fetch_scene(scenario, system):
    for prog in program_scenario(pbda.layout(), scenario, system):
        scene, goal = pbda.start_scene(scenario, prog.phase), pbda.goal(scenario, prog.phase)
        res = execute(prog.demonstration, scene, goal)
        assert res.success, (prog.demo_id, res.failure_reason, res.detail)


@pytest.mark.parametrize("scenario", [1, 2, 3, 4])
def test_a_source_action_does_not_reach_its_target_goal(scenario):
    source, _ = program_scenario(pbda.layout(), scenario, "pbda")
    res = execute(source.demonstration, pbda.start_scene(scenario, "target"), pbda.goal(scenario, "target"))
    assert not res.success


def test_the_operator_model_is_fitted_to_table_i_and_noise_has_mean_one():
    for group in ("expert", "novice"):
        m = fit_operator_model(group)
        assert min(m.overhead_s, m.per_demo_s, m.per_mod_s) >= 0
        assert 0.05 < m.sigma < 0.4
        rows = [r for r in TABLE_I if not (r.scenario == 2 and r.phase == "source")]
        means = [r.expert_mean_s if group == "expert" else r.novice_mean_s for r in rows]
        pred = [m.mean_seconds(r.demo, r.mod) for r in rows]
        pairs = [(p, y) for p, y in zip(pred, means, strict=True) if y is not None]
        assert np.sqrt(np.mean([(p - y) ** 2 for p, y in pairs])) == pytest.approx(m.fit_rms_s)
    m = fit_operator_model("expert")
    rng = np.random.default_rng(0)
    ends = [m.gesture_times(["demo"] * 6, rng)[-1] for _ in range(4000)]
    assert np.mean(ends) == pytest.approx(m.mean_seconds(6, 0), rel=0.01)
    t = m.gesture_times(["demo", "mod", "mod"], np.random.default_rng(1))
    assert np.all(np.diff(t) > 0)
    with pytest.raises(Exception, match="group"):
        fit_operator_model("robot")  # type: ignore[arg-type]  # an unknown group on purpose
