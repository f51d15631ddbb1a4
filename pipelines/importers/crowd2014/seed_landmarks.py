"""Recover the seeds' demonstration-time landmark poses from the recorded joint angles.

The trap: in the seed bags, `refFrameObject.pose` (the landmark pose stored with each
object-relative step) is not the pose the object had when the step was demonstrated. Resolving
the object-relative `ee_pose` with it misses the FK of the step's recorded joint angles by
30-450 mm, and the stored yaw is off by up to 1.34 rad (seed 3, thing2). No scenario file of the
study holds the demonstration-time poses either (the nearest line of any of the 2,670 scenario
files is 7-20 mm and 0.02-0.57 rad away).

What we do (decision): for every object-relative arm state i of landmark L,
`T_base_L(i) = FK(q_i) * inverse(T_L_ee(i))`, where `q_i` are the recorded joint angles and
`T_L_ee(i)` is the recorded object-relative `ee_pose`. The object does not move while steps are
relative to it, so these estimates agree (measured: within 0.7 mm and 0.003 rad over the 3
seeds); the recovered pose is their mean (position mean, sign-aligned quaternion mean,
normalised). It keeps the tiny roll/pitch (<= 0.002 rad) the estimates carry rather than
projecting onto yaw-only: the projection would move the gripper poses by up to ~0.5 mm for
nothing. Dimensions are the stored ones (no other source). Estimates that disagree by more than
`MAX_SPREAD_M` / `MAX_SPREAD_RAD` mean the object moved or the record is inconsistent: that is an
error naming the file and the landmark, never a silent average.

FK is passed in (`ArmFk`), so this module does not choose a robot model; the importer passes the
PR2 FK of `robots` with the torso height fitted to the 2014 data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pbd_model import geometry
from pipelines.importers.crowd2014.bags import ARMS, BagAction, BagError, RefFrame

__all__ = [
    "MAX_SPREAD_M",
    "MAX_SPREAD_RAD",
    "ArmFk",
    "RecoveredLandmark",
    "recover_landmarks",
]

FloatArray = NDArray[np.float64]
ArmFk = Callable[[str, FloatArray], FloatArray]
"""FK: (arm name "right" | "left", (N, 7) joint angles [rad]) -> (N, 7) end-effector poses in
the robot base frame, `x, y, z, qx, qy, qz, qw`."""

MAX_SPREAD_M: Final = 0.005  # [m] max distance of one step's estimate from the recovered pose
MAX_SPREAD_RAD: Final = 0.02  # [rad] max rotation of one step's estimate from it


@dataclass(frozen=True, slots=True)
class RecoveredLandmark:
    """One landmark of a seed at demonstration time.

    Attributes:
        name: `thing0`, ...
        pose: (7,) recovered bounding-box pose in the base frame [m, qx qy qz qw].
        dims: (3,) dimensions [m], as stored in the bag.
        stored_pose: (7,) the bag's `refFrameObject.pose` (not the demonstration-time pose).
        n_states: object-relative arm states it was recovered from.
        spread_m, spread_rad: largest disagreement of one state's estimate with `pose`.
        offset_m, offset_rad: how far `stored_pose` is from `pose` (position, rotation angle).
    """

    name: str
    pose: FloatArray
    dims: FloatArray
    stored_pose: FloatArray
    n_states: int
    spread_m: float
    spread_rad: float
    offset_m: float
    offset_rad: float

    def __post_init__(self) -> None:
        for name in ("pose", "dims", "stored_pose"):
            array = np.array(getattr(self, name), dtype=np.float64, copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)


def _mean_pose(poses: FloatArray) -> FloatArray:
    q = poses[:, 3:].copy()
    q[(q @ q[0]) < 0] *= -1.0  # q and -q are the same rotation: align before averaging
    mean_q = q.mean(axis=0)
    mean_q = geometry.canonical(mean_q / np.linalg.norm(mean_q))  # qw >= 0
    return np.concatenate([poses[:, :3].mean(axis=0), mean_q])


def recover_landmarks(action: BagAction, fk: ArmFk) -> tuple[RecoveredLandmark, ...]:
    """The demonstration-time pose of every landmark `action` references (see module doc).

    Args:
        action: a decoded seed bag.
        fk: the robot's FK per arm (`ArmFk`).

    Returns:
        One `RecoveredLandmark` per referenced landmark, in `action.landmarks` order.

    Raises:
        BagError: a landmark's per-step estimates disagree beyond the spread limits.
    """
    estimates: dict[str, list[FloatArray]] = {lm.name: [] for lm in action.landmarks}
    for arm in ARMS:
        arrays = action.arm_arrays(arm)
        rows = np.flatnonzero(arrays.ref_frames == RefFrame.OBJECT)
        if rows.size == 0:
            continue
        T_base_ee = np.asarray(fk(arm, arrays.joint_poses[rows]), dtype=np.float64)
        T_base_lm = geometry.compose(T_base_ee, geometry.invert(arrays.ee_poses[rows]))
        for row, pose in zip(rows, T_base_lm, strict=True):
            estimates[arrays.landmark_names[row]].append(pose)
    out = []
    problems: list[tuple[str, object, str]] = []
    for stored in action.landmarks:
        poses = np.array(estimates[stored.name])
        pose = _mean_pose(poses)
        spread_m = float(np.linalg.norm(poses[:, :3] - pose[:3], axis=1).max())
        spread_rad = float(geometry.angle_between(poses[:, 3:], pose[3:]).max())
        if spread_m > MAX_SPREAD_M or spread_rad > MAX_SPREAD_RAD:
            problems.append((f"landmark {stored.name}", f"{spread_m * 1000:.1f} mm, "
                             f"{spread_rad:.3f} rad",
                             f"estimates from the {len(poses)} object-relative steps disagree "
                             f"beyond {MAX_SPREAD_M * 1000:g} mm / {MAX_SPREAD_RAD:g} rad"))
            continue
        out.append(RecoveredLandmark(
            name=stored.name,
            pose=pose,
            dims=stored.dims,
            stored_pose=stored.pose,
            n_states=len(poses),
            spread_m=spread_m,
            spread_rad=spread_rad,
            offset_m=float(np.linalg.norm(stored.pose[:3] - pose[:3])),
            offset_rad=float(geometry.angle_between(stored.pose[3:], pose[3:])),
        ))
    if problems:
        raise BagError(action.path, "; ".join(f"{f}={v!r}: {r}" for f, v, r in problems),
                       problems)
    return tuple(out)
