"""The base of every event type: field-spec derivation, construction-time validation, registry.

An event type is a frozen slotted dataclass decorated with `@event_type`. Its fields ARE its
payload columns (same names in Python, Parquet, SQL and JSON lines); the decorator derives the
column spec from the annotations, `Annotated[type, "one-line doc"]` (the doc goes to
docs/events.md):

| annotation                      | column type       |
| ------------------------------- | ----------------- |
| `str`, a `Literal[...]` of str  | string            |
| a StrEnum of `words`            | string (one of its values) |
| `float` / `int` / `bool`        | float64 / int64 / bool |
| `tuple[str, ...]`               | list<string>      |
| `tuple[float, ...]`             | list<float64>     |
| `tuple[LandmarkPose, ...]`      | list<struct<landmark_id, dim_x, dim_y, dim_z, x .. qw>> |
| `X | None`                      | the same, nullable |

Validation at construction (every problem listed at once, naming the event, field and value):
strings are strings and `*_id` fields are non-empty, `Literal` and StrEnum fields hold one of their words,
numbers are finite, `qx, qy, qz, qw` fields form a unit quaternion within
`pbd_model.events.words.QUATERNION_NORM_TOLERANCE` and are stored normalised (as the README says;
one within 1e-12 of unit norm is left bit for bit), plus each type's own rules (`_check`).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar, Final, Literal, SupportsFloat, TypedDict, TypeVar

import numpy as np

from pbd_model.errors import ValidationError, did_you_mean
from pbd_model.events.schema import ENVELOPE_COLUMNS, Column, ColumnType
from pbd_model.events.words import POSE_COLUMNS, QUATERNION_NORM_TOLERANCE

__all__ = [
    "EVENT_TYPES",
    "POSE_FIELDS",
    "EntityKind",
    "Event",
    "EventValidationError",
    "LandmarkPose",
    "PoseFields",
    "event_type",
    "event_type_named",
    "pose_fields",
    "snake_case",
]

POSE_FIELDS: Final = POSE_COLUMNS  # the pose fields of an event (`words.POSE_COLUMNS`)


class PoseFields(TypedDict):
    """The pose fields of an event as keyword arguments (`StepMoved(..., **pose_fields(p))`)."""

    x: float
    y: float
    z: float
    qx: float
    qy: float
    qz: float
    qw: float


def pose_fields(pose: Iterable[SupportsFloat]) -> PoseFields:
    """The event fields of one (7,) pose `x, y, z, qx, qy, qz, qw` [m, unit quaternion]."""
    x, y, z, qx, qy, qz, qw = (float(v) for v in pose)
    return PoseFields(x=x, y=y, z=z, qx=qx, qy=qy, qz=qz, qw=qw)
_QUAT_FIELDS: Final = ("qx", "qy", "qz", "qw")
_NUMBER = (int, float, np.integer, np.floating)


class EventValidationError(ValidationError):
    """An event (or a batch of them) breaks a rule; the message names event, field and value."""


class EntityKind(StrEnum):
    """Kinds of ids that events create and reference (checked by `ReferenceIndex`)."""

    STUDY = "study"
    SCENE = "scene"
    DEMONSTRATION = "demonstration"
    STEP = "step"  # keyed by (demo_id, step_id)
    SCENARIO = "scenario"
    TASK = "task"
    SESSION = "session"


def snake_case(name: str) -> str:
    """`StepRecorded` -> `step_recorded` (the SQL view name of an event type)."""
    out = []
    for i, ch in enumerate(name):
        if ch.isupper() and i:
            out.append("_")
        out.append(ch.lower())
    return "".join(out)


def _is_number(v: object) -> bool:
    return isinstance(v, _NUMBER) and not isinstance(v, bool | np.bool_)


@dataclass(frozen=True, slots=True)
class _FieldSpec:
    name: str
    type: ColumnType
    nullable: bool
    choices: tuple[str, ...] | None
    doc: str
    has_default: bool


def _spec_of(name: str, hint: Any, doc: str, has_default: bool) -> _FieldSpec:
    nullable = False
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"field {name}: only `X | None` unions are supported, got {hint}")
        nullable, hint = True, args[0]
        origin = typing.get_origin(hint)
    choices = None
    if hint is str:
        ctype = ColumnType.STRING
    elif origin is Literal:
        ctype, choices = ColumnType.STRING, tuple(typing.get_args(hint))
    elif isinstance(hint, type) and issubclass(hint, StrEnum):  # a word of `words`: its values
        ctype, choices = ColumnType.STRING, tuple(m.value for m in hint)
    elif hint is bool:
        ctype = ColumnType.BOOL
    elif hint is int:
        ctype = ColumnType.INT64
    elif hint is float:
        ctype = ColumnType.FLOAT64
    elif origin is tuple and typing.get_args(hint)[1:] == (Ellipsis,):
        elem = typing.get_args(hint)[0]
        ctype = {
            str: ColumnType.STRING_LIST,
            float: ColumnType.FLOAT64_LIST,
            LandmarkPose: ColumnType.LANDMARK_LIST,
        }.get(elem)
        if ctype is None:
            raise TypeError(f"field {name}: unsupported tuple element {elem}")
    else:
        raise TypeError(f"field {name}: unsupported annotation {hint}")
    return _FieldSpec(name, ctype, nullable, choices, doc, has_default)


INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def is_text(v: str) -> bool:
    """True when `v` can be stored (encoded as UTF-8): no lone surrogate from a JSON escape."""
    if v.isascii():
        return True
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _short(v: Any) -> Any:
    """A value as an error message shows it: a huge integer by its digit count."""
    if isinstance(v, int) and abs(v) > 10**30:
        return f"<an integer of {len(str(abs(v)))} digits>"
    return v


def _check_field(spec: _FieldSpec, v: Any, problems: list) -> Any:
    """Check one value against its spec; return the value coerced to its canonical Python form."""
    name, t = spec.name, spec.type
    if v is None:
        if not spec.nullable:
            problems.append((name, v, "is required"))
        return v
    if t is ColumnType.STRING:
        if not isinstance(v, str):
            problems.append((name, v, "must be a string"))
        elif not is_text(v):
            problems.append((name, v, "must be valid Unicode text (a lone surrogate is not)"))
        elif spec.choices is not None and v not in spec.choices:
            problems.append((name, v, f"must be one of {', '.join(spec.choices)}"))
        elif not v and name.endswith("_id"):
            problems.append((name, v, "must be a non-empty id"))
        return v
    if t is ColumnType.FLOAT64:
        if not _is_number(v):
            problems.append((name, v, "must be a number"))
            return v
        f = float(v)
        if not math.isfinite(f):
            problems.append((name, v, "must be finite"))
        return f
    if t is ColumnType.INT64:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            problems.append((name, v, "must be an integer"))
            return v
        if not INT64_MIN <= int(v) <= INT64_MAX:
            problems.append((name, _short(v), "must fit in 64 bits (-2**63 .. 2**63-1)"))
            return v
        return int(v)
    if t is ColumnType.BOOL:
        if not isinstance(v, bool | np.bool_):
            problems.append((name, v, "must be true or false"))
            return v
        return bool(v)
    if not isinstance(v, list | tuple):
        problems.append((name, v, "must be a list"))
        return v
    if t is ColumnType.STRING_LIST:
        bad = [x for x in v if not isinstance(x, str) or not x or not is_text(x)]
        if bad:
            problems.append((name, bad[0], "every element must be a non-empty string"))
        return tuple(v)
    if t is ColumnType.FLOAT64_LIST:
        if not all(_is_number(x) for x in v):
            problems.append((name, v, "every element must be a number"))
            return tuple(v)
        out = tuple(float(x) for x in v)
        bad_i = [i for i, x in enumerate(out) if not math.isfinite(x)]
        if bad_i:
            problems.append((f"{name}[{bad_i[0]}]", out[bad_i[0]], "must be finite"))
        return out
    # LANDMARK_LIST: LandmarkPose values or mappings with its fields
    out = []
    for i, x in enumerate(v):
        if isinstance(x, LandmarkPose):
            out.append(x)
        elif isinstance(x, dict):
            try:
                out.append(LandmarkPose(**x))
            except TypeError as err:
                problems.append((f"{name}[{i}]", x, f"not a landmark pose ({err})"))
            except ValidationError as err:
                problems.extend((f"{name}[{i}].{f}", val, r) for f, val, r in err.problems)
        else:
            problems.append((f"{name}[{i}]", x, "must be a landmark pose"))
    return tuple(out)


_UNIT_NORM_EPS = 1e-12  # [-] a norm this close to 1 is unit to float precision: left as is
# (so normalising is idempotent: a normalised quaternion read back is not changed again)


def _check_quaternion(obj: Any, problems: list, prefix: str = "") -> None:
    q = [getattr(obj, f) for f in _QUAT_FIELDS]
    if not all(isinstance(c, float) and math.isfinite(c) for c in q):
        return  # already reported as a field problem
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        problems.append((
            f"{prefix}qx,qy,qz,qw", q,
            f"quaternion norm {norm:.6g}, expected 1 +/- {QUATERNION_NORM_TOLERANCE:g}",
        ))
    elif abs(norm - 1.0) > _UNIT_NORM_EPS:  # within tolerance: stored normalised
        for f, c in zip(_QUAT_FIELDS, q, strict=True):
            object.__setattr__(obj, f, c / norm)


def _validate(obj: Any, specs: tuple[_FieldSpec, ...]) -> list[tuple[str, object, str]]:
    problems: list[tuple[str, object, str]] = []
    for spec in specs:
        v = getattr(obj, spec.name)
        nv = _check_field(spec, v, problems)
        if nv is not v:
            object.__setattr__(obj, spec.name, nv)
    if all(hasattr(obj, f) for f in _QUAT_FIELDS):
        _check_quaternion(obj, problems)
    return problems


def _specs_for(cls: type) -> tuple[_FieldSpec, ...]:
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        hint, doc = hints[f.name], ""
        if typing.get_origin(hint) is typing.Annotated:
            hint, *extras = typing.get_args(hint)
            doc = " ".join(str(e) for e in extras)
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out.append(_spec_of(f.name, hint, doc, has_default))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class LandmarkPose:
    """One landmark in a scene or scenario: id, bounding-box dimensions and pose in the base frame.

    `dim_x, dim_y, dim_z` [m] are the box's extents along the landmark's own x, y, z axes (the
    papers' length, width, height); the pose `x .. qw` [m, unit quaternion] is the box centre
    in the robot base frame.
    """

    landmark_id: str
    dim_x: float
    dim_y: float
    dim_z: float
    x: float
    y: float
    z: float
    qx: float
    qy: float
    qz: float
    qw: float

    _specs: ClassVar[tuple[_FieldSpec, ...]] = ()

    def __post_init__(self) -> None:
        problems = _validate(self, type(self)._specs)
        for name in ("dim_x", "dim_y", "dim_z"):
            v = getattr(self, name)
            if isinstance(v, float) and math.isfinite(v) and v < 0:
                problems.append((name, v, "a dimension must be >= 0 [m]"))
        if problems:
            raise EventValidationError.from_problems(
                f"landmark {self.landmark_id!r}", problems
            )

    @property
    def pose(self) -> np.ndarray:
        """The (7,) pose `x, y, z, qx, qy, qz, qw` in the base frame."""
        return np.array([getattr(self, f) for f in POSE_FIELDS], dtype=np.float64)


LandmarkPose._specs = _specs_for(LandmarkPose)


class Event:
    """Base of every event type (frozen slotted dataclasses decorated with `@event_type`).

    Class attributes each type sets:
        stream_field: the payload field whose value is the default `stream_id`.
        key_fields: the fields that name the event in error messages.
        creates / references: (EntityKind, fields) pairs checked by `ReferenceIndex`; a
            `None` field value skips the check (an optional reference).
    """

    __slots__ = ()

    event_type: ClassVar[str] = ""
    view_name: ClassVar[str] = ""
    stream_field: ClassVar[str] = ""
    key_fields: ClassVar[tuple[str, ...]] = ()
    creates: ClassVar[tuple[tuple[EntityKind, tuple[str, ...]], ...]] = ()
    references: ClassVar[tuple[tuple[EntityKind, tuple[str, ...]], ...]] = ()
    columns: ClassVar[tuple[Column, ...]] = ()
    _specs: ClassVar[tuple[_FieldSpec, ...]] = ()

    def __post_init__(self) -> None:
        problems = _validate(self, type(self)._specs)
        if not problems:
            problems.extend(self._check())
        if problems:
            raise EventValidationError.from_problems(self.describe(), problems)

    def _check(self) -> list[tuple[str, object, str]]:
        """Type-specific rules, run once the fields are individually valid."""
        return []

    @property
    def stream_id(self) -> str:
        """The default stream (aggregate) of this event: the value of `stream_field`."""
        return getattr(self, self.stream_field)

    def describe(self) -> str:
        """`StepRecorded(demo_id='d1', step_id='s3')`: how errors name this event."""
        keys = ", ".join(f"{k}={getattr(self, k, None)!r}" for k in self.key_fields)
        return f"{self.event_type}({keys})"

    def payload(self) -> dict[str, Any]:
        """The payload as a dict of column name -> Python value (LandmarkPose kept as values)."""
        return {s.name: getattr(self, s.name) for s in self._specs}


EVENT_TYPES: dict[str, type[Event]] = {}
_ENVELOPE_NAMES: Final = frozenset(c.name for c in ENVELOPE_COLUMNS) | {"expected_version"}

E = TypeVar("E", bound=type[Event])


def event_type(
    *, stream: str, keys: tuple[str, ...], creates=(), references=()
) -> Callable[[E], E]:
    """Register a frozen slotted dataclass as an event type (apply above `@dataclass`)."""

    def register(cls: E) -> E:
        name = cls.__name__
        if name in EVENT_TYPES:
            raise TypeError(f"event type {name} registered twice")
        specs = _specs_for(cls)
        clash = _ENVELOPE_NAMES & {s.name for s in specs}
        if clash:
            raise TypeError(f"{name}: payload fields clash with the envelope: {sorted(clash)}")
        cls.event_type = name
        cls.view_name = snake_case(name)
        cls.stream_field = stream
        cls.key_fields = keys
        cls.creates = tuple(creates)
        cls.references = tuple(references)
        cls._specs = specs
        cls.columns = tuple(Column(s.name, s.type, s.nullable, s.doc) for s in specs)
        EVENT_TYPES[name] = cls
        return cls

    return register


def event_type_named(name: object) -> type[Event]:
    """The registered type called `name` (CamelCase or its snake_case view name).

    Raises:
        EventValidationError: unknown name (the message lists the known ones).
    """
    if not isinstance(name, str):
        raise EventValidationError.from_problems(
            "event", [("event_type", name, "must be a string naming an event type")])
    cls = EVENT_TYPES.get(name)
    if cls is None:
        cls = next((c for c in EVENT_TYPES.values() if c.view_name == name), None)
    if cls is None:
        # suggest names of the spelling asked in: view names for a snake_case name, else types
        spelled = [c.view_name for c in EVENT_TYPES.values()] if name.islower() else list(EVENT_TYPES)
        raise EventValidationError.from_problems(
            "event", [("event_type", name,
                       f"unknown; {did_you_mean(name, spelled)}"
                       f"known types: {', '.join(sorted(EVENT_TYPES))}")]
        )
    return cls
