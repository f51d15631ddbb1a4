"""`pbd bench serve`: the crowd task's web server under a simulated crowd, over loopback.

What it measures (every figure from this run, on this machine, labelled SIMULATED workers):
1. Baselines, in the same scratch directory: a single-event durable `Store.append` (what every
   edit must pay), and the reachability of one new pose (what an edit re-solves).
2. The load run: a server (`pbd serve`'s app under uvicorn, in a child process bound to
   127.0.0.1) with a study of the built-in seeds; simulated workers arrive in waves of
   `--concurrency` and each does the whole task over HTTP: enter through the link, read the
   instructions, open every task, move steps, submit (or skip), answer the questionnaire. Their
   edits come from the fitted crowd simulator (`pbd_model.crowd.simulate_fixes`, the 2014 fit's
   parameters): every gesture it makes is one POST of the step's base-frame pose, with
   `--think` seconds between a worker's requests (the page sends drag ends and throttled
   mid-drag updates; a person does not click 50 times a second). Reported: edit round trip
   p50 / p99 (append + reachability of the fix + answer, as the client sees it), errors,
   acknowledged events missing from the log afterwards, and whether seq is gap-free.
   Bounded: at most `--workers` workers and `--timeout` seconds (the wall time is reported).
   The load generator is one process on the same cores as the server: one asyncio loop, one
   shared `httpx2.AsyncClient` and its connection pool (each worker's cookies kept by the
   worker), so its own CPU (reported per request) stays small and never holds its loop up; the
   server child reports its own time per request (arrival -> answer handed to uvicorn), where
   each edit's time goes (`_EditPhases`: before its thread, the state lock, the reachability
   ahead, the commit, applying, the view, the JSON; its thread's CPU; what was in flight) and
   its garbage collector's passes, so client-observed and server-side figures can be told apart.
3. Next query after a submission with the 2014 study in the store (`--with-2014`, when the
   dataset is present): the 2014 import (465 fixes, 1,500 test scenarios), a study published
   from its seeds, a worker's fix (every unreachable step moved 3 cm) submitted, then the time
   to check the fix against every test scenario of its action (batched engine, asked about the
   moved steps), update coverage and choose the next worker's queries.

Targets (the issue; the lead measures them on a quiet machine): edit p99 <= 50 ms with 50
concurrent workers on 2 cores; next query <= 1 s; 200 workers with 0 errors, 0 missing, gap-free.
The default run is short on a quiet machine (50 workers, 1 task per action);
`--workers 200 --tasks-per-action 5` is the issue's full load run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TARGETS", "register", "run"]

TARGETS = {"edit_p99_ms": 50.0, "next_query_s": 1.0, "errors": 0, "missing": 0}


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


# ---------------------------------------------------------------------- baselines


def _baselines(root: Path, n: int = 40) -> dict[str, float]:
    from pbd.web.reach import StepChecker
    from pbd_model.events import ActorKind, Envelope, StudyDefined
    from pipelines.store import Store

    store = Store(root / "baseline")
    now = __import__("datetime").datetime.now(__import__("datetime").UTC)
    lat = []
    for i in range(n):
        env = Envelope(
            StudyDefined(study_id=f"b{i}", name="b", robot="pr2", source="bench", simulated=True),
            f"bench-{i}",
            now,
            ActorKind.SYSTEM,
            "bench",
        )
        t = time.perf_counter()
        store.append([env])
        lat.append((time.perf_counter() - t) * 1000)
    store.close()
    checker = StepChecker("pr2")
    rng = np.random.default_rng(0)
    checker.check(["right"], np.array([[0.6, -0.2, 0.8, 0, 0, 0, 1.0]]))  # warm-up (pose library)
    reach = []
    for _ in range(n):
        p = np.array([[0.5 + rng.uniform(0, 0.3), -0.2 + rng.uniform(-0.2, 0.2), 0.8, 0, 0, 0, 1.0]])
        t = time.perf_counter()
        checker.check(["right"], p)
        reach.append((time.perf_counter() - t) * 1000)
    return {
        "append_p50_ms": _pct(lat, 50),
        "append_p99_ms": _pct(lat, 99),
        "reach_one_pose_p50_ms": _pct(reach, 50),
        "reach_one_pose_p99_ms": _pct(reach, 99),
    }


# ---------------------------------------------------------------------- the server child


def _serve_child(data: str, port: int, per_level: int, max_draws: int, stats: str | None = None) -> None:
    """Child process: serve `data` on 127.0.0.1:`port` until terminated; then, with `stats`, write
    there what it measured while serving: the garbage collector's passes (generation -> count,
    total and longest [ms of CPU]: a pass holds every request up while it runs) and each
    request's time in the server (`_ServerTimes`: from the request's arrival at the app to its
    answer's last byte handed to uvicorn, wall).

    The callback reads nothing but two clocks: `gc.get_freeze_count()` walks the whole frozen
    generation's list (~140,000 objects, 4-15 ms), and calling it on each pass made every
    gen-0 pass of earlier runs look like ~13 ms (measured: an explicit gen-0 pass in the
    serving process costs ~0.2 ms)."""
    import gc
    import signal

    import uvicorn

    from pbd.web.app import create_app

    passes: dict[int, list[float]] = {0: [], 1: [], 2: []}
    started = [0.0]
    phases = _EditPhases() if stats else None
    times = _ServerTimes(None, phases)

    def timed(phase: str, info: dict) -> None:  # CPU of the collecting thread (load-independent)
        if phase == "start":
            started[0] = time.thread_time()
        elif times.serving:  # the first request came: start-up (and its gc.freeze) is over
            passes[info["generation"]].append((time.thread_time() - started[0]) * 1000)

    app = create_app(
        data, per_level=per_level, max_draws=max_draws, rate=1000.0, burst=5000, freeze_heap=True
    )
    times.app = app
    if phases is not None:
        phases.install(app.state.web)
    if stats:
        gc.callbacks.append(timed)
        # uvicorn re-raises the SIGTERM it shut down on once it has: ignored then, so the
        # figures below are written
        signal.signal(signal.SIGTERM, lambda *_: None)
    uvicorn.run(times, host="127.0.0.1", port=port, log_level="warning", access_log=False,
                timeout_keep_alive=_SERVER_KEEP_ALIVE_S)
    if stats:
        gc.callbacks.remove(timed)
        Path(stats).write_text(
            json.dumps(
                {
                    "gc": {str(g): [len(v), sum(v), max(v, default=0.0)] for g, v in passes.items()},
                    "requests": times.figures(),
                    "edit_phases": phases.figures() if phases is not None else {},
                }
            )
        )


_SERVER_KEEP_ALIVE_S = 5  # uvicorn's default; the load's client lets idle connections go sooner
_CLIENT_KEEP_ALIVE_S = 2.0  # < the server's: a request is never sent on a connection it is closing


class _ServerTimes:
    """Pure ASGI, the benchmark's server child only: each HTTP request's time in the app
    (arrival -> last body byte handed to uvicorn), wall [ms], by kind: edit (POST .../edits) or
    other. What the client sees beyond it is the loopback, uvicorn's parsing and the client's
    own event loop."""

    def __init__(self, app: Any, phases: _EditPhases | None = None) -> None:
        self.app: Any = app
        self.serving = False
        self.wall: dict[str, list[float]] = {"edit": [], "other": []}
        self.phases = phases
        self.in_flight = 0

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        self.serving = True
        t = time.perf_counter()
        kind = "edit" if scope["path"].endswith("/edits") else "other"
        rec = None
        if self.phases is not None and kind == "edit":
            rec = self.phases.start(self.in_flight, getattr(self.app.state.web, "_busy", 0))
        self.in_flight += 1

        async def timed_send(message):
            await send(message)
            if message["type"] == "http.response.body" and not message.get("more_body"):
                ms = (time.perf_counter() - t) * 1000
                self.wall[kind].append(ms)
                if rec is not None and self.phases is not None:
                    self.phases.done(rec, ms)

        try:
            await self.app(scope, receive, timed_send)
        finally:
            self.in_flight -= 1

    def figures(self) -> dict[str, Any]:
        return {
            k: {"n": len(v), "p50_ms": _pct(v, 50), "p99_ms": _pct(v, 99)} for k, v in self.wall.items()
        }


_PHASES = ("before", "lock_wait", "reach_ahead", "commit", "drain", "view", "after", "cpu")
_PHASE_NAMES = {
    "before": "arrival -> the edit's thread starts (body read, a pool thread)",
    "lock_wait": "waiting for the state lock (all acquisitions)",
    "reach_ahead": "reachability while the append commits",
    "commit": "waiting for the store's acknowledgement (group commit, fsyncs)",
    "drain": "applying the acknowledged appends (under the lock)",
    "view": "the answer (views.task)",
    "after": "the answer's JSON and its bytes to uvicorn",
    "cpu": "CPU of the edit's thread (edit + view)",
    "wall": "the edit in the app, arrival -> answer handed to uvicorn",
    "in_flight": "(count) other requests in the app when the edit arrived",
    "covering": "(count) submitted fixes in or waiting for the coverage check then",
}


class _EditPhases:
    """The benchmark's server child only: where each edit's time in the app goes, wall [ms]
    per phase (`_PHASES`), recorded into the request's own dict through a context variable
    (Starlette's thread pool and `asyncio.to_thread` copy it into the worker thread) by thin
    wrappers around the state's lock, `edit`, `_reach_ahead`, `_settle`, `_drain` and
    `views.task`. The phases do not overlap (a phase's figure leaves out the lock waits and the
    applying inside it); what no phase covers is the edit's own building under the lock.
    Nothing of the app's code changes; the wrappers cost ~µs per call."""

    def __init__(self) -> None:
        import contextvars

        self.current: contextvars.ContextVar[dict[str, float] | None] = contextvars.ContextVar(
            "pbd_bench_edit", default=None
        )
        self.records: list[dict[str, float]] = []

    def install(self, state) -> None:
        import threading

        from pbd.web import views

        cur = self.current
        perf = time.perf_counter

        def add(key: str, dt: float) -> None:
            rec = cur.get()
            if rec is not None:
                rec[key] = rec.get(key, 0.0) + dt * 1000

        class TimedLock:
            """The state's RLock, timing every wait to acquire it."""

            def __init__(self, inner) -> None:
                self.inner = inner

            def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
                t = perf()
                ok = self.inner.acquire(blocking, timeout)
                add("lock_wait", perf() - t)
                return ok

            def release(self) -> None:
                self.inner.release()

            def __enter__(self):
                self.acquire()
                return self

            def __exit__(self, *exc) -> None:
                self.inner.release()

        def inner_ms(rec: dict[str, float] | None) -> float:  # already counted in other phases
            return 0.0 if rec is None else rec.get("lock_wait", 0.0) + rec.get("drain", 0.0)

        def timed(key: str, fn):
            """`fn` timed as phase `key`, less the lock waits and applying inside it (their own)."""

            def wrapper(*a, **kw):
                rec = cur.get()
                t, inside = perf(), inner_ms(rec)
                try:
                    return fn(*a, **kw)
                finally:
                    if rec is not None:
                        rec[key] = rec.get(key, 0.0) + (perf() - t) * 1000 - (inner_ms(rec) - inside)

            return wrapper

        state.lock = TimedLock(threading.RLock())
        edit, view = state.edit, views.task

        def timed_edit(*a, **kw):
            rec = cur.get()
            if rec is not None:
                rec["t_thread"], rec["cpu0"] = perf(), time.thread_time()
            return edit(*a, **kw)

        def timed_view(*a, **kw):
            rec = cur.get()
            t, inside = perf(), inner_ms(rec)
            try:
                return view(*a, **kw)
            finally:
                if rec is not None and "cpu0" in rec:
                    rec["view"] = rec.get("view", 0.0) + (perf() - t) * 1000 - (inner_ms(rec) - inside)
                    rec["cpu"] = (time.thread_time() - rec["cpu0"]) * 1000
                    rec["t_view_end"] = perf()

        state.edit = timed_edit
        state._reach_ahead = timed("reach_ahead", state._reach_ahead)
        state._settle = timed("commit", state._settle)
        state._drain = timed("drain", state._drain)
        views.task = timed_view

    def start(self, in_flight: int, covering: int) -> dict[str, float]:
        """A record for an edit that just arrived with `in_flight` other requests in the app
        and `covering` submitted fixes waiting for (or in) the coverage check."""
        rec = {"t0": time.perf_counter(), "in_flight": float(in_flight), "covering": float(covering)}
        self.current.set(rec)
        return rec

    def done(self, rec: dict[str, float], wall_ms: float) -> None:
        if "t_view_end" not in rec:  # answered without the view (an error): not an edit's round
            return
        out = {k: rec.get(k, 0.0) for k in _PHASES}
        out["before"] = (rec["t_thread"] - rec["t0"]) * 1000
        out["after"] = (rec["t0"] + wall_ms / 1000 - rec["t_view_end"]) * 1000
        out["wall"] = wall_ms
        out["in_flight"], out["covering"] = rec["in_flight"], rec["covering"]
        self.records.append(out)

    def figures(self) -> dict[str, Any]:
        """Per phase: p50 and p99 over all edits, and the mean over the slowest 1 % (server wall)."""
        if not self.records:
            return {}
        walls = np.array([r["wall"] for r in self.records])
        slow = [r for r in self.records if r["wall"] >= np.percentile(walls, 99)]
        return {
            k: {
                "p50_ms": _pct([r[k] for r in self.records], 50),
                "p99_ms": _pct([r[k] for r in self.records], 99),
                "slowest_1pct_mean_ms": float(np.mean([r[k] for r in slow])),
            }
            for k in (*_PHASES, "wall", "in_flight", "covering")
        } | {"n": len(self.records), "slowest_n": len(slow)}


def _cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) a process has used so far (Linux /proc), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------- simulated workers


class _Tally:
    def __init__(self) -> None:
        self.edit_ms: list[float] = []
        self.submit_ms: list[float] = []
        self.errors: list[str] = []
        self.acked: set[str] = set()
        self.requests = 0
        self.completed = 0  # workers who received the completion code
        self.plan_cpu_s = 0.0  # the crowd simulator's CPU (each wave's fixes, between the requests)


class _Browser:
    """One simulated worker's cookies (what a browser keeps per site) over the load's one shared
    client: the client and its connection pool are made once for the whole run (an
    `httpx2.AsyncClient()` costs ~130 ms of CPU, its certificate store; one per worker held the
    load's event loop for seconds at each wave's start), so this worker's cookies are sent and
    kept here, and the shared client's own jar is kept empty."""

    __slots__ = ("client", "cookies", "tally")

    def __init__(self, client, tally: _Tally) -> None:
        self.client, self.tally = client, tally
        self.cookies: dict[str, str] = {}


async def _call(
    b: _Browser, method: str, path: str, body: dict | None = None, kind: str = "", ok=(200, 303)
) -> Any:
    tally = b.tally
    headers = {}
    if b.cookies:
        headers["Cookie"] = "; ".join(f"{k}={v}" for k, v in b.cookies.items())
    if method == "POST":
        headers["X-CSRF-Token"] = b.cookies.get("pbd_csrf", "")
    t = time.perf_counter()
    try:
        r = await b.client.request(method, path, json=body, headers=headers)
    except Exception as err:  # a refused or dropped connection is an error of the run
        tally.errors.append(f"{method} {path}: {type(err).__name__}: {err}")
        return None
    ms = (time.perf_counter() - t) * 1000
    tally.requests += 1
    set_cookies = r.headers.get_list("set-cookie")
    if set_cookies:
        for c in set_cookies:
            name, _, rest = c.partition("=")
            b.cookies[name.strip()] = rest.split(";", 1)[0]
        b.client.cookies.clear()
    if r.status_code not in ok:
        tally.errors.append(f"{method} {path}: {r.status_code} {r.text[:200]}")
        return None
    if kind == "edit":
        tally.edit_ms.append(ms)
    elif kind == "submit":
        tally.submit_ms.append(ms)
    if method == "POST" and body and "client_event_id" in body:
        tally.acked.add(body["client_event_id"].replace("-", ""))
    return r.json() if r.headers.get("content-type", "").startswith("application/json") else None


def _seed_of(task: dict[str, Any]):
    """SeedArrays of a task's demonstration (as the page shows it) and its landmark poses."""
    from pbd_model.crowd import SeedArrays

    steps = task["demo"]["steps"]
    order = ("right", "left")
    lm_ids = sorted({s["frame"]["landmark_id"] for s in steps if s["frame"]["kind"] == "landmark"})
    arrays = SeedArrays(
        step_ids=tuple(s["step_id"] for s in steps),
        arm_names=order,
        arm=np.array([order.index(s["arm"]) for s in steps]),
        landmark_ids=tuple(lm_ids),
        frame_landmark=np.array(
            [
                lm_ids.index(s["frame"]["landmark_id"]) if s["frame"]["kind"] == "landmark" else -1
                for s in steps
            ]
        ),
        local=np.array([s["pose_in_frame"] for s in steps]),
    )
    scene = {lm["landmark_id"]: lm["pose_base"] for lm in task["scene"]["landmarks"]}
    poses = np.array([scene[lid] for lid in lm_ids]).reshape(len(lm_ids), 7)
    return arrays, poses


def _plan_wave(tasks: list[dict[str, Any]], oracle, rng: np.random.Generator) -> dict[str, dict[str, Any]]:
    """The simulated crowd's gestures for every task of a wave: task id -> {edits, complete, gave_up}."""
    from pbd_model import geometry
    from pbd_model.crowd import CrowdParameters, simulate_fixes

    params = CrowdParameters()
    out: dict[str, dict[str, Any]] = {}
    by_action: dict[int, list[dict[str, Any]]] = {}
    for t in tasks:
        by_action.setdefault(t["action"], []).append(t)
    for group in by_action.values():
        arrays, _ = _seed_of(group[0])
        lms = np.stack([_seed_of(t)[1] for t in group])
        batch = simulate_fixes(
            arrays, lms, rng.standard_normal(len(group)), oracle, oracle.shoulders_m, params.edit, rng
        )
        g = batch.gestures
        rows = g.sorted_rows()
        for k, t in enumerate(group):
            mine = rows[g.task[rows] == k]
            edits = []
            for r in mine:
                j = int(g.step[r])
                local = g.local[r]
                f = arrays.frame_landmark[j]
                pose = geometry.compose(lms[k, f], local) if f >= 0 else local
                edits.append((arrays.step_ids[j], [float(v) for v in pose]))
            out[t["task_id"]] = {
                "edits": edits,
                "complete": bool(batch.complete[k]),
                "gave_up": bool(batch.gave_up[k]),
            }
    return out


async def _worker(
    client,
    study_id: str,
    name: str,
    tally: _Tally,
    think: float,
    wave_tasks: list,
    entered: list[int],
    ready: asyncio.Event,
    plans: dict,
    rng: np.random.Generator,
) -> None:
    c = _Browser(client, tally)
    await _call(c, "GET", f"/s/{study_id}?worker={name}")
    s = await _call(c, "GET", "/api/w/session")
    if s is None:
        entered[0] += 1
        return
    await _call(c, "GET", "/api/w/instructions")
    await _call(c, "POST", "/api/w/instructions/viewed", {"client_event_id": str(uuid.uuid4())})
    tasks = []
    for t in s["tasks"]:
        task = await _call(c, "GET", f"/api/w/tasks/{t['task_id']}")
        if task is not None:
            tasks.append(task)
    wave_tasks.extend(tasks)
    entered[0] += 1
    await ready.wait()  # the wave's fixes are simulated in one batch per action
    for task in tasks:
        plan = plans.get(task["task_id"], {"edits": [], "complete": False, "gave_up": True})
        version = task["version"]
        for step_id, pose in plan["edits"]:
            await asyncio.sleep(think * rng.uniform(0.5, 1.5))
            got = await _call(
                c,
                "POST",
                f"/api/w/tasks/{task['task_id']}/edits",
                {
                    "client_event_id": str(uuid.uuid4()),
                    "expected_version": version,
                    "step_id": step_id,
                    "pose_base": pose,
                    "final": True,
                    "worker_clock_ms": int(time.time() * 1000),
                },
                kind="edit",
            )
            if got is not None:
                version = got["version"]
        await asyncio.sleep(think * rng.uniform(0.5, 1.5))
        if plan["gave_up"] and not plan["edits"]:
            await _call(
                c,
                "POST",
                f"/api/w/tasks/{task['task_id']}/skip",
                {"client_event_id": str(uuid.uuid4()), "reason": "cannot be fixed"},
            )
        else:
            conf = 2 if plan["complete"] else 1
            await _call(
                c,
                "POST",
                f"/api/w/tasks/{task['task_id']}/submit",
                {"client_event_id": str(uuid.uuid4()), "confidence": conf},
                kind="submit",
            )
    q = await _call(c, "GET", "/api/w/questionnaire")
    if q is None:
        return
    answers = {
        i["key"]: (
            float(rng.integers(int(i["min"]), int(i["max"]) + 1))
            if i["kind"] != "text"
            else "simulated worker"
        )
        for i in q["items"]
    }
    answers = {k: (round(v / 5) * 5 if k.startswith("tlx.") else v) for k, v in answers.items()}
    done = await _call(
        c,
        "POST",
        "/api/w/questionnaire",
        {"client_event_id": str(uuid.uuid4()), "answers": answers},
    )
    if done is not None and done["session"]["phase"] != "done":
        tally.errors.append(f"{name}: phase {done['session']['phase']} after the questionnaire")
    elif done is not None and (done["session"].get("completion") or {}).get("code"):
        tally.completed += 1


async def _load(
    base: str, study_id: str, workers: int, concurrency: int, think: float, timeout: float, seed: int,
    oracle,
) -> tuple[_Tally, float, int]:
    import httpx2 as httpx

    tally = _Tally()
    rng = np.random.default_rng(seed)
    limits = httpx.Limits(
        max_connections=concurrency,
        max_keepalive_connections=concurrency,
        keepalive_expiry=_CLIENT_KEEP_ALIVE_S,
    )
    async with httpx.AsyncClient(
        base_url=base, timeout=60.0, limits=limits, follow_redirects=False, trust_env=False
    ) as client:
        return await _waves(client, study_id, workers, concurrency, think, timeout, oracle, tally, rng)


async def _waves(
    client, study_id: str, workers: int, concurrency: int, think: float, timeout: float, oracle,
    tally: _Tally, rng: np.random.Generator,
) -> tuple[_Tally, float, int]:
    t0 = time.perf_counter()
    done = 0
    while done < workers and time.perf_counter() - t0 < timeout:
        n = min(concurrency, workers - done)
        wave_tasks: list = []
        entered = [0]
        ready = asyncio.Event()
        plans: dict = {}
        jobs = [
            asyncio.create_task(
                _worker(
                    client,
                    study_id,
                    f"sim{done + i:05d}",
                    tally,
                    think,
                    wave_tasks,
                    entered,
                    ready,
                    plans,
                    np.random.default_rng(rng.integers(2**63)),
                )
            )
            for i in range(n)
        ]
        while entered[0] < n and not all(j.done() for j in jobs):  # every worker opened its tasks
            await asyncio.sleep(0.05)
        plans.update(await asyncio.to_thread(_timed_plan, tally, wave_tasks, oracle, rng))
        ready.set()
        left = timeout - (time.perf_counter() - t0)
        _, pending = await asyncio.wait(jobs, timeout=max(left, 1.0))
        for j in pending:
            j.cancel()
            tally.errors.append("a worker did not finish within --timeout")
        done += n
    return tally, time.perf_counter() - t0, done


def _timed_plan(tally: _Tally, tasks: list, oracle, rng: np.random.Generator) -> dict[str, dict[str, Any]]:
    t = time.thread_time()
    try:
        return _plan_wave(tasks, oracle, rng)
    finally:
        tally.plan_cpu_s += time.thread_time() - t


def _check_log(data: Path, acked: set[str]) -> dict[str, Any]:
    from pipelines.store import Store

    store = Store(data)
    recs = store.read()
    seqs = [r.seq for r in recs]
    ids = {r.event_id.split(":")[2] for r in recs if r.event_id.startswith("web:c:")}
    store.close()
    return {
        "events": len(recs),
        "gap_free": seqs == list(range(1, len(seqs) + 1)),
        "missing": len(acked - ids),
    }


# ---------------------------------------------------------------------- next query with 2014


def _next_query_2014(root: Path, dataset: Path) -> dict[str, Any]:
    from pbd.web.routes.admin import parse_publish
    from pbd.web.state import WebState
    from pbd.web.testing import new_id
    from pipelines.store import Store

    data = root / "with-2014"
    t = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "pbd.cli", "import", "crowd-pbd-2014", "--data", str(data), str(dataset)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    if r.returncode != 0:
        return {"error": f"import failed: {r.stderr.strip()[-300:]}"}
    import_s = time.perf_counter() - t
    t = time.perf_counter()
    state = WebState(Store(data), background=False, per_level=10, max_draws=3000)
    fold_s = time.perf_counter() - t
    fixes = sum(1 for x in state.proj.tasks.values() if x.fix_demo_id)
    tests = sum(1 for x in state.proj.scenarios.values() if x.purpose == "test")
    src = next(s["study_id"] for s in state.seeds_available() if s["tests"])
    t = time.perf_counter()
    sid = state.publish(
        parse_publish(
            state,
            {
                "seeds": f"study:{src}",
                "platform": "link",
                "completion_code": "B",
                "tasks_per_action": 5,
                "random_seed": 1,
            },
        )
    )
    publish_s = time.perf_counter() - t
    _, s = state.enter(sid, {"worker": "bench"})
    state.instructions_viewed(s, {"client_event_id": new_id()})
    task = state.tasks[s.task_ids[0]]
    learner = state.studies[sid].learners[0]
    moved = _fix_by_moving(state, s, task)
    t = time.perf_counter()
    state.submit(s, task, {"client_event_id": new_id(), "confidence": 2})  # coverage checked inline
    learner.choose(5, np.random.default_rng(0))
    next_s = time.perf_counter() - t
    return {
        "fixes_in_store": fixes,
        "test_scenarios_in_store": tests,
        "tests_of_action": len(learner.test_ids),
        "import_s": import_s,
        "fold_s": fold_s,
        "publish_s": publish_s,
        "fix_moved_steps": moved,
        "next_query_s": next_s,
    }


def _fix_by_moving(state, s, task) -> int:
    """Edits the task as a worker would before submitting: every unreachable step moved 3 cm
    toward the robot (base x), so the coverage check has moved steps to ask the engine about
    (an unedited fix is the seed, whose coverage needs no engine call). Returns the count."""
    from pbd.web import views
    from pbd.web.testing import new_id

    view = views.task(state, task)
    poses = {st["step_id"]: st["pose_base"] for st in view["demo"]["steps"]}
    bad = [r["step_id"] for r in view["reachability"] if not r["reachable"]]
    for step_id in bad:
        pose = list(poses[step_id])
        pose[0] -= 0.03
        body = {
            "client_event_id": new_id(),
            "expected_version": task.version,
            "step_id": step_id,
            "pose_base": pose,
        }
        state.edit(s, task, body)
    return len(bad)


# ---------------------------------------------------------------------- the run


def run(
    workers: int,
    concurrency: int,
    tasks_per_action: int,
    think: float,
    timeout: float,
    seed: int,
    root: Path,
    with_2014: Path | None,
) -> dict[str, Any]:
    from pbd.web.routes.admin import parse_publish
    from pbd.web.state import WebState
    from pbd.web.testing import SMALL_POOL
    from pipelines.store import Store

    out: dict[str, Any] = {
        "simulated": True,
        "workers": workers,
        "concurrency": concurrency,
        "tasks_per_action": tasks_per_action,
        "think_s": think,
        "cpus": os.cpu_count(),
    }
    out |= _baselines(root)
    data = root / "load"
    state = WebState(Store(data), background=False, **SMALL_POOL)
    study_id = state.publish(
        parse_publish(
            state,
            {
                "seeds": "builtin",
                "platform": "link",
                "completion_code": "SIM",
                "tasks_per_action": tasks_per_action,
                "random_seed": seed,
            },
        )
    )
    state.store.close()
    port = _free_port()
    gc_file = root / "server-gc.json"
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from pbd.benchmarks.serve import _serve_child; "
            f"_serve_child({str(data)!r}, {port}, {SMALL_POOL['per_level']}, "
            f"{SMALL_POOL['max_draws']}, {str(gc_file)!r})",
        ],
        cwd=Path(__file__).resolve().parents[2],
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                if child.poll() is not None:
                    raise RuntimeError("the server child exited") from None
                time.sleep(0.3)
        from pipelines.simulate.oracle import robot_oracle

        oracle = robot_oracle()  # the crowd simulator's (loaded before the clocks start)
        cpu0, client0 = _cpu_s(child.pid), time.process_time()
        tally, wall, n = asyncio.run(
            _load(base, study_id, workers, concurrency, think, timeout, seed, oracle)
        )
        cpu1, client1 = _cpu_s(child.pid), time.process_time()
    finally:
        child.terminate()
        try:
            child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
    try:
        stats = json.loads(gc_file.read_text())
    except (OSError, ValueError):  # the child did not shut down cleanly
        stats = {}
    out |= {
        "server_gc": stats.get("gc"),
        "server_times": stats.get("requests"),
        "server_edit_phases": stats.get("edit_phases"),
        "client_cpu_s": client1 - client0,
        "client_crowd_sim_cpu_s": tally.plan_cpu_s,
        "timeout_s": timeout,
        "timed_out": wall >= timeout,
        "load_wall_s": wall,
        "workers_run": n,
        "requests": tally.requests,
        "edits": len(tally.edit_ms),
        "edit_p50_ms": _pct(tally.edit_ms, 50),
        "edit_p99_ms": _pct(tally.edit_ms, 99),
        "submit_p99_ms": _pct(tally.submit_ms, 99),
        "completed": tally.completed,
        "server_cpu_s": None if cpu0 is None or cpu1 is None else cpu1 - cpu0,
        "load_average": os.getloadavg(),
        "errors": len(tally.errors),
        "first_errors": tally.errors[:5],
        "acknowledged": len(tally.acked),
    }
    out |= _check_log(data, tally.acked)
    if with_2014 is not None:
        out["with_2014"] = _next_query_2014(root, with_2014)
    return out


def _print(r: dict[str, Any]) -> None:
    print(
        f"pbd bench serve (SIMULATED workers: the fitted crowd simulator over HTTP on 127.0.0.1; "
        f"{r['cpus']} CPUs, shared machine)"
    )
    print(
        f"  baseline: durable single-event append p50 {r['append_p50_ms']:.1f} ms, "
        f"p99 {r['append_p99_ms']:.1f} ms; "
        f"reachability of one new pose p50 {r['reach_one_pose_p50_ms']:.1f} ms, "
        f"p99 {r['reach_one_pose_p99_ms']:.1f} ms"
    )
    print(
        f"  load: {r['workers_run']} workers in waves of {r['concurrency']}, "
        f"{r['tasks_per_action']} tasks per "
        f"action, think {r['think_s']} s: {r['requests']} requests in {r['load_wall_s']:.1f} s "
        f"(bound {r['timeout_s']:.0f} s{', REACHED' if r['timed_out'] else ''})"
    )
    if r.get("server_cpu_s") is not None and r["requests"]:
        la = r["load_average"]
        print(
            f"  server CPU during the load: {r['server_cpu_s']:.1f} s, "
            f"{1000 * r['server_cpu_s'] / r['requests']:.1f} ms per request "
            f"(load average at the end {la[0]:.1f} / {la[1]:.1f} / {la[2]:.1f})"
        )
    if r["requests"]:
        http = r["client_cpu_s"] - r["client_crowd_sim_cpu_s"]
        print(
            f"  load generator CPU (one process, one shared HTTP client): {r['client_cpu_s']:.1f} s = "
            f"{r['client_crowd_sim_cpu_s']:.1f} s simulating each wave's fixes (while its workers "
            f"wait) + {http:.1f} s for the requests, {1000 * http / r['requests']:.1f} ms per request"
        )
    st = r.get("server_times")
    if st:
        print(
            "  time in the server's app (arrival -> answer handed to uvicorn, wall): "
            + "; ".join(f"{k} p50 {v['p50_ms']:.1f} ms, p99 {v['p99_ms']:.1f} ms (n={v['n']})"
                        for k, v in st.items())
        )
    ph = r.get("server_edit_phases")
    if ph:
        print(
            f"  where an edit's time in the app goes (wall, ms; p50 / p99 over {ph['n']} edits / "
            f"mean of the slowest {ph['slowest_n']}):"
        )
        for k in (*_PHASES, "wall", "in_flight", "covering"):
            v = ph.get(k)
            if v is None:
                continue
            print(
                f"    {k:<12} {v['p50_ms']:7.1f} / {v['p99_ms']:7.1f} / {v['slowest_1pct_mean_ms']:7.1f}"
                f"  {_PHASE_NAMES[k]}"
            )
    g = r.get("server_gc")
    if g:
        print(
            "  server garbage collector while serving (CPU): "
            + "; ".join(f"gen {k}: {n} passes, longest {mx:.1f} ms, {tot:.0f} ms in all"
                        for k, (n, tot, mx) in sorted(g.items()))
        )
    print(
        f"  edit round trip: p50 {r['edit_p50_ms']:.1f} ms, p99 {r['edit_p99_ms']:.1f} ms "
        f"over {r['edits']} edits "
        f"(target p99 <= {TARGETS['edit_p99_ms']:.0f} ms); submit p99 {r['submit_p99_ms']:.1f} ms"
    )
    print(
        f"  {r['completed']} of {r['workers_run']} workers completed the whole task (completion code); "
        f"errors {r['errors']}, acknowledged events missing {r['missing']} of {r['acknowledged']}, "
        f"log gap-free {r['gap_free']} ({r['events']} events)"
    )
    for e in r["first_errors"]:
        print(f"    error: {e}")
    w = r.get("with_2014")
    if w:
        if "error" in w:
            print(f"  next query with the 2014 study: {w['error']}")
        else:
            print(
                f"  next query with the 2014 study in the store ({w['fixes_in_store']} fixes, "
                f"{w['test_scenarios_in_store']} test scenarios; {w['tests_of_action']} of the action): "
                f"{w['next_query_s']:.2f} s after the submission of a fix that moved "
                f"{w.get('fix_moved_steps', 0)} steps "
                f"(target <= {TARGETS['next_query_s']:.0f} s); "
                f"import {w['import_s']:.0f} s, fold at start {w['fold_s']:.1f} s, "
                f"publish {w['publish_s']:.1f} s"
            )


def _run(args: argparse.Namespace) -> int:
    from pipelines.paths import dataset_2014_dir

    if not 1 <= args.workers <= 1000:
        print(f"--workers={args.workers}: expected 1..1000", file=sys.stderr)
        return 2
    if not 1 <= args.concurrency <= 200:
        print(f"--concurrency={args.concurrency}: expected 1..200", file=sys.stderr)
        return 2
    ds = None
    if args.with_2014:
        ds = dataset_2014_dir()
        if not (ds / "seed").is_dir():
            print(f"--with-2014: the dataset is missing at {ds}", file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory(prefix="pbd-bench-serve-", dir=args.dir) as tmp:
        r = {} if args.editor_only else run(
            args.workers,
            args.concurrency,
            args.tasks_per_action,
            args.think,
            args.timeout,
            args.seed,
            Path(tmp),
            ds,
        )
        if args.editor_rounds:  # the PbD+A editor's operations (pbd/benchmarks/serve_editor.py)
            from pbd.benchmarks import serve_editor

            r["editor"] = serve_editor.run(
                Path(tmp), args.editor_rounds, args.editor_users, args.editor_think, args.timeout,
                baselines=_baselines, free_port=_free_port,
            )
    if not args.editor_only:
        _print(r)
    if "editor" in r:
        serve_editor.print_figures(r["editor"])
    if args.json:
        print(json.dumps(r, default=str))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "serve",
        help="web server: edit round trip under simulated workers, next query, load run",
        description="Example: pbd bench serve --workers 200 --concurrency 50 --tasks-per-action 5 "
        "--with-2014",
    )
    p.add_argument("--workers", type=int, default=50, help="simulated workers in all (default 50)")
    p.add_argument("--concurrency", type=int, default=50, help="workers at once (default 50)")
    p.add_argument(
        "--tasks-per-action", type=int, default=1, help="tasks per action (default 1; the paper: 5)"
    )
    p.add_argument("--think", type=float, default=1.0, help="[s] mean pause between a worker's requests")
    p.add_argument(
        "--timeout",
        type=float,
        default=1800.0,
        help="[s] bound of the load run (default 1800 s; the 200-worker run is 4 waves of workers "
        "with 15 tasks of ~7 requests each at --think 1 s: 7 min at the very least)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulated workers")
    p.add_argument(
        "--with-2014",
        action="store_true",
        help="also time the next query with the 2014 study imported (needs the dataset)",
    )
    p.add_argument("--editor-rounds", type=int, default=3,
                   help="PbD+A editor: rounds of the four scenarios per user (default 3: 1,104 operations "
                        "with 4 users, p99 between the 13th- and 12th-worst; 0 skips)")
    p.add_argument("--editor-users", type=int, default=4, help="PbD+A editor: users at once (default 4)")
    p.add_argument("--editor-think", type=float, default=0.2, help="[s] PbD+A editor: pause between requests")
    p.add_argument("--editor-only", action="store_true", help="only the PbD+A editor's operations")
    p.add_argument("--dir", help="scratch directory parent (default $TMPDIR)")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    p.set_defaults(func=_run)
