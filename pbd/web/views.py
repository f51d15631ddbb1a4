"""The JSON the worker API answers (SCENE, DEMO, TASK, SESSION of `pbd/web/API.md`), built from
the read models; the reachability of a task's steps comes from `reach.StepChecker`."""

from __future__ import annotations

from typing import Any

import numpy as np

from pbd.web.state import CONFIDENCE, SessionRt, TaskRt, WebState
from pbd_model.action import Demonstration, FrameKind, Scenario
from robots import PR2_TORSO_LIFT_M
from robots.scenes import TABLE_2014_HEIGHT_M, TABLE_2014_X_M, TABLE_2014_Y_M

__all__ = ["completion", "instructions", "scene", "session", "task"]

_ROUND = 6


def _r(a: np.ndarray) -> list[float]:
    return [round(float(v), _ROUND) for v in a]


def scene(landmarks, labels: dict[str, str] | None = None) -> dict[str, Any]:
    lms = []
    for i, lm in enumerate(landmarks):
        lms.append(
            {
                "landmark_id": lm.id,
                "label": (labels or {}).get(lm.id, f"thing{i}"),
                "dims": _r(lm.dims),
                "pose_base": _r(
                    lm.pose.as_array()
                    if hasattr(lm.pose, "as_array")
                    else np.concatenate([lm.pose.position, lm.pose.quaternion])
                ),
            }
        )
    return {
        "robot": "pr2",
        "urdf": "/robot/pr2/robot.urdf",
        "joints": {"torso_lift_joint": PR2_TORSO_LIFT_M},
        "table": {"x": list(TABLE_2014_X_M), "y": list(TABLE_2014_Y_M), "height": TABLE_2014_HEIGHT_M},
        "landmarks": lms,
    }


def demo(
    d: Demonstration,
    scenario: Scenario | None,
    demo_id: str,
    version: int,
    resolved: np.ndarray | None = None,
    cache: dict[str, tuple] | None = None,
) -> dict[str, Any]:
    """DEMO; `cache` (a task's, step id -> (step, base pose bytes, index, record)) keeps each
    step's record while the step object (the fold keeps unmoved steps' objects) and its
    base-frame pose stay the same, so an edit rebuilds only the records of the steps it moved."""
    if resolved is None:
        resolved = d.resolve(scenario) if scenario is not None else d.resolve(d.recorded_scenario())
    steps = []
    arm_index: dict[str, int] = {}
    for i, s in enumerate(d.all_steps):
        k = arm_index.get(s.arm.value, 0)
        arm_index[s.arm.value] = k + 1
        if cache is not None:
            key = resolved[i].tobytes()
            hit = cache.get(s.id)
            if hit is not None and hit[0] is s and hit[1] == key and hit[2] == k:
                steps.append(hit[3])
                continue
        kind = s.frame.kind
        frame = {"kind": "base", "landmark_id": None, "step_id": None}
        if kind is FrameKind.LANDMARK:
            frame = {"kind": "landmark", "landmark_id": s.frame.target, "step_id": None}
        elif kind is FrameKind.STEP:
            frame = {
                "kind": "previous"
                if (p := d.predecessor(s.id)) is not None and p.id == s.frame.target
                else "step",
                "landmark_id": None,
                "step_id": s.frame.target,
            }
        record = {
            "step_id": s.id,
            "arm": s.arm.value,
            "index": k,
            "frame": frame,
            "pose_base": _r(resolved[i]),
            "pose_in_frame": _r(s.pose_array()),
            "gripper": s.gripper.value,
        }
        if cache is not None:
            cache[s.id] = (s, resolved[i].tobytes(), k, record)
        steps.append(record)
    return {"demo_id": demo_id, "version": version, "steps": steps}


def reachability(
    state: WebState,
    d: Demonstration,
    scenario: Scenario,
    resolved: np.ndarray | None = None,
    cache: dict[str, tuple] | None = None,
) -> list[dict[str, Any]]:
    """Every step's reachability record; `cache` (a task's, step id -> (answer, record)) keeps
    a step's record while the checker answers with the same (cached) `StepReach` object."""
    if resolved is None:
        resolved = d.resolve(scenario)
    steps = d.all_steps
    answers = state.checker.check([s.arm.value for s in steps], resolved, [s.joints for s in steps])
    out = []
    for s, a in zip(steps, answers, strict=True):
        hit = cache.get(s.id) if cache is not None else None
        if hit is not None and hit[0] is a:
            out.append(hit[1])
            continue
        record = {
            "step_id": s.id,
            "reachable": a.reachable,
            "joints": None if a.joints is None else [round(v, _ROUND) for v in a.joints],
            "reason": a.reason,
        }
        if cache is not None:
            cache[s.id] = (a, record)
        out.append(record)
    return out


def task(state: WebState, t: TaskRt) -> dict[str, Any]:
    """TASK. The parts that an edit does not change are built once per task and reused (the
    scene; each step's DEMO and reachability record while the step, its base-frame pose and
    the checker's answer stay the same objects): the answers are the same, built anew or not."""
    d, version, status, can_undo, can_redo = _snapshot(state, t)
    resolved = d.resolve(t.scenario)
    c = t.view_cache
    reach = reachability(state, d, t.scenario, resolved, c.setdefault("reach", {}))
    t.unreachable = sum(1 for r in reach if not r["reachable"])
    sc = c.get("scene")
    if sc is None:
        sc = c["scene"] = scene(t.landmarks, {lid: lid for lid in (lm.id for lm in t.landmarks)})
    return {
        "task_id": t.task_id,
        "action": t.action,
        "index": t.index,
        "status": status,
        "version": version,
        "scene": sc,
        "demo": demo(d, t.scenario, t.fix_id, version, resolved, c.setdefault("demo", {})),
        "reachability": reach,
        "unreachable": t.unreachable,
        "can_undo": can_undo,
        "can_redo": can_redo,
    }


def _snapshot(state: WebState, t: TaskRt) -> tuple[Demonstration, int, str, bool, bool]:
    """A consistent (demonstration, version, ...) of a task without waiting for a write's fsync:
    read twice and compare the version; under the lock only if a write applied in between."""
    for _ in range(3):
        v = t.version
        d = state.demo_of(t)
        out = (d, v, t.status, bool(t.undo), bool(t.redo))
        if t.version == v and t._demo is d:
            return out
    with state.lock:
        return state.demo_of(t), t.version, t.status, bool(t.undo), bool(t.redo)


def _unreachable(state: WebState, t: TaskRt) -> int:
    if t.unreachable is None:
        d = _snapshot(state, t)[0]
        t.unreachable = sum(1 for r in reachability(state, d, t.scenario) if not r["reachable"])
    return t.unreachable


def completion(state: WebState, s: SessionRt) -> dict[str, Any] | None:
    if s.phase != "done":
        return None
    st = state.studies[s.study_id]
    code = st.completion_code
    if s.platform == "prolific":
        return {
            "code": code,
            "kind": "prolific",
            "url": f"https://app.prolific.com/submissions/complete?cc={code}",
        }
    if s.platform == "mturk":
        return {
            "code": code,
            "kind": "mturk",
            "url": f"{s.turk_submit_to}/mturk/externalSubmit",
            "fields": {"assignmentId": s.assignment_id, "completion_code": code},
        }
    return {"code": code, "kind": "link"}


def session(state: WebState, s: SessionRt) -> dict[str, Any]:
    st = state.studies[s.study_id]
    tasks = state.preview_tasks if s.preview else state.tasks
    phase = s.phase
    if phase == "tasks" and not s.preview and state.tasks_done(s):
        phase = "questionnaire"
    return {
        "study_id": s.study_id,
        "worker_id": s.worker_id,
        "platform": s.platform,
        "preview": s.preview,
        "phase": phase,
        "confidence": CONFIDENCE[st.confidence_scale],
        "tasks": [
            {
                "task_id": t.task_id,
                "action": t.action,
                "index": t.index,
                "status": t.status,
                "unreachable": _unreachable(state, t),
            }
            for t in (tasks[tid] for tid in s.task_ids)
        ],
        "completion": completion(state, s),
    }


def instructions(state: WebState, s: SessionRt) -> dict[str, Any]:
    st = state.studies[s.study_id]
    out = []
    for a, seed_id in enumerate(st.seed_ids, start=1):
        seed = state.proj.demonstration(seed_id)
        meta = state.proj.demonstrations[seed_id]
        lms = seed.landmarks
        out.append(
            {
                "action": a,
                "description": _describe(a, len(seed.all_steps)),
                "action_id": meta.action_id,
                "scene": scene(lms, {lm.id: lm.id for lm in lms}),
                "demo": demo(seed, None, seed_id, meta.last_seq),
            }
        )
    return {"actions": out}


_NAMES = {
    1: "pick up an object and place it",
    2: "pick up a plate while holding it down (constrained)",
    3: "pick up two objects and drop them into a box",
}


def _describe(action: int, n_steps: int) -> str:
    what = _NAMES.get(action, "an action")
    return (
        f"Action {action}: the robot was shown how to {what} ({n_steps} poses). In each task the objects "
        "are somewhere else and some poses are out of the robot's reach (grey): move them until every "
        "pose is reachable and the robot would still do the action."
    )
