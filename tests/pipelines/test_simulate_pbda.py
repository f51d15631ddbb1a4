"""The simulated PbD+A study through the store: Table I from its events, simulated executions."""

from __future__ import annotations

import dagster as dg
import numpy as np
import pytest

from pbd_model.pbda_study import TABLE_I
from pipelines.resources import EventStoreResource
from pipelines.simulate.pbda import EXPERT_TRIALS, NOVICES, pbda_events, write_pbda_study
from pipelines.store import MemoryStore, Store

pytestmark = pytest.mark.slow  # writes the whole study to a durable store and runs Dagster

@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("pbda")
    with Store(root) as store:
        result, sessions = write_pbda_study(store)
        again, _ = write_pbda_study(store)
        events = store.read()
    return root, result, again, sessions, events


def _row(s):
    return (s.program.scenario, s.program.phase, s.program.system)


def test_the_study_is_labelled_simulated_and_written_once(written):
    _root, result, again, sessions, events = written
    assert result.appended == len(events) and again.appended == 0
    study = [e.event for e in events if e.event_type == "StudyDefined"]
    assert len(study) == 1 and study[0].simulated and study[0].robot == "fetch"
    assert len(sessions) == 16 * EXPERT_TRIALS + 8 * NOVICES


def test_the_adaptation_effort_asset_reproduces_table_i_row_by_row(written):
    root = written[0]
    from assets.defs import adaptation_effort

    out = dg.materialize([adaptation_effort], resources={"store": EventStoreResource(data_dir=str(root))})
    assert out.success
    frame = EventStoreResource(data_dir=str(root)).read_derived("adaptation_effort")
    counts = {r["demo_id"]: (r["demo_gestures"], r["mod_gestures"]) for r in frame.iter_rows(named=True)}
    sessions = written[3]
    for row in TABLE_I:
        mine = [s for s in sessions if _row(s) == (row.scenario, row.phase, row.system)]
        assert mine
        assert {counts[s.demo_id] for s in mine} == {(row.demo, row.mod)}, row


def test_modelled_times_follow_the_operator_model(written):
    sessions = written[3]
    expert = [s.seconds for s in sessions if s.user == "expert" and _row(s) == (1, "target", "pbda")]
    novice = [s.seconds for s in sessions if s.user != "expert" and _row(s) == (1, "target", "pbda")]
    assert len(expert) == EXPERT_TRIALS and len(novice) == NOVICES
    assert np.mean(novice) > np.mean(expert)


def test_every_session_is_executed_in_simulation_and_reaches_its_goal(written):
    events = written[4]
    runs = [e.event for e in events if e.event_type == "ExecutionFinished"]
    assert len(runs) == len(written[3])
    assert {r.source for r in runs} == {"simulated"} and {r.outcome for r in runs} == {"success"}


def test_the_events_depend_only_on_the_seed():
    a, _ = pbda_events(seed=3, expert_trials=1, novices=1)
    b, _ = pbda_events(seed=3, expert_trials=1, novices=1)
    c, _ = pbda_events(seed=4, expert_trials=1, novices=1)
    assert [e.occurred_at for e in a] == [e.occurred_at for e in b]
    assert [e.occurred_at for e in a] != [e.occurred_at for e in c]


def test_folding_the_events_gives_the_scripted_demonstrations():
    from pbd_model.projection import project

    store = MemoryStore()
    _, sessions = write_pbda_study(store, expert_trials=1, novices=0)
    proj = project(store.read())
    for s in sessions:
        folded = proj.demonstration(s.demo_id)
        assert folded.is_close(s.program.demonstration), s.demo_id
        # a child's landmarks: its parent's, plus those of its own scene the parent lacks
        assert folded.landmarks == s.program.demonstration.landmarks, s.demo_id


def test_the_study_command_entry_point_reports_the_table_i_check():
    from pipelines.simulate.pbda import simulate_pbda_study

    report = simulate_pbda_study(MemoryStore(), seed=1)
    assert report.table_i_rows_matching == len(TABLE_I)
    assert report.executions_succeeded == report.sessions == 88
    assert "simulated" in str(report) and "modelled" in str(report)
