"""Simulated execution of a demonstration in a scene, judged by a geometric success check.

`execute(demo, scene, goal, robot)` does what the robot did (adaptation paper III-D, crowd-fixes
paper "Action execution"): match the demonstration's landmarks to the scene's perceived objects,
resolve every step to an absolute pose, solve IK for all of them with the batched engine
(`robots.reachable`), join the solutions into a joint path, and replay the gripper events. The
outcome is always `simulated` (`ExecutionResult.source`).

Registration: `match_landmarks` decides which pairs may match (L1 of dims below the
demonstration's threshold) and that every referenced landmark is matched; among assignments of
that quality, identical objects (the PbD+A boxes) are told apart by the smallest total
displacement from the recorded landmark poses (cost L1 + `DISPLACEMENT_TIE_BREAK` x metres, which
cannot change a choice between dims that differ by more than a few micrometres).

Motion: both arms of a bimanual demonstration move in lockstep, waypoint k being each arm's k-th
step (an arm with fewer steps holds its last); the gripper starts in the state of the arm's first
step and changes after a step is reached when the step's state differs. Between steps the arm
follows the straight joint-space segment between solutions (IK seeded by the recorded joints,
and for steps without them by the predecessor's solution) (continuous joints the short way
round), so the path stays within the joint limits, which are a box; only the step poses are
checked against the scene: the paper's robot planned around the table with MoveIt.

Grasp check, when a gripper closes (tolerances are fields of `GripperModel`, values below):
the tool point t sits between the finger pads; the approach axis a is the end-effector x axis,
the closing axis c its y axis; the palm is `finger_depth_m` behind t along a and the fingertips
`tip_beyond_m` ahead of it (modelled, not measured: Fetch tool point at gripper_link, palm 4.5 cm
behind, tips 1.5 cm ahead; PR2 tool point 0.18 m ahead of the wrist roll link, palm 6 cm behind,
tips 1 cm ahead). For the object nearest to t (distance from t to its solid parts):
1. farther than `grasp_tolerance_m` (0.02 m): nothing is grasped; if an object is within
   `search_radius_m` (0.15 m) and the arm's next step keeps the gripper closed (it meant to carry
   something), this is "the grasping pose was too far away for the gripper to grasp the object"
   (`GRASP_TOO_FAR`); a close on air that the next step opens again is no grasp attempt;
2. the palm more than `CONTACT_EPSILON_M` (2 mm) inside a part, or the object wider along c at
   the tool point (the chord of the line through t along c, longest over the parts) than
   `max_opening_m` (PR2 0.09 m, Fetch 0.10 m): "the grasping pose was in the
   middle of the object, causing the gripper to collide with the object" (`GRASP_COLLISION`); the
   execution stops there;
3. the finger segment (palm to tips) runs through the object for less than `min_grip_depth_m`
   (0.025 m): "the grip was too weak, and the object fell during movement" (`GRIP_TOO_WEAK`); the
   object falls back where it was;
4. otherwise the grasp holds: the object moves rigidly with the tool until the gripper opens,
   then drops straight down onto the highest support under its centre (table, bin floor, another
   object), keeping its yaw.
Prop (crowd-fixes action 2: "props up a plastic plate with one gripper and grasps the elevated
side with the other"): when a gripper closes while another arm's gripper is closed, holds nothing
and its finger segment (tool point to tips) touches an object (presses on it or reaches into it,
`CONTACT_EPSILON_M`), that object is pinned there and checked in its propped pose: tilted about
the horizontal axis through the pinning tool point, perpendicular to the horizontal direction to
the grasping tool point, the grasp side rising (a lever: only when the object's centre lies
horizontally between the pin and the grasping tool point), by the smallest tilt in
[0, `MAX_PROP_TILT_RAD`] that brings its mid-surface (its box flattened to zero height) nearest to
the grasping tool point. 45 degrees: beyond tan(theta) = 1, the friction coefficient assumed for
a rubber fingertip on plastic, the pinned object slides out (modelled, not measured). A
first-order kinematic model: the real plate pivots on its foot ring and its pressed rim sinks a
few mm, which this ignores. A grasp that holds takes the object in its propped pose; released, it
drops flat (below).
A step whose tool point is more than the surface's tolerance below a surface whose footprint it
is over (`Surface.tolerance_m`: 5 mm in the Fetch setup, 20 mm on the 2014 table, which includes
the fingertips' 1 cm beyond the tool point) is `BELOW_TABLE`, and the execution stops. Only the
tool point is checked: a held object or fingertips pressed onto the table while putting an
object down settle on it rather than pass through it.

Success: every object's centre ends in its goal region and objects with a goal order were last
released in that order (`Goal`); otherwise the failure reason is the first one recorded during
the run, else `GOAL_NOT_MET` / `WRONG_ORDER`. A referenced landmark without a match is
`LANDMARK_MISSING`; a step without IK solution makes the outcome `unreachable`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from pbd_model.action import Demonstration, Gripper, Scenario, resolve
from pbd_model.errors import ValidationError
from pbd_model.geometry import compose, quat_from_matrix, quat_from_rpy, quat_rotate, quat_to_matrix, relative
from pbd_model.landmarks import DISTANCE_EPSILON_M, Landmark, UnmatchedLandmark, dimension_distances
from robots.kinematics import Robot, load_robot
from robots.reachability import reachable
from robots.scenes import Bin, Scene, SceneObject

__all__ = [
    "CONTACT_EPSILON_M",
    "DISPLACEMENT_TIE_BREAK",
    "FETCH_GRIPPER",
    "GRIPPERS",
    "MAX_PROP_TILT_RAD",
    "PAPER_WORDING",
    "PR2_GRIPPER",
    "ExecutionResult",
    "FailureReason",
    "Goal",
    "GraspEvent",
    "GripperModel",
    "ObjectGoal",
    "Region",
    "RegionFrame",
    "execute",
    "register",
]

FloatArray = NDArray[np.float64]
Outcome = Literal["success", "failure", "unreachable"]

CONTACT_EPSILON_M: Final = 0.002  # [m] the palm counts as inside a part only beyond this depth
DISPLACEMENT_TIE_BREAK: Final = 1e-6  # [m of L1 per m of displacement] identical objects' tie-break
_CHORD_LINE_M: Final = 2.0  # [m] length of the closing-axis line whose chord through a part is measured
MAX_PROP_TILT_RAD: Final = float(np.pi / 4)  # [rad] steepest tilt of a propped object (docstring)
_PROP_TILT_STEPS: Final = 181  # tilts tried from 0 to MAX_PROP_TILT_RAD (0.25 degree apart)


class FailureReason(StrEnum):
    """Why a simulated execution failed; the first three are the crowd-fixes paper's (i)-(iii)."""

    GRASP_TOO_FAR = "grasp_too_far"
    GRASP_COLLISION = "grasp_collision"
    GRIP_TOO_WEAK = "grip_too_weak"
    BELOW_TABLE = "below_table"
    UNREACHABLE = "unreachable"
    LANDMARK_MISSING = "landmark_missing"
    GOAL_NOT_MET = "goal_not_met"
    WRONG_ORDER = "wrong_order"


PAPER_WORDING: Final[Mapping[FailureReason, str]] = MappingProxyType({
    FailureReason.GRASP_TOO_FAR: "the grasping pose was too far away for the gripper to grasp the object",
    FailureReason.GRASP_COLLISION: (
        "the grasping pose was in the middle of the object, causing the gripper to collide with the object "
        "rather than pick it up"),
    FailureReason.GRIP_TOO_WEAK: "the gripper grasped the object, but the grip was too weak, and the object "
                                 "fell during movement",
    FailureReason.BELOW_TABLE: "a pose is below the table",
    FailureReason.UNREACHABLE: "a pose has moved out of the robot's reach",
    FailureReason.LANDMARK_MISSING: "a landmark is missing",
    FailureReason.GOAL_NOT_MET: "the action's goal does not hold at the end",
    FailureReason.WRONG_ORDER: "the objects reached their goals in the wrong order",
})


@dataclass(frozen=True, slots=True)
class GripperModel:
    """The geometry of a parallel gripper relative to its arm's end-effector frame [m].

    Attributes:
        tool_offset_m: the tool point (between the finger pads) along the ee x axis.
        max_opening_m: the widest object the open fingers fit around.
        finger_depth_m: the palm's distance behind the tool point along the approach axis.
        tip_beyond_m: the fingertips' distance ahead of the tool point.
        min_grip_depth_m: how much of the finger segment must run through the object to hold it.
        grasp_tolerance_m: the tool point may be this far outside the object's parts.
        search_radius_m: a close this near an object that grasps nothing is "too far".
    """

    name: str
    tool_offset_m: float
    max_opening_m: float
    finger_depth_m: float
    tip_beyond_m: float
    min_grip_depth_m: float = 0.025
    grasp_tolerance_m: float = 0.02
    search_radius_m: float = 0.15


# Fetch: gripper_link sits between the finger pads (fetch_description); the fingers open to
# 10 cm (adaptation paper IV-A). Depth and tip values are modelled, not measured.
FETCH_GRIPPER: Final = GripperModel("fetch", 0.0, 0.10, 0.045, 0.015)
# PR2: r_gripper_tool_frame is 0.18 m ahead of {r,l}_wrist_roll_link (pr2_description); ~9 cm
# opening. Depth and tip values are modelled.
PR2_GRIPPER: Final = GripperModel("pr2", 0.18, 0.09, 0.06, 0.01)
GRIPPERS: Final[Mapping[str, GripperModel]] = MappingProxyType({"fetch": FETCH_GRIPPER, "pr2": PR2_GRIPPER})


# --------------------------------------------------------------------------- goals


class RegionFrame(StrEnum):
    """What a goal region is fixed to: the base, or an object's position at the start."""

    BASE = "base"
    INITIAL = "initial"


@dataclass(frozen=True, slots=True, eq=False)
class Region:
    """An axis-aligned box (base axes) an object's centre must end in: `centre` (3,) [m] in base,
    or, for `INITIAL`, an offset from the starting position of object `reference`; `half_extents`
    (3,) [m]."""

    frame: RegionFrame
    centre: FloatArray
    half_extents: FloatArray
    reference: str = ""

    if TYPE_CHECKING:  # what the generated constructor accepts (it stores arrays and the word)

        def __init__(
            self, frame: RegionFrame | str, centre: ArrayLike, half_extents: ArrayLike, reference: str = ""
        ) -> None: ...

    def __post_init__(self) -> None:
        frame = RegionFrame(self.frame)
        c = np.array(self.centre, dtype=np.float64)
        h = np.array(self.half_extents, dtype=np.float64)
        problems = []
        if c.shape != (3,) or not np.isfinite(c).all():
            problems.append(("centre", c.tolist(), "expected 3 finite values [m]"))
        if h.shape != (3,) or not np.isfinite(h).all() or (h < 0).any():
            problems.append(("half_extents", h.tolist(), "expected 3 finite values >= 0 [m]"))
        if (frame is RegionFrame.INITIAL) != bool(self.reference):
            problems.append(("reference", self.reference, "an object id exactly when frame is 'initial'"))
        if problems:
            raise ValidationError.from_problems("goal region", problems)
        c.setflags(write=False)
        h.setflags(write=False)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "half_extents", h)

    @classmethod
    def in_bin(cls, b: Bin) -> Region:
        """Anywhere inside a bin: its inner walls, floor to rim."""
        lo, hi = b.inner_region()
        return cls(RegionFrame.BASE, (lo + hi) / 2, (hi - lo) / 2)

    @classmethod
    def moved(cls, object_id: str, offset_m: ArrayLike, tolerance_m: float = 0.02) -> Region:
        """The object's starting position moved by `offset_m` (3,) in base axes, +- tolerance."""
        return cls(RegionFrame.INITIAL, offset_m, np.full(3, tolerance_m), object_id)

    def contains(self, position: FloatArray, initial: Mapping[str, FloatArray]) -> bool:
        c = self.centre if self.frame is RegionFrame.BASE else initial[self.reference][:3] + self.centre
        return bool(np.all(np.abs(np.asarray(position) - c) <= self.half_extents + 1e-12))

    def to_record(self) -> dict[str, object]:
        return {"frame": self.frame.value, "reference": self.reference,
                "centre": self.centre.tolist(), "half_extents": self.half_extents.tolist()}


@dataclass(frozen=True, slots=True)
class ObjectGoal:
    object_id: str
    region: Region


@dataclass(frozen=True, slots=True)
class Goal:
    """An action's goal: a region per object, and optionally the order in which the listed
    objects must be (last) released. Stored with the action as `to_record()` (JSON-able)."""

    objects: tuple[ObjectGoal, ...]
    order: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        ids = [g.object_id for g in self.objects]
        problems = []
        if not ids:
            problems.append(("objects", [], "a goal names at least one object"))
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            problems.append(("objects", dup, "one region per object"))
        stray = [o for o in self.order if o not in ids]
        if stray:
            problems.append(("order", stray, f"must name objects with a region: {ids}"))
        if problems:
            raise ValidationError.from_problems("goal", problems)
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "order", tuple(self.order))

    def to_record(self) -> dict[str, object]:
        return {"objects": [{"object_id": g.object_id, **g.region.to_record()} for g in self.objects],
                "order": list(self.order)}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> Goal:
        """From `to_record()`'s mapping (a payload's values: the constructors check them)."""
        objs = []
        for r in record.get("objects", []):
            region = Region(r["frame"], r["centre"], r["half_extents"], r.get("reference", ""))
            objs.append(ObjectGoal(r["object_id"], region))
        return cls(tuple(objs), tuple(record.get("order", ())))


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, slots=True)
class GraspEvent:
    """What happened at one gripper change: `kind` grasp | release | miss | fell | collision."""

    waypoint: int
    arm: str
    step_id: str
    kind: Literal["grasp", "release", "miss", "fell", "collision"]
    object_id: str | None
    reason: FailureReason | None = None


@dataclass(frozen=True, slots=True)
class ExecutionResult:
    """The outcome of one simulated execution (`source` is always "simulated").

    Attributes:
        outcome: success | failure | unreachable.
        failure_reason: None on success.
        detail: a sentence saying what failed where.
        assignment: demonstration landmark id -> scene object id.
        unreachable_step_ids: steps without IK solution.
        joint_path: arm -> (K, dof) joint waypoints (continuous joints unwrapped), on reach.
        events: the gripper events in order.
        final_poses: object id -> (7,) T_base_object at the end.
        release_order: objects in the order of their last release.
    """

    outcome: Outcome
    failure_reason: FailureReason | None
    detail: str
    assignment: Mapping[str, str]
    unreachable_step_ids: tuple[str, ...]
    joint_path: Mapping[str, FloatArray]
    events: tuple[GraspEvent, ...]
    final_poses: Mapping[str, FloatArray]
    release_order: tuple[str, ...]
    source: Literal["simulated"] = "simulated"

    @property
    def success(self) -> bool:
        return self.outcome == "success"


# --------------------------------------------------------------------------- registration


def register(demo: Demonstration, observed: Sequence[Landmark]) -> dict[str, str]:
    """Demonstration landmark id -> observed landmark id (module docstring: tie-break).

    Raises:
        UnmatchedLandmark: a referenced landmark has no admissible object.
    """
    refs = demo.referenced_landmarks()
    demo.match_scene(observed)  # raises UnmatchedLandmark with every problem named
    if not refs:
        return {}
    dist = dimension_distances(np.stack([r.dims for r in refs]), np.stack([o.dims for o in observed]),
                               demo.dimension_order)
    admissible = dist < demo.match_threshold_l1_m - DISTANCE_EPSILON_M
    disp = np.linalg.norm(np.stack([r.pose.position for r in refs])[:, None, :]
                          - np.stack([o.pose.position for o in observed])[None, :, :], axis=-1)
    cost = dist + DISPLACEMENT_TIE_BREAK * disp
    big = float(cost[admissible].sum()) + 1.0 + len(refs)
    rows, cols = linear_sum_assignment(np.where(admissible, cost, big + cost))
    return {refs[r].id: observed[c].id for r, c in zip(rows, cols, strict=True) if admissible[r, c]}


# --------------------------------------------------------------------------- geometry helpers


def _segment_in_boxes(p0: FloatArray, p1: FloatArray, centres: FloatArray, half: FloatArray) -> FloatArray:
    """(P,) length [m] of the segment p0 -> p1 (object frame) inside each box (slab method)."""
    d = p1 - p0
    length = float(np.linalg.norm(d))
    flat = np.abs(d) < 1e-15  # parallel to a slab: inside it for all t, or never
    safe = np.where(flat, 1.0, d)
    t0 = (centres - half - p0) / safe
    t1 = (centres + half - p0) / safe
    within = np.abs(p0 - centres) <= half
    lo = np.where(flat, np.where(within, -np.inf, np.inf), np.minimum(t0, t1))
    hi = np.where(flat, np.where(within, np.inf, -np.inf), np.maximum(t0, t1))
    enter = np.clip(lo.max(axis=1), 0.0, 1.0)
    leave = np.clip(hi.min(axis=1), 0.0, 1.0)
    return np.maximum(leave - enter, 0.0) * length


def _box_distance(p: FloatArray, centres: FloatArray, half: FloatArray) -> FloatArray:
    """(P,) distance [m] from a point to each box (0 inside)."""
    return np.linalg.norm(np.maximum(np.abs(p - centres) - half, 0.0), axis=1)


def _depth_inside(p: FloatArray, centres: FloatArray, half: FloatArray) -> FloatArray:
    """(P,) how deep a point is inside each box [m] (negative outside)."""
    return np.min(half - np.abs(p - centres), axis=1)


def _to_object(obj: SceneObject, points_base: FloatArray) -> FloatArray:
    q = obj.pose[3:]
    return quat_rotate(np.array([-q[0], -q[1], -q[2], q[3]]), points_base - obj.pose[:3])


def _pins(obj: SceneObject, tool: FloatArray, tip: FloatArray) -> bool:
    """True when a closed gripper's finger segment (tool point to fingertips, base) touches a
    part of the object: it presses on it or reaches into it (within `CONTACT_EPSILON_M`)."""
    c, h = obj.part_arrays()
    a, b = _to_object(obj, np.stack([tool, tip]))
    if (_segment_in_boxes(a, b, c, h) > 0).any():
        return True
    return bool(min(_box_distance(a, c, h).min(), _box_distance(b, c, h).min()) <= CONTACT_EPSILON_M)


def _propped(obj: SceneObject, pin: FloatArray, tool: FloatArray) -> SceneObject:
    """The object tilted about the pin towards the grasping tool point (module docstring, "Prop").

    The tilt axis is horizontal through `pin` (3,), perpendicular to the horizontal direction u
    from the pin to `tool` (3,) [m, base]; the side towards the tool rises. Only an object whose
    centre lies on the tool's side of the pin (the pin is on the far half: a lever) tilts. The
    tilt is the smallest of `_PROP_TILT_STEPS` angles in [0, MAX_PROP_TILT_RAD] that brings the
    object's mid-surface (its box flattened to zero height, where the fingers of a grasp across
    its thickness close) nearest to the tool point; 0 leaves the object as it is.
    """
    d = tool - pin
    u = np.array([d[0], d[1], 0.0])
    n = float(np.linalg.norm(u))
    if n < 1e-6:
        return obj
    u /= n
    if float(np.dot(obj.pose[:3] - pin, u)) <= 0.0 or float(np.dot(tool - obj.pose[:3], u)) <= 0.0:
        return obj  # no lever: the centre is not between the pin and the grasp
    axis = np.cross(u, [0.0, 0.0, 1.0])
    theta = np.linspace(0.0, MAX_PROP_TILT_RAD, _PROP_TILT_STEPS)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    R = (np.eye(3)[None] + np.sin(theta)[:, None, None] * K[None]
         + (1.0 - np.cos(theta))[:, None, None] * (K @ K)[None])  # (G, 3, 3) Rodrigues
    R_obj = quat_to_matrix(obj.pose[3:])
    # tool in the tilted object frame: R_obj^T (R^T (tool - pin) - (c - pin))
    local = (np.einsum("gji,j->gi", R, d) - (obj.pose[:3] - pin)) @ R_obj
    half = np.array([obj.dims[0] / 2, obj.dims[1] / 2, 0.0])
    dist = np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=1)
    g = int(np.argmin(dist))
    if g == 0:
        return obj
    centre = pin + R[g] @ (obj.pose[:3] - pin)
    return obj.moved_to(np.concatenate([centre, quat_from_matrix(R[g] @ R_obj)]))


@dataclass(frozen=True, slots=True)
class _Grasp:
    kind: Literal["grasp", "miss", "fell", "collision"]
    object_id: str | None
    reason: FailureReason | None


def _grasp_check(objects: Mapping[str, SceneObject], held: set[str], tool: FloatArray, palm: FloatArray,
                 tip: FloatArray, closing: FloatArray, g: GripperModel) -> _Grasp:
    best, best_d = None, np.inf
    for oid, obj in objects.items():
        if oid in held:
            continue
        c, h = obj.part_arrays()
        d = float(_box_distance(_to_object(obj, tool[None])[0], c, h).min())
        if d < best_d:
            best, best_d = oid, d
    if best is None or best_d > g.grasp_tolerance_m:
        near = best is not None and best_d <= g.search_radius_m
        return _Grasp("miss", best if near else None, FailureReason.GRASP_TOO_FAR if near else None)
    obj = objects[best]
    c, h = obj.part_arrays()
    q = obj.pose[3:]
    pts = np.vstack([_to_object(obj, np.stack([palm, tip])),
                     quat_rotate(np.array([-q[0], -q[1], -q[2], q[3]]), closing)])
    through = _segment_in_boxes(pts[0], pts[1], c, h)
    if (_depth_inside(pts[0], c, h) > CONTACT_EPSILON_M).any():
        return _Grasp("collision", best, FailureReason.GRASP_COLLISION)
    # The span the fingers must open to: the chord of the line through the tool point along the
    # closing axis through each part (a tilted gripper spans a box's width, not its diagonal).
    t_obj = _to_object(obj, tool[None])[0]
    reach = np.array([t_obj - 0.5 * _CHORD_LINE_M * pts[2], t_obj + 0.5 * _CHORD_LINE_M * pts[2]])
    width = float(_segment_in_boxes(reach[0], reach[1], c, h).max())
    if width > g.max_opening_m:
        return _Grasp("collision", best, FailureReason.GRASP_COLLISION)
    if float(through.max()) < g.min_grip_depth_m:
        return _Grasp("fell", best, FailureReason.GRIP_TOO_WEAK)
    return _Grasp("grasp", best, None)


def _below(scene: Scene, points: FloatArray) -> bool:
    for s in scene.surfaces:
        over = s.covers(points[:, :2])
        if (over & (points[:, 2] < s.height_m - s.tolerance_m)).any():
            return True
    return False


def _drop(scene: Scene, objects: dict[str, SceneObject], oid: str) -> SceneObject:
    obj = objects[oid]
    R = quat_to_matrix(obj.pose[3:])
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    current = scene.with_objects(objects.values())
    z = current.support_height(obj.pose[:2], ignore=(oid,)) + obj.dims[2] / 2
    return obj.moved_to(np.concatenate([[obj.pose[0], obj.pose[1], z], quat_from_rpy(0.0, 0.0, yaw)]))


# --------------------------------------------------------------------------- execution


def _failure(outcome: Outcome, reason: FailureReason, detail: str, **kw: object) -> ExecutionResult:
    base: dict[str, Any] = {"assignment": {}, "unreachable_step_ids": (), "joint_path": {}, "events": (),
            "final_poses": {}, "release_order": ()}
    base.update(kw)
    return ExecutionResult(outcome, reason, detail, **base)


def execute(demo: Demonstration, scene: Scene, goal: Goal, robot: Robot | str = "fetch",
            gripper: GripperModel | None = None) -> ExecutionResult:
    """Execute `demo` in `scene` and judge it against `goal` (module docstring).

    Args:
        demo: the demonstration (step poses are of the arm's end-effector frame in base_link).
        scene: the scene; its perceived objects are the observed landmarks.
        goal: target regions per scene object id (and an optional order).
        robot: a loaded `Robot` or its name; each arm of the demonstration must exist on it.
        gripper: the gripper geometry (default: the robot's, `GRIPPERS`).

    Returns:
        An `ExecutionResult` (always labelled simulated).

    Raises:
        ValidationError: a goal naming an object the scene does not have; an arm the robot lacks.
    """
    rob = load_robot(robot) if isinstance(robot, str) else robot
    g = gripper or GRIPPERS[rob.name]
    known = {x.id for x in scene.objects}
    missing = [o.object_id for o in goal.objects if o.object_id not in known]
    refs = [o.region.reference for o in goal.objects if o.region.reference]
    missing += [r for r in refs if r not in known]
    if missing:
        raise ValidationError(f"execute: goal objects {sorted(set(missing))} are not in scene {scene.id!r}; "
                              f"its objects: {sorted(known)}")
    arms = {a: rob.arm(a.value) for a in demo.arms}
    try:
        assignment = register(demo, scene.landmarks())
    except UnmatchedLandmark as err:
        return _failure("failure", FailureReason.LANDMARK_MISSING, str(err))
    observed = {lm.id: lm.pose_array() for lm in scene.landmarks()}
    scenario = Scenario(f"{scene.id}/registered", {ref: observed[obs] for ref, obs in assignment.items()})
    T_base_ee = resolve(demo, scenario)  # (n, 7), flattened arm by arm
    ids = demo.step_ids
    # IK per arm: one batched call seeded by the recorded joints; steps without recorded joints
    # once more, seeded by their predecessor's solution.
    paths: dict[str, FloatArray] = {}
    unreachable: list[str] = []
    offset = 0
    per_arm: dict[str, tuple[int, int]] = {}
    for arm_name, arm in arms.items():
        steps = demo.arm_steps(arm_name)
        n = len(steps)
        per_arm[arm_name.value] = (offset, n)
        poses = T_base_ee[offset:offset + n]
        seeds = np.full((n, arm.dof), np.nan)
        for k, s in enumerate(steps):
            if s.joints is not None and len(s.joints) == arm.dof:
                seeds[k] = s.joints
        ok, q = reachable(arm, poses, seeds)
        free = np.flatnonzero(~np.isfinite(seeds).all(axis=1))[1:]  # steps without recorded joints
        if ok.all() and free.size:
            # re-solve them near the predecessor's solution, for a short joint path
            ok2, q2 = reachable(arm, poses[free], q[free - 1])
            q[free[ok2]] = q2[ok2]
        unreachable += [s.id for s, good in zip(steps, ok, strict=True) if not good]
        cont = np.asarray(arm.continuous)
        q = q.copy()
        if ok.all():
            q[:, cont] = np.unwrap(q[:, cont], axis=0)
        paths[arm_name.value] = q
        offset += n
    assignment_ro = MappingProxyType(dict(assignment))
    if unreachable:
        return _failure("unreachable", FailureReason.UNREACHABLE,
                        f"no IK solution within joint limits for steps {unreachable}",
                        assignment=assignment_ro, unreachable_step_ids=tuple(unreachable))
    # Gripper geometry of every step at once.
    R = quat_to_matrix(T_base_ee[:, 3:])
    approach, closing = R[:, :, 0], R[:, :, 1]
    tool = T_base_ee[:, :3] + approach * g.tool_offset_m
    palm = tool - approach * g.finger_depth_m
    tip = tool + approach * g.tip_beyond_m
    T_base_tool = np.concatenate([tool, T_base_ee[:, 3:]], axis=1)

    objects = {o.id: o for o in scene.objects}
    initial = {o.id: o.pose.copy() for o in scene.objects}
    state = {a: demo.arm_steps(a)[0].gripper for a in per_arm}
    held: dict[str, tuple[str, FloatArray]] = {}  # arm -> (object id, T_tool_object)
    events: list[GraspEvent] = []
    last_release: dict[str, int] = {}
    first_reason: FailureReason | None = None
    first_detail = ""
    n_way = max(n for _, n in per_arm.values())
    stop: tuple[FailureReason, str] | None = None
    for k in range(n_way):
        for arm_name, (off, n) in per_arm.items():
            i = off + min(k, n - 1)
            sid = ids[i]
            if arm_name in held:
                oid, T_tool_obj = held[arm_name]
                objects[oid] = objects[oid].moved_to(compose(T_base_tool[i], T_tool_obj))
            if _below(scene, tool[i][None]):
                stop = (FailureReason.BELOW_TABLE, f"step {sid!r} ({arm_name} arm) is below a surface")
                break
            if k >= n:
                continue
            want = demo.step(sid).gripper
            if want == state[arm_name]:
                continue
            state[arm_name] = want
            if want is Gripper.OPEN:
                if arm_name in held:
                    oid, _ = held.pop(arm_name)
                    objects[oid] = _drop(scene, objects, oid)
                    last_release[oid] = k
                    events.append(GraspEvent(k, arm_name, sid, "release", oid))
                continue
            busy = {o for o, _ in held.values()}
            view = dict(objects)
            for other, (off_b, n_b) in per_arm.items():
                if other == arm_name or other in held or state[other] is not Gripper.CLOSED:
                    continue
                j = off_b + min(k, n_b - 1)
                for oid, obj in objects.items():
                    if oid not in busy and _pins(obj, tool[j], tip[j]):
                        view[oid] = _propped(view[oid], tool[j], tool[i])
            res = _grasp_check(view, busy, tool[i], palm[i], tip[i], closing[i], g)
            if res.kind == "grasp" and res.object_id is not None:
                objects[res.object_id] = view[res.object_id]  # taken in its propped pose
            carry = k + 1 < n and demo.step(ids[i + 1]).gripper is Gripper.CLOSED
            if res.kind == "miss" and not carry:
                res = _Grasp("miss", res.object_id, None)  # closed on air, opened again: no grasp meant
            events.append(GraspEvent(k, arm_name, sid, res.kind, res.object_id, res.reason))
            if res.kind == "grasp" and res.object_id is not None:
                held[arm_name] = (res.object_id, relative(T_base_tool[i], objects[res.object_id].pose))
                continue
            if res.reason is None:
                continue
            detail = f"step {sid!r} ({arm_name} arm), object {res.object_id!r}: {PAPER_WORDING[res.reason]}"
            if first_reason is None:
                first_reason, first_detail = res.reason, detail
            if res.kind == "collision":
                stop = (FailureReason.GRASP_COLLISION, detail)
                break
        if stop:
            break
    final = MappingProxyType({oid: o.pose.copy() for oid, o in objects.items()})
    order = tuple(sorted(last_release, key=lambda o: last_release[o]))
    common: dict[str, Any] = {  # the fields every outcome shares
        "assignment": assignment_ro, "unreachable_step_ids": (), "joint_path": MappingProxyType(paths),
        "events": tuple(events), "final_poses": final, "release_order": order}
    if stop:
        return ExecutionResult("failure", stop[0], stop[1], **common)
    unmet = [og.object_id for og in goal.objects if not og.region.contains(final[og.object_id][:3], initial)]
    if unmet:
        if first_reason is not None:
            return ExecutionResult("failure", first_reason, first_detail, **common)
        return ExecutionResult("failure", FailureReason.GOAL_NOT_MET,
                               f"objects {unmet} are not in their goal regions", **common)
    rel = [last_release.get(o, -1) for o in goal.order]
    if -1 in rel or any(b <= a for a, b in itertools.pairwise(rel)):
        return ExecutionResult("failure", FailureReason.WRONG_ORDER,
                               f"objects released in the order {order}, goal order {goal.order}", **common)
    return ExecutionResult("success", None, "every object is in its goal region", **common)

