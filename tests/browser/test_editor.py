"""A robot programmer adapts demonstrations in the PbD+A editor, in headless Chromium against the
real server: the adaptation paper's four scenarios (section V-D), each done the PbD+A way (MOD
gestures: clicks and shift / ctrl-clicks on rows, keyboard shortcuts, rows dragged to reorder,
the gizmo's arrows dragged with real mouse events) and the baseline way (every step recorded at
the robot's hand). The scripts come from `pbd.web.editor_scenarios` (the same data as the API
tests). Then the log, not the page, is checked: `adaptation_effort` (the Dagster asset) counts
exactly Table I's MOD and DEMO gestures for the target actions, and every adapted action
succeeds in the simulated execution (the executor's geometric success check). A second test
covers what a second tab does to the first: a step deleted elsewhere is refused by its id and
nothing is written, a stale version reloads the list, undo / redo from the keyboard.
Screenshots of the stages go to tests/browser/artifacts/."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
DIST = ROOT / "pbd" / "web" / "frontend" / "dist"
VIEWPORT = {"width": 1280, "height": 860}
USER = "alice"
DOCS_SHOT = ROOT / "docs" / "img" / "editor.png"  # the README's screenshot (written when PBD_DOCS_SHOT=1)
OP_TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def editor_server(tmp_path_factory, chromium, server_on):
    """The app over a data directory holding the simulated PbD+A study (the scenarios' sources)."""
    if not (DIST / "editor.html").exists():
        why = f"the editor page is not built ({DIST / 'editor.html'} missing): run make web"
        if os.environ.get("PBD_REQUIRE_BROWSER"):
            pytest.fail(f"browser tests required (PBD_REQUIRE_BROWSER) but {why}")
        pytest.skip(why)
    from pipelines.simulate.pbda import write_pbda_study
    from pipelines.store import Store

    data = tmp_path_factory.mktemp("editor-data")
    with Store(data) as store:
        write_pbda_study(store, expert_trials=1, novices=0)
    with server_on(data) as srv:
        yield srv


@dataclass
class Programmer:
    """A robot programmer in a browser tab of the editor. Page scripts are functions (`() => ...`):
    the app's CSP has no 'unsafe-eval'."""

    page: Any
    base: str
    shots: Path
    name: str
    errors: list[str] = field(default_factory=list)
    timings: list[tuple[str, float]] = field(default_factory=list)  # op, [ms] request to answer
    _n: int = 0

    @classmethod
    def open(cls, context, base: str, shots: Path, name: str) -> Programmer:
        page = context.new_page()
        p = cls(page, base, shots, name)
        page.on("pageerror", lambda e: p.errors.append(f"page error: {e}"))
        page.on("console", lambda m: m.type == "error" and p._console(m))
        page.on("response", lambda r: r.status >= 400 and p.errors.append(
            f"{r.status} {r.request.method} {r.url}"))

        def finished(req) -> None:
            if req.method == "POST" and "/api/e/" in req.url:
                body = json.loads(req.post_data or "{}")
                kind = body.get("op") or req.url.rsplit("/", 1)[-1]
                p.timings.append((kind, req.timing["responseEnd"]))

        page.on("requestfinished", finished)
        return p

    def print_timings(self) -> None:
        """Round trips of the page's POSTs as the browser measured them (a loaded machine)."""
        by: dict[str, list[float]] = {}
        for kind, ms in self.timings:
            by.setdefault(kind, []).append(ms)
        for kind, v in sorted(by.items()):
            v = sorted(v)
            print(f"round trip {kind}: n={len(v)} median={v[len(v) // 2]:.0f} ms max={v[-1]:.0f} ms")

    def _console(self, m) -> None:
        url = (m.location or {}).get("url", "")
        self.errors.append(f"console: {m.text} ({url})")

    # ------------------------------------------------------------------ logging in and opening

    def log_in(self, token: str, user: str = USER) -> None:
        self.page.goto(f"{self.base}/e/")
        self.page.wait_for_url("**/e/login**")
        self.page.fill("input[name=token]", token)
        self.page.fill("input[name=user]", user)
        self.page.keyboard.press("Enter")  # submits the form
        self.wait_phase("open")

    def open_demonstration(self, script, demo_id: str) -> None:
        """The open page: start from the script's source (or nothing), in its target scene."""
        self.page.goto(f"{self.base}/e/")
        self.wait_phase("open")
        self.page.select_option("#open-source", script.source_demo_id or "")
        self.page.select_option("#open-scene", script.scene_id)
        self.page.fill("#open-demo-id", demo_id)
        self.page.fill("#open-action-id", script.action_id)
        self.page.select_option("#open-provider", script.provider)
        self.page.click("#open-submit")
        self.wait_phase("editor")
        self.page.wait_for_function("() => window.__pbdEditor.ready()", timeout=OP_TIMEOUT_MS)

    # ------------------------------------------------------------------ looking

    def doc(self) -> dict[str, Any]:
        return self.page.evaluate("() => window.__pbdEditor.doc()")

    def version(self) -> int:
        return self.page.evaluate("() => window.__pbdEditor.doc().version")

    def row_ids(self) -> list[str]:
        return self.page.eval_on_selector_all(
            ".editor-row[role=option]", "els => els.map(e => e.dataset.stepId)")

    def selected(self) -> list[str]:
        return self.page.evaluate("() => window.__pbdEditor.selected()")

    def status(self) -> str:
        return self.page.inner_text("#status")

    def wait_phase(self, phase: str) -> None:
        self.page.wait_for_function(
            "p => document.body.dataset.phase === p", arg=phase, timeout=OP_TIMEOUT_MS)

    def wait_answer(self, before: int) -> None:
        """Until the page drew the server's answer to the gesture made at version `before`."""
        self.page.wait_for_function(
            "v => window.__pbdEditor.idle() && window.__pbdEditor.doc().version > v",
            arg=before, timeout=OP_TIMEOUT_MS,
        )

    def shot(self, stage: str) -> Path:
        self._n += 1
        path = self.shots / f"{self.name}-{self._n:02d}-{stage}.png"
        self.page.screenshot(path=str(path))
        print(f"screenshot: {path}")
        return path

    # ------------------------------------------------------------------ gestures

    def row(self, step_id: str):
        return self.page.locator(f'.editor-row[data-step-id="{step_id}"]')

    def select(self, step_ids: list[str]) -> None:
        """Clicks the first row, then shift-clicks the last when the rows are one run in list
        order, else ctrl-clicks each other row (the first keeps the gizmo)."""
        order = self.row_ids()
        pos = [order.index(s) for s in step_ids]
        self.row(step_ids[0]).click()
        if len(step_ids) > 1 and pos == list(range(pos[0], pos[0] + len(pos))):
            self.row(step_ids[-1]).click(modifiers=["Shift"])
        else:
            for s in step_ids[1:]:
                self.row(s).click(modifiers=["Control"])
        assert self.selected() == step_ids, (self.selected(), step_ids)
        self.page.wait_for_timeout(50)  # a frame for the gizmo at its new place

    def drag_gizmo_arrow(self, axis: str, metres: float) -> None:
        """Drags the gizmo's arrow along `axis` of the base frame by `metres`: real mouse events
        from the arrow's projected screen position (few moves: each redraws the view)."""
        js = "([a, d]) => window.__pbdEditor.gizmoHandleScreen(a, 'translate', d)"
        h = self.page.evaluate(js, [axis, metres])
        assert h, f"no {axis} arrow on screen"
        mouse = self.page.mouse
        mouse.move(h["x"], h["y"])
        self.page.wait_for_timeout(50)  # hover: the gizmo picks its axis on pointer move
        mouse.down()
        steps = 6
        for k in range(1, steps + 1):
            mouse.move(h["x"] + h["dx"] * k / steps, h["y"] + h["dy"] * k / steps)
            self.page.wait_for_timeout(30)
        mouse.up()

    def drag_rows(self, block: list[str], before: str | None) -> None:
        """Presses on the first row of `block` (selected) and drops it before row `before` (None:
        after the last row), moving the mouse in small steps as a hand does."""
        src = self.row(block[0])
        src.scroll_into_view_if_needed()
        a = src.bounding_box()
        dest = self.row(before if before is not None else self.row_ids()[-1])
        b = dest.bounding_box()
        y1 = b["y"] + 3 if before is not None else b["y"] + b["height"] - 3
        x = a["x"] + a["width"] / 2
        mouse = self.page.mouse
        mouse.move(x, a["y"] + a["height"] / 2)
        mouse.down()
        steps = 8
        for k in range(1, steps + 1):
            mouse.move(x, a["y"] + a["height"] / 2 + (y1 - a["y"] - a["height"] / 2) * k / steps)
            self.page.wait_for_timeout(20)
        mouse.up()

    def place_hand(self, pose_base: list[float], gripper: str) -> None:
        """Types the hand's tool point (Fetch: the end-effector origin) and picks the gripper."""
        tool = self.page.evaluate("() => window.__pbdEditor.editor.gripper.toolOffset")
        q = np.asarray(pose_base[3:])
        hand = np.asarray(self.page.evaluate("() => window.__pbdEditor.handPose()"))
        assert abs(abs(float(np.dot(q, hand[3:]))) - 1.0) < 1e-6, "the hand keeps the grasp's orientation"
        from pbd_model.geometry import quat_rotate

        p = np.asarray(pose_base[:3]) + quat_rotate(q, np.array([1.0, 0.0, 0.0])) * tool
        for axis, v in zip("xyz", p, strict=True):
            self.page.fill(f"#hand-{axis}", repr(float(v)))  # the hand follows the typing
        self.page.check(f"#hand-{gripper}")
        typed = np.asarray(self.page.evaluate("() => window.__pbdEditor.handPose()"))
        assert np.allclose(typed[:3], pose_base[:3], atol=1e-9), (typed, pose_base)

    def perform(self, op: dict[str, Any]) -> None:
        """One scripted operation as ONE gesture of the page (then waits for the answer)."""
        from pbd.web.editor_scenarios import to_body

        doc = self.doc()
        body = to_body(op, doc)
        before = doc["version"]
        kind = op["op"]
        if kind == "duplicate":
            self.select(body["step_ids"])
            self.page.keyboard.press("Control+d")
        elif kind == "delete":
            self.select(body["step_ids"])
            self.page.keyboard.press("Delete")
        elif kind == "group":
            self.select(body["step_ids"])
            self.page.keyboard.press("g")
        elif kind == "change_frame":
            self.select([body["step_id"]])
            f = body["frame"]
            value = f"landmark:{f['landmark_id']}" if f["kind"] == "landmark" else f["kind"]
            self.page.select_option("#frame-select", value)
            self.page.click("#op-frame")
        elif kind == "move":
            self.select(body["step_ids"])
            d = body["delta"]
            moved = {k: float(v) for k, v in d.items() if abs(float(v)) > 0}
            assert list(moved) in (["dx"], ["dy"], ["dz"]), f"one arrow per move gesture: {d}"
            (k, metres), = moved.items()
            self.drag_gizmo_arrow(k[1], metres)
        elif kind == "reorder":
            order = self.row_ids()
            block, before_id = block_move(order, body["order"])
            self.select(block)
            self.drag_rows(block, before_id)
        elif kind == "record":
            self.place_hand(body["pose_base"], body["gripper"])
            self.page.click("#op-record")
        else:
            raise AssertionError(f"no gesture for op {kind!r}")
        self.wait_answer(before)
        assert "Refused" not in self.status(), self.status()

    def execute(self) -> dict[str, Any]:
        self.page.click("#execute")
        self.page.wait_for_selector("#execution-result", timeout=120_000)
        self.page.wait_for_function("() => window.__pbdEditor.idle()")
        return self.page.evaluate("() => window.__pbdEditor.doc().last_execution")


def block_move(current: list[str], target: list[str]) -> tuple[list[str], str | None]:
    """The run of rows whose move (one drag) turns `current` into `target`, and the row it lands
    before (None: at the end)."""
    n = len(current)
    for i in range(n):
        for j in range(i, n):
            block, rest = current[i : j + 1], current[:i] + current[j + 1 :]
            for k in range(len(rest) + 1):
                if rest[:k] + block + rest[k:] == target:
                    return block, rest[k] if k < len(rest) else None
    raise AssertionError(f"no single drag reorders {current} into {target}")


@pytest.fixture(scope="module")
def programmer(chromium, editor_server, artifacts):
    context = chromium.new_context(viewport=VIEWPORT)
    p = Programmer.open(context, editor_server.base, artifacts, "editor")
    p.log_in(editor_server.admin_token)
    yield p
    context.close()


def _effort(data_dir: Path):
    """The `adaptation_effort` asset, materialized over the log, as a polars frame."""
    import polars as pl

    from assets.defs import adaptation_effort
    from pipelines.resources import EventStoreResource

    resource = EventStoreResource(data_dir=str(data_dir))
    adaptation_effort(store=resource)
    return pl.read_parquet(str(resource.derived_path("adaptation_effort")))


def test_the_four_scenarios_pbda_and_baseline_count_table_i_and_the_adapted_actions_succeed(
    editor_server, programmer
):
    from pbd.web.editor_scenarios import EXPECTED, script

    p = programmer
    executed: dict[tuple[int, str], dict[str, Any]] = {}
    demo_ids: dict[tuple[int, str], str] = {}
    for system in ("pbda", "baseline"):
        for n in (1, 2, 3, 4):
            s = script(n, system)
            demo_id = s.demo_id(user=USER, prefix="browser")
            demo_ids[(n, system)] = demo_id
            p.open_demonstration(s, demo_id)
            if system == "pbda":
                p.shot(f"s{n}-{system}-opened")
            for op in s.ops:
                p.perform(op)
            doc = p.doc()
            assert (doc["effort"]["demo_gestures"], doc["effort"]["mod_gestures"]) == EXPECTED[(n, system)], (
                n, system, doc["effort"])
            if system == "pbda" or n == 1:
                p.shot(f"s{n}-{system}-adapted")
            executed[(n, system)] = p.execute()
            shot = p.shot(f"s{n}-{system}-executed")
            if n == 1 and system == "pbda" and _docs_shot():
                DOCS_SHOT.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(shot, DOCS_SHOT)

    p.print_timings()
    assert not p.errors, p.errors
    failed = {k: (e["outcome"], e["failure_reason"], e.get("detail"))
              for k, e in executed.items() if not e["success"]}
    assert not failed, f"simulated executions that failed: {failed}"
    assert all(e["source"] == "simulated" for e in executed.values())

    # ---- the log is the truth: the Table I asset over the store
    eff = _effort(editor_server.data_dir)
    for key, demo_id in demo_ids.items():
        rows = eff.filter(eff["demo_id"] == demo_id).to_dicts()
        assert len(rows) == 1, (demo_id, rows)
        r = rows[0]
        assert (r["demo_gestures"], r["mod_gestures"]) == EXPECTED[key], (key, r)
        assert (r["scenario"], r["phase"], r["system"]) == (key[0], "target", key[1])
        assert r["seconds"] > 0
    print("Table I from the browser (scenario, system, DEMO, MOD, seconds):")
    for (n, system), demo_id in sorted(demo_ids.items()):
        r = eff.filter(eff["demo_id"] == demo_id).row(0, named=True)
        print(f"  {n} {system:8s} {r['demo_gestures']:3d} {r['mod_gestures']:3d} {r['seconds']:7.1f} s"
              " (real use by a scripted browser, loaded machine)")

    from pbd_model.events import ExecutionFinished
    from pipelines.store import Store

    with Store(editor_server.data_dir) as store:
        finished = [e.event for e in store.read() if isinstance(e.event, ExecutionFinished)]
    mine = [e for e in finished if e.demo_id in set(demo_ids.values())]
    assert len(mine) == len(demo_ids) and all(e.source == "simulated" for e in mine)


def _docs_shot() -> bool:
    return bool(os.environ.get("PBD_DOCS_SHOT"))


def _event_count(data_dir: Path) -> int:
    from pipelines.store import Store

    with Store(data_dir) as store:
        return len(store.read())


def test_a_second_tab_deleting_a_step_is_named_a_stale_version_reloads_and_undo_redo_are_keys(
    editor_server, chromium, artifacts
):
    from pbd.web.editor_scenarios import script

    s = script(4, "pbda")
    context = chromium.new_context(viewport=VIEWPORT)
    a = Programmer.open(context, editor_server.base, artifacts, "tab-a")
    b = Programmer.open(context, editor_server.base, artifacts, "tab-b")
    try:
        a.log_in(editor_server.admin_token)
        a.open_demonstration(s, "browser/two-tabs/alice")
        b.page.goto(a.page.url)  # the same demonstration (?demo=...) in a second tab
        b.page.wait_for_function("() => window.__pbdEditor.ready()", timeout=OP_TIMEOUT_MS)
        assert b.row_ids() == a.row_ids()

        # markers select too: click one in the 3D view, ctrl-click another
        ids = a.row_ids()
        screen = {i: np.asarray(a.page.evaluate("id => window.__pbdEditor.stepScreen(id)", i)) for i in ids}
        # steps share a pose where the gripper changes: a marker on screen stands for its cluster
        cluster = {i: {j for j in ids if np.linalg.norm(screen[i] - screen[j]) < 3} for i in ids}
        apart = [i for i in ids
                 if all(np.linalg.norm(screen[i] - screen[j]) > 40 for j in ids if j not in cluster[i])]
        picks = [apart[0], next(i for i in apart if i not in cluster[apart[0]])]
        for i, mods in zip(picks, ([], ["Control"]), strict=True):
            x, y = screen[i]
            if mods:
                a.page.keyboard.down("Control")
            a.page.mouse.click(x, y)
            if mods:
                a.page.keyboard.up("Control")
        got = a.selected()
        assert len(got) == 2 and got[0] in cluster[picks[0]] and got[1] in cluster[picks[1]], (got, picks)
        a.page.keyboard.press("Escape")
        assert a.selected() == []

        # tab B deletes step 2; tab A, not knowing, duplicates it: refused by its id, nothing written
        gone = ids[1]
        before = b.version()
        b.select([gone])
        b.page.keyboard.press("Delete")
        b.wait_answer(before)
        assert gone not in b.row_ids()
        n_events = _event_count(editor_server.data_dir)
        a.select([gone])
        a.page.keyboard.press("Control+d")
        a.page.wait_for_function("() => document.querySelector('#status').textContent.includes('Refused')")
        a.page.wait_for_function("() => window.__pbdEditor.idle()")
        assert gone in a.status() and "no longer in this demonstration" in a.status(), a.status()
        assert gone not in a.row_ids() and a.row_ids() == b.row_ids(), "the list is reloaded"
        assert _event_count(editor_server.data_dir) == n_events, "a refused operation writes nothing"
        a.shot("refused-step")

        # tab B duplicates; tab A groups with its stale version: 409, the list reloads and says so
        before = b.version()
        b.select([b.row_ids()[0]])
        b.page.keyboard.press("Control+d")
        b.wait_answer(before)
        stale = a.version()
        a.select(a.row_ids()[:2])
        a.page.keyboard.press("g")
        a.wait_answer(stale)
        assert "changed elsewhere" in a.status() and "reloaded" in a.status(), a.status()
        assert a.row_ids() == b.row_ids() and a.version() == b.version()
        a.shot("version-conflict")

        # a gizmo drag, then Ctrl+Z puts the step back and Ctrl+Shift+Z moves it again (events)
        first = a.row_ids()[0]
        start = next(r for r in a.doc()["steps"] if r["step_id"] == first)["pose_base"]
        before = a.version()
        a.select([first])
        a.drag_gizmo_arrow("z", 0.03)
        a.wait_answer(before)
        moved = next(r for r in a.doc()["steps"] if r["step_id"] == first)["pose_base"]
        assert moved[2] == pytest.approx(start[2] + 0.03, abs=1e-6), (start, moved)
        for keys, z in (("Control+z", start[2]), ("Control+Shift+z", start[2] + 0.03)):
            before = a.version()
            a.page.locator("body").press(keys)
            a.wait_answer(before)
            now = next(r for r in a.doc()["steps"] if r["step_id"] == first)["pose_base"]
            assert now[2] == pytest.approx(z, abs=1e-6), (keys, now)
        assert a.doc()["can_undo"] and not a.doc()["can_redo"]
        a.shot("undo-redo")
        conflict = ("409 POST", "console: Failed to load resource: the server responded with a status of 409")
        errors = [e for e in a.errors + b.errors if not e.startswith(conflict)]  # the two conflicts
        assert not errors, errors
    finally:
        context.close()

    from pbd_model.events import EditReverted
    from pipelines.store import Store

    with Store(editor_server.data_dir) as store:
        reverted = [e.event for e in store.read() if isinstance(e.event, EditReverted)]
    assert sorted(e.kind for e in reverted if e.demo_id == "browser/two-tabs/alice") == ["redo", "undo"]


def _row(doc: dict[str, Any], step_id: str) -> dict[str, Any]:
    return next(r for r in doc["steps"] if r["step_id"] == step_id)


def test_the_right_click_menu_changes_frames_groups_duplicates_and_deletes_and_escape_closes_it(
    editor_server, chromium, artifacts
):
    """The adaptation paper's Fig. 2a: a right-click on a step's row or its gripper in the 3D view
    opens a menu of its frames (the current one marked with an x), group, duplicate and delete;
    it acts on the selection; a change of frame of several steps is one request; Escape closes
    it without touching the selection; Shift+F10 opens it from the keyboard."""
    from pbd.web.editor_scenarios import script

    context = chromium.new_context(viewport=VIEWPORT)
    p = Programmer.open(context, editor_server.base, artifacts, "menu")
    posts: list[dict[str, Any]] = []
    p.page.on("request", lambda r: r.method == "POST" and r.url.endswith("/api/e/ops")
              and posts.append(json.loads(r.post_data or "{}")))
    menu = p.page.locator("#context-menu")
    try:
        p.log_in(editor_server.admin_token)
        p.open_demonstration(script(1, "pbda"), "browser/menu/alice")
        ids = p.row_ids()
        doc = p.doc()

        # right-click a row: it is selected, the menu shows its current frame with an x
        p.row(ids[3]).click(button="right")
        menu.wait_for(state="visible")
        assert p.selected() == [ids[3]]
        f = _row(doc, ids[3])["frame"]
        current = "#menu-frame-base" if f["kind"] == "base" else (
            f"#menu-frame-landmark-{f['landmark_id']}" if f["kind"] == "landmark" else "#menu-frame-previous")
        checked = menu.locator("[aria-checked=true]")
        assert checked.count() == 1 and checked.get_attribute("id") == current.lstrip("#")
        assert "\u00d7" in checked.inner_text()
        labels = menu.locator("[role^=menuitem]").all_inner_texts()
        landmarks = [lm["landmark_id"] for lm in doc["scene"]["landmarks"]]
        assert len(labels) == 1 + len(landmarks) + 1 + 3, labels  # base, landmarks, previous; 3 ops
        p.shot("menu-open")
        before, n = p.version(), len(posts)
        p.page.click("#menu-frame-previous")
        p.wait_answer(before)
        assert not p.page.evaluate("() => window.__pbdEditor.menuOpen()")
        now = _row(p.doc(), ids[3])["frame"]
        assert (now["kind"], now["step_id"]) == ("previous", ids[2])
        np.testing.assert_allclose(
            _row(p.doc(), ids[3])["pose_base"], _row(doc, ids[3])["pose_base"], atol=1e-6)
        assert len(posts) == n + 1

        # several selected rows: the menu acts on all of them, in ONE request; one undo reverts it
        p.select(ids[:3])
        p.row(ids[1]).click(button="right")
        menu.wait_for(state="visible")
        assert p.selected() == ids[:3], "a right-click inside the selection keeps it"
        # ids[0] is the first step of its arm: it has no previous step
        assert menu.locator("#menu-frame-previous").get_attribute("aria-disabled") == "true"
        lm = landmarks[-1]
        start = {i: _row(p.doc(), i)["frame"] for i in ids[:3]}
        before, n = p.version(), len(posts)
        p.page.click(f"#menu-frame-landmark-{lm}")
        p.wait_answer(before)
        assert len(posts) == n + 1 and posts[-1]["step_ids"] == ids[:3] and posts[-1]["op"] == "change_frame"
        assert all(_row(p.doc(), i)["frame"]["landmark_id"] == lm for i in ids[:3])
        assert p.version() == before + 3  # three StepFrameChanged of one append
        before = p.version()
        p.page.locator("body").press("Control+z")
        p.wait_answer(before)
        assert {i: _row(p.doc(), i)["frame"] for i in ids[:3]} == start

        # right-click a gripper in the 3D view; Escape closes the menu and keeps the selection
        p.page.keyboard.press("Escape")  # (the page's Escape: select none)
        assert p.selected() == []
        screen = {i: np.asarray(p.page.evaluate("id => window.__pbdEditor.stepScreen(id)", i)) for i in ids}
        cluster = {i: {j for j in ids if np.linalg.norm(screen[i] - screen[j]) < 3} for i in ids}
        apart = next(i for i in ids
                     if all(np.linalg.norm(screen[i] - screen[j]) > 40 for j in ids if j not in cluster[i]))
        p.page.mouse.click(*screen[apart], button="right")
        menu.wait_for(state="visible")
        got = p.selected()
        assert len(got) == 1 and got[0] in cluster[apart], (got, apart)
        p.page.keyboard.press("Escape")
        menu.wait_for(state="detached")
        assert p.selected() == got, "Escape closed the menu, it did not clear the selection"
        assert p.page.evaluate("() => Boolean(document.activeElement.closest('.editor-steps'))")

        # from the keyboard: Shift+F10 on the focused row, End (Delete), Enter
        victim = ids[4]
        p.row(victim).click()
        p.page.keyboard.press("Shift+F10")
        menu.wait_for(state="visible")
        assert p.page.evaluate("() => document.activeElement.closest('#context-menu') !== null")
        p.page.keyboard.press("End")
        assert p.page.evaluate("() => document.activeElement.id") == "menu-delete"
        before = p.version()
        p.page.keyboard.press("Enter")
        p.wait_answer(before)
        assert victim not in p.row_ids()

        # duplicate and group from the menu
        rows = p.row_ids()
        p.row(rows[0]).click(button="right")
        menu.wait_for(state="visible")
        assert menu.locator("#menu-group").get_attribute("aria-disabled") == "true"  # one step selected
        before = p.version()
        p.page.click("#menu-duplicate")
        p.wait_answer(before)
        assert p.row_ids() == [*rows, f"{rows[0]}.copy1"]
        p.select(rows[:2])
        p.row(rows[0]).click(button="right")
        menu.wait_for(state="visible")
        before = p.version()
        p.page.click("#menu-group")
        p.wait_answer(before)
        assert _row(p.doc(), rows[1])["frame"]["kind"] == "previous"
        assert not p.errors, p.errors
    finally:
        context.close()


def test_the_open_page_types_an_observed_scene_and_shows_an_unmatched_landmark(
    editor_server, chromium, artifacts
):
    """The open page's observed scene: the objects typed where they are now (a copy of a scene of
    the log, edited). All objects 5 cm further forward: the steps relative to them follow, the
    others stay. Objects too big for the source's box: the server's 422 is shown in the page
    with the closest candidate, whose row is marked, and nothing is written."""
    from pbd.web.editor_scenarios import script

    s = script(1, "pbda")
    context = chromium.new_context(viewport=VIEWPORT)
    p = Programmer.open(context, editor_server.base, artifacts, "observed")
    try:
        p.log_in(editor_server.admin_token)

        def fill(name: str, shift_x: float = 0.0, dims: list[float] | None = None) -> None:
            p.page.goto(f"{p.base}/e/")
            p.wait_phase("open")
            p.page.select_option("#open-source", s.source_demo_id)
            p.page.select_option("#open-scene", s.scene_id)
            p.page.check("#observed-on")
            p.page.fill("#observed-scene-id", name)
            n = p.page.locator(".observed-table tbody tr").count()
            assert n == 3, "the copy of the target scene's three boxes"
            for k in range(n):
                x = p.page.locator(f"#observed-{k}-x")
                x.fill(repr(round(float(x.input_value()) + shift_x, 6)))
                for f, v in zip("lwh", dims or [], strict=False):
                    p.page.fill(f"#observed-{k}-{f}", repr(v))
            p.page.select_option("#open-provider", "adaptation")

        # as typed (a copy), then every object 5 cm forward
        docs = []
        for name, shift in (("browser/observed/copy", 0.0), ("browser/observed/forward", 0.05)):
            fill(name, shift)
            p.page.fill("#open-demo-id", f"{name}/alice")
            p.page.click("#open-submit")
            p.wait_phase("editor")
            p.page.wait_for_function("() => window.__pbdEditor.ready()", timeout=OP_TIMEOUT_MS)
            docs.append(p.doc())
        copy, fwd = docs
        assert (copy["scene_id"], fwd["scene_id"]) == ("browser/observed/copy", "browser/observed/forward")
        assert [m["matched_to"] for m in copy["matching"]] == [m["matched_to"] for m in fwd["matching"]]
        for a, b in zip(copy["steps"], fwd["steps"], strict=True):
            d = np.asarray(b["pose_base"]) - np.asarray(a["pose_base"])
            want = [0.05, 0, 0] if a["frame"]["kind"] == "landmark" else [0, 0, 0]
            np.testing.assert_allclose(d[:3], want, atol=1e-5, err_msg=a["step_id"])
        p.shot("observed-forward")

        # boxes of 30 cm: the source's box1 matches none; the 422 is said and the closest marked
        n_events = _event_count(editor_server.data_dir)
        fill("browser/observed/big", 0.0, [0.3, 0.3, 0.3])
        p.page.click("#open-submit")
        p.page.wait_for_function(
            "() => document.querySelector('#open-status').textContent.includes('Refused')")
        text = p.page.inner_text("#open-status")
        assert "box1" in text and "best candidate" in text and "0.075" in text, text
        assert p.page.locator(".observed-table tr.closest").count() == 1
        assert p.page.evaluate("() => document.body.dataset.phase") == "open"
        assert _event_count(editor_server.data_dir) == n_events, "a refused open writes nothing"
        p.shot("observed-unmatched")
        refused = ("422 POST", "console: Failed to load resource: the server responded with a status of 422")
        assert [e for e in p.errors if not e.startswith(refused)] == [], p.errors
        assert any(e.startswith("422 POST") for e in p.errors)
    finally:
        context.close()


def test_the_editor_draws_the_table_under_its_objects_and_fetch_with_a_body(
    editor_server, chromium, artifacts
):
    """The 3D view draws the PbD+A table (the crowd task page's table, `scene.js`) from the
    answer's `scene.table`: its top at the table height, its footprint the table's, the boxes
    standing on it, and its centre on screen in the view the page opens with. Fetch is drawn
    with a body of primitive shapes sized from its URDF's joint offsets."""
    from pbd.web.editor_scenarios import script
    from robots.scenes import pbda_table

    context = chromium.new_context(viewport=VIEWPORT)
    p = Programmer.open(context, editor_server.base, artifacts, "table")
    try:
        p.log_in(editor_server.admin_token)
        p.open_demonstration(script(3, "pbda"), "browser/table/alice")
        want = pbda_table()
        table = {"x": list(want.x_m), "y": list(want.y_m), "height": want.height_m}
        assert p.doc()["scene"]["table"] == table
        t = p.page.evaluate("() => window.__pbdEditor.table()")
        assert t is not None, "no table in the 3D view"
        (x0, x1), (y0, y1) = want.x_m, want.y_m
        np.testing.assert_allclose(t["size"][:2], [x1 - x0, y1 - y0], atol=1e-9)
        np.testing.assert_allclose(t["position"][:2], [(x0 + x1) / 2, (y0 + y1) / 2], atol=1e-9)
        assert abs(t["position"][2] + t["size"][2] / 2 - want.height_m) < 1e-9, "its top at the table height"
        for lm in p.doc()["scene"]["landmarks"]:  # the boxes stand on it
            assert abs(lm["pose_base"][2] - lm["dims"][2] / 2 - want.height_m) < 1e-3, lm
        x, y = t["screen"]
        assert 0 < x < VIEWPORT["width"] and 0 < y < VIEWPORT["height"], t["screen"]
        # Fetch's URDF has no visual geometry: a body of primitives, each as long as the URDF's
        # joint offset from its link (thicknesses assumed, scene.js): the round base up to the
        # torso joint, the torso column, a cylinder per arm link
        import xml.etree.ElementTree as ET

        urdf = ET.parse(ROOT / "robots" / "models" / "fetch.urdf").getroot()
        want_body = {}
        for j in urdf.iter("joint"):
            off = np.array([float(v) for v in j.find("origin").get("xyz").split()])  # type: ignore[union-attr]
            parent = j.find("parent").get("link")  # type: ignore[union-attr]
            if np.linalg.norm(off) > 1e-4:
                want_body[f"body:{parent}"] = off[2] if parent == "base_link" else float(np.linalg.norm(off))
        body = {b["name"]: b for b in p.page.evaluate("() => window.__pbdEditor.robotBody()")}
        assert set(body) == set(want_body), (sorted(body), sorted(want_body))
        for name, length in want_body.items():
            assert abs(body[name]["height"] - length) < 1e-6, (name, body[name], length)
        base = body["body:base_link"]
        assert base["type"] == "CylinderGeometry" and base["radiusTop"] == 0.28
        assert body["body:torso_lift_link"]["type"] == "BoxGeometry"
        p.shot("table")
        assert p.errors == [], p.errors
    finally:
        context.close()


def test_no_page_of_the_editor_or_the_crowd_loads_a_missing_file_or_logs_an_error(editor_server, chromium):
    """Every page load (the editor's login, open and edit pages; the admin page; the crowd page
    without a session) with every response and console message collected: no 404 (the icon
    included: pages link /static/favicon.svg, /favicon.ico serves it), no console error."""
    from pbd.web.editor_scenarios import script

    context = chromium.new_context(viewport=VIEWPORT)
    page = context.new_page()
    failed: list[str] = []
    console: list[str] = []
    icons: list[str] = []
    page.on("response", lambda r: r.status >= 400 and failed.append(f"{r.status} {r.request.method} {r.url}"))
    page.on("requestfailed", lambda r: failed.append(f"failed {r.method} {r.url}: {r.failure}"))
    page.on("console", lambda m: m.type == "error" and console.append(f"{m.text} {m.location}"))
    page.on("pageerror", lambda e: console.append(f"page error: {e}"))
    page.on("requestfinished", lambda r: "favicon" in r.url and icons.append(r.url))
    base = editor_server.base
    try:
        expected = {f"{base}/w/": 401}  # the crowd page without a session: its 401 page, by design
        for path in ("/e/login", "/admin", "/w/"):
            res = page.goto(base + path)
            want = expected.get(base + path, 200)
            assert res is not None and res.status == want, (path, res and res.status)
            page.wait_for_load_state("networkidle")
        p = Programmer(page, base, Path("."), "pages")
        p.log_in(editor_server.admin_token)
        page.wait_for_load_state("networkidle")
        p.open_demonstration(script(4, "pbda"), "browser/pages/alice")
        page.reload()  # the editor page itself (/e/?demo=...)
        page.wait_for_function("() => window.__pbdEditor.ready()", timeout=OP_TIMEOUT_MS)
        page.wait_for_load_state("networkidle")
    finally:
        context.close()
    own = [f"401 GET {base}/w/"]
    assert [f for f in failed if f not in own] == [], failed
    doc_401 = "Failed to load resource: the server responded with a status of 401"
    assert [c for c in console if doc_401 not in c] == [], console
    assert any(u.endswith("/static/favicon.svg") for u in icons), icons  # the pages' icon link, loaded
