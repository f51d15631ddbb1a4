"""Entering a study through a platform link: new or resumed sessions, tokens, MTurk previews."""

from __future__ import annotations

import contextlib
import json
import secrets
from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np

from pbd.web.errors import ApiError
from pbd.web.learner import ActionLearner
from pbd.web.model import (
    _SYSTEM,
    ID_RE,
    MAX_PREVIEWS,
    MTURK_HOSTS,
    PREVIEW_ASSIGNMENT,
    SessionRt,
    StudyRt,
    TaskRt,
    landmark_poses,
    new_token,
    token_hash,
)
from pbd.web.shared import StateFields
from pbd_model.action import Scenario
from pbd_model.events import (
    ActorKind,
    Platform,
    Purpose,
    ScenarioSampled,
    TaskAssigned,
    WebSessionEntered,
    WorkerSessionStarted,
)
from pbd_model.projection import landmark_of

__all__ = ["Entry"]


_ENTRY_ATTEMPTS = 5  # an entry's rounds: a racing first entry, a session made by another server


class Entry(StateFields):
    """Mixed into `pbd.web.state.WebState` (uses its read models, lock, `_submit` / `_settle`)."""

    # (`pbd.web.state._Write`s: named here without importing the module that imports this one)
    _entering: dict[str, Any]  # session id -> its first entry's append, queued, not yet applied
    _writes: deque[Any]

    if TYPE_CHECKING:

        def _drain(self) -> None: ...

    # ------------------------------------------------------------------ entering a study

    def study(self, study_id: str) -> StudyRt:
        st = self.studies.get(study_id)
        if st is None:
            raise ApiError(404, "study_id", study_id, "no such published study")
        return st

    def enter(self, study_id: str, params: Mapping[str, str]) -> tuple[str, SessionRt]:
        """A worker follows the study link: a new or resumed session and a fresh token.

        The state lock is held only to queue the append (its order is the log's), never through
        the learner's choice nor the store's commit: a wave of entrants commits together, and the
        edits arriving meanwhile queue beside them instead of waiting for each entrant's fsyncs.
        A new session's tasks are chosen before the lock, their candidates held by the learners
        (`ActionLearner.choose(..., hold=...)`: two entrants racing get distinct candidates while
        unasked ones remain) and released if the append fails. A second entry of the same worker
        racing the first waits for the first's append, then resumes (one session, never a
        duplicate); so does an entry whose new session another server appended first (the
        session stream's expected version 0 fails: the log is folded and the entry resumes)."""
        st = self.study(study_id)
        platform, pid, extra = self._platform_of(st, params)
        token = new_token()
        if extra.get("preview"):
            return token, self._preview(st, token, extra)
        worker_id = f"{study_id}/{platform}/{pid}"
        session_id = f"{worker_id}/session"
        who = (ActorKind.CROWD_WORKER, worker_id)
        entered = WebSessionEntered(
            session_id=session_id,
            token_sha256=token_hash(token),
            platform=platform,
            platform_worker_id=pid,
            platform_study_id=extra.get("study"),
            platform_session_id=extra.get("session"),
            turk_submit_to=extra.get("turk_submit_to"),
        )
        for attempt in range(_ENTRY_ATTEMPTS):
            # a new session's tasks, chosen without the state lock (the learners' own locks)
            tasks = None
            if session_id not in self.sessions and session_id not in self._entering:
                tasks = self._new_tasks(st, worker_id)
            held = [(learner, task_id) for learner, task_id, _ in tasks or ()]
            held_now: list[tuple[ActionLearner, str]] = []  # the holds of the append queued
            with self.lock:
                racing = self._entering.get(session_id)
                if racing is not None and racing.pending.done():
                    self._drain()  # the racing entry is durable (or failed): applied now
                    racing = None if racing not in self._writes else racing
                w: Any = None  # the queued append
                new = racing is None and session_id not in self.sessions
                if racing is None:
                    if new and tasks is not None:
                        items: list = [
                            (
                                WorkerSessionStarted(
                                    session_id=session_id, worker_id=worker_id, study_id=study_id
                                ),
                                f"web:s:{session_id}:started",
                                *who,
                                None,
                            ),
                            # (a fresh id: the session stream always gets a new event, so its
                            # expected version 0 is checked even if "started" is a duplicate)
                            (entered, f"web:s:{session_id}:entered:0:{secrets.token_hex(4)}", *who, None),
                        ]
                        for *_, events in tasks:
                            items += events
                        w = self._submit(items, {session_id: 0})
                        self._entering[session_id] = w
                        held_now, held = held, []
                    elif not new:
                        n = self.versions.get(session_id, 0)
                        w = self._submit(
                            [(entered, f"web:s:{session_id}:entered:{n}:{secrets.token_hex(4)}", *who, None)]
                        )
            for learner, task_id in held:  # chosen for an entry that turned out a resume
                learner.release(task_id)
            if racing is not None:  # the same worker's first entry is in flight: wait, resume
                with contextlib.suppress(BaseException):  # its own request answers its error
                    racing.pending.result()
                with self.lock:
                    self._drain()
                continue
            if w is None:  # the session appeared (or vanished) while its tasks were chosen
                continue
            try:
                self._settle(w)
            except BaseException as err:
                for learner, task_id in held_now:  # (a resume holds nothing)
                    learner.release(task_id)
                conflict = isinstance(err, ApiError) and err.status == 409
                if new and conflict and attempt + 1 < _ENTRY_ATTEMPTS:
                    self.catch_up()  # another server made this session first: resume it
                    continue
                raise
            finally:
                if new:
                    with self.lock:
                        if self._entering.get(session_id) is w:
                            del self._entering[session_id]
            with self.lock:
                self.tokens[token_hash(token)] = session_id
                return token, self.sessions[session_id]
        raise ApiError(
            503, "study_id", study_id, "the session could not be entered now (a racing entry): retry"
        )

    def _new_tasks(self, st: StudyRt, worker_id: str) -> list[tuple[ActionLearner, str, list]]:
        """A new session's tasks: (learner, task id, its events) per task, `tasks_per_action`
        per action, their candidates held by the learners until the events are applied."""
        rng = np.random.default_rng(secrets.randbits(64))
        out: list[tuple[ActionLearner, str, list]] = []
        held: list[tuple[ActionLearner, str]] = []
        try:
            for a, learner in enumerate(st.learners, start=1):
                task_ids = [f"t-{secrets.token_hex(12)}" for _ in range(st.tasks_per_action)]
                picks = learner.choose(len(task_ids), rng, hold=task_ids)
                held += [(learner, task_id) for task_id in task_ids]
                for k, (task_id, q) in enumerate(zip(task_ids, picks, strict=True), start=1):
                    events = self._task_events(st, worker_id, a, k, learner, q, task_id)
                    out.append((learner, task_id, events))
        except BaseException:
            for learner, task_id in held:
                learner.release(task_id)
            raise
        return out

    def _task_events(
        self, st: StudyRt, worker_id: str, action: int, k: int, learner: ActionLearner, q: int, task_id: str
    ) -> list:
        c = learner.candidate(q)
        scenario_id = f"{st.study_id}/action{action}/query/{task_id}"
        sc = ScenarioSampled(
            scenario_id=scenario_id,
            action_id=self.proj.demonstrations[st.seed_ids[action - 1]].action_id,
            purpose=Purpose.QUERY,
            landmarks=landmark_poses(learner.arrays.landmark_ids, learner.dims, c.landmark_poses),
            sampler="uniform-table+incremental",
            sampler_settings_json=json.dumps({**learner.settings.as_record(), "candidate": q}),
            seed=learner.settings.random_seed,
            seed_demo_id=st.seed_ids[action - 1],
            difficulty=c.difficulty,
            unreachable_step_ids=c.unreachable_step_ids,
            study_id=st.study_id,
        )
        ta = TaskAssigned(
            task_id=task_id,
            scenario_id=scenario_id,
            worker_id=worker_id,
            demo_id=st.seed_ids[action - 1],
            study_id=st.study_id,
        )
        return [(sc, f"web:s:{scenario_id}", *_SYSTEM, None), (ta, f"web:s:{task_id}", *_SYSTEM, None)]

    def _platform_of(self, st: StudyRt, p: Mapping[str, str]) -> tuple[Platform, str, dict[str, Any]]:
        @overload
        def ident(name: str) -> str: ...
        @overload
        def ident(name: str, required: Literal[False]) -> str | None: ...
        def ident(name: str, required: bool = True) -> str | None:
            v = p.get(name)
            if v is None or v == "":
                if required:
                    raise ApiError(400, name, v, f"required by a {st.platform} study link")
                return None
            if not ID_RE.match(v):
                raise ApiError(400, name, v, "must be 1-64 letters, digits, '_', '-' or '.'")
            return v

        if st.platform == "prolific":
            pid = ident("PROLIFIC_PID")
            return "prolific", pid, {"study": ident("STUDY_ID", False), "session": ident("SESSION_ID", False)}
        if st.platform == "mturk":
            assignment = p.get("assignmentId")
            if assignment == PREVIEW_ASSIGNMENT:
                return "mturk", "preview", {"preview": True, "study": ident("hitId", False)}
            a = ident("assignmentId")
            submit = p.get("turkSubmitTo", "")
            if submit.rstrip("/") not in MTURK_HOSTS:
                raise ApiError(400, "turkSubmitTo", submit, f"must be one of {', '.join(MTURK_HOSTS)}")
            return (
                "mturk",
                ident("workerId"),
                {"study": ident("hitId", False), "session": a, "turk_submit_to": submit.rstrip("/")},
            )
        w = p.get("worker")
        return "link", ident("worker") if w else secrets.token_hex(8), {}

    def _preview(self, st: StudyRt, token: str, extra: Mapping[str, Any]) -> SessionRt:
        """An MTurk preview: the tasks are shown, nothing is recorded."""
        with self.lock:
            s = SessionRt(
                f"preview-{secrets.token_hex(8)}", "preview", st.study_id, "mturk", "preview", preview=True
            )
            rng = np.random.default_rng(secrets.randbits(64))
            for a, learner in enumerate(st.learners, start=1):
                for k, q in enumerate(learner.choose(st.tasks_per_action, rng), start=1):
                    c = learner.candidate(q)
                    tid = f"p-{secrets.token_hex(12)}"
                    lms = tuple(
                        landmark_of(lm)
                        for lm in landmark_poses(learner.arrays.landmark_ids, learner.dims, c.landmark_poses)
                    )
                    t = TaskRt(
                        tid,
                        st.study_id,
                        "preview",
                        a,
                        k,
                        f"{tid}/scenario",
                        Scenario.from_landmarks(f"{tid}/scenario", lms),
                        lms,
                        q,
                        f"{tid}/fix",
                        preview=True,
                    )
                    self.preview_tasks[tid] = t
                    s.task_ids.append(tid)
            self.previews[token_hash(token)] = s
            while len(self.previews) > MAX_PREVIEWS:
                old = self.previews.pop(next(iter(self.previews)))
                for tid in old.task_ids:
                    self.preview_tasks.pop(tid, None)
            return s

    def session_for(self, token: str | None) -> SessionRt | None:
        if not token or len(token) > 200:
            return None
        h = token_hash(token)
        sid = self.tokens.get(h)
        if sid is not None:
            return self.sessions.get(sid)
        return self.previews.get(h)

    def task_for(self, s: SessionRt, task_id: str) -> TaskRt:
        t = (self.preview_tasks if s.preview else self.tasks).get(task_id)
        if t is None or task_id not in s.task_ids:
            raise ApiError(404, "task_id", task_id, "no such task in your session")
        return t
