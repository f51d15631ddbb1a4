"""The built-in seeds: reachable in their own scene, and successful there under the simulated
robot's success check; their goals are derived, not typed in."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.simulate.oracle import robot_oracle
from pipelines.simulate.seeds import builtin_seeds, seeds_2014
from robots.executor import RegionFrame, execute
from robots.scenes import tabletop_2014


@pytest.fixture(scope="module")
def seeds():
    return builtin_seeds()


def test_builtin_seeds_cover_the_three_actions_on_both_arms(seeds):
    assert [s.action for s in seeds] == [1, 2, 3]
    assert all(set(s.arrays.arm.tolist()) == {0, 1} for s in seeds)
    assert [len(s.arrays.landmark_ids) for s in seeds] == [1, 1, 3]
    assert (seeds[1].arrays.frame_landmark[seeds[1].arrays.arm == 1] >= 0).any()  # both arms on the plate


def test_every_builtin_seed_pose_is_reachable_in_its_own_scene(seeds):
    oracle = robot_oracle()
    for s in seeds:
        poses = s.arrays.resolve(s.scene_poses[None])[0]
        assert oracle(s.arrays.arm, poses).all(), s.action


@pytest.mark.slow
def test_every_builtin_seed_succeeds_in_its_own_scene(seeds):
    for s in seeds:
        scene = tabletop_2014(s.scene_objects(s.scene_poses))
        result = execute(s.demonstration(f"seed{s.action}"), scene, s.goal, "pr2")
        assert result.outcome == "success", (s.action, result.detail)


def test_action_3_goals_are_relative_to_the_large_box(seeds):
    g = seeds[2].goal
    assert {o.object_id for o in g.objects} == {"thing1", "thing2"}
    assert all(o.region.frame is RegionFrame.INITIAL and o.region.reference == "thing0" for o in g.objects)


@pytest.mark.realdata
def test_the_2014_seeds_load_with_goals_and_are_reachable_where_recorded(dataset_2014):
    oracle = robot_oracle()
    seeds = seeds_2014(dataset_2014)
    assert [s.arrays.n_steps for s in seeds] == [16, 22, 28]
    for s in seeds:
        poses = s.arrays.resolve(s.scene_poses[None])[0]
        assert oracle(s.arrays.arm, poses).mean() > 0.9
        assert np.isfinite(s.joints).all()
