"""Fixtures of the browser tests: the real server on a temporary data directory, headless
Debian Chromium driven by Playwright, and a scripted crowd worker whose methods read like a
worker's session (`open_task_link`, `select_step("right/3")`, `drag_gizmo_arrow("x", 0.05)`,
`submit(confidence="maybe")`). Screenshots of each stage go to `tests/browser/artifacts/`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
DIST = ROOT / "pbd" / "web" / "frontend" / "dist"
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
CHROMIUM = os.environ.get("PBD_CHROMIUM", "/usr/bin/chromium")
SERVER_START_S = 120.0  # [s] bound on the server's start (imports are slow on a loaded machine)
PUBLISH_S = 300.0  # [s] bound on publishing a study (the learner samples query scenarios)
VIEWPORT = {"width": 1280, "height": 800}
# [ms] Playwright's bound on each wait of a worker's page (its default is 30 s). Under
# `make test` another xdist worker runs beside the browser (a materialize of the 2014 study, say),
# and on the shared machine a frame under software GL took longer than 30 s: the waits still
# wait for the same page state, only longer.
PAGE_WAIT_MS = 120_000


def _missing_browser() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright's Python package is not installed (pip install -e '.[dev]')"
    if not Path(CHROMIUM).exists():
        return f"no Chromium at {CHROMIUM} (apt-get install -y chromium)"
    if not (DIST / "task.html").exists():
        return f"the frontend is not built ({DIST} missing): run make web"
    return None


@pytest.fixture(scope="module")
def chromium():
    """Headless Debian Chromium through Playwright (its own browser download is not used).

    One per test module, not per session: Playwright's sync API keeps an asyncio loop running in
    the main thread while it is open, and later tests that call `asyncio.run` (the load-run and
    editor benchmarks in tests/web) would fail with "cannot be called from a running event loop"."""
    why = _missing_browser()
    if why:
        if os.environ.get("PBD_REQUIRE_BROWSER"):
            pytest.fail(f"browser tests required (PBD_REQUIRE_BROWSER) but {why}")
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM)
        try:
            yield browser
        finally:
            browser.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    """The app of `pbd serve` in a child process, on 127.0.0.1 and a free port."""

    data_dir: Path
    base: str
    admin_token: str
    proc: subprocess.Popen
    log: Path

    def admin(self, method: str, path: str, body: dict[str, Any] | None = None, timeout: float = 60.0) -> Any:
        req = urllib.request.Request(
            self.base + path,
            method=method,
            data=None if body is None else json.dumps(body).encode(),
            headers={"Authorization": f"Bearer {self.admin_token}", "Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(req, timeout=timeout) as res:
                return json.loads(res.read())
        except urllib.error.HTTPError as err:
            raise AssertionError(f"{method} {path} answered {err.code}: {err.read()[:500]!r}") from None

    def publish(self, **spec: Any) -> dict[str, Any]:
        """Publishes a study through the admin API (the built-in seeds unless told otherwise)."""
        return self.admin("POST", "/api/admin/studies", {"seeds": "builtin", **spec}, timeout=PUBLISH_S)

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


@contextlib.contextmanager
def running_server(data: Path) -> Iterator[Server]:
    """`pbd serve`'s app on the data directory `data` (its admin token made here), until exit."""
    from pbd.web.security import ensure_admin_token

    token = ensure_admin_token(data)
    assert token, "a fresh data directory creates the admin token"
    port = _free_port()
    log = data / "server.log"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("_serve.py")), str(data), str(port)],
            cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
        )
    srv = Server(data, f"http://127.0.0.1:{port}", token, proc, log)
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"the server exited with {proc.returncode}:\n{srv.log_text()[-3000:]}")
            try:
                urllib.request.urlopen(srv.base + "/api/w/session", timeout=2)
            except urllib.error.HTTPError:
                break  # it answers (401 without a session): up
            except OSError:
                if time.monotonic() > deadline:
                    tail = srv.log_text()[-3000:]
                    pytest.fail(f"the server did not answer within {SERVER_START_S:.0f} s:\n{tail}")
                time.sleep(0.25)
        yield srv
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.fixture(scope="session")
def server_on():
    """`with server_on(data_dir) as srv:` the app on a data directory a test prepared."""
    return running_server


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[Server]:
    with running_server(tmp_path_factory.mktemp("web-data")) as srv:
        yield srv


@pytest.fixture(scope="session")
def artifacts(shared_tmp: Path) -> Path:
    """Screenshots of the browser tests (gitignored), kept after the run for a look. Emptied once
    per run: under xdist the first worker to get here empties it, never one whose sibling has
    already written screenshots."""
    from filelock import FileLock

    with FileLock(shared_tmp / "browser-artifacts.lock"):
        done = shared_tmp / "browser-artifacts.emptied"
        if not done.exists():
            shutil.rmtree(ARTIFACTS, ignore_errors=True)
            ARTIFACTS.mkdir(parents=True)
            done.touch()
    return ARTIFACTS


@dataclass
class Worker:
    """A crowd worker in a browser tab; every POST the page makes is kept in `posts`.

    Page scripts are passed as functions (`() => ...`): the app's CSP has no 'unsafe-eval', and
    Playwright evaluates a bare expression string with eval.
    """

    page: Any
    base: str
    shots: Path
    name: str
    posts: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    timings: list[tuple[str, str, float]] = field(default_factory=list)  # method, path, [ms] to the answer
    _n: int = 0

    @classmethod
    def open(cls, browser, base: str, shots: Path, name: str) -> Worker:
        context = browser.new_context(viewport=VIEWPORT)
        context.set_default_timeout(PAGE_WAIT_MS)
        page = context.new_page()
        w = cls(page, base, shots, name)
        page.on("pageerror", lambda e: w.errors.append(f"page error: {e}"))
        page.on("console", lambda m: m.type == "error" and w.errors.append(f"console: {m.text}"))

        def on_request(req):
            if req.method == "POST" and "/api/" in req.url:
                w.posts.append({"url": req.url.removeprefix(base), "body": json.loads(req.post_data or "{}")})

        def on_finished(req):
            if "/api/" in req.url:
                path = req.url.removeprefix(base).split("?")[0]
                w.timings.append((req.method, path, req.timing["responseEnd"]))

        page.on("request", on_request)
        page.on("requestfinished", on_finished)
        return w

    # ------------------------------------------------------------------ what a worker does

    def open_task_link(self, link: str) -> None:
        self.page.goto(link)
        self.page.wait_for_function("() => (document.body.dataset.phase ?? 'loading') !== 'loading'")

    def start_tasks(self) -> None:
        self.page.click("#start-tasks")
        self.wait_phase("tasks")
        self.wait_task_loaded()

    def unreachable_count(self) -> int:
        return int(self.page.get_attribute("#unreachable", "data-count"))

    def unreachable_steps(self) -> list[str]:
        return self.page.eval_on_selector_all(".step-item.unreachable", "els => els.map(e => e.dataset.step)")

    def select_step(self, key: str) -> None:
        """Clicks the step in the step list ("right/3": the arm and the number on its label)."""
        self.page.click(f'.step-item[data-step="{key}"]')
        self.page.wait_for_function("k => window.__pbd.selectedStep()?.key === k", arg=key)
        self.page.wait_for_timeout(100)  # a frame for the gizmo at its new place

    def step_is_reachable(self, key: str) -> bool:
        cls = self.page.get_attribute(f'.step-item[data-step="{key}"]', "class")
        return "unreachable" not in cls.split()

    def selected_pose(self) -> list[float]:
        return self.page.evaluate("() => window.__pbd.selectedStep().pose_base")

    def drag_gizmo_arrow(self, axis: str, metres: float) -> None:
        """Drags the selected step's arrow along `axis` of the base frame by about `metres`, with
        real mouse events on the arrow's projected screen position, and waits for the answer."""
        js = "([a, d]) => window.__pbd.gizmoHandleScreen(a, 'translate', d)"
        h = self.page.evaluate(js, [axis, metres])
        assert h, f"no {axis} arrow on screen: is a step selected?"
        mouse = self.page.mouse
        mouse.move(h["x"], h["y"])
        self.page.wait_for_timeout(50)  # hover: the gizmo picks its axis on pointer move
        mouse.down()
        steps = 5  # each move redraws the view: slow under software GL, so few
        for k in range(1, steps + 1):
            mouse.move(h["x"] + h["dx"] * k / steps, h["y"] + h["dy"] * k / steps)
            self.page.wait_for_timeout(40)
        mouse.up()
        self.page.wait_for_function("() => window.__pbd.idle()")

    def drag_gizmo_ring(self, axis: str, radians: float, steps: int = 6) -> None:
        """Turns the selected step about `axis` of the base frame by about `radians` with its
        ring: real mouse events from a point where the pointer picks that ring (the page's hook
        finds it), moved across the ring's axis on screen as TransformControls reads a ring
        drag, in a few pointermove steps; then waits for the answer."""
        js = "([a, d]) => window.__pbd.gizmoHandleScreen(a, 'rotate', d)"
        h = self.page.evaluate(js, [axis, radians])
        assert h, f"no {axis} ring the pointer can pick on screen: is a step selected?"
        mouse = self.page.mouse
        mouse.move(h["x"], h["y"])
        self.page.wait_for_timeout(50)
        mouse.down()
        for k in range(1, steps + 1):
            mouse.move(h["x"] + h["dx"] * k / steps, h["y"] + h["dy"] * k / steps)
            self.page.wait_for_timeout(40)
        mouse.up()
        self.page.wait_for_function("() => window.__pbd.idle()")

    def submit(self, confidence: str) -> None:
        self.page.check(f'input[name="confidence"][data-label="{confidence}"]')
        self.page.click("#submit")
        self.page.wait_for_function(
            "t => window.__pbd.task()?.task_id !== t || document.body.dataset.phase !== 'tasks'",
            arg=self.current_task_id(),
        )

    def skip(self) -> None:
        tid = self.current_task_id()
        self.page.click("#skip")
        self.page.wait_for_function(
            "t => document.body.dataset.phase !== 'tasks' || window.__pbd.task()?.task_id !== t", arg=tid
        )
        if self.phase() == "tasks":
            self.wait_task_loaded()

    def answer_questionnaire(self, values: dict[str, int] | None = None, text: str = "") -> dict[str, Any]:
        """Answers every item: each TLX slider by keyboard, each Likert item by its radio button."""
        self.wait_phase("questionnaire")
        self.page.wait_for_selector(".questionnaire")
        given: dict[str, Any] = {}
        for item in self.page.query_selector_all(".q-item"):
            key = item.get_attribute("data-key")
            cls = item.get_attribute("class")
            if "q-tlx" in cls:
                slider = item.query_selector("input[type=range]")
                slider.focus()
                slider.press("End")
                for _ in range(4):
                    slider.press("ArrowLeft")  # 100 - 4 steps of 5
                given[key] = float(slider.input_value())
            elif "q-likert" in cls:
                v = (values or {}).get(key, 4)
                item.query_selector(f'input[value="{v}"]').check()
                given[key] = float(v)
            else:
                item.query_selector("textarea").fill(text)
                given[key] = text
        self.page.click("#questionnaire-submit")
        self.wait_phase("done")
        return given

    def completion_code(self) -> str:
        return self.page.inner_text("#completion-code").strip()

    # ------------------------------------------------------------------ waiting and looking

    def phase(self) -> str:
        return self.page.evaluate("() => document.body.dataset.phase")

    def current_task_id(self) -> str | None:
        return self.page.evaluate("() => window.__pbd.task()?.task_id ?? null")

    def wait_phase(self, phase: str) -> None:
        self.page.wait_for_function("p => document.body.dataset.phase === p", arg=phase, timeout=60_000)

    def wait_task_loaded(self) -> None:
        self.page.wait_for_function("() => window.__pbd.ready()", timeout=60_000)
        self.page.wait_for_selector(".step-item")

    def shot(self, stage: str) -> Path:
        self._n += 1
        path = self.shots / f"{self.name}-{self._n:02d}-{stage}.png"
        self.page.screenshot(path=str(path))
        print(f"screenshot: {path}")
        return path

    def print_timings(self) -> None:
        """Round trips of the page's API calls as the browser measured them (loaded machine)."""
        by: dict[str, list[float]] = {}
        for method, path, ms in self.timings:
            kind = path.rsplit("/", 1)[-1] if "/tasks/" in path else path
            by.setdefault(f"{method} {kind}", []).append(ms)
        for k, v in sorted(by.items()):
            v = sorted(v)
            print(f"round trip {k}: n={len(v)} median={v[len(v) // 2]:.0f} ms max={v[-1]:.0f} ms")

    def close(self) -> None:
        self.page.context.close()


@pytest.fixture
def worker_factory(chromium, server, artifacts):
    made: list[Worker] = []

    def make(name: str) -> Worker:
        w = Worker.open(chromium, server.base, artifacts, name)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()
