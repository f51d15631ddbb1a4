"""Entering a study through a platform link: new or resumed sessions, tokens, MTurk previews."""

from __future__ import annotations

import json
import secrets
from collections.abc import Mapping
from typing import Any, Literal, overload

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


class Entry(StateFields):
    """Mixed into `pbd.web.state.WebState` (uses its read models, lock and `_append`)."""

    # ------------------------------------------------------------------ entering a study

    def study(self, study_id: str) -> StudyRt:
        st = self.studies.get(study_id)
        if st is None:
            raise ApiError(404, "study_id", study_id, "no such published study")
        return st

    def enter(self, study_id: str, params: Mapping[str, str]) -> tuple[str, SessionRt]:
        """A worker follows the study link: a new or resumed session and a fresh token."""
        st = self.study(study_id)
        platform, pid, extra = self._platform_of(st, params)
        token = new_token()
        if extra.get("preview"):
            return token, self._preview(st, token, extra)
        with self.lock:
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
            n = self.versions.get(session_id, 0)
            items: list = []
            if session_id not in self.sessions:
                items.append(
                    (
                        WorkerSessionStarted(session_id=session_id, worker_id=worker_id, study_id=study_id),
                        f"web:s:{session_id}:started",
                        *who,
                        None,
                    )
                )
                items.append((entered, f"web:s:{session_id}:entered:0", *who, None))
                rng = np.random.default_rng(secrets.randbits(64))
                for a, learner in enumerate(st.learners, start=1):
                    for k, q in enumerate(learner.choose(st.tasks_per_action, rng), start=1):
                        items += self._task_events(st, worker_id, a, k, learner, q)
                self._append(items, {session_id: 0})
            else:
                self._append(
                    [(entered, f"web:s:{session_id}:entered:{n}:{secrets.token_hex(4)}", *who, None)]
                )
            self.tokens[token_hash(token)] = session_id
            return token, self.sessions[session_id]

    def _task_events(
        self, st: StudyRt, worker_id: str, action: int, k: int, learner: ActionLearner, q: int
    ) -> list:
        c = learner.candidate(q)
        task_id = f"t-{secrets.token_hex(12)}"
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
