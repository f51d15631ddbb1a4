"""The two Protocols of pbd_model: the engine, the Dagster resource and the test robot are
`Reachability`s; both stores are `EventStore`s; a `ReachAnswer` refuses ragged answers."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.errors import ValidationError
from pbd_model.protocols import EventStore, Reachability, ReachAnswer
from pipelines.store import MemoryStore, Store

from .conftest import BallRobots

POSES = np.array([[0.5, 0.0, 0.0, 0, 0, 0, 1.0], [1.5, 0.0, 0.0, 0, 0, 0, 1.0]])


def test_the_test_robot_stands_in_for_the_engine():
    reach = BallRobots().reachability("pr2")
    assert isinstance(reach, Reachability)
    answer = reach.reach("right", POSES)
    assert answer.reachable.tolist() == [True, False]
    assert answer.reasons is not None and answer.reasons[0] == "" and "1.0 m" in answer.reasons[1]
    assert BallRobots().reachable("pr2", "right", POSES).tolist() == [True, False]


def test_the_engine_is_a_reachability_with_joints():
    from robots import load_robot
    from robots.reachability import EngineReachability

    reach = EngineReachability(load_robot("pr2"), chunk=1)  # one pose per engine call
    assert isinstance(reach, Reachability)
    answer = reach.reach("right", np.array([[0.6, -0.2, 0.8, 0, 0, 0, 1.0], [3.0, 0, 0, 0, 0, 0, 1.0]]))
    assert answer.reachable.tolist() == [True, False]
    assert answer.joints.shape == (2, 7) and np.isfinite(answer.joints[0]).all()


def test_both_stores_are_event_stores(tmp_path):
    assert isinstance(MemoryStore(), EventStore)
    with Store(tmp_path) as store:
        assert isinstance(store, EventStore)


def test_a_ragged_answer_is_refused():
    with pytest.raises(ValidationError, match="reachable has 2 rows, joints 1"):
        ReachAnswer(np.array([True, False]), np.zeros((1, 7)))
