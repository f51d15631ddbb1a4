"""The built-in seeds as domain data (`pbd_model.builtin_seeds`): no robot model needed."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.builtin_seeds import ACTION_NAMES, MAX_DIFFICULTY, builtin_seed_specs


@pytest.mark.parametrize("table_m", [0.594533, 0.75])
def test_the_objects_stand_on_the_table_given(table_m):
    for spec in builtin_seed_specs(table_m):
        bottoms = spec.scene_poses[:, 2] - spec.landmark_dims[:, 2] / 2
        np.testing.assert_allclose(bottoms, table_m, atol=1e-12)


def test_three_actions_right_arm_first_with_one_pose_and_gripper_per_step():
    specs = builtin_seed_specs(0.594533)
    assert [s.action for s in specs] == [1, 2, 3] == sorted(ACTION_NAMES) == sorted(MAX_DIFFICULTY)
    for s in specs:
        a = s.arrays
        arms = [a.arm_names[i] for i in a.arm]
        assert arms == sorted(arms, key=lambda n: n != "right")  # right arm's steps first
        assert a.step_ids == tuple(f"{n}/{arms[:k].count(n)}" for k, n in enumerate(arms))
        assert a.local.shape == (len(a.step_ids), 7) and s.grippers.shape == (len(a.step_ids),)
        np.testing.assert_allclose(np.linalg.norm(a.local[:, 3:], axis=1), 1.0, atol=1e-12)
        assert (a.frame_landmark < len(a.landmark_ids)).all()
        assert len(a.landmark_ids) == len(s.landmark_dims) == len(s.scene_poses)
