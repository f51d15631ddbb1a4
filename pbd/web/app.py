"""The Starlette app of `pbd serve`: routes grouped by who calls them, the security middleware,
and error handlers that answer `{"error": {"field", "value", "message"}}` (never a stack trace)."""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import JSONResponse, Response

from pbd.web.errors import ApiError
from pbd.web.routes import admin, assets, editor, worker
from pbd.web.security import MAX_BODY_BYTES, RateLimiter, SecurityMiddleware
from pbd.web.state import WebState

__all__ = ["create_app"]

_log = logging.getLogger("pbd.web")
_STATIC = ("/static/", "/favicon.ico", "/robot/")  # files of the package: no need to follow the log


async def _api_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ApiError)
    return JSONResponse(exc.body(), status_code=exc.status)


async def _http_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, HTTPException)
    return JSONResponse(
        {"error": {"field": "path", "value": request.url.path[:200], "message": exc.detail or "error"}},
        status_code=exc.status_code,
        headers=getattr(exc, "headers", None),
    )


async def _server_error(request: Request, exc: Exception) -> Response:
    _log.exception("unhandled error on %s %s", request.method, request.url.path)
    return JSONResponse(
        {"error": {"field": "server", "value": None, "message": "internal error (logged on the server)"}},
        status_code=500,
    )


class _FollowLog:
    """Pure ASGI: before each HTTP request, fold what other server processes appended to the
    shared log (`WebState.follow`: one GET of the next commit record on an object store)."""

    def __init__(self, app, web: WebState):
        self.app, self.web = app, web

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and not scope["path"].startswith(_STATIC):
            await asyncio.to_thread(self.web.follow)
        await self.app(scope, receive, send)


def create_app(
    data_dir,
    *,
    state: WebState | None = None,
    follow: bool | None = None,
    rate: float = 30.0,
    burst: int = 120,
    max_body: int = MAX_BODY_BYTES,
    freeze_heap: bool = False,
    **state_kwargs,
) -> Starlette:
    """The app over the event log of `data_dir`.

    Args:
        data_dir: the data directory (the store, and `web/` for the admin token hash): a folder,
            or an `s3://bucket/prefix` URL / `S3Location` (`pipelines.store.location`).
        state: read models to serve (default: folded from the store of `data_dir`).
        follow: fold, before each request, what other processes appended to the log (several
            servers on one study); default: on for an object store, the multi-host case.
        rate, burst: requests per second and burst per session token (or client address).
        max_body: largest request body [bytes].
        freeze_heap: after start-up, leave every object alive then (the folded log, the modules,
            the warmed caches: they live as long as the server) out of the garbage collector's
            passes (`gc.freeze`), so a full pass scans only the requests' own objects instead of
            pausing every request for the whole heap (`pbd serve`; not in tests, where many apps
            share one process). Not thawed at shutdown: the process ends (a thaw would make its
            exit scan the whole heap).
        state_kwargs: passed to `WebState` (e.g. `per_level` for small candidate pools in tests).
    """
    from pipelines.store.location import S3Location, parse_location
    from pipelines.store.opening import open_store

    where = data_dir if isinstance(data_dir, S3Location) else parse_location(data_dir)
    web = state or WebState(open_store(where), **state_kwargs)
    if follow is None:
        follow = isinstance(where, S3Location)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        from pbd.web.editor import shutdown_executor, warm_editor

        await asyncio.to_thread(warm_editor, web)  # the editor's first requests' work, before serving
        if freeze_heap:
            # what the server holds from now on (the folded log, the engines, the modules) is
            # kept out of the collector's full passes: one over the PbD+A study's log (137,000
            # objects) took ~80-680 ms, an operation's tail whenever it struck
            gc.collect()
            gc.freeze()
        try:
            yield
        finally:
            web.close()
            shutdown_executor()

    app = Starlette(
        routes=[*worker.routes, *admin.routes, *editor.routes, *assets.routes],
        middleware=[
            Middleware(SecurityMiddleware, max_body=max_body, limiter=RateLimiter(rate, burst)),
            *([Middleware(_FollowLog, web=web)] if follow else []),
        ],
        exception_handlers={ApiError: _api_error, HTTPException: _http_error, Exception: _server_error},
        lifespan=lifespan,
    )
    app.state.web = web
    app.state.data_dir = where
    return app
