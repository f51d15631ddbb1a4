"""The PbD+A editor's operation round trip, part of `pbd bench serve` (`--editor-rounds`).

A server (`pbd serve`'s app under uvicorn, a child process on 127.0.0.1) over a data directory
holding the simulated PbD+A study; `--editor-users` local users (SIMULATED: scripts, not
people) each perform the adaptation paper's four scenarios through the HTTP API, the PbD+A way
and the baseline way (`pbd.web.editor_scenarios`), then undo and redo their last gestures, with
`--editor-think` seconds between requests. Every operation's answer is append + re-resolve +
reachability of the whole demonstration; its round trip as the client sees it is reported per
operation (p50 / p99) and over all operations against the target p99 <= 50 ms.

Baselines measured in the same run: a single-event durable `Store.append` and the reachability
of one new pose (`serve._baselines`), and the read-only list view (`GET /api/e/demonstration`)
of the same server, so what an operation adds over reading is visible. One simulated execution
per script is timed too (executor + recording; not an operation, no target); the server runs it
in its execution process, and the operations that overlapped an execution are reported apart.

The load average (before, after) is printed with the figures, and the server-side CPU per
operation measured in process (`cpu_per_op`: thread CPU time of open / operation + answer, the
same scripts, one user), which a loaded machine changes far less than the round trips.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TARGET_P99_MS", "print_figures", "run"]

TARGET_P99_MS = 50.0


class _Answer:
    """One HTTP answer of `_Http` (what the users read of httpx's Response)."""

    __slots__ = ("content", "headers", "status_code")

    def __init__(self, status_code: int, headers: dict[str, str], content: bytes):
        self.status_code, self.headers, self.content = status_code, headers, content

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", "replace")

    def json(self) -> Any:
        return json.loads(self.content)


class _Http:
    """The simulated users' HTTP/1.1 client: one keep-alive connection per user to the server on
    127.0.0.1, requests written and answers parsed by hand (Content-Length bodies: what the
    editor's JSON routes answer). The users share the 2 cores with the server, so their own
    CPU per request lands in the server's latency; this costs a fraction of a general client's
    (`client_cpu_per_request_ms` is printed). A connection the server closed while idle is
    opened again (the request then was not sent)."""

    def __init__(self, host: str, port: int, headers: dict[str, str], timeout: float):
        self._host, self._port, self._timeout = host, port, timeout
        self._head = "".join(f"{k}: {v}\r\n" for k, v in {"Host": f"{host}:{port}", **headers}.items())
        self._conn: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None

    async def post(self, path: str, json: Any) -> _Answer:
        return await self._request("POST", path, _json_dumps(json).encode())

    async def get(self, path: str, params: dict[str, str] | None = None) -> _Answer:
        from urllib.parse import urlencode

        return await self._request("GET", f"{path}?{urlencode(params)}" if params else path, None)

    async def _request(self, method: str, path: str, body: bytes | None) -> _Answer:
        head = f"{method} {path} HTTP/1.1\r\n{self._head}"
        if body is not None:
            head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        data = (head + "\r\n").encode() + (body or b"")
        for attempt in (0, 1):
            if self._conn is None:
                self._conn = await asyncio.open_connection(self._host, self._port)
            reader, writer = self._conn
            try:
                writer.write(data)
                await writer.drain()
                line = await asyncio.wait_for(reader.readline(), self._timeout)
            except (ConnectionError, OSError):
                line = b""
            if line:
                break
            await self.aclose()  # closed while idle (keep-alive timeout): nothing was read
            if attempt:
                raise ConnectionError(f"{method} {path}: the server closed the connection")
        status = int(line.split()[1])
        headers: dict[str, str] = {}
        while True:
            h = await reader.readline()
            if h in (b"\r\n", b""):
                break
            k, _, v = h.decode("latin-1").partition(":")
            headers[k.strip().lower()] = v.strip()
        content = await asyncio.wait_for(reader.readexactly(int(headers.get("content-length", 0))),
                                         self._timeout)
        if headers.get("connection", "").lower() == "close":
            await self.aclose()
        return _Answer(status, headers, content)

    async def aclose(self) -> None:
        if self._conn is not None:
            self._conn[1].close()
            self._conn = None


def bench_ops(sc: Any) -> tuple[dict[str, Any], ...]:
    """The operations a simulated user makes for one scenario: the paper's (its script), the
    last two undone and redone, then a delete of the last step undone again (no scenario of
    Table I deletes, but every operation is measured; the execution sees the script's result)."""
    back = min(2, len(sc.ops))
    return (*sc.ops, *[{"op": "undo"}] * back, *[{"op": "redo"}] * back, {"op": "delete", "rows": [-1]},
            {"op": "undo"})


def _json_dumps(v: Any) -> str:
    return json.dumps(v, separators=(",", ":"))


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


async def _user(
    client: _Http,
    k: int,
    rounds: int,
    think: float,
    lat: dict[str, list[float]],
    errors: list[str],
    view_ms: list[float],
    exec_ms: list[float],
    spans: list[tuple[str, float, float]],
    server: dict[str, dict[str, list[float]]],
) -> None:
    from pbd.web.editor_scenarios import SCENARIOS, script, to_body

    rng = np.random.default_rng(k)  # each user's think times (one generator: cheap per request)

    async def post(path: str, body: dict, kind: str) -> dict | None:
        await asyncio.sleep(think * (0.5 + rng.random()))
        t = time.perf_counter()
        try:
            r = await client.post(path, json={"client_event_id": str(uuid.uuid4()), **body})
        except Exception as err:  # a dropped connection is an error of the run
            errors.append(f"{kind}: {type(err).__name__}: {err}")
            return None
        ms = (time.perf_counter() - t) * 1000
        if r.status_code not in (200, 201):
            errors.append(f"{kind}: {r.status_code} {r.text[:160]}")
            return None
        lat.setdefault(kind, []).append(ms)
        spans.append((kind, t, t + ms / 1000))
        timing = r.headers.get("server-timing")
        if timing:  # the server's own phases of this operation (`POST /api/e/ops`)
            got = server.setdefault(kind, {})
            for part in timing.split(","):
                name, _, dur = part.strip().partition(";dur=")
                got.setdefault(name, []).append(float(dur))
        return r.json()

    for rnd in range(rounds):
        for n, system in SCENARIOS:
            sc = script(n, system)
            ed = await post(
                "/api/e/open",
                {
                    "source_demo_id": sc.source_demo_id,
                    "scene_id": sc.scene_id,
                    "action_id": sc.action_id,
                    "robot": "fetch",
                    "provider": sc.provider,
                    "user": f"sim{k}",
                    "demo_id": sc.demo_id(user=f"sim{k}", trial=rnd + 1, prefix="bench"),
                },
                "open",
            )
            if ed is None:
                return
            for op in bench_ops(sc):
                body = {"demo_id": ed["demo_id"], "expected_version": ed["version"], **to_body(op, ed)}
                out = await post("/api/e/ops", body, op["op"])
                if out is None:
                    return
                ed = out
            t = time.perf_counter()
            r = await client.get("/api/e/demonstration", params={"demo_id": ed["demo_id"]})
            if r.status_code == 200:
                view_ms.append((time.perf_counter() - t) * 1000)
            t = time.perf_counter()
            ex = await post("/api/e/execute", {"demo_id": ed["demo_id"]}, "execute")
            if ex is not None:
                exec_ms.append((time.perf_counter() - t) * 1000)
                if not ex["execution"]["success"]:
                    errors.append(f"scenario {n} {system}: simulated execution {ex['execution']['outcome']}")


async def _load(port: int, token: str, users: int, rounds: int, think: float, timeout: float):
    lat: dict[str, list[float]] = {}
    errors: list[str] = []
    view_ms: list[float] = []
    exec_ms: list[float] = []
    spans: list[tuple[str, float, float]] = []
    server: dict[str, dict[str, list[float]]] = {}
    headers = {"Authorization": f"Bearer {token}"}
    t0, c0 = time.perf_counter(), time.process_time()
    clients = [_Http("127.0.0.1", port, headers, 60.0) for _ in range(users)]
    jobs = [
        _user(c, k, rounds, think, lat, errors, view_ms, exec_ms, spans, server)
        for k, c in enumerate(clients)
    ]
    try:
        await asyncio.wait_for(asyncio.gather(*jobs), timeout)
    except TimeoutError:
        errors.append(f"timeout after {timeout:.0f} s")
    finally:
        for c in clients:
            await c.aclose()
    client_cpu = time.process_time() - c0
    return lat, errors, view_ms, exec_ms, spans, time.perf_counter() - t0, server, client_cpu


def _overlap(spans: list[tuple[str, float, float]]) -> dict[str, Any]:
    """Operations whose round trip overlapped a simulated execution's, and the others."""
    ex = [(a, b) for k, a, b in spans if k == "execute"]
    during, apart = [], []
    for k, a, b in spans:
        if k in ("open", "execute"):
            continue
        (during if any(a < y and x < b for x, y in ex) else apart).append((b - a) * 1000)
    return {
        "during_n": len(during),
        "during_p99_ms": _pct(during, 99),
        "apart_n": len(apart),
        "apart_p99_ms": _pct(apart, 99),
    }


def cpu_per_op(root: Path, rounds: int = 1) -> dict[str, dict[str, float]]:
    """Server-side CPU [ms] per operation, in process: the thread CPU time of `editor_open` /
    `editor_op` plus the answer (`editor_view`) for the eight scripts, `rounds` times, one
    user, no HTTP (the store's fsync waits are not CPU; the execution process's work is not
    counted)."""
    from pbd.web.editor import warm_editor
    from pbd.web.editor_scenarios import SCENARIOS, script, to_body
    from pbd.web.testing import editor_app

    app, _ = editor_app(root / "editor-cpu")
    st = app.state.web
    warm_editor(st, executor=False)  # as the server does at start (its lifespan); no execution here
    import gc

    gc.collect()
    gc.freeze()  # as `pbd serve` does after it (create_app(freeze_heap=True)); undone below
    cpu: dict[str, list[float]] = {}
    syncs: dict[str, list[tuple[int, int]]] = {}  # kind -> per op (fsync calls, flush waits)
    steps: list[str] = []
    from pipelines.store import durable

    def timed(kind: str, f):
        steps.clear()
        w0 = durable.flush_waits
        t = time.thread_time()
        out = f()
        cpu.setdefault(kind, []).append((time.thread_time() - t) * 1000)
        calls = sum(s.endswith("fsync") for s in steps)
        # the fsyncs made at once (`durable.fsync_all`, `fsync_commit`) are one wait
        waits = durable.flush_waits - w0
        syncs.setdefault(kind, []).append((calls, waits))
        return out

    durable.inject(steps.append)

    try:
        for n, system in [k for _ in range(max(1, rounds)) for k in SCENARIOS]:
            sc = script(n, system)
            body = {
                "client_event_id": str(uuid.uuid4()),
                "source_demo_id": sc.source_demo_id,
                "scene_id": sc.scene_id,
                "action_id": sc.action_id,
                "robot": "fetch",
                "provider": sc.provider,
                "user": "cpu",
                "demo_id": sc.demo_id(user="cpu", trial=len(cpu.get("open", [])) + 1, prefix="cpu"),
            }
            ed = timed("open", lambda b=body: st.editor_view(st.editor_open(b, None)))
            for op in bench_ops(sc):
                b = {
                    "client_event_id": str(uuid.uuid4()),
                    "demo_id": ed["demo_id"],
                    "expected_version": ed["version"],
                    **to_body(op, ed),
                }

                def go(b=b):
                    rt, answer = st.editor_op(b)
                    return st.editor_view(rt, answer)

                ed = timed(op["op"], go)
    finally:
        durable.inject()
        st.close()
        gc.unfreeze()
    every = [x for k, v in cpu.items() if k != "open" for x in v]
    every_sync = [x for k, v in syncs.items() if k != "open" for x in v]

    def row(v: list[float], sy: list[tuple[int, int]]) -> dict[str, float]:
        return {"n": len(v), "p50_ms": _pct(v, 50), "p99_ms": _pct(v, 99),
                "fsyncs": float(np.mean([c for c, _ in sy])) if sy else float("nan"),
                "flush_waits": float(np.mean([w for _, w in sy])) if sy else float("nan")}

    out = {k: row(v, syncs[k]) for k, v in sorted(cpu.items())}
    out["every operation"] = row(every, every_sync)
    return out


def run(
    root: Path,
    rounds: int = 1,
    users: int = 4,
    think: float = 0.2,
    timeout: float = 300.0,
    *,
    baselines: Callable[[Path], dict[str, float]],
    free_port: Callable[[], int],
) -> dict[str, Any]:
    """Figures of one editor run (module docstring) under `root` (a scratch directory).

    `baselines` and `free_port` are `pbd.benchmarks.serve`'s (passed in: that module imports
    this one); the server child runs `pbd.benchmarks.serve._serve_child`."""
    from pbd.web.security import ensure_admin_token
    from pbd.web.testing import SMALL_POOL
    from pipelines.simulate.pbda import write_pbda_study
    from pipelines.store import Store

    out: dict[str, Any] = {"simulated": True, "users": users, "rounds": rounds, "think_s": think}
    out["load_before"] = os.getloadavg()
    out["baseline"] = baselines(root / "editor-baselines")
    data = root / "editor"
    token = ensure_admin_token(data)
    with Store(data) as store:
        write_pbda_study(store, expert_trials=1, novices=0)
    port = free_port()
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from pbd.benchmarks.serve import _serve_child; "
            f"_serve_child({str(data)!r}, {port}, {SMALL_POOL['per_level']}, {SMALL_POOL['max_draws']})",
        ],
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        import socket

        deadline = time.time() + 300  # (its imports and warm-up took > 120 s at load 126)
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                if child.poll() is not None or time.time() > deadline:
                    raise RuntimeError("the editor server child did not start") from None
                time.sleep(0.3)
        import gc

        # the client's own full collections (this process wrote the study: a large heap) would
        # land in the round trips it times; the server does the same at its start (freeze_heap)
        gc.collect()
        gc.freeze()
        try:
            lat, errors, view_ms, exec_ms, spans, wall, server, client_cpu = asyncio.run(
                _load(port, str(token), users, rounds, think, timeout)
            )
        finally:
            gc.unfreeze()
    finally:
        child.terminate()
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:  # (seen under load 57 and 120: a slow shutdown)
            child.kill()
            child.wait()  # reaped: no process (nor ResourceWarning) outlives the run
    out["load_after"] = os.getloadavg()
    out["cpu_per_op"] = cpu_per_op(root, rounds)
    ops = {k: v for k, v in lat.items() if k not in ("open", "execute")}
    every = [x for v in ops.values() for x in v]
    requests = sum(len(v) for v in lat.values()) + len(view_ms)
    phases: dict[str, list[float]] = {}
    for k, got in server.items():
        if k in ops:
            for name, xs in got.items():
                phases.setdefault(name, []).extend(xs)
    out["server_per_op"] = {  # the server's own clock, same operations (Server-Timing)
        name: {"n": len(xs), "p50_ms": _pct(xs, 50), "p99_ms": _pct(xs, 99)} for name, xs in phases.items()
    }
    out["server_total_per_op"] = {
        k: {"p50_ms": _pct(server[k]["total"], 50), "p99_ms": _pct(server[k]["total"], 99)}
        for k in sorted(ops) if "total" in server.get(k, {})
    }
    out["client_cpu_per_request_ms"] = client_cpu * 1000 / max(requests, 1)
    out |= {
        "wall_s": wall,
        "per_op": {
            k: {"n": len(v), "p50_ms": _pct(v, 50), "p99_ms": _pct(v, 99)} for k, v in sorted(lat.items())
        },
        "ops": len(every),
        "op_p50_ms": _pct(every, 50),
        "op_p99_ms": _pct(every, 99),
        "view_p50_ms": _pct(view_ms, 50),
        "view_p99_ms": _pct(view_ms, 99),
        "execute_p50_ms": _pct(exec_ms, 50),
        "executions": len(exec_ms),
        "errors": len(errors),
        "first_errors": errors[:5],
        "executions_overlap": _overlap(spans),
    }
    return out


def _ordinal(k: int) -> str:
    return f"{k}{'th' if 10 <= k % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')}"


def _rank(n: int) -> str:
    """Where p99 of `n` values lies (numpy's linear interpolation), counted from the worst."""
    if n < 2:
        return "p99 is the only value"
    worst = n - int(0.99 * (n - 1))  # p99 lies between the `worst`-th and the next worse value
    return f"p99 lies between the {_ordinal(worst)}- and {_ordinal(worst - 1)}-worst"


def print_figures(r: dict[str, Any]) -> None:
    b = r["baseline"]
    print(
        f"pbd bench serve, editor (SIMULATED local users: the paper's four scenarios scripted over HTTP "
        f"on 127.0.0.1; {r['users']} users x {r['rounds']} round(s), think {r['think_s']} s)"
    )
    print(
        f"  baseline: durable single-event append p50 {b['append_p50_ms']:.1f} ms, "
        f"p99 {b['append_p99_ms']:.1f} ms; "
        f"reachability of one new pose p50 {b['reach_one_pose_p50_ms']:.1f} ms; read-only list view "
        f"p50 {r['view_p50_ms']:.1f} ms, p99 {r['view_p99_ms']:.1f} ms"
    )
    for k, v in r["per_op"].items():
        if k == "execute":
            continue
        print(f"  {k:>12}: p50 {v['p50_ms']:6.1f} ms, p99 {v['p99_ms']:6.1f} ms over {v['n']}")
    ratio = r["op_p99_ms"] / r["view_p99_ms"] if r["view_p99_ms"] else float("nan")
    print(
        f"  every operation (append + re-resolve + reachability + answer): p50 {r['op_p50_ms']:.1f} ms, "
        f"p99 {r['op_p99_ms']:.1f} ms over {r['ops']} operations ({_rank(r['ops'])}; "
        f"target p99 <= {TARGET_P99_MS:.0f} ms; {ratio:.2f}x the read-only view's p99)"
    )
    print(
        f"  simulated execution + recording: p50 {r['execute_p50_ms']:.0f} ms over {r['executions']}; "
        f"errors {r['errors']} in {r['wall_s']:.1f} s"
    )
    sp = r.get("server_per_op", {})
    if "total" in sp:
        t = sp["total"]
        print(
            f"  the same operations by the server's clock (Server-Timing, from the request's first "
            f"byte read to its answer encoded): p50 {t['p50_ms']:.1f} ms, p99 {t['p99_ms']:.1f} ms; "
            "the client adds the HTTP round trip and its own scheduling"
        )
        print(
            "    phases p50 / p99 [ms]: "
            + "; ".join(f"{k} {v['p50_ms']:.1f} / {v['p99_ms']:.1f}" for k, v in sp.items() if k != "total")
        )
        print(
            "    per op server p99 [ms]: "
            + ", ".join(f"{k} {v['p99_ms']:.1f}" for k, v in r["server_total_per_op"].items())
        )
    print(f"  the simulated users' CPU (one client process, all users): "
          f"{r['client_cpu_per_request_ms']:.2f} ms per request")
    o = r["executions_overlap"]
    print(
        f"  operations overlapping a simulated execution: p99 {o['during_p99_ms']:.1f} ms over "
        f"{o['during_n']}; the others p99 {o['apart_p99_ms']:.1f} ms over {o['apart_n']}"
    )
    la, lb = r["load_before"], r["load_after"]
    print(f"  load average (1, 5, 15 min) before {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}, "
          f"after {lb[0]:.2f} {lb[1]:.2f} {lb[2]:.2f} ({os.cpu_count()} CPUs)")
    print("  server-side CPU per operation (in process, thread time of operation + answer, one user; "
          "fsync calls and flush waits per operation, mean):")
    for k, v in r["cpu_per_op"].items():
        print(f"    {k:>15}: p50 {v['p50_ms']:6.1f} ms, p99 {v['p99_ms']:6.1f} ms over {v['n']}; "
              f"fsyncs {v.get('fsyncs', float('nan')):.2f}, waits {v.get('flush_waits', float('nan')):.2f}")
    for e in r["first_errors"]:
        print(f"    error: {e}")
