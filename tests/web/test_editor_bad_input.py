"""Bad input at the editor's routes: a 4xx naming the field and the value, nothing written, and
never a 5xx for a client's mistake."""

from __future__ import annotations

import json
import random

import pytest
from starlette.testclient import TestClient

from pbd.web.testing import new_id

SRC = "pbda-sim/pbda/s1/source/pbda/expert/t1"


def test_an_operation_on_a_step_another_tab_deleted_names_it_and_writes_nothing(editor):
    tab1 = editor.open(SRC)
    tab2 = editor.op(tab1, "delete", step_ids=["s3"])  # "another tab"
    with editor.writes_nothing():
        r = editor.post_op(tab1, "move", step_ids=["s2", "s3"], delta={"dz": 0.01})
        body = editor.refused(r, 409, "step_ids[1]")
        assert body["error"]["value"] == "s3" and "s3" in body["error"]["message"]
        assert body["current_version"] == tab2["version"]
        assert [s["step_id"] for s in body["demonstration"]["steps"]] == [s["step_id"] for s in tab2["steps"]]
        for op, fields, field in [
            ("delete", {"step_ids": ["s3"]}, "step_ids[0]"),
            ("change_frame", {"step_id": "s3", "frame": {"kind": "base"}}, "step_id"),
            ("duplicate", {"step_ids": ["s1", "s3"]}, "step_ids[1]"),
            ("group", {"step_ids": ["s3", "s4"]}, "step_ids[0]"),
            ("reorder", {"arm": "right", "order": ["s1", "s2", "s3", "s4", "s5", "s6"]}, "order[2]"),
        ]:
            assert editor.refused(editor.post_op(tab2, op, **fields), 409, field)["error"]["value"] == "s3"


def test_a_version_conflict_answers_409_with_the_current_version_and_list(editor):
    ed = editor.open(SRC)
    newer = editor.op(ed, "delete", step_ids=["s6"])
    with editor.writes_nothing():
        body = editor.refused(editor.post_op(ed, "delete", step_ids=["s5"]), 409, "expected_version")
        assert body["error"]["value"] == ed["version"] and body["current_version"] == newer["version"]
        assert body["demonstration"]["version"] == newer["version"]
        for op in ("undo", "finish"):
            editor.refused(editor.post_op(ed, op), 409, "expected_version")


CASES = [
    ({"op": "explode"}, 400, "op"),
    ({"op": "delete", "step_ids": "s1"}, 400, "step_ids"),
    ({"op": "delete", "step_ids": []}, 400, "step_ids"),
    ({"op": "delete", "step_ids": [7]}, 400, "step_ids[0]"),
    ({"op": "delete", "step_ids": ["s1", "s1"]}, 400, "step_ids"),
    ({"op": "delete", "step_ids": ["s1", "s2", "s3", "s4", "s5", "s6"]}, 400, "step_ids"),
    ({"op": "group", "step_ids": ["s1"]}, 400, "step_ids"),
    ({"op": "group", "step_ids": ["s1", "s3"]}, 400, "step_ids"),
    ({"op": "reorder", "arm": "left", "order": ["s1"]}, 400, "arm"),
    ({"op": "reorder", "arm": "right", "order": ["s1", "s2"]}, 400, "order"),
    ({"op": "change_frame", "step_id": "s1", "frame": "base"}, 400, "frame"),
    ({"op": "change_frame", "step_id": "s1", "frame": {"kind": "world"}}, 400, "frame.kind"),
    ({"op": "change_frame", "step_id": "s1", "frame": {"kind": "previous"}}, 400, "frame.kind"),
    (
        {"op": "change_frame", "step_id": "s1", "frame": {"kind": "landmark", "landmark_id": "moon"}},
        400,
        "frame.landmark_id",
    ),
    (  # unhashable: was a TypeError (500)
        {"op": "change_frame", "step_id": "s1", "frame": {"kind": "landmark", "landmark_id": ["moon"]}},
        400,
        "frame.landmark_id",
    ),
    (
        {"op": "change_frame", "step_id": "s2", "frame": {"kind": "step", "step_id": "s2"}},
        400,
        "frame.step_id",
    ),
    ({"op": "move", "step_ids": ["s1"]}, 400, "pose_base"),
    ({"op": "move", "step_ids": ["s1"], "delta": {"dq": 1}}, 400, "delta"),
    ({"op": "move", "step_ids": ["s1"], "delta": {"dx": "far"}}, 400, "delta.dx"),
    ({"op": "move", "step_ids": ["s1"], "delta": {"dx": float("inf")}}, 400, "body"),
    ({"op": "move", "step_ids": ["s1"], "pose_base": [0, 0, 1, 0, 0, 0]}, 400, "pose_base"),
    ({"op": "move", "step_ids": ["s1"], "pose_base": [0, 0, 1, 0, 0, 0, 2]}, 400, "pose_base[3:7]"),
    ({"op": "move", "step_ids": ["s1"], "pose_base": [0, 0, "x", 0, 0, 0, 1]}, 400, "pose_base[2]"),
    ({"op": "record", "pose_base": [0.6, 0, 1, 0, 0, 0, 1], "gripper": "half"}, 400, "gripper"),
    ({"op": "record", "pose_base": [0.6, 0, 1, 0, 0, 0, 1], "gripper": "open", "arm": "left"}, 400, "arm"),
    ({"op": "delete", "step_ids": ["s1"], "gesture_id": "a b"}, 400, "gesture_id"),
    ({"op": "delete", "step_ids": ["s1"], "expected_version": -1}, 400, "expected_version"),
    ({"op": "delete", "step_ids": ["s1"], "expected_version": "1"}, 400, "expected_version"),
    ({"op": "delete", "step_ids": ["s1"], "client_event_id": "not-a-uuid"}, 400, "client_event_id"),
    ({"op": "delete", "step_ids": ["s1"], "demo_id": "nope"}, 404, "demo_id"),
    ({"op": "delete", "step_ids": ["s1"], "worker_clock_ms": -5}, 400, "worker_clock_ms"),
]


@pytest.mark.parametrize("fields, status, field", CASES, ids=[f"{c[0]['op']}-{c[2]}" for c in CASES])
def test_bad_operation_fields_are_named_and_nothing_is_written(editor, fields, status, field):
    ed = editor.__dict__.setdefault("_bad_ed", None) or editor.open(SRC)
    editor.__dict__["_bad_ed"] = ed
    body = {
        "client_event_id": new_id(),
        "demo_id": ed["demo_id"],
        "expected_version": ed["version"],
        **fields,
    }
    raw = json.dumps(body, allow_nan=True)
    with editor.writes_nothing():
        r = editor.client.post(
            "/api/e/ops",
            content=raw,
            headers={"X-CSRF-Token": editor.csrf, "content-type": "application/json"},
        )
        if field == "body":  # JSON has no Infinity: the body is refused before any field
            assert r.status_code == 400, r.text
        else:
            editor.refused(r, status, field)


@pytest.mark.parametrize(
    "body, status, field",
    [
        ({"source_demo_id": "no/such/demo"}, 404, "source_demo_id"),
        ({"source_demo_id": 5}, 400, "source_demo_id"),
        ({"source_demo_id": SRC, "scene_id": "no/scene"}, 404, "scene_id"),
        ({"source_demo_id": SRC, "demo_id": "bad id!"}, 400, "demo_id"),
        ({"source_demo_id": SRC, "demo_id": SRC}, 409, "demo_id"),
        ({"source_demo_id": None}, 400, "action_id"),
        ({"source_demo_id": None, "action_id": "a", "robot": "baxter"}, 400, "robot"),
        ({"source_demo_id": SRC, "provider": "crowd_worker"}, 400, "provider"),
        (
            {"source_demo_id": SRC, "observed": [{"landmark_id": "b"}], "scene_id": "live/x"},
            400,
            "observed[0].dims",
        ),
        (
            {
                "source_demo_id": SRC,
                "observed": [
                    {"landmark_id": "b", "dims": [0.1, 0.1, 0.1], "pose_base": [0, 0, 0, 0, 0, 0, 3]}
                ],
                "scene_id": "live/x",
            },
            400,
            "observed[0].pose_base[3:7]",
        ),
        (
            {
                "source_demo_id": SRC,
                "observed": [
                    {"landmark_id": "b", "dims": [0.1, 0.1, 0.1], "pose_base": [0, 0, 0, 0, 0, 0, 1]}
                ],
            },
            400,
            "scene_id",
        ),
        ({"source_demo_id": SRC, "observed": [], "scene_id": "live/y"}, 400, "observed"),
    ],
)
def test_bad_open_requests(editor, body, status, field):
    with editor.writes_nothing():
        editor.refused(editor.post("/api/e/open", {"client_event_id": new_id(), **body}), status, field)


def test_authentication_and_csrf(editor):
    anon = TestClient(editor.app)
    editor.refused(anon.get("/api/e/catalog"), 401, "admin_token")
    editor.refused(anon.post("/api/e/open", json={"client_event_id": new_id()}), 401, "admin_token")
    r = anon.get("/e/", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/e/login"
    assert anon.post("/e/login", data={"token": "wrong", "user": "bob"}).status_code == 401
    assert anon.post("/e/login", data={"token": editor.token, "user": "bad name"}).status_code == 400
    # cookie without the CSRF header
    editor.refused(
        editor.client.post("/api/e/open", json={"client_event_id": new_id(), "source_demo_id": SRC}),
        403,
        "X-CSRF-Token",
    )
    # Bearer: no CSRF, the user from the body
    bearer = TestClient(editor.app, headers={"Authorization": f"Bearer {editor.token}"})
    r = bearer.post("/api/e/open", json={"client_event_id": new_id(), "source_demo_id": SRC, "user": "bot7"})
    assert r.status_code == 201 and r.json()["user"] == "bot7"
    editor.refused(
        bearer.post("/api/e/open", json={"client_event_id": new_id(), "source_demo_id": SRC, "user": "x y"}),
        400,
        "user",
    )
    editor.refused(
        editor.client.post(
            "/api/e/ops",
            content="{",
            headers={"X-CSRF-Token": editor.csrf, "content-type": "application/json"},
        ),
        400,
        "body",
    )
    editor.refused(
        editor.client.post(
            "/api/e/ops",
            content="[]",
            headers={"X-CSRF-Token": editor.csrf, "content-type": "application/json"},
        ),
        400,
        "body",
    )
    editor.refused(
        editor.client.post(
            "/api/e/ops", content="x", headers={"X-CSRF-Token": editor.csrf, "content-type": "text/plain"}
        ),
        415,
        "content-type",
    )
    editor.refused(editor.client.get("/api/e/demonstration", params={"demo_id": "nope"}), 404, "demo_id")
    editor.refused(
        editor.client.get("/api/e/recording", params={"execution_id": "nope"}), 404, "execution_id"
    )


def test_execute_where_no_goal_is_recorded_is_refused(editor):
    box = {"landmark_id": "obj7", "dims": [0.075, 0.065, 0.07], "pose_base": [0.62, 0.05, 0.78, 0, 0, 0, 1]}
    ed = editor.open(SRC, scene_id="live/no-goal", observed=[box])
    with editor.writes_nothing():
        r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
        editor.refused(r, 409, "scene_id")


def test_random_bodies_never_answer_5xx(editor):
    ed = editor.open(SRC)
    rng = random.Random(15)
    values = [
        None,
        True,
        0,
        -1,
        1.5,
        1e300,
        "",
        "s1",
        "x" * 300,
        [],
        ["s1"],
        [None],
        {},
        {"kind": "step"},
        [0] * 7,
        [0, 0, 0, 0, 0, 0, 1],
        {"dx": [1]},
    ]
    keys = [
        "op",
        "step_ids",
        "step_id",
        "order",
        "arm",
        "frame",
        "pose_base",
        "delta",
        "gripper",
        "gesture_id",
        "expected_version",
        "demo_id",
        "worker_clock_ms",
    ]
    for _ in range(150):
        body = {
            "client_event_id": new_id(),
            "demo_id": ed["demo_id"],
            "expected_version": ed["version"],
            "op": rng.choice(
                [
                    "duplicate",
                    "delete",
                    "reorder",
                    "change_frame",
                    "group",
                    "move",
                    "record",
                    "undo",
                    "redo",
                    "finish",
                    "zap",
                ]
            ),
        }
        for k in rng.sample(keys, rng.randint(1, 5)):
            body[k] = rng.choice(values)
        r = editor.post("/api/e/ops", body)
        assert r.status_code < 500, (body, r.text)
        if r.status_code >= 400:
            e = r.json()["error"]
            assert e["field"] and e["message"], body
        if r.status_code == 200:
            ed = r.json()
    for path in ("/api/e/open", "/api/e/execute"):
        for _ in range(30):
            body = {"client_event_id": new_id()}
            for k in rng.sample(
                [
                    "source_demo_id",
                    "scene_id",
                    "observed",
                    "demo_id",
                    "action_id",
                    "robot",
                    "provider",
                    "user",
                ],
                3,
            ):
                body[k] = rng.choice(values)
            r = editor.post(path, body)
            assert r.status_code < 500, (path, body, r.text)
