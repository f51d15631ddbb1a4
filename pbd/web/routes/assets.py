"""Static files: the built frontend (`pbd/web/frontend/dist/`) and the robot descriptions (URDF
with mesh paths made relative, and the meshes of the installed example-robot-data package)."""

from __future__ import annotations

import functools
import mimetypes
from pathlib import Path
from typing import Final

from starlette.requests import Request
from starlette.responses import FileResponse, PlainTextResponse, Response
from starlette.routing import Route

from pbd.web.errors import ApiError

__all__ = ["DIST", "dist_file", "routes"]

DIST: Final = Path(__file__).resolve().parents[1] / "frontend" / "dist"
_NOT_BUILT: Final = "frontend not built: run make web"
_PR2_MESH_PREFIX: Final = "package://example-robot-data/robots/pr2_description/meshes/"
_TYPES: Final = {
    ".js": "text/javascript",
    ".mjs": "text/javascript",
    ".css": "text/css",
    ".html": "text/html",
    ".dae": "model/vnd.collada+xml",
    ".stl": "model/stl",
    ".urdf": "application/xml",
    ".json": "application/json",
    ".map": "application/json",
    ".wasm": "application/wasm",
}


def _inside(root: Path, rel: str) -> Path | None:
    """`root / rel` if it is a file inside `root` (no traversal), else None."""
    if "\x00" in rel or rel.startswith("/") or "\\" in rel:
        return None
    try:
        p = (root / rel).resolve()
    except (OSError, ValueError):
        return None
    if not p.is_relative_to(root.resolve()) or not p.is_file():
        return None
    return p


def _media(p: Path) -> str:
    return _TYPES.get(p.suffix.lower()) or mimetypes.guess_type(p.name)[0] or "application/octet-stream"


def dist_file(rel: str) -> Response:
    if not DIST.is_dir():
        return PlainTextResponse(_NOT_BUILT, status_code=503)
    p = _inside(DIST, rel)
    if p is None:
        raise ApiError(404, "path", rel[:120], "no such file")
    return FileResponse(p, media_type=_media(p), headers={"cache-control": "no-cache"})


async def static(request: Request) -> Response:
    return dist_file(request.path_params["path"])


async def favicon(request: Request) -> Response:
    """/favicon.ico, which a browser asks for on a page without an icon link (an error page): the
    frontend's SVG icon, so no page load gets a 404."""
    response = dist_file("favicon.svg")
    response.headers["cache-control"] = "max-age=86400"
    return response


@functools.cache
def _pr2_root() -> Path:
    from robots.descriptions import pr2_urdf_path

    return pr2_urdf_path().parents[1]


@functools.cache
def _pr2_urdf() -> str:
    from robots.descriptions import pr2_urdf_path

    return pr2_urdf_path().read_text().replace(_PR2_MESH_PREFIX, "meshes/")


async def robot(request: Request) -> Response:
    name, rel = request.path_params["robot"], request.path_params["path"]
    if name == "pr2":
        if rel == "robot.urdf":
            return Response(
                _pr2_urdf(), media_type="application/xml", headers={"cache-control": "max-age=3600"}
            )
        if rel.startswith("meshes/"):
            p = _inside(_pr2_root() / "meshes", rel.removeprefix("meshes/"))
            if p is not None:
                return FileResponse(p, media_type=_media(p), headers={"cache-control": "max-age=86400"})
        raise ApiError(404, "path", rel[:120], "no such file of the pr2 description")
    if name == "fetch":
        if rel == "robot.urdf":
            from robots.descriptions import fetch_urdf_path

            return FileResponse(fetch_urdf_path(), media_type="application/xml")
        raise ApiError(404, "path", rel[:120], "the fetch model has no meshes (primitive geometry)")
    raise ApiError(404, "robot", name[:40], "unknown robot: pr2 or fetch")


routes = [
    Route("/static/{path:path}", static, methods=["GET"]),
    Route("/favicon.ico", favicon, methods=["GET"]),
    Route("/robot/{robot}/{path:path}", robot, methods=["GET"]),
]
