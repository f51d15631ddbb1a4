"""Resolution for the figures keeps the seed in every scenario and each fix in its own (the
matrix from batches of demonstrations, solved once: `test_matrix_dask.py`)."""

from __future__ import annotations

import polars as pl

from assets import projections
from assets.defs import _DEMO_VIEWS
from pipelines.resources import EventStoreResource


def _tables(study_dir):
    store = EventStoreResource(data_dir=str(study_dir))
    demos = projections.build_demonstrations({v: store.events(v) for v in _DEMO_VIEWS})
    scen = projections.build_scenarios(store.events("scenario_sampled"))
    return demos, scen


def test_resolved_poses_for_the_figures_holds_the_seed_everywhere_and_fixes_at_home(study_dir):
    demos, scen = _tables(study_dir)
    fig = projections.build_resolved_poses(demos, scen, "a1", pairs="figures")
    pairs = fig.select("demo_id", "scenario_id").unique()
    seed = pairs.filter(pl.col("demo_id") == "seed")
    assert seed.height == scen["scenario_id"].n_unique()
    own = dict(demos.select("demo_id", "task_scenario_id").unique().iter_rows())
    others = pairs.filter(pl.col("demo_id") != "seed")
    assert all(own[d] == s for d, s in others.iter_rows())
