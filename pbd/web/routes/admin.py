"""Researcher routes: log in with the admin token, publish a study, watch its status.

HTML pages are rendered here (no script, the CSP forbids inline code); the same operations are
JSON under `/api/admin/` with `Authorization: Bearer <token>`.
"""

from __future__ import annotations

import html
import re
from collections import Counter
from typing import Any
from urllib.parse import parse_qs

from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect, Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route

from pbd.web.errors import ApiError
from pbd.web.routes.worker import read_json
from pbd.web.security import admin_csrf, check_admin_token
from pbd.web.state import WebState

__all__ = ["parse_publish", "routes", "status"]

_CODE_RE = re.compile(r"^[A-Za-z0-9_\-]{1,40}$")
_STUDY_RE = re.compile(r"^[a-z0-9][a-z0-9\-]{2,39}$")
_CSS = """body{font-family:sans-serif;margin:2em;max-width:60em}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:.3em .6em;text-align:left}code,pre{background:#f4f4f4;padding:.2em}
.bad{color:#b00}label{display:block;margin:.4em 0}"""


def _state(request: Request) -> WebState:
    return request.app.state.web


def _token(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return request.cookies.get("pbd_admin")


def _require(request: Request) -> str:
    token = _token(request)
    if token is None or not check_admin_token(request.app.state.data_dir, token):
        raise ApiError(401, "admin_token", None, "admin routes need the admin token (printed at first start)")
    return token


def _page(title: str, body: str, status: int = 200) -> HTMLResponse:
    return HTMLResponse(
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<link rel='icon' href='/static/favicon.svg' type='image/svg+xml'>"
        f"<link rel='stylesheet' href='/admin/admin.css'></head><body>"
        f"<h1>{html.escape(title)}</h1>{body}</body></html>",
        status_code=status,
    )


async def _form(request: Request) -> dict[str, str]:
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "application/x-www-form-urlencoded":
        raise ApiError(415, "content-type", ctype, "must be application/x-www-form-urlencoded")
    try:
        raw = (await request.body()).decode("utf-8", "replace")
    except ClientDisconnect:
        raise ApiError(413, "body", None, "request body too large") from None
    return {k: v[-1] for k, v in parse_qs(raw, keep_blank_values=True).items()}


def parse_publish(state: WebState, f: dict[str, Any]) -> dict[str, Any]:
    """A validated publish spec from a form or JSON object (4xx naming the field otherwise)."""
    name = f.get("name") or "crowd-fixes study"
    if not isinstance(name, str) or len(name) > 200:
        raise ApiError(400, "name", name, "must be a text of at most 200 characters")
    platform = f.get("platform", "prolific")
    if platform not in ("prolific", "mturk", "link"):
        raise ApiError(400, "platform", platform, "must be prolific, mturk or link")
    scale = f.get("confidence_scale", "ordinal")
    if scale not in ("ordinal", "percent"):
        raise ApiError(400, "confidence_scale", scale, "must be ordinal (succeed/maybe/fail) or percent")
    k = f.get("tasks_per_action", 5)
    if isinstance(k, str) and k.strip().isdigit():
        k = int(k)
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 50:
        raise ApiError(400, "tasks_per_action", k, "must be an integer within 1..50")
    code = f.get("completion_code")
    if not isinstance(code, str) or not _CODE_RE.match(code):
        raise ApiError(400, "completion_code", code, "required: 1-40 letters, digits, '_' or '-'")
    study_id = f.get("study_id") or None
    if study_id is not None and (not isinstance(study_id, str) or not _STUDY_RE.match(study_id)):
        raise ApiError(400, "study_id", study_id, "must be 3-40 lowercase letters, digits or '-'")
    seed = f.get("random_seed")
    if seed not in (None, ""):
        if isinstance(seed, str) and seed.isdigit():
            seed = int(seed)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise ApiError(400, "random_seed", seed, "must be an integer within 0..2^31-1")
    else:
        seed = None
    seeds = f.get("seeds", "builtin")
    spec: dict[str, Any] = {
        "name": name,
        "platform": platform,
        "confidence_scale": scale,
        "tasks_per_action": k,
        "completion_code": code,
        "study_id": study_id,
    }
    if seed is not None:
        spec["random_seed"] = seed
    available = state.seeds_available()
    if seeds == "builtin":
        spec["builtin"] = True
    elif isinstance(seeds, str) and seeds.startswith("study:"):
        src = seeds.removeprefix("study:")
        ids = sorted((s for s in available if s["study_id"] == src), key=lambda s: s["action_id"])
        if not ids:
            raise ApiError(400, "seeds", seeds, "no seed demonstrations in that study")
        spec["seed_demo_ids"] = [s["demo_id"] for s in ids]
        spec["source_study_id"] = src
    elif isinstance(seeds, list) and seeds and all(isinstance(s, str) for s in seeds):
        known = {s["demo_id"] for s in available}
        bad = [s for s in seeds if s not in known]
        if bad:
            raise ApiError(400, "seeds", bad[0], "no such seed demonstration in the log")
        spec["seed_demo_ids"] = list(seeds)
    else:
        raise ApiError(
            400, "seeds", seeds, "'builtin', 'study:<study_id>' or a list of seed demonstration ids"
        )
    return spec


def links(base: str, study_id: str, platform: str) -> dict[str, str]:
    url = f"{base.rstrip('/')}/s/{study_id}"
    if platform == "prolific":
        return {
            "prolific": f"{url}?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&STUDY_ID={{{{%STUDY_ID%}}}}"
            f"&SESSION_ID={{{{%SESSION_ID%}}}}"
        }
    if platform == "mturk":
        return {
            "mturk_external_url": url,
            "mturk_external_question": (
                '<ExternalQuestion xmlns="http://mechanicalturk.amazonaws.com/AWSMechanicalTurkDataSchemas/'
                f'2006-07-14/ExternalQuestion.xsd"><ExternalURL>{url}</ExternalURL>'
                "<FrameHeight>0</FrameHeight></ExternalQuestion>"
            ),
        }
    return {"link": url, "link_for_worker": f"{url}?worker=WORKER_ID"}


def status(state: WebState, study_id: str, base: str) -> dict[str, Any]:
    with state.lock:
        st = state.study(study_id)
        sessions = [s for s in state.sessions.values() if s.study_id == study_id]
        tasks = [t for t in state.tasks.values() if t.study_id == study_id]
        phases = Counter(
            s.phase if not (s.phase == "tasks" and state.tasks_done(s)) else "questionnaire" for s in sessions
        )
        counts = Counter(t.status for t in tasks)
        actions = []
        for learner in st.learners:
            actions.append(
                {
                    "action": learner.action,
                    "seed_demo_id": learner.seed.id,
                    "candidates": learner.pool.size,
                    "asked": int((learner.asked > 0).sum()),
                    "test_scenarios": len(learner.test_ids),
                    "covered": int(learner.covered.sum()),
                    "fixes_checked": learner.fixes_checked,
                    "coverage": float(learner.covered.mean()) if learner.test_ids else None,
                    "by_difficulty": {
                        str(d): {"covered": c, "total": n}
                        for d, (c, n) in learner.coverage_by_difficulty().items()
                    },
                    "submitted": sum(
                        1 for t in tasks if t.action == learner.action and t.status == "submitted"
                    ),
                }
            )
    return {
        "study_id": study_id,
        "name": st.name,
        "platform": st.platform,
        "tasks_per_action": st.tasks_per_action,
        "confidence_scale": st.confidence_scale,
        "completion_code": st.completion_code,
        "workers": len(sessions),
        "phases": dict(phases),
        "tasks": {
            "assigned": len(tasks),
            "submitted": counts["submitted"],
            "skipped": counts["skipped"],
            "open": counts["open"],
        },
        "actions": actions,
        "links": links(base, study_id, st.platform),
    }


# ---------------------------------------------------------------------- HTML


async def admin_css(request: Request) -> Response:
    return Response(_CSS, media_type="text/css")


async def admin_home(request: Request) -> Response:
    if check_admin_token(request.app.state.data_dir, _token(request)):
        return RedirectResponse("/admin/studies", status_code=303)
    return _page(
        "crowd-pbd: researcher login",
        (
            "<form method='post' action='/admin/login'><label>Admin token (printed by the first "
            "<code>pbd serve</code>) <input type='password' name='token' size='50'></label>"
            "<button type='submit'>Log in</button></form>"
        ),
    )


async def admin_login(request: Request) -> Response:
    f = await _form(request)
    token = f.get("token", "")
    if not check_admin_token(request.app.state.data_dir, token):
        return _page(
            "crowd-pbd: researcher login",
            "<p class='bad'>Wrong token.</p><p><a href='/admin'>Try again</a></p>",
            status=401,
        )
    resp = RedirectResponse("/admin/studies", status_code=303)
    resp.set_cookie(
        "pbd_admin", token, httponly=True, samesite="strict", secure=request.url.scheme == "https", path="/"
    )
    return resp


def _seed_options(state: WebState) -> str:
    studies = sorted({s["study_id"] for s in state.seeds_available() if s["study_id"]})
    opts = ["<option value='builtin'>the built-in seeds (3 actions, this project's PR2 seeds)</option>"]
    opts += [
        f"<option value='study:{html.escape(s)}'>the seeds of study {html.escape(s)}</option>"
        for s in studies
    ]
    return "".join(opts)


async def admin_studies(request: Request) -> Response:
    token = _require(request)
    state = _state(request)
    rows = "".join(
        f"<tr><td><a href='/admin/studies/{html.escape(s.study_id)}'>{html.escape(s.study_id)}</a></td>"
        f"<td>{html.escape(s.name)}</td><td>{s.platform}</td><td>{len(s.seed_ids)}</td>"
        f"<td>{sum(1 for x in state.sessions.values() if x.study_id == s.study_id)}</td></tr>"
        for s in state.studies.values()
    )
    body = (
        f"<h2>Published studies</h2><table><tr><th>study</th><th>name</th><th>platform</th><th>actions</th>"
        f"<th>workers</th></tr>{rows}</table>"
        "<h2>Publish a study</h2><form method='post' action='/admin/studies'>"
        f"<input type='hidden' name='csrf' value='{admin_csrf(token)}'>"
        "<label>Name <input name='name' value='crowd-fixes study' size='40'></label>"
        f"<label>Seeds <select name='seeds'>{_seed_options(state)}</select></label>"
        "<label>Tasks per action <input name='tasks_per_action' value='5' size='3'></label>"
        "<label>Confidence <select name='confidence_scale'><option value='ordinal'>succeed / maybe / fail"
        "</option><option value='percent'>percent (as in 2014)</option></select></label>"
        "<label>Platform <select name='platform'><option value='prolific'>Prolific</option>"
        "<option value='mturk'>Mechanical Turk</option><option value='link'>plain links</option>"
        "</select></label>"
        "<label>Completion code <input name='completion_code' size='20'></label>"
        "<button type='submit'>Publish</button></form>"
        "<p>Publishing draws the query candidates of each action (the scenario sampler), which takes a "
        "few seconds per action.</p>"
    )
    return _page("crowd-pbd: studies", body)


async def admin_publish(request: Request) -> Response:
    token = _require(request)
    f = await _form(request)
    if f.get("csrf") != admin_csrf(token):
        raise ApiError(403, "csrf", f.get("csrf"), "missing or wrong form token: reload the page")
    state = _state(request)
    spec = parse_publish(state, f)
    study_id = await run_in_threadpool(state.publish, spec)
    return RedirectResponse(f"/admin/studies/{study_id}", status_code=303)


async def admin_study(request: Request) -> Response:
    _require(request)
    state = _state(request)
    s = status(state, request.path_params["study_id"], str(request.base_url))
    e = html.escape

    def row(a: dict[str, Any]) -> str:
        share = "" if a["coverage"] is None else " ({:.0f} %)".format(100 * a["coverage"])
        by = ", ".join("{}: {}/{}".format(d, v["covered"], v["total"]) for d, v in a["by_difficulty"].items())
        return (
            f"<tr><td>{a['action']}</td><td>{e(a['seed_demo_id'])}</td><td>{a['submitted']}</td>"
            f"<td>{a['covered']} / {a['test_scenarios']}{share}</td><td>{by}</td>"
            f"<td>{a['asked']} / {a['candidates']}</td></tr>"
        )

    acts = "".join(row(a) for a in s["actions"])
    link_rows = "".join(f"<tr><th>{e(k)}</th><td><pre>{e(v)}</pre></td></tr>" for k, v in s["links"].items())
    phases = ", ".join(f"{k}: {v}" for k, v in sorted(s["phases"].items())) or "none yet"
    body = (
        f"<p>{e(s['name'])} — platform {s['platform']}, {s['tasks_per_action']} tasks per action, "
        f"confidence {s['confidence_scale']}, completion code <code>{e(s['completion_code'])}</code></p>"
        f"<h2>Links to give the platform</h2><table>{link_rows}</table>"
        f"<h2>Workers</h2><p>{s['workers']} workers ({e(phases)}); "
        f"tasks: {s['tasks']['submitted']} submitted, "
        f"{s['tasks']['skipped']} skipped, {s['tasks']['open']} open.</p>"
        "<h2>Live coverage of the test scenarios</h2><table><tr><th>action</th><th>seed</th><th>fixes</th>"
        "<th>covered</th><th>by difficulty</th><th>candidates asked</th></tr>"
        f"{acts}</table><p><a href='/admin/studies'>All studies</a></p>"
    )
    return _page(f"study {s['study_id']}", body)


# ---------------------------------------------------------------------- JSON


async def api_publish(request: Request) -> Response:
    token = _require(request)
    if (
        request.cookies.get("pbd_admin")
        and not request.headers.get("authorization")
        and request.headers.get("x-csrf-token") != admin_csrf(token)
    ):
        raise ApiError(
            403, "X-CSRF-Token", request.headers.get("x-csrf-token"), "cookie sessions need the header"
        )
    state = _state(request)
    spec = parse_publish(state, await read_json(request))
    study_id = await run_in_threadpool(state.publish, spec)
    return JSONResponse(status(state, study_id, str(request.base_url)), status_code=201)


async def api_studies(request: Request) -> Response:
    _require(request)
    state = _state(request)
    return JSONResponse(
        {
            "studies": [status(state, s, str(request.base_url)) for s in list(state.studies)],
            "seeds": state.seeds_available(),
        }
    )


async def api_study(request: Request) -> Response:
    _require(request)
    return JSONResponse(status(_state(request), request.path_params["study_id"], str(request.base_url)))


routes = [
    Route("/admin", admin_home, methods=["GET"]),
    Route("/admin/admin.css", admin_css, methods=["GET"]),
    Route("/admin/login", admin_login, methods=["POST"]),
    Route("/admin/studies", admin_studies, methods=["GET"]),
    Route("/admin/studies", admin_publish, methods=["POST"]),
    Route("/admin/studies/{study_id}", admin_study, methods=["GET"]),
    Route("/api/admin/studies", api_studies, methods=["GET"]),
    Route("/api/admin/studies", api_publish, methods=["POST"]),
    Route("/api/admin/studies/{study_id}", api_study, methods=["GET"]),
]
