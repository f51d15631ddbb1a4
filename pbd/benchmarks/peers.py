"""The IK libraries a user would pick, run beside the engine on the same targets and limits.

`pbd bench reachability --peers` calls `run_peers`. Solvers (each one a row of the table):
- the engine (`robots.reachability.reachable`), batched;
- TRAC-IK through `pytracik` (the PR2's usual IK in ROS), once with its own defaults (timeout
  5 ms, tolerance 1e-5, "Speed") and once with the timeout that agrees best with the union
  (chosen by a sweep on the first `probe` targets: the smallest timeout of the best agreement);
- `ikpy` (scipy least squares on its own URDF chain), where it supports the chain;
- the Pinocchio CLIK loop a user would write (`reference.naive_reachable`: from the middle of
  the ranges, then 5 random starts);
- the reference solver (`reference.reference_reachable`: 20-start CLIK, then a dense
  closed-form sweep).
All get the same targets (a random subsample of the benchmark's mixed targets, so the same mix
of reachable and perturbed-out-of-reach poses) and the same joint limits: the arm's limit set
(`ArmChain.limits`: the PR2's soft safety-controller limits by default, `--limits hard` for the
URDF's `<limit>`s; `ArmChain.lower`, `ArmChain.upper`). TRAC-IK (pytracik 0.0.3 reads all-zero limits
from example-robot-data's `pr2.urdf`) and ikpy get them set explicitly, and read back and
checked before any query. The
PR2's TRAC-IK and ikpy chains start at `torso_lift_link`: targets are expressed there at the
arm's locked torso height (`ArmChain.torso`, from `robots.calibration`), by Pinocchio's FK of the
full model. Per-pose peers start from the middle of the joint ranges (continuous joints at 0).

What counts: a solver's "reachable" is its own claim (TRAC-IK: a solution returned; ikpy: its
answer reproduces the target by ikpy's own FK within the engine's tolerance, the check a user
would make since ikpy always returns a best effort; the engine and the CLIK loops certify their
own). Every claimed solution is then verified in float64 by Pinocchio's FK (<= 1 mm,
<= 0.01 rad) and the limits: a claim that fails is a false positive. The union reference of a
target is "some solver's solution verified"; agreement is the share of targets where a solver's
claim equals it, false negatives the union-reachable targets it did not claim. Each per-pose
peer works through the targets in order until its wall-clock budget (60 s by default) runs out;
its row says how many it did, and its figures are over those (the order is random, so every
prefix has the same mix). Speeds: queries per CPU second of this process (per core: TRAC-IK
runs two solver threads per query, the engine two worker threads) and per wall second. TRAC-IK's
timeout is wall-clock, so on a loaded machine it finds less than on a quiet one.

A library that cannot be imported or built here gets a row saying so, and no numbers: never a
stand-in under its name.
"""

from __future__ import annotations

import os
import time
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from pbd_model import geometry
from robots.kinematics import ArmChain, within_limits
from robots.reachability import POSITION_TOLERANCE_M, ROTATION_TOLERANCE_RAD
from robots.reachability.reference import naive_reachable, pin_pose_errors, reference_reachable

__all__ = [
    "IkpySolver",
    "PeerRow",
    "TracIkSolver",
    "chain_base",
    "run_peers",
    "table",
    "verify",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TRACIK_TIMEOUTS_S: Final = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)  # swept for best agreement
_UNLIMITED: Final = 1e30  # TRAC-IK marks continuous joints with +-FLT_MAX bounds


class PeerUnavailable(RuntimeError):
    """A peer library that cannot be imported or cannot build the arm's chain here."""


@dataclass(slots=True)
class PeerRow:
    """One solver's row: what it claimed on the targets it did, and how fast.

    Attributes:
        solver: the row's name; settings: how it was run; status: "ok" or why it did not run.
        n: targets done (a prefix of the shared targets); claimed: (n,) its "reachable"s;
        q: (n, dof) its joint solutions (NaN where none); cpu_s, wall_s: time for the n queries.
    """

    solver: str
    settings: str
    status: str = "ok"
    n: int = 0
    claimed: BoolArray = field(default_factory=lambda: np.zeros(0, bool))
    q: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    cpu_s: float = 0.0
    wall_s: float = 0.0
    verified: BoolArray = field(default_factory=lambda: np.zeros(0, bool))


def verify(arm: ArmChain, q: FloatArray, poses: FloatArray) -> BoolArray:
    """(N,) True where q (N, dof) is finite, within the arm's limits (no tolerance), and its
    float64 Pinocchio FK reproduces the pose (N, 7) within the engine's tolerance."""
    out = np.zeros(len(q), bool)
    fin = np.flatnonzero(np.isfinite(q).all(axis=1))
    if fin.size:
        perr, rerr = pin_pose_errors(arm, q[fin], poses[fin])
        good = (perr <= POSITION_TOLERANCE_M) & (rerr <= ROTATION_TOLERANCE_RAD)
        out[fin] = good & within_limits(arm, q[fin], tol=0.0)
    return out


def chain_base(arm: ArmChain) -> tuple[str, pin.SE3]:
    """The link the peers' chains start at, and T_base_chainbase.

    PR2 (torso locked): `torso_lift_link` at the arm's torso value, placed by Pinocchio's FK of
    the full model; Fetch (torso a joint of the arm): the arm's base frame itself.
    """
    if arm.torso is None:
        return arm.base_frame, pin.SE3.Identity()
    model = pin.buildModelFromUrdf(arm.urdf)
    data = model.createData()
    x = pin.neutral(model)
    x[model.idx_qs[model.getJointId("torso_lift_joint")]] = arm.torso
    pin.framesForwardKinematics(model, data, x)
    T = data.oMf[model.getFrameId(arm.base_frame)].inverse() * data.oMf[
        model.getFrameId("torso_lift_link")]
    return "torso_lift_link", T


def _targets_in(T_base_chain: pin.SE3, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Targets (N, 7) in the base -> rotations (N, 3, 3) and positions (N, 3) in the chain base."""
    R = geometry.quat_to_matrix(poses[:, 3:])
    Rc = T_base_chain.rotation.T
    return Rc @ R, (poses[:, :3] - T_base_chain.translation) @ Rc.T


def _start(arm: ArmChain) -> FloatArray:
    return np.where(arm.limited, 0.5 * (arm.lower + arm.upper), 0.0)


def _wrap(arm: ArmChain, q: FloatArray) -> FloatArray:
    """Continuous joints into [-pi, pi), as the engine reports them."""
    q = q.copy()
    cont = np.asarray(arm.continuous)
    q[..., cont] = np.mod(q[..., cont] + np.pi, 2 * np.pi) - np.pi
    return q


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C++ writes to fd 1 (KDL's URDF parser prints warnings there; --json needs a clean
    stdout)."""
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


class TracIkSolver:
    """TRAC-IK (pytracik) on the arm's URDF chain, limits set from the arm and checked.

    Args:
        arm: the arm; its limits are the ones set.
        timeout: [s] per query (None: TRAC-IK's default, 5 ms); epsilon: TRAC-IK's tolerance
            (None: its default, 1e-5).

    Raises:
        PeerUnavailable: pytracik is not installed or cannot build the chain.
        RuntimeError: the limits read back differ from the ones set.
    """

    def __init__(self, arm: ArmChain, timeout: float | None = None, epsilon: float | None = None):
        try:
            import pytracik
            from trac_ik import TracIK
        except ImportError as err:
            raise PeerUnavailable(f"pytracik not installed ({err})") from err
        self.arm = arm
        self.base, self.T_base_chain = chain_base(arm)
        options = (("timeout", timeout), ("epsilon", epsilon))
        kwargs: dict[str, Any] = {k: v for k, v in options if v is not None}
        try:
            with _quiet_stdout():
                self._t = TracIK(self.base, arm.ee_frame, arm.urdf, **kwargs)
        except Exception as err:  # the C++ side raises whatever it raises
            raise PeerUnavailable(f"pytracik cannot build {self.base} -> {arm.ee_frame}: {err}"
                                  ) from err
        if self._t.dof != arm.dof:
            raise PeerUnavailable(f"pytracik's chain has {self._t.dof} joints, the arm {arm.dof}")
        self.timeout = self._t._timeout
        self.epsilon = self._t._epsilon
        self.limits_read = self._t.joint_limits
        lo_read, hi_read = self.limits_read
        lim = arm.limited
        lo = np.where(lim, arm.lower, lo_read)
        hi = np.where(lim, arm.upper, hi_read)
        self._t.joint_limits = (lo.tolist(), hi.tolist())
        lo_set, hi_set = self._t.joint_limits
        if not (np.array_equal(lo_set[lim], arm.lower[lim])
                and np.array_equal(hi_set[lim], arm.upper[lim])
                and (lo_set[~lim] <= -_UNLIMITED).all() and (hi_set[~lim] >= _UNLIMITED).all()):
            raise RuntimeError(f"pytracik limits read back {lo_set}, {hi_set}; set "
                               f"{arm.lower}, {arm.upper} (continuous joints unlimited)")
        self._ik = pytracik.ik
        self._seed = _start(arm)

    @property
    def settings(self) -> str:
        return (f"timeout {self.timeout * 1e3:g} ms, eps {self.epsilon:g}, Speed, "
                f"from {self.base}")

    def queries(self, poses: FloatArray) -> Iterator[Callable[[], FloatArray | None]]:
        """One callable per target (conversion done up front, outside any timing)."""
        R, p = _targets_in(self.T_base_chain, poses)
        quat = geometry.quat_from_matrix(R)
        solver, ik, seed = self._t._ik_solver, self._ik, self._seed
        for i in range(len(poses)):
            x, y, z = p[i]
            qx, qy, qz, qw = quat[i]

            def one(x=x, y=y, z=z, qx=qx, qy=qy, qz=qz, qw=qw) -> FloatArray | None:
                r = ik(solver, seed, x, y, z, qx, qy, qz, qw)
                return r[1:] if r[0] >= 0 else None

            yield one


def _urdf_chain(urdf: str, base: str, tip: str) -> list[str]:
    """Alternating link and joint names from `base` to `tip` (ikpy's `base_elements`)."""
    root = ET.parse(urdf).getroot()

    def link_of(joint: ET.Element, tag: str) -> str:  # the joint's <child> or <parent> link
        el = joint.find(tag)
        name = None if el is None else el.get("link")
        if name is None:
            raise PeerUnavailable(f"{urdf}: joint {joint.get('name')!r} has no <{tag} link=...>")
        return name

    parent_of = {link_of(j, "child"): (j.get("name", ""), link_of(j, "parent"))
                 for j in root.findall("joint")}
    out, link = [tip], tip
    while link != base:
        if link not in parent_of:
            raise PeerUnavailable(f"{urdf}: no chain from {base} to {tip}")
        joint, link = parent_of[link]
        out = [link, joint, *out]
    return out


class IkpySolver:
    """ikpy on the arm's URDF chain (from the chain base to the end-effector link).

    Its bounds are set from the arm's limits and checked; it always returns a best effort, so
    "reachable" is what a user would check: ikpy's own FK of the answer within the tolerance.

    Raises:
        PeerUnavailable: ikpy is not installed, or its chain is not the arm's joints.
    """

    def __init__(self, arm: ArmChain):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import ikpy.chain
        except ImportError as err:
            raise PeerUnavailable(f"ikpy not installed ({err})") from err
        self.arm = arm
        self.base, self.T_base_chain = chain_base(arm)
        names = _urdf_chain(arm.urdf, self.base, arm.ee_frame)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ikpy warns about fixed joints it is given
            full = ikpy.chain.Chain.from_urdf_file(arm.urdf, base_elements=names)
            # ikpy walks on past the tip (gripper frames); keep links up to the tip's joint
            joints = set(names[1::2])
            last = max(i for i, link in enumerate(full.links) if link.name in joints)
            links = full.links[: last + 1]
            mask = [link.joint_type != "fixed" for link in links]
            self._chain = ikpy.chain.Chain(links, active_links_mask=mask)
        self._active = [i for i, m in enumerate(mask) if m]
        active_names = [links[i].name for i in self._active]
        if active_names != list(arm.joint_names):
            raise PeerUnavailable(f"ikpy's chain moves {active_names}, the arm {arm.joint_names}")
        for j, i in enumerate(self._active):
            if not arm.continuous[j]:
                links[i].bounds = (float(arm.lower[j]), float(arm.upper[j]))
        bounds = np.array([links[i].bounds for i in self._active], dtype=np.float64)
        lim = arm.limited
        if not (np.array_equal(bounds[lim, 0], arm.lower[lim])
                and np.array_equal(bounds[lim, 1], arm.upper[lim])
                and np.isinf(bounds[~lim]).all()):
            raise RuntimeError(f"ikpy bounds {bounds.tolist()} are not the arm's limits")
        self._init = np.zeros(len(links))
        self._init[self._active] = _start(arm)

    @property
    def settings(self) -> str:
        return f"least_squares, defaults, from {self.base}"

    def queries(self, poses: FloatArray) -> Iterator[Callable[[], FloatArray | None]]:
        R, p = _targets_in(self.T_base_chain, poses)
        chain, init, active = self._chain, self._init, self._active

        def one_at(i: int) -> FloatArray | None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                x = chain.inverse_kinematics(p[i], R[i], orientation_mode="all",
                                             initial_position=init)
            F = np.asarray(chain.forward_kinematics(list(x)))
            perr = np.linalg.norm(F[:3, 3] - p[i])
            rerr = np.linalg.norm(pin.log3(R[i].T @ F[:3, :3]))
            ok = perr <= POSITION_TOLERANCE_M and rerr <= ROTATION_TOLERANCE_RAD
            return np.asarray(x)[active] if ok else None

        for i in range(len(poses)):
            yield lambda i=i: one_at(i)


def _per_pose(arm: ArmChain, name: str, settings: str,
              queries: Iterator[Callable[[], FloatArray | None]], n: int, budget_s: float
              ) -> PeerRow:
    """Run one query after the other until all n are done or the wall budget is spent."""
    claimed = np.zeros(n, bool)
    q = np.full((n, arm.dof), np.nan)
    done = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for one in queries:
        sol = one()
        if sol is not None:
            claimed[done] = True
            q[done] = sol
        done += 1
        if time.perf_counter() - t0 > budget_s:
            break
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return PeerRow(name, settings, n=done, claimed=claimed[:done], q=_wrap(arm, q[:done]),
                   cpu_s=cpu, wall_s=wall)


def _pin_loop(arm: ArmChain, solve: Callable[[FloatArray], tuple[BoolArray, FloatArray]],
              poses: FloatArray) -> Iterator[Callable[[], FloatArray | None]]:
    for i in range(len(poses)):
        def one(i: int = i) -> FloatArray | None:
            ok, q = solve(poses[i : i + 1])
            return q[0] if ok[0] else None
        yield one


def _unavailable(name: str, err: Exception) -> PeerRow:
    return PeerRow(name, "-", status=f"not run: {err}")


def _sweep_tracik(arm: ArmChain, poses: FloatArray, union: BoolArray, budget_s: float
                  ) -> tuple[float, list[dict]]:
    """The smallest swept timeout of the best agreement on `poses` (union: verified so far,
    updated in place with TRAC-IK's verified answers)."""
    runs = []
    for timeout in TRACIK_TIMEOUTS_S:
        s = TracIkSolver(arm, timeout=timeout)
        row = _per_pose(arm, "", "", s.queries(poses), len(poses), budget_s)
        ver = verify(arm, row.q, poses[: row.n])
        union[: row.n] |= ver & row.claimed
        runs.append({"timeout_s": timeout, "n": row.n, "claimed": row.claimed})
    scored = []
    for r in runs:
        agree = float((r["claimed"] == union[: r["n"]]).mean()) if r["n"] else 0.0
        scored.append({"timeout_s": r["timeout_s"], "n": r["n"], "agreement": round(agree, 5)})
    best = max(s["agreement"] for s in scored)
    return min(s["timeout_s"] for s in scored if s["agreement"] == best), scored


def run_peers(arm: ArmChain, poses: FloatArray, engine_ok: BoolArray, engine_q: FloatArray,
              engine_queries_per_s: float, engine_cpu_queries_per_s: float, *,
              rng: np.random.Generator, budget_s: float = 60.0, probe: int = 200,
              reference: bool = True) -> dict:
    """Run every peer on `poses` (the shared subsample), the engine's answers on them given.

    Args:
        arm: the arm (its limits are every solver's limits).
        poses: (M, 7) the shared targets, in random order.
        engine_ok, engine_q: the engine's answers on them (from its timed run on all targets).
        engine_queries_per_s, engine_cpu_queries_per_s: its speed on all targets (wall, CPU).
        rng: for the CLIK loops' random starts.
        budget_s: wall-clock budget per peer [s].
        probe: targets of the TRAC-IK timeout sweep (the first ones).
        reference: also run the reference solver (20-start CLIK + dense sweep).

    Returns:
        A dict for the JSON line: the settings, the sweep, and one entry per row.
    """
    m = len(poses)
    rows: list[PeerRow] = [PeerRow("engine", "closed-form search (this project)", n=m,
                                   claimed=engine_ok.copy(), q=engine_q.copy(),
                                   cpu_s=m / engine_cpu_queries_per_s,
                                   wall_s=m / engine_queries_per_s)]
    union = np.zeros(m, bool)

    def add(row: PeerRow) -> None:
        if row.status == "ok":
            row.verified = verify(arm, row.q, poses[: row.n]) & row.claimed
            union[: row.n] |= row.verified
        rows.append(row)

    add(rows.pop())
    sweep: list[dict] = []
    try:
        default = TracIkSolver(arm)
        add(_per_pose(arm, "TRAC-IK", default.settings, default.queries(poses), m, budget_s))
        best_timeout, sweep = _sweep_tracik(arm, poses[:probe], union, budget_s / 4)
        tuned = TracIkSolver(arm, timeout=best_timeout)
        add(_per_pose(arm, "TRAC-IK best timeout", tuned.settings + " (best of the sweep)",
                      tuned.queries(poses), m, budget_s))
    except PeerUnavailable as err:
        add(_unavailable("TRAC-IK", err))
    try:
        ik = IkpySolver(arm)
        add(_per_pose(arm, "ikpy", ik.settings, ik.queries(poses), m, budget_s))
    except PeerUnavailable as err:
        add(_unavailable("ikpy", err))
    clik_rng = np.random.default_rng(rng.integers(2**63))
    add(_per_pose(
        arm, "Pinocchio CLIK loop", "mid-range start + 5 random, 100 it, DLS 1e-4",
        _pin_loop(arm, lambda P: naive_reachable(arm, P, clik_rng), poses), m, budget_s))
    if reference:
        ref_rng = np.random.default_rng(rng.integers(2**63))
        dense = {"dense_roll": 2048, "dense_torso": 1} if arm.torso is not None else \
            {"dense_roll": 512, "dense_torso": 24}
        add(_per_pose(
            arm, "reference", "20-start CLIK, then dense closed-form sweep",
            _pin_loop(arm, lambda P: reference_reachable(arm, P, ref_rng, **dense), poses),
            m, budget_s))
    figures = [_row_figures(r, union) for r in rows]
    tracik = next((f for f in figures if f["solver"] == "TRAC-IK" and f["status"] == "ok"), None)
    return {
        "n": m,
        "budget_s": budget_s,
        "limits": {"set": arm.limits, "lower": arm.lower.tolist(), "upper": arm.upper.tolist()},
        "union_reachable_share": round(float(union.mean()), 5),
        "tracik_sweep": sweep,
        "engine_to_tracik_per_cpu_s": round(engine_cpu_queries_per_s
                                            / tracik["queries_per_cpu_s"], 1) if tracik else None,
        "rows": figures,
    }


def _row_figures(r: PeerRow, union: BoolArray) -> dict:
    if r.status != "ok":
        return {"solver": r.solver, "settings": r.settings, "status": r.status}
    u = union[: r.n]
    n = max(r.n, 1)
    return {
        "solver": r.solver,
        "settings": r.settings,
        "status": r.status,
        "n": r.n,
        "queries_per_cpu_s": round(r.n / r.cpu_s, 1) if r.cpu_s > 0 else None,
        "queries_per_s": round(r.n / r.wall_s, 1) if r.wall_s > 0 else None,
        "cpu_s": round(r.cpu_s, 3),
        "wall_s": round(r.wall_s, 3),
        "reachable_share": round(float(r.claimed.mean()) if r.n else 0.0, 5),
        "agreement_with_union": round(float((r.claimed == u).sum() / n), 5),
        "false_positives": int((r.claimed & ~r.verified).sum()),
        "false_negatives_vs_union": int((u & ~r.claimed).sum()),
    }


def table(peers: dict) -> str:
    """The peers' table (one line per solver)."""
    head = (f"  peers on {peers['n']:,} shared targets (union reference: "
            f"{peers['union_reachable_share']:.1%} reachable), {peers['limits']['set']} limits, "
            f"budget {peers['budget_s']:g} s each")
    cols = (f"    {'solver':<22}{'n':>6}{'q/CPU-s':>12}{'q/s wall':>11}{'reach':>8}"
            f"{'agree':>9}{'FP':>4}{'FN':>5}  settings")
    lines = [head, cols]
    for r in peers["rows"]:
        if r["status"] != "ok":
            lines.append(f"    {r['solver']:<22}{r['status']}")
            continue
        lines.append(
            f"    {r['solver']:<22}{r['n']:>6}{r['queries_per_cpu_s']:>12,.1f}"
            f"{r['queries_per_s']:>11,.1f}{r['reachable_share']:>8.1%}"
            f"{r['agreement_with_union']:>9.2%}{r['false_positives']:>4}"
            f"{r['false_negatives_vs_union']:>5}  {r['settings']}")
    if peers["tracik_sweep"]:
        sw = ", ".join(f"{s['timeout_s'] * 1e3:g} ms {s['agreement']:.1%}"
                       for s in peers["tracik_sweep"])
        lines.append(f"    TRAC-IK timeout sweep (agreement on the first targets): {sw}")
    return "\n".join(lines)
