"""The worker's writes: instructions, task opened, edits (base frame -> step frame), undo / redo,
submit, skip and the questionnaire."""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from typing import Any, Literal

import numpy as np

from pbd.web import questionnaire
from pbd.web.errors import ApiError
from pbd.web.model import (
    CLOCK_WINDOW,
    ID_RE,
    PREVIEW_ASSIGNMENT,
    UUID_RE,
    SessionRt,
    TaskRt,
    pose_body,
    pose_kw,
)
from pbd.web.shared import StateFields
from pbd_model import geometry
from pbd_model.action import Demonstration, FrameKind
from pbd_model.events import (
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    EditReverted,
    FixSubmitted,
    InstructionsViewed,
    QuestionnaireAnswered,
    QuestionnaireTextAnswered,
    StepMoved,
    TaskOpened,
    TaskSkipped,
    WorkerSessionEnded,
)
from pbd_model.events.words import Provider

__all__ = ["WorkerWrites"]


class WorkerWrites(StateFields):
    """Mixed into `pbd.web.state.WebState` (uses its read models, lock, `_submit` and `_settle`)."""

    # ------------------------------------------------------------------ the one way to write

    def _commit_write(
        self,
        s: SessionRt,
        t: TaskRt | None,
        cid: str | None,
        build: Callable[[SessionRt, Any], tuple[list, Mapping[str, int] | None] | None],
        version: int | None = None,
        meanwhile: Callable[[], None] | None = None,
    ) -> None:
        """A worker's write: under the lock, the current session and task objects (`fresh`),
        nothing again for a client event id already applied, the task at the version the page
        saw (else 409 with the current version), `build(s, t)` -> (items, expected stream
        versions) or None (nothing to write), queued for the log; then, without the lock, the
        store's acknowledgement (durable) and the events applied (`_settle`). `meanwhile()` runs
        between the two, without the lock, while the store writes (work the answer will need)."""
        for attempt in (0, 1):
            with self.lock:
                s, t = self.fresh(s, t)
                if cid is not None and cid in self.seen:
                    return
                stale = version is not None and t is not None and version != t.version
                if stale and not attempt and self.behind():
                    w = None  # another server moved the task on: catch up, then check again
                else:
                    if stale:
                        assert t is not None
                        raise ApiError(
                            409,
                            "expected_version",
                            version,
                            f"the task is at version {t.version}: reload it",
                            current_version=t.version,
                        )
                    built = build(s, t)
                    if built is None:
                        return
                    items, expected = built
                    w = self._submit(items, expected)
            if w is not None:
                if meanwhile is not None:
                    meanwhile()
                try:
                    self._settle(w)
                    return
                except ApiError as err:
                    # a stale expectation the server made from its own read models (another
                    # server appended to the task's stream since this one last followed the
                    # log): catch up and build again, once; the client's own stale version
                    # was checked above
                    if attempt or err.status != 409 or err.field != "expected_version":
                        raise
            self.catch_up()

    # ------------------------------------------------------------------ worker writes

    @staticmethod
    def _guard(s: SessionRt) -> None:
        if s.preview:
            raise ApiError(403, "assignmentId", PREVIEW_ASSIGNMENT, "preview: accept the HIT to work on it")

    def _cid(self, body: Mapping[str, Any]) -> str:
        cid = body.get("client_event_id")
        if not isinstance(cid, str) or not UUID_RE.match(cid):
            raise ApiError(400, "client_event_id", cid, "must be a UUID made by the page (reused on retry)")
        return cid.lower().replace("-", "")

    def instructions_viewed(self, s: SessionRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        d = body.get("duration_s")
        if d is not None and (isinstance(d, bool) or not isinstance(d, int | float) or not 0 <= d < 1e6):
            raise ApiError(400, "duration_s", d, "must be a number of seconds >= 0")

        def build(s: SessionRt, _t: None):
            if s.instructions_viewed:
                return None
            viewed = InstructionsViewed(
                session_id=s.session_id, page="instructions", duration_s=None if d is None else float(d)
            )
            return [(viewed, f"web:c:{cid}:0", ActorKind.CROWD_WORKER, s.worker_id, None)], None

        self._commit_write(s, None, cid, build)

    def open_task(self, s: SessionRt, t: TaskRt) -> None:
        """Record that the worker opened the task (once per session)."""
        if s.preview or s.session_id in t.opened_by:
            return

        def build(s: SessionRt, t: TaskRt):
            if s.session_id in t.opened_by:
                return None
            opened = TaskOpened(task_id=t.task_id, session_id=s.session_id)
            eid = f"web:s:{t.task_id}:opened:{s.session_id}"
            return [(opened, eid, ActorKind.CROWD_WORKER, s.worker_id, None)], None

        self._commit_write(s, t, None, build)

    def _writable(self, s: SessionRt, t: TaskRt) -> None:
        self._guard(s)
        if s.phase != "tasks":
            raise ApiError(409, "phase", s.phase, "tasks are answered in the tasks phase")
        if t.status != "open":
            raise ApiError(409, "status", t.status, "this task is already answered")

    def _expected(self, t: TaskRt, body: Mapping[str, Any]) -> int:
        v = body.get("expected_version")
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ApiError(400, "expected_version", v, "must be the task's version (an integer >= 0)")
        return v

    def _worker_clock(self, body: Mapping[str, Any]) -> datetime | None:
        ms = body.get("worker_clock_ms")
        if ms is None:
            return None
        if isinstance(ms, bool) or not isinstance(ms, int | float) or not np.isfinite(ms) or ms < 0:
            raise ApiError(400, "worker_clock_ms", ms, "must be the page's clock, Date.now() [ms]")
        try:
            when = datetime.fromtimestamp(ms / 1000.0, UTC)
        except (OverflowError, OSError, ValueError):
            return None
        return when if abs(when - self.clock()) <= CLOCK_WINDOW else None

    def _start_items(self, t: TaskRt, s: SessionRt, cid: str) -> list:
        if t.version > 0:
            return []
        seed_id = self.studies[t.study_id].seed_ids[t.action - 1]
        st = self.proj.demonstrations[seed_id]
        return [
            (
                DemonstrationStarted(
                    demo_id=t.fix_id,
                    action_id=st.action_id,
                    robot=st.robot,
                    provider=Provider.CROWD_WORKER,
                    parent_demo_id=seed_id,
                    task_id=t.task_id,
                    study_id=t.study_id,
                ),
                f"web:c:{cid}:start",
                ActorKind.CROWD_WORKER,
                s.worker_id,
                None,
            )
        ]

    def edit(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any]) -> None:
        """Move a step to `pose_base` (base frame): converted into the step's frame, `StepMoved`."""
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        v = self._expected(t, body)
        step_id = body.get("step_id")
        demo = self.demo_of(t)
        if not isinstance(step_id, str) or step_id not in demo.step_ids:
            raise ApiError(400, "step_id", step_id, "no such step in this task's demonstration")
        pose = pose_body(body.get("pose_base"))
        final = body.get("final", True)
        if not isinstance(final, bool):
            raise ApiError(400, "final", final, "must be true (drag end) or false (during a drag)")
        gesture = body.get("gesture_id")
        if gesture is not None and (not isinstance(gesture, str) or not ID_RE.match(gesture)):
            raise ApiError(400, "gesture_id", gesture, "must be 1-64 letters, digits, '_', '-' or '.'")
        when = self._worker_clock(body)
        ahead: list = []  # (task, demonstration, pose in the step's frame) once built

        def build(s: SessionRt, t: TaskRt):
            demo = self.demo_of(t)
            local = self.pose_in_frame(t, demo, step_id, pose)
            ahead[:] = [t, demo, local]
            g = gesture
            if g is None:
                g = t.open_gesture if t.open_gesture and t.undo and t.undo[-1].step_id == step_id else None
                g = g or f"g-{cid[:16]}"
            moved = StepMoved(
                demo_id=t.fix_id, step_id=step_id, **pose_kw(local), gesture_id=f"{t.fix_id}/{g}"
            )
            items = [
                *self._start_items(t, s, cid),
                (moved, f"web:c:{cid}:0", ActorKind.CROWD_WORKER, s.worker_id, when),
            ]
            t.open_gesture = None if final else g  # a hint for the next edit's gesture only
            return items, {t.fix_id: t.version}

        self._commit_write(s, t, cid, build, version=v, meanwhile=lambda: self._reach_ahead(step_id, ahead))

    def _reach_ahead(self, step_id: str, ahead: list) -> None:
        """Between queueing the edit's append and waiting for it: the reachability its answer will
        show (the fix with the step moved, in the task's scenario) into the checker's cache (the
        answer's `views.task` then finds every pose cached). Under concurrent edits another
        request leads the store's group commit, ours in it, so the engine's work overlaps that
        commit's writes and fsyncs instead of following them; alone, it comes before the commit
        instead of after (the same total). Only a cache warm-up: a failure here is the answer's
        to report (`views.task` asks the engine again), never the write's."""
        if not ahead:  # nothing built (an error answered, or a retry)
            return
        t, demo, local = ahead
        try:
            step = demo.step(step_id)
            new = step.with_pose(local)
            d = demo.with_steps(
                {
                    a: tuple(new if x.id == step_id else x for x in steps) if a == step.arm else steps
                    for a, steps in demo.steps.items()
                }
            )
            steps = d.all_steps
            self.checker.check([x.arm.value for x in steps], d.resolve(t.scenario), [x.joints for x in steps])
        except Exception:  # (see above: the answer's views.task asks again)
            logging.getLogger("pbd.web").debug("reachability ahead of %s failed", step_id, exc_info=True)

    def pose_in_frame(
        self, t: TaskRt, demo: Demonstration, step_id: str, pose_base: np.ndarray
    ) -> np.ndarray:
        """T_frame_step from T_base_step for a step of `demo` in the task's scenario."""
        step = demo.step(step_id)
        if step.frame.kind is FrameKind.BASE:
            return pose_base
        if step.frame.kind is FrameKind.LANDMARK:
            T_base_frame = t.scenario.pose_arrays()[step.frame.target]
        else:
            resolved = demo.resolve(t.scenario)
            T_base_frame = resolved[demo.index_of(step.frame.target)]
        out = geometry.relative(T_base_frame, pose_base)
        out[3:] /= np.linalg.norm(out[3:])
        return out

    def revert(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any], kind: Literal["undo", "redo"]) -> None:
        """Undo or redo the last gesture: a `StepMoved` back (or again) plus an `EditReverted`."""
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        v = self._expected(t, body)

        def build(s: SessionRt, t: TaskRt):
            stack = t.undo if kind == "undo" else t.redo
            if not stack:
                raise ApiError(409, kind, None, f"nothing to {kind}")
            g = stack[-1]
            pose = g.before if kind == "undo" else g.after
            gid = f"{t.fix_id}/{kind}-{cid[:16]}"
            who = (ActorKind.CROWD_WORKER, s.worker_id)
            reverted = EditReverted(
                demo_id=t.fix_id, gesture_id=gid, reverted_gesture_id=g.gesture_id, kind=kind
            )
            moved = StepMoved(demo_id=t.fix_id, step_id=g.step_id, **pose_kw(pose), gesture_id=gid)
            items = [(reverted, f"web:c:{cid}:0", *who, None), (moved, f"web:c:{cid}:1", *who, None)]
            return items, {t.fix_id: t.version}

        self._commit_write(s, t, cid, build, version=v)

    def submit(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        st = self.studies[t.study_id]
        c = body.get("confidence")
        # a number (not a bool); NaN otherwise, which neither rule accepts (nor +-inf)
        value = math.nan
        if isinstance(c, int | float) and not isinstance(c, bool):
            with contextlib.suppress(OverflowError):  # an integer beyond float range
                value = float(c)
        if st.confidence_scale == "ordinal":
            ok = value.is_integer() and int(value) in (0, 1, 2)
            rule = "must be 2 (succeed), 1 (maybe) or 0 (fail)"
        else:
            ok = 0 <= value <= 100
            rule = "must be a percent within 0..100"
        if not ok:
            raise ApiError(400, "confidence", c, rule)

        def build(s: SessionRt, t: TaskRt):
            who = (ActorKind.CROWD_WORKER, s.worker_id)
            fix = FixSubmitted(
                task_id=t.task_id, demo_id=t.fix_id, confidence=value, confidence_scale=st.confidence_scale
            )
            items = self._start_items(t, s, cid)
            items.append((DemonstrationCompleted(demo_id=t.fix_id), f"web:c:{cid}:done", *who, None))
            items.append((fix, f"web:c:{cid}:0", *who, None))
            return items, {t.fix_id: t.version}

        self._commit_write(s, t, cid, build)

    def skip(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        reason = body.get("reason", "")
        if not isinstance(reason, str) or len(reason) > 500:
            raise ApiError(400, "reason", reason, "must be a text of at most 500 characters")

        def build(s: SessionRt, t: TaskRt):
            skipped = TaskSkipped(task_id=t.task_id, reason=reason)
            return [(skipped, f"web:c:{cid}:0", ActorKind.CROWD_WORKER, s.worker_id, None)], None

        self._commit_write(s, t, cid, build)

    def fresh(self, s: SessionRt, t: TaskRt | None) -> tuple[SessionRt, Any]:
        """The current objects of a session and task (a reload of the log replaces them)."""
        if s.preview:
            return s, t
        s = self.sessions.get(s.session_id, s)
        if t is not None:
            t = self.tasks.get(t.task_id, t)
        return s, t

    def tasks_done(self, s: SessionRt) -> bool:
        return all(
            (self.preview_tasks if s.preview else self.tasks)[tid].status != "open" for tid in s.task_ids
        )

    def answer_questionnaire(self, s: SessionRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        if s.phase == "done":
            raise ApiError(409, "phase", "done", "the questionnaire is already answered")
        if s.phase != "tasks" or not self.tasks_done(s):
            raise ApiError(409, "phase", s.phase, "answer every task (submit or skip) first")
        answers = body.get("answers")
        if not isinstance(answers, dict):
            raise ApiError(400, "answers", answers, "must be an object of item key -> answer")
        st = self.studies[s.study_id]
        items = {i.key: i for i in questionnaire.items_for(len(st.seed_ids))}
        unknown = sorted(set(answers) - set(items))
        if unknown:
            raise ApiError(400, f"answers.{unknown[0]}", answers[unknown[0]], "unknown item")
        who = (ActorKind.CROWD_WORKER, s.worker_id)
        out: list = []
        for key, item in items.items():
            v = answers.get(key)
            if item.kind == "text":
                if v is None or v == "":
                    continue
                if not isinstance(v, str) or len(v) > questionnaire.FREE_TEXT_MAX_CHARS:
                    raise ApiError(
                        400,
                        f"answers.{key}",
                        v,
                        f"must be a text of at most {questionnaire.FREE_TEXT_MAX_CHARS} characters",
                    )
                out.append(
                    (
                        QuestionnaireTextAnswered(
                            worker_id=s.worker_id,
                            instrument=item.instrument,
                            item=item.item,
                            text=v,
                            study_id=s.study_id,
                        ),
                        f"web:c:{cid}:{key}",
                        *who,
                        None,
                    )
                )
                continue
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not np.isfinite(v)
                or not item.min <= v <= item.max
            ):
                raise ApiError(
                    400, f"answers.{key}", v, f"required: a number within {item.min:g}..{item.max:g}"
                )
            out.append(
                (
                    QuestionnaireAnswered(
                        worker_id=s.worker_id,
                        instrument=item.instrument,
                        item=item.item,
                        value=float(v),
                        scale_min=float(item.min),
                        scale_max=float(item.max),
                        study_id=s.study_id,
                    ),
                    f"web:c:{cid}:{key}",
                    *who,
                    None,
                )
            )
        out.append(
            (WorkerSessionEnded(session_id=s.session_id, reason="completed"), f"web:c:{cid}:end", *who, None)
        )
        self._commit_write(s, None, cid, lambda s, _t: None if s.questionnaire_done else (out, None))
