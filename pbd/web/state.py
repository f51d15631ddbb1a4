"""The web app's read models, folded from the event log, and every write the routes make.

`WebState(store)` folds the log at start (`load`): demonstrations through `pbd_model.projection`
(the one fold: a fix is `project(seed events + the fix's events)`), and the web's own read
models (published studies, sessions and their tokens, tasks, undo / redo stacks, live coverage)
by `_apply`, the same function that applies each event the server appends afterwards, so a
restarted server rebuilds the same state. Every write goes through the store's append with the
stream version the page last saw (`expected_version`): validated and queued under one lock
(`_submit`: the queue's order is the log's), then, without the lock, acknowledged once durable
(the store commits concurrent appends together, one set of fsyncs for all) and applied in the
log's order (`_settle`). The read models hold only durable events: no answer shows an event
that a crash could still take back.
Event ids are derived from the browser's `client_event_id` (`web:c:<uuid>:<k>`), so a retried
request appends nothing and answers the current state.
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Mapping
from datetime import UTC, datetime

import numpy as np

from pbd.web.editor import EditorWrites
from pbd.web.entry import Entry
from pbd.web.errors import ApiError
from pbd.web.learner import ActionLearner
from pbd.web.model import (
    CONFIDENCE,
    ID_RE,
    MTURK_HOSTS,
    PREVIEW_ASSIGNMENT,
    Gesture,
    SessionRt,
    StudyRt,
    TaskRt,
)
from pbd.web.publishing import Publishing
from pbd.web.reach import StepChecker
from pbd.web.writes import WorkerWrites
from pbd_model.action import Demonstration, Scenario
from pbd_model.events import (
    SCHEMA_VERSION,
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    EditReverted,
    Envelope,
    Event,
    EventValidationError,
    ExecutionFinished,
    FixSubmitted,
    InstructionsViewed,
    QuestionnaireAnswered,
    QuestionnaireTextAnswered,
    RecordedEvent,
    ScenarioSampled,
    StepMoved,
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
    "ID_RE",
    "MTURK_HOSTS",
    "PREVIEW_ASSIGNMENT",
    "SessionRt",
    "StudyRt",
    "TaskRt",
    "WebState",
]


_RECENT_IDS = 100_000  # event ids remembered as applied (a retry racing its first try is no reload)


def _needs_load(e: Event) -> bool:
    """Whether an event appended by another process changes what only `WebState.load` builds
    (the projection of studies, seeds, scenes and test scenarios, an editor's demonstration)
    rather than what `_apply` keeps current (the crowd task's sessions, tasks and fixes)."""
    if isinstance(e, ScenarioSampled):
        return e.purpose != "query"
    if isinstance(e, DemonstrationStarted):
        return e.task_id is None
    return not isinstance(e, _FOLLOWED)


_FOLLOWED = (
    WorkerSessionStarted, WebSessionEntered, InstructionsViewed, TaskAssigned, TaskOpened,
    StepMoved, EditReverted, DemonstrationCompleted, FixSubmitted, TaskSkipped,
    WorkerSessionEnded, QuestionnaireAnswered, QuestionnaireTextAnswered, ExecutionFinished,
)


class _Write:
    """An append queued by `WebState._submit`: the store's pending append, its envelopes, the
    server's clock at the time, and once applied its records (or its error)."""

    __slots__ = ("envs", "error", "now", "pending", "records")

    def __init__(self, pending, envs: list[Envelope], now: datetime):
        self.pending, self.envs, self.now = pending, envs, now
        self.records: list[RecordedEvent] = []
        self.error: BaseException | None = None


class WebState(Publishing, Entry, WorkerWrites, EditorWrites):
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
        self._writes: deque[_Write] = deque()  # queued appends, in the log's order, not yet applied
        self._entering: dict[str, _Write] = {}  # session id -> its first entry's append in flight
        self._recent_ids: OrderedDict[str, None] = OrderedDict()  # event ids applied lately
        self.load()

    # ------------------------------------------------------------------ folding

    def load(self, as_of: int | None = None) -> None:
        """(Re)build every read model from the log (up to seq `as_of`)."""
        with self.lock:
            events = self.store.read(as_of=as_of)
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
            self._editor_reset()
            self._loading = True  # a fix's first fold comes from `project` (tests compare both)
            try:
                for rec in events:
                    if rec.stream_id in keep:
                        self._by_stream.setdefault(rec.stream_id, []).append(rec)
                    self._apply(rec)
            finally:
                self._loading = False

    def follow(self) -> None:
        """Fold what other server processes appended since this state's head (several `pbd
        serve` processes on one log, e.g. on an object store): their events in the log's order,
        by `_apply` as our own, or a whole `load` when one of them changes what only the load
        builds (a study, its seeds, scenes and test scenarios, an editor's demonstration)."""
        if self.store.head() <= self.head:  # (one GET of the next commit record on S3)
            return
        with self.lock:
            if self._writes:  # our appends in flight: `_drain` folds the others' before them
                return
            self._fold_others(None)

    def behind(self) -> bool:
        """Whether the log has events this state has not folded (other servers' appends)."""
        return self.store.head() > self.head

    def catch_up(self) -> None:
        """Fold the whole log up to its head, waiting for our own appends in flight first
        (`follow` skips while they are; a write that found another server's events on its
        stream needs them folded before it builds again)."""
        for _ in range(50):
            with self.lock:
                if not self._writes:
                    if self.store.head() > self.head:
                        self._fold_others(None)
                    return
                last = self._writes[-1]  # every append queued now: usually one group commit
            with contextlib.suppress(BaseException):  # its writer answers its error
                last.pending.result()
            with self.lock:
                self._drain()
        raise ApiError(
            503,
            "store",
            None,
            "the server could not catch up with the shared event log: retry (nothing was saved)",
        )

    def _fold_others(self, upto: int | None) -> None:
        """Under the lock: fold the log's events after `self.head` up to `upto` (None: the
        head), appended by other processes: applied, or a `load` up to `upto`."""
        read_after = getattr(self.store, "read_after", None)
        if read_after is not None:
            events = read_after(self.head, upto)
        else:
            events = [r for r in self.store.read(as_of=upto) if r.seq > self.head]
        if any(_needs_load(rec.event) for rec in events):
            self.load(as_of=events[-1].seq)
            return
        for rec in events:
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
        self._editor_apply(rec)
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
        elif isinstance(e, WorkerSessionEnded) and e.session_id in self.sessions:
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
        t.unreachable = sc.difficulty  # the seed's, until the fix is edited (the sampler used the engine)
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
        if isinstance(e, StepMoved):
            t.unreachable = None  # counted again when next shown
        if isinstance(e, StepMoved) and t._demo is not None and t.version > 1:
            # the fold's StepMoved, applied to the cached fold: the step's pose in its frame
            # (`Step.with_pose`); a restart folds all of it with `project` (tests compare both)
            d = t._demo
            arm = d.step(e.step_id).arm
            moved = d.step(e.step_id).with_pose(np.array([e.x, e.y, e.z, e.qx, e.qy, e.qz, e.qw]))
            t._demo = d.with_steps(
                {
                    a: tuple(moved if s.id == e.step_id else s for s in steps) if a == arm else steps
                    for a, steps in d.steps.items()
                }
            )
        elif isinstance(e, DemonstrationStarted) and t.version == 1 and not self._loading:
            t._demo = self._started_fix(t, e)
        elif not isinstance(e, DemonstrationCompleted | EditReverted):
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

    def _started_fix(self, t: TaskRt, e: DemonstrationStarted) -> Demonstration | None:
        """The fold of a fix just started from its task's seed: the seed's steps and landmarks
        under the fix's id (what `project` gives a child with no scene of its own), without
        folding the seed's events again; None (fold it with `project`) for any other start."""
        seed_id = self.studies[t.study_id].seed_ids[t.action - 1]
        if e.parent_demo_id != seed_id or e.scene_id is not None:
            return None
        seed = self.seed_of(t)
        return Demonstration(t.fix_id, seed.steps, seed.landmarks)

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
        """Append and apply at once, holding the lock through the commit (for a rare write whose
        next step needs the events applied, e.g. the editor's new demonstration); a worker's
        writes queue under the lock and wait outside it (`_submit`, then `_settle`)."""
        with self.lock:
            return self._settle(self._submit(items, expected))

    def _submit(
        self,
        items: list[tuple[Event, str, ActorKind, str, datetime | None]],
        expected: Mapping[str, int] | None = None,
    ) -> _Write:
        """Queue (event, event id, actor kind, actor id, occurred_at) for the log; under the lock,
        so the queue's order is the order of the log and of `_settle`'s applying."""
        now = self.clock()
        envs = [Envelope(ev, eid, when or now, kind, actor) for ev, eid, kind, actor, when in items]
        ev = dict(expected) if expected else None
        submit = getattr(self.store, "submit", None)
        if submit is not None:
            pending = submit(envs, expected_version=ev)
        else:  # a store without group commit: append now (under the lock)
            from pipelines.store import CommittedAppend

            pending = CommittedAppend(lambda: self.store.append(envs, expected_version=ev))
        w = _Write(pending, envs, now)
        self._writes.append(w)
        return w

    def _settle(self, w: _Write) -> list[RecordedEvent]:
        """Wait for a queued append to be durable (the store's group commit), apply every
        acknowledged append up to it in the log's order, and answer its events (or its error:
        409 for a stale version, 400 for a bad event, 503 when the store cannot write)."""
        from pipelines.store import StreamVersionConflict
        from pipelines.store.errors import StoreUnavailable

        with contextlib.suppress(BaseException):  # answered below, after applying in order
            w.pending.result()
        with self.lock:
            self._drain()
        err = w.error
        if err is None:
            return w.records
        if isinstance(err, StreamVersionConflict):
            _, want, cur = err.conflicts[0]
            raise ApiError(409, "expected_version", want, f"the task changed (version {cur}): reload it")
        if isinstance(err, EventValidationError):
            f, v, r = err.problems[0] if err.problems else ("body", None, str(err))
            raise ApiError(400, f, v, r)
        if isinstance(err, StoreUnavailable):
            raise ApiError(
                503,
                "store",
                None,
                f"the event log cannot take writes now, nothing was saved: "
                f"{str(err).split(': ', 1)[-1][:200]}",
            )
        raise err

    def _drain(self) -> None:
        """Under the lock: apply the acknowledged appends at the head of the queue, in order."""
        reload = False
        while self._writes and self._writes[0].pending.done():
            w = self._writes.popleft()
            try:
                res = w.pending.result()  # done: does not wait
            except BaseException as err:  # the writer's request answers it
                w.error = err
                continue
            if res.duplicates and not all(d in self._recent_ids for d in res.duplicates):
                reload = True  # another process appended some of these: fold again from the log
            if res.first_seq is None or res.last_seq <= self.head:
                continue  # nothing new, or already folded by a reload
            if res.first_seq > self.head + 1:  # another process appended in between: theirs first
                self._fold_others(res.first_seq - 1)
            skip = set(res.duplicates)
            seq = res.first_seq
            for env in w.envs:
                if env.event_id in skip:
                    continue
                version = self.versions.get(env.stream_id, 0) + 1
                rec = RecordedEvent(
                    seq,
                    env.event_id,
                    env.stream_id,
                    version,
                    env.occurred_at,
                    w.now,
                    env.actor_kind,
                    env.actor_id,
                    SCHEMA_VERSION,
                    env.event,
                )
                self._apply(rec)
                w.records.append(rec)
                self._recent_ids[env.event_id] = None
                seq += 1
            while len(self._recent_ids) > _RECENT_IDS:
                self._recent_ids.popitem(last=False)
        if reload:
            self.load()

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
