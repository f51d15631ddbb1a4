"""The PbD+A editor's operations through the HTTP API: each one gesture, appended and folded again
(contract /work/wt/EDITOR_API.md)."""

from __future__ import annotations

import numpy as np
import pytest

from pbd.web.testing import new_id
from pbd_model import geometry

SRC = "pbda-sim/pbda/s1/source/pbda/expert/t1"
TARGET_SCENE = "pbda-sim/pbda/s1/target"


def _abs(ed: dict) -> dict[str, np.ndarray]:
    return {s["step_id"]: np.array(s["pose_base"]) for s in ed["steps"]}


def _ids(ed: dict) -> list[str]:
    return [s["step_id"] for s in ed["steps"]]


def _demo_events(editor, view: str, demo_id: str):
    import polars as pl

    f = editor.events(view)
    return f.filter(pl.col("demo_id") == demo_id) if f.height else f


def test_open_writes_an_adaptation_of_the_source_in_its_scene(editor):
    ed = editor.open(SRC, scene_id=TARGET_SCENE)
    assert ed["version"] == 1 and ed["provider"] == "adaptation" and ed["parent_demo_id"] == SRC
    assert ed["robot"] == "fetch" and ed["scene_id"] == TARGET_SCENE and ed["user"] == "alice"
    assert _ids(ed) == ["s1", "s2", "s3", "s4", "s5", "s6"]
    assert [s["index"] for s in ed["steps"]] == list(range(6)) and {s["arm"] for s in ed["steps"]} == {
        "right"
    }
    assert all(s["reachable"] for s in ed["steps"]) and ed["unreachable"] == 0
    started = _demo_events(editor, "demonstration_started", ed["demo_id"])
    assert started.height == 1 and started["parent_demo_id"][0] == SRC
    assert started["provider"][0] == "adaptation" and started["actor_kind"][0] == "local_user"
    # the source's box1 is matched to the target scene's box1 (identical boxes: nearest one)
    assert ed["matching"] == [{"landmark_id": "box1", "matched_to": "box1", "l1_m": 0.0, "closest": "box1"}]
    assert {lm["landmark_id"] for lm in ed["scene"]["landmarks"]} == {"box1", "box2", "box3"}
    # the PbD+A table (`robots.scenes.pbda_table`): the boxes stand on it
    assert ed["scene"]["table"] == {"x": [0.45, 1.05], "y": [-0.45, 0.45], "height": 0.745}
    assert all(
        abs(lm["pose_base"][2] - lm["dims"][2] / 2 - 0.745) < 1e-6 for lm in ed["scene"]["landmarks"]
    )
    frames = {s["frame"]["kind"] for s in ed["steps"]}
    assert "landmark" in frames
    # the open answer is the GET answer
    got = editor.client.get("/api/e/demonstration", params={"demo_id": ed["demo_id"]}).json()
    assert got["steps"] == ed["steps"] and got["version"] == ed["version"]


def test_duplicate_appends_copies_at_the_end_keeping_a_copied_group(editor):
    ed = editor.open(SRC)
    ed = editor.op(ed, "group", step_ids=["s1", "s2", "s3"])
    before = _abs(ed)
    out = editor.op(ed, "duplicate", step_ids=["s2", "s3"])
    assert out["op"]["created_step_ids"] == ["s2.copy1", "s3.copy1"]
    assert _ids(out) == ["s1", "s2", "s3", "s4", "s5", "s6", "s2.copy1", "s3.copy1"]
    rows = {s["step_id"]: s for s in out["steps"]}
    assert rows["s3.copy1"]["frame"]["step_id"] == "s2.copy1"  # a copied group stays a group
    assert rows["s2.copy1"]["frame"]["step_id"] == "s1"
    np.testing.assert_allclose(_abs(out)["s2.copy1"], before["s2"], atol=1e-6)
    ev = _demo_events(editor, "step_duplicated", ed["demo_id"])
    assert ev.height == 2 and ev["gesture_id"].n_unique() == 1
    assert out["version"] == ed["version"] + 2


def test_delete_keeps_the_absolute_pose_of_dependent_steps(editor):
    ed = editor.open(SRC)
    ed = editor.op(ed, "group", step_ids=["s3", "s4", "s5"])
    before = _abs(ed)
    out = editor.op(ed, "delete", step_ids=["s4"])
    assert _ids(out) == ["s1", "s2", "s3", "s5", "s6"]
    np.testing.assert_allclose(_abs(out)["s5"], before["s5"], atol=1e-6)
    assert {s["step_id"]: s for s in out["steps"]}["s5"]["frame"]["step_id"] == "s3"


def test_reorder_puts_the_arm_in_the_new_order(editor):
    ed = editor.open(SRC)
    before = _abs(ed)
    out = editor.op(ed, "reorder", arm="right", order=["s4", "s5", "s6", "s1", "s2", "s3"])
    assert _ids(out) == ["s4", "s5", "s6", "s1", "s2", "s3"]
    assert [s["index"] for s in out["steps"]] == list(range(6))
    for sid, p in _abs(out).items():
        np.testing.assert_allclose(p, before[sid], atol=1e-6)


@pytest.mark.parametrize(
    "frame, kind",
    [
        ({"kind": "base"}, "base"),
        ({"kind": "landmark", "landmark_id": "box2"}, "landmark"),
        ({"kind": "previous"}, "previous"),
        ({"kind": "step", "step_id": "s1"}, "step"),
    ],
)
def test_change_frame_keeps_the_absolute_pose(editor, frame, kind):
    ed = editor.open(SRC, scene_id=TARGET_SCENE)
    before = _abs(ed)
    out = editor.op(ed, "change_frame", step_id="s4", frame=frame)
    row = {s["step_id"]: s for s in out["steps"]}["s4"]
    assert row["frame"]["kind"] == kind
    np.testing.assert_allclose(_abs(out)["s4"], before["s4"], atol=1e-6)
    assert _demo_events(editor, "step_frame_changed", ed["demo_id"]).height == 1


def test_group_and_move_the_group_with_the_gizmo_pose(editor):
    ed = editor.open(SRC, scene_id=TARGET_SCENE)
    ed = editor.op(ed, "group", step_ids=["s1", "s2", "s3", "s4"])
    rows = {s["step_id"]: s for s in ed["steps"]}
    assert [rows[s]["frame"]["kind"] for s in ("s2", "s3", "s4")] == ["previous"] * 3
    before = _abs(ed)
    target = before["s1"].copy()
    target[:3] += [0.02, -0.10, 0.03]
    target[3:] = geometry.quat_multiply(geometry.quat_from_rpy(0.0, 0.0, 0.3), before["s1"][3:])
    out = editor.op(ed, "move", step_ids=["s1"], pose_base=target.tolist())
    after = _abs(out)
    np.testing.assert_allclose(after["s1"][:3], target[:3], atol=1e-5)
    assert geometry.angle_between(after["s1"][3:], target[3:]) < 1e-5
    # the grouped steps follow rigidly: their pose relative to s1 is unchanged
    for sid in ("s2", "s3", "s4"):
        np.testing.assert_allclose(
            geometry.relative(after["s1"], after[sid])[:3],
            geometry.relative(before["s1"], before[sid])[:3],
            atol=1e-5,
        )
    for sid in ("s5", "s6"):  # not in the group
        np.testing.assert_allclose(after[sid], before[sid], atol=1e-9)
    moved = _demo_events(editor, "step_moved", ed["demo_id"])
    assert moved.height == 1 and moved["step_id"][0] == "s1"


def test_only_the_steps_an_edit_moves_reach_the_engine(editor):
    """A group, an undo and a redo leave every base-frame pose as it was (up to rounding): the
    engine is not asked again; a move asks only for the steps it moved (the group's)."""
    ed = editor.open(SRC, scene_id=TARGET_SCENE)
    checker = editor.state.editor_checker("fetch")
    solved = checker.solved
    ed2 = editor.op(ed, "group", step_ids=["s1", "s2", "s3", "s4"])
    assert checker.solved == solved
    assert [s["reachable"] for s in ed2["steps"]] == [s["reachable"] for s in ed["steps"]]
    assert [s["joints"] for s in ed2["steps"]] == [s["joints"] for s in ed["steps"]]
    ed3 = editor.op(ed2, "move", step_ids=["s1"], delta={"dy": -0.0731})  # a pose no one asked yet
    assert checker.solved == solved + 4  # s1 and the three steps grouped to it
    ed4 = editor.op(editor.op(ed3, "undo"), "redo")
    assert checker.solved == solved + 4
    assert ed4["steps"] == ed3["steps"]


def test_the_servers_start_warms_the_opens_of_the_study_demonstrations(editor):
    """`warm_editor` (the server's start) leaves the reachability of each PbD+A source
    demonstration in its scenario's scenes in the checker's cache: the first open of one there
    asks the engine nothing (it was the open's p99)."""
    from pbd.web.editor import _warm_opens

    checker = editor.state.editor_checker("fetch")
    with checker._lock:
        checker._cache.clear()
    src = "pbda-sim/pbda/s3/source/pbda/expert/t1"
    _warm_opens(editor.state)
    solved = checker.solved
    ed = editor.open(src, scene_id="pbda-sim/pbda/s3/target")
    assert checker.solved == solved and len(ed["steps"]) == 21 and ed["unreachable"] == 0
    with checker._lock:
        checker._cache.clear()
    editor.open(src, scene_id="pbda-sim/pbda/s3/target")
    assert checker.solved > solved  # not warmed: the engine answers the open


def test_move_several_steps_by_a_delta_is_one_gesture(editor):
    ed = editor.open(SRC)
    before = _abs(ed)
    out = editor.op(ed, "move", step_ids=["s5", "s6"], delta={"dz": 0.05})
    after = _abs(out)
    for sid in ("s5", "s6"):
        np.testing.assert_allclose(after[sid][:3], before[sid][:3] + np.array([0, 0, 0.05]), atol=1e-6)
    ev = _demo_events(editor, "step_moved", ed["demo_id"])
    assert ev.height == 2 and ev["gesture_id"].n_unique() == 1
    assert out["effort"]["mod_gestures"] == 1


def test_drag_updates_with_one_gesture_id_are_one_gesture(editor):
    ed = editor.open(SRC)
    for dz in (0.01, 0.01, 0.01):
        ed = editor.op(ed, "move", step_ids=["s5"], delta={"dz": dz}, gesture_id="drag-1")
    assert ed["effort"]["mod_gestures"] == 1
    undone = editor.op(ed, "undo")
    assert not undone["can_undo"]  # the three updates were one undo step


def test_record_a_step_at_the_gizmo_pose_is_a_demo_gesture(editor):
    ed = editor.open(None, scene_id=TARGET_SCENE, action_id="pbda/s1/target", robot="fetch")
    assert ed["steps"] == [] and ed["provider"] == "local_user"
    box2 = {lm["landmark_id"]: lm for lm in ed["scene"]["landmarks"]}["box2"]["pose_base"]
    near = [box2[0], box2[1], box2[2] + 0.1, *geometry.quat_from_rpy(0.0, np.pi / 2, 0.0)]
    out = editor.op(ed, "record", pose_base=near, gripper="open")
    assert out["op"]["created_step_ids"] == ["s1"]
    row = out["steps"][0]
    assert row["frame"] == {"kind": "landmark", "landmark_id": "box2", "step_id": None, "label": "box2"}
    assert row["gripper"] == "open"
    np.testing.assert_allclose(row["pose_base"], near, atol=1e-6)
    far = [0.3, 1.5, 1.0, 0, 0, 0, 1]  # no landmark within 0.40 m: base frame; beyond reach
    out = editor.op(out, "record", pose_base=far, gripper="closed")
    row = out["steps"][1]
    assert row["frame"]["kind"] == "base" and not row["reachable"]
    assert row["reason"]["kind"] == "beyond_reach" and row["reason"]["by_m"] > 0
    assert out["unreachable"] == 1
    assert out["effort"] == {**out["effort"], "demo_gestures": 2, "mod_gestures": 0}


def test_finish_completes_and_edits_still_apply(editor):
    ed = editor.open(SRC)
    done = editor.op(ed, "finish")
    assert done["completed"] and done["version"] == ed["version"] + 1
    assert editor.op(done, "delete", step_ids=["s6"])["steps"][-1]["step_id"] == "s5"


def test_a_retried_request_appends_nothing(editor):
    ed = editor.open(SRC)
    body = {
        "client_event_id": new_id(),
        "demo_id": ed["demo_id"],
        "expected_version": ed["version"],
        "op": "delete",
        "step_ids": ["s6"],
    }
    first = editor.post("/api/e/ops", body).json()
    again = editor.post("/api/e/ops", body)
    assert again.status_code == 200 and again.json()["version"] == first["version"]
    assert _demo_events(editor, "step_deleted", ed["demo_id"]).height == 1


def test_open_in_a_scene_observed_live_matches_its_landmarks(editor):
    box = {"landmark_id": "obj7", "dims": [0.065, 0.075, 0.07], "pose_base": [0.62, 0.05, 0.78, 0, 0, 0, 1]}
    ed = editor.open(SRC, scene_id="live/scene-1", observed=[box])
    assert ed["matching"][0]["matched_to"] == "obj7"  # footprint order: l and w swapped still match
    assert ed["scene"]["landmarks"][0]["object_id"] == "obj7"
    lm_steps = [s for s in ed["steps"] if s["frame"]["kind"] == "landmark"]
    src = editor.state.proj.demonstration(SRC)
    rec = {s.id: p for s, p in zip(src.all_steps, src.resolve(src.recorded_scenario()), strict=True)}
    old_box = src.landmark("box1").pose_array()
    for s in lm_steps:  # steps relative to the box moved with it
        np.testing.assert_allclose(
            np.array(s["pose_base"][:3]) - rec[s["step_id"]][:3],
            np.array(box["pose_base"][:3]) - old_box[:3],
            atol=1e-6,
        )
    observed = editor.events("landmarks_observed")
    assert observed.filter(observed["scene_id"] == "live/scene-1").height == 1


def test_an_unmatched_landmark_refuses_the_open_naming_the_closest_candidate(editor):
    head = editor.state.head
    big = {"landmark_id": "crate", "dims": [0.30, 0.20, 0.20], "pose_base": [0.6, 0.0, 0.8, 0, 0, 0, 1]}
    r = editor.post(
        "/api/e/open",
        {"client_event_id": new_id(), "source_demo_id": SRC, "scene_id": "live/scene-2", "observed": [big]},
    )
    assert r.status_code == 422
    err = r.json()
    assert err["error"]["field"] == "landmarks.box1" and err["error"]["value"] == "box1"
    assert "crate" in err["error"]["message"] and "L1" in err["error"]["message"]
    assert err["matching"][0]["closest"] == "crate" and err["matching"][0]["l1_m"] > 0.075
    assert editor.state.head == head  # nothing written


def test_execute_writes_a_simulated_execution_and_its_recording(editor):
    ed = editor.open("pbda-sim/pbda/s4/source/pbda/expert/t1")
    r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
    assert r.status_code == 200, r.text
    ex = r.json()["execution"]
    assert ex["source"] == "simulated" and ex["outcome"] == "success" and ex["failure_reason"] is None
    fin = _demo_events(editor, "execution_finished", ed["demo_id"])
    assert fin.height == 1 and fin["source"][0] == "simulated" and fin["outcome"][0] == "success"
    rrd = editor.client.get(ex["recording"]["url"])
    assert rrd.status_code == 200 and len(rrd.content) > 1000
    assert r.json()["demonstration"]["last_execution"]["execution_id"] == ex["execution_id"]
    # the source's order adapted wrongly (box2 first is scenario 4's target, not its source goal)
    ed = editor.op(
        r.json()["demonstration"],
        "reorder",
        arm="right",
        order=[f"s{k}" for k in (7, 8, 9, 10, 11, 12, 1, 2, 3, 4, 5, 6)],
    )
    r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
    ex = r.json()["execution"]
    assert ex["outcome"] == "failure" and ex["failure_reason"] == "wrong_order" and ex["detail"]


def test_a_restarted_server_rebuilds_the_same_editor_state(editor):
    from pbd.web.state import WebState

    ed = editor.open(SRC)
    ed = editor.op(ed, "duplicate", step_ids=["s1", "s2"])
    ed = editor.op(ed, "move", step_ids=["s1.copy1"], delta={"dy": -0.1})
    ed = editor.op(ed, "undo")
    r = editor.post("/api/e/execute", {"client_event_id": new_id(), "demo_id": ed["demo_id"]})
    ex = r.json()["execution"]
    assert ex["detail"] and ex["recording"]["path"]
    ed = r.json()["demonstration"]
    fresh = WebState(editor.state.store, checker=editor.state.checker, oracle=editor.state.oracle)
    again = fresh.editor_view(fresh.editor_rt(ed["demo_id"]))
    for k in ("steps", "version", "can_undo", "can_redo", "effort"):
        assert again[k] == ed[k], k
    last = again["last_execution"]  # rebuilt from ExecutionFinished (the detail text is not logged)
    assert {k: last[k] for k in ("execution_id", "outcome", "recording")} == {
        k: ex[k] for k in ("execution_id", "outcome", "recording")
    }


def test_a_2014_seed_and_a_crowd_fix_open_on_the_pr2(web, join, fix_pose):
    """The crowd study's app: a seed (PR2, its recorded scene) and a fix made in this server run
    open in the editor like any demonstration; the PR2 reachability answers every step."""
    from starlette.testclient import TestClient

    from pbd.web.testing import editor_login

    w = join("link", "worker=editor-src")
    w.view_instructions()
    task = w.task(w.session()["tasks"][0]["task_id"])
    step, pose = fix_pose(task)
    fixed = w.move(task, step, pose).json()
    c = TestClient(web.app)
    csrf = editor_login(c, web.token, "carol")
    cat = c.get("/api/e/catalog").json()
    seed = next(d for d in cat["demonstrations"] if d["robot"] == "pr2" and d["provider"] == "local_user")
    for src in (seed["demo_id"], fixed["demo"]["demo_id"]):
        r = c.post("/api/e/open", json={"client_event_id": new_id(), "source_demo_id": src},
                   headers={"X-CSRF-Token": csrf})
        assert r.status_code == 201, r.text
        ed = r.json()
        assert ed["robot"] == "pr2" and ed["parent_demo_id"] == src and ed["steps"]
        assert {s["arm"] for s in ed["steps"]} <= {"left", "right"}
        assert all(isinstance(s["reachable"], bool) for s in ed["steps"])
        crowd = task["scene"]  # the crowd task page's table and torso, drawn by the same component
        assert (ed["scene"]["table"], ed["scene"]["joints"]) == (crowd["table"], crowd["joints"])
    # the fix is opened as edited: its moved step at the fix's pose in the fix's frame
    fix_step = next(s for s in fixed["demo"]["steps"] if s["step_id"] == step)
    mine = next(s for s in ed["steps"] if s["step_id"] == step)
    assert mine["pose_in_frame"] == fix_step["pose_in_frame"]
    r = c.post("/api/e/execute", json={"client_event_id": new_id(), "demo_id": ed["demo_id"]},
               headers={"X-CSRF-Token": csrf})
    assert r.status_code == 409 and r.json()["error"]["field"] == "scene_id"


def test_an_execution_runs_in_the_execution_process_with_the_same_answer_as_in_process(editor, tmp_path):
    """Executions run outside the server's process (its GIL stays with the other users'
    operations); the job is the same function, so the answer is the one it gives in process."""
    import os

    from pbd.web import editor as mod

    ed = editor.open(SRC, scene_id="pbda-sim/pbda/s1/source")
    rt = editor.state.editor_demos[ed["demo_id"]]
    demo = rt.demo()
    scene, goal = editor.state._exec_scene(rt.scene_id)
    scenario = editor.state._current_scene(rt, demo)[0]
    pool = mod._pool()
    assert pool is not None and mod._READY is not None
    pid = mod._READY.result(timeout=120)
    assert pool.submit(os.getpid).result() == pid != os.getpid()
    there = mod._run_execution(tmp_path / "a", "x/exec/1", demo, scene, goal, scenario, rt.robot)
    here = mod._execution_job(tmp_path / "b", "x/exec/1", demo, scene, goal, scenario, rt.robot)
    assert there == here and there[0] == "success", (there, here)
    from assets.recordings_build import RECORDINGS_DIR, recording_file_name

    for d in ("a", "b"):
        assert (tmp_path / d / RECORDINGS_DIR / recording_file_name("x/exec/1")).stat().st_size > 0


def _policies(pid: int) -> dict[int, tuple[int, int]]:
    """Thread id -> (scheduling policy, niceness) of every thread of process `pid`."""
    import os

    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(t)] = (os.sched_getscheduler(int(t)), os.getpriority(os.PRIO_PROCESS, int(t)))
        except OSError:  # ended meanwhile
            continue
    return out


def test_the_execution_process_runs_every_thread_at_idle_priority(editor, tmp_path, monkeypatch):
    """Below every other user of the CPU: SCHED_IDLE, for every thread of the execution process
    (numpy's BLAS threads start before its initializer, rerun's with the first recording), after
    an execution as before it. An execution starved of CPU for `EXECUTOR_STARVED_S` finishes at
    niceness +10 instead, then the process is idle again."""
    import os

    from pbd.web import editor as mod

    if not hasattr(os, "SCHED_IDLE") or not os.path.isdir("/proc/self/task"):
        pytest.skip("SCHED_IDLE and /proc are Linux's")
    assert mod._pool() is not None and mod._READY is not None
    pid = mod._READY.result(timeout=120)
    before = _policies(pid)
    assert len(before) >= 2 and {p for p, _ in before.values()} == {os.SCHED_IDLE}, before
    ed = editor.open(SRC, scene_id="pbda-sim/pbda/s1/source")
    rt = editor.state.editor_demos[ed["demo_id"]]
    demo = rt.demo()
    scene, goal = editor.state._exec_scene(rt.scene_id)
    scenario = editor.state._current_scene(rt, demo)[0]
    args = (demo, scene, goal, scenario, rt.robot)
    assert mod._run_execution(tmp_path, "x/exec/idle", *args)[0] == "success"
    after = _policies(pid)
    assert len(after) >= len(before) and {p for p, _ in after.values()} == {os.SCHED_IDLE}, after
    if os.geteuid() != 0:
        return  # leaving SCHED_IDLE needs CAP_SYS_NICE (or RLIMIT_NICE): the starved case stays idle
    raised = []

    def set_normal(p, nice):  # the policies just after the server raised them, the job running
        ok = real(p, nice)
        raised.append((ok, _policies(p), nice))
        return ok

    real = mod._set_normal
    monkeypatch.setattr(mod, "_set_normal", set_normal)
    monkeypatch.setattr(mod, "EXECUTOR_STARVED_S", 0.0)  # every execution counts as starved
    assert mod._run_execution(tmp_path, "x/exec/starved", *args)[0] == "success"
    [(ok, during, nice)] = raised
    assert ok and nice == min(19, os.getpriority(os.PRIO_PROCESS, 0) + mod.EXECUTOR_NICE)
    assert set(during.values()) == {(os.SCHED_OTHER, nice)}, during
    assert {p for p, _ in _policies(pid).values()} == {os.SCHED_IDLE}  # idle again after it


def test_the_servers_start_waits_for_the_execution_process(tmp_path, monkeypatch):
    """`warm_editor` (the server's start, before it serves) starts the execution process and
    returns once it can take a job: the first execution does not wait for its start. (It leaves
    the collector alone: `pbd serve` freezes the heap after it, tests/web/test_serving.py.)"""
    import gc

    from pbd.web import editor as mod
    from pbd.web.testing import editor_app

    mod.shutdown_executor()  # the session's pool: this server's start makes its own
    app, _ = editor_app(tmp_path / "data")
    try:
        assert mod._READY is None
        gc.unfreeze()
        monkeypatch.setattr(mod, "_READY_WAIT_S", 600.0)  # a loaded machine starts it slowly
        mod.warm_editor(app.state.web)
        assert mod._READY is not None and mod._READY.done() and mod._READY.exception() is None
        assert gc.get_freeze_count() == 0  # a test process goes on: nothing frozen for good
    finally:
        app.state.web.close()
        mod.shutdown_executor()


def test_the_execution_process_never_outlives_its_server(tmp_path):
    """A server killed with SIGKILL runs no shutdown: its execution process sees its parent gone
    and exits (it would otherwise linger, holding the server's output open)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    code = (
        "import os, sys, time\n"
        "from pbd.web import editor\n"
        "pool = editor._pool()\n"
        "print(pool.submit(os.getpid).result(), flush=True)\n"
        "time.sleep(600)\n"
    )
    root = Path(__file__).resolve().parents[2]
    server = subprocess.Popen([sys.executable, "-c", code], cwd=root, stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        child = int(server.stdout.readline())
        assert child != server.pid and os.path.exists(f"/proc/{child}")
    finally:
        server.send_signal(signal.SIGKILL)
        server.wait()
        if server.stdout is not None:
            server.stdout.close()
    deadline = time.time() + 30
    while os.path.exists(f"/proc/{child}") and time.time() < deadline:
        try:  # reaped by init; a zombie has no cmdline
            if not Path(f"/proc/{child}/cmdline").read_bytes():
                break
        except OSError:
            break
        time.sleep(0.2)
    gone = not os.path.exists(f"/proc/{child}") or not Path(f"/proc/{child}/cmdline").read_bytes()
    assert gone, f"execution process {child} outlived its server"


def test_an_operation_answers_its_server_side_phases(editor):
    """`Server-Timing` of POST /api/e/ops: every phase, on the server's clock, within the total."""
    ed = editor.open(SRC)
    r = editor.post_op(ed, "duplicate", step_ids=["s2"])
    assert r.status_code == 200, r.text
    phases = {}
    for part in r.headers["server-timing"].split(","):
        name, _, dur = part.strip().partition(";dur=")
        phases[name] = float(dur)
    assert set(phases) == {"queue", "lock", "op", "append", "view", "encode", "cpu", "total"}
    assert all(v >= 0 for k, v in phases.items() if k != "op")
    assert phases["append"] > 0 and phases["view"] > 0  # the store's commit and the answer's rows
    parts = sum(phases[k] for k in ("queue", "lock", "op", "append", "view", "encode"))
    assert abs(parts - phases["total"]) < 0.05  # (rounded to 0.01 ms each)
    assert r.json()["op"]["op"] == "duplicate"  # the body is the same EDITOR answer
