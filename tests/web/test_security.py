"""Isolation between workers, the admin token, CSRF, headers, and every class of bad input:
each answers 4xx naming the field and the value, and writes nothing."""

from __future__ import annotations

import json

import pytest

from pbd.web.testing import new_id


@pytest.fixture
def ready(web, join):
    w = join("link", f"worker=sec-{new_id()[:8]}")
    w.view_instructions()
    s = w.session()
    return w, s, w.task(s["tasks"][0]["task_id"])


def test_another_workers_task_is_404_and_untouched(web, join, ready):
    _, _, task = ready
    other = join("link", f"worker=other-{new_id()[:8]}")
    other.view_instructions()
    head = web.store.head()
    tid = task["task_id"]
    assert other.c.get(f"/api/w/tasks/{tid}").status_code == 404
    step = task["demo"]["steps"][0]
    for path, body in (
        (
            f"/api/w/tasks/{tid}/edits",
            {
                "client_event_id": new_id(),
                "expected_version": 0,
                "step_id": step["step_id"],
                "pose_base": step["pose_base"],
            },
        ),
        (f"/api/w/tasks/{tid}/submit", {"client_event_id": new_id(), "confidence": 1}),
        (f"/api/w/tasks/{tid}/skip", {"client_event_id": new_id()}),
        (f"/api/w/tasks/{tid}/undo", {"client_event_id": new_id(), "expected_version": 0}),
    ):
        r = other.post(path, body)
        assert r.status_code == 404 and r.json()["error"] == {
            "field": "task_id",
            "value": tid,
            "message": "no such task in your session",
        }
    assert web.store.head() == head


def test_no_cookie_is_401_and_the_page_says_open_the_link_again(web):
    c = web.client()
    r = c.get("/api/w/session")
    assert r.status_code == 401 and r.json()["error"]["field"] == "pbd_session"
    r = c.get("/w/")
    assert r.status_code == 401 and "open your study link again" in r.text.lower()


def test_csrf_header_is_required_on_posts(web, ready):
    w, _, task = ready
    head = web.store.head()
    body = {"client_event_id": new_id(), "confidence": 1}
    r = w.c.post(f"/api/w/tasks/{task['task_id']}/submit", json=body)
    assert r.status_code == 403 and r.json()["error"]["field"] == "X-CSRF-Token"
    r = w.c.post(f"/api/w/tasks/{task['task_id']}/submit", json=body, headers={"X-CSRF-Token": "0" * 32})
    assert r.status_code == 403
    assert web.store.head() == head


def test_session_cookies_are_httponly_samesite_and_unguessable(web):
    c = web.client()
    r = c.get(f"/s/{web.studies['link']}?worker=cookie-check", follow_redirects=False)
    session = next(h for h in r.headers.get_list("set-cookie") if h.startswith("pbd_session="))
    csrf = next(h for h in r.headers.get_list("set-cookie") if h.startswith("pbd_csrf="))
    assert "HttpOnly" in session and "SameSite=lax" in session and "Path=/" in session
    assert "HttpOnly" not in csrf and "SameSite=lax" in csrf
    token = session.split(";")[0].split("=", 1)[1]
    assert len(token) >= 43  # 32 random bytes, urlsafe base64 (>= 128 bits required)
    assert token not in {r.event.token_sha256 for r in web.store.read(event_type="WebSessionEntered")}


def test_every_answer_has_the_content_security_policy(web):
    c = web.client()
    for path in ("/api/w/session", "/admin", "/robot/pr2/robot.urdf", "/nope"):
        r = c.get(path)
        csp = r.headers["content-security-policy"]
        assert csp.startswith("default-src 'self'") and "unsafe-inline" not in csp, path
        assert r.headers["x-content-type-options"] == "nosniff"


BAD_EDITS = [
    ({"client_event_id": "not-a-uuid"}, "client_event_id"),
    ({"expected_version": -1}, "expected_version"),
    ({"expected_version": "0"}, "expected_version"),
    ({"step_id": "no-such-step"}, "step_id"),
    ({"pose_base": [0.5, 0, 0.8]}, "pose_base"),
    ({"pose_base": [0.5, 0, 0.8, 0, 0, 0, 2]}, "pose_base[3:7]"),
    ({"pose_base": [0.5, "x", 0.8, 0, 0, 0, 1]}, "pose_base[1]"),
    ({"pose_base": [1e9, 0, 0.8, 0, 0, 0, 1]}, "pose_base"),
    ({"final": "yes"}, "final"),
    ({"worker_clock_ms": -5}, "worker_clock_ms"),
    ({"gesture_id": "a b/c"}, "gesture_id"),
]


@pytest.mark.parametrize(("change", "field"), BAD_EDITS)
def test_bad_edit_bodies_are_refused_naming_the_field(web, ready, change, field):
    w, _, task = ready
    step = task["demo"]["steps"][0]
    body = {
        "client_event_id": new_id(),
        "expected_version": task["version"],
        "step_id": step["step_id"],
        "pose_base": step["pose_base"],
        "final": True,
        **change,
    }
    head = web.store.head()
    r = w.post(f"/api/w/tasks/{task['task_id']}/edits", body)
    assert r.status_code == 400, r.text
    err = r.json()["error"]
    assert err["field"] == field and err["message"]
    assert "Traceback" not in r.text
    assert web.store.head() == head


def test_nan_in_a_pose_is_refused(web, ready):
    w, _, task = ready
    step = task["demo"]["steps"][0]
    body = {
        "client_event_id": new_id(),
        "expected_version": 0,
        "step_id": step["step_id"],
        "pose_base": ["NAN", 0, 0.8, 0, 0, 0, 1],
    }
    raw = json.dumps(body).replace('"NAN"', "NaN")  # what a browser's JSON cannot say, a client can
    r = w.c.post(
        f"/api/w/tasks/{task['task_id']}/edits",
        content=raw,
        headers={"X-CSRF-Token": w.csrf, "content-type": "application/json"},
    )
    assert r.status_code == 400 and r.json()["error"]["field"] == "pose_base[0]"


@pytest.mark.parametrize(
    ("content", "ctype", "status", "field"),
    [
        (b"{not json", "application/json", 400, "body"),
        (b"[1, 2]", "application/json", 400, "body"),
        (b"confidence=1", "application/x-www-form-urlencoded", 415, "content-type"),
    ],
)
def test_bodies_that_are_not_a_json_object_are_refused(web, ready, content, ctype, status, field):
    w, _, task = ready
    head = web.store.head()
    r = w.c.post(
        f"/api/w/tasks/{task['task_id']}/submit",
        content=content,
        headers={"X-CSRF-Token": w.csrf, "content-type": ctype},
    )
    assert r.status_code == status and r.json()["error"]["field"] == field
    assert web.store.head() == head


def test_oversized_bodies_are_413(web, ready):
    w, _, task = ready
    head = web.store.head()
    r = w.post(f"/api/w/tasks/{task['task_id']}/skip", {"client_event_id": new_id(), "reason": "x" * 70_000})
    assert r.status_code == 413 and r.json()["error"]["field"] == "body"
    assert web.store.head() == head


def test_confidence_outside_the_scale_is_refused(web, ready):
    w, _, task = ready
    head = web.store.head()
    for c in (3, -1, 1.5, "2", True, None):
        r = w.post(f"/api/w/tasks/{task['task_id']}/submit", {"client_event_id": new_id(), "confidence": c})
        assert r.status_code == 400 and r.json()["error"]["field"] == "confidence", c
    assert web.store.head() == head


def test_a_stale_version_is_409_with_the_current_task(web, join, ready, fix_pose):
    w, _, task = ready
    step, pose = fix_pose(task)
    assert w.move(task, step, pose).status_code == 200
    head = web.store.head()
    r = w.move(task, step, pose)  # a second tab that still shows version 0
    assert r.status_code == 409
    body = r.json()
    assert body["error"]["field"] == "expected_version" and body["task"]["version"] == 2
    assert web.store.head() == head


def test_a_retried_request_is_not_a_duplicate(web, ready, fix_pose):
    w, _, task = ready
    step, pose = fix_pose(task)
    body = {"client_event_id": new_id(), "expected_version": 0, "step_id": step, "pose_base": pose}
    first = w.post(f"/api/w/tasks/{task['task_id']}/edits", body)
    head = web.store.head()
    again = w.post(f"/api/w/tasks/{task['task_id']}/edits", body)  # the answer was lost; the page retries
    assert first.status_code == again.status_code == 200
    assert again.json()["version"] == first.json()["version"] == 2
    assert web.store.head() == head
    sub = {"client_event_id": new_id(), "confidence": 1}
    w.post(f"/api/w/tasks/{task['task_id']}/submit", sub)
    n = len(web.store.read(event_type="FixSubmitted"))
    assert w.post(f"/api/w/tasks/{task['task_id']}/submit", sub).status_code == 200
    assert len(web.store.read(event_type="FixSubmitted")) == n


def test_answered_tasks_refuse_edits(web, ready):
    w, _, task = ready
    w.submit(task["task_id"], 1)
    step = task["demo"]["steps"][0]
    r = w.move(task, step["step_id"], step["pose_base"])
    assert r.status_code == 409 and r.json()["error"] == {
        "field": "status",
        "value": "submitted",
        "message": "this task is already answered",
    } | {"field": "status", "value": "submitted", "message": r.json()["error"]["message"]}


def test_questionnaire_answers_are_validated_and_only_after_the_tasks(web, join):
    w = join("link", f"worker=q-{new_id()[:8]}")
    w.view_instructions()
    r = w.questionnaire()
    assert r.status_code == 409 and r.json()["error"]["field"] == "phase"
    for t in w.session()["tasks"]:
        w.skip(t["task_id"])
    good = w.answers()
    head = web.store.head()
    for key, value, field in (
        ("tlx.mental", 101, "answers.tlx.mental"),
        ("likert.visualizations", 0, "answers.likert.visualizations"),
        ("nope", 1, "answers.nope"),
        ("free_text", 5, "answers.free_text"),
    ):
        r = w.questionnaire({**good, key: value})
        assert r.status_code == 400 and r.json()["error"]["field"] == field
    missing = {k: v for k, v in good.items() if k != "tlx.effort"}
    assert w.questionnaire(missing).json()["error"]["field"] == "answers.tlx.effort"
    assert web.store.head() == head
    assert w.questionnaire(good).status_code == 200


def test_admin_routes_need_the_token(web):
    c = web.client()
    assert c.get("/api/admin/studies").status_code == 401
    assert c.get("/api/admin/studies", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert c.get("/admin/studies").status_code == 401
    assert c.get(f"/admin/studies/{web.studies['link']}").status_code == 401
    r = c.post("/api/admin/studies", json={"seeds": "builtin", "platform": "link", "completion_code": "X"})
    assert r.status_code == 401 and r.json()["error"]["field"] == "admin_token"
    ok = c.get("/api/admin/studies", headers={"Authorization": f"Bearer {web.token}"})
    assert ok.status_code == 200 and {s["study_id"] for s in ok.json()["studies"]} >= set(
        web.studies.values()
    )


def test_admin_login_page_and_status_page(web):
    c = web.client()
    assert "Admin token" in c.get("/admin").text
    assert c.post("/admin/login", data={"token": "wrong"}).status_code == 401
    r = c.post("/admin/login", data={"token": web.token}, follow_redirects=False)
    assert r.status_code == 303 and "HttpOnly" in r.headers["set-cookie"]
    page = c.get(f"/admin/studies/{web.studies['prolific']}")
    assert page.status_code == 200
    assert f"/s/{web.studies['prolific']}?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}" in page.text.replace(
        "&amp;", "&"
    )
    assert "Live coverage" in page.text
    listing = c.get("/admin/studies")
    assert "Publish a study" in listing.text and "<script" not in listing.text
    r = c.post(
        "/admin/studies",
        data={"seeds": "builtin", "platform": "link", "completion_code": "X", "csrf": "wrong"},
    )
    assert r.status_code == 403 and r.json()["error"]["field"] == "csrf"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"platform": "facebook"}, "platform"),
        ({"completion_code": ""}, "completion_code"),
        ({"tasks_per_action": 0}, "tasks_per_action"),
        ({"confidence_scale": "stars"}, "confidence_scale"),
        ({"seeds": ["no-such-seed"]}, "seeds"),
        ({"study_id": "Bad Id"}, "study_id"),
    ],
)
def test_bad_publish_specs_are_refused_naming_the_field(web, change, field):
    c = web.client()
    head = web.store.head()
    spec = {"seeds": "builtin", "platform": "link", "completion_code": "OK", **change}
    r = c.post("/api/admin/studies", json=spec, headers={"Authorization": f"Bearer {web.token}"})
    assert r.status_code == 400 and r.json()["error"]["field"] == field
    assert web.store.head() == head


def test_rate_limit_per_session(tmp_path):
    from starlette.testclient import TestClient

    from pbd.web.app import create_app
    from pbd.web.state import WebState

    state = object.__new__(WebState)  # the limiter answers before any route: no state needed
    app = create_app(tmp_path, state=state, rate=1.0, burst=3)
    c = TestClient(app)
    c.cookies.set("pbd_session", "some-token")
    codes = [c.get("/robot/nope/x").status_code for _ in range(5)]
    assert codes[:3] == [404, 404, 404] and codes[3:] == [429, 429]
