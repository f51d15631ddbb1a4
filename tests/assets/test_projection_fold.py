"""The `demonstrations` fold follows pbd_model.adaptation: a child that records steps keeps its
parent's; duplicates go to the end of the arm; delete keeps dependents' absolute pose; a
`previous` frame names its step, so it survives reorder."""

from __future__ import annotations

import numpy as np
import polars as pl

from assets.projections import build_demonstrations, demonstration_objects
from pbd_model.action import resolve

POSE = ["x", "y", "z", "qx", "qy", "qz", "qw"]


def _start(seq, demo, parent=None):
    return {"seq": seq, "demo_id": demo, "action_id": "a", "robot": "fetch", "provider": "local_user",
            "parent_demo_id": parent, "task_id": None, "study_id": "s"}


def _step(seq, demo, sid, x, frame="base", lm=None):
    return {"seq": seq, "demo_id": demo, "step_id": sid, "arm": "right", "frame": frame,
            "frame_landmark_id": lm, "frame_step_id": None, "x": x, "y": 0.0, "z": 0.0,
            "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0, "gripper": "open"}


def _events():
    started = [_start(1, "p"), _start(5, "c", "p")]
    rec = [_step(2, "p", "s1", 0.1, "landmark", "box"), _step(3, "p", "s2", 0.2, "previous"),
           _step(4, "p", "s3", 0.3, "previous"), _step(6, "c", "s4", 0.4, "previous")]
    dup = [{"seq": 7, "demo_id": "c", "step_id": "s1", "new_step_id": "s1b", "after_step_id": None,
            "gesture_id": "g1"}]
    dele = [{"seq": 8, "demo_id": "c", "step_id": "s2", "gesture_id": "g2"}]
    reo = [{"seq": 9, "demo_id": "c", "arm": "right", "step_ids": ["s3", "s1", "s4", "s1b"],
            "gesture_id": "g3"}]
    return {"demonstration_started": pl.DataFrame(started), "step_recorded": pl.DataFrame(rec),
            "step_duplicated": pl.DataFrame(dup), "step_deleted": pl.DataFrame(dele),
            "steps_reordered": pl.DataFrame(reo)}


def test_child_keeps_parent_steps_and_edits_follow_the_domain():
    t = build_demonstrations(_events())
    p = t.filter(pl.col("demo_id") == "p").sort("step_index")
    c = t.filter(pl.col("demo_id") == "c").sort("step_index")
    assert p["step_id"].to_list() == ["s1", "s2", "s3"]
    # recorded s4 appended after the parent's steps, copy s1b at the end, s2 deleted, reordered
    assert c["step_id"].to_list() == ["s3", "s1", "s4", "s1b"]
    frames = dict(zip(c["step_id"], c["frame_step_id"], strict=True))
    assert frames["s4"] == "s3"  # bound when recorded, survives the reorder
    assert frames["s3"] == "s1"  # s2 deleted: s3 now hangs on s2's frame ...
    s3 = c.filter(pl.col("step_id") == "s3")
    assert np.isclose(s3["x"][0], 0.5)  # ... with its absolute pose kept (0.2 + 0.3 past s1)
    assert set(c.filter(pl.col("edited"))["step_id"]) == {"s1", "s1b", "s2"} - {"s2"}
    # absolute poses in a scenario are the parent's for the steps the child did not touch
    demos = demonstration_objects(t)
    box = {"box": np.array([1.0, 0, 0, 0, 0, 0, 1.0])}
    pa = dict(zip(demos["p"].step_ids, resolve(demos["p"], box)[:, 0], strict=True))
    ca = dict(zip(demos["c"].step_ids, resolve(demos["c"], box)[:, 0], strict=True))
    assert np.isclose(pa["s3"], ca["s3"]) and np.isclose(ca["s1b"], pa["s1"])
    assert np.isclose(ca["s4"], pa["s3"] + 0.4)
