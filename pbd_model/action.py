"""Steps, demonstrations, actions and scenarios; resolving steps to absolute base-frame poses.

A `Step` is one saved end-effector state of one arm: its pose `T_frame_gripper` in its reference
frame, the frame (`FrameRef`: the robot base, a landmark, or another step of the same arm, as
the adaptation paper adds), the gripper state and optionally the recorded joint angles.
A `Demonstration` holds the steps of each arm in execution order plus the landmarks it knows;
an `Action` is a set of demonstrations of one goal whose first is the seed; a `Scenario` is a
configuration of landmarks (`T_base_landmark` per landmark id).

Resolution follows chains of step frames: `T_base_step = T_base_frame * T_frame_step`, where the
frame of a step-relative step is itself resolved first. Frames reference steps by id, so a
reference survives reorder; a step may be relative to a later step as long as there is no cycle.
`resolve` is vectorised over scenarios: landmark poses given as (S, 7) arrays give (S, n, 7)
poses with one numpy composition per chain depth (not per step or per scenario).

Decisions: a step may only be relative to a step of the same arm (the issue's rule; the 2014 data's
"other arm" frame is not representable and its importer must say so); landmarks a demonstration
knows but no step references are kept (they were in the recorded scene) but never required when
resolving or matching.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.errors import ValidationError
from pbd_model.events.words import STEP_FRAME_KINDS, Arm, FrameKind, Gripper
from pbd_model.geometry import (
    Pose,
    as_pose_array,
    compose,
    identity,
    one_pose_or_problems,
    plain_value,
    relative,
)
from pbd_model.landmarks import (
    AUTO_RELATIVE_RADIUS_M,
    MATCH_THRESHOLD_L1_M,
    DimensionOrder,
    Landmark,
    LandmarkMatching,
    UnknownLandmark,
    landmark_frame_label,
    match_landmarks,
    nearest_landmark,
)

__all__ = [
    "ARM_ORDER",
    "Action",
    "Arm",
    "Demonstration",
    "EmptyDemonstration",
    "FrameCycle",
    "FrameKind",
    "FrameRef",
    "Gripper",
    "Scenario",
    "Step",
    "UnknownFrameReference",
    "auto_frame",
    "record_step",
    "resolve",
    "resolve_poses",
    "stack_scenarios",
    "step_frame_label",
]

FloatArray = NDArray[np.float64]


ARM_ORDER: Final = (Arm.RIGHT, Arm.LEFT)  # the order of arms in flattened step arrays


class UnknownFrameReference(ValidationError):
    """A frame names a step (or landmark) that the demonstration or scenario does not have."""


class FrameCycle(ValidationError):
    """Step frames that reference each other in a loop, so no absolute pose exists."""


class EmptyDemonstration(ValidationError):
    """A demonstration without any step."""


def step_frame_label(step_id: str) -> str:
    """The frame name of a step, as used in `Pose.frame`: "step:<id>"."""
    return f"step:{step_id}"


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True, slots=True)
class FrameRef:
    """A reference frame: the base (`target` ""), a landmark (its id) or a step (its stable id).

    Raises:
        ValidationError: an unknown kind, a base frame with a target, or a landmark/step frame
            without one.
    """

    kind: FrameKind
    target: str = ""

    def __post_init__(self) -> None:
        try:
            kind = FrameKind(self.kind)
        except ValueError:
            kind = None
        # (`previous` is an event's word, bound to a step by the fold)
        if kind is None or kind not in STEP_FRAME_KINDS:
            raise ValidationError(
                f"frame: kind={self.kind!r}: expected one of {[k.value for k in STEP_FRAME_KINDS]}"
            )
        if not isinstance(self.target, str):
            raise ValidationError(f"frame {kind.value}: target={self.target!r}: must be a string")
        if kind is FrameKind.BASE and self.target:
            raise ValidationError(f"frame base: target={self.target!r}: the base frame has no target")
        if kind is not FrameKind.BASE and not self.target:
            raise ValidationError(f"frame {kind.value}: target='': a {kind.value} frame names its id")
        object.__setattr__(self, "kind", kind)

    @classmethod
    def base(cls) -> FrameRef:
        return cls(FrameKind.BASE)

    @classmethod
    def landmark(cls, landmark_id: str) -> FrameRef:
        return cls(FrameKind.LANDMARK, landmark_id)

    @classmethod
    def step(cls, step_id: str) -> FrameRef:
        return cls(FrameKind.STEP, step_id)

    @classmethod
    def parse(cls, label: str) -> FrameRef:
        """From a label "base", "landmark:<id>" or "step:<id>" (the `Pose.frame` names)."""
        if label == FrameKind.BASE.value:
            return cls.base()
        kind, sep, target = str(label).partition(":")
        if not sep or kind not in (FrameKind.LANDMARK.value, FrameKind.STEP.value):
            raise ValidationError(
                f"frame label={label!r}: expected 'base', 'landmark:<id>' or 'step:<id>'"
            )
        return cls(FrameKind(kind), target)

    @property
    def label(self) -> str:
        """"base", "landmark:<id>" or "step:<id>"."""
        return self.kind.value if self.kind is FrameKind.BASE else f"{self.kind.value}:{self.target}"

    def __str__(self) -> str:
        return self.label


_BASE: Final = FrameRef.base()


# --------------------------------------------------------------------------- steps


@dataclass(frozen=True, slots=True, eq=False, init=False)
class Step:
    """One saved end-effector state of one arm.

    Attributes:
        id: stable step id (survives reorder, duplicate and delete; unique in a demonstration).
        arm: the arm that saves it.
        pose: T_frame_gripper, the gripper pose [m, unit quaternion] expressed in `frame`. Given
            as a `Pose` (whose `frame` must be `frame.label`) or a (7,) array; stored as a `Pose`
            with child "step:<id>".
        frame: the reference frame; when omitted, taken from a `Pose`'s frame label, else base.
        gripper: open or closed after reaching the pose.
        joints: the recorded arm joint angles [rad] in the robot's joint order, or None.

    Raises:
        ValidationError: an empty id, an unknown arm or gripper state, a pose whose frame label
            disagrees with `frame`, non-finite numbers, a quaternion off unit norm.
    """

    id: str
    arm: Arm
    pose: Pose
    frame: FrameRef
    gripper: Gripper
    joints: tuple[float, ...] | None

    # The constructor is written out (init=False): it takes more than it stores (an arm or a
    # gripper word as a string, a pose as an array, no frame: taken from the pose, else base).
    def __init__(
        self,
        id: str,
        arm: Arm | str,
        pose: Pose | ArrayLike,
        frame: FrameRef | None = None,
        gripper: Gripper | str = Gripper.OPEN,
        joints: Sequence[float] | None = None,
    ) -> None:
        where = f"step {id!r}"
        problems: list[tuple[str, object, str]] = []
        if not isinstance(id, str) or not id:
            problems.append(("id", id, "must be a non-empty string"))
        try:
            arm_word = Arm(arm)
        except ValueError:
            arm_word = None
            problems.append(("arm", arm, f"expected one of {[a.value for a in Arm]}"))
        try:
            gripper_word = Gripper(gripper)
        except ValueError:
            gripper_word = None
            problems.append(("gripper", gripper, f"expected one of {[g.value for g in Gripper]}"))
        angles: tuple[float, ...] | None = None
        if joints is not None:
            try:
                j = np.asarray(joints, dtype=np.float64)
            except (TypeError, ValueError):
                j = np.full(1, np.nan)
            if j.ndim != 1 or not np.isfinite(j).all():
                problems.append(("joints", plain_value(joints), "expected a sequence of finite angles [rad]"))
            else:
                angles = tuple(float(v) for v in j)
        if frame is not None and not isinstance(frame, FrameRef):
            problems.append(("frame", frame, "expected a FrameRef"))
            frame = None
        arr = None if isinstance(pose, Pose) else one_pose_or_problems(pose, problems)
        if isinstance(pose, Pose):
            if frame is None:
                try:
                    frame = FrameRef.parse(pose.frame)
                except ValidationError as err:
                    problems.append(("pose.frame", pose.frame, str(err)))
            elif pose.frame != frame.label:
                problems.append(
                    ("pose.frame", pose.frame,
                     f"the pose must be expressed in the step's frame {frame.label!r}")
                )
        if problems or arm_word is None or gripper_word is None:
            raise ValidationError.from_problems(where, problems)
        frame = frame or _BASE
        if arr is not None:
            pose = Pose.from_array(arr, frame.label, step_frame_label(id))
        elif isinstance(pose, Pose) and pose.child != step_frame_label(id):
            pose = pose.in_frame(frame.label, step_frame_label(id))
        object.__setattr__(self, "id", id)
        object.__setattr__(self, "arm", arm_word)
        object.__setattr__(self, "gripper", gripper_word)
        object.__setattr__(self, "joints", angles)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "pose", pose)

    def pose_array(self) -> FloatArray:
        """(7,) T_frame_gripper."""
        return self.pose.as_array()

    def with_pose(self, pose_in_frame: ArrayLike, frame: FrameRef | None = None) -> Step:
        """The same step with a new pose (7,) in `frame` (default: its current frame)."""
        return Step(self.id, self.arm, pose_in_frame, frame or self.frame, self.gripper, self.joints)

    def with_checked_pose(self, row: FloatArray) -> Step:
        """`with_pose(row)` (same frame) for a (7,) row `geometry.checked_pose_rows` marked
        valid: the same step, without validating its fields again (the fold of many moves)."""
        out = object.__new__(Step)
        for name in ("id", "arm", "frame", "gripper", "joints"):
            object.__setattr__(out, name, getattr(self, name))
        object.__setattr__(out, "pose", Pose.checked(row, self.frame.label, step_frame_label(self.id)))
        return out

    def with_id(self, step_id: str) -> Step:
        return Step(step_id, self.arm, self.pose_array(), self.frame, self.gripper, self.joints)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Step):
            return NotImplemented
        return (
            self.id == other.id
            and self.arm == other.arm
            and self.frame == other.frame
            and self.gripper == other.gripper
            and self.joints == other.joints
            and np.array_equal(self.pose.as_array(), other.pose.as_array())
        )

    # unhashable (array fields): a class that defines __eq__ gets __hash__ = None


# --------------------------------------------------------------------------- resolution plan


@dataclass(frozen=True, slots=True)
class _Plan:
    """Precomputed resolution: a table [landmarks..., base, steps...] filled level by level."""

    landmark_ids: tuple[str, ...]  # referenced landmarks, in the demonstration's landmark order
    local: FloatArray  # (n, 7) T_frame_step
    levels: tuple[tuple[NDArray[np.intp], NDArray[np.intp]], ...]  # (step idx, parent table idx)


def _build_plan(steps: Sequence[Step], landmark_order: Sequence[str], depth: Sequence[int]) -> _Plan:
    index = {s.id: i for i, s in enumerate(steps)}
    used = {s.frame.target for s in steps if s.frame.kind is FrameKind.LANDMARK}
    landmark_ids = tuple(lid for lid in landmark_order if lid in used)
    lm_index = {lid: i for i, lid in enumerate(landmark_ids)}
    base_slot = len(landmark_ids)
    offset = base_slot + 1
    parent = np.empty(len(steps), dtype=np.intp)
    for i, s in enumerate(steps):
        if s.frame.kind is FrameKind.BASE:
            parent[i] = base_slot
        elif s.frame.kind is FrameKind.LANDMARK:
            parent[i] = lm_index[s.frame.target]
        else:
            parent[i] = offset + index[s.frame.target]
    d = np.asarray(depth, dtype=np.intp)
    levels = tuple(
        (np.flatnonzero(d == k), parent[d == k]) for k in range(int(d.max()) + 1 if len(d) else 0)
    )
    local = np.stack([s.pose_array() for s in steps])
    local.setflags(write=False)
    return _Plan(landmark_ids, local, levels)


# --------------------------------------------------------------------------- demonstrations


@dataclass(frozen=True, slots=True, eq=False)
class Demonstration:
    """The steps of each arm in execution order plus the landmarks of the recorded scene.

    Attributes:
        id: the demonstration id.
        steps: arm -> steps in order. Accepts a mapping or a flat sequence of steps (grouped by
            `step.arm`, order kept). Stored as a read-only mapping with arms in `ARM_ORDER`,
            arms without steps left out.
        landmarks: the landmarks of the recorded scene (T_base_landmark as recorded), at least
            every landmark a step frame names.
        match_threshold_l1_m: the L1 dimension threshold [m] used to match its landmarks.
        dimension_order: how dimensions are compared when matching (see landmarks.py).

    Flattened arrays (`step_ids`, `local_poses`, `resolve`) list the steps arm by arm in
    `ARM_ORDER`, each arm in execution order.

    Raises:
        ValidationError: malformed fields, duplicate step or landmark ids, a step under the
            wrong arm key (every problem at once).
        EmptyDemonstration: no step at all.
        UnknownLandmark / UnknownFrameReference: a frame names a landmark or step that is not in
            the demonstration, or a step of the other arm.
        FrameCycle: step frames that loop; the message shows the loop.
    """

    id: str
    steps: Mapping[Arm, tuple[Step, ...]]
    landmarks: tuple[Landmark, ...] = ()
    match_threshold_l1_m: float = MATCH_THRESHOLD_L1_M
    dimension_order: DimensionOrder = DimensionOrder.FOOTPRINT
    _flat: tuple[Step, ...] = field(init=False, repr=False)
    _index: Mapping[str, int] = field(init=False, repr=False)
    _plan: _Plan = field(init=False, repr=False)

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores `steps` as a mapping)

        def __init__(
            self,
            id: str,
            steps: Mapping[Arm, Sequence[Step]] | Sequence[Step],
            landmarks: Sequence[Landmark] = (),
            match_threshold_l1_m: float = MATCH_THRESHOLD_L1_M,
            dimension_order: DimensionOrder | str = DimensionOrder.FOOTPRINT,
        ) -> None: ...

    def __post_init__(self) -> None:
        where = f"demonstration {self.id!r}"
        problems: list[tuple[str, object, str]] = []
        if not isinstance(self.id, str) or not self.id:
            problems.append(("id", self.id, "must be a non-empty string"))
        by_arm: dict[Arm, list[Step]] = {arm: [] for arm in ARM_ORDER}
        raw: Mapping[Arm, Sequence[Step]] | Sequence[Step] = self.steps  # as given (see __init__)
        if isinstance(raw, Mapping):
            items: Iterable[tuple[object, object]] = [(k, s) for k, seq in raw.items() for s in seq]
        else:
            items = [(None, s) for s in raw]
        for key, s in items:
            if not isinstance(s, Step):
                name = f"steps[{key}]" if key is not None else "steps"
                problems.append((name, _short(s), "expected a Step"))
                continue
            if key is not None:
                try:
                    arm_key = Arm(key)
                except ValueError:
                    problems.append(("steps key", key, f"expected one of {[a.value for a in Arm]}"))
                    continue
                if arm_key is not s.arm:
                    problems.append((f"steps[{arm_key.value}]", s.id, f"step of arm {s.arm.value!r}"))
                    continue
            by_arm[s.arm].append(s)
        flat = tuple(s for arm in ARM_ORDER for s in by_arm[arm])
        ids = [s.id for s in flat]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            problems.append(("step ids", dup, "must be unique within a demonstration"))
        landmarks = tuple(self.landmarks)
        bad_lm = [lm for lm in landmarks if not isinstance(lm, Landmark)]
        if bad_lm:
            problems.append(("landmarks", [_short(b) for b in bad_lm], "expected Landmark values"))
        lm_ids = [lm.id for lm in landmarks if isinstance(lm, Landmark)]
        dup_lm = sorted({i for i in lm_ids if lm_ids.count(i) > 1})
        if dup_lm:
            problems.append(("landmark ids", dup_lm, "must be unique"))
        thr = self.match_threshold_l1_m
        if not isinstance(thr, int | float) or not math.isfinite(thr) or thr < 0:
            problems.append(("match_threshold_l1_m", thr, "must be a finite number >= 0 [m]"))
        try:
            order = DimensionOrder(self.dimension_order)
        except ValueError:
            order = DimensionOrder.FOOTPRINT
            problems.append(
                ("dimension_order", self.dimension_order,
                 f"expected one of {[o.value for o in DimensionOrder]}")
            )
        if problems:
            raise ValidationError.from_problems(where, problems)
        if not flat:
            raise EmptyDemonstration(f"{where}: steps={{}}: a demonstration needs at least one step")

        arm_of = {s.id: s.arm for s in flat}
        known_lm = set(lm_ids)
        lm_problems: list[tuple[str, object, str]] = []
        ref_problems: list[tuple[str, object, str]] = []
        for s in flat:
            f = s.frame
            if f.kind is FrameKind.LANDMARK and f.target not in known_lm:
                lm_problems.append(
                    (f"step {s.id!r} frame", f.label, f"unknown landmark; known: {sorted(known_lm)}")
                )
            elif f.kind is FrameKind.STEP:
                if f.target not in arm_of:
                    ref_problems.append((f"step {s.id!r} frame", f.label, "no step with this id"))
                elif arm_of[f.target] is not s.arm:
                    ref_problems.append(
                        (f"step {s.id!r} frame", f.label,
                         f"a step of arm {arm_of[f.target].value!r}; frames reference steps of the same arm "
                         f"({s.arm.value!r})")
                    )
        if ref_problems or lm_problems:
            cls = UnknownLandmark if not ref_problems else UnknownFrameReference
            raise cls.from_problems(where, ref_problems + lm_problems)

        depth = _depths(flat, where)
        object.__setattr__(self, "steps", MappingProxyType(
            {arm: tuple(by_arm[arm]) for arm in ARM_ORDER if by_arm[arm]}
        ))
        object.__setattr__(self, "landmarks", landmarks)
        object.__setattr__(self, "match_threshold_l1_m", float(thr))
        object.__setattr__(self, "dimension_order", order)
        object.__setattr__(self, "_flat", flat)
        object.__setattr__(self, "_index", MappingProxyType({s.id: i for i, s in enumerate(flat)}))
        object.__setattr__(self, "_plan", _build_plan(flat, lm_ids, depth))

    # views ----------------------------------------------------------------------------------
    @property
    def arms(self) -> tuple[Arm, ...]:
        return tuple(self.steps)

    @property
    def all_steps(self) -> tuple[Step, ...]:
        """Every step, arm by arm in ARM_ORDER, each arm in order (the flattened order)."""
        return self._flat

    @property
    def step_ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self._flat)

    @property
    def local_poses(self) -> FloatArray:
        """(n, 7) read-only T_frame_step of every step in the flattened order."""
        return self._plan.local

    @property
    def referenced_landmark_ids(self) -> tuple[str, ...]:
        """Ids of the landmarks some step frame names (what resolving and matching need)."""
        return self._plan.landmark_ids

    def referenced_landmarks(self) -> tuple[Landmark, ...]:
        used = set(self._plan.landmark_ids)
        return tuple(lm for lm in self.landmarks if lm.id in used)

    def landmark(self, landmark_id: str) -> Landmark:
        for lm in self.landmarks:
            if lm.id == landmark_id:
                return lm
        raise UnknownLandmark(
            f"demonstration {self.id!r}: landmark={landmark_id!r}: unknown; known: "
            f"{[lm.id for lm in self.landmarks]}"
        )

    def index_of(self, step_id: str) -> int:
        """The flattened index of a step."""
        try:
            return self._index[step_id]
        except KeyError:
            raise UnknownFrameReference(
                f"demonstration {self.id!r}: step={step_id!r}: no step with this id; "
                f"steps: {list(self._index)}"
            ) from None

    def step(self, step_id: str) -> Step:
        return self._flat[self.index_of(step_id)]

    def arm_steps(self, arm: Arm | str) -> tuple[Step, ...]:
        return self.steps.get(Arm(arm), ())

    def predecessor(self, step_id: str) -> Step | None:
        """The step before it in its arm's order (None for the first)."""
        s = self.step(step_id)
        seq = self.steps[s.arm]
        i = next(k for k, t in enumerate(seq) if t.id == step_id)
        return seq[i - 1] if i > 0 else None

    def dependents(self, step_id: str) -> tuple[Step, ...]:
        """Steps whose frame is this step (directly)."""
        self.index_of(step_id)
        return tuple(s for s in self._flat if s.frame.kind is FrameKind.STEP and s.frame.target == step_id)

    def descendants(self, step_id: str) -> tuple[str, ...]:
        """Ids of every step that hangs off this one through a chain of step frames."""
        children: dict[str, list[str]] = {}
        for s in self._flat:
            if s.frame.kind is FrameKind.STEP:
                children.setdefault(s.frame.target, []).append(s.id)
        self.index_of(step_id)
        out: list[str] = []
        todo = list(children.get(step_id, ()))
        while todo:
            sid = todo.pop(0)
            out.append(sid)
            todo.extend(children.get(sid, ()))
        return tuple(out)

    def with_steps(self, steps: Mapping[Arm, Sequence[Step]] | Sequence[Step]) -> Demonstration:
        """A new demonstration with the same id, landmarks and matching settings."""
        return Demonstration(self.id, steps, self.landmarks, self.match_threshold_l1_m, self.dimension_order)

    def match_scene(self, observed: Sequence[Landmark], scenario_id: str = "observed") -> Scenario:
        """The scenario of a new scene: its referenced landmarks matched one-to-one to `observed`
        with the demonstration's own threshold and dimension order (see `match_landmarks`).

        Raises:
            UnmatchedLandmark: a referenced landmark without an admissible object (named, with its
                best candidate).
        """
        matching = match_landmarks(
            self.referenced_landmarks(), observed,
            threshold_l1_m=self.match_threshold_l1_m, order=self.dimension_order,
        )
        return Scenario.from_matching(scenario_id, matching)

    def recorded_scenario(self) -> Scenario:
        """The scene it was recorded in: its landmarks at their recorded poses."""
        return Scenario.from_landmarks(f"{self.id}/recorded", self.landmarks)

    # resolution -----------------------------------------------------------------------------
    def resolve(self, landmark_poses: Scenario | Mapping[str, ArrayLike]) -> FloatArray:
        """Absolute poses T_base_step; see `resolve`."""
        return resolve(self, landmark_poses)

    def is_close(self, other: Demonstration, atol_m: float = 1e-9, atol_rad: float = 1e-9) -> bool:
        """Same ids, arms, frames, grippers and joints; local poses equal within tolerances."""
        from pbd_model.geometry import angle_between

        if self.step_ids != other.step_ids:
            return False
        for a, b in zip(self._flat, other._flat, strict=True):
            if (a.arm, a.frame, a.gripper, a.joints) != (b.arm, b.frame, b.gripper, b.joints):
                return False
        la, lb = self.local_poses, other.local_poses
        return bool(
            np.all(np.abs(la[:, :3] - lb[:, :3]) <= atol_m)
            and np.all(angle_between(la[:, 3:], lb[:, 3:]) <= atol_rad)
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Demonstration):
            return NotImplemented
        return (
            self.id == other.id
            and self._flat == other._flat
            and self.landmarks == other.landmarks
            and self.match_threshold_l1_m == other.match_threshold_l1_m
            and self.dimension_order == other.dimension_order
        )

    # unhashable (array fields): a class that defines __eq__ gets __hash__ = None


def _short(v: object) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _depths(flat: Sequence[Step], where: str) -> list[int]:
    """Chain depth of every step (0: relative to base or a landmark); raises FrameCycle."""
    index = {s.id: i for i, s in enumerate(flat)}
    n = len(flat)
    state = [0] * n  # 0 unvisited, 1 on the current path, 2 done
    depth: list[int | None] = [None] * n
    cycles: list[tuple[str, object, str]] = []
    for start in range(n):
        if state[start]:
            continue
        path: list[int] = []
        i = start
        below: int | None
        while True:
            if state[i] == 2:
                below = depth[i]
                break
            if state[i] == 1:
                loop = [*path[path.index(i):], i]
                cycles.append(("frames", " -> ".join(flat[k].id for k in loop), "step frames form a cycle"))
                below = None
                break
            state[i] = 1
            path.append(i)
            f = flat[i].frame
            if f.kind is not FrameKind.STEP:
                below = -1
                break
            i = index[f.target]
        for k in reversed(path):
            state[k] = 2
            if below is not None:
                below += 1
            depth[k] = below
    if cycles:
        raise FrameCycle.from_problems(where, cycles)
    return [int(d) for d in depth]  # type: ignore[arg-type]  # no cycle: every depth is set


# --------------------------------------------------------------------------- scenarios


@dataclass(frozen=True, slots=True, eq=False)
class Scenario:
    """A configuration of landmarks: landmark id -> T_base_landmark (a `Pose` in "base").

    Raises:
        ValidationError: an empty id or landmark id, a pose not in base, non-finite numbers or a
            quaternion off unit norm.
    """

    id: str
    landmark_poses: Mapping[str, Pose]

    if TYPE_CHECKING:  # what the generated constructor accepts (poses as arrays too)

        def __init__(self, id: str, landmark_poses: Mapping[str, Pose | ArrayLike]) -> None: ...

    def __post_init__(self) -> None:
        where = f"scenario {self.id!r}"
        if not isinstance(self.id, str) or not self.id:
            raise ValidationError(f"{where}: id={self.id!r}: must be a non-empty string")
        out: dict[str, Pose] = {}
        problems: list[tuple[str, object, str]] = []
        for lid, pose in dict(self.landmark_poses).items():
            if not isinstance(lid, str) or not lid:
                problems.append(("landmark id", lid, "must be a non-empty string"))
                continue
            if isinstance(pose, Pose):
                if pose.frame != "base":
                    problems.append((f"landmark_poses[{lid!r}].frame", pose.frame, "must be 'base'"))
                    continue
                # An already-labelled pose is kept as is: relabelling re-normalises its quaternion,
                # which may move the last bit and make "unchanged" landmarks differ.
                label = landmark_frame_label(lid)
                out[lid] = pose if pose.child == label else pose.in_frame("base", label)
            else:
                try:
                    arr = as_pose_array(pose, where=f"{where}: landmark_poses[{lid!r}]")
                except ValidationError as err:
                    problems.append((f"landmark_poses[{lid!r}]", plain_value(pose), str(err)))
                    continue
                if arr.shape[0] != 1:
                    problems.append((f"landmark_poses[{lid!r}]", arr.shape, "expected one pose (7,)"))
                    continue
                out[lid] = Pose.from_array(arr[0], "base", landmark_frame_label(lid))
        if problems:
            raise ValidationError.from_problems(where, problems)
        object.__setattr__(self, "landmark_poses", MappingProxyType(out))

    @classmethod
    def from_landmarks(cls, scenario_id: str, landmarks: Iterable[Landmark]) -> Scenario:
        return cls(scenario_id, {lm.id: lm.pose for lm in landmarks})

    @classmethod
    def from_matching(cls, scenario_id: str, matching: LandmarkMatching) -> Scenario:
        """Demonstration landmark ids placed at the poses of the objects they matched."""
        return cls(scenario_id, matching.landmark_poses())

    def pose_arrays(self) -> dict[str, FloatArray]:
        """Landmark id -> (7,) T_base_landmark."""
        return {lid: p.as_array() for lid, p in self.landmark_poses.items()}

    def moved(self, landmark_id: str, pose: Pose | ArrayLike, scenario_id: str | None = None) -> Scenario:
        """A copy with one landmark at a new pose (id default: "<id>/moved")."""
        poses: dict[str, Pose | ArrayLike] = dict(self.landmark_poses)
        poses[landmark_id] = pose
        return Scenario(scenario_id or f"{self.id}/moved", poses)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        a, b = self.pose_arrays(), other.pose_arrays()
        return self.id == other.id and a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)

    # unhashable (array fields): a class that defines __eq__ gets __hash__ = None


def stack_scenarios(scenarios: Sequence[Scenario]) -> dict[str, FloatArray]:
    """Landmark id -> (S, 7) poses of S scenarios that all place the same landmarks.

    Raises:
        ValidationError: no scenario, or scenarios placing different landmark sets (named).
    """
    if not scenarios:
        raise ValidationError("scenarios=[]: expected at least one scenario")
    ids = set(scenarios[0].landmark_poses)
    problems = [
        (f"scenario {s.id!r} landmarks", sorted(s.landmark_poses), f"expected {sorted(ids)}")
        for s in scenarios[1:]
        if set(s.landmark_poses) != ids
    ]
    if problems:
        raise ValidationError.from_problems("stack_scenarios", problems)
    return {
        lid: np.stack([s.landmark_poses[lid].as_array() for s in scenarios]) for lid in sorted(ids)
    }


# --------------------------------------------------------------------------- resolution


def resolve(
    demo: Demonstration, landmark_poses: Scenario | Mapping[str, ArrayLike], *, local: ArrayLike | None = None
) -> FloatArray:
    """Absolute poses T_base_step of every step of `demo`, in the flattened step order.

    Args:
        demo: the demonstration.
        landmark_poses: a `Scenario`, or landmark id -> T_base_landmark as (7,) for one scenario
            or (S, 7) for S scenarios at once (all batched entries share S; (7,) entries are
            broadcast). Landmarks the demonstration does not reference are ignored.
        local: (K, n, 7) local poses T_frame_step to resolve instead of the demonstration's
            own, K variants of it with its frames (a fix's states edit by edit; each row's
            result is the same bits as resolving a demonstration with those poses); needs
            unbatched landmark poses or S == K.

    Returns:
        (n, 7) for one scenario, (S, n, 7) when any entry is (S, 7), (K, n, 7) with `local`.

    Raises:
        UnknownLandmark: a landmark a step frame names is missing (every missing id named).
        ValidationError: wrong shapes, differing S, non-finite values, non-unit quaternions.
    """
    plan = demo._plan
    where = f"resolving demonstration {demo.id!r}"
    if isinstance(landmark_poses, Scenario):
        where += f" in scenario {landmark_poses.id!r}"
        given: Mapping[str, ArrayLike] = landmark_poses.pose_arrays()
    else:
        given = landmark_poses
    missing = [lid for lid in plan.landmark_ids if lid not in given]
    if missing:
        raise UnknownLandmark(
            f"{where}: landmarks {missing} are referenced by step frames but not given; "
            f"given: {sorted(given)}"
        )
    # The batch size comes from every entry given, referenced or not, so the output shape only
    # depends on the shapes passed in.
    batch: int | None = None
    problems: list[tuple[str, object, str]] = []
    for lid, value in given.items():
        shape = np.shape(value)
        if len(shape) == 2:
            if batch is None:
                batch = shape[0]
            elif shape[0] != batch:
                problems.append((f"landmark_poses[{lid!r}]", shape, f"expected ({batch}, 7) like the others"))
        elif len(shape) != 1:
            problems.append((f"landmark_poses[{lid!r}]", shape, "expected (7,) or (S, 7)"))
    if problems:
        raise ValidationError.from_problems(where, problems)
    arrays = [
        as_pose_array(given[lid], where=f"{where}: landmark_poses[{lid!r}]") for lid in plan.landmark_ids
    ]
    n = plan.local.shape[0]
    loc = plan.local
    if local is not None:
        loc = np.asarray(local, dtype=np.float64)
        if loc.ndim != 3 or loc.shape[1:] != (n, 7) or (batch is not None and batch != loc.shape[0]):
            raise ValidationError.from_problems(
                where, [("local", loc.shape, f"expected (K, {n}, 7) with K = {batch or 'any'}")]
            )
        batch = loc.shape[0]
    s = 1 if batch is None else batch
    n_lm = len(plan.landmark_ids)
    table = np.empty((s, n_lm + 1 + n, 7))
    for k, arr in enumerate(arrays):
        table[:, k] = arr  # (S, 7) or (1, 7) broadcast
    table[:, n_lm] = identity()
    offset = n_lm + 1
    for idx, parent in plan.levels:
        table[:, offset + idx] = compose(table[:, parent], loc[..., idx, :])
    out = table[:, offset:]
    return out if batch is not None else out[0]


def resolve_poses(demo: Demonstration, scenario: Scenario | Mapping[str, ArrayLike]) -> dict[str, Pose]:
    """Step id -> absolute `Pose` in "base" (child "step:<id>") in one scenario."""
    arr = resolve(demo, scenario)
    if arr.ndim != 2:
        raise ValidationError(f"resolve_poses: expected one scenario, got {arr.shape[0]} (use resolve)")
    return {
        sid: Pose.from_array(arr[i], "base", step_frame_label(sid)) for i, sid in enumerate(demo.step_ids)
    }


# --------------------------------------------------------------------------- actions


@dataclass(frozen=True, slots=True, eq=False)
class Action:
    """A set of demonstrations of one goal (instance-based); `demonstrations[0]` is the seed.

    Raises:
        ValidationError: an empty id, no demonstration, a non-Demonstration entry, duplicate
            demonstration ids.
    """

    id: str
    demonstrations: tuple[Demonstration, ...]

    def __post_init__(self) -> None:
        where = f"action {self.id!r}"
        problems: list[tuple[str, object, str]] = []
        if not isinstance(self.id, str) or not self.id:
            problems.append(("id", self.id, "must be a non-empty string"))
        demos = tuple(self.demonstrations)
        if not demos:
            problems.append(("demonstrations", [], "an action needs at least its seed demonstration"))
        bad = [_short(d) for d in demos if not isinstance(d, Demonstration)]
        if bad:
            problems.append(("demonstrations", bad, "expected Demonstration values"))
        ids = [d.id for d in demos if isinstance(d, Demonstration)]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            problems.append(("demonstration ids", dup, "must be unique"))
        if problems:
            raise ValidationError.from_problems(where, problems)
        object.__setattr__(self, "demonstrations", demos)

    @property
    def seed(self) -> Demonstration:
        return self.demonstrations[0]

    @property
    def match_threshold_l1_m(self) -> float:
        """The landmark-matching threshold [m], the seed's."""
        return self.seed.match_threshold_l1_m

    def demonstration(self, demo_id: str) -> Demonstration:
        for d in self.demonstrations:
            if d.id == demo_id:
                return d
        raise ValidationError(
            f"action {self.id!r}: demonstration={demo_id!r}: unknown; "
            f"known: {[d.id for d in self.demonstrations]}"
        )

    def with_demonstration(self, demo: Demonstration) -> Action:
        """A new action with `demo` appended, or replacing the one with the same id."""
        demos = list(self.demonstrations)
        for i, d in enumerate(demos):
            if d.id == demo.id:
                demos[i] = demo
                break
        else:
            demos.append(demo)
        return Action(self.id, tuple(demos))


# --------------------------------------------------------------------------- recording


def auto_frame(
    T_base_gripper: Pose | ArrayLike,
    landmarks: Iterable[Landmark],
    radius_m: float = AUTO_RELATIVE_RADIUS_M,
) -> FrameRef:
    """The frame a pose saved at T_base_gripper gets: the nearest landmark within radius_m
    (distance from the gripper position to the landmark centre, inclusive), else the base."""
    if isinstance(T_base_gripper, Pose):
        if T_base_gripper.frame != "base":
            raise ValidationError(
                f"auto_frame: T_base_gripper.frame={T_base_gripper.frame!r}: must be 'base'"
            )
        p = T_base_gripper.position
    else:
        p = as_pose_array(T_base_gripper, where="T_base_gripper")[0, :3]
    lm = nearest_landmark(p, landmarks, radius_m)
    return _BASE if lm is None else FrameRef.landmark(lm.id)


def record_step(
    step_id: str,
    arm: Arm | str,
    T_base_gripper: Pose | ArrayLike,
    gripper: Gripper | str,
    landmarks: Sequence[Landmark],
    *,
    joints: Sequence[float] | None = None,
    radius_m: float = AUTO_RELATIVE_RADIUS_M,
) -> Step:
    """A step saved at T_base_gripper, expressed in its automatic frame (`auto_frame`).

    Raises:
        ValidationError: a pose not given in base, or invalid step fields.
    """
    if isinstance(T_base_gripper, Pose):
        if T_base_gripper.frame != "base":
            raise ValidationError(
                f"record_step {step_id!r}: T_base_gripper.frame={T_base_gripper.frame!r}: must be 'base'"
            )
        abs_arr = T_base_gripper.as_array()
    else:
        abs_arr = as_pose_array(T_base_gripper, where=f"record_step {step_id!r}: T_base_gripper")[0]
    frame = auto_frame(abs_arr, landmarks, radius_m)
    if frame.kind is FrameKind.LANDMARK:
        lm = next(lm for lm in landmarks if lm.id == frame.target)
        local = relative(lm.pose_array(), abs_arr)
    else:
        local = abs_arr
    return Step(step_id, Arm(arm), local, frame, Gripper(gripper), None if joints is None else tuple(joints))
