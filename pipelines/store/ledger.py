"""What an append decides before anything is written: duplicates, stream versions, references,
seq numbers. Shared by the file store and the in-memory store, run under the writer lock."""

from __future__ import annotations

import itertools
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from operator import attrgetter
from typing import cast

from pbd_model.events import (
    ActorKind,
    Envelope,
    Event,
    EventValidationError,
    ReferenceIndex,
)
from pbd_model.events.references import ReferenceStaging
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
    if set(map(type, items)) <= {Envelope}:  # the bulk case: nothing to wrap
        return cast("list[Envelope]", list(items))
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


_ENVELOPE_FIELDS = attrgetter("event_id", "stream_id", "expected_version", "event")


def _where(mask: Sequence[bool]) -> list[int]:
    """Indexes where `mask` is true."""
    return [i for i, m in enumerate(mask) if m]


def _labels_of(labels: Sequence[str] | None, keep: list[int] | None, n: int) -> list[str]:
    """The labels of the kept (non-duplicate) events, in order."""
    idx = keep if keep is not None else range(n)
    return [labels[i] for i in idx] if labels is not None else [f"event {i}" for i in idx]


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
    staged: ReferenceStaging  # ReferenceIndex.check staging
    stream_ids: tuple[str, ...] = ()  # of `envelopes`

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
        n = len(envelopes)
        if n:
            event_ids, stream_ids, wanted, events = map(list, zip(*map(_ENVELOPE_FIELDS, envelopes),
                                                                  strict=True))
        else:
            event_ids, stream_ids, wanted, events = [], [], [], []
        if len(set(event_ids)) != n:  # rare: name every repeat
            seen: dict[str, int] = {}
            problems = []
            for i, e in enumerate(envelopes):
                if e.event_id in seen:
                    problems.append((_label(labels, i, e), e.event_id,
                                     f"event_id repeated in the batch (first at {seen[e.event_id]})"))
                seen.setdefault(e.event_id, i)
            raise EventValidationError.from_problems("batch", problems)
        if isinstance(expected_version, int) and not isinstance(expected_version, bool):
            streams = sorted(set(stream_ids))
            if len(streams) > 1:
                raise EventValidationError.from_problems("batch", [(
                    "expected_version", expected_version,
                    f"an int applies to a single-stream batch; this one has streams {streams[:5]}",
                )])
            expected: Mapping[str, int] = {streams[0]: expected_version} if streams else {}
        elif expected_version is None or isinstance(expected_version, Mapping):
            expected = expected_version or {}
        else:  # (a bool is not a version)
            raise EventValidationError.from_problems("batch", [(
                "expected_version", expected_version, "expected an int, a mapping stream -> int, or None")])
        dup = is_duplicate(event_ids)
        if any(dup):
            keep = [i for i, d in enumerate(dup) if not d]
            duplicates = tuple(event_ids[i] for i in _where(dup))
            new = [envelopes[i] for i in keep]
            stream_ids = [stream_ids[i] for i in keep]
            wanted = [wanted[i] for i in keep]
            events = [events[i] for i in keep]
        else:
            keep, duplicates, new = None, (), list(envelopes)

        # stream versions: one counter per stream, from its version in the log
        counters = {st: itertools.count(self.versions.get(st, 0) + 1) for st in set(stream_ids)}
        versions = [next(counters[st]) for st in stream_ids]
        if expected or wanted.count(None) != len(wanted):
            self._check_versions(new, stream_ids, versions, wanted, expected, labels, keep)

        ref_problems, staged = self.refs.check(events)
        if ref_problems:
            new_labels = _labels_of(labels, keep, len(new))
            raise EventValidationError.from_problems("batch", [
                (f"{_label(new_labels, p.index, new[p.index])}: {p.field}", p.value, p.rule)
                for p in ref_problems
            ])
        return Plan(tuple(new), tuple(versions), self.head + 1, duplicates, staged,
                    tuple(stream_ids))

    def _check_versions(self, new: list[Envelope], stream_ids: list[str], versions: list[int],
                        wanted: list[int | None], expected: Mapping[str, int],
                        labels: Sequence[str] | None, keep: list[int] | None) -> None:
        """Raise `StreamVersionConflict` naming every mismatch (a batch-level expected version
        is checked before the stream's first new event; an envelope's before that event)."""
        new_labels = _labels_of(labels, keep, len(new))
        conflicts: list[tuple[str, int, int]] = []
        messages: list[str] = []
        first_of: set[str] = set()
        for j, (st, v, want_e) in enumerate(zip(stream_ids, versions, wanted, strict=True)):
            before = v - 1
            if st not in first_of:
                first_of.add(st)
                want = expected.get(st)
                if want is not None and want != before:
                    conflicts.append((st, want, before))
                    messages.append(f"stream {st!r}: expected version {want}, current version {before}")
            if want_e is not None and want_e != before:
                conflicts.append((st, want_e, before))
                messages.append(f"{_label(new_labels, j, new[j])}: stream {st!r}: expected version "
                                f"{want_e}, current version {before}")
        if conflicts:
            raise StreamVersionConflict("stream version conflict: " + "; ".join(messages), conflicts)

    def commit(self, plan: Plan) -> None:
        """Record a durable batch in the ledger."""
        self.versions.update(zip(plan.stream_ids, plan.stream_versions, strict=True))  # last wins
        self.refs.commit(plan.staged)
        self.head = plan.last_seq if plan.envelopes else self.head


def utc_now() -> datetime:
    """The store's default clock."""
    return datetime.now(UTC)
