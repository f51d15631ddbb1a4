"""The PbD+A study (adaptation paper, section V) as scripted users: who demonstrates and edits what.

Each of the four scenarios has a source and a target action, programmed in two systems: the
baseline (steps are recorded and deleted only) and PbD+A (every edit of `pbd_model.adaptation`).
A `Program` is one such programming session: the demonstration it starts from (if any), the
landmarks the robot perceived, and its gestures in order, each either a DEMO gesture (a step
recorded by moving the arm or changing the gripper: one `Step`) or a MOD gesture (one GUI
interaction: edits sharing a `gesture_id`). The step lists follow the paper's V-D text exactly;
`TABLE_I` holds the paper's DEMO / MOD counts and times and `table_i_counts` recounts them from
the programs.

Decisions the paper leaves open:
- A "move arm" DEMO step keeps the gripper as it is; an "open/close gripper" step saves the same
  pose with the new state (pr2_pbd saves a step on every gripper change).
- Scenario 1 and 3 copies stay relative to the first box (as the paper moves them "10 cm to the
  right" rather than re-attaching them); scenario 2's target adapts by grouping the grasp and
  close poses and lowering them by `toy_grasp_lower_m`; scenario 3's target groups the
  leftmost box's place poses and shifts the three place groups 5 cm back in one gesture.
- Table I's eighth row reads "2, source | PbD+A | 0 | 2": it is scenario 2's *target* (the text
  and the counts say so); it is listed as a target here.
- Scenario 2's source is the same program as scenario 1's; it is programmed again so that each
  Table I row has its own demonstrations.

Programming times come from `OperatorModel`: a stated, *modelled* linear time per DEMO and per
MOD gesture plus a per-action overhead for each user group, fitted (non-negative least squares)
to Table I's mean times (the repeated scenario-2 source rows counted once), with per-session
lognormal noise whose spread is the median std/mean of the table's rows. Nothing else is tuned.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from pbd_model.action import Arm, Demonstration, FrameRef, Gripper, Step, record_step
from pbd_model.adaptation import (
    ChangeFrame,
    Duplicate,
    Edit,
    MoveGroup,
    Reorder,
    apply_edits,
    count_gestures,
    fresh_step_ids,
)
from pbd_model.errors import ValidationError
from pbd_model.geometry import quat_rotate
from pbd_model.landmarks import Landmark

__all__ = [
    "SCENARIOS",
    "TABLE_I",
    "DemoGesture",
    "ModGesture",
    "OperatorModel",
    "PbdaLayout",
    "Phase",
    "Program",
    "System",
    "TableIRow",
    "UserGroup",
    "fit_operator_model",
    "program_scenario",
    "program_study",
    "table_i_counts",
]

FloatArray = NDArray[np.float64]
System = Literal["baseline", "pbda"]
Phase = Literal["source", "target"]
UserGroup = Literal["expert", "novice"]
SCENARIOS: Final = (1, 2, 3, 4)
ARM: Final = Arm.RIGHT  # Fetch's single arm


@dataclass(frozen=True, slots=True)
class TableIRow:
    """One row of Table I: counts and the published mean / std times [s] (None: not measured)."""

    scenario: int
    phase: Phase
    system: System
    demo: int
    mod: int
    novice_mean_s: float | None
    novice_std_s: float | None
    expert_mean_s: float
    expert_std_s: float


TABLE_I: Final = (
    TableIRow(1, "source", "baseline", 6, 0, 124.0, 30.3, 42.3, 7.5),
    TableIRow(1, "target", "baseline", 12, 0, 245.8, 43.0, 88.3, 9.9),
    TableIRow(1, "source", "pbda", 6, 0, 131.0, 42.8, 46.3, 5.8),
    TableIRow(1, "target", "pbda", 0, 6, 190.6, 37.0, 29.0, 4.6),
    TableIRow(2, "source", "baseline", 6, 0, 124.0, 30.3, 42.3, 7.5),
    TableIRow(2, "target", "baseline", 6, 0, 118.6, 23.2, 52.3, 4.0),
    TableIRow(2, "source", "pbda", 6, 0, 131.0, 42.8, 46.3, 5.8),
    TableIRow(2, "target", "pbda", 0, 2, 56.6, 11.5, 14.0, 3.0),  # printed "2, source" (module doc)
    TableIRow(3, "source", "baseline", 21, 0, None, None, 103.7, 9.1),
    TableIRow(3, "target", "baseline", 21, 0, None, None, 90.0, 9.5),
    TableIRow(3, "source", "pbda", 7, 6, None, None, 68.7, 4.2),
    TableIRow(3, "target", "pbda", 0, 2, None, None, 32.0, 3.0),
    TableIRow(4, "source", "baseline", 12, 0, None, None, 89.0, 6.6),
    TableIRow(4, "target", "baseline", 12, 0, None, None, 89.3, 7.6),
    TableIRow(4, "source", "pbda", 12, 0, None, None, 87.3, 6.1),
    TableIRow(4, "target", "pbda", 0, 1, None, None, 18.7, 2.1),
)


# --------------------------------------------------------------------------- layout


@dataclass(frozen=True, slots=True, eq=False)
class PbdaLayout:
    """Where things are, as the scripted user needs it (built by `robots.pbda.layout()`).

    Attributes:
        landmarks: (scenario, phase) -> the landmarks perceived at the start of that phase; an
            object keeps its id across phases (box1 is box1 in the source and target scenes).
        bin_drop: "right" / "left" -> (3,) tool position [m] in base above that bin.
        grasp_quaternion: (4,) end-effector orientation of a top-down grasp (qx, qy, qz, qw).
        tool_offset_m: the tool point's distance along the end-effector x axis [m].
        approach_height_m: pre-grasp tool height above the grasp [m].
        toy_grasp_lower_m: how much lower the bath toy is grasped than a box [m].
        slide_lift_m: scenario 3 places a box this much above where it was grasped [m].
    """

    landmarks: Mapping[tuple[int, Phase], tuple[Landmark, ...]]
    bin_drop: Mapping[str, FloatArray]
    grasp_quaternion: FloatArray
    tool_offset_m: float = 0.0
    approach_height_m: float = 0.12
    toy_grasp_lower_m: float = 0.025
    slide_lift_m: float = 0.005

    def ee_pose(self, tool_position: ArrayLike) -> FloatArray:
        """(7,) T_base_ee that puts the tool point at `tool_position` (3,) [m]."""
        q = np.asarray(self.grasp_quaternion, dtype=np.float64)
        approach = quat_rotate(q, np.array([1.0, 0.0, 0.0]))
        return np.concatenate([np.asarray(tool_position, float) - approach * self.tool_offset_m, q])

    def scene(self, scenario: int, phase: Phase) -> tuple[Landmark, ...]:
        try:
            return self.landmarks[(scenario, phase)]
        except KeyError:
            raise ValidationError(f"layout: no landmarks for scenario={scenario!r} phase={phase!r}") from None


# --------------------------------------------------------------------------- gestures and programs


@dataclass(frozen=True, slots=True)
class DemoGesture:
    """A DEMO gesture: one step recorded by moving the arm or changing the gripper."""

    step: Step
    description: str


@dataclass(frozen=True, slots=True)
class ModGesture:
    """A MOD gesture: one GUI interaction, the edits that share `gesture_id`."""

    gesture_id: str
    edits: tuple[Edit, ...]
    description: str


Gesture = DemoGesture | ModGesture


@dataclass(frozen=True, slots=True, eq=False)
class Program:
    """One programming session of one action in one system.

    Attributes:
        scenario, phase, system: which Table I row it belongs to.
        demo_id, action_id: ids of the resulting demonstration and of its action (goal).
        parent: the program whose demonstration this one starts from (a copy), or None.
        landmarks: the landmarks perceived when it was programmed.
        gestures: DEMO and MOD gestures in order.
        demonstration: the result (the parent's steps, the recorded steps, the edits applied).
    """

    scenario: int
    phase: Phase
    system: System
    demo_id: str
    action_id: str
    parent: Program | None
    landmarks: tuple[Landmark, ...]
    gestures: tuple[Gesture, ...]
    demonstration: Demonstration

    @property
    def demo_count(self) -> int:
        return sum(isinstance(g, DemoGesture) for g in self.gestures)

    @property
    def mod_count(self) -> int:
        return count_gestures(e for g in self.gestures if isinstance(g, ModGesture) for e in g.edits)

    @property
    def edits(self) -> tuple[Edit, ...]:
        return tuple(e for g in self.gestures if isinstance(g, ModGesture) for e in g.edits)


class _Session:
    """Builds one program gesture by gesture (the scripted user's hands)."""

    def __init__(self, layout: PbdaLayout, demo_id: str, landmarks: Sequence[Landmark],
                 parent: Program | None):
        self.layout = layout
        self.demo_id = demo_id
        self.landmarks = tuple(landmarks)
        self.parent = parent
        if parent is not None:
            known = {lm.id for lm in parent.demonstration.landmarks}
            lms = parent.demonstration.landmarks + tuple(lm for lm in self.landmarks if lm.id not in known)
            self.demo: Demonstration | None = Demonstration(
                demo_id, parent.demonstration.all_steps, lms)
            self.gripper = parent.demonstration.arm_steps(ARM)[-1].gripper
        else:
            self.demo = None
            self.gripper = Gripper.CLOSED
        self.gestures: list[Gesture] = []
        self._n = 0 if self.demo is None else len(self.demo.step_ids)

    def _lm(self, lm_id: str) -> Landmark:
        for lm in self.landmarks:
            if lm.id == lm_id:
                return lm
        raise ValidationError(f"program {self.demo_id!r}: landmark={lm_id!r} not perceived")

    # DEMO gestures --------------------------------------------------------------------------
    def record(self, tool_position: ArrayLike, description: str, gripper: Gripper | None = None) -> str:
        if gripper is not None:
            self.gripper = gripper
        self._n += 1
        sid = f"s{self._n}"
        while self.demo is not None and sid in self.demo.step_ids:
            self._n += 1
            sid = f"s{self._n}"
        lms = self.demo.landmarks if self.demo is not None else self.landmarks
        step = record_step(sid, ARM, self.layout.ee_pose(tool_position), self.gripper, lms)
        steps = (self.demo.all_steps if self.demo is not None else ()) + (step,)
        self.demo = Demonstration(self.demo_id, steps, lms)
        self.gestures.append(DemoGesture(step, description))
        return sid

    def pick(self, lm_id: str, lower_m: float = 0.0) -> tuple[str, ...]:
        """DEMO 1-4: above the object, open, into the gripper, close. Returns the step ids."""
        c = self._lm(lm_id).pose.position
        grasp = c + np.array([0.0, 0.0, -lower_m])
        above = grasp + np.array([0.0, 0.0, self.layout.approach_height_m])
        return (
            self.record(above, f"move arm to center gripper above {lm_id}"),
            self.record(above, "open gripper", Gripper.OPEN),
            self.record(grasp, "move arm so that object is inside gripper"),
            self.record(grasp, "close gripper", Gripper.CLOSED),
        )

    def to_bin(self, side: str) -> tuple[str, ...]:
        """DEMO 5-6: above the bin, open."""
        drop = self.layout.bin_drop[side]
        return (self.record(drop, f"move gripper above the {side} bin"),
                self.record(drop, "open gripper", Gripper.OPEN))

    def slide(self, lm_id: str, dy_m: float) -> tuple[str, ...]:
        """Scenario 3's DEMO 5-7: move the held box dy_m to the left, open, retract."""
        c = self._lm(lm_id).pose.position
        place = c + np.array([0.0, dy_m, self.layout.slide_lift_m])
        up = place + np.array([0.0, 0.0, self.layout.approach_height_m])
        return (self.record(place, f"move {lm_id} {dy_m * 100:.0f} cm to the left"),
                self.record(place, "open gripper", Gripper.OPEN),
                self.record(up, "move gripper up"))

    # MOD gestures ---------------------------------------------------------------------------
    def mod(self, description: str, *edits: Edit) -> None:
        assert self.demo is not None
        self.demo = apply_edits(self.demo, edits)
        self.gestures.append(ModGesture(edits[0].gesture_id, tuple(edits), description))

    def gesture_id(self) -> str:
        return f"{self.demo_id}/g{len(self.gestures) + 1}"

    def copy_group(self, step_ids: Sequence[str], group: int, dy_m: float) -> tuple[str, ...]:
        """Three MOD gestures: copy the steps, make copies 2..group relative to their predecessors,
        move the first copy `dy_m` along base y (the rest follows)."""
        assert self.demo is not None
        new = fresh_step_ids(self.demo, step_ids)
        self.mod("copy each of the poses", Duplicate(tuple(step_ids), new, self.gesture_id()))
        g = self.gesture_id()
        self.mod(f"make copies 2..{group} relative to the poses that precede them",
                 *[ChangeFrame(new[k], FrameRef.step(new[k - 1]), g) for k in range(1, group)])
        self.mod(f"move the first copy {abs(dy_m) * 100:.0f} cm to the right",
                 MoveGroup((new[0],), 0.0, dy_m, 0.0, 0.0, 0.0, 0.0, self.gesture_id()))
        return new


def _program(scenario: int, phase: Phase, system: System, session: _Session) -> Program:
    assert session.demo is not None
    return Program(scenario, phase, system, session.demo_id, f"pbda/s{scenario}/{phase}", session.parent,
                   session.landmarks, tuple(session.gestures), session.demo)


def program_scenario(layout: PbdaLayout, scenario: int, system: System, prefix: str = "pbda"
                     ) -> tuple[Program, Program]:
    """The source and target programs of one scenario in one system (paper V-D, step by step).

    Args:
        layout: where things are.
        scenario: 1..4.
        system: "baseline" or "pbda".
        prefix: demonstration ids are "<prefix>/s<scenario>/<phase>/<system>".

    Raises:
        ValidationError: an unknown scenario or system.
    """
    if scenario not in SCENARIOS or system not in ("baseline", "pbda"):
        raise ValidationError(f"program_scenario: scenario={scenario!r} (1..4), system={system!r} "
                              "(baseline | pbda)")
    ids = {p: f"{prefix}/s{scenario}/{p}/{system}" for p in ("source", "target")}
    src = _Session(layout, ids["source"], layout.scene(scenario, "source"), None)
    if scenario in (1, 2):
        src.pick("box1")
        src.to_bin("right")
    elif scenario == 3:
        if system == "baseline":
            for lm in ("box1", "box2", "box3"):
                src.pick(lm)
                src.slide(lm, 0.10)
        else:
            first = src.pick("box1") + src.slide("box1", 0.10)
            src.copy_group(first, 7, -0.10)
            src.copy_group(first, 7, -0.20)
    else:
        src.pick("box1")
        src.to_bin("left")
        src.pick("box2")
        src.to_bin("right")
    source = _program(scenario, "source", system, src)

    tgt_scene = layout.scene(scenario, "target")
    if system == "baseline":
        # Scenario 1 builds on the source; the others start from scratch (paper V-D).
        tgt = _Session(layout, ids["target"], tgt_scene, source if scenario == 1 else None)
        if scenario == 1:
            for lm in ("box2", "box3"):
                tgt.pick(lm)
                tgt.to_bin("right")
        elif scenario == 2:
            tgt.pick("toy", layout.toy_grasp_lower_m)
            tgt.to_bin("right")
        elif scenario == 3:
            for lm in ("box1", "box2", "box3"):
                tgt.pick(lm)
                tgt.slide(lm, 0.05)
        else:
            tgt.pick("box2")
            tgt.to_bin("right")
            tgt.pick("box1")
            tgt.to_bin("left")
        return source, _program(scenario, "target", system, tgt)

    tgt = _Session(layout, ids["target"], tgt_scene, source)
    steps = source.demonstration.arm_steps(ARM)
    sid = [s.id for s in steps]
    if scenario == 1:
        tgt.copy_group(sid, 4, -0.10)
        tgt.copy_group(sid, 4, -0.20)
    elif scenario == 2:
        g = tgt.gesture_id()
        tgt.mod("make the close pose relative to the grasp pose",
                ChangeFrame(sid[3], FrameRef.step(sid[2]), g))
        tgt.mod(f"move the grasp pose {layout.toy_grasp_lower_m * 100:.1f} cm lower",
                MoveGroup((sid[2],), 0.0, 0.0, -layout.toy_grasp_lower_m, 0.0, 0.0, 0.0, tgt.gesture_id()))
    elif scenario == 3:
        # place poses of each box: steps 5..7 of each group of 7
        places = [sid[k * 7 + 4] for k in range(3)]
        g = tgt.gesture_id()
        tgt.mod("group the place poses of the first box",
                ChangeFrame(sid[5], FrameRef.step(sid[4]), g), ChangeFrame(sid[6], FrameRef.step(sid[5]), g))
        tgt.mod("shift the place poses 5 cm back to the right",
                MoveGroup(tuple(places), 0.0, -0.05, 0.0, 0.0, 0.0, 0.0, tgt.gesture_id()))
    else:
        tgt.mod("reorder: the rightmost box first", Reorder(ARM, tuple(sid[6:] + sid[:6]), tgt.gesture_id()))
    return source, _program(scenario, "target", system, tgt)


def program_study(layout: PbdaLayout, prefix: str = "pbda") -> tuple[Program, ...]:
    """Every program of Table I, in its row order (scenario, then system, source before target)."""
    out: list[Program] = []
    systems: tuple[System, ...] = ("baseline", "pbda")
    for s in SCENARIOS:
        for system in systems:
            out.extend(program_scenario(layout, s, system, prefix))
    return tuple(out)


def table_i_counts(programs: Sequence[Program]) -> list[tuple[int, Phase, System, int, int]]:
    """(scenario, phase, system, DEMO, MOD) of each program: the counts of Table I."""
    return [(p.scenario, p.phase, p.system, p.demo_count, p.mod_count) for p in programs]


# --------------------------------------------------------------------------- operator time model


@dataclass(frozen=True, slots=True)
class OperatorModel:
    """Modelled programming time of one session [s]: overhead + DEMO x per_demo + MOD x per_mod,
    times a lognormal factor exp(N(0, sigma^2) - sigma^2 / 2) (mean 1). Labelled *modelled*."""

    group: UserGroup
    overhead_s: float
    per_demo_s: float
    per_mod_s: float
    sigma: float
    fit_rms_s: float

    def mean_seconds(self, demo: int, mod: int) -> float:
        return self.overhead_s + demo * self.per_demo_s + mod * self.per_mod_s

    def gesture_times(self, kinds: Sequence[Literal["demo", "mod"]], rng: np.random.Generator) -> FloatArray:
        """(len(kinds) + 1,) seconds since the session start of each gesture and of the end.

        Half the overhead comes before the first gesture, half after the last; the session's
        noise factor scales every interval.
        """
        factor = float(np.exp(rng.normal(0.0, self.sigma) - self.sigma**2 / 2))
        durations = np.array([self.per_demo_s if k == "demo" else self.per_mod_s for k in kinds])
        marks = self.overhead_s / 2 + np.cumsum(durations)
        end = self.overhead_s + durations.sum()
        return np.append(marks, end) * factor


def fit_operator_model(group: UserGroup, rows: Sequence[TableIRow] = TABLE_I) -> OperatorModel:
    """Fit overhead, per-DEMO and per-MOD seconds (non-negative least squares) to Table I's mean
    times of one user group; sigma is the median std / mean of those rows. The scenario-2 source
    rows repeat scenario 1's measurement and are counted once."""
    use = [r for r in rows if not (r.scenario == 2 and r.phase == "source")]
    if group == "novice":
        use = [r for r in use if r.novice_mean_s is not None]
        y = np.array([r.novice_mean_s for r in use], float)
        sd = np.array([r.novice_std_s for r in use], float)
    elif group == "expert":
        y = np.array([r.expert_mean_s for r in use], float)
        sd = np.array([r.expert_std_s for r in use], float)
    else:
        raise ValidationError(f"operator model: group={group!r}: expected expert | novice")
    A = np.array([[1.0, r.demo, r.mod] for r in use])
    x, _ = nnls(A, y)
    rms = float(np.sqrt(np.mean((A @ x - y) ** 2)))
    return OperatorModel(group, float(x[0]), float(x[1]), float(x[2]), float(np.median(sd / y)), rms)
