"""`pbd replay` and `pbd serve` on an `s3://bucket/prefix` data directory (a loopback moto
server): recordings written as objects, and their bad inputs (exit 2 naming the URL, nothing
written)."""

from __future__ import annotations

import json
import socket

import pytest

from pbd.cli import main
from pbd_model.events import ScenarioSampled, example_study

pytestmark = pytest.mark.e2e


def _study(url: str) -> None:
    from pipelines.store.opening import open_store

    with open_store(url) as store:
        store.append(list(example_study()))


def test_replay_writes_the_recording_as_an_object_and_to_save(bucket, tmp_path, capsys, object_keys):
    url = f"s3://{bucket}/study"
    _study(url)
    assert main(["replay", "--data", url, "demo-fix"]) == 0
    out = capsys.readouterr().out
    key = "study/recordings/demo-fix.rrd"
    assert f"recording: s3://{bucket}/{key}" in out
    keys = object_keys(bucket)
    assert key in keys
    save = tmp_path / "fix.rrd"
    assert main(["replay", "--data", url, "demo-fix", "--save", str(save)]) == 0
    assert f"recording: {save}" in capsys.readouterr().out
    assert save.stat().st_size > 10_000
    assert object_keys(bucket) == keys  # --save writes the local file only
    from pipelines.store.location import parse_location

    obj = parse_location(f"s3://{bucket}/{key}")
    assert obj.read_bytes() == save.read_bytes() or obj.stat().st_size == pytest.approx(
        save.stat().st_size, rel=0.05)  # (rerun's random ids make the bytes differ)
    scenario = next(e.event.scenario_id for e in example_study()
                    if isinstance(e.event, ScenarioSampled))
    assert main(["replay", "--data", url, "demo-seed", "--scenario", scenario]) == 0
    out = capsys.readouterr().out
    assert f"s3://{bucket}/study/recordings/adhoc/" in out
    assert any(k.startswith("study/recordings/adhoc/") for k in object_keys(bucket))


def _unreachable(monkeypatch) -> int:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{port}")
    monkeypatch.setenv("PBD_S3_MAX_ATTEMPTS", "1")
    return port


def test_replay_bad_inputs_are_exit_2_naming_the_url(bucket, local_s3, monkeypatch, capsys,
                                                     object_keys):
    url = f"s3://{bucket}/study"
    _study(url)
    before = object_keys(bucket)
    # a bucket that refuses writes: the recording cannot be uploaded
    policy = {"Version": "2012-10-17", "Statement": [{
        "Effect": "Deny", "Principal": "*", "Action": "s3:PutObject",
        "Resource": f"arn:aws:s3:::{bucket}/*"}]}
    local_s3.client().put_bucket_policy(Bucket=bucket, Policy=json.dumps(policy))
    try:
        assert main(["replay", "--data", url, "demo-fix"]) == 2
    finally:
        local_s3.client().delete_bucket_policy(Bucket=bucket)
    err = capsys.readouterr().err
    assert url in err and "access denied" in err and "Traceback" not in err
    assert object_keys(bucket) == before
    with monkeypatch.context() as m:
        m.delenv("AWS_ACCESS_KEY_ID")
        m.delenv("AWS_SECRET_ACCESS_KEY")
        assert main(["replay", "--data", url, "demo-fix"]) == 2
        err = capsys.readouterr().err
        assert url in err and "no AWS credentials" in err
    port = _unreachable(monkeypatch)
    assert main(["replay", "--data", url, "demo-fix"]) == 2
    err = capsys.readouterr().err
    assert url in err and "cannot be reached" in err and f"127.0.0.1:{port}" in err


# ------------------------------------------------------------------ pbd serve: two servers, one bucket


def _fixable(task: dict) -> tuple[str, list[float]]:
    """An unreachable step and the base-frame pose of a reachable step of the same arm."""
    reach = {r["step_id"]: r for r in task["reachability"]}
    steps = {s["step_id"]: s for s in task["demo"]["steps"]}
    bad = next(sid for sid, r in reach.items() if not r["reachable"])
    good = next(sid for sid, r in reach.items() if r["reachable"] and steps[sid]["arm"] == steps[bad]["arm"])
    return bad, list(steps[good]["pose_base"])


class _Worker:
    """A worker whose requests alternate between two servers (the same cookies on both)."""

    def __init__(self, clients):
        self.clients, self.k = clients, 0
        self.acked: list[str] = []  # client_event_ids of the writes answered 200

    def next(self):
        self.k += 1
        return self.clients[self.k % len(self.clients)]

    def get(self, path: str) -> dict:
        r = self.next().get(path)
        assert r.status_code == 200, r.text
        return r.json()

    def post(self, path: str, body: dict) -> dict:
        import uuid

        cid = str(uuid.uuid4())
        c = self.next()
        r = c.post(path, json={"client_event_id": cid, **body},
                   headers={"X-CSRF-Token": c.cookies["pbd_csrf"]})
        assert r.status_code == 200, r.text
        self.acked.append(cid.replace("-", ""))  # (the server's event ids: web:c:<hex>:<k>)
        return r.json()

    def run(self) -> None:
        self.post("/api/w/instructions/viewed", {"duration_s": 3.0})
        s = self.get("/api/w/session")
        for i, t in enumerate(s["tasks"]):
            task = self.get(f"/api/w/tasks/{t['task_id']}")
            if i % 3 == 2:
                self.post(f"/api/w/tasks/{t['task_id']}/skip", {"reason": "cannot be fixed"})
                continue
            step, pose = _fixable(task)
            self.post(f"/api/w/tasks/{t['task_id']}/edits", {
                "expected_version": task["version"], "step_id": step, "pose_base": pose, "final": True})
            self.post(f"/api/w/tasks/{t['task_id']}/submit", {"confidence": 1})
        items = self.get("/api/w/questionnaire")["items"]
        answers = {it["key"]: "fine" if it["kind"] == "text" else it["max"] for it in items}
        self.post("/api/w/questionnaire", {"answers": answers})


def test_two_servers_on_one_bucket_share_one_gap_free_log(bucket):
    """Two apps (two servers' worth of state each, sharing only the bucket) serve one study;
    workers enter on one and continue on both, in threads: every acknowledged write is in the
    log exactly once, seqs are gap-free, and both servers end with the same read models."""
    from concurrent.futures import ThreadPoolExecutor

    from starlette.testclient import TestClient

    from pbd.web import create_app
    from pbd.web.security import ensure_admin_token
    from pbd.web.testing import SMALL_POOL
    from pipelines.store.opening import open_store

    url = f"s3://{bucket}/web"
    from pipelines.store.location import parse_location

    token = ensure_admin_token(parse_location(url))
    assert token is not None and ensure_admin_token(parse_location(url)) is None  # one token
    kw = {**SMALL_POOL, "background": False}
    a, b = create_app(url, **kw), create_app(url, **kw)  # b starts before the study exists
    auth = {"Authorization": f"Bearer {token}"}
    r = TestClient(a).post("/api/admin/studies", headers=auth, json={
        "seeds": "builtin", "platform": "link", "completion_code": "DONE2", "tasks_per_action": 2,
        "confidence_scale": "ordinal", "random_seed": 5})
    assert r.status_code == 201, r.text
    study = r.json()["study_id"]
    assert TestClient(b).get(f"/api/admin/studies/{study}", headers=auth).status_code == 200

    def worker(i: int) -> _Worker:
        first = TestClient(a if i % 2 else b)
        r = first.get(f"/s/{study}?worker=w{i}", follow_redirects=False)
        assert r.status_code == 303, r.text
        other = TestClient(b if i % 2 else a, cookies=dict(first.cookies))
        w = _Worker([first, other])
        w.run()
        return w

    with ThreadPoolExecutor(4) as pool:
        workers = list(pool.map(worker, range(4)))
    log = open_store(url).read()
    assert [e.seq for e in log] == list(range(1, len(log) + 1))  # one gap-free order
    ids = [e.event_id for e in log]
    assert len(ids) == len(set(ids))  # no event twice
    by_cid: dict[str, int] = {}
    for e in ids:
        if e.startswith("web:c:"):
            by_cid[e.split(":")[2]] = by_cid.get(e.split(":")[2], 0) + 1
    acked = [c for w in workers for c in w.acked]
    assert acked and all(by_cid.get(c, 0) >= 1 for c in acked)  # nothing acknowledged is lost
    kinds = [e.event_type for e in log]
    assert kinds.count("FixSubmitted") == 4 * 4 and kinds.count("TaskSkipped") == 4 * 2
    assert kinds.count("WorkerSessionEnded") == 4
    # both servers, once caught up, hold the same sessions and tasks (built from one log)
    sa, sb = a.state.web, b.state.web
    sa.follow()
    sb.follow()
    assert sa.head == sb.head == len(log)
    assert {k: v.status for k, v in sa.tasks.items()} == {k: v.status for k, v in sb.tasks.items()}
    assert {k: v.questionnaire_done for k, v in sa.sessions.items()} == {
        k: v.questionnaire_done for k, v in sb.sessions.items()}
    assert len(sa.tasks) == 4 * 6


def test_a_server_behind_the_log_catches_up_instead_of_refusing(bucket):
    """A write reaching a server that has not yet folded another server's events on the same
    task (it skips following while its own appends are in flight; here it never follows by
    itself): the submit, whose expected version the server makes, and an edit carrying the
    version the other server showed, are accepted after it catches up, not answered 409."""
    import uuid

    from starlette.testclient import TestClient

    from pbd.web import create_app
    from pbd.web.security import ensure_admin_token
    from pbd.web.testing import SMALL_POOL
    from pipelines.store.location import parse_location
    from pipelines.store.opening import open_store

    url = f"s3://{bucket}/behind"
    token = ensure_admin_token(parse_location(url))
    kw = {**SMALL_POOL, "background": False}
    a, b = create_app(url, **kw), create_app(url, follow=False, **kw)
    r = TestClient(a).post("/api/admin/studies", headers={"Authorization": f"Bearer {token}"}, json={
        "seeds": "builtin", "platform": "link", "completion_code": "DONE3", "tasks_per_action": 1,
        "confidence_scale": "ordinal", "random_seed": 6})
    assert r.status_code == 201, r.text
    ca = TestClient(a)
    assert ca.get(f"/s/{r.json()['study_id']}?worker=w9", follow_redirects=False).status_code == 303
    cb = TestClient(b, cookies=dict(ca.cookies))
    b.state.web.follow()  # b knows the session, then falls behind

    def post(c, path: str, body: dict):
        return c.post(path, json={"client_event_id": str(uuid.uuid4()), **body},
                      headers={"X-CSRF-Token": c.cookies["pbd_csrf"]})

    assert post(ca, "/api/w/instructions/viewed", {"duration_s": 3.0}).status_code == 200
    b.state.web.follow()
    tasks = ca.get("/api/w/session").json()["tasks"]
    first, second = (ca.get(f"/api/w/tasks/{t['task_id']}").json() for t in tasks[:2])
    step, pose = _fixable(first)
    r = post(ca, f"/api/w/tasks/{first['task_id']}/edits", {
        "expected_version": first["version"], "step_id": step, "pose_base": pose, "final": True})
    assert r.status_code == 200, r.text
    assert open_store(url).head() > b.state.web.head  # b is behind
    r = post(cb, f"/api/w/tasks/{first['task_id']}/submit", {"confidence": 2})
    assert r.status_code == 200, r.text  # was 409 "the task changed (version 2)"
    # an edit on b with the version a showed (b had the task at an older version)
    shown = ca.get(f"/api/w/tasks/{second['task_id']}").json()
    step, pose = _fixable(shown)
    r = post(ca, f"/api/w/tasks/{second['task_id']}/edits", {
        "expected_version": shown["version"], "step_id": step, "pose_base": pose, "final": False})
    assert r.status_code == 200, r.text
    now = ca.get(f"/api/w/tasks/{second['task_id']}").json()
    assert now["version"] > b.state.web.tasks[second["task_id"]].version
    r = post(cb, f"/api/w/tasks/{second['task_id']}/edits", {
        "expected_version": now["version"], "step_id": step, "pose_base": pose, "final": True})
    assert r.status_code == 200, r.text
    # a stale version from the client is still refused, naming the current one
    r = post(cb, f"/api/w/tasks/{second['task_id']}/edits", {
        "expected_version": now["version"], "step_id": step, "pose_base": pose, "final": True})
    assert r.status_code == 409 and r.json()["error"]["field"] == "expected_version", r.text
    log = open_store(url).read()
    assert [e.seq for e in log] == list(range(1, len(log) + 1))
    assert [e.event_type for e in log].count("FixSubmitted") == 1


def test_serve_bad_inputs_are_exit_2_naming_the_url_before_serving(bucket, local_s3, monkeypatch,
                                                                   capsys, object_keys):
    url = f"s3://{bucket}/web"
    policy = {"Version": "2012-10-17", "Statement": [{
        "Effect": "Deny", "Principal": "*", "Action": "s3:PutObject",
        "Resource": f"arn:aws:s3:::{bucket}/*"}]}
    local_s3.client().put_bucket_policy(Bucket=bucket, Policy=json.dumps(policy))
    try:
        assert main(["serve", "--data", url, "--port", "9"]) == 2
    finally:
        local_s3.client().delete_bucket_policy(Bucket=bucket)
    err = capsys.readouterr().err
    assert url in err and "access denied" in err and "Traceback" not in err
    assert object_keys(bucket) == {}  # no token, no probe, no event
    with monkeypatch.context() as m:
        m.delenv("AWS_ACCESS_KEY_ID")
        m.delenv("AWS_SECRET_ACCESS_KEY")
        assert main(["serve", "--data", url, "--port", "9"]) == 2
        err = capsys.readouterr().err
        assert url in err and "no AWS credentials" in err
    assert object_keys(bucket) == {}
    port = _unreachable(monkeypatch)
    assert main(["serve", "--data", url, "--port", "9"]) == 2
    err = capsys.readouterr().err
    assert url in err and "cannot be reached" in err and f"127.0.0.1:{port}" in err


@pytest.mark.slow
def test_two_serve_processes_on_one_bucket(bucket, s3_env, tmp_path):
    """`pbd serve --data s3://...` as two processes (sharing only the endpoint): one prints the
    admin token, a study published on one is served by the other, a worker entered on one
    continues on the other."""
    import os
    import subprocess
    import sys
    import threading
    import time

    import httpx2 as httpx  # the HTTP client of the dependencies (pyproject: httpx2)

    url = f"s3://{bucket}/served"
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    env = {**os.environ, **s3_env, "DAGSTER_HOME": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-m", "pbd.cli", "serve", "--data", url, "--port",
                               str(p), "--log-level", "warning"], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for p in ports]
    # each server's output, read as it comes (a thread per pipe, so neither blocks on it)
    outs: list[list[str]] = [[], []]

    def read(proc: subprocess.Popen, out: list[str]) -> None:
        for line in proc.stdout or ():
            out.append(line)

    readers = [threading.Thread(target=read, args=(proc, out), daemon=True)
               for proc, out in zip(procs, outs, strict=True)]
    for t in readers:
        t.start()
    try:
        bases = [f"http://127.0.0.1:{p}" for p in ports]
        deadline = time.monotonic() + 240
        for base, proc, out in zip(bases, procs, outs, strict=True):
            while True:
                assert proc.poll() is None, "".join(out)
                assert time.monotonic() < deadline, "pbd serve did not start"
                try:  # its start-up lines printed (the token's before them) and it answers
                    if any("researcher page" in line for line in out) and \
                            httpx.get(f"{base}/admin", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                time.sleep(0.2)
        texts = ["".join(out) for out in outs]
        assert sum("admin token" in text for text in texts) == 1, texts  # one token for both
        text = next(text for text in texts if "admin token" in text)
        token = text.split("admin token", 1)[1].splitlines()[1].strip()
        auth = {"Authorization": f"Bearer {token}"}
        r = httpx.post(f"{bases[0]}/api/admin/studies", headers=auth, timeout=300, json={
            "seeds": "builtin", "platform": "link", "completion_code": "DONE3",
            "tasks_per_action": 1, "confidence_scale": "ordinal", "random_seed": 3})
        assert r.status_code == 201, r.text
        study = r.json()["study_id"]
        r = httpx.get(f"{bases[1]}/s/{study}?worker=proc-w", timeout=300)  # enters on server 2
        assert r.status_code == 303, r.text
        cookies = dict(r.cookies)
        s = httpx.get(f"{bases[0]}/api/w/session", cookies=cookies, timeout=300)  # continues on 1
        assert s.status_code == 200, s.text
        assert s.json()["worker_id"] and len(s.json()["tasks"]) == 3
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=30)
        for t, p in zip(readers, procs, strict=True):
            t.join(timeout=30)  # at the pipe's end, the server gone
            if p.stdout is not None:
                p.stdout.close()
