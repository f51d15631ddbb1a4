"""Read models: a restarted server rebuilds the same state from the log; edits are converted
from the base frame into the step's frame; reachability is cached per pose; the robot learns
(live coverage from the batched engine, queries chosen by the incremental strategy)."""

from __future__ import annotations

import numpy as np
import pytest

from pbd.web.reach import StepChecker, reason_beyond_reach
from pbd.web.state import WebState
from pbd.web.testing import new_id
from pbd_model.queries import fix_reachability
from pipelines.store import Store


def _snapshot(state: WebState) -> dict:
    out = {}
    for tid, t in state.tasks.items():
        d = state.demo_of(t)
        out[tid] = (
            t.worker_id,
            t.action,
            t.index,
            t.scenario_id,
            t.candidate,
            t.status,
            t.version,
            [
                (g.gesture_id, g.step_id, g.before.round(9).tolist(), g.after.round(9).tolist())
                for g in t.undo
            ],
            [g.gesture_id for g in t.redo],
            d.local_poses.round(9).tolist(),
            sorted(t.opened_by),
        )
    sessions = {
        k: (
            s.worker_id,
            s.phase,
            list(s.task_ids),
            s.platform,
            s.platform_worker_id,
            s.assignment_id,
            s.turk_submit_to,
        )
        for k, s in state.sessions.items()
    }
    studies = {
        k: (
            s.platform,
            s.tasks_per_action,
            s.confidence_scale,
            s.completion_code,
            s.seed_ids,
            [lr.asked.tolist() for lr in s.learners],
            [sorted(lr.open.items()) for lr in s.learners],
            [lr.covered.tolist() for lr in s.learners],
        )
        for k, s in state.studies.items()
    }
    return {
        "tasks": out,
        "sessions": sessions,
        "studies": studies,
        "tokens": dict(state.tokens),
        "seen": set(state.seen),
        "versions": dict(state.versions),
    }


def test_a_restarted_server_rebuilds_the_same_state(web, join, fix_pose):
    w = join("prolific", "PROLIFIC_PID=restart1")
    w.view_instructions()
    s = w.session()
    t0 = w.task(s["tasks"][0]["task_id"])
    step, pose = fix_pose(t0)
    t1 = w.move(t0, step, pose).json()
    w.post(
        f"/api/w/tasks/{t0['task_id']}/undo", {"client_event_id": new_id(), "expected_version": t1["version"]}
    )
    w.submit(s["tasks"][1]["task_id"], 2)
    w.skip(s["tasks"][2]["task_id"])
    live = web.state
    live.wait_coverage()
    again = WebState(Store(web.data), checker=live.checker, oracle=live.oracle, background=False)
    assert _snapshot(again) == _snapshot(live)
    # and the worker resumes against the restarted server with the cookie they hold
    token = w.c.cookies["pbd_session"]
    assert again.session_for(token).worker_id == s["worker_id"]


def test_an_edit_is_stored_in_the_steps_frame(web, join):
    w = join("link", f"worker=frames-{new_id()[:8]}")
    w.view_instructions()
    state = web.state
    tid = w.session()["tasks"][2]["task_id"]  # action 2: steps relative to the plate and the base
    task = w.task(tid)
    rel = next(s for s in task["demo"]["steps"] if s["frame"]["kind"] == "landmark")
    target = list(rel["pose_base"])
    target[0] += 0.03
    target[2] += 0.02
    r = w.move(task, rel["step_id"], target)
    assert r.status_code == 200
    moved = state.store.read(event_type="StepMoved", stream=f"{tid}/fix")[-1].event
    t = state.tasks[tid]
    lm = t.scenario.pose_arrays()[rel["frame"]["landmark_id"]]
    from pbd_model import geometry

    local = np.array([moved.x, moved.y, moved.z, moved.qx, moved.qy, moved.qz, moved.qw])
    np.testing.assert_allclose(geometry.compose(lm, local)[:3], target[:3], atol=1e-9)
    got = next(s for s in r.json()["demo"]["steps"] if s["step_id"] == rel["step_id"])
    np.testing.assert_allclose(got["pose_base"][:3], target[:3], atol=1e-6)
    np.testing.assert_allclose(got["pose_in_frame"], local, atol=1e-6)


def test_reachability_is_cached_per_pose_so_an_edit_resolves_only_the_moved_step(web, join, fix_pose):
    w = join("link", f"worker=cache-{new_id()[:8]}")
    w.view_instructions()
    task = w.task(w.session()["tasks"][0]["task_id"])
    checker = web.state.checker
    before = checker.solved
    w.task(task["task_id"])
    assert checker.solved == before  # nothing moved: every pose from the cache
    step, pose = fix_pose(task)
    pose = [pose[0] + 1e-4, *pose[1:]]  # a pose never seen
    w.move(task, step, pose)
    assert checker.solved == before + 1  # the moved step only (no step hangs off it in this seed)


def test_an_edits_reachability_is_asked_before_its_append_is_awaited(web, join, fix_pose, monkeypatch):
    """The engine's work for an edit's answer comes between queueing the append and waiting for
    it (under concurrent edits, while another request's group commit writes ours), and the
    answer finds it cached: the moved pose is solved once, before the wait."""
    w = join("link", f"worker=ahead-{new_id()[:8]}")
    w.view_instructions()
    task = w.task(w.session()["tasks"][0]["task_id"])
    checker = web.state.checker
    before = checker.solved
    at_wait: list[int] = []
    settle = web.state._settle

    def spy(write):
        at_wait.append(checker.solved)
        return settle(write)

    monkeypatch.setattr(web.state, "_settle", spy)
    step, pose = fix_pose(task)
    pose = [pose[0] + 2e-4, *pose[1:]]  # a pose never seen
    r = w.move(task, step, pose)
    assert r.status_code == 200, r.text
    assert at_wait == [before + 1]  # solved before the append was awaited
    assert checker.solved == before + 1  # and not again for the answer
    assert r.json()["version"] == task["version"] + 2  # the fix's start and the move


def test_unreachable_steps_say_why():
    checker = StepChecker("pr2")
    far = np.array([[2.0, -0.2, 0.8, 0, 0, 0, 1.0]])
    [ans] = checker.check(["right"], far)
    assert not ans.reachable and ans.reason["kind"] == "beyond_reach"
    by = reason_beyond_reach(checker.robot.arm("right"), far)[0]
    assert ans.reason["by_m"] == pytest.approx(by, abs=1e-3) and 1.0 < by < 1.5
    assert ans.reason["text"] == f"beyond the right arm's reach by {by:.2f} m"
    near = np.array([[0.6, -0.2, 0.8, 0, 0, 0, 1.0]])
    assert reason_beyond_reach(checker.robot.arm("right"), near)[0] < 0


def test_live_coverage_is_the_batched_engines_answer_for_each_fix(web):
    state = web.state
    state.wait_coverage()
    st = state.studies[web.studies["link"]]
    for learner in st.learners:
        fixes = [
            state.demo_of(t)
            for t in state.tasks.values()
            if t.study_id == st.study_id and t.action == learner.action and t.status == "submitted"
        ]
        assert learner.fixes_checked == len(fixes)
        if not fixes:
            continue
        local = np.stack([f.local_poses for f in fixes])
        want = fix_reachability(learner.arrays, local, learner.tests, learner.oracle).any(axis=0)
        assert learner.covered.tolist() == want.tolist()


def test_queries_go_to_unasked_candidates_first_and_follow_the_model(web):
    learner = web.state.studies[web.studies["link"]].learners[1]
    rng = np.random.default_rng(0)
    picks = learner.choose(3, rng)
    assert len(set(picks)) == 3
    if (learner.asked == 0).sum() >= 3:
        assert all(learner.asked[p] == 0 for p in picks)
    # the first pick maximises the expected new coverage among the least-asked candidates
    weight = (~learner.covered).astype(float)
    for q in learner.open.values():
        weight *= 1 - learner.g[q]
    gain = learner.g @ weight
    free = learner.asked == learner.asked.min()
    assert gain[picks[0]] == pytest.approx(gain[free].max())


def test_a_worker_is_never_given_one_candidate_twice_while_the_pool_has_others(web):
    """Two least-asked candidates and three tasks: the third is the next least-asked, not a
    repeat of the first two (the CI run at 6f8065e drew [7, 11, 7] from a shared learner)."""
    learner = web.state.studies[web.studies["link"]].learners[1]
    saved = learner.asked.copy()
    try:
        learner.asked[:] = 2  # (without the rule, 0 and 1, still the least asked, come again)
        learner.asked[[0, 1]] = 0
        for seed in range(20):
            picks = learner.choose(3, np.random.default_rng(seed))
            assert len(set(picks)) == 3 and set(picks[:2]) == {0, 1}, picks
    finally:
        learner.asked[:] = saved


def test_the_sensor_requests_the_assets_of_the_webs_event_types():
    from assets.definitions import AFFECTED_BY_EVENT_TYPE, affected_assets
    from pbd_model.events.web import __all__ as web_types

    for name in web_types:
        if name != "Platform":
            assert name in AFFECTED_BY_EVENT_TYPE, name
    assert "demonstrations" in affected_assets(["EditReverted", "StepMoved"])
    assert "questionnaire_summary" in affected_assets(["QuestionnaireTextAnswered"])


def test_the_live_fix_equals_the_projections_fold_of_its_events(web, join, fix_pose):
    from pbd_model.projection import project

    w = join("link", f"worker=fold-{new_id()[:8]}")
    w.view_instructions()
    task = w.task(w.session()["tasks"][3]["task_id"])
    state = web.state
    for dz in (0.01, 0.02, -0.01):
        step = task["demo"]["steps"][1]
        pose = list(step["pose_base"])
        pose[2] += dz
        task = w.move(task, step["step_id"], pose).json()
    t = state.tasks[task["task_id"]]
    live = state.demo_of(t)
    seed_id = state.studies[t.study_id].seed_ids[t.action - 1]
    folded = project([*state._seed_prefix(seed_id), *state.store.read(stream=t.fix_id)]).demonstration(
        t.fix_id
    )
    assert live.is_close(folded, atol_m=1e-12, atol_rad=1e-12)


def test_concurrent_workers_writes_are_all_applied_in_the_logs_order(web, join, fix_pose):
    """Edits of several workers at once (threads, as the server's pool runs them): each answered
    with its own task, none lost, and the live read models equal a fold of the log."""
    import threading

    workers = [join("link", f"worker=concurrent{k}") for k in range(6)]
    tasks = []
    for w in workers:
        w.view_instructions()
        tasks.append(w.task(w.session()["tasks"][0]["task_id"]))
    errors: list[str] = []

    def work(w, task) -> None:
        step, pose = fix_pose(task)
        for k in range(3):
            p = list(pose)
            p[2] += 0.01 * k
            r = w.move(task, step, p)
            if r.status_code != 200:
                errors.append(r.text)
                return
            if r.json()["version"] != task["version"] + (2 if task["version"] == 0 else 1):
                errors.append(f"version {r.json()['version']} after {task['version']}")
            task = r.json()

    ts = [threading.Thread(target=work, args=(w, t)) for w, t in zip(workers, tasks, strict=True)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(120)
    assert not errors
    live = web.state
    live.wait_coverage()
    for t in tasks:
        assert live.tasks[t["task_id"]].version == 4  # DemonstrationStarted + 3 StepMoved
    again = WebState(Store(web.data), checker=live.checker, oracle=live.oracle, background=False)
    assert _snapshot(again) == _snapshot(live)


def test_a_write_the_store_cannot_make_is_503_saves_nothing_and_the_retry_commits_once(web, join, fix_pose):
    import errno
    import os

    from pipelines.store import durable

    w = join("link", "worker=disk-full")
    w.view_instructions()
    task = w.task(w.session()["tasks"][0]["task_id"])
    step, pose = fix_pose(task)
    body = {"client_event_id": new_id(), "expected_version": task["version"], "step_id": step,
            "pose_base": pose, "final": True}
    url = f"/api/w/tasks/{task['task_id']}/edits"
    head = web.store.head()

    def full(name: str) -> None:
        if name == "segment_write":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    durable.inject(full)
    try:
        r = w.post(url, body)
    finally:
        durable.inject()
    assert r.status_code == 503, r.text
    assert r.json()["error"]["field"] == "store" and "nothing was saved" in r.json()["error"]["message"]
    assert web.store.head() == head
    assert web.state.tasks[task["task_id"]].version == task["version"]
    r = w.post(url, body)  # the page retries with the same client_event_id
    assert r.status_code == 200, r.text
    after = web.store.head()
    assert after > head
    assert w.post(url, body).status_code == 200 and web.store.head() == after  # no duplicate


class _CountingOracle:
    """The learner's oracle, counting the poses it is asked about."""

    def __init__(self, oracle):
        self.oracle, self.asked = oracle, 0

    def __call__(self, arms, poses):
        self.asked += len(poses)
        return self.oracle(arms, poses)

    def __getattr__(self, name):
        return getattr(self.oracle, name)


def _moved(d, step_ids, dx):
    """`d` with the steps `step_ids` moved by `dx` [m] along x of their frames."""
    steps = {}
    for arm, ss in d.steps.items():
        steps[arm] = tuple(
            s.with_pose(s.pose_array() + np.r_[dx, 0, 0, 0, 0, 0, 0]) if s.id in step_ids else s for s in ss
        )
    return d.with_steps(steps)


def test_fix_coverage_asks_the_engine_only_about_moved_steps_and_answers_as_the_full_check(web):
    st = web.state.studies[web.studies["link"]]
    checked = 0
    for learner in st.learners:
        if not learner.test_ids:
            continue
        seed = learner.seed
        ids = list(seed.step_ids)
        fixes = {
            "unchanged": seed,
            "one moved 3 cm": _moved(seed, ids[:1], 0.03),
            "two moved 5 cm": _moved(seed, ids[1:3], -0.05),
            "every step moved": _moved(seed, ids, 0.02),
            "one moved out of reach": _moved(seed, ids[-1:], 1.5),
        }
        real = learner.oracle
        for name, fix in fixes.items():
            full = fix_reachability(learner.arrays, fix.local_poses[None], learner.tests, real)[0]
            counting = _CountingOracle(real)
            learner.oracle = counting
            try:
                got = learner.fix_coverage(fix)
            finally:
                learner.oracle = real
            assert got.dtype == bool and got.tolist() == full.tolist(), (learner.action, name)
            n_moved = int((fix.local_poses != learner.arrays.local).any(axis=1).sum())
            assert counting.asked <= n_moved * len(learner.test_ids), (name, counting.asked)
            if n_moved == 0:
                assert counting.asked == 0
            checked += 1
    assert checked >= 5, "the built-in seeds' actions have test scenarios"


def test_a_task_answer_built_from_its_reused_parts_equals_one_built_anew(web, join, fix_pose):
    """views.task reuses the scene and the records of steps an edit did not change: after
    edits, an undo and a redo, each answer equals the one built with nothing reused."""
    import json

    from pbd.web import views

    w = join("link", "worker=reuse-check")
    w.view_instructions()
    tid = w.session()["tasks"][0]["task_id"]
    task = w.task(tid)
    bad, good_pose = fix_pose(task)
    other = next(s["step_id"] for s in task["demo"]["steps"] if s["step_id"] != bad)
    state = web.state
    answers = []
    for step_id, dx in ((bad, 0.0), (bad, 0.02), (other, -0.03)):
        pose = list(good_pose if step_id == bad else next(
            s["pose_base"] for s in task["demo"]["steps"] if s["step_id"] == step_id))
        pose[0] += dx
        r = w.move(task, step_id, pose)
        assert r.status_code == 200, r.text
        task = r.json()
        answers.append(task)
    for which in ("undo", "redo"):
        body = {"client_event_id": new_id(), "expected_version": task["version"]}
        r = w.post(f"/api/w/tasks/{tid}/{which}", body)
        assert r.status_code == 200, r.text
        task = r.json()
        answers.append(task)
    t = state.tasks[tid]
    assert t.view_cache["scene"] is views.task(state, t)["scene"], "the scene is built once"
    t.view_cache.clear()
    fresh = json.loads(json.dumps(views.task(state, t)))
    assert task == fresh
    # a restarted server (nothing reused, the fold from the log) answers the same
    again = WebState(state.store, checker=state.checker, oracle=state.oracle, background=False, per_level=3,
                     max_draws=1024)
    assert json.loads(json.dumps(views.task(again, again.tasks[tid]))) == fresh


def test_a_fixs_first_edit_folds_from_the_seed_without_folding_the_log_again(
    web, join, fix_pose, monkeypatch
):
    """The first edit of a task starts its fix from the seed's fold (no `project` of the seed's
    events on the request); the fix it shows equals the one `project` folds from the log."""
    import pbd.web.state as state_mod
    from pbd_model.projection import project

    w = join("link", "worker=first-edit")
    w.view_instructions()
    tid = w.session()["tasks"][0]["task_id"]
    task = w.task(tid)
    bad, good = fix_pose(task)
    calls = []
    monkeypatch.setattr(state_mod, "project", lambda *a, **k: calls.append(1) or project(*a, **k))
    r = w.move(task, bad, good)
    assert r.status_code == 200, r.text
    assert calls == [], "the first edit folded the seed's events again"
    state = web.state
    t = state.tasks[tid]
    d = state.demo_of(t)
    seed_id = state.studies[t.study_id].seed_ids[t.action - 1]
    want = project([*state._seed_prefix(seed_id), *t.events]).demonstration(t.fix_id)
    assert d.id == want.id == t.fix_id
    assert [s.id for s in d.all_steps] == [s.id for s in want.all_steps]
    assert [s.frame for s in d.all_steps] == [s.frame for s in want.all_steps]
    np.testing.assert_array_equal(d.local_poses, want.local_poses)
    assert [lm.id for lm in d.landmarks] == [lm.id for lm in want.landmarks]
