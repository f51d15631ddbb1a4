"""The seeds' demonstration-time landmark poses are recovered from the recorded joint angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pbd_model import geometry
from pipelines.importers.crowd2014.bags import (
    ARMS,
    BagAction,
    BagArmState,
    BagError,
    BagObject,
    BagStep,
    Gripper,
    RefFrame,
    StepType,
    read_action_bag,
)
from pipelines.importers.crowd2014.seed_landmarks import recover_landmarks

# --- synthetic: FK is "the joint vector is the pose" ------------------------------------------


def _pose_fk(arm: str, q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=np.float64)


def _state(T_base_ee: np.ndarray, landmark: BagObject | None, T_base_lm: np.ndarray | None
           ) -> BagArmState:
    if landmark is None:
        return BagArmState(RefFrame.ROBOT_BASE, T_base_ee, T_base_ee, None, Gripper.OPEN, 0.2)
    ee_rel = geometry.relative(T_base_lm, T_base_ee)
    return BagArmState(RefFrame.OBJECT, ee_rel, T_base_ee, landmark, Gripper.OPEN, 0.2)


def _action(true_lm: np.ndarray, stored_lm: np.ndarray, per_step_lm: list[np.ndarray]
            ) -> BagAction:
    rng = np.random.default_rng(3)
    stored = BagObject("thing0", 1, stored_lm, [0.1, 0.2, 0.3])
    steps = []
    for i, lm in enumerate(per_step_lm):
        q = geometry.canonical(rng.normal(size=4))
        T = np.concatenate([rng.uniform(0.3, 0.8, 3), q / np.linalg.norm(q)])
        right = _state(T, stored, lm)
        left = _state(geometry.identity(), None, None)
        steps.append(BagStep(i, StepType.ARM_TARGET, right, left, (0.0, 0.0), (0.0, 0.0)))
    return BagAction(Path("synthetic.bag"), 0, tuple(steps))


def test_the_recovered_pose_is_the_one_the_joint_angles_imply() -> None:
    true_lm = np.array([0.6, -0.2, 0.63, 0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    stored = np.array([0.7, 0.1, 0.63, 0.0, 0.0, 0.0, 1.0])
    action = _action(true_lm, stored, [true_lm] * 4)
    (lm,) = recover_landmarks(action, _pose_fk)
    np.testing.assert_allclose(lm.pose, true_lm, atol=1e-12)
    np.testing.assert_array_equal(lm.stored_pose, stored)
    assert lm.n_states == 4 and lm.spread_m < 1e-12
    assert lm.offset_m == pytest.approx(np.hypot(0.1, 0.3)) and lm.offset_rad == pytest.approx(0.6)


def test_estimates_that_disagree_are_an_error_naming_file_and_landmark() -> None:
    a = np.array([0.6, -0.2, 0.63, 0.0, 0.0, 0.0, 1.0])
    moved = a + np.array([0.03, 0, 0, 0, 0, 0, 0])
    action = _action(a, a, [a, a, moved])
    with pytest.raises(BagError, match=r"synthetic\.bag: landmark thing0=.*disagree"):
        recover_landmarks(action, _pose_fk)


# --- the real seeds ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pr2_fk():
    from robots.kinematics import fk, load_robot

    robot = load_robot("pr2")  # torso: the value fitted to the 2014 data (robots/calibration.py)
    return lambda arm, q: fk(robot.arm(arm), q)


def _resolved_vs_fk(action: BagAction, landmarks: dict[str, np.ndarray], pr2_fk
                    ) -> list[tuple[str, int, float, float]]:
    out = []
    for arm in ARMS:
        x = action.arm_arrays(arm)
        T_fk = pr2_fk(arm, x.joint_poses)
        for i, frame in enumerate(x.ref_frames):
            if frame == RefFrame.OBJECT:
                T = geometry.compose(landmarks[x.landmark_names[i]], x.ee_poses[i])
            else:
                T = x.ee_poses[i]
            out.append((arm, i, float(np.linalg.norm(T[:3] - T_fk[i, :3])),
                        float(geometry.angle_between(T[3:], T_fk[i, 3:]))))
    return out


@pytest.mark.realdata
def test_every_seed_step_matches_fk_in_the_recovered_scene(dataset_2014: Path, pr2_fk) -> None:
    """Resolved with the recovered landmarks, every seed step matches the FK of its joint
    angles within 1 mm and 0.01 rad, except two base-frame steps of seed 1 whose recorded pose
    and joints disagree in the bag itself (no landmark involved; docs/crowd2014.md)."""
    off = []
    for k in (1, 2, 3):
        action = read_action_bag(dataset_2014 / "seed" / "1" / f"Action{k}.bag")
        recovered = {lm.name: lm.pose for lm in recover_landmarks(action, pr2_fk)}
        for arm, i, err_m, err_rad in _resolved_vs_fk(action, recovered, pr2_fk):
            if err_m > 1e-3 or err_rad > 1e-2:
                off.append((k, arm, i, round(err_m * 1000), round(err_rad, 2)))
    assert off == [(1, "right", 5, 28, 0.12), (1, "right", 6, 27, 0.12)]


@pytest.mark.realdata
def test_the_stored_seed_landmark_poses_are_not_the_demonstration_time_ones(
    dataset_2014: Path, pr2_fk
) -> None:
    """The trap itself: with the bags' stored poses, object-relative steps miss FK by up to
    ~45 cm; the stored yaw is off by up to 1.34 rad."""
    worst_m, worst_rad = 0.0, 0.0
    for k in (1, 2, 3):
        action = read_action_bag(dataset_2014 / "seed" / "1" / f"Action{k}.bag")
        stored = {lm.name: lm.pose for lm in action.landmarks}
        errors = [e for e in _resolved_vs_fk(action, stored, pr2_fk)
                  if action.steps[e[1]].arm(e[0]).ref_frame == RefFrame.OBJECT]
        worst_m = max(worst_m, max(e[2] for e in errors))
        for lm in recover_landmarks(action, pr2_fk):
            assert lm.offset_m > 0.02  # every seed landmark was stored somewhere else
            worst_rad = max(worst_rad, lm.offset_rad)
    assert 0.40 < worst_m < 0.50
    assert worst_rad == pytest.approx(1.344, abs=0.01)
