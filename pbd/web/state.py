"""The web app's read models, folded from the event log, and every write the routes make.

`WebState(store)` folds the log at start (`load`): demonstrations through `pbd_model.projection`
(the one fold: a fix is `project(seed events + the fix's events)`), and the web's own read
models (published studies, sessions and their tokens, tasks, undo / redo stacks, live coverage)
by `_apply`, the same function that applies each event the server appends afterwards, so a
restarted server rebuilds the same state. Every write goes through `Store.append` with the
stream version the page last saw (`expected_version`), under one lock: validate, append, apply.
Event ids are derived from the browser's `client_event_id` (`web:c:<uuid>:<k>`), so a retried
request appends nothing and answers the current state.
"""

from __future__ import annotations

import hashlib
import json
import queue
import re
import secrets
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Final

import numpy as np

from pbd.web import questionnaire
from pbd.web.errors import ApiError
from pbd.web.learner import ActionLearner, default_settings
from pbd.web.reach import StepChecker
from pbd_model import geometry
from pbd_model.action import Demonstration, FrameKind, Scenario
from pbd_model.events import (
    SCHEMA_VERSION,
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    EditReverted,
    Envelope,
    Event,
    EventValidationError,
    FixSubmitted,
    InstructionsViewed,
    LandmarkPose,
    LandmarksObserved,
    QuestionnaireAnswered,
    QuestionnaireTextAnswered,
    RecordedEvent,
    ScenarioSampled,
    StepMoved,
    StepRecorded,
    StudyDefined,
    StudyPublished,
    TaskAssigned,
    TaskOpened,
    TaskSkipped,
    WebSessionEntered,
    WorkerSessionEnded,
    WorkerSessionStarted,
)
from pbd_model.projection import Projection, landmark_of, project

__all__ = [
    "CONFIDENCE",
    "MTURK_HOSTS",
    "PREVIEW_ASSIGNMENT",
    "SessionRt",
    "StudyRt",
    "TaskRt",
    "WebState",
]

PREVIEW_ASSIGNMENT: Final = "ASSIGNMENT_ID_NOT_AVAILABLE"
MTURK_HOSTS: Final = ("https://www.mturk.com", "https://workersandbox.mturk.com")
CONFIDENCE: Final = {
    "ordinal": {
        "scale": "ordinal",
        "choices": [
            {"value": 2, "label": "succeed"},
            {"value": 1, "label": "maybe"},
            {"value": 0, "label": "fail"},
        ],
    },
    "percent": {"scale": "percent", "min": 0, "max": 100},
}
ID_RE: Final = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
UUID_RE: Final = re.compile(
    r"^[0-9a-fA-F]{8}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{12}$"
)
CLOCK_WINDOW: Final = timedelta(days=1)  # a worker clock further from the server's is not used
MAX_PREVIEWS: Final = 2000
_SYSTEM = (ActorKind.SYSTEM, "pbd-serve")


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    """256 random bits, URL-safe."""
    return secrets.token_urlsafe(32)


@dataclass
class Gesture:
    gesture_id: str
    step_id: str
    before: np.ndarray  # pose in the step's frame before the gesture
    after: np.ndarray


@dataclass
class TaskRt:
    """A task of a web study as the server holds it."""

    task_id: str
    study_id: str
    worker_id: str
    action: int  # 1-based in the study
    index: int  # 1-based within the action
    scenario_id: str
    scenario: Scenario
    landmarks: tuple
    candidate: int
    fix_id: str
    status: str = "open"  # open | submitted | skipped
    version: int = 0  # the fix demonstration's stream version
    events: list[RecordedEvent] = field(default_factory=list)
    undo: list[Gesture] = field(default_factory=list)
    redo: list[Gesture] = field(default_factory=list)
    open_gesture: str | None = None
    pending_revert: tuple[str, str, str] | None = None  # (gesture id, reverted gesture, kind)
    opened_by: set[str] = field(default_factory=set)
    unreachable: int | None = None
    preview: bool = False
    _demo: Demonstration | None = None
    _local: dict[str, np.ndarray] | None = None  # step id -> pose in its frame, as edited so far


@dataclass
class SessionRt:
    """A worker's session: who, from which platform, their tasks and where they are."""

    session_id: str
    worker_id: str
    study_id: str
    platform: str
    platform_worker_id: str
    task_ids: list[str] = field(default_factory=list)
    instructions_viewed: bool = False
    questionnaire_done: bool = False
    assignment_id: str | None = None
    turk_submit_to: str | None = None
    preview: bool = False
    started_at: datetime | None = None

    @property
    def phase(self) -> str:
        if self.questionnaire_done:
            return "done"
        if not self.instructions_viewed:
            return "instructions"
        return "tasks"


@dataclass
class StudyRt:
    """A published study: its settings and one learner per action."""

    study_id: str
    name: str
    platform: str
    tasks_per_action: int
    confidence_scale: str
    completion_code: str
    seed_ids: tuple[str, ...]
    learners: list[ActionLearner]
    published_at: datetime
    source_study_id: str | None
    sessions: dict[str, str] = field(default_factory=dict)  # platform worker id -> session id


def _pose_kw(p: np.ndarray) -> dict[str, float]:
    return dict(zip(("x", "y", "z", "qx", "qy", "qz", "qw"), (float(v) for v in p), strict=True))


def _lp(ids: tuple[str, ...], dims: np.ndarray, poses: np.ndarray) -> tuple[LandmarkPose, ...]:
    return tuple(LandmarkPose(lid, *map(float, dims[i]), *map(float, poses[i])) for i, lid in enumerate(ids))


class WebState:
    """Read models and writes of `pbd serve` (module docstring).

    Args:
        store: a `pipelines.store.Store` (or `MemoryStore`).
        checker: step reachability for the task page (default: the PR2 engine with a cache).
        oracle: the batched engine for sampling and coverage (default `robot_oracle()`).
        clock: the server's clock (UTC).
        per_level, max_draws: candidate sampler size per action (smaller in tests).
        background: check submitted fixes against the test scenarios in a thread (else inline).
    """

    def __init__(
        self,
        store,
        *,
        checker: StepChecker | None = None,
        oracle=None,
        clock: Callable[[], datetime] = lambda: datetime.now(UTC),
        per_level: int | None = None,
        max_draws: int | None = None,
        background: bool = True,
    ):
        from pipelines.simulate.oracle import robot_oracle

        self.store = store
        self.checker = checker or StepChecker("pr2")
        self.oracle = oracle or robot_oracle()
        self.clock = clock
        self.per_level = per_level
        self.max_draws = max_draws
        self.lock = threading.RLock()
        self._queue: queue.Queue = queue.Queue()
        self._busy = 0
        self._busy_lock = threading.Condition()
        self._background = background
        self._thread: threading.Thread | None = None
        self._fix_cov: dict[str, np.ndarray] = {}
        self.coverage_seconds: list[float] = []  # submission applied -> coverage and model updated
        self.load()

    # ------------------------------------------------------------------ folding

    def load(self) -> None:
        """(Re)build every read model from the log."""
        with self.lock:
            events = self.store.read()
            self.proj: Projection = project(events)
            self.head = events[-1].seq if events else 0
            self.versions: dict[str, int] = {}
            self.studies: dict[str, StudyRt] = {}
            self.sessions: dict[str, SessionRt] = {}
            self.tokens: dict[str, str] = {}  # token hash -> session id
            self.tasks: dict[str, TaskRt] = {}
            self.fix_task: dict[str, str] = {}  # fix demo id -> task id
            self.seen: set[str] = set()  # client event ids applied
            self.previews: dict[str, SessionRt] = {}
            self.preview_tasks: dict[str, TaskRt] = {}
            self._seed_events: dict[str, list[RecordedEvent]] = {}
            self._query_scenarios: dict[str, ScenarioSampled] = {}
            self._by_stream: dict[str, list[RecordedEvent]] = {}
            keep = self._seed_streams(events)
            for rec in events:
                if rec.stream_id in keep:
                    self._by_stream.setdefault(rec.stream_id, []).append(rec)
                self._apply(rec)

    def _seed_streams(self, events: list[RecordedEvent]) -> set[str]:
        """Streams a published study's fixes fold from: its seeds, their parents and scenes."""
        seeds = {
            s for rec in events if isinstance(rec.event, StudyPublished) for s in rec.event.seed_demo_ids
        }
        out: set[str] = set()
        todo = list(seeds)
        while todo:
            d = todo.pop()
            st = self.proj.demonstrations.get(d)
            if st is None or d in out:
                continue
            out.add(d)
            if st.scene_id:
                out.add(st.scene_id)
            if st.parent_demo_id:
                todo.append(st.parent_demo_id)
        return out

    def _seed_prefix(self, seed_id: str) -> list[RecordedEvent]:
        hit = self._seed_events.get(seed_id)
        if hit is None:
            streams = set()
            todo = [seed_id]
            while todo:
                d = todo.pop()
                st = self.proj.demonstrations.get(d)
                if st is None:
                    continue
                streams.add(d)
                if st.scene_id:
                    streams.add(st.scene_id)
                if st.parent_demo_id:
                    todo.append(st.parent_demo_id)
            hit = sorted((r for s in streams for r in self._by_stream.get(s, ())), key=lambda r: r.seq)
            self._seed_events[seed_id] = hit
        return hit

    def _apply(self, rec: RecordedEvent) -> None:
        """Apply one event of the log to the web read models (at load and after each append)."""
        e = rec.event
        self.versions[rec.stream_id] = rec.stream_version
        self.head = max(self.head, rec.seq)
        if rec.event_id.startswith("web:c:"):
            self.seen.add(rec.event_id.split(":")[2])
        if isinstance(e, StudyPublished):
            self._publish_rt(e, rec)
        elif isinstance(e, WorkerSessionStarted):
            if e.study_id in self.studies:
                st = self.studies[e.study_id]
                self.sessions[e.session_id] = SessionRt(
                    e.session_id, e.worker_id, e.study_id, st.platform, "", started_at=rec.occurred_at
                )
        elif isinstance(e, WebSessionEntered):
            s = self.sessions.get(e.session_id)
            if s is not None:
                s.platform, s.platform_worker_id = e.platform, e.platform_worker_id
                s.assignment_id = e.platform_session_id if e.platform == "mturk" else s.assignment_id
                s.turk_submit_to = e.turk_submit_to or s.turk_submit_to
                self.tokens[e.token_sha256] = e.session_id
                self.studies[s.study_id].sessions[e.platform_worker_id] = e.session_id
        elif isinstance(e, InstructionsViewed):
            if e.session_id in self.sessions:
                self.sessions[e.session_id].instructions_viewed = True
        elif isinstance(e, ScenarioSampled):
            if e.purpose == "query" and e.study_id in self.studies:
                self._query_scenarios[e.scenario_id] = e  # its TaskAssigned follows in the same batch
        elif isinstance(e, TaskAssigned):
            self._assign_rt(e, rec)
        elif isinstance(e, TaskOpened):
            t = self.tasks.get(e.task_id)
            if t is not None and e.session_id:
                t.opened_by.add(e.session_id)
        elif isinstance(e, DemonstrationStarted | DemonstrationCompleted | StepMoved | EditReverted):
            tid = e.task_id if isinstance(e, DemonstrationStarted) else self.fix_task.get(e.demo_id)
            t = self.tasks.get(tid) if tid else None
            if t is not None and e.demo_id == t.fix_id:
                self._demo_event_rt(t, rec)
        elif isinstance(e, FixSubmitted):
            t = self.tasks.get(e.task_id)
            if t is not None:
                t.status = "submitted"
                self._learner(t).task_closed(t.task_id)
                self._enqueue_coverage(t)
        elif isinstance(e, TaskSkipped):
            t = self.tasks.get(e.task_id)
            if t is not None:
                t.status = "skipped"
                self._learner(t).task_closed(t.task_id)
        elif isinstance(e, WorkerSessionEnded):
            if e.session_id in self.sessions:
                self.sessions[e.session_id].questionnaire_done = True

    def _publish_rt(self, e: StudyPublished, rec: RecordedEvent) -> None:
        st = self.proj.studies.get(e.study_id)
        settings = json.loads(e.sampler_settings_json)
        learners = []
        for i, seed_id in enumerate(e.seed_demo_ids):
            seed = self.proj.demonstration(seed_id)
            action_id = self.proj.demonstrations[seed_id].action_id
            tests = [
                s.scenario
                for s in self.proj.scenarios.values()
                if s.purpose == "test" and s.action_id == action_id
            ]
            from pbd_model.active import SamplerSettings

            learners.append(
                ActionLearner(i + 1, seed, tests, SamplerSettings.from_record(settings[seed_id]), self.oracle)
            )
        self.studies[e.study_id] = StudyRt(
            e.study_id,
            st.name if st else e.study_id,
            e.platform,
            e.tasks_per_action,
            e.confidence_scale,
            e.completion_code,
            tuple(e.seed_demo_ids),
            learners,
            rec.occurred_at,
            e.source_study_id,
        )

    def _assign_rt(self, e: TaskAssigned, rec: RecordedEvent) -> None:
        st = self.studies.get(e.study_id or "")
        if st is None:
            return
        sc = self._query_scenarios.pop(e.scenario_id)
        action = st.seed_ids.index(e.demo_id) + 1
        cand = json.loads(sc.sampler_settings_json).get("candidate", -1)
        lms = tuple(landmark_of(lm) for lm in sc.landmarks)
        s = self._session_of_worker(e.worker_id)
        index = 1 + sum(1 for tid in s.task_ids if self.tasks[tid].action == action) if s else 1
        t = TaskRt(
            e.task_id,
            st.study_id,
            e.worker_id,
            action,
            index,
            e.scenario_id,
            Scenario.from_landmarks(e.scenario_id, lms),
            lms,
            int(cand),
            f"{e.task_id}/fix",
        )
        self.tasks[t.task_id] = t
        self.fix_task[t.fix_id] = t.task_id
        if s is not None:
            s.task_ids.append(t.task_id)
        if 0 <= t.candidate < st.learners[action - 1].pool.size:
            st.learners[action - 1].mark_asked(t.task_id, t.candidate)

    def _session_of_worker(self, worker_id: str) -> SessionRt | None:
        s = self.sessions.get(f"{worker_id}/session")
        return s

    def _demo_event_rt(self, t: TaskRt, rec: RecordedEvent) -> None:
        e = rec.event
        t.version = rec.stream_version
        t.events.append(rec)
        t._demo = None
        if isinstance(e, EditReverted):
            t.pending_revert = (e.gesture_id, e.reverted_gesture_id, e.kind)
            return
        if not isinstance(e, StepMoved):
            return
        before = self._local_pose(t, e.step_id, rec.seq)
        after = np.array([e.x, e.y, e.z, e.qx, e.qy, e.qz, e.qw])
        pr = t.pending_revert
        if pr is not None and pr[0] == e.gesture_id:
            t.pending_revert = None
            if pr[2] == "undo" and t.undo and t.undo[-1].gesture_id == pr[1]:
                t.redo.append(t.undo.pop())
            elif pr[2] == "redo" and t.redo and t.redo[-1].gesture_id == pr[1]:
                t.undo.append(t.redo.pop())
            t.open_gesture = None
            self._set_local(t, e.step_id, after)
            return
        last = t.undo[-1] if t.undo else None
        if last is not None and last.gesture_id == e.gesture_id and last.step_id == e.step_id:
            last.after = after
        else:
            t.undo.append(Gesture(e.gesture_id, e.step_id, before, after))
            t.redo.clear()
        self._set_local(t, e.step_id, after)

    def _local_pose(self, t: TaskRt, step_id: str, _seq: int) -> np.ndarray:
        if t._local is None:
            seed = self.seed_of(t)
            t._local = {s.id: np.asarray(s.pose_array(), dtype=np.float64) for s in seed.all_steps}
        return t._local[step_id].copy()

    def _set_local(self, t: TaskRt, step_id: str, pose: np.ndarray) -> None:
        self._local_pose(t, step_id, 0)
        assert t._local is not None
        t._local[step_id] = pose

    def _learner(self, t: TaskRt) -> ActionLearner:
        return self.studies[t.study_id].learners[t.action - 1]

    # ------------------------------------------------------------------ demonstrations

    def seed_of(self, t: TaskRt) -> Demonstration:
        return self.proj.demonstration(self.studies[t.study_id].seed_ids[t.action - 1])

    def demo_of(self, t: TaskRt) -> Demonstration:
        """The fix as edited so far (the seed until the first edit), folded by the projection."""
        if t._demo is None:
            if not t.events:
                t._demo = self.seed_of(t)
            else:
                seed_id = self.studies[t.study_id].seed_ids[t.action - 1]
                t._demo = project([*self._seed_prefix(seed_id), *t.events]).demonstration(t.fix_id)
        return t._demo

    # ------------------------------------------------------------------ appending

    def _append(
        self,
        items: list[tuple[Event, str, ActorKind, str, datetime | None]],
        expected: Mapping[str, int] | None = None,
    ) -> list[RecordedEvent]:
        """Append (event, event id, actor kind, actor id, occurred_at) and apply them; under the lock."""
        from pipelines.store import StreamVersionConflict

        now = self.clock()
        envs = [Envelope(ev, eid, when or now, kind, actor) for ev, eid, kind, actor, when in items]
        try:
            res = self.store.append(envs, expected_version=dict(expected) if expected else None)
        except StreamVersionConflict as err:
            stream, want, cur = err.conflicts[0]
            raise ApiError(
                409, "expected_version", want, f"the task changed (version {cur}): reload it"
            ) from None
        except EventValidationError as err:
            f, v, r = err.problems[0] if err.problems else ("body", None, str(err))
            raise ApiError(400, f, v, r) from None
        if res.duplicates:
            self.load()  # another process appended some of these: fold again from the log
            return []
        out = []
        seq = res.first_seq
        for env in envs:
            version = self.versions.get(env.stream_id, 0) + 1
            rec = RecordedEvent(
                seq,
                env.event_id,
                env.stream_id,
                version,
                env.occurred_at,
                now,
                env.actor_kind,
                env.actor_id,
                SCHEMA_VERSION,
                env.event,
            )
            self._apply(rec)
            out.append(rec)
            seq += 1
        return out

    # ------------------------------------------------------------------ coverage in the background

    def _enqueue_coverage(self, t: TaskRt) -> None:
        if t.fix_id in self._fix_cov:
            self._learner(t).add_coverage(self._fix_cov[t.fix_id])
            return
        item = (t.study_id, t.action, t.fix_id, self.demo_of(t), self.clock())
        if not self._background:
            self._cover(item)
            return
        with self._busy_lock:
            self._busy += 1
        self._queue.put(item)
        if self._thread is None:
            self._thread = threading.Thread(target=self._worker, name="pbd-serve-coverage", daemon=True)
            self._thread.start()

    def _cover(self, item) -> None:
        import time

        study_id, action, fix_id, demo, _when = item
        t0 = time.perf_counter()
        learner = self.studies[study_id].learners[action - 1]
        reach = learner.fix_coverage(demo)
        self._fix_cov[fix_id] = reach
        learner.add_coverage(reach)
        self.coverage_seconds.append(time.perf_counter() - t0)

    def _worker(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._cover(item)
            except Exception:  # a failed check leaves that fix uncounted; the log is unchanged
                import logging

                logging.getLogger("pbd.web").exception("coverage check of %s failed", item[2])
            finally:
                with self._busy_lock:
                    self._busy -= 1
                    self._busy_lock.notify_all()

    def wait_coverage(self, timeout: float = 60.0) -> bool:
        """Wait until every submitted fix is checked against the test scenarios."""
        with self._busy_lock:
            return self._busy_lock.wait_for(lambda: self._busy == 0, timeout)

    def close(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=5)
            self._thread = None

    # ------------------------------------------------------------------ researcher side

    def seeds_available(self) -> list[dict[str, Any]]:
        """Seeds in the log (local-user demonstrations without a parent), with their test counts."""
        out = []
        for d in self.proj.demonstrations.values():
            if d.provider != "local_user" or d.parent_demo_id or d.demonstration is None:
                continue
            tests = sum(
                1 for s in self.proj.scenarios.values() if s.purpose == "test" and s.action_id == d.action_id
            )
            out.append(
                {
                    "demo_id": d.demo_id,
                    "action_id": d.action_id,
                    "study_id": d.study_id,
                    "steps": len(d.demonstration.all_steps),
                    "tests": tests,
                }
            )
        return out

    def publish(self, spec: Mapping[str, Any]) -> str:
        """Publish a study (validated `spec`, see `routes.admin`); returns its id."""
        from pipelines.simulate.seeds import builtin_seeds

        with self.lock:
            study_id = spec.get("study_id") or f"web-{secrets.token_hex(4)}"
            if study_id in self.proj.studies:
                raise ApiError(409, "study_id", study_id, "a study with this id exists")
            now = self.clock()
            items: list = [
                (
                    StudyDefined(
                        study_id=study_id,
                        name=spec["name"],
                        robot="pr2",
                        source="pbd serve (crowd task on the web)",
                        simulated=False,
                        description=spec.get("description", ""),
                    ),
                    f"web:s:{study_id}:defined",
                )
            ]
            seed_ids: list[str] = list(spec.get("seed_demo_ids") or [])
            new_seeds: dict[str, Any] = {}
            if spec.get("builtin"):
                for sd in builtin_seeds():
                    demo_id = f"{study_id}/action{sd.action}/seed"
                    scene = f"{demo_id}/scene"
                    ar = sd.arrays
                    items.append(
                        (
                            LandmarksObserved(
                                scene_id=scene,
                                landmarks=_lp(ar.landmark_ids, sd.landmark_dims, sd.scene_poses),
                                study_id=study_id,
                            ),
                            f"web:s:{scene}",
                        )
                    )
                    items.append(
                        (
                            DemonstrationStarted(
                                demo_id=demo_id,
                                action_id=f"{study_id}/action{sd.action}",
                                robot="pr2",
                                provider="local_user",
                                scene_id=scene,
                                study_id=study_id,
                            ),
                            f"web:s:{demo_id}:started",
                        )
                    )
                    for j, step in enumerate(ar.step_ids):
                        f = ar.frame_landmark[j]
                        jt = sd.joints[j]
                        items.append(
                            (
                                StepRecorded(
                                    demo_id=demo_id,
                                    step_id=step,
                                    arm=ar.arm_names[ar.arm[j]],
                                    frame="landmark" if f >= 0 else "base",
                                    frame_landmark_id=ar.landmark_ids[f] if f >= 0 else None,
                                    **_pose_kw(ar.local[j]),
                                    gripper="closed" if sd.grippers[j] else "open",
                                    joint_angles=tuple(float(v) for v in jt)
                                    if np.isfinite(jt).all()
                                    else None,
                                ),
                                f"web:s:{demo_id}/{step}",
                            )
                        )
                    items.append((DemonstrationCompleted(demo_id=demo_id), f"web:s:{demo_id}:completed"))
                    seed_ids.append(demo_id)
                    new_seeds[demo_id] = sd
            if not seed_ids:
                raise ApiError(400, "seed_demo_ids", [], "choose at least one seed (or the built-in seeds)")
            known = {s["demo_id"]: s for s in self.seeds_available()}
            for sid in seed_ids:
                if sid not in known and sid not in new_seeds:
                    raise ApiError(400, "seed_demo_ids", sid, "no such seed demonstration in the log")
            # test scenarios: those of the seed's action in the log, else drawn now (purpose test)
            settings: dict[str, Any] = {}
            rng_seed = int(spec.get("random_seed", secrets.randbelow(2**31)))
            for k, sid in enumerate(seed_ids):
                s = default_settings(rng_seed + k, **self._pool_size())
                settings[sid] = s.as_record()
                has_tests = sid in known and known[sid]["tests"] > 0
                if not has_tests:
                    items += self._draw_tests(study_id, sid, new_seeds.get(sid), rng_seed + 1000 + k)
            try:
                items.append(
                    (
                        StudyPublished(
                            study_id=study_id,
                            platform=spec["platform"],
                            seed_demo_ids=tuple(seed_ids),
                            tasks_per_action=int(spec["tasks_per_action"]),
                            confidence_scale=spec["confidence_scale"],
                            completion_code=spec["completion_code"],
                            sampler_settings_json=json.dumps(settings),
                            source_study_id=spec.get("source_study_id"),
                        ),
                        f"web:s:{study_id}:published",
                    )
                )
            except EventValidationError as err:
                f, v, r = err.problems[0]
                raise ApiError(400, f, v, r) from None
            envs = [Envelope(ev, eid, now, ActorKind.LOCAL_USER, "researcher") for ev, eid in items]
            try:
                self.store.append(envs)
            except EventValidationError as err:
                f, v, r = err.problems[0] if err.problems else ("body", None, str(err))
                raise ApiError(400, f, v, r) from None
            self.load()
            return study_id

    def _pool_size(self) -> dict[str, int]:
        out = {}
        if self.per_level is not None:
            out["per_level"] = self.per_level
        if self.max_draws is not None:
            out["max_draws"] = self.max_draws
        return out

    def _draw_tests(self, study_id: str, seed_id: str, builtin, rng_seed: int) -> list:
        """Test scenarios for a seed without any: the prior and discard rules, another stream."""
        from pbd_model.crowd import SeedArrays
        from pipelines.simulate.queries import sample_pool

        if builtin is not None:
            arrays, dims, action_id = (
                builtin.arrays,
                builtin.landmark_dims,
                f"{study_id}/action{builtin.action}",
            )
        else:
            seed = self.proj.demonstration(seed_id)
            arrays = SeedArrays.from_demonstration(seed, self.oracle.arm_names)
            dims = np.array([seed.landmark(lid).dims for lid in arrays.landmark_ids]).reshape(-1, 3)
            action_id = self.proj.demonstrations[seed_id].action_id
        per = max(2, (self.per_level or 40) // 2)
        s = default_settings(
            rng_seed, per_level=per, **({"max_draws": self.max_draws} if self.max_draws else {})
        )
        levels = range(1, max(2, min(arrays.n_steps, 6)))
        pool = sample_pool(arrays, dims, s, self.oracle, levels, per, s.generator())
        out = []
        for i in range(pool.size):
            tid = f"{study_id}/{seed_id.rsplit('/', 2)[-2] if '/' in seed_id else seed_id}/test/{i}"
            out.append(
                (
                    ScenarioSampled(
                        scenario_id=tid,
                        action_id=action_id,
                        purpose="test",
                        landmarks=_lp(arrays.landmark_ids, dims, pool.landmark_poses[i]),
                        sampler="uniform-table",
                        sampler_settings_json=json.dumps({**s.as_record(), "candidate": i}),
                        seed=rng_seed,
                        seed_demo_id=seed_id,
                        difficulty=int(pool.difficulty[i]),
                        unreachable_step_ids=tuple(
                            np.asarray(arrays.step_ids)[~pool.seed_reachable[i]].tolist()
                        ),
                        study_id=study_id,
                    ),
                    f"web:s:{tid}",
                )
            )
        return out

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
            n = sum(1 for r in self.store.read(stream=session_id)) if session_id in self.sessions else 0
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
            purpose="query",
            landmarks=_lp(learner.arrays.landmark_ids, learner.dims, c.landmark_poses),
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

    def _platform_of(self, st: StudyRt, p: Mapping[str, str]) -> tuple[str, str, dict[str, Any]]:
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
                        for lm in _lp(learner.arrays.landmark_ids, learner.dims, c.landmark_poses)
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
        with self.lock:
            if cid in self.seen or s.instructions_viewed:
                return
            self._append(
                [
                    (
                        InstructionsViewed(
                            session_id=s.session_id,
                            page="instructions",
                            duration_s=None if d is None else float(d),
                        ),
                        f"web:c:{cid}:0",
                        ActorKind.CROWD_WORKER,
                        s.worker_id,
                        None,
                    )
                ]
            )

    def open_task(self, s: SessionRt, t: TaskRt) -> None:
        """Record that the worker opened the task (once per session)."""
        if s.preview or s.session_id in t.opened_by:
            return
        with self.lock:
            if s.session_id in t.opened_by:
                return
            self._append(
                [
                    (
                        TaskOpened(task_id=t.task_id, session_id=s.session_id),
                        f"web:s:{t.task_id}:opened:{s.session_id}",
                        ActorKind.CROWD_WORKER,
                        s.worker_id,
                        None,
                    )
                ]
            )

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
                    provider="crowd_worker",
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
        pose = _pose_body(body.get("pose_base"))
        final = body.get("final", True)
        if not isinstance(final, bool):
            raise ApiError(400, "final", final, "must be true (drag end) or false (during a drag)")
        gesture = body.get("gesture_id")
        if gesture is not None and (not isinstance(gesture, str) or not ID_RE.match(gesture)):
            raise ApiError(400, "gesture_id", gesture, "must be 1-64 letters, digits, '_', '-' or '.'")
        when = self._worker_clock(body)
        with self.lock:
            if cid in self.seen:
                return
            if v != t.version:
                raise ApiError(
                    409,
                    "expected_version",
                    v,
                    f"the task is at version {t.version}: reload it",
                    current_version=t.version,
                )
            demo = self.demo_of(t)
            local = self.pose_in_frame(t, demo, step_id, pose)
            if gesture is None:
                gesture = (
                    t.open_gesture if t.open_gesture and t.undo and t.undo[-1].step_id == step_id else None
                )
                gesture = gesture or f"g-{cid[:16]}"
            gid = f"{t.fix_id}/{gesture}"
            items = self._start_items(t, s, cid)
            items.append(
                (
                    StepMoved(demo_id=t.fix_id, step_id=step_id, **_pose_kw(local), gesture_id=gid),
                    f"web:c:{cid}:0",
                    ActorKind.CROWD_WORKER,
                    s.worker_id,
                    when,
                )
            )
            self._append(items, {t.fix_id: t.version})
            t.open_gesture = None if final else gesture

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

    def revert(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any], kind: str) -> None:
        """Undo or redo the last gesture: a `StepMoved` back (or again) plus an `EditReverted`."""
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        v = self._expected(t, body)
        with self.lock:
            if cid in self.seen:
                return
            if v != t.version:
                raise ApiError(
                    409,
                    "expected_version",
                    v,
                    f"the task is at version {t.version}: reload it",
                    current_version=t.version,
                )
            stack = t.undo if kind == "undo" else t.redo
            if not stack:
                raise ApiError(409, kind, None, f"nothing to {kind}")
            g = stack[-1]
            pose = g.before if kind == "undo" else g.after
            gid = f"{t.fix_id}/{kind}-{cid[:16]}"
            who = (ActorKind.CROWD_WORKER, s.worker_id)
            self._append(
                [
                    (
                        EditReverted(
                            demo_id=t.fix_id, gesture_id=gid, reverted_gesture_id=g.gesture_id, kind=kind
                        ),
                        f"web:c:{cid}:0",
                        *who,
                        None,
                    ),
                    (
                        StepMoved(demo_id=t.fix_id, step_id=g.step_id, **_pose_kw(pose), gesture_id=gid),
                        f"web:c:{cid}:1",
                        *who,
                        None,
                    ),
                ],
                {t.fix_id: t.version},
            )

    def submit(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        st = self.studies[t.study_id]
        c = body.get("confidence")
        ok = not isinstance(c, bool) and isinstance(c, int | float) and np.isfinite(c)
        if st.confidence_scale == "ordinal":
            ok = ok and float(c).is_integer() and int(c) in (0, 1, 2)
            rule = "must be 2 (succeed), 1 (maybe) or 0 (fail)"
        else:
            ok = ok and 0 <= c <= 100
            rule = "must be a percent within 0..100"
        if not ok:
            raise ApiError(400, "confidence", c, rule)
        with self.lock:
            if cid in self.seen:
                return
            who = (ActorKind.CROWD_WORKER, s.worker_id)
            items = self._start_items(t, s, cid)
            items.append((DemonstrationCompleted(demo_id=t.fix_id), f"web:c:{cid}:done", *who, None))
            items.append(
                (
                    FixSubmitted(
                        task_id=t.task_id,
                        demo_id=t.fix_id,
                        confidence=float(c),
                        confidence_scale=st.confidence_scale,
                    ),
                    f"web:c:{cid}:0",
                    *who,
                    None,
                )
            )
            self._append(items, {t.fix_id: t.version})

    def skip(self, s: SessionRt, t: TaskRt, body: Mapping[str, Any]) -> None:
        self._guard(s)
        cid = self._cid(body)
        if cid in self.seen:
            return
        self._writable(s, t)
        reason = body.get("reason", "")
        if not isinstance(reason, str) or len(reason) > 500:
            raise ApiError(400, "reason", reason, "must be a text of at most 500 characters")
        with self.lock:
            if cid in self.seen:
                return
            self._append(
                [
                    (
                        TaskSkipped(task_id=t.task_id, reason=reason),
                        f"web:c:{cid}:0",
                        ActorKind.CROWD_WORKER,
                        s.worker_id,
                        None,
                    )
                ]
            )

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
        with self.lock:
            if cid in self.seen or s.questionnaire_done:
                return
            self._append(out)


def _pose_body(v: object) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 7:
        raise ApiError(400, "pose_base", v, "must be [x, y, z, qx, qy, qz, qw] (base frame, metres)")
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not np.isfinite(x):
            raise ApiError(400, f"pose_base[{i}]", x, "must be a finite number")
    p = np.asarray(v, dtype=np.float64)
    if np.abs(p[:3]).max() > 10.0:
        raise ApiError(400, "pose_base", v, "position more than 10 m from the robot base")
    n = float(np.linalg.norm(p[3:]))
    if abs(n - 1.0) > 1e-3:
        raise ApiError(400, "pose_base[3:7]", p[3:].tolist(), f"quaternion norm {n:.6g}, expected 1")
    p[3:] /= n
    return p
