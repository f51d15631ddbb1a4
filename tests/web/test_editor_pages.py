"""The editor's pages load without a 404: every server-rendered page links the icon and
/favicon.ico (which a browser asks for on a page without one) serves it (issue 15)."""

from __future__ import annotations

import re

import pytest


def test_favicon_ico_serves_the_icon(editor):
    r = editor.client.get("/favicon.ico")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    assert r.content.lstrip().startswith(b"<svg") or b"<svg" in r.content[:300]
    assert r.content == editor.client.get("/static/favicon.svg").content


@pytest.mark.parametrize("path", ["/e/login", "/admin"])
def test_server_rendered_pages_link_the_icon(editor, path):
    r = editor.client.get(path)
    assert r.headers["content-type"].startswith("text/html"), (path, r.status_code)
    links = re.findall(r"<link rel=.icon. href=.([^'\"]+)", r.text)
    assert links == ["/static/favicon.svg"], (path, links)
    assert editor.client.get(links[0]).status_code == 200


def test_a_refused_login_page_links_the_icon_too(editor):
    r = editor.client.post("/e/login", data={"token": "wrong", "user": "alice"})
    assert r.status_code == 401 and 'rel="icon"' in r.text
