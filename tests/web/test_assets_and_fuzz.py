"""The frontend and robot files, `pbd serve`'s arguments, and a fuzzed run of every route: no
answer is a 5xx and no answer shows a stack trace."""

from __future__ import annotations

import json
from urllib.parse import quote

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd.web.routes import assets
from pbd.web.testing import new_id


def test_static_is_503_with_a_clear_message_when_the_frontend_is_not_built(web, monkeypatch, tmp_path):
    monkeypatch.setattr(assets, "DIST", tmp_path / "missing")
    r = web.client().get("/static/main.js")
    assert r.status_code == 503 and r.text == "frontend not built: run make web"


def test_static_serves_dist_files_and_nothing_outside(web, monkeypatch, tmp_path):
    dist = tmp_path / "dist"
    dist.mkdir()
    (dist / "main.js").write_text("export {};\n")
    (dist / "task.html").write_text("<!doctype html><script type=module src=/static/main.js></script>")
    (tmp_path / "secret.txt").write_text("no")
    monkeypatch.setattr(assets, "DIST", dist)
    c = web.client()
    r = c.get("/static/main.js")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/javascript")
    for bad in (
        "/static/../secret.txt",
        "/static/%2e%2e/secret.txt",
        "/static/..%2fsecret.txt",
        "/static/nope.js",
    ):
        assert c.get(bad).status_code == 404, bad
    w = c.get(f"/s/{web.studies['link']}?worker=page-viewer")
    assert w.status_code == 200 and "main.js" in w.text  # /w/ after the 303 is task.html


def test_robot_urdf_has_relative_mesh_urls_and_meshes_are_served(web):
    c = web.client()
    urdf = c.get("/robot/pr2/robot.urdf")
    assert urdf.status_code == 200 and "package://" not in urdf.text and 'filename="meshes/' in urdf.text
    mesh = urdf.text.split('filename="meshes/', 1)[1].split('"', 1)[0]
    r = c.get(f"/robot/pr2/meshes/{mesh}")
    assert r.status_code == 200 and len(r.content) > 100
    assert c.get("/robot/pr2/meshes/../urdf/pr2.urdf").status_code == 404
    assert c.get("/robot/pr2/../../etc/passwd").status_code == 404
    assert c.get("/robot/fetch/robot.urdf").status_code == 200
    assert c.get("/robot/robonaut/robot.urdf").json()["error"]["field"] == "robot"


def test_pbd_serve_refuses_bad_arguments(capsys):
    from pbd.cli import main

    with pytest.raises(SystemExit) as e:
        main(["serve", "--port", "99999"])
    assert e.value.code == 2 and "--port=99999" in capsys.readouterr().err


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**12), 10**12)
    | st.floats(allow_nan=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=12), inner, max_size=6),
    max_leaves=20,
)
_KEYS = [
    "client_event_id",
    "expected_version",
    "step_id",
    "pose_base",
    "final",
    "confidence",
    "reason",
    "answers",
    "worker_clock_ms",
    "gesture_id",
    "duration_s",
    "seeds",
    "platform",
    "completion_code",
    "tasks_per_action",
    "confidence_scale",
    "study_id",
    "random_seed",
    "name",
]
_BODY = st.one_of(
    _JSON,
    st.dictionaries(
        st.sampled_from(_KEYS), _JSON | st.sampled_from([new_id(), 0, 2, "builtin", "link"]), max_size=8
    ),
)


@pytest.fixture(scope="module")
def fuzz_worker(web, tmp_path_factory):
    dist = tmp_path_factory.mktemp("dist")
    (dist / "task.html").write_text("<!doctype html><title>task</title>")
    mp = pytest.MonkeyPatch()
    mp.setattr(assets, "DIST", dist)  # a built frontend: a missing one is the documented 503
    c = web.client()
    c.get(f"/s/{web.studies['link']}?worker=fuzzer")
    c.post(
        "/api/w/instructions/viewed",
        json={"client_event_id": new_id()},
        headers={"X-CSRF-Token": c.cookies["pbd_csrf"]},
    )
    tasks = [t["task_id"] for t in c.get("/api/w/session").json()["tasks"]]
    yield c, tasks
    mp.undo()


def _paths(web, tasks):
    sid = web.studies["link"]
    t = tasks[0]
    return [
        ("GET", f"/s/{sid}"),
        ("GET", "/w/"),
        ("GET", "/api/w/session"),
        ("GET", "/api/w/instructions"),
        ("POST", "/api/w/instructions/viewed"),
        ("GET", f"/api/w/tasks/{t}"),
        *(("POST", f"/api/w/tasks/{t}/{a}") for a in ("edits", "undo", "redo", "submit", "skip")),
        ("GET", "/api/w/questionnaire"),
        ("POST", "/api/w/questionnaire"),
        ("GET", "/admin"),
        ("POST", "/admin/login"),
        ("GET", "/admin/studies"),
        ("POST", "/admin/studies"),
        ("GET", f"/admin/studies/{sid}"),
        ("GET", "/api/admin/studies"),
        ("POST", "/api/admin/studies"),
        ("GET", f"/api/admin/studies/{sid}"),
        ("GET", "/static/x.js"),
        ("GET", "/robot/pr2/robot.urdf"),
    ]


@pytest.mark.slow
@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_no_route_answers_5xx_under_fuzzed_input(web, fuzz_worker, data):
    c, tasks = fuzz_worker
    method, path = data.draw(st.sampled_from(_paths(web, tasks)))
    if data.draw(st.booleans()):  # a random path segment or query instead of the real one
        junk = data.draw(st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=30))
        path = path.rsplit("/", 1)[0] + "/" + quote(junk, safe="")
    query = data.draw(
        st.dictionaries(
            st.sampled_from(["worker", "PROLIFIC_PID", "assignmentId", "workerId", "turkSubmitTo", "hitId"]),
            st.text(max_size=40),
            max_size=3,
        )
    )
    headers = {"X-CSRF-Token": c.cookies.get("pbd_csrf") or ""} if data.draw(st.booleans()) else {}
    if data.draw(st.booleans()) and not (method == "POST" and "studies" in path):  # publishing takes seconds
        headers["Authorization"] = f"Bearer {web.token}"
    if method == "GET":
        r = c.get(path, params=query, headers=headers, follow_redirects=False)
    else:
        body = data.draw(_BODY)
        kind = data.draw(st.sampled_from(["json", "raw", "form"]))
        if kind == "json":
            content, ctype = json.dumps(body).encode(), "application/json"
        elif kind == "form":
            content, ctype = b"token=x&seeds=builtin&csrf=1", "application/x-www-form-urlencoded"
        else:
            content, ctype = (
                data.draw(st.binary(max_size=200)),
                data.draw(st.sampled_from(["application/json", "text/plain", ""])),
            )
        r = c.post(
            path,
            content=content,
            headers={**headers, "content-type": ctype},
            params=query,
            follow_redirects=False,
        )
    assert r.status_code < 500, (method, path, r.status_code, r.text[:300])
    assert "Traceback" not in r.text
