"""`pbd demo`'s key figures say SIMULATED wherever a number comes from a simulated study."""

from __future__ import annotations

import polars as pl

from pbd.commands.materialize import key_figures
from pbd_model.events.examples import example_event
from pipelines.store import Store


def _study_with_coverage(tmp_path, simulated: bool):
    Store(tmp_path).append([example_event("StudyDefined", study_id="st", simulated=simulated)])
    derived = tmp_path / "derived"
    derived.mkdir()
    pl.DataFrame(
        {"action_id": ["st/action1"], "difficulty": [2], "scenarios": [20], "covered_share": [0.5]}
    ).write_parquet(derived / "coverage.parquet")
    return key_figures(tmp_path)


def test_figures_of_a_simulated_study_are_marked_simulated(tmp_path):
    lines = _study_with_coverage(tmp_path, simulated=True)
    assert lines[0].startswith("SIMULATED studies") and "st" in lines[0]
    (cov,) = [line for line in lines if line.startswith("coverage")]
    assert "SIMULATED st/action1" in cov and "50 %" in cov


def test_figures_of_a_real_study_are_not_marked(tmp_path):
    lines = _study_with_coverage(tmp_path, simulated=False)
    assert not any("SIMULATED" in line for line in lines)
    assert any(line.startswith("coverage (Fig. 5, ours): st/action1 at difficulty 2: 50 %") for line in lines)
