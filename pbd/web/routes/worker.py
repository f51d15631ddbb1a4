"""Worker routes: the study link, the task page and the JSON API it calls (`pbd/web/API.md`)."""

from __future__ import annotations

import json
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect, Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route

from pbd.web import questionnaire, views
from pbd.web.errors import ApiError
from pbd.web.security import session_csrf
from pbd.web.state import ID_RE, SessionRt, WebState

__all__ = ["read_json", "routes"]

_NO_SESSION = """<!doctype html><html><head><meta charset="utf-8"><title>Session expired</title></head>
<body><h1>No study session</h1><p>Open your study link again (from Prolific, Mechanical Turk or the
link you were given) to continue where you left off.</p></body></html>"""


def _state(request: Request) -> WebState:
    return request.app.state.web


async def read_json(request: Request) -> dict[str, Any]:
    """The request's JSON object body, or a 4xx naming what is wrong."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "application/json":
        raise ApiError(415, "content-type", ctype, "must be application/json")
    try:
        raw = await request.body()
    except ClientDisconnect:
        raise ApiError(413, "body", None, "request body too large") from None
    try:
        body = json.loads(raw)
    except (ValueError, RecursionError) as err:
        raise ApiError(400, "body", raw[:80].decode("utf-8", "replace"), f"not JSON: {err}") from None
    if not isinstance(body, dict):
        raise ApiError(400, "body", type(body).__name__, "must be a JSON object")
    return body


async def _answer(fn, *args) -> Response:
    """`fn(*args)` and its JSON rendered in the thread pool: encoding a TASK (~1 ms) on the
    event loop would hold up every other request's reading and writing."""
    return await run_in_threadpool(lambda: JSONResponse(fn(*args)))


def _session(request: Request) -> tuple[str, SessionRt]:
    token = request.cookies.get("pbd_session")
    s = _state(request).session_for(token)
    if s is None or token is None:
        raise ApiError(401, "pbd_session", None, "no study session: open your study link again")
    return token, s


def _csrf(request: Request, token: str) -> None:
    got = request.headers.get("x-csrf-token")
    if got != session_csrf(token):
        raise ApiError(
            403, "X-CSRF-Token", got, "missing or wrong CSRF header (send the pbd_csrf cookie's value)"
        )


async def _post_session(request: Request) -> tuple[SessionRt, dict[str, Any]]:
    token, s = _session(request)
    _csrf(request, token)
    body = await read_json(request)
    return s, body


def _task_id(request: Request) -> str:
    tid = request.path_params["task_id"]
    if not ID_RE.match(tid):
        raise ApiError(404, "task_id", tid[:80], "no such task in your session")
    return tid


async def enter(request: Request) -> Response:
    state = _state(request)
    study_id = request.path_params["study_id"]
    params = dict(request.query_params)
    for k, v in params.items():
        if len(v) > 300:
            raise ApiError(400, k, v[:80], "too long")
    token, s = await run_in_threadpool(state.enter, study_id, params)
    resp = RedirectResponse("/w/", status_code=303)
    secure = request.url.scheme == "https"
    samesite = "none" if (s.platform == "mturk" and secure) else "lax"
    resp.set_cookie("pbd_session", token, httponly=True, samesite=samesite, secure=secure, path="/")
    resp.set_cookie(
        "pbd_csrf", session_csrf(token), httponly=False, samesite=samesite, secure=secure, path="/"
    )
    return resp


async def page(request: Request) -> Response:
    s = _state(request).session_for(request.cookies.get("pbd_session"))
    if s is None:
        return HTMLResponse(_NO_SESSION, status_code=401)
    from pbd.web.routes.assets import dist_file

    return dist_file("task.html")


async def get_session(request: Request) -> Response:
    _, s = _session(request)
    return await _answer(views.session, _state(request), s)


async def get_instructions(request: Request) -> Response:
    _, s = _session(request)
    return await _answer(views.instructions, _state(request), s)


async def post_instructions_viewed(request: Request) -> Response:
    s, body = await _post_session(request)
    state = _state(request)
    await run_in_threadpool(state.instructions_viewed, s, body)
    return JSONResponse({"phase": state.fresh(s, None)[0].phase})


async def get_task(request: Request) -> Response:
    _, s = _session(request)
    state = _state(request)
    t = state.task_for(s, _task_id(request))

    def run():
        state.open_task(s, t)
        return views.task(state, t)

    return await _answer(run)


def _task_post(action: str):
    async def handler(request: Request) -> Response:
        s, body = await _post_session(request)
        state = _state(request)
        t = state.task_for(s, _task_id(request))

        def run():
            try:
                if action == "edits":
                    state.edit(s, t, body)
                elif action in ("undo", "redo"):
                    state.revert(s, t, body, action)
                elif action == "submit":
                    state.submit(s, t, body)
                elif action == "skip":
                    state.skip(s, t, body)
            except ApiError as err:
                if err.status == 409 and action in ("edits", "undo", "redo"):
                    err.extra["task"] = views.task(state, state.fresh(s, t)[1])
                raise
            s2, t2 = state.fresh(s, t)  # the current objects (a reload of the log replaces them)
            if action in ("submit", "skip"):
                return {"session": views.session(state, s2)}
            return views.task(state, t2)

        return await _answer(run)

    handler.__name__ = f"post_task_{action}"
    return handler


async def get_questionnaire(request: Request) -> Response:
    _, s = _session(request)
    st = _state(request).studies[s.study_id]
    return JSONResponse({"items": [i.as_json() for i in questionnaire.items_for(len(st.seed_ids))]})


async def post_questionnaire(request: Request) -> Response:
    s, body = await _post_session(request)
    state = _state(request)
    await run_in_threadpool(state.answer_questionnaire, s, body)
    s2 = state.fresh(s, None)[0]
    return await _answer(lambda: {"session": views.session(state, s2)})


routes = [
    Route("/s/{study_id}", enter, methods=["GET"]),
    Route("/w/", page, methods=["GET"]),
    Route("/api/w/session", get_session, methods=["GET"]),
    Route("/api/w/instructions", get_instructions, methods=["GET"]),
    Route("/api/w/instructions/viewed", post_instructions_viewed, methods=["POST"]),
    Route("/api/w/tasks/{task_id}", get_task, methods=["GET"]),
    *(
        Route(f"/api/w/tasks/{{task_id}}/{a}", _task_post(a), methods=["POST"])
        for a in ("edits", "undo", "redo", "submit", "skip")
    ),
    Route("/api/w/questionnaire", get_questionnaire, methods=["GET"]),
    Route("/api/w/questionnaire", post_questionnaire, methods=["POST"]),
]
