"""Helpers for tests (API and browser) and the benchmark: an app with a published study.

    app, study_id, admin_token = published_study(tmp_path, platform="link")
    client = TestClient(app)
    client.get(f"/s/{study_id}?worker=alice")

Candidate pools are small here (`per_level`, `max_draws`) so publishing takes seconds.
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

from pbd.web.app import create_app
from pbd.web.security import ensure_admin_token

__all__ = ["SMALL_POOL", "editor_app", "editor_login", "new_id", "published_study"]

SMALL_POOL: dict[str, Any] = {"per_level": 3, "max_draws": 1024}  # WebState keyword arguments


def new_id() -> str:
    """A fresh `client_event_id`."""
    return str(uuid.uuid4())


def published_study(
    data_dir: str | Path,
    *,
    platform: str = "link",
    completion_code: str = "DONE1",
    tasks_per_action: int = 5,
    confidence_scale: str = "ordinal",
    random_seed: int = 7,
    app_kwargs: dict[str, Any] | None = None,
    **pool: int,
):
    """(app, study_id, admin token) over `data_dir` with one study of the built-in seeds published."""
    token = ensure_admin_token(Path(data_dir))
    if token is None:
        raise FileExistsError(f"{data_dir}: already has an admin token; use a fresh directory")
    app = create_app(data_dir, **{**SMALL_POOL, **pool}, **(app_kwargs or {}))
    spec = {
        "seeds": "builtin",
        "platform": platform,
        "completion_code": completion_code,
        "tasks_per_action": tasks_per_action,
        "confidence_scale": confidence_scale,
        "random_seed": random_seed,
    }
    from pbd.web.routes.admin import parse_publish

    state = app.state.web
    study_id = state.publish(parse_publish(state, spec))
    return app, study_id, token


def editor_app(
    data_dir: str | Path,
    *,
    expert_trials: int = 1,
    novices: int = 0,
    app_kwargs: dict[str, Any] | None = None,
):
    """(app, admin token) over `data_dir` holding the simulated PbD+A study `pbda-sim` (one expert
    trial by default: the four scenarios' source demonstrations, the Fetch scenes and goals)."""
    from pipelines.simulate.pbda import write_pbda_study
    from pipelines.store import Store

    token = ensure_admin_token(Path(data_dir))
    if token is None:
        raise FileExistsError(f"{data_dir}: already has an admin token; use a fresh directory")
    with Store(Path(data_dir)) as store:
        write_pbda_study(store, expert_trials=expert_trials, novices=novices)
    return create_app(data_dir, **{**SMALL_POOL, **(app_kwargs or {})}), token


def editor_login(client, token: str, user: str = "alice") -> str:
    """Log a Starlette `TestClient` into the editor (cookies); returns the CSRF header value."""
    r = client.post("/e/login", data={"token": token, "user": user}, follow_redirects=False)
    if r.status_code != 303:
        raise AssertionError(f"editor login failed: {r.status_code} {r.text[:200]}")
    return client.get("/api/e/session").json()["csrf"]
