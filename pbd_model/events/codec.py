"""Events as flat records: the JSON-lines form of `pbd events append|log`.

One record is one JSON object: the envelope fields (`event_type`, `event_id`, `stream_id`,
`occurred_at` as ISO 8601 with a timezone, `actor_kind`, `actor_id`, optionally
`expected_version`) plus the payload fields of that type, with the same names as the Parquet
columns. Landmark lists are lists of objects. Records read back also carry `seq`,
`stream_version`, `recorded_at` and `schema_version`: on append these are ignored (the store
assigns them) except `schema_version`, which must be one this code knows.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pbd_model.errors import ValidationError
from pbd_model.events.base import EventValidationError, LandmarkPose, event_type_named
from pbd_model.events.envelope import Envelope, RecordedEvent, check_timestamp
from pbd_model.events.schema import LANDMARK_POSE_FIELDS, SCHEMA_VERSION

__all__ = ["envelope_from_record", "record_of"]

_ASSIGNED = ("seq", "stream_version", "recorded_at")
_ENVELOPE_IN = ("event_id", "stream_id", "occurred_at", "actor_kind", "actor_id", "expected_version")


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, LandmarkPose):
        return {f: getattr(v, f) for f, _ in LANDMARK_POSE_FIELDS}
    if isinstance(v, datetime):
        return v.isoformat().replace("+00:00", "Z")
    return v


def record_of(rec: RecordedEvent) -> dict[str, Any]:
    """The flat, JSON-serialisable record of a recorded event (envelope first, then payload)."""
    out: dict[str, Any] = {
        "seq": rec.seq,
        "event_type": rec.event_type,
        "event_id": rec.event_id,
        "stream_id": rec.stream_id,
        "stream_version": rec.stream_version,
        "occurred_at": _jsonable(rec.occurred_at),
        "recorded_at": _jsonable(rec.recorded_at),
        "actor_kind": str(rec.actor_kind),
        "actor_id": rec.actor_id,
        "schema_version": rec.schema_version,
    }
    for k, v in rec.event.payload().items():
        out[k] = _jsonable(v)
    return out


def _parse_time(name: str, v: Any, problems: list) -> Any:
    if isinstance(v, str):
        try:
            return datetime.fromisoformat(v)
        except ValueError:
            problems.append((name, v, "not an ISO 8601 timestamp"))
            return None
    return v


def envelope_from_record(record: dict[str, Any], *, where: str = "record") -> Envelope:
    """Build and validate the envelope + event of one flat record.

    Raises:
        EventValidationError: every problem of the record, named by field and value.
    """
    if not isinstance(record, dict):
        raise EventValidationError(f"{where}: expected a JSON object, got {record!r}")
    problems: list[tuple[str, object, str]] = []
    try:
        cls = event_type_named(record.get("event_type"))
    except EventValidationError as err:
        raise EventValidationError(f"{where}: {err}", err.problems) from None
    sv = record.get("schema_version", SCHEMA_VERSION)
    if sv != SCHEMA_VERSION:
        problems.append(("schema_version", sv, f"this store writes and reads version {SCHEMA_VERSION}"))
    payload_names = {c.name for c in cls.columns}
    known = payload_names | set(_ENVELOPE_IN) | set(_ASSIGNED) | {"event_type", "schema_version"}
    problems += [(k, record[k], f"unknown field of {cls.event_type}") for k in record if k not in known]
    required = {f.name for f in cls._specs if not f.has_default}
    problems += [(k, None, "is required") for k in sorted(required - record.keys())]
    occurred = _parse_time("occurred_at", record.get("occurred_at"), problems)
    if occurred is not None:
        check_timestamp("occurred_at", occurred, problems)
    elif "occurred_at" not in record:
        problems.append(("occurred_at", None, "is required"))
    if problems or occurred is None:  # (a missing or bad occurred_at is one of the problems)
        raise EventValidationError.from_problems(f"{where} ({cls.event_type})", problems)
    given: Any = record.get  # a field as given, None when absent: the envelope checks each
    try:
        event = cls(**{k: record[k] for k in payload_names if k in record})
        return Envelope(
            event=event,
            event_id=given("event_id"),
            occurred_at=occurred,
            actor_kind=given("actor_kind"),
            actor_id=given("actor_id"),
            stream_id=record.get("stream_id") or "",
            expected_version=record.get("expected_version"),
        )
    except ValidationError as err:
        raise EventValidationError(f"{where}: {err}", err.problems) from None
