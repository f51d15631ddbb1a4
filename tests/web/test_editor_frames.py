"""A change of frame of several steps through the editor's API: ONE request, ONE store append of
all its `StepFrameChanged` (one gesture id, one expected version), all or nothing, undone as one
gesture (issue 15)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

SRC = "pbda-sim/pbda/s1/source/pbda/expert/t1"
TARGET_SCENE = "pbda-sim/pbda/s1/target"


def _abs(ed: dict) -> dict[str, np.ndarray]:
    return {s["step_id"]: np.array(s["pose_base"]) for s in ed["steps"]}


def _frames(ed: dict) -> dict[str, tuple]:
    return {
        s["step_id"]: (s["frame"]["kind"], s["frame"]["step_id"], s["frame"]["landmark_id"])
        for s in ed["steps"]
    }


def _changed(editor, demo_id: str) -> pl.DataFrame:
    f = editor.events("step_frame_changed")
    return f.filter(pl.col("demo_id") == demo_id) if f.height else f


def _count_submits(editor, monkeypatch) -> list[tuple[int, dict]]:
    """(number of events, expected versions) of each append the editor queues (`WebState._submit`)."""
    calls: list[tuple[int, dict]] = []
    real = editor.state._submit

    def spy(items, expected=None, *a, **kw):
        calls.append((len(items), dict(expected or {})))
        return real(items, expected, *a, **kw)

    monkeypatch.setattr(editor.state, "_submit", spy)
    return calls


@pytest.fixture
def ed(editor) -> dict:
    """A fresh adaptation of the scenario 1 source in the target scene (each test its own)."""
    return editor.open(SRC, scene_id=TARGET_SCENE)


def test_several_steps_change_frame_in_one_append_with_one_gesture(editor, ed, monkeypatch):
    before = _abs(ed)
    calls = _count_submits(editor, monkeypatch)
    out = editor.op(ed, "change_frame", step_ids=["s2", "s3", "s4"], frame={"kind": "previous"})
    assert calls == [(3, {ed["demo_id"]: ed["version"]})], "one append of the three, one expected version"
    assert out["version"] == ed["version"] + 3
    fr = _frames(out)
    assert [fr[s] for s in ("s2", "s3", "s4")] == [
        ("previous", "s1", None),
        ("previous", "s2", None),
        ("previous", "s3", None),
    ]
    for sid, pose in _abs(out).items():  # every step stays where it was in the scene
        np.testing.assert_allclose(pose, before[sid], atol=1e-6)
    ev = _changed(editor, ed["demo_id"])
    assert ev["step_id"].to_list() == ["s2", "s3", "s4"]
    assert ev["gesture_id"].n_unique() == 1 and ev["gesture_id"][0] == out["op"]["gesture_id"]
    # the same events as three single changes made with the mapping of pbd_model.edit_events
    one = editor.open(SRC, scene_id=TARGET_SCENE)
    for sid in ("s2", "s3", "s4"):
        one = editor.op(one, "change_frame", step_id=sid, frame={"kind": "previous"}, gesture_id="same")
    single = _changed(editor, one["demo_id"])
    cols = [c for c in ev.columns if c.startswith(("frame", "p", "q", "step_id"))]
    assert ev.select(cols).to_dicts() == single.select(cols).to_dicts()
    assert out["effort"]["mod_gestures"] == 1


def test_a_landmark_frame_for_several_steps_and_undo_reverts_the_whole_gesture(editor, ed):
    start = _frames(ed)
    pin = _abs(ed)
    out = editor.op(
        ed, "change_frame", step_ids=["s1", "s5", "s6"], frame={"kind": "landmark", "landmark_id": "box2"}
    )
    assert {_frames(out)[s] for s in ("s1", "s5", "s6")} == {("landmark", None, "box2")}
    for sid, pose in _abs(out).items():
        np.testing.assert_allclose(pose, pin[sid], atol=1e-6)
    undone = editor.op(out, "undo")
    assert _frames(undone) == start, "one undo takes back all three"
    assert not undone["can_undo"] and undone["can_redo"]
    redone = editor.op(undone, "redo")
    assert _frames(redone) == _frames(out)


def test_an_unknown_step_among_several_is_named_and_nothing_is_written(editor, ed):
    with editor.writes_nothing():
        r = editor.post_op(ed, "change_frame", step_ids=["s2", "gone", "s4"], frame={"kind": "base"})
        err = editor.refused(r, 409, "step_ids[1]")["error"]
    assert err["value"] == "gone" and "gone" in err["message"]
    assert _changed(editor, ed["demo_id"]).height == 0


def test_a_frame_one_of_several_steps_cannot_take_refuses_all_of_them(editor, ed):
    cases = [  # (step_ids, frame, field, the step or value the message names)
        (["s3", "s1"], {"kind": "previous"}, "frame.kind", "s1"),  # s1 is the first: no previous
        (["s2", "s3"], {"kind": "step", "step_id": "s3"}, "frame.step_id", "s3"),  # s3 relative to itself
        (["s2", "s3"], {"kind": "landmark", "landmark_id": "moon"}, "frame.landmark_id", "moon"),
    ]
    with editor.writes_nothing():
        for ids, frame, field, named in cases:
            err = editor.refused(editor.post_op(ed, "change_frame", step_ids=ids, frame=frame), 400, field)
            assert named in err["error"]["message"] + str(err["error"]["value"]), err
        for body in ({"step_id": "s2", "step_ids": ["s3"]}, {}, {"step_ids": []}, {"step_ids": ["s2", "s2"]}):
            r = editor.post_op(ed, "change_frame", frame={"kind": "base"}, **body)
            assert r.status_code == 400 and r.json()["error"]["field"] in ("step_ids", "step_id"), r.text
    assert _changed(editor, ed["demo_id"]).height == 0
    # a stale version: 409, nothing written
    editor.op(ed, "delete", step_ids=["s6"])
    with editor.writes_nothing():
        r = editor.post_op(ed, "change_frame", step_ids=["s2", "s3"], frame={"kind": "base"})
        editor.refused(r, 409, "expected_version")
