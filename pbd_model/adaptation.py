"""PbD+A edits (the adaptation paper, section III-C): values that turn a demonstration into a new one.

Each edit is a frozen value of strings and floats (plus, for the edits that keep absolute poses,
the `Scenario` they keep them in) with a `gesture_id`: the edits one user gesture makes share it,
so effort is counted per gesture as in the paper's Table I (`count_gestures`). `edit.apply(demo)`
returns a new `Demonstration` (same id); `apply_edits` replays a stored sequence; `to_record` /
`edit_from_record` give the flat form the event store persists.

Decisions:
- Duplicate appends the copies to the end of their arm, in the order given, under new ids that
  the edit carries (so a replay produces the same ids; `fresh_step_ids` proposes them). A copy
  keeps its original's frame, except that a frame naming another step copied by the same edit is
  redirected to that copy: a copied group stays a group and does not hang off the original.
- Delete never refuses and needs no scenario: a step relative to a deleted step takes the deleted
  step's frame, and its pose becomes T_frame_deleted * T_deleted_step, so its absolute pose is
  unchanged in every scenario (chains through several deleted steps collapse the same way).
- Change frame, group and move group keep absolute poses in one scenario: the one given, else the
  demonstration's recorded scene (its landmarks as recorded). In another scenario the result
  differs wherever the old and new frames move differently, which is the point of changing it.
- `ChangeFrame.to_predecessor` builds the paper's default step frame (the step before it) with
  the predecessor's id fixed in the edit, so a later reorder does not silently change it.
- Group takes a run of consecutive steps of one arm; the first keeps its frame (the anchor), each
  other step becomes relative to its predecessor (`FrameRef.step(previous id)`).
- Move group applies one rigid motion in the base frame to the steps listed: a translation
  (dx, dy, dz) [m] along base axes and a rotation (droll, dpitch, dyaw) [rad, fixed-axis X-Y-Z]
  about the first listed step's absolute position. Steps that hang off a moved step through step
  frames move with it (their local poses are unchanged), as in the paper ("the other poses that
  are relative to this one will also move"); the offsets between moved steps are kept exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any, ClassVar, Final

import numpy as np

from pbd_model.action import (
    Arm,
    Demonstration,
    EmptyDemonstration,
    FrameCycle,
    FrameKind,
    FrameRef,
    Scenario,
    Step,
    resolve,
)
from pbd_model.errors import ValidationError
from pbd_model.geometry import compose, from_xyz_rpy, identity, relative
from pbd_model.landmarks import UnknownLandmark

__all__ = [
    "EDIT_TYPES",
    "ChangeFrame",
    "Delete",
    "Duplicate",
    "Edit",
    "EditKind",
    "Group",
    "InvalidEdit",
    "MoveGroup",
    "Reorder",
    "SetPose",
    "apply_edits",
    "count_gestures",
    "edit_from_record",
    "fresh_step_ids",
    "gestures",
]


class EditKind(StrEnum):
    DUPLICATE = "duplicate"
    DELETE = "delete"
    REORDER = "reorder"
    SET_POSE = "set_pose"
    CHANGE_FRAME = "change_frame"
    GROUP = "group"
    MOVE_GROUP = "move_group"


class InvalidEdit(ValidationError):
    """An edit that is malformed or does not fit the demonstration it is applied to."""


# --------------------------------------------------------------------------- field checks


def _ids(name: str, value: object, problems: list, *, min_len: int = 1) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Iterable):
        problems.append((name, value, "expected a sequence of step ids"))
        return ()
    ids = tuple(value)
    bad = [v for v in ids if not isinstance(v, str) or not v]
    if bad:
        problems.append((name, list(ids), "every id must be a non-empty string"))
    if len(ids) < min_len:
        problems.append((name, list(ids), f"expected at least {min_len} step id(s)"))
    dup = sorted({v for v in ids if ids.count(v) > 1 and isinstance(v, str)})
    if dup:
        problems.append((name, dup, "ids appear more than once"))
    return ids


def _gesture(value: object, problems: list) -> None:
    if not isinstance(value, str) or not value:
        problems.append(("gesture_id", value, "must be a non-empty string"))


def _finite(names: Sequence[str], values: Sequence[object], problems: list, unit: str) -> tuple[float, ...]:
    out = []
    for n, v in zip(names, values, strict=True):
        if (isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer)
                or not math.isfinite(v)):
            problems.append((n, v, f"must be a finite number [{unit}]"))
            out.append(0.0)
        else:
            out.append(float(v))
    return tuple(out)


def _scenario(value: object, problems: list) -> None:
    if value is not None and not isinstance(value, Scenario):
        problems.append(("scenario", repr(value)[:60], "expected a Scenario or None (the recorded scene)"))


def _raise(edit: object, problems: list) -> None:
    if problems:
        raise InvalidEdit.from_problems(f"{type(edit).__name__} edit", problems)


def _require(demo: Demonstration, edit: _EditBase, name: str, ids: Iterable[str]) -> None:
    known = set(demo.step_ids)
    missing = [i for i in ids if i not in known]
    if missing:
        raise InvalidEdit(
            f"{edit.kind.value} edit (gesture {edit.gesture_id!r}) on demonstration {demo.id!r}: "
            f"{name}={missing!r}: no such step; steps: {list(demo.step_ids)}"
        )


def _reference(demo: Demonstration, scenario: Scenario | None) -> Scenario:
    return scenario if scenario is not None else demo.recorded_scenario()


def _rebuild(demo: Demonstration, replace: Mapping[str, Step]) -> Demonstration:
    return demo.with_steps([replace.get(s.id, s) for s in demo.all_steps])


# --------------------------------------------------------------------------- edits


class _EditBase:
    """Shared behaviour of edits; each edit is a frozen dataclass with a `gesture_id`."""

    __slots__ = ()
    kind: ClassVar[EditKind]
    gesture_id: str

    def apply(self, demo: Demonstration) -> Demonstration:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_record(self) -> dict[str, object]:
        """A flat mapping of strings, floats and lists of them, with `kind`."""
        rec: dict[str, object] = {"kind": self.kind.value}
        for f in fields(self):  # type: ignore[arg-type]  # every concrete Edit is a dataclass, not the base
            name = f.name
            value = getattr(self, name)
            if name == "scenario":
                rec.update(_scenario_record(value))
            elif isinstance(value, FrameRef):
                rec["frame_kind"] = value.kind.value
                rec["frame_target"] = value.target
            elif isinstance(value, tuple):
                rec[name] = list(value)
            elif isinstance(value, StrEnum):
                rec[name] = value.value
            else:
                rec[name] = value
        return rec


def _scenario_record(scenario: Scenario | None) -> dict[str, object]:
    if scenario is None:
        return {"scenario_id": "", "scenario_landmark_ids": [], "scenario_landmark_poses": []}
    arrays = scenario.pose_arrays()
    return {
        "scenario_id": scenario.id,
        "scenario_landmark_ids": list(arrays),
        "scenario_landmark_poses": [arrays[k].tolist() for k in arrays],
    }


@dataclass(frozen=True, slots=True)
class Duplicate(_EditBase):
    """Copy steps to the end of their arms under `new_ids` (one new id per copied step)."""

    kind: ClassVar[EditKind] = EditKind.DUPLICATE
    step_ids: tuple[str, ...]
    new_ids: tuple[str, ...]
    gesture_id: str

    def __post_init__(self) -> None:
        p: list = []
        object.__setattr__(self, "step_ids", _ids("step_ids", self.step_ids, p))
        object.__setattr__(self, "new_ids", _ids("new_ids", self.new_ids, p))
        if len(self.step_ids) != len(self.new_ids):
            p.append(
                ("new_ids", list(self.new_ids), f"expected {len(self.step_ids)} ids, one per copied step")
            )
        overlap = sorted(set(self.step_ids) & set(self.new_ids))
        if overlap:
            p.append(("new_ids", overlap, "a copy needs an id different from every copied step"))
        _gesture(self.gesture_id, p)
        _raise(self, p)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_ids", self.step_ids)
        taken = sorted(set(self.new_ids) & set(demo.step_ids))
        if taken:
            raise InvalidEdit(
                f"duplicate edit (gesture {self.gesture_id!r}) on demonstration {demo.id!r}: "
                f"new_ids={taken!r}: already used by steps of the demonstration"
            )
        rename = dict(zip(self.step_ids, self.new_ids, strict=True))
        by_arm = {arm: list(demo.arm_steps(arm)) for arm in Arm}
        for sid in self.step_ids:
            s = demo.step(sid)
            frame = s.frame
            if frame.kind is FrameKind.STEP and frame.target in rename:
                frame = FrameRef.step(rename[frame.target])
            by_arm[s.arm].append(Step(rename[sid], s.arm, s.pose_array(), frame, s.gripper, s.joints))
        return demo.with_steps(by_arm)


@dataclass(frozen=True, slots=True)
class Delete(_EditBase):
    """Remove steps; steps relative to a removed step keep their absolute pose (module doc)."""

    kind: ClassVar[EditKind] = EditKind.DELETE
    step_ids: tuple[str, ...]
    gesture_id: str

    def __post_init__(self) -> None:
        p: list = []
        object.__setattr__(self, "step_ids", _ids("step_ids", self.step_ids, p))
        _gesture(self.gesture_id, p)
        _raise(self, p)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_ids", self.step_ids)
        gone = set(self.step_ids)
        if gone >= set(demo.step_ids):
            raise EmptyDemonstration(
                f"delete edit (gesture {self.gesture_id!r}) on demonstration {demo.id!r}: "
                f"step_ids={list(self.step_ids)!r}: would delete every step; a demonstration needs "
                "at least one step"
            )
        kept: list[Step] = []
        for s in demo.all_steps:
            if s.id in gone:
                continue
            frame, local = s.frame, s.pose_array()
            while frame.kind is FrameKind.STEP and frame.target in gone:
                parent = demo.step(frame.target)
                local = compose(parent.pose_array(), local)
                frame = parent.frame
            kept.append(s if frame == s.frame else Step(s.id, s.arm, local, frame, s.gripper, s.joints))
        return demo.with_steps(kept)


@dataclass(frozen=True, slots=True)
class Reorder(_EditBase):
    """Put the steps of one arm in a new order (`order`: a permutation of that arm's step ids)."""

    kind: ClassVar[EditKind] = EditKind.REORDER
    arm: Arm
    order: tuple[str, ...]
    gesture_id: str

    def __post_init__(self) -> None:
        p: list = []
        try:
            object.__setattr__(self, "arm", Arm(self.arm))
        except ValueError:
            p.append(("arm", self.arm, f"expected one of {[a.value for a in Arm]}"))
        object.__setattr__(self, "order", _ids("order", self.order, p))
        _gesture(self.gesture_id, p)
        _raise(self, p)

    def apply(self, demo: Demonstration) -> Demonstration:
        current = [s.id for s in demo.arm_steps(self.arm)]
        if sorted(current) != sorted(self.order):
            raise InvalidEdit(
                f"reorder edit (gesture {self.gesture_id!r}) on demonstration {demo.id!r}: "
                f"order={list(self.order)!r}: expected a permutation of the {self.arm.value} arm's "
                f"steps {current!r}"
            )
        by_arm = {arm: list(demo.arm_steps(arm)) for arm in Arm}
        by_arm[self.arm] = [demo.step(sid) for sid in self.order]
        return demo.with_steps(by_arm)


@dataclass(frozen=True, slots=True)
class SetPose(_EditBase):
    """Set a step's pose in its own frame: position [m] and fixed-axis X-Y-Z roll, pitch, yaw [rad]."""

    kind: ClassVar[EditKind] = EditKind.SET_POSE
    step_id: str
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    gesture_id: str

    def __post_init__(self) -> None:
        p: list = []
        _ids("step_id", (self.step_id,), p)
        m = _finite(("x", "y", "z"), (self.x, self.y, self.z), p, "m")
        r = _finite(("roll", "pitch", "yaw"), (self.roll, self.pitch, self.yaw), p, "rad")
        _gesture(self.gesture_id, p)
        _raise(self, p)
        for name, v in zip(("x", "y", "z", "roll", "pitch", "yaw"), m + r, strict=True):
            object.__setattr__(self, name, v)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_id", (self.step_id,))
        s = demo.step(self.step_id)
        local = from_xyz_rpy([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])
        return _rebuild(demo, {s.id: s.with_pose(local)})


@dataclass(frozen=True, slots=True)
class ChangeFrame(_EditBase):
    """Make a step relative to another frame, keeping its absolute pose in `scenario`."""

    kind: ClassVar[EditKind] = EditKind.CHANGE_FRAME
    step_id: str
    frame: FrameRef
    gesture_id: str
    scenario: Scenario | None = None

    def __post_init__(self) -> None:
        p: list = []
        _ids("step_id", (self.step_id,), p)
        if not isinstance(self.frame, FrameRef):
            p.append(("frame", self.frame, "expected a FrameRef"))
        elif self.frame.kind is FrameKind.STEP and self.frame.target == self.step_id:
            p.append(("frame", self.frame.label, "a step cannot be relative to itself"))
        _gesture(self.gesture_id, p)
        _scenario(self.scenario, p)
        _raise(self, p)

    @classmethod
    def to_predecessor(
        cls, demo: Demonstration, step_id: str, gesture_id: str, scenario: Scenario | None = None
    ) -> ChangeFrame:
        """The default step frame of PbD+A: relative to the step before it in its arm's order.

        The predecessor's id is fixed in the edit now, so a later reorder does not change it.

        Raises:
            InvalidEdit: an unknown step, or the first step of its arm (it has no predecessor).
        """
        try:
            prev = demo.predecessor(step_id)
        except ValidationError as err:
            raise InvalidEdit(f"change_frame edit (gesture {gesture_id!r}): {err}") from None
        if prev is None:
            raise InvalidEdit(
                f"change_frame edit (gesture {gesture_id!r}) on demonstration {demo.id!r}: "
                f"step_id={step_id!r}: the first step of its arm has no predecessor"
            )
        return cls(step_id, FrameRef.step(prev.id), gesture_id, scenario)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_id", (self.step_id,))
        f = self.frame
        where = f"change_frame edit (gesture {self.gesture_id!r}) on demonstration {demo.id!r}"
        if f.kind is FrameKind.STEP:
            _require(demo, self, "frame", (f.target,))
            if f.target in demo.descendants(self.step_id):
                raise FrameCycle(
                    f"{where}: frame={f.label!r}: step {f.target!r} is itself relative to "
                    f"{self.step_id!r}, so the frames would form a cycle"
                )
        ref = _reference(demo, self.scenario)
        absolute = resolve(demo, ref)
        step = demo.step(self.step_id)
        target_abs = absolute[demo.index_of(self.step_id)]
        if f.kind is FrameKind.BASE:
            parent_abs = identity()
        elif f.kind is FrameKind.LANDMARK:
            demo.landmark(f.target)  # known to the demonstration, else UnknownLandmark
            if f.target not in ref.landmark_poses:
                raise UnknownLandmark(
                    f"{where}: frame={f.label!r}: scenario {ref.id!r} does not place landmark {f.target!r}"
                )
            parent_abs = ref.landmark_poses[f.target].as_array()
        else:
            parent_abs = absolute[demo.index_of(f.target)]
        local = relative(parent_abs, target_abs)
        return _rebuild(demo, {step.id: step.with_pose(local, f)})


@dataclass(frozen=True, slots=True)
class Group(_EditBase):
    """Make each step of a consecutive run (one arm) after the first relative to its predecessor,
    keeping absolute poses in `scenario`; the first (the anchor) keeps its frame."""

    kind: ClassVar[EditKind] = EditKind.GROUP
    step_ids: tuple[str, ...]
    gesture_id: str
    scenario: Scenario | None = None

    def __post_init__(self) -> None:
        p: list = []
        object.__setattr__(self, "step_ids", _ids("step_ids", self.step_ids, p, min_len=2))
        _gesture(self.gesture_id, p)
        _scenario(self.scenario, p)
        _raise(self, p)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_ids", self.step_ids)
        where = f"group edit (gesture {self.gesture_id!r}) on demonstration {demo.id!r}"
        first = demo.step(self.step_ids[0])
        seq = [s.id for s in demo.arm_steps(first.arm)]
        start = seq.index(first.id)
        if tuple(seq[start:start + len(self.step_ids)]) != self.step_ids:
            raise InvalidEdit(
                f"{where}: step_ids={list(self.step_ids)!r}: expected consecutive steps of one arm in "
                f"order; the {first.arm.value} arm's order is {seq!r}"
            )
        anchor_chain = {first.id}
        s = first
        while s.frame.kind is FrameKind.STEP:
            anchor_chain.add(s.frame.target)
            s = demo.step(s.frame.target)
        loop = [sid for sid in self.step_ids[1:] if sid in anchor_chain]
        if loop:
            raise FrameCycle(
                f"{where}: step_ids={list(self.step_ids)!r}: the anchor {first.id!r} is relative to "
                f"{loop!r}, so grouping would form a cycle"
            )
        absolute = resolve(demo, _reference(demo, self.scenario))
        idx = np.array([demo.index_of(sid) for sid in self.step_ids])
        local = relative(absolute[idx[:-1]], absolute[idx[1:]])
        replace = {
            sid: demo.step(sid).with_pose(local[k], FrameRef.step(self.step_ids[k]))
            for k, sid in enumerate(self.step_ids[1:])
        }
        return _rebuild(demo, replace)


@dataclass(frozen=True, slots=True)
class MoveGroup(_EditBase):
    """Move steps rigidly in base: translate by (dx, dy, dz) [m] along base axes and rotate by
    (droll, dpitch, dyaw) [rad] about the first listed step's absolute position (module doc)."""

    kind: ClassVar[EditKind] = EditKind.MOVE_GROUP
    step_ids: tuple[str, ...]
    dx: float
    dy: float
    dz: float
    droll: float
    dpitch: float
    dyaw: float
    gesture_id: str
    scenario: Scenario | None = None

    def __post_init__(self) -> None:
        p: list = []
        object.__setattr__(self, "step_ids", _ids("step_ids", self.step_ids, p))
        m = _finite(("dx", "dy", "dz"), (self.dx, self.dy, self.dz), p, "m")
        r = _finite(("droll", "dpitch", "dyaw"), (self.droll, self.dpitch, self.dyaw), p, "rad")
        _gesture(self.gesture_id, p)
        _scenario(self.scenario, p)
        _raise(self, p)
        for name, v in zip(("dx", "dy", "dz", "droll", "dpitch", "dyaw"), m + r, strict=True):
            object.__setattr__(self, name, v)

    def motion_base(self, pivot_base: np.ndarray) -> np.ndarray:
        """(7,) the rigid motion D in base: T(pivot + d) * R * T(-pivot)."""
        rot = from_xyz_rpy([0.0, 0.0, 0.0, self.droll, self.dpitch, self.dyaw])
        pivot = np.asarray(pivot_base, dtype=np.float64)
        to_pivot = np.concatenate([pivot + np.array([self.dx, self.dy, self.dz]), identity()[3:]])
        from_pivot = np.concatenate([-pivot, identity()[3:]])
        return compose(compose(to_pivot, rot), from_pivot)

    def apply(self, demo: Demonstration) -> Demonstration:
        _require(demo, self, "step_ids", self.step_ids)
        absolute = resolve(demo, _reference(demo, self.scenario))
        members = set(self.step_ids)
        moved = set(members)
        for sid in self.step_ids:
            moved.update(demo.descendants(sid))
        motion = self.motion_base(absolute[demo.index_of(self.step_ids[0]), :3])
        replace: dict[str, Step] = {}
        for sid in self.step_ids:
            s = demo.step(sid)
            f = s.frame
            if f.kind is FrameKind.STEP and f.target in moved:
                continue  # its frame moves by the same motion: the local pose is unchanged
            new_abs = compose(motion, absolute[demo.index_of(sid)])
            if f.kind is FrameKind.BASE:
                parent_abs = identity()
            elif f.kind is FrameKind.LANDMARK:
                parent_abs = _reference(demo, self.scenario).landmark_poses[f.target].as_array()
            else:
                parent_abs = absolute[demo.index_of(f.target)]
            replace[sid] = s.with_pose(relative(parent_abs, new_abs))
        return _rebuild(demo, replace)


Edit = Duplicate | Delete | Reorder | SetPose | ChangeFrame | Group | MoveGroup

EDIT_TYPES: Final[Mapping[EditKind, type]] = {
    EditKind.DUPLICATE: Duplicate,
    EditKind.DELETE: Delete,
    EditKind.REORDER: Reorder,
    EditKind.SET_POSE: SetPose,
    EditKind.CHANGE_FRAME: ChangeFrame,
    EditKind.GROUP: Group,
    EditKind.MOVE_GROUP: MoveGroup,
}


# --------------------------------------------------------------------------- replay and effort


def apply_edits(demo: Demonstration, edits: Iterable[Edit]) -> Demonstration:
    """Replay edits in order. An error names the edit (index, kind, gesture) that failed."""
    for i, edit in enumerate(edits):
        try:
            demo = edit.apply(demo)
        except ValidationError as err:
            raise type(err)(
                f"edit {i} ({edit.kind.value}, gesture {edit.gesture_id!r}): {err}", err.problems
            ) from err
    return demo


def gestures(edits: Iterable[Edit]) -> list[tuple[str, tuple[Edit, ...]]]:
    """Edits grouped by gesture id, gestures in order of first appearance."""
    groups: dict[str, list[Edit]] = {}
    for e in edits:
        groups.setdefault(e.gesture_id, []).append(e)
    return [(g, tuple(es)) for g, es in groups.items()]


def count_gestures(edits: Iterable[Edit]) -> int:
    """The number of distinct gestures (the MOD count of the adaptation paper's Table I)."""
    return len({e.gesture_id for e in edits})


def fresh_step_ids(demo: Demonstration, step_ids: Sequence[str], suffix: str = "copy") -> tuple[str, ...]:
    """New ids "<id>.<suffix><k>" (smallest k >= 1 not used by the demonstration) for copies."""
    used = set(demo.step_ids)
    out = []
    for sid in step_ids:
        k = 1
        while f"{sid}.{suffix}{k}" in used:
            k += 1
        out.append(f"{sid}.{suffix}{k}")
        used.add(out[-1])
    return tuple(out)


# --------------------------------------------------------------------------- records


def edit_from_record(record: Mapping[str, Any]) -> Edit:
    """The edit of a `to_record()` mapping (the event store's payload).

    Raises:
        InvalidEdit: an unknown kind or missing fields; the edit's own validation otherwise.
    """
    kind_raw = record.get("kind")
    try:
        kind = EditKind(kind_raw)
    except ValueError:
        raise InvalidEdit(
            f"edit record: kind={kind_raw!r}: expected one of {[k.value for k in EditKind]}"
        ) from None
    cls = EDIT_TYPES[kind]
    kwargs: dict[str, Any] = {}  # the record's values, checked by the edit's constructor
    missing = []
    for f in fields(cls):
        name = f.name
        if name == "scenario":
            kwargs[name] = _scenario_from_record(record)
        elif name == "frame":
            if "frame_kind" not in record:
                missing.append("frame_kind")
                continue
            kwargs[name] = FrameRef(record["frame_kind"], record.get("frame_target", "") or "")
        elif name in record:
            v = record[name]
            kwargs[name] = tuple(v) if isinstance(v, list) else v
        else:
            missing.append(name)
    if missing:
        raise InvalidEdit(f"edit record ({kind.value}): missing fields {missing}")
    return cls(**kwargs)


def _scenario_from_record(record: Mapping[str, Any]) -> Scenario | None:
    sid = record.get("scenario_id") or ""
    if not sid:
        return None
    ids = list(record.get("scenario_landmark_ids") or [])
    poses = list(record.get("scenario_landmark_poses") or [])
    if len(ids) != len(poses):
        raise InvalidEdit(
            f"edit record: scenario_landmark_ids has {len(ids)} entries but "
            f"scenario_landmark_poses has {len(poses)}"
        )
    return Scenario(str(sid), dict(zip(ids, poses, strict=True)))

