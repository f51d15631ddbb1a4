"""How `pbd serve` runs the app: the start-up heap is frozen out of the garbage collector while
serving (a full pass over the folded log would pause every request)."""

from __future__ import annotations

import gc

from starlette.testclient import TestClient

from pbd.web.testing import published_study


def test_the_start_up_heap_is_frozen_while_serving(tmp_path):
    app, study_id, _ = published_study(tmp_path, tasks_per_action=1, app_kwargs={"freeze_heap": True})
    assert gc.get_freeze_count() == 0
    try:
        with TestClient(app) as client:
            frozen = gc.get_freeze_count()
            assert frozen > 10_000, "the folded log and the modules are frozen"
            r = client.get(f"/s/{study_id}?worker=gc1", follow_redirects=False)
            assert r.status_code == 303
            assert client.get("/api/w/session").json()["phase"] == "instructions"
            gc.collect()  # leaves the frozen objects alone (reference counting still frees some)
            assert gc.get_freeze_count() > 0.99 * frozen
    finally:
        gc.unfreeze()  # a server's process ends at shutdown; this one goes on with other tests


def test_apps_in_tests_do_not_freeze_the_heap(tmp_path):
    app, _, _ = published_study(tmp_path, tasks_per_action=1)
    with TestClient(app):
        assert gc.get_freeze_count() == 0
