"""Arms as kinematic chains: loading them from Pinocchio, and batched forward kinematics in numpy.

An `ArmChain` is the serial chain from the robot's `base_link` to its end-effector frame, read once
from the URDF through Pinocchio (`pin.buildReducedModel` locks every joint that is not the arm's,
the PR2's torso at its parameter value). `fk` then evaluates that chain for N configurations at
once in float64 numpy (Pinocchio's pip wheel has no batched FK); tests check it against
Pinocchio's own `framesForwardKinematics`.

An arm carries one limit set (`ArmChain.limits`: "soft" by default, the URDF's safety-controller
limits; "hard", its `<limit>`s; see `robots.descriptions`): `lower`/`upper` are that set's, and
everything that asks an arm for its limits (the reachability engine, the reference solver, the
executor, the recordings) uses them; `hard_lower`/`hard_upper` stay available for comparison.

Configurations are (N, arm.dof) arrays in the order of `arm.joint_names`: radians for revolute
joints, metres for prismatic ones (Fetch's torso is column 0 of its 8). Continuous joints
(PR2 forearm/wrist roll, Fetch upper-arm/forearm/wrist roll) are plain angles here, any value
allowed; at the Pinocchio edge they become the (cos, sin) pairs Pinocchio stores.
Poses are (N, 7) `x, y, z, qx, qy, qz, qw` of the end-effector frame in `arm.base_frame`.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Final, Literal

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from pbd_model import geometry
from pbd_model.errors import ValidationError
from robots.calibration import PR2_TORSO_LIFT_M
from robots.descriptions import (
    DEFAULT_LIMITS,
    ArmDescription,
    LimitSet,
    RobotName,
    UnknownRobot,
    check_limit_set,
    describe,
    urdf_joint_limits,
)

__all__ = [
    "ArmChain",
    "JointKind",
    "Robot",
    "fk",
    "fk_jacobian",
    "fk_matrices",
    "load_robot",
    "pin_model",
    "to_pin_configuration",
    "with_limits",
    "within_limits",
]

FloatArray = NDArray[np.float64]
JointKind = Literal["rx", "ry", "rz", "px", "py", "pz"]

_PIN_KINDS: Final[dict[str, tuple[JointKind, bool]]] = {
    "JointModelRX": ("rx", False),
    "JointModelRY": ("ry", False),
    "JointModelRZ": ("rz", False),
    "JointModelRUBX": ("rx", True),
    "JointModelRUBY": ("ry", True),
    "JointModelRUBZ": ("rz", True),
    "JointModelPX": ("px", False),
    "JointModelPY": ("py", False),
    "JointModelPZ": ("pz", False),
}
_AXIS: Final = {"x": 0, "y": 1, "z": 2}
_EYE: Final = np.eye(3)
LIMIT_TOLERANCE: Final = 1e-9  # [rad or m] solutions this close outside a limit count as inside


def _frozen(a: ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class ArmChain:
    """One arm: its joints, limits, frames and the chain FK evaluates.

    Attributes:
        robot: "pr2" or "fetch".
        name: "right" or "left".
        joint_names: URDF joint names, base to tip; `dof` = their count (7 PR2, 8 Fetch).
        limits: the limit set `lower`/`upper` are ("soft" or "hard").
        lower, upper: (dof,) joint limits of that set [rad, or m for prismatic joints]; for
            continuous joints -pi and pi (solutions are reported wrapped into that range; no
            limit applies).
        hard_lower, hard_upper: (dof,) the URDF's hard `<limit>`s, the same way.
        continuous: per joint, True for continuous (unlimited) revolute joints.
        kinds: per joint, "rx"/"ry"/"rz" revolute or "px"/"py"/"pz" prismatic about/along the
            joint frame's axis.
        base_frame: URDF link the poses are expressed in ("base_link").
        ee_frame: URDF link whose pose FK returns.
        torso: the locked torso lift value [m] (PR2), or None when the torso is joint 0 (Fetch).
        urdf: the model file.
        placements: (dof, 4, 4) T_parent_joint of each joint at zero motion (joint 0's parent
            is `base_frame`).
        ee_placement: (4, 4) T_lastjoint_ee.
    """

    robot: RobotName
    name: str
    joint_names: tuple[str, ...]
    limits: LimitSet
    lower: FloatArray
    upper: FloatArray
    hard_lower: FloatArray
    hard_upper: FloatArray
    continuous: tuple[bool, ...]
    kinds: tuple[JointKind, ...]
    base_frame: str
    ee_frame: str
    torso: float | None
    urdf: str
    placements: FloatArray
    ee_placement: FloatArray

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @property
    def limited(self) -> NDArray[np.bool_]:
        """(dof,) True for joints with position limits."""
        return ~np.asarray(self.continuous)


@dataclass(frozen=True, slots=True)
class Robot:
    """A loaded robot: its name, model file, torso value, limit set and arms by name."""

    name: RobotName
    urdf: str
    torso: float | None
    arms: Mapping[str, ArmChain] = field(default_factory=dict)
    limits: LimitSet = DEFAULT_LIMITS

    def arm(self, name: str) -> ArmChain:
        """The arm called `name`. Raises UnknownRobot naming the arms this robot has."""
        try:
            return self.arms[name]
        except KeyError:
            raise UnknownRobot(
                f"robot {self.name!r} has no arm {name!r}; its arms: {', '.join(self.arms)}"
            ) from None


_CACHE: dict[tuple[str, float | None, str], Robot] = {}
_PIN: dict[int, tuple[pin.Model, int, pin.SE3]] = {}
_LOCK = threading.Lock()


def load_robot(name: str, torso: float | None = None, limits: str = DEFAULT_LIMITS) -> Robot:
    """Load robot `name` ("pr2" or "fetch"); results are cached per (name, torso, limits).

    Args:
        name: the robot.
        torso: PR2 only: torso lift [m], default `PR2_TORSO_LIFT_M` (the value fitted to the
            2014 data), checked against the joint's hard limits (it is a fixed parameter, not a
            joint the arm moves). Fetch's torso is a joint variable, so this must stay None.
        limits: the arms' limit set, "soft" (default: the safety controller's) or "hard".

    Raises:
        UnknownRobot: unknown name or limit set.
        ValidationError: a torso value outside the joint's limits, or given for Fetch.
    """
    limits = check_limit_set(limits)
    desc = describe(name)
    if desc.torso_is_variable:
        if torso is not None:
            raise ValidationError.from_problems(
                f"robot {name!r}", [("torso", torso, "the torso is a joint variable of this arm")]
            )
    elif torso is None:
        torso = PR2_TORSO_LIFT_M
    key = (name, None if torso is None else float(torso), limits)
    with _LOCK:
        if key in _CACHE:
            return _CACHE[key]
    model = pin.buildModelFromUrdf(str(desc.urdf))
    if torso is not None:
        jid = model.getJointId(desc.torso_joint)
        lo, hi = model.lowerPositionLimit[model.idx_qs[jid]], model.upperPositionLimit[model.idx_qs[jid]]
        if not (np.isfinite(torso) and lo <= torso <= hi):
            raise ValidationError.from_problems(
                f"robot {name!r}", [("torso", torso, f"must be within [{lo}, {hi}] m")]
            )
    arms = {a.side: _build_arm(desc.name, str(desc.urdf), model, a, desc.torso_joint, torso, limits)
            for a in desc.arms}
    robot = Robot(desc.name, str(desc.urdf), torso, MappingProxyType(arms), limits)
    with _LOCK:
        _CACHE.setdefault(key, robot)
        return _CACHE[key]


def with_limits(arm: ArmChain, limits: str) -> ArmChain:
    """The same arm (robot, side, torso) with the limit set `limits` ("soft" or "hard")."""
    if limits == arm.limits:
        return arm
    return load_robot(arm.robot, arm.torso, limits).arm(arm.name)


def _build_arm(robot: RobotName, urdf: str, full: pin.Model, desc: ArmDescription,
               torso_joint: str, torso: float | None, limits: LimitSet) -> ArmChain:
    keep = set(desc.joint_names)
    missing = [j for j in desc.joint_names if not full.existJointName(j)]
    if missing:
        raise UnknownRobot(f"{robot} model {urdf} lacks joints {missing}")
    q_ref = pin.neutral(full)
    if torso is not None:
        q_ref[full.idx_qs[full.getJointId(torso_joint)]] = torso
    lock = [i for i in range(1, full.njoints) if full.names[i] not in keep]
    model = pin.buildReducedModel(full, lock, q_ref)
    if [model.names[i] for i in range(1, model.njoints)] != list(desc.joint_names):
        raise UnknownRobot(f"{robot}: joints {desc.joint_names} do not form one serial chain")
    kinds: list[JointKind] = []
    continuous: list[bool] = []
    lower, upper, hard_lower, hard_upper, placements = [], [], [], [], []
    urdf_limits = urdf_joint_limits(urdf, desc.joint_names)
    for i in range(1, model.njoints):
        if model.parents[i] != i - 1:
            raise UnknownRobot(f"{robot}: joint {model.names[i]} is not a child of the previous one")
        kind, cont = _PIN_KINDS[model.joints[i].shortname()]
        kinds.append(kind)
        continuous.append(cont)
        iq = model.idx_qs[i]
        jl = urdf_limits[i - 1]
        if cont:
            lower.append(-np.pi)
            upper.append(np.pi)
            hard_lower.append(-np.pi)
            hard_upper.append(np.pi)
        else:
            if (jl.hard_lower, jl.hard_upper) != (model.lowerPositionLimit[iq],
                                                  model.upperPositionLimit[iq]):
                raise UnknownRobot(
                    f"{robot}: joint {jl.name}: the URDF's limits [{jl.hard_lower}, "
                    f"{jl.hard_upper}] differ from Pinocchio's [{model.lowerPositionLimit[iq]}, "
                    f"{model.upperPositionLimit[iq]}]")
            lo, hi = jl.bounds(limits)
            lower.append(lo)
            upper.append(hi)
            hard_lower.append(jl.hard_lower)
            hard_upper.append(jl.hard_upper)
            # the reduced model carries the arm's set, so Pinocchio-side users see it too
            model.lowerPositionLimit[iq] = lo
            model.upperPositionLimit[iq] = hi
        placements.append(model.jointPlacements[i].homogeneous)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    base_id = model.getFrameId(desc.base_frame)
    T_universe_base = data.oMf[base_id]
    placements[0] = (T_universe_base.inverse() * model.jointPlacements[1]).homogeneous
    ee_id = model.getFrameId(desc.ee_frame)
    ee_frame = model.frames[ee_id]
    if ee_frame.parentJoint != model.njoints - 1:
        raise UnknownRobot(f"{robot}: frame {desc.ee_frame} is not on the arm's last joint")
    arm = ArmChain(
        robot=robot, name=desc.side, joint_names=tuple(desc.joint_names), limits=limits,
        lower=_frozen(lower), upper=_frozen(upper), hard_lower=_frozen(hard_lower),
        hard_upper=_frozen(hard_upper), continuous=tuple(continuous),
        kinds=tuple(kinds), base_frame=desc.base_frame, ee_frame=desc.ee_frame,
        torso=torso, urdf=urdf, placements=_frozen(placements),
        ee_placement=_frozen(ee_frame.placement.homogeneous),
    )
    with _LOCK:
        _PIN[id(arm)] = (model, ee_id, T_universe_base)
    return arm


def pin_model(arm: ArmChain) -> tuple[pin.Model, int, pin.SE3]:
    """The arm's reduced Pinocchio model, its end-effector frame id, and T_universe_base.

    For the reference solver and tests; the model's configuration layout is Pinocchio's
    (use `to_pin_configuration`).
    """
    return _PIN[id(arm)]


def to_pin_configuration(arm: ArmChain, q: ArrayLike) -> FloatArray:
    """(N, dof) joint values -> (N, model.nq) Pinocchio configurations ((cos, sin) pairs for
    continuous joints)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    cols = []
    for j, cont in enumerate(arm.continuous):
        if cont:
            cols += [np.cos(q[:, j]), np.sin(q[:, j])]
        else:
            cols.append(q[:, j])
    return np.stack(cols, axis=1)


def _as_configurations(arm: ArmChain, q: ArrayLike) -> FloatArray:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != arm.dof:
        raise ValidationError.from_problems(
            f"{arm.robot} {arm.name} arm configurations",
            [("shape", q.shape, f"expected (N, {arm.dof}) joint values")],
        )
    return q


def _rotate_about(R: FloatArray, axis: int, angle: FloatArray) -> None:
    """R <- R @ Rot(axis, angle), in place, for (N, 3, 3) R and (N,) angles."""
    c = np.cos(angle)[:, None]
    s = np.sin(angle)[:, None]
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    ci = R[:, :, i].copy()
    cj = R[:, :, j]
    R[:, :, i] = c * ci + s * cj
    R[:, :, j] = c * cj - s * ci


def fk_matrices(arm: ArmChain, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Batched FK: rotations (N, 3, 3) and positions (N, 3) [m] of the end effector in the base.

    Evaluated column-wise (R as (3, 3, N), p as (3, N)): every update is a contiguous (N,)
    multiply-add, ~2.5x faster than on (N, 3, 3) slices (the reachability engine FK-checks every
    candidate with it).

    Raises:
        ValidationError: q is not (N, dof).
    """
    qT = np.ascontiguousarray(_as_configurations(arm, q).T)
    n = qT.shape[1]
    R = np.zeros((3, 3, n))  # R[a, b]: row a, column b
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    p = np.zeros((3, n))

    def place(T: FloatArray) -> FloatArray:
        t = T[:3, 3]
        if t.any():
            p[...] += sum(R[:, b] * t[b] for b in range(3) if t[b] != 0.0)
        return R if (T[:3, :3] == _EYE).all() else np.einsum("abn,bc->acn", R, T[:3, :3])

    for j, kind in enumerate(arm.kinds):
        R = place(arm.placements[j])
        ax = _AXIS[kind[1]]
        if kind[0] == "r":
            c, s = np.cos(qT[j]), np.sin(qT[j])
            i, k = [(1, 2), (2, 0), (0, 1)][ax]
            ci = R[:, i].copy()
            ck = R[:, k]
            R[:, i] = c * ci + s * ck
            R[:, k] = c * ck - s * ci
        else:
            p += R[:, ax] * qT[j]
    R = place(arm.ee_placement)
    return np.ascontiguousarray(R.transpose(2, 0, 1)), np.ascontiguousarray(p.T)


def fk_jacobian(arm: ArmChain, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Batched FK with the geometric Jacobian: R (N, 3, 3), p (N, 3) [m] of the end effector in
    the base, and J (N, 6, dof): rows vx, vy, vz (linear, [m/rad] or [-] for prismatic joints),
    wx, wy, wz (angular), both in the base frame at the end-effector origin."""
    q = _as_configurations(arm, q)
    n = q.shape[0]
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    p = np.zeros((n, 3))
    axes, origins = [], []
    for j, kind in enumerate(arm.kinds):
        T = arm.placements[j]
        p += R @ T[:3, 3]
        if not (T[:3, :3] == _EYE).all():
            R = R @ T[:3, :3]
        ax = _AXIS[kind[1]]
        axes.append(R[:, :, ax].copy())
        origins.append(p.copy())
        if kind[0] == "r":
            _rotate_about(R, ax, q[:, j])
        else:
            p += R[:, :, ax] * q[:, j : j + 1]
    T = arm.ee_placement
    p += R @ T[:3, 3]
    if not (T[:3, :3] == _EYE).all():
        R = R @ T[:3, :3]
    J = np.zeros((n, 6, arm.dof))
    for j, kind in enumerate(arm.kinds):
        if kind[0] == "r":  # axis x (p - origin), np.cross's arithmetic without its overhead
            a, d = axes[j], p - origins[j]
            J[:, 0, j] = a[:, 1] * d[:, 2] - a[:, 2] * d[:, 1]
            J[:, 1, j] = a[:, 2] * d[:, 0] - a[:, 0] * d[:, 2]
            J[:, 2, j] = a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0]
            J[:, 3:, j] = axes[j]
        else:
            J[:, :3, j] = axes[j]
    return R, p, J


def fk(arm: ArmChain, q: ArrayLike) -> FloatArray:
    """Batched FK: (N, dof) joint values -> (N, 7) end-effector poses in `arm.base_frame`
    (`x, y, z, qx, qy, qz, qw`, metres, qw >= 0)."""
    R, p = fk_matrices(arm, q)
    return np.concatenate([p, geometry.quat_from_matrix(R)], axis=1)


def within_limits(arm: ArmChain, q: ArrayLike, tol: float = LIMIT_TOLERANCE) -> NDArray[np.bool_]:
    """(N,) True where every limited joint of q (N, dof) is within [lower - tol, upper + tol]."""
    q = _as_configurations(arm, q)
    lim = arm.limited
    lo, hi = arm.lower[lim], arm.upper[lim]
    ql = q[:, lim]
    return np.all((ql >= lo - tol) & (ql <= hi + tol), axis=1)
