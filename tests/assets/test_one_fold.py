"""One fold: the `demonstrations` table (rows of the event views, `assets.projections`) and
`pbd_model.projection.project` (the domain's `RecordedEvent`s) fold the 2014 import and the
simulated PbD+A study into the same demonstrations, step by step: ids, arms, frames, grippers,
poses in their frames and the recorded joint angles."""

from __future__ import annotations

import numpy as np
import pytest

from assets.projections import FOLD_VIEWS, build_demonstrations, demonstration_objects
from pbd_model.projection import project
from pipelines.resources import EventStoreResource
from pipelines.store import Store

pytestmark = pytest.mark.slow


def _both_ways(root, envelopes):
    with Store(root) as store:
        store.append(envelopes)
        domain = project(store.read())
    resource = EventStoreResource(data_dir=str(root))
    events = {view: resource.events(view) for view in (*FOLD_VIEWS, "task_assigned")}
    table = demonstration_objects(build_demonstrations(events))
    return domain, table


def _assert_same(domain, table) -> int:
    """Assert equal demonstrations; the number of steps with recorded joint angles."""
    folded = {i: s.demonstration for i, s in domain.demonstrations.items() if s.demonstration is not None}
    assert folded.keys() == table.keys()
    joints = 0
    for demo_id, demo in folded.items():
        mine = table[demo_id]
        assert demo.step_ids == mine.step_ids, demo_id
        for a, b in zip(demo.all_steps, mine.all_steps, strict=True):
            assert (a.arm, a.frame, a.gripper) == (b.arm, b.frame, b.gripper), (demo_id, a.id)
            np.testing.assert_allclose(a.pose_array(), b.pose_array(), atol=1e-12, err_msg=demo_id)
            assert a.joints == b.joints, (demo_id, a.id)
            joints += a.joints is not None
    return joints


@pytest.mark.realdata
def test_the_2014_import_folds_the_same_both_ways(materialized_2014):
    """The derived `demonstrations` table `pbd materialize` wrote against `project` of the log."""
    with Store(materialized_2014) as store:
        domain = project(store.read())
    derived = EventStoreResource(data_dir=str(materialized_2014)).read_derived("demonstrations")
    table = demonstration_objects(derived)
    assert len(table) > 100  # seeds and every crowd fix
    assert _assert_same(domain, table) > 0  # the 2014 steps carry their recorded joint angles


def test_the_simulated_pbda_study_folds_the_same_both_ways(tmp_path, pbda_study):
    envelopes, _ = pbda_study
    domain, table = _both_ways(tmp_path, envelopes)
    assert len(table) > 10
    _assert_same(domain, table)
