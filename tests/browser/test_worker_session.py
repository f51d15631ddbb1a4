"""A scripted crowd worker does the whole task in headless Chromium against the real server:
opens the study link, sees the unreachable count, selects a grey step from the step list, drags
it with the gizmo's arrow (real mouse events) until it turns reachable, submits with a
confidence, moves on from the other tasks as "cannot be fixed", answers the questionnaire and
receives the completion code. Then the log, not the page, is checked: exactly the events of
the requests the page made are in the store."""

from __future__ import annotations

import time
import uuid
from collections import Counter

import numpy as np
import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

COMPLETION_CODE = "PBD-E2E-7F3A"
MAX_DRAGS = 10  # drags of one step before the test gives up on making it reachable
DRAG_STEP_M = 0.08  # [m] the longest single drag
SHOULDER_Z_M = 0.74  # [m] PR2 shoulder height over base_link at zero torso lift (pr2.urdf)
SHOULDER_Y_M = 0.188  # [m] |y| of either shoulder in base_link (pr2.urdf)


def cid_of(post: dict) -> str:
    """The client_event_id of a request as the server keys its events (hex, no dashes)."""
    return uuid.UUID(post["body"]["client_event_id"]).hex


class Stopwatch:
    """Prints how long each stage of the session took (the machine may be loaded)."""

    def __init__(self) -> None:
        self.t = time.monotonic()

    def lap(self, stage: str) -> None:
        now = time.monotonic()
        print(f"stage {stage}: {now - self.t:.1f} s")
        self.t = now


def toward_shoulder(pose_base: list[float], arm: str, torso: float) -> tuple[str, float]:
    """The base axis and signed distance [m] of one drag that brings a pose nearer its shoulder."""
    shoulder = np.array([-0.05, -SHOULDER_Y_M if arm == "right" else SHOULDER_Y_M, SHOULDER_Z_M + torso])
    d = shoulder - np.asarray(pose_base[:3])
    k = int(np.argmax(np.abs(d[:2])))  # along the table: x or y (z would push into it or lift away)
    return "xy"[k], float(np.sign(d[k]) * min(DRAG_STEP_M, abs(d[k])))


@pytest.fixture(scope="module")
def study(server) -> dict:
    clock = Stopwatch()
    out = server.publish(
        name="browser test", platform="link", tasks_per_action=1, completion_code=COMPLETION_CODE,
        study_id="browser-e2e", random_seed=7,
    )
    clock.lap("publish")
    return out


def test_a_worker_fixes_a_grey_pose_by_dragging_submits_and_gets_the_completion_code(
    server, study, worker_factory
):
    clock = Stopwatch()
    w = worker_factory("worker")
    w.open_task_link(f"{server.base}/s/{study['study_id']}?worker=e2e-worker-1")
    assert w.phase() == "instructions"
    w.page.wait_for_timeout(1500)  # the seed's animation runs
    w.shot("instructions")
    clock.lap("instructions")
    w.start_tasks()
    w.shot("task")
    clock.lap("first task loaded")

    n_grey = w.unreachable_count()
    assert n_grey > 0, "a query scenario of the active learner has unreachable poses"
    assert "unreachable" in w.page.inner_text("#unreachable")
    assert "nonzero" in w.page.get_attribute("#unreachable", "class")  # shown in red
    grey = w.unreachable_steps()
    assert len(grey) == n_grey

    task = w.page.evaluate("() => window.__pbd.task()")
    torso = float(task["scene"]["joints"].get("torso_lift_joint", 0.0))
    fixed = None
    drags = 0
    for key in grey:
        w.select_step(key)
        arm = key.split("/")[0]
        start = w.selected_pose()
        for _ in range(MAX_DRAGS):
            axis, metres = toward_shoulder(w.selected_pose(), arm, torso)
            before = w.selected_pose()
            w.drag_gizmo_arrow(axis, metres)
            drags += 1
            after = w.selected_pose()
            moved = np.subtract(after[:3], before[:3])
            k = "xyz".index(axis)
            assert abs(moved[k]) > 0.5 * abs(metres), f"the drag moved the pose along {axis} ({moved})"
            assert np.abs(np.delete(moved, k)).max() < 1e-6, "an arrow moves along its own axis only"
            if w.step_is_reachable(key):
                fixed = key
                break
        if fixed:
            break
    assert fixed, f"no grey step became reachable by dragging toward its shoulder (tried {grey})"
    w.shot("fixed")
    clock.lap(f"{drags} drags")
    assert w.unreachable_count() == n_grey - 1 or w.unreachable_count() < n_grey
    assert np.linalg.norm(np.subtract(w.selected_pose()[:3], start[:3])) > 0.0

    first_task = w.current_task_id()
    w.submit(confidence="maybe")
    n_skipped = 0
    while w.phase() == "tasks":
        w.shot("next-task")
        w.skip()
        n_skipped += 1
    clock.lap("submit and skips")
    answers = w.answer_questionnaire(text="the grey poses were behind the box")
    w.shot("done")
    clock.lap("questionnaire")
    w.print_timings()
    assert w.completion_code() == COMPLETION_CODE
    assert not w.errors, w.errors

    # ---- the log is the truth: exactly the page's requests, as events
    from pipelines.store import Store

    store = Store(server.data_dir)
    events = store.read()
    mine = [e for e in events if e.event_id.startswith("web:c:")]
    by_cid: dict[str, list] = {}
    for e in mine:
        by_cid.setdefault(e.event_id.split(":")[2], []).append(e)
    posted = {uuid.UUID(p["body"]["client_event_id"]).hex: p for p in w.posts}
    strays = {cid: [type(e.event).__name__ for e in evs] for cid, evs in by_cid.items() if cid not in posted}
    assert not strays, f"every web:c: event comes from a request the page made: {strays}"

    def types(route_part: str) -> Counter:
        return Counter(
            type(e.event).__name__
            for cid, p in posted.items()
            if route_part in p["url"]
            for e in by_cid.get(cid, [])
        )

    edits = [p for p in w.posts if p["url"].endswith("/edits")]
    assert edits and all(p["body"]["step_id"] == edits[0]["body"]["step_id"] for p in edits)
    finals = [p for p in edits if p["body"]["final"]]
    assert 1 <= len(finals) <= MAX_DRAGS * len(grey)
    assert types("/edits")["StepMoved"] == len(edits), "one StepMoved per edit request"
    moved = [e.event for cid in map(cid_of, edits) for e in by_cid[cid]
             if type(e.event).__name__ == "StepMoved"]
    assert {m.step_id for m in moved} == {edits[0]["body"]["step_id"]}
    assert {m.gesture_id.split("/")[-1] for m in moved} == {p["body"]["gesture_id"] for p in edits}

    submits = [p for p in w.posts if p["url"].endswith("/submit")]
    assert len(submits) == 1 and first_task in submits[0]["url"]
    (fix,) = [e.event for e in by_cid[cid_of(submits[0])] if type(e.event).__name__ == "FixSubmitted"]
    assert fix.task_id == first_task and fix.confidence == 1 and fix.confidence_scale == "ordinal"  # "maybe"

    skips = [p for p in w.posts if p["url"].endswith("/skip")]
    assert types("/skip")["TaskSkipped"] == n_skipped == len(skips)
    assert types("/instructions/viewed")["InstructionsViewed"] == 1

    (q_post,) = [p for p in w.posts if p["url"].endswith("/api/w/questionnaire")]
    q_events = by_cid[cid_of(q_post)]
    numeric = [e.event for e in q_events if type(e.event).__name__ == "QuestionnaireAnswered"]
    texts = [e.event.text for e in q_events if type(e.event).__name__ == "QuestionnaireTextAnswered"]
    given = sorted(v for v in answers.values() if isinstance(v, float))
    assert len(numeric) == len(given) == 13, "six TLX scales, two Likert items per action, one overall"
    assert sorted(e.value for e in numeric) == given
    assert sum(e.instrument == "NASA-TLX" for e in numeric) == 6
    assert texts == ["the grey poses were behind the box"]

    # a retried request is not a duplicate: the event ids of the page's requests are unique
    assert len({e.event_id for e in mine}) == len(mine)


def test_the_keyboard_selects_from_the_step_list_toggles_hide_markers_and_undo_is_an_event(
    server, study, worker_factory
):
    w = worker_factory("keyboard")
    w.open_task_link(f"{server.base}/s/{study['study_id']}?worker=e2e-worker-2")
    w.start_tasks()
    keys = w.page.eval_on_selector_all(".step-item", "els => els.map(e => e.dataset.step)")
    assert len(keys) >= 3

    # keyboard: Tab into the list, arrows select, Enter focuses the view on the selected step
    w.page.focus(".step-item[tabindex='0']")
    for _ in range(3):  # nothing selected: the first press selects the first step
        w.page.keyboard.press("ArrowDown")
    assert w.page.evaluate("() => window.__pbd.selectedStep().key") == keys[2]
    w.page.keyboard.press("Enter")
    assert w.page.evaluate("() => document.activeElement.dataset.step") == keys[2]
    w.shot("keyboard-selected")

    # visibility: only unreachable poses (the selected one stays), then one arm only
    grey = set(w.unreachable_steps())
    w.page.check("#only-unreachable")
    visible = set(w.page.evaluate("() => window.__pbd.visibleSteps()"))
    assert visible == grey | {keys[2]}
    w.shot("only-unreachable")
    w.page.uncheck("#only-unreachable")
    w.page.select_option("#arm-filter", "left")
    visible = set(w.page.evaluate("() => window.__pbd.visibleSteps()"))
    assert {k for k in visible if k != keys[2]} == {k for k in keys if k.startswith("left/")}
    w.page.select_option("#arm-filter", "both")

    # a drag, then Ctrl+Z: the pose returns, as new events (StepMoved + EditReverted), not a deletion
    key = sorted(grey)[0]
    w.select_step(key)
    before = w.selected_pose()
    w.drag_gizmo_arrow("z", 0.04)
    assert w.selected_pose()[2] > before[2] + 0.02
    w.page.locator("body").press("Control+z")
    w.page.wait_for_function("() => window.__pbd.idle() && window.__pbd.task().can_redo")
    assert np.allclose(w.selected_pose()[:3], before[:3], atol=1e-6)
    (undo,) = [p for p in w.posts if p["url"].endswith("/undo")]

    from pipelines.store import Store

    evs = [e for e in Store(server.data_dir).read() if e.event_id.startswith(f"web:c:{cid_of(undo)}:")]
    assert sorted(type(e.event).__name__ for e in evs) == ["EditReverted", "StepMoved"]
    assert not w.errors, w.errors


# ---------------------------------------------------------------------- preview, percent scale, markers


def short_reason(reason: dict | None) -> str:
    """What the marker's tag says for the engine's reason (the task page's short form)."""
    if not reason:
        return "unreachable"
    if reason["kind"] == "beyond_reach" and reason.get("by_m") is not None:
        return f"out of reach by {reason['by_m']:.2f} m"
    if reason["kind"] == "joint_limit" and reason.get("joints"):
        j = reason["joints"][0]
        j = j[2:] if j[:2] in ("r_", "l_") else j
        return f"{j.removesuffix('_joint').replace('_', ' ')} limit"
    return reason.get("text") or "unreachable"


GREY_UNREACHABLE = 0x808080  # the 2014 GUI's unreachable grey


def test_an_mturk_preview_shows_the_seed_says_it_is_a_preview_and_records_nothing(server, worker_factory):
    from pipelines.store import Store

    sid = server.publish(
        name="browser preview", platform="mturk", tasks_per_action=1, completion_code="PBD-MTURK",
        study_id="browser-mturk", random_seed=7,
    )["study_id"]
    head = Store(server.data_dir).head()
    w = worker_factory("preview")
    w.open_task_link(f"{server.base}/s/{sid}?assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=HIT-PREVIEW")
    assert w.phase() == "instructions"
    banner = w.page.locator("#banner")
    assert banner.is_visible()
    assert "Preview" in banner.inner_text() and "Nothing you do here is saved" in banner.inner_text()
    start = w.page.locator("#start-tasks")
    assert start.is_disabled() and "Accept the HIT" in start.inner_text()
    w.page.wait_for_timeout(800)  # the seed's animation runs in the preview too
    w.shot("mturk-preview")
    start.click(force=True)  # a disabled button: nothing happens
    w.page.wait_for_timeout(300)
    assert w.phase() == "instructions"
    assert w.posts == [], "a preview sends nothing"
    assert Store(server.data_dir).head() == head, "a preview records nothing"
    assert not w.errors, w.errors


def test_markers_show_reachability_the_selected_step_has_rings_a_percent_is_stored(server, worker_factory):
    sid = server.publish(
        name="browser percent", platform="link", tasks_per_action=1, completion_code="PBD-PCT",
        study_id="browser-percent", confidence_scale="percent", random_seed=7,
    )["study_id"]
    w = worker_factory("percent")
    w.open_task_link(f"{server.base}/s/{sid}?worker=e2e-worker-3")
    w.start_tasks()

    # ---- markers: grey with the engine's reason exactly where the server says unreachable
    task = w.page.evaluate("() => window.__pbd.task()")
    reach = {r["step_id"]: r for r in task["reachability"]}
    markers = w.page.evaluate("() => window.__pbd.markers()")
    assert {m["step_id"] for m in markers} == set(reach)
    grey = [m for m in markers if not reach[m["step_id"]]["reachable"]]
    assert grey, "the query scenario has unreachable poses"
    for m in markers:
        r = reach[m["step_id"]]
        assert m["reachable"] == r["reachable"]
        if r["reachable"]:
            assert m["colour"] != GREY_UNREACHABLE and m["tag"] is None
        else:
            assert m["colour"] == GREY_UNREACHABLE, m
            assert m["tag"] == short_reason(r["reason"]), (m, r["reason"])
    w.shot("markers-reasons")

    # ---- the rings: the selected grey step carries the x / y / z rotation rings, on screen
    # (dragging one with the mouse: test_dragging_a_ring_rotates_the_pose_and_the_server_stores_it)
    key = grey[0]["key"]
    w.select_step(key)
    rings = {a: w.page.evaluate("([a]) => window.__pbd.gizmoHandleScreen(a, 'rotate')", [a]) for a in "xyz"}
    for a, h in rings.items():
        assert h and 0 <= h["x"] <= 1280 and 0 <= h["y"] <= 800, f"ring {a} off screen: {h}"
    w.shot("rings")

    # ---- the percent scale: a slider, and the percent as the FixSubmitted's confidence
    slider = w.page.locator('input[name="confidence"][type="range"]')
    assert slider.count() == 1 and w.page.locator('input[name="confidence"][type="radio"]').count() == 0
    assert w.page.locator("#submit").is_disabled(), "no confidence given yet"
    slider.focus()
    slider.press("End")
    slider.press("ArrowLeft")
    slider.press("ArrowLeft")  # 100 - 2 steps of 5
    assert w.page.inner_text(".percent-value") == "90%"
    w.shot("percent-confidence")
    tid = w.current_task_id()
    w.page.click("#submit")
    w.page.wait_for_function(
        "t => window.__pbd.task()?.task_id !== t || document.body.dataset.phase !== 'tasks'", arg=tid
    )
    from pipelines.store import Store

    (submit,) = [p for p in w.posts if p["url"].endswith("/submit")]
    evs = [e.event for e in Store(server.data_dir).read(event_type="FixSubmitted")
           if e.event_id == f"web:c:{cid_of(submit)}:0"]
    assert len(evs) == 1 and evs[0].task_id == tid
    assert evs[0].confidence == 90.0 and evs[0].confidence_scale == "percent"
    assert not w.errors, w.errors


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product of [x, y, z, w] quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def test_dragging_a_ring_rotates_the_pose_and_the_server_stores_it(server, study, worker_factory):
    """Real mouse events on the z ring, then the x ring: the pose turns about that base axis by
    about the dragged angle, its position stays, and the StepMoved in the log holds the turned
    quaternion (in the step's frame, as the answer's pose_in_frame says)."""
    from pbd_model import geometry
    from pipelines.store import Store

    w = worker_factory("ring")
    w.open_task_link(f"{server.base}/s/{study['study_id']}?worker=e2e-worker-ring")
    w.start_tasks()
    key = w.unreachable_steps()[0]
    w.select_step(key)
    step_id = w.page.evaluate("() => window.__pbd.selectedStep().step_id")
    for axis, angle in (("z", 0.6), ("x", -0.5)):
        before = np.array(w.selected_pose())
        n_posts = len(w.posts)
        w.drag_gizmo_ring(axis, angle)
        after = np.array(w.selected_pose())
        w.shot(f"ring-{axis}")
        # the turn: after = R(axis, angle) * before, about the base frame's axis (world space)
        rel = quat_mul(after[3:], before[3:] * np.array([-1, -1, -1, 1]))
        rel *= np.sign(rel[3]) or 1.0
        turned = 2 * np.arctan2(np.linalg.norm(rel[:3]), rel[3])
        about = rel[:3] / max(np.linalg.norm(rel[:3]), 1e-12)
        k = "xyz".index(axis)
        assert turned > 0.1, f"the {axis} ring drag did not rotate the pose ({before} -> {after})"
        assert abs(about[k]) > 0.99 and np.sign(about[k]) == np.sign(angle), (axis, about)
        assert abs(turned - abs(angle)) < 0.5 * abs(angle), f"turned {turned:.3f} rad for {angle}"
        # the tool point stays where it was; the end-effector origin swings about it
        tool = w.page.evaluate("() => window.__pbd.app.page.markers.gripper.toolOffset")
        tips = [p[:3] + tool * geometry.quat_to_matrix(p[3:])[:, 0] for p in (before, after)]
        assert np.allclose(tips[0], tips[1], atol=1e-5)
        edits = [p for p in w.posts[n_posts:] if p["url"].endswith("/edits")]
        assert edits and edits[-1]["body"]["final"] and edits[-1]["body"]["step_id"] == step_id
        # the page shows the answer (rounded to 1e-6) of what it sent
        assert np.allclose(edits[-1]["body"]["pose_base"], after, atol=2e-6), "the page sent what it shows"

        # the server's answer and the log: the turned quaternion, in the step's frame
        task = w.page.evaluate("() => window.__pbd.task()")
        (step,) = [s for s in task["demo"]["steps"] if s["step_id"] == step_id]
        assert np.allclose(step["pose_base"], after, atol=2e-6)
        (last,) = [e.event for e in Store(server.data_dir).read(event_type="StepMoved")
                   if e.event_id == f"web:c:{cid_of(edits[-1])}:0"]
        local = np.array([last.x, last.y, last.z, last.qx, last.qy, last.qz, last.qw])
        assert np.allclose(local, step["pose_in_frame"], atol=2e-6)
        stored = local
        if step["frame"]["kind"] == "landmark":
            lm_id = step["frame"]["landmark_id"]
            (lm,) = [x for x in task["scene"]["landmarks"] if x["landmark_id"] == lm_id]
            stored = geometry.compose(np.array(lm["pose_base"]), local)
        assert step["frame"]["kind"] in ("base", "landmark"), "the 2014 seeds: base or landmark frames"
        assert np.allclose(geometry.to_matrix(stored), geometry.to_matrix(after), atol=2e-5), \
            "the log holds the turned pose"
    assert not w.errors, w.errors
