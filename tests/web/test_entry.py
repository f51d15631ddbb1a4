"""Entering a study while other writes are in flight: the state lock is not held through an
entry's commit (an edit queues beside it), a racing second entry of the same worker resumes,
entrants racing get distinct query candidates, a failed entry gives its candidates back, and an
entry whose session another server made first resumes it (no duplicate tasks)."""

from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Any

import pytest

from pbd.web import views
from pbd.web.errors import ApiError
from pbd.web.routes.admin import parse_publish
from pbd.web.state import WebState
from pbd.web.testing import SMALL_POOL, new_id
from pipelines.store import MemoryStore
from pipelines.store.errors import StoreUnavailable

TASKS_PER_ACTION = 2
WAIT_S = 10.0
SPEC = {
    "seeds": "builtin",
    "platform": "link",
    "completion_code": "ENTRY",
    "tasks_per_action": TASKS_PER_ACTION,
    "random_seed": 7,  # (the other web tests' pools: drawn once per process)
}


class _Pending:
    def __init__(self, store: GatedStore, items, expected):
        self.store, self.items, self.expected = store, list(items), expected
        self.finished = False
        self.res: Any = None
        self.err: BaseException | None = None

    def done(self) -> bool:
        return self.finished

    def result(self):
        with self.store.leader:  # one commit at a time, as `Store`'s group commit
            if not self.finished:
                self.store.commit_queued()
        if self.err is not None:
            raise self.err
        return self.res


class GatedStore:
    """A `MemoryStore` with `Store`'s group commit and a gate: `submit` queues, and the first
    `result()` commits every append queued (in order) once `gate` is set; `fail` makes the
    next commit fail as an unwritable data directory would. `queued` counts what waits."""

    def __init__(self) -> None:
        self.inner = MemoryStore()
        self.gate = threading.Event()
        self.gate.set()
        self.leader = threading.Lock()
        self.cv = threading.Condition()
        self.queue: list[_Pending] = []
        self.fail = False

    def submit(self, items, expected_version=None, *, labels=None) -> _Pending:
        p = _Pending(self, items, expected_version)
        with self.cv:
            self.queue.append(p)
            self.cv.notify_all()
        return p

    def append(self, items, expected_version=None, *, labels=None):
        return self.submit(items, expected_version).result()

    def commit_queued(self) -> None:
        self.gate.wait()
        with self.cv:
            group, self.queue = self.queue, []
        fail, self.fail = self.fail, False
        for p in group:
            try:
                if fail:
                    raise StoreUnavailable("the data directory is read-only; nothing was written")
                p.res = self.inner.append(p.items, p.expected)
            except Exception as err:
                p.err = err
            p.finished = True

    def queued(self, n: int, within: float = WAIT_S) -> bool:
        """Whether `n` appends wait in the queue within `within` seconds."""
        with self.cv:
            return self.cv.wait_for(lambda: len(self.queue) >= n, within)

    def head(self) -> int:
        return self.inner.head()

    def read(self, *a, **kw):
        return self.inner.read(*a, **kw)


@pytest.fixture(scope="module")
def gated():
    store = GatedStore()
    state = WebState(store, background=False, **SMALL_POOL)
    sid = state.publish(parse_publish(state, SPEC))
    yield store, state, sid
    store.gate.set()
    state.close()


class _Run(threading.Thread):
    """`fn()` in a thread; `value` or `error` once joined."""

    def __init__(self, fn) -> None:
        super().__init__(daemon=True)
        self.fn = fn
        self.value: Any = None
        self.error: BaseException | None = None
        self.start()

    def run(self) -> None:
        try:
            self.value = self.fn()
        except BaseException as err:
            self.error = err

    def get(self) -> Any:
        self.join(WAIT_S)
        assert not self.is_alive(), "still waiting"
        if self.error is not None:
            raise self.error
        return self.value


def _edit_body(state: WebState, t) -> dict:
    step = views.task(state, t)["demo"]["steps"][0]
    pose = list(step["pose_base"])
    pose[2] += 0.01
    return {
        "client_event_id": new_id(),
        "expected_version": t.version,
        "step_id": step["step_id"],
        "pose_base": pose,
    }


def test_an_edit_is_queued_and_answered_with_an_entry_whose_commit_is_held(gated):
    store, state, sid = gated
    _, s = state.enter(sid, {"worker": "editing"})
    state.instructions_viewed(s, {"client_event_id": new_id()})
    t = state.tasks[s.task_ids[0]]
    body = _edit_body(state, t)
    v0 = t.version
    store.gate.clear()
    try:
        entry = _Run(lambda: state.enter(sid, {"worker": "arriving"}))
        assert store.queued(1), "the entry did not queue its append"
        edit = _Run(lambda: state.edit(s, t, body))
        # the entry's commit is held: the edit must still get through the state lock and queue
        # its append beside the entry's (before: the entry held the lock through its commit)
        assert store.queued(2), "the edit waited for the entry's commit (the state lock held)"
        assert entry.is_alive() and edit.is_alive()
    finally:
        store.gate.set()
    edit.get()
    _, arrived = entry.get()
    assert state.fresh(s, t)[1].version > v0
    assert len(arrived.task_ids) == 3 * TASKS_PER_ACTION


def test_a_racing_second_entry_of_the_same_worker_resumes_the_same_session(gated):
    store, state, sid = gated
    store.gate.clear()
    try:
        first = _Run(lambda: state.enter(sid, {"worker": "twice"}))
        assert store.queued(1)
        second = _Run(lambda: state.enter(sid, {"worker": "twice"}))
        time.sleep(0.3)
        with store.cv:
            assert len(store.queue) == 1, "the second entry queued a session of its own"
    finally:
        store.gate.set()
    tok1, s1 = first.get()
    tok2, s2 = second.get()
    assert s1.session_id == s2.session_id and s1.task_ids == s2.task_ids
    assert state.session_for(tok1) is state.session_for(tok2) is state.sessions[s1.session_id]
    mine = [r for r in store.read() if r.actor_id == s1.worker_id or r.stream_id == s1.session_id]
    kinds = Counter(r.event_type for r in mine)
    assert kinds["WorkerSessionStarted"] == 1 and kinds["WebSessionEntered"] == 2
    assigned = [r for r in store.read(event_type="TaskAssigned")
                if getattr(r.event, "worker_id", None) == s1.worker_id]
    assert len(assigned) == 3 * TASKS_PER_ACTION


def _folded_learners(state: WebState, sid: str) -> list[tuple[list[int], list[tuple[str, int]]]]:
    return [(lr.asked.tolist(), sorted(lr.open.items())) for lr in state.studies[sid].learners]


def test_entrants_racing_are_given_distinct_candidates_and_a_restart_counts_the_same(gated):
    store, state, _ = gated
    sid = state.publish(parse_publish(state, {**SPEC, "completion_code": "RACE"}))  # none asked yet
    learners = state.studies[sid].learners
    n = min(lr.pool.size for lr in learners) // TASKS_PER_ACTION
    assert n >= 3
    before = [lr.asked.copy() for lr in learners]
    store.gate.clear()
    try:
        runs = [_Run(lambda i=i: state.enter(sid, {"worker": f"racing{i}"})) for i in range(n)]
        assert store.queued(n), "the entrants did not all queue at once"
    finally:
        store.gate.set()
    sessions = [r.get()[1] for r in runs]
    for a, lr in enumerate(learners, start=1):
        picks = [q for s in sessions for tid in s.task_ids if state.tasks[tid].action == a
                 for q in [state.tasks[tid].candidate]]
        assert len(picks) == n * TASKS_PER_ACTION
        # every candidate asked once while unasked ones remain
        assert len(set(picks)) == len(picks), f"action {a}: a candidate given twice: {sorted(picks)}"
        assert (lr.asked - before[a - 1]).sum() == len(picks)
    assert not any(lr._held for lr in learners)
    restarted = WebState(store.inner, background=False, **SMALL_POOL)
    assert _folded_learners(restarted, sid) == _folded_learners(state, sid)


def test_a_failed_entry_gives_its_candidates_back_and_the_worker_can_retry(gated):
    store, state, sid = gated
    learners = state.studies[sid].learners
    before = _folded_learners(state, sid)
    store.fail = True
    with pytest.raises(ApiError) as err:
        state.enter(sid, {"worker": "unlucky"})
    assert err.value.status == 503
    assert _folded_learners(state, sid) == before
    assert not any(lr._held for lr in learners) and not state._entering
    assert not [s for s in state.sessions if "unlucky" in s]
    _, s = state.enter(sid, {"worker": "unlucky"})
    assert len(s.task_ids) == 3 * TASKS_PER_ACTION


def test_an_entry_whose_session_another_server_made_first_resumes_it():
    """Two servers on one log, the second not yet caught up: the worker's link entered on both.
    The second's new-session append fails its expected version 0, and it resumes the session
    the first made (before: both session events were skipped as duplicates and the second
    server's tasks appended beside the first's, a session with twice the tasks)."""
    store = MemoryStore()
    one = WebState(store, background=False, **SMALL_POOL)
    sid = one.publish(parse_publish(one, SPEC))
    two = WebState(store, background=False, **SMALL_POOL)
    _, s1 = one.enter(sid, {"worker": "both"})
    assert two.behind()
    tok, s2 = two.enter(sid, {"worker": "both"})
    assert s2.session_id == s1.session_id and s2.task_ids == s1.task_ids
    assert two.session_for(tok) is s2
    assigned = [r for r in store.read(event_type="TaskAssigned")
                if getattr(r.event, "worker_id", None) == s1.worker_id]
    assert len(assigned) == 3 * TASKS_PER_ACTION
    assert _folded_learners(two, sid) == _folded_learners(one, sid)
