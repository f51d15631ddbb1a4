"""The whole worker flow through the HTTP API, for Prolific, MTurk (with preview) and plain
links, checked against the events in the log (the log is the truth, not the answers)."""

from __future__ import annotations

from collections import Counter

from pbd.web.testing import new_id


def _events(web, worker_id: str) -> Counter:
    return Counter(r.event_type for r in web.store.read() if r.actor_id == worker_id)


def _do_tasks(w, fix_pose, confidence):
    s = w.session()
    assert s["phase"] == "tasks"
    for i, t in enumerate(s["tasks"]):
        task = w.task(t["task_id"])
        assert task["unreachable"] >= 1 and task["unreachable"] == t["unreachable"]
        if i == len(s["tasks"]) - 1:
            s = w.skip(t["task_id"])
            continue
        step, pose = fix_pose(task)
        r = w.move(task, step, pose)
        assert r.status_code == 200, r.text
        moved = r.json()
        assert moved["version"] == task["version"] + 2  # DemonstrationStarted + StepMoved
        assert next(x for x in moved["reachability"] if x["step_id"] == step)["reachable"]
        assert moved["unreachable"] == task["unreachable"] - 1
        s = w.submit(t["task_id"], confidence)
    return s


def test_plain_link_worker_completes_the_whole_task(web, join, fix_pose):
    w = join("link", "worker=flow-link")
    s = w.session()
    assert s["platform"] == "link" and s["phase"] == "instructions" and not s["preview"]
    assert [(t["action"], t["index"]) for t in s["tasks"]] == [(a, k) for a in (1, 2, 3) for k in (1, 2)]
    assert s["confidence"]["scale"] == "ordinal" and [c["label"] for c in s["confidence"]["choices"]] == [
        "succeed",
        "maybe",
        "fail",
    ]
    ins = w.c.get("/api/w/instructions").json()["actions"]
    assert [a["action"] for a in ins] == [1, 2, 3] and all(
        a["demo"]["steps"] and a["scene"]["landmarks"] for a in ins
    )
    w.view_instructions()
    s = _do_tasks(w, fix_pose, 2)
    assert s["phase"] == "questionnaire" and s["completion"] is None
    r = w.questionnaire()
    assert r.status_code == 200, r.text
    s = r.json()["session"]
    assert s["phase"] == "done" and s["completion"] == {"code": "DONE1", "kind": "link"}
    ev = _events(web, s["worker_id"])
    assert ev["FixSubmitted"] == 5 and ev["TaskSkipped"] == 1 and ev["StepMoved"] == 5
    assert ev["TaskOpened"] == 6 and ev["InstructionsViewed"] == 1 and ev["WorkerSessionEnded"] == 1
    items = w.c.get("/api/w/questionnaire").json()["items"]
    assert ev["QuestionnaireAnswered"] == sum(1 for i in items if i["kind"] != "text") == 6 + 6 + 1
    assert ev["QuestionnaireTextAnswered"] == 1
    fixes = [r.event for r in web.store.read(event_type="FixSubmitted") if r.actor_id == s["worker_id"]]
    assert {f.confidence for f in fixes} == {2.0} and {f.confidence_scale for f in fixes} == {"ordinal"}
    seqs = [r.seq for r in web.store.read()]
    assert seqs == list(range(1, len(seqs) + 1))  # gap-free


def test_prolific_worker_gets_the_completion_url(web, join, fix_pose):
    w = join("prolific", "PROLIFIC_PID=pid-flow&STUDY_ID=st1&SESSION_ID=se1")
    assert w.session()["platform"] == "prolific"
    w.view_instructions()
    _do_tasks(w, fix_pose, 0)
    s = w.questionnaire().json()["session"]
    assert s["completion"] == {
        "code": "CODE-prolific",
        "kind": "prolific",
        "url": "https://app.prolific.com/submissions/complete?cc=CODE-prolific",
    }
    entered = [
        r.event
        for r in web.store.read(event_type="WebSessionEntered")
        if r.event.platform_worker_id == "pid-flow"
    ]
    assert [(e.platform_study_id, e.platform_session_id) for e in entered] == [("st1", "se1")]


def test_prolific_link_without_the_worker_id_is_refused_naming_it(web):
    c = web.client()
    head = web.store.head()
    r = c.get(f"/s/{web.studies['prolific']}?STUDY_ID=x", follow_redirects=False)
    assert r.status_code == 400 and r.json()["error"]["field"] == "PROLIFIC_PID"
    assert web.store.head() == head


def test_mturk_preview_shows_tasks_and_accepts_nothing(web, join):
    head = web.store.head()
    w = join("mturk", "assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=HIT1")
    s = w.session()
    assert s["preview"] and s["platform"] == "mturk" and len(s["tasks"]) == 6
    task = w.task(s["tasks"][0]["task_id"])
    assert task["reachability"] and task["scene"]["landmarks"]
    r = w.post("/api/w/instructions/viewed", {"client_event_id": new_id()})
    assert r.status_code == 403
    assert r.json() == {
        "error": {
            "field": "assignmentId",
            "value": "ASSIGNMENT_ID_NOT_AVAILABLE",
            "message": "preview: accept the HIT to work on it",
        }
    }
    step = task["demo"]["steps"][0]
    r = w.move(task, step["step_id"], step["pose_base"])
    assert r.status_code == 403
    assert (
        w.post(
            f"/api/w/tasks/{task['task_id']}/submit", {"client_event_id": new_id(), "confidence": 50}
        ).status_code
        == 403
    )
    assert web.store.head() == head  # a preview records nothing


def test_mturk_worker_submits_to_the_external_submit_form(web, join, fix_pose):
    q = "workerId=AW1&assignmentId=ASN1&hitId=HIT1&turkSubmitTo=https://workersandbox.mturk.com"
    w = join("mturk", q, base_url="https://testserver")
    w.view_instructions()
    s = _do_tasks(w, fix_pose, 75)
    assert s["confidence"] == {"scale": "percent", "min": 0, "max": 100}
    s = w.questionnaire().json()["session"]
    assert s["completion"] == {
        "code": "CODE-mturk",
        "kind": "mturk",
        "url": "https://workersandbox.mturk.com/mturk/externalSubmit",
        "fields": {"assignmentId": "ASN1", "completion_code": "CODE-mturk"},
    }
    fixes = [r.event for r in web.store.read(event_type="FixSubmitted") if r.actor_id == s["worker_id"]]
    assert {f.confidence for f in fixes} == {75.0} and {f.confidence_scale for f in fixes} == {"percent"}


def test_mturk_cookies_are_samesite_none_secure_over_https(web):
    c = web.client(base_url="https://testserver")
    r = c.get(
        f"/s/{web.studies['mturk']}?workerId=AW2&assignmentId=A2&hitId=H&turkSubmitTo=https://www.mturk.com",
        follow_redirects=False,
    )
    cookies = r.headers.get_list("set-cookie")
    session = next(h for h in cookies if h.startswith("pbd_session="))
    assert "HttpOnly" in session and "SameSite=none" in session and "Secure" in session


def test_mturk_submit_target_outside_mturk_is_refused(web):
    c = web.client()
    r = c.get(
        f"/s/{web.studies['mturk']}?workerId=AW3&assignmentId=A3&hitId=H&turkSubmitTo=https://evil.example",
        follow_redirects=False,
    )
    assert r.status_code == 400 and r.json()["error"]["field"] == "turkSubmitTo"


def test_the_same_link_resumes_and_never_duplicates(web, join, fix_pose):
    w1 = join("link", "worker=resumer")
    w1.view_instructions()
    s1 = w1.session()
    task = w1.task(s1["tasks"][0]["task_id"])
    step, pose = fix_pose(task)
    assert w1.move(task, step, pose).status_code == 200
    before = _events(web, s1["worker_id"])
    w2 = join("link", "worker=resumer")  # another browser, same link
    s2 = w2.session()
    assert [t["task_id"] for t in s2["tasks"]] == [t["task_id"] for t in s1["tasks"]]
    assert s2["phase"] == "tasks" and s2["worker_id"] == s1["worker_id"]
    again = w2.task(task["task_id"])
    assert again["version"] == 2 and again["can_undo"]
    after = _events(web, s1["worker_id"])
    assert after - before == Counter({"WebSessionEntered": 1})  # one session: the task was opened already
    assert (
        sum(1 for r in web.store.read(event_type="TaskAssigned") if r.event.worker_id == s1["worker_id"]) == 6
    )
    assert w1.session()["worker_id"] == s1["worker_id"]  # the first tab still works


def test_plain_link_without_worker_gets_a_fresh_worker(web, join):
    a, b = join("link", ""), join("link", "")
    assert a.session()["worker_id"] != b.session()["worker_id"]


def test_undo_and_redo_are_new_events(web, join, fix_pose):
    w = join("link", "worker=undoer")
    w.view_instructions()
    tid = w.session()["tasks"][0]["task_id"]
    task = w.task(tid)
    step, pose = fix_pose(task)
    orig = next(s["pose_base"] for s in task["demo"]["steps"] if s["step_id"] == step)
    mid = [(a + b) / 2 for a, b in zip(orig[:3], pose[:3], strict=True)] + pose[3:]
    t1 = w.move(task, step, mid, final=False).json()  # a drag: two updates, one gesture
    t2 = w.move(t1, step, pose, final=True).json()
    assert t2["can_undo"] and not t2["can_redo"]
    r = w.post(f"/api/w/tasks/{tid}/undo", {"client_event_id": new_id(), "expected_version": t2["version"]})
    t3 = r.json()
    got = next(s["pose_base"] for s in t3["demo"]["steps"] if s["step_id"] == step)
    assert max(abs(a - b) for a, b in zip(got, orig, strict=True)) < 1e-6  # back before the whole drag
    assert t3["can_redo"] and not t3["can_undo"] and t3["unreachable"] == task["unreachable"]
    t4 = w.post(
        f"/api/w/tasks/{tid}/redo", {"client_event_id": new_id(), "expected_version": t3["version"]}
    ).json()
    got = next(s["pose_base"] for s in t4["demo"]["steps"] if s["step_id"] == step)
    assert max(abs(a - b) for a, b in zip(got, pose, strict=True)) < 1e-6
    r = w.post(f"/api/w/tasks/{tid}/redo", {"client_event_id": new_id(), "expected_version": t4["version"]})
    assert r.status_code == 409 and r.json()["error"]["field"] == "redo" and r.json()["task"]["version"] == 7
    fix = f"{tid}/fix"
    kinds = [(r.event_type, getattr(r.event, "kind", None)) for r in web.store.read(stream=fix)]
    assert kinds == [
        ("DemonstrationStarted", None),
        ("StepMoved", None),
        ("StepMoved", None),
        ("EditReverted", "undo"),
        ("StepMoved", None),
        ("EditReverted", "redo"),
        ("StepMoved", None),
    ]
