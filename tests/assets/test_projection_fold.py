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


def _moves(*rows):
    return pl.DataFrame([{"seq": seq, "demo_id": demo, "step_id": sid, "x": x, "y": 0.0, "z": 0.0,
                          "qx": qx, "qy": 0.0, "qz": 0.0, "qw": qw, "gesture_id": f"g{seq}"}
                         for seq, demo, sid, x, qx, qw in rows])


def test_moves_checked_in_one_pass_give_the_steps_the_constructor_gives():
    from pbd_model.action import Step
    from pbd_model.geometry import checked_pose_rows

    rng = np.random.default_rng(3)
    raw = np.c_[rng.normal(size=(500, 3)), rng.normal(size=(500, 4))]
    raw[:, 3:] /= np.linalg.norm(raw[:, 3:], axis=1)[:, None] * (1 + rng.uniform(-1e-7, 1e-7, (500, 1)))
    raw[7, 3] = np.nan
    raw[8, 3:] = [0, 0, 0, 2.0]  # off unit norm
    rows, ok = checked_pose_rows(raw)
    assert ok.tolist() == [i not in (7, 8) for i in range(500)]
    base = Step("s", "right", raw[0])
    for i in np.flatnonzero(ok):
        want = base.with_pose(raw[i])
        got = base.with_checked_pose(rows[i])
        assert got == want  # ids, frame, gripper, joints; the pose bit for bit:
        assert got.pose.position.tobytes() == want.pose.position.tobytes()
        assert got.pose.quaternion.tobytes() == want.pose.quaternion.tobytes()
        assert (got.pose.frame, got.pose.child) == (want.pose.frame, want.pose.child)
        assert not got.pose.position.flags.writeable and not got.pose.quaternion.flags.writeable


def test_a_move_to_a_bad_pose_is_refused_naming_its_seq_and_the_good_ones_apply():
    ev = _events()
    ev["step_moved"] = _moves((10, "p", "s1", 0.7, 0.0, 1.0), (11, "p", "s2", 0.1, 0.0, 3.0))
    try:
        build_demonstrations(ev)
    except Exception as err:  # the domain's ValidationError, listing the event
        assert "seq 11" in str(err) and "quaternion" in str(err)
    else:
        raise AssertionError("a move to a non-unit quaternion was folded")
    ev["step_moved"] = _moves((10, "p", "s1", 0.7, 0.0, 1.0), (11, "c", "s3", 0.25, 0.6, 0.8))
    t = build_demonstrations(ev)
    p1 = t.filter((pl.col("demo_id") == "p") & (pl.col("step_id") == "s1"))
    assert p1["x"][0] == 0.7 and p1["edited"][0]
    c3 = t.filter((pl.col("demo_id") == "c") & (pl.col("step_id") == "s3")).select(POSE).row(0)
    assert c3[0] == 0.25 and np.isclose(c3[3], 0.6) and np.isclose(c3[6], 0.8)


def test_a_fix_of_a_shape_already_validated_is_not_built_again_but_a_new_shape_is(monkeypatch):
    from pbd_model.projection import DemonstrationFold

    built = []
    real = DemonstrationFold.build
    monkeypatch.setattr(DemonstrationFold, "build", lambda self: (built.append(self.demo_id), real(self))[1])
    ev = {"demonstration_started": pl.DataFrame([_start(1, "p"), _start(5, "c", "p"), _start(6, "d", "p")]),
          "step_recorded": pl.DataFrame([_step(2, "p", "s1", 0.1), _step(3, "p", "s2", 0.2, "previous")]),
          "step_moved": _moves((7, "c", "s1", 0.5, 0.0, 1.0))}
    t = build_demonstrations(ev)
    assert built == ["c"]  # the first of the shape (c, d, p in table order); d and p share it
    assert t.filter(pl.col("demo_id") == "c").sort("step_index")["x"].to_list() == [0.5, 0.2]
    built.clear()
    ev["step_recorded"] = pl.concat([ev["step_recorded"], pl.DataFrame([_step(8, "d", "s3", 0.3)])])
    build_demonstrations(ev)
    assert built == ["c", "d"]  # d recorded a step of its own: a shape of its own
