"""Recording tests: rerun in strict mode (a malformed log call raises instead of warning), and a
small hand-built two-arm scene."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from dashboards.recordings import EditTimeline, LandmarkBoxes, RecordingScene, StepTable


@pytest.fixture(autouse=True)
def rerun_strict_mode():
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def make_steps(**overrides) -> StepTable:
    n = 6
    poses = np.zeros((n, 7))
    poses[:, 0] = np.linspace(0.5, 0.7, n)
    poses[:, 1] = [-0.2, -0.2, -0.2, 0.2, 0.2, 0.2]
    poses[:, 2] = 0.8
    poses[:, 6] = 1.0
    fields = dict(
        arms=("right", "right", "right", "left", "left", "left"),
        poses_base=poses,
        reachable=[True, True, False, True, False, True],
        gripper_open=[True, False, False, True, True, False],
        landmark_index=[0, 0, -1, 1, 1, -1],
    )
    fields.update(overrides)
    return StepTable(**fields)


def make_landmarks() -> LandmarkBoxes:
    return LandmarkBoxes(
        ("thing0", "thing1"),
        np.array([[0.6, -0.2, 0.7, 0, 0, 0, 1.0], [0.6, 0.2, 0.7, 0, 0, 0, 1.0]]),
        np.array([[0.1, 0.1, 0.1], [0.2, 0.1, 0.05]]),
    )


def make_edits(steps: StepTable) -> EditTimeline:
    poses = np.repeat(steps.poses_base[None], 3, axis=0)
    poses[1, 2, 0] -= 0.1
    poses[2, 4, 2] += 0.05
    reach = np.array([steps.reachable, steps.reachable, steps.reachable])
    reach[1, 2] = True
    reach[2, 2] = reach[2, 4] = True
    return EditTimeline(
        clock_s=[0.0, 12.5, 30.0],
        poses_base=poses,
        reachable=reach,
        descriptions=("opened", "moved step 3", "moved step 5"),
    )


@pytest.fixture
def scene_factory():
    def build(**overrides) -> RecordingScene:
        steps = overrides.pop("steps", None) or make_steps()
        fields = dict(
            recording_id="demo-1",
            kind="seed",
            title="hand-built demo",
            steps=steps,
            landmarks=make_landmarks(),
        )
        fields.update(overrides)
        return RecordingScene(**fields)

    return build


@pytest.fixture
def steps_factory():
    return make_steps


@pytest.fixture
def edits_for():
    return make_edits
