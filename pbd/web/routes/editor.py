"""Editor routes: the PbD+A editor's login, page and JSON API (`/work/wt/EDITOR_API.md`, API.md).

The editor writes as a local user and needs the admin token: either the `pbd_admin` cookie set by
`POST /e/login` (then every POST carries `X-CSRF-Token`, the value `GET /api/e/session` answers)
or `Authorization: Bearer <token>` (scripts, tests; no CSRF header: a browser never adds it).
"""

from __future__ import annotations

import html
import time
from pathlib import Path

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route

from pbd.web.errors import ApiError
from pbd.web.model import ID_RE
from pbd.web.routes.admin import _form, _token
from pbd.web.routes.worker import read_json
from pbd.web.security import admin_csrf, check_admin_token
from pbd.web.state import WebState

__all__ = ["routes"]

_LOGIN = """<!doctype html><html><head><meta charset="utf-8"><title>PbD+A editor: log in</title>
<link rel="icon" href="/static/favicon.svg" type="image/svg+xml">
<link rel="stylesheet" href="/admin/admin.css"></head><body><h1>PbD+A editor</h1>{msg}
<form method="post" action="/e/login">
<label>Admin token (printed by the first <code>pbd serve</code>)
<input type="password" name="token" size="50"></label>
<label>Your name (letters, digits, _ - .) <input type="text" name="user" value="{user}" size="30"></label>
<button type="submit">Open the editor</button></form></body></html>"""


def _state(request: Request) -> WebState:
    return request.app.state.web


def _auth(request: Request) -> tuple[str, str | None, bool]:
    """(token, user from the cookie or None, cookie-authenticated)."""
    token = _token(request)
    if token is None or not check_admin_token(request.app.state.data_dir, token):
        raise ApiError(401, "admin_token", None, "the editor needs the admin token: log in at /e/login")
    bearer = request.headers.get("authorization", "").lower().startswith("bearer ")
    user = request.cookies.get("pbd_user")
    if user is not None and not ID_RE.match(user):
        user = None
    return token, (None if bearer else user), not bearer


async def _post(request: Request) -> tuple[str | None, dict]:
    token, user, cookie = _auth(request)
    if cookie:
        got = request.headers.get("x-csrf-token")
        if got != admin_csrf(token):
            raise ApiError(
                403,
                "X-CSRF-Token",
                got,
                "missing or wrong CSRF header (send the csrf value of GET /api/e/session)",
            )
    return user, await read_json(request)


async def login_page(request: Request) -> Response:
    return HTMLResponse(_LOGIN.format(msg="", user=""))


async def login(request: Request) -> Response:
    f = await _form(request)
    token, user = f.get("token", ""), f.get("user", "")
    if token is None or not check_admin_token(request.app.state.data_dir, token):
        return HTMLResponse(
            _LOGIN.format(msg="<p class='bad'>Wrong token.</p>", user=html.escape(user)), status_code=401
        )
    if not ID_RE.match(user):
        msg = f"<p class='bad'>user={html.escape(user[:80])!r}: use 1-64 letters, digits, _ - or .</p>"
        return HTMLResponse(_LOGIN.format(msg=msg, user=""), status_code=400)
    resp = RedirectResponse("/e/", status_code=303)
    secure = request.url.scheme == "https"
    resp.set_cookie("pbd_admin", token, httponly=True, samesite="lax", secure=secure, path="/")
    resp.set_cookie("pbd_user", user, httponly=True, samesite="lax", secure=secure, path="/")
    return resp


async def page(request: Request) -> Response:
    if not check_admin_token(request.app.state.data_dir, request.cookies.get("pbd_admin")):
        return RedirectResponse("/e/login", status_code=303)
    from pbd.web.routes.assets import dist_file

    return dist_file("editor.html")


async def session(request: Request) -> Response:
    token, user, _ = _auth(request)
    return JSONResponse({"user": user, "csrf": admin_csrf(token)})


async def catalog(request: Request) -> Response:
    _auth(request)
    return JSONResponse(await run_in_threadpool(_state(request).editor_catalog))


async def get_demonstration(request: Request) -> Response:
    _auth(request)
    state = _state(request)
    rt = state.editor_rt(request.query_params.get("demo_id"))
    return JSONResponse(await run_in_threadpool(state.editor_view, rt))


async def post_open(request: Request) -> Response:
    user, body = await _post(request)
    state = _state(request)

    def run():
        rt = state.editor_open(body, user)
        return state.editor_view(rt)

    return JSONResponse(await run_in_threadpool(run), status_code=201)


async def post_op(request: Request) -> Response:
    t0 = time.perf_counter()
    _, body = await _post(request)
    state = _state(request)

    def run() -> Response:
        from pbd.web.editor import op_phases

        t1, c1 = time.perf_counter(), time.thread_time()
        try:
            rt, answer = state.editor_op(body)
        except ApiError as err:
            if (
                err.status == 409
                and isinstance(body.get("demo_id"), str)
                and body["demo_id"] in state.editor_demos
            ):
                err.extra.setdefault("current_version", state.versions.get(body["demo_id"], 0))
                err.extra["demonstration"] = state.editor_view(state.editor_demos[body["demo_id"]])
            raise
        t2 = time.perf_counter()
        out = state.editor_view(rt, answer)
        t3 = time.perf_counter()
        resp = JSONResponse(out)  # rendered here, in the worker thread: not on the event loop
        t4 = time.perf_counter()
        wait, append = op_phases()
        phases = {
            "queue": t1 - t0,  # reading the body + waiting for a worker thread
            "lock": wait,  # waiting for the state lock (other requests' planning / applying)
            "op": t2 - t1 - append - wait,  # checking, planning the events, applying them
            "append": append,  # the store's durable commit (group commit, fsyncs) + applying
            "view": t3 - t2,  # re-resolve + reachability + rows of the whole demonstration
            "encode": t4 - t3,
            "cpu": time.thread_time() - c1,  # this thread's CPU time of all the above
            "total": t4 - t0,
        }
        resp.headers["server-timing"] = ", ".join(f"{k};dur={v * 1000:.2f}" for k, v in phases.items())
        return resp

    return await run_in_threadpool(run)


async def post_execute(request: Request) -> Response:
    _, body = await _post(request)
    state = _state(request)

    def run():
        rt, ex = state.editor_execute(body, request.app.state.data_dir)
        return {"execution": ex, "demonstration": state.editor_view(rt)}

    return JSONResponse(await run_in_threadpool(run))


async def get_recording(request: Request) -> Response:
    _auth(request)
    eid = request.query_params.get("execution_id")
    path = _state(request).editor_executions.get(eid) if eid else None
    if path is None or not Path(path).is_file():
        raise ApiError(404, "execution_id", eid, "no recording of an editor execution with this id")
    return FileResponse(
        path,
        media_type="application/octet-stream",
        filename=Path(path).name,
        headers={"cache-control": "no-cache"},
    )


routes = [
    Route("/e/login", login_page, methods=["GET"]),
    Route("/e/login", login, methods=["POST"]),
    Route("/e/", page, methods=["GET"]),
    Route("/api/e/session", session, methods=["GET"]),
    Route("/api/e/catalog", catalog, methods=["GET"]),
    Route("/api/e/demonstration", get_demonstration, methods=["GET"]),
    Route("/api/e/open", post_open, methods=["POST"]),
    Route("/api/e/ops", post_op, methods=["POST"]),
    Route("/api/e/execute", post_execute, methods=["POST"]),
    Route("/api/e/recording", get_recording, methods=["GET"]),
]
