"""The adaptation paper's four scenarios done through the editor's HTTP API: `adaptation_effort`
then counts exactly Table I's gestures for the target actions, and the adapted actions succeed in
the simulated execution (`pbd.web.editor_scenarios` holds the scripts, shared with the browser
test)."""

from __future__ import annotations

import polars as pl
import pytest

from pbd.web.editor_scenarios import EXPECTED, script, to_body
from pbd.web.testing import new_id


def _run(editor, n: int, system: str, user: str) -> tuple[dict, dict]:
    sc = script(n, system)
    ed = editor.open(
        sc.source_demo_id,
        scene_id=sc.scene_id,
        action_id=sc.action_id,
        robot="fetch",
        provider=sc.provider,
        demo_id=sc.demo_id(user=user),
    )
    for op in sc.ops:
        ed = editor.op(ed, **to_body(op, ed))
    ed = editor.op(ed, "finish")
    r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
    assert r.status_code == 200, r.text
    return ed, r.json()["execution"]


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_pbda_target_counts_table_i_mod_gestures_and_succeeds(editor, n):
    ed, ex = _run(editor, n, "pbda", "ann")
    demo, mod = EXPECTED[(n, "pbda")]
    assert (demo, mod) == ((0, 6), (0, 2), (0, 2), (0, 1))[n - 1]
    row = editor.effort().filter(pl.col("demo_id") == ed["demo_id"]).row(0, named=True)
    assert (row["demo_gestures"], row["mod_gestures"]) == (demo, mod)
    assert (row["scenario"], row["phase"], row["system"], row["provider"]) == (
        n,
        "target",
        "pbda",
        "adaptation",
    )
    assert row["seconds"] > 0  # from the open to the last event, real (server clock) time
    assert (ed["effort"]["demo_gestures"], ed["effort"]["mod_gestures"]) == (demo, mod)
    assert ed["unreachable"] == 0
    assert ex["outcome"] == "success", ex
    fin = editor.events("execution_finished").filter(pl.col("demo_id") == ed["demo_id"])
    assert fin["outcome"].to_list() == ["success"] and fin["source"].to_list() == ["simulated"]


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_baseline_target_counts_table_i_demo_gestures_and_succeeds(editor, n):
    ed, ex = _run(editor, n, "baseline", "ben")
    demo, mod = EXPECTED[(n, "baseline")]
    assert (demo, mod) == ((12, 0), (6, 0), (21, 0), (12, 0))[n - 1]
    row = editor.effort().filter(pl.col("demo_id") == ed["demo_id"]).row(0, named=True)
    assert (row["demo_gestures"], row["mod_gestures"]) == (demo, mod)
    assert (row["scenario"], row["system"], row["provider"]) == (n, "baseline", "local_user")
    assert ex["outcome"] == "success", ex


def test_the_unadapted_source_fails_the_target_goal(editor):
    """The check can fail: scenario 1's source, opened in the target scene and not adapted,
    leaves two boxes on the table."""
    sc = script(1, "pbda")
    ed = editor.open(sc.source_demo_id, scene_id=sc.scene_id)
    r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
    ex = r.json()["execution"]
    assert ex["outcome"] == "failure" and ex["failure_reason"] == "goal_not_met"
