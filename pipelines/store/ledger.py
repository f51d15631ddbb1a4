"""What an append decides before anything is written: duplicates, stream versions, references,
seq numbers. Shared by the file store and the in-memory store, run under the writer lock."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

from pbd_model.events import (
    ActorKind,
    Envelope,
    Event,
    EventValidationError,
    ReferenceIndex,
)
from pipelines.store.errors import StreamVersionConflict

__all__ = ["AppendResult", "ExpectedVersion", "Ledger", "Plan", "as_envelopes"]

ExpectedVersion = int | Mapping[str, int] | None


@dataclass(frozen=True, slots=True)
class AppendResult:
    """What one append did.

    `first_seq`/`last_seq` span the events this call appended (None when every event was a
    duplicate); `duplicates` are the event ids already in the log (skipped, a no-op).
    """

    first_seq: int | None
    last_seq: int | None
    appended: int
    duplicates: tuple[str, ...] = ()

    def __iter__(self):  # `first, last = store.append(...)`
        return iter((self.first_seq, self.last_seq))


def as_envelopes(items: Sequence[Envelope | Event], clock: Callable[[], datetime]) -> list[Envelope]:
    """Wrap bare events: a random uuid4 id, the store's clock, actor system/pbd."""
    out = []
    for i, it in enumerate(items):
        if isinstance(it, Envelope):
            out.append(it)
        elif isinstance(it, Event):
            out.append(Envelope(it, f"ev-{uuid.uuid4()}", clock(), ActorKind.SYSTEM, "pbd"))
        else:
            raise EventValidationError.from_problems(
                f"event {i}", [("event", it, "must be an Envelope or an Event")]
            )
    return out


def _label(labels: Sequence[str] | None, i: int, env: Envelope) -> str:
    where = labels[i] if labels is not None else f"event {i}"
    return f"{where} ({env.event.describe()}, event_id={env.event_id!r})"


@dataclass(frozen=True, slots=True)
class Plan:
    """A checked batch: the new envelopes, their stream versions and seqs, the skipped ids."""

    envelopes: tuple[Envelope, ...]
    stream_versions: tuple[int, ...]
    first_seq: int
    duplicates: tuple[str, ...]
    staged: object  # ReferenceIndex staging

    @property
    def last_seq(self) -> int:
        return self.first_seq + len(self.envelopes) - 1


class Ledger:
    """The writer's view of the log: head seq, stream versions, created ids."""

    __slots__ = ("head", "refs", "versions")

    def __init__(self) -> None:
        self.head = 0
        self.versions: dict[str, int] = {}
        self.refs = ReferenceIndex()

    def plan(
        self,
        envelopes: Sequence[Envelope],
        expected_version: ExpectedVersion,
        is_duplicate: Callable[[list[str]], list[bool]],
        labels: Sequence[str] | None = None,
    ) -> Plan:
        """Check a batch against the log; raise on the first class of problems found.

        Raises:
            EventValidationError: an event id repeated in the batch, a bad reference.
            StreamVersionConflict: an expected version that is not the stream's current one.
        """
        seen: dict[str, int] = {}
        problems = []
        for i, e in enumerate(envelopes):
            if e.event_id in seen:
                problems.append((_label(labels, i, e), e.event_id,
                                 f"event_id repeated in the batch (first at {seen[e.event_id]})"))
            seen.setdefault(e.event_id, i)
        if problems:
            raise EventValidationError.from_problems("batch", problems)
        if isinstance(expected_version, int) and not isinstance(expected_version, bool):
            streams = sorted({e.stream_id for e in envelopes})
            if len(streams) > 1:
                raise EventValidationError.from_problems("batch", [(
                    "expected_version", expected_version,
                    f"an int applies to a single-stream batch; this one has streams {streams[:5]}",
                )])
            expected: Mapping[str, int] = {streams[0]: expected_version} if streams else {}
        else:
            expected = expected_version or {}
        dup = is_duplicate([e.event_id for e in envelopes])
        keep = [i for i, d in enumerate(dup) if not d]
        duplicates = tuple(envelopes[i].event_id for i in range(len(envelopes)) if dup[i])
        new = [envelopes[i] for i in keep]
        new_labels = [labels[i] for i in keep] if labels is not None else [f"event {i}" for i in keep]

        versions: list[int] = []
        current: dict[str, int] = {}
        conflicts: list[tuple[str, int, int]] = []
        messages: list[str] = []
        for j, e in enumerate(new):
            s = e.stream_id
            before = current.get(s)
            if before is None:
                before = self.versions.get(s, 0)
                want = expected.get(s)
                if want is not None and want != before:
                    conflicts.append((s, want, before))
                    messages.append(f"stream {s!r}: expected version {want}, current version {before}")
            if e.expected_version is not None and e.expected_version != before:
                conflicts.append((s, e.expected_version, before))
                messages.append(f"{_label(new_labels, j, e)}: stream {s!r}: expected version "
                                f"{e.expected_version}, current version {before}")
            current[s] = before + 1
            versions.append(before + 1)
        if conflicts:
            raise StreamVersionConflict("stream version conflict: " + "; ".join(messages), conflicts)

        ref_problems, staged = self.refs.check([e.event for e in new])
        if ref_problems:
            raise EventValidationError.from_problems("batch", [
                (f"{_label(new_labels, p.index, new[p.index])}: {p.field}", p.value, p.rule)
                for p in ref_problems
            ])
        return Plan(tuple(new), tuple(versions), self.head + 1, duplicates, staged)

    def commit(self, plan: Plan) -> None:
        """Record a durable batch in the ledger."""
        for e, v in zip(plan.envelopes, plan.stream_versions, strict=True):
            self.versions[e.stream_id] = v
        self.refs.commit(plan.staged)
        self.head = plan.last_seq if plan.envelopes else self.head


def utc_now() -> datetime:
    """The store's default clock."""
    return datetime.now(UTC)
