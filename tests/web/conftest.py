"""Fixtures of the web API tests: one data directory with three published studies (Prolific,
MTurk, plain links) of the built-in seeds, shared by the module's tests; each test uses its own
workers, so tests stay independent while publishing (seconds) happens once."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from starlette.testclient import TestClient

from pbd.web.routes.admin import parse_publish
from pbd.web.testing import new_id, published_study


@dataclass
class Web:
    app: Any
    data: Path
    token: str
    studies: dict[str, str]  # platform -> study id

    def client(self, **kw) -> TestClient:
        return TestClient(self.app, **kw)

    @property
    def state(self):
        return self.app.state.web

    @property
    def store(self):
        return self.state.store


@pytest.fixture(scope="session")
def web(tmp_path_factory) -> Web:
    data = tmp_path_factory.mktemp("web")
    app, link_id, token = published_study(
        data, platform="link", tasks_per_action=2, app_kwargs={"background": False}
    )
    state = app.state.web
    studies = {"link": link_id}
    for platform, scale in (("prolific", "ordinal"), ("mturk", "percent")):
        studies[platform] = state.publish(
            parse_publish(
                state,
                {
                    "seeds": "builtin",
                    "platform": platform,
                    "completion_code": f"CODE-{platform}",
                    "tasks_per_action": 2,
                    "confidence_scale": scale,
                    "random_seed": 11,
                },
            )
        )
    return Web(app, data, token, studies)


class Worker:
    """A scripted worker over the TestClient: the page's calls, one method per route."""

    def __init__(self, client: TestClient):
        self.c = client

    @property
    def csrf(self) -> str:
        return self.c.cookies["pbd_csrf"]

    def post(self, path: str, body: dict[str, Any], **kw):
        return self.c.post(
            path, json=body, headers={"X-CSRF-Token": self.csrf, **kw.pop("headers", {})}, **kw
        )

    def session(self) -> dict[str, Any]:
        r = self.c.get("/api/w/session")
        assert r.status_code == 200, r.text
        return r.json()

    def view_instructions(self) -> None:
        r = self.post("/api/w/instructions/viewed", {"client_event_id": new_id(), "duration_s": 12.5})
        assert r.status_code == 200, r.text

    def task(self, task_id: str) -> dict[str, Any]:
        r = self.c.get(f"/api/w/tasks/{task_id}")
        assert r.status_code == 200, r.text
        return r.json()

    def move(self, task: dict[str, Any], step_id: str, pose_base: list[float], final: bool = True, **kw):
        body = {
            "client_event_id": new_id(),
            "expected_version": task["version"],
            "step_id": step_id,
            "pose_base": pose_base,
            "final": final,
            **kw,
        }
        return self.post(f"/api/w/tasks/{task['task_id']}/edits", body)

    def submit(self, task_id: str, confidence) -> dict[str, Any]:
        r = self.post(
            f"/api/w/tasks/{task_id}/submit", {"client_event_id": new_id(), "confidence": confidence}
        )
        assert r.status_code == 200, r.text
        return r.json()["session"]

    def skip(self, task_id: str) -> dict[str, Any]:
        r = self.post(
            f"/api/w/tasks/{task_id}/skip", {"client_event_id": new_id(), "reason": "cannot be fixed"}
        )
        assert r.status_code == 200, r.text
        return r.json()["session"]

    def answers(self) -> dict[str, Any]:
        items = self.c.get("/api/w/questionnaire").json()["items"]
        out: dict[str, Any] = {}
        for it in items:
            out[it["key"]] = "the rings were hard to grab" if it["kind"] == "text" else it["max"]
        return out

    def questionnaire(self, answers: dict[str, Any] | None = None):
        return self.post(
            "/api/w/questionnaire", {"client_event_id": new_id(), "answers": answers or self.answers()}
        )


def enter(web: Web, platform: str, query: str, **kw) -> Worker:
    c = web.client(**kw)
    r = c.get(f"/s/{web.studies[platform]}?{query}", follow_redirects=False)
    assert r.status_code == 303, r.text
    assert r.headers["location"] == "/w/"
    return Worker(c)


@pytest.fixture
def join(web):
    """`join("link", "worker=alice")` -> a Worker whose client holds the session cookies."""
    return lambda platform, query, **kw: enter(web, platform, query, **kw)


def fixable_pose(task: dict[str, Any]) -> tuple[str, list[float]]:
    """An unreachable step and a base-frame pose for it that the robot reaches: the seed's own
    base-frame pose of that step in its recorded scene is reachable, so is the same pose relative
    to the landmark where it is now... we use the reachable pose of a reachable step of the same
    arm instead (always reachable: the engine answered it)."""
    reach = {r["step_id"]: r for r in task["reachability"]}
    steps = {s["step_id"]: s for s in task["demo"]["steps"]}
    bad = next(sid for sid, r in reach.items() if not r["reachable"])
    arm = steps[bad]["arm"]
    good = next(sid for sid, r in reach.items() if r["reachable"] and steps[sid]["arm"] == arm)
    return bad, list(steps[good]["pose_base"])


@pytest.fixture
def fix_pose():
    return fixable_pose


# ------------------------------------------------------------------ the PbD+A editor (issue 15)

EFFORT_VIEWS = (
    "demonstration_started", "step_recorded", "demonstration_completed", "step_moved",
    "step_frame_changed", "step_duplicated", "step_deleted", "steps_reordered", "edit_reverted",
)


@dataclass
class Editor:
    """One editor app over the simulated PbD+A study; `client` is logged in as alice."""

    app: Any
    data: Path
    token: str
    client: TestClient
    csrf: str

    @property
    def state(self):
        return self.app.state.web

    def post(self, path: str, body: dict, **kw):
        return self.client.post(path, json=body, headers={"X-CSRF-Token": self.csrf}, **kw)

    def open(self, source: str | None = "pbda-sim/pbda/s1/source/pbda/expert/t1", **body) -> dict:
        body = {"client_event_id": new_id(), "source_demo_id": source, **body}
        r = self.post("/api/e/open", body)
        assert r.status_code == 201, r.text
        return r.json()

    def post_op(self, ed: dict, op: str, **fields):
        """POST /api/e/ops: `op` on demonstration `ed` at the version `ed` shows (`fields` may
        override any of it); the response, whatever its status."""
        body = {"client_event_id": new_id(), "demo_id": ed["demo_id"], "expected_version": ed["version"],
                "op": op, **fields}
        return self.post("/api/e/ops", body)

    def op(self, ed: dict, op: str, expect: int = 200, **fields):
        r = self.post_op(ed, op, **fields)
        assert r.status_code == expect, r.text
        return r.json()

    @staticmethod
    def refused(r, status: int, field: str) -> dict:
        """The answer `r` is `status`, its error names `field` with a message; its JSON."""
        assert r.status_code == status, r.text
        e = r.json()["error"]
        assert e["field"] == field, e
        assert e.get("message")
        return r.json()

    @contextlib.contextmanager
    def writes_nothing(self):
        """The log's head is the same after the block: nothing was appended."""
        head = self.state.head
        yield
        assert self.state.head == head, "nothing may be written"

    def events(self, view: str):
        import polars as pl

        from pbd_model.events.base import event_type_named

        f = pl.from_arrow(self.state.store.read_table(event_type_named(view).event_type))
        assert isinstance(f, pl.DataFrame)  # a table, not one column
        return f

    def effort(self):
        from assets.people import build_adaptation_effort

        return build_adaptation_effort({v: self.events(v) for v in EFFORT_VIEWS})


@pytest.fixture(scope="session")
def editor(tmp_path_factory) -> Editor:
    from pbd.web.testing import editor_app, editor_login

    data = tmp_path_factory.mktemp("editor")
    app, token = editor_app(data, app_kwargs={"rate": 1000.0, "burst": 5000})  # scripts outpace 30/s
    client = TestClient(app)
    csrf = editor_login(client, token)
    return Editor(app, data, token, client, csrf)
