"""Streaming reachability: the matrix from batches of demonstrations equals the one-table answer,
solves each shared pose once, and `resolved_poses` keeps the figures' pairs only."""

from __future__ import annotations

import numpy as np
import polars as pl

from assets import projections
from assets.defs import _DEMO_VIEWS
from assets.reachability import PoseCache, build_reachability
from pipelines.resources import EventStoreResource

from .conftest import BallRobots


def _tables(study_dir):
    store = EventStoreResource(data_dir=str(study_dir))
    demos = projections.build_demonstrations({v: store.events(v) for v in _DEMO_VIEWS})
    scen = projections.build_scenarios(store.events("scenario_sampled"))
    return demos, scen


def test_batches_of_one_demonstration_give_the_same_matrix(study_dir):
    demos, scen = _tables(study_dir)
    robots = BallRobots()
    calls = []

    class Counting:
        def reach(self, arm, poses):
            calls.append(len(poses))
            return robots.reachability("pr2").reach(arm, poses)

    reach = Counting()

    whole = build_reachability(
        projections.build_resolved_poses(demos, scen, "a1"), demos, scen, "a1", reach
    )
    batches = list(projections.resolved_batches(demos, scen, "a1", batch_rows=1))
    assert len(batches) == demos["demo_id"].n_unique()  # one demonstration per batch
    streamed = build_reachability(iter(batches), demos, scen, "a1", reach)
    assert streamed.equals(whole)
    assert whole.height == 4 * 4 + 1 + 3  # 4 demos x 4 tests, seed in q1, each fix in its own


def test_resolved_poses_for_the_figures_holds_the_seed_everywhere_and_fixes_at_home(study_dir):
    demos, scen = _tables(study_dir)
    fig = projections.build_resolved_poses(demos, scen, "a1", pairs="figures")
    pairs = fig.select("demo_id", "scenario_id").unique()
    seed = pairs.filter(pl.col("demo_id") == "seed")
    assert seed.height == scen["scenario_id"].n_unique()
    own = dict(demos.select("demo_id", "task_scenario_id").unique().iter_rows())
    others = pairs.filter(pl.col("demo_id") != "seed")
    assert all(own[d] == s for d, s in others.iter_rows())


def test_pose_cache_answers_repeated_poses_without_the_engine():
    rng = np.random.default_rng(0)
    poses = np.tile(np.r_[rng.normal(size=3), 0, 0, 0, 1.0], (6, 1))
    poses[3:, 0] += 1.0  # two distinct poses, each three times
    cache = PoseCache(cap=10)
    seen = []

    def solve(p):
        seen.append(len(p))
        return p[:, 0] > poses[0, 0] + 0.5

    first = cache.reachable(poses, solve)
    again = cache.reachable(poses[::-1], solve)
    assert first.tolist() == [False] * 3 + [True] * 3 and again.tolist() == first[::-1].tolist()
    assert seen == [2] and cache.solved == 2
