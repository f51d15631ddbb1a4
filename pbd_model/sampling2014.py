"""The 2014 study's scenario generator (`generate-objects` branch, `Interaction.py` / `World.py`,
as issue 11 states it), next to ours in `pbd_model.active`: named `sample_scenario_2014` /
`sample_file_2014` so that a scenario says which generator drew it.

One object (landmark) is drawn as
- position x ~ U(0.40, 1.0), y ~ U(-0.48, 0.57) [m, robot base frame]; z = table height + h / 2;
- orientation qx = qy = 0, qz ~ U(0, 1), qw = sqrt(1 - qz^2): a yaw of 2 asin(qz) in [0, pi],
  NOT uniform (density cos(yaw / 2) / 2, more weight near 0);
- the reach prior (the paper's "prior based on the robot's reachable space"): the object's centre
  lies within a planar `REACH_RADIUS_M` = 0.881 m + |dims| / 2 (|dims| the norm of the box's
  l, w, h) of BOTH arms' `upper_arm_roll_link` (their x, y are an input: the robot layer knows
  them); a draw outside is re-drawn.
Objects are placed one after the other in the seed's landmark order; two objects overlap when
their centres are closer than the sum of their half footprint diagonals (sqrt(l^2 + w^2) / 2
each), and then ONLY THE NEW object is re-drawn (the ones placed stay).
A scenario file is re-sampled whole until the seed has exactly the file's target number of
unreachable poses (the per-file targets: `robots.scenes.stratum_2014`); the caller passes the
target and the seed's reachability as an oracle (`pbd_model.active.ReachabilityOracle`).

Differences from ours (`pbd_model.active.sample_landmark_poses`): ours draws yaw uniformly on
[-pi, pi), uses a caller's table rectangle without a reach prior, tests overlap exactly on the
oriented footprints and discards a whole scenario, and grades scenarios by difficulty instead of
re-sampling to a target. Randomness: an explicit `numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbd_model.active import ReachabilityOracle
from pbd_model.errors import ValidationError

__all__ = [
    "REACH_RADIUS_M",
    "X_RANGE_M",
    "Y_RANGE_M",
    "Generator2014",
    "Scenario2014",
    "draw_objects_2014",
    "footprints_overlap_2014",
    "sample_file_2014",
    "sample_scenario_2014",
    "within_reach_prior_2014",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

X_RANGE_M: Final = (0.40, 1.0)  # [m] base-frame x of an object's centre
Y_RANGE_M: Final = (-0.48, 0.57)  # [m] base-frame y
REACH_RADIUS_M: Final = 0.881  # [m] planar reach of an arm from its upper_arm_roll_link
_BATCH: Final = 64  # candidate draws per round while placing one object


@dataclass(frozen=True, slots=True)
class Generator2014:
    """The 2014 generator's inputs besides the objects.

    Attributes:
        table_height_m: z of the table surface [m] (an object rests on it: z = table + h / 2).
        arm_roots_xy_m: ((x, y) of the right arm's upper_arm_roll_link, (x, y) of the left's)
            [m, base frame].
        max_object_draws: draws of one object before giving up (the prior and overlaps reject).
        max_scenarios: whole scenarios drawn before `sample_file_2014` gives up on a target.
    """

    table_height_m: float
    arm_roots_xy_m: tuple[tuple[float, float], tuple[float, float]]
    max_object_draws: int = 100_000
    max_scenarios: int = 20_000

    def __post_init__(self) -> None:
        problems: list[tuple[str, object, str]] = []
        if not np.isfinite(self.table_height_m):
            problems.append(("table_height_m", self.table_height_m, "expected a finite number [m]"))
        roots = np.asarray(self.arm_roots_xy_m, dtype=np.float64)
        if roots.shape != (2, 2) or not np.isfinite(roots).all():
            problems.append(("arm_roots_xy_m", self.arm_roots_xy_m, "expected ((x, y), (x, y)) finite [m]"))
        for name in ("max_object_draws", "max_scenarios"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                problems.append((name, v, "expected an integer >= 1"))
        if problems:
            raise ValidationError.from_problems("Generator2014", problems)


@dataclass(frozen=True, slots=True)
class Scenario2014:
    """One generated scenario file: the landmark poses (L, 7) x, y, z, qx, qy, qz, qw in the base
    frame, the seed's unreachable count in it (= the target), and the scenarios drawn for it."""

    landmark_poses: FloatArray
    unreachable: int
    scenarios_drawn: int


def _dims(value: ArrayLike) -> FloatArray:
    dims = np.asarray(value, dtype=np.float64)
    if (dims.ndim != 2 or dims.shape[1] != 3 or dims.shape[0] < 1
            or not (np.isfinite(dims) & (dims > 0)).all()):
        raise ValidationError.from_problems(
            "2014 generator", [("landmark_dims", dims.tolist(), "expected (L, 3) positive l, w, h [m]")]
        )
    return dims


def draw_objects_2014(n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """n raw draws of one object's centre and orientation, before the prior and overlaps.

    Returns:
        (xy (n, 2) [m], quaternion (n, 4) qx, qy, qz, qw).
    """
    x = rng.uniform(*X_RANGE_M, n)
    y = rng.uniform(*Y_RANGE_M, n)
    qz = rng.uniform(0.0, 1.0, n)
    q = np.stack([np.zeros(n), np.zeros(n), qz, np.sqrt(1.0 - qz**2)], axis=1)
    return np.stack([x, y], axis=1), q


def within_reach_prior_2014(xy: ArrayLike, dims: ArrayLike, arm_roots_xy_m: ArrayLike) -> BoolArray:
    """(N,) True where the centre is within `REACH_RADIUS_M` + |dims| / 2 of both arm roots."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    radius = REACH_RADIUS_M + np.linalg.norm(np.asarray(dims, dtype=np.float64)) / 2.0
    roots = np.asarray(arm_roots_xy_m, dtype=np.float64)
    dist = np.linalg.norm(p[:, None, :] - roots[None, :, :], axis=2)  # (N, 2)
    return (dist <= radius).all(axis=1)


def footprints_overlap_2014(
    xy_a: ArrayLike, dims_a: ArrayLike, xy_b: ArrayLike, dims_b: ArrayLike
) -> BoolArray:
    """True where centres are closer than the sum of the half footprint diagonals (the 2014 rule,
    orientation-free); xy_a (N, 2) against one placed object (xy_b (2,), dims_b (3,))."""
    a = np.asarray(xy_a, dtype=np.float64).reshape(-1, 2)
    half = lambda d: np.hypot(d[0], d[1]) / 2.0  # noqa: E731
    gap = np.linalg.norm(a - np.asarray(xy_b, dtype=np.float64)[None], axis=1)
    return gap < half(np.asarray(dims_a)) + half(np.asarray(dims_b))


def sample_scenario_2014(
    landmark_dims: ArrayLike, rng: np.random.Generator, gen: Generator2014
) -> FloatArray:
    """One scenario: the objects placed in order, each re-drawn until it is inside the reach
    prior and overlaps none placed before (module docstring).

    Returns:
        (L, 7) poses in the base frame.

    Raises:
        ValidationError: bad dims, no Generator, or an object not placeable in
            `gen.max_object_draws` draws.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValidationError.from_problems(
            "2014 generator", [("rng", type(rng).__name__, "a numpy Generator")]
        )
    dims = _dims(landmark_dims)
    roots = np.asarray(gen.arm_roots_xy_m, dtype=np.float64)
    out = np.zeros((len(dims), 7))
    for i, d in enumerate(dims):
        drawn = 0
        while True:
            if drawn >= gen.max_object_draws:
                raise ValidationError.from_problems(
                    "2014 generator",
                    [(f"landmark {i}", d.tolist(), f"not placed in {gen.max_object_draws} draws")],
                )
            xy, q = draw_objects_2014(_BATCH, rng)
            drawn += _BATCH
            ok = within_reach_prior_2014(xy, d, roots)
            for j in range(i):
                ok &= ~footprints_overlap_2014(xy, d, out[j, :2], dims[j])
            hit = np.flatnonzero(ok)
            if hit.size:
                k = hit[0]  # the first valid draw: the same as re-drawing one at a time
                out[i, :2] = xy[k]
                out[i, 2] = gen.table_height_m + d[2] / 2.0
                out[i, 3:] = q[k]
                break
    return out


def sample_file_2014(
    landmark_dims: ArrayLike,
    target: int,
    oracle: ReachabilityOracle,
    rng: np.random.Generator,
    gen: Generator2014,
) -> Scenario2014:
    """One scenario file as the 2014 code generated it: scenarios re-sampled until the seed has
    exactly `target` unreachable poses (`oracle` answers (1, L, 7) -> (1, J) bool reachable).

    Raises:
        ValidationError: a negative target, an oracle answer not (1, J), or no scenario with
            the target within `gen.max_scenarios`.
    """
    if isinstance(target, bool) or not isinstance(target, int | np.integer) or target < 0:
        raise ValidationError.from_problems(
            "2014 generator", [("target", target, "expected an integer >= 0")]
        )
    for drawn in range(1, gen.max_scenarios + 1):
        poses = sample_scenario_2014(landmark_dims, rng, gen)
        reach = np.asarray(oracle(poses[None]), dtype=bool)
        if reach.ndim != 2 or reach.shape[0] != 1:
            raise ValidationError.from_problems(
                "2014 generator", [("oracle", reach.shape, "expected (1, J) bool")]
            )
        unreachable = int((~reach[0]).sum())
        if unreachable == target:
            return Scenario2014(poses, unreachable, drawn)
    raise ValidationError.from_problems(
        "2014 generator", [("target", int(target), f"no scenario with it in {gen.max_scenarios} draws")]
    )
