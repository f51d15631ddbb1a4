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

__all__ = ["SMALL_POOL", "new_id", "published_study"]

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
