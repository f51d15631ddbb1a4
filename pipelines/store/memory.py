"""An in-memory event store with the same API and rules as `Store` (for tests and notebooks).

It runs the same planning (`Ledger`: duplicates, stream versions, references) but keeps the
events in a list; nothing touches the disk and nothing is durable.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from datetime import datetime

from pbd_model.events import SCHEMA_VERSION, Envelope, Event, RecordedEvent, event_type_named
from pipelines.store.ledger import AppendResult, ExpectedVersion, Ledger, as_envelopes, utc_now

__all__ = ["CommittedAppend", "MemoryStore"]


class CommittedAppend:
    """A `Store.submit` pending append that is already committed: `fn()` ran at construction
    (memory has nothing to wait for; also for a store with `append` only)."""

    __slots__ = ("_error", "_result")

    def __init__(self, fn: Callable[[], AppendResult]):
        self._result: AppendResult | None = None
        self._error: Exception | None = None
        try:
            self._result = fn()
        except Exception as err:  # raised by result(), as Store's
            self._error = err

    def done(self) -> bool:
        return True

    def result(self) -> AppendResult:
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result


class MemoryStore:
    """The event log in memory. See `Store` for the meaning of every method."""

    def __init__(self, *, clock: Callable[[], datetime] = utc_now):
        self._clock = clock
        self._ledger = Ledger()
        self._events: list[RecordedEvent] = []
        self._ids: set[str] = set()
        self._mutex = threading.Lock()

    def append(
        self,
        items: Sequence[Envelope | Event],
        expected_version: ExpectedVersion = None,
        *,
        labels: Sequence[str] | None = None,
    ) -> AppendResult:
        envelopes = as_envelopes(items, self._clock)
        with self._mutex:
            plan = self._ledger.plan(
                envelopes, expected_version, lambda ids: [i in self._ids for i in ids], labels
            )
            if not plan.envelopes:
                return AppendResult(None, None, 0, plan.duplicates)
            now = self._clock()
            for j, (e, v) in enumerate(zip(plan.envelopes, plan.stream_versions, strict=True)):
                self._events.append(RecordedEvent(
                    seq=plan.first_seq + j, event_id=e.event_id, stream_id=e.stream_id,
                    stream_version=v, occurred_at=e.occurred_at, recorded_at=now,
                    actor_kind=e.actor_kind, actor_id=e.actor_id, schema_version=SCHEMA_VERSION,
                    event=e.event,
                ))
                self._ids.add(e.event_id)
            self._ledger.commit(plan)
            return AppendResult(plan.first_seq, plan.last_seq, len(plan.envelopes), plan.duplicates)

    def submit(
        self,
        items: Sequence[Envelope | Event],
        expected_version: ExpectedVersion = None,
        *,
        labels: Sequence[str] | None = None,
    ) -> CommittedAppend:
        """`append` at once, its result or error kept for `result()` (as `Store.submit`)."""
        return CommittedAppend(lambda: self.append(items, expected_version, labels=labels))

    def head(self) -> int:
        return self._ledger.head

    def version(self, stream_id: str) -> int:
        return self._ledger.versions.get(stream_id, 0)

    def read(
        self, event_type: str | None = None, stream: str | None = None, as_of: int | None = None
    ) -> list[RecordedEvent]:
        if event_type is not None:
            event_type = event_type_named(event_type).event_type
        return [
            r for r in self._events
            if (event_type is None or r.event_type == event_type)
            and (stream is None or r.stream_id == stream)
            and (as_of is None or r.seq <= as_of)
        ]
