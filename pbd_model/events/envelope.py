"""The envelope: what the store needs besides the payload (ids, stream, clocks, actor).

`Envelope` is an event on its way in (the client chooses `event_id`, the actor and its clock);
`RecordedEvent` is an event read back, with what the store assigned (`seq`, `stream_version`,
`recorded_at`, `schema_version`). Timestamps are timezone-aware; the log stores them in UTC with
microsecond resolution.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from pbd_model.events.base import INT64_MAX, Event, EventValidationError, is_text
from pbd_model.events.words import ActorKind

__all__ = ["Envelope", "RecordedEvent", "check_timestamp"]


def check_timestamp(name: str, v: Any, problems: list) -> datetime | None:
    """A timezone-aware datetime, converted to UTC and truncated to microseconds."""
    if not isinstance(v, datetime):
        problems.append((name, v, "must be a timezone-aware datetime"))
        return None
    if v.tzinfo is None or v.utcoffset() is None:
        problems.append((name, v.isoformat(), "must carry a timezone (e.g. 2014-02-28T13:46:06Z)"))
        return None
    return v.astimezone(UTC)


@dataclass(frozen=True, slots=True)
class Envelope:
    """An event to append.

    Args:
        event: the payload (a registered event type).
        event_id: client-chosen unique id; appending the same id again is a no-op.
        occurred_at: the actor's clock, timezone-aware.
        actor_kind: local_user | crowd_worker | robot | system.
        actor_id: who acted.
        stream_id: the aggregate; default `event.stream_id` (the type's stream field).
        expected_version: the stream's version this event expects to follow (0: the stream must
            not exist yet); a mismatch refuses the whole batch.
    """

    event: Event
    event_id: str
    occurred_at: datetime
    actor_kind: ActorKind
    actor_id: str
    stream_id: str = ""
    expected_version: int | None = None

    def __post_init__(self) -> None:
        problems: list[tuple[str, object, str]] = []
        if not isinstance(self.event, Event) or not type(self.event).event_type:
            problems.append(("event", self.event, "must be a registered event type"))
        if not isinstance(self.event_id, str) or not self.event_id:
            problems.append(("event_id", self.event_id, "must be a non-empty string"))
        for field in ("event_id", "actor_id", "stream_id"):
            v = getattr(self, field)
            if isinstance(v, str) and not is_text(v):
                problems.append((field, v, "must be valid Unicode text (a lone surrogate is not)"))
        ts = check_timestamp("occurred_at", self.occurred_at, problems)
        if ts is not None:
            object.__setattr__(self, "occurred_at", ts)
        try:
            object.__setattr__(self, "actor_kind", ActorKind(self.actor_kind))
        except ValueError:
            problems.append(("actor_kind", self.actor_kind, f"must be one of {', '.join(ActorKind)}"))
        if not isinstance(self.actor_id, str) or not self.actor_id:
            problems.append(("actor_id", self.actor_id, "must be a non-empty string"))
        if not self.stream_id and isinstance(self.event, Event) and not problems:
            object.__setattr__(self, "stream_id", self.event.stream_id)
        elif not isinstance(self.stream_id, str):
            problems.append(("stream_id", self.stream_id, "must be a string"))
        ev = self.expected_version
        if ev is not None and (isinstance(ev, bool) or not isinstance(ev, int) or not
                               0 <= ev <= INT64_MAX):
            problems.append(("expected_version", ev if not isinstance(ev, int) or ev < 10**30
                             else f"<an integer of {len(str(ev))} digits>",
                             "must be an integer >= 0 (64 bits)"))
        if problems:
            what = self.event.describe() if isinstance(self.event, Event) else "event"
            raise EventValidationError.from_problems(f"{what} event_id={self.event_id!r}", problems)

    @property
    def event_type(self) -> str:
        return self.event.event_type


@dataclass(frozen=True, slots=True)
class RecordedEvent:
    """An event as the log holds it: the payload and every envelope column."""

    seq: int
    event_id: str
    stream_id: str
    stream_version: int
    occurred_at: datetime
    recorded_at: datetime
    actor_kind: ActorKind
    actor_id: str
    schema_version: int
    event: Event

    @property
    def event_type(self) -> str:
        return self.event.event_type

    def envelope(self) -> Envelope:
        """The envelope that appends this event again (same id, stream, actor and clock)."""
        return Envelope(
            self.event, self.event_id, self.occurred_at, self.actor_kind, self.actor_id,
            self.stream_id,
        )
