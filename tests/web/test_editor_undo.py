"""Undo / redo in the editor: events (`EditReverted` + the edits that restore the state), exact
restoration for every operation, and how `adaptation_effort` counts them."""

from __future__ import annotations

import polars as pl
import pytest

SRC = "pbda-sim/pbda/s1/source/pbda/expert/t1"


def _state(ed: dict) -> list[tuple]:
    return [
        (
            s["step_id"],
            s["frame"]["kind"],
            s["frame"]["step_id"],
            s["frame"]["landmark_id"],
            tuple(s["pose_in_frame"]),
            s["gripper"],
        )
        for s in ed["steps"]
    ]


OPS = [
    ("duplicate", {"step_ids": ["s1", "s2", "s3"]}),
    ("delete", {"step_ids": ["s2", "s4"]}),
    ("reorder", {"arm": "right", "order": ["s6", "s5", "s4", "s3", "s2", "s1"]}),
    ("change_frame", {"step_id": "s5", "frame": {"kind": "previous"}}),
    ("group", {"step_ids": ["s2", "s3", "s4", "s5"]}),
    ("move", {"step_ids": ["s3"], "delta": {"dx": 0.03, "dyaw": 0.2}}),
]


@pytest.mark.parametrize("op, fields", OPS, ids=[o for o, _ in OPS])
def test_undo_restores_and_redo_reapplies_every_operation(editor, op, fields):
    ed = editor.open(SRC)
    ed = editor.op(ed, "group", step_ids=["s3", "s4"])  # some step frames, so deletes re-parent
    start = _state(ed)
    done = editor.op(ed, op, **fields)
    assert _state(done) != start and done["can_undo"]
    undone = editor.op(done, "undo")
    assert _state(undone) == start
    assert undone["can_redo"]
    redone = editor.op(undone, "redo")
    assert _state(redone) == _state(done)
    assert not redone["can_redo"] and redone["can_undo"]
    rev = editor.events("edit_reverted").filter(pl.col("demo_id") == ed["demo_id"])
    assert rev["kind"].to_list() == ["undo", "redo"]
    assert rev["reverted_gesture_id"][0] == done["op"]["gesture_id"] == rev["reverted_gesture_id"][1]


def test_undo_walks_back_several_gestures_and_a_new_gesture_clears_redo(editor):
    ed = editor.open(SRC)
    s0 = _state(ed)
    a = editor.op(ed, "delete", step_ids=["s6"])
    b = editor.op(a, "duplicate", step_ids=["s1"])
    u1 = editor.op(b, "undo")
    assert _state(u1) == _state(a)
    u2 = editor.op(u1, "undo")
    assert _state(u2) == s0 and not u2["can_undo"]
    editor.op(u2, "undo", expect=409)
    c = editor.op(u2, "move", step_ids=["s2"], delta={"dz": 0.01})
    assert not c["can_redo"]
    r = editor.op(c, "redo", expect=409)
    assert r["error"]["field"] == "redo"


def test_an_undo_is_one_mod_gesture_and_a_restored_step_is_not_a_demo(editor):
    ed = editor.open(SRC, demo_id="editor-undo/s1/target/pbda/alice/t1")
    ed = editor.op(ed, "delete", step_ids=["s2", "s3"])
    ed = editor.op(ed, "undo")  # records s2 and s3 again
    assert ed["effort"] == {**ed["effort"], "demo_gestures": 0, "mod_gestures": 2}
    rec = editor.events("step_recorded").filter(pl.col("demo_id") == ed["demo_id"])
    assert sorted(rec["step_id"].to_list()) == ["s2", "s3"]
    eff = editor.effort().filter(pl.col("demo_id") == ed["demo_id"]).row(0, named=True)
    assert (eff["demo_gestures"], eff["mod_gestures"]) == (0, 2)
    assert (eff["scenario"], eff["phase"], eff["system"], eff["user_group"]) == (
        1,
        "target",
        "pbda",
        "non-expert",
    )


def test_undo_of_the_only_recorded_step_is_refused(editor):
    ed = editor.open(None, scene_id="pbda-sim/pbda/s2/target", action_id="x/a", robot="fetch")
    ed = editor.op(ed, "record", pose_base=[0.6, -0.4, 1.0, 0, 0, 0, 1], gripper="open")
    head = editor.state.head
    r = editor.op(ed, "undo", expect=409)
    assert r["error"]["field"] == "undo" and "at least one step" in r["error"]["message"]
    assert editor.state.head == head
