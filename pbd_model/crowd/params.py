"""The parameters of the simulated crowd, as one frozen value (storable as JSON in an event).

Every number here is either FITTED to the 2014 data of workers experiment4..19 by
`pbd_model.crowd.fit.fit_parameters` (the defaults below are the values that fit produced on the
full fitting set, see docs in `fit`), or STATED: a modelling choice the data cannot identify,
named as such in its comment. Nothing is tuned by hand to match a figure. Units: metres,
radians, seconds; probabilities in [0, 1].
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from pbd_model.errors import ValidationError

__all__ = [
    "DEFAULTS_FITTED_ON",
    "ConfidenceParameters",
    "CrowdParameters",
    "EditParameters",
    "QuestionnaireItem",
    "QuestionnaireParameters",
    "TimeParameters",
]


DEFAULTS_FITTED_ON = (
    "crowd-pbd-2014 experiment4..19 (defaults: fit_parameters on that data with the PR2's soft "
    "joint limits, rounded to 6 digits; tests/pipelines/test_simulate_fit.py re-fits and compares)"
)


DRAG_ENDS = ("first", "full")


def _check(obj: object, where: str, rules: dict[str, tuple[float, float]]) -> None:
    problems: list[tuple[str, object, str]] = []
    for name, (lo, hi) in rules.items():
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
            problems.append((name, v, f"expected a finite number in [{lo}, {hi}]"))
    if problems:
        raise ValidationError.from_problems(where, problems)


@dataclass(frozen=True, slots=True)
class EditParameters:
    """How a simulated worker edits poses with the GUI's 6-DoF controls.

    Attributes:
        drag_log_mean_m, drag_log_sd_m: a drag's length is LogNormal(mean, sd) of metres
            (FITTED: log of the translation of moved steps in the 2014 fixes).
        direction_noise: sd of the isotropic noise added to the unit vector toward the arm's
            shoulder before normalising (FITTED: matches the median angle between the observed
            displacement of unreachable steps and the shoulder direction).
        p_rotate: chance a drag also turns the pose about one of its own axes (FITTED: share of
            moved steps with a rotation > `ROTATION_EPS_RAD`).
        rotate_log_mean_rad, rotate_log_sd_rad: that turn is LogNormal(mean, sd) of radians
            (FITTED: rotations of the moved steps that turned).
        p_approach: chance per task that the worker first turns the approach direction: every
            step relative to the landmark of the first unreachable step is turned about the
            landmark's vertical axis (FITTED: share of fixes whose landmark-relative steps all
            turned about the landmark z by > `APPROACH_MIN_YAW_RAD`).
        p_neighbour: chance that, after fixing a marker, the worker moves each adjacent step of
            the same arm and frame by the same displacement (FITTED: share of seed-reachable
            steps adjacent to a seed-unreachable step that moved).
        p_other: chance a step neither unreachable nor adjacent is nudged (FITTED likewise).
        give_up_logit: logit of the chance to give up when starting on a marker, for a worker
            of average skill (FITTED: MLE of P(fix complete) = prod over markers (1 - p)).
        give_up_skill: change of that logit per unit of worker skill (FITTED jointly).
        max_attempts: drags per marker before the worker leaves it (STATED: 4).
        drag_increments: reachability checked at this many points along a drag; the worker stops
            at the first reachable one, as when the marker's colour turns (STATED: 5).
        approach_candidates: yaw angles the worker tries when turning the approach (STATED: 8,
            every 45 degrees).
        drag_end: "first" - stop dragging as soon as the marker turns reachable; "full" - finish
            the drawn drag when its end is reachable (else stop at the first reachable point).
            A model choice the data cannot fit continuously: SELECTED on the fit workers
            (`fit.select_drag_end`), never on the held-out ones.
    """

    drag_log_mean_m: float = -2.186088
    drag_log_sd_m: float = 0.9499
    direction_noise: float = 0.812449
    p_rotate: float = 0.603896
    rotate_log_mean_rad: float = -0.837013
    rotate_log_sd_rad: float = 1.06089
    p_approach: float = 0.042373
    p_neighbour: float = 0.101382
    p_other: float = 0.013377
    give_up_logit: float = -3.04858
    give_up_skill: float = -0.682893
    max_attempts: int = 4
    drag_increments: int = 5
    approach_candidates: int = 8
    drag_end: str = "first"

    def __post_init__(self) -> None:
        _check(
            self,
            "EditParameters",
            {
                "drag_log_mean_m": (-10, 2),
                "drag_log_sd_m": (1e-3, 5),
                "direction_noise": (0, 10),
                "p_rotate": (0, 1),
                "rotate_log_mean_rad": (-10, 2),
                "rotate_log_sd_rad": (1e-3, 5),
                "p_approach": (0, 1),
                "p_neighbour": (0, 1),
                "p_other": (0, 1),
                "give_up_logit": (-20, 20),
                "give_up_skill": (-20, 20),
                "max_attempts": (1, 100),
                "drag_increments": (1, 100),
                "approach_candidates": (1, 360),
            },
        )
        if self.drag_end not in DRAG_ENDS:
            raise ValidationError.from_problems(
                "EditParameters", [("drag_end", self.drag_end, f"expected one of {DRAG_ENDS}")]
            )


@dataclass(frozen=True, slots=True)
class TimeParameters:
    """Seconds a worker spends on one task (the intervals between scenario selections).

    log(seconds) = intercept + per_marker * log(1 + markers edited) + practice * log(position)
                   + switch * [first task of a new action] + speed_w + noise,
    with speed_w ~ N(0, worker_sd) per worker (its skill: skill = -speed_w / worker_sd) and
    noise ~ N(0, residual_sd). All FITTED by least squares with worker effects (`fit`).
    `instructions_s` is STATED: the paper's estimate of ~15 minutes of instructions (Fig. 7 says
    it was recorded only in some instances; the data holds none).
    """

    intercept: float = 3.412497
    per_marker: float = 1.351286
    practice: float = -0.121872
    switch: float = 0.283275
    worker_sd: float = 0.232295
    residual_sd: float = 0.629283
    instructions_s: float = 900.0

    def __post_init__(self) -> None:
        _check(
            self,
            "TimeParameters",
            {
                "intercept": (-5, 15),
                "per_marker": (-5, 5),
                "practice": (-5, 5),
                "switch": (-5, 5),
                "worker_sd": (0, 5),
                "residual_sd": (1e-3, 5),
                "instructions_s": (0, 1e5),
            },
        )


@dataclass(frozen=True, slots=True)
class ConfidenceParameters:
    """The worker's stated confidence (s_o, percent) in their fix.

    Three kinds of answer: 0, 100, or in between, chosen by a multinomial logit on
    [1, difficulty, fix complete] with "in between" as the reference category:
    logit(0 vs mid) = zero_coef . x, logit(100 vs mid) = full_coef . x (FITTED by maximum
    likelihood). An in-between answer is 100 * Beta(mid_a, mid_b) (FITTED by moments), rounded
    to a multiple of 5 with probability `p_round5`, else to an integer (FITTED: share of the
    in-between answers that are multiples of 5).
    """

    zero_coef: tuple[float, float, float] = (-1.149101, 0.984054, -5.411561)
    full_coef: tuple[float, float, float] = (-5.665864, -0.508079, 5.929547)
    mid_a: float = 2.124127
    mid_b: float = 0.80346
    p_round5: float = 0.951389

    def __post_init__(self) -> None:
        problems = []
        for name in ("zero_coef", "full_coef"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                problems.append((name, v, "expected 3 finite coefficients (1, difficulty, complete)"))
            object.__setattr__(self, name, v)
        if problems:
            raise ValidationError.from_problems("ConfidenceParameters", problems)
        _check(self, "ConfidenceParameters", {"mid_a": (1e-3, 1e3), "mid_b": (1e-3, 1e3), "p_round5": (0, 1)})


@dataclass(frozen=True, slots=True)
class QuestionnaireItem:
    """One 5-point Likert item: its instrument, item name, mean and sd on a 1..5 scale, and
    which per-worker signal it follows (`""`: none; `"difficulty:A"` / `"success:A"`: the worker's
    share of unfinished / finished fixes of action A, `"effort"`: total time)."""

    instrument: str
    item: str
    mean: float
    sd: float
    follows: str = ""


def _fig10() -> tuple[QuestionnaireItem, ...]:
    # STATED, from the paper's Fig. 10 (the only source: the 2014 data has no questionnaires).
    return (
        QuestionnaireItem("NASA-TLX", "mental-demand", 3.23, 1.02, "effort"),
        QuestionnaireItem("NASA-TLX", "performance", 3.16, 0.86, "success:all"),
        QuestionnaireItem("NASA-TLX", "effort", 3.42, 1.03, "effort"),
        QuestionnaireItem("NASA-TLX", "frustration", 2.61, 1.15, "difficulty:all"),
        QuestionnaireItem("challenge", "action1", 2.06, 0.51, "difficulty:1"),
        QuestionnaireItem("challenge", "action2", 3.65, 0.91, "difficulty:2"),
        QuestionnaireItem("challenge", "action3", 3.45, 0.93, "difficulty:3"),
        QuestionnaireItem("fixed-well", "action1", 4.13, 0.72, "success:1"),
        QuestionnaireItem("fixed-well", "action2", 2.94, 1.03, "success:2"),
        QuestionnaireItem("fixed-well", "action3", 3.03, 0.95, "success:3"),
        QuestionnaireItem("other", "visualizations-represent-actions", 3.65, 0.80, ""),
    )


@dataclass(frozen=True, slots=True)
class QuestionnaireParameters:
    """The stated questionnaire model (labelled simulated wherever it is stored).

    answer = clip(round(mean + sd * (rho * signal_w + sqrt(1 - rho^2) * e)), 1, 5), e ~ N(0, 1),
    where signal_w is the worker's standardised signal the item follows (0 when none). The items
    and their mean/sd are the paper's Fig. 10 (STATED, not fitted: there are no answers in the
    data); `rho` (STATED: 0.5) ties answers to what the simulated worker experienced.
    """

    items: tuple[QuestionnaireItem, ...] = field(default_factory=_fig10)
    rho: float = 0.5

    def __post_init__(self) -> None:
        _check(self, "QuestionnaireParameters", {"rho": (-1, 1)})
        object.__setattr__(
            self,
            "items",
            tuple(i if isinstance(i, QuestionnaireItem) else QuestionnaireItem(**i) for i in self.items),
        )


@dataclass(frozen=True, slots=True)
class CrowdParameters:
    """Everything that determines the simulated crowd, with its provenance.

    Attributes:
        edit, time, confidence, questionnaire: the model groups above.
        fitted_on: which data the fitted values came from (e.g. "crowd-pbd-2014 experiment4..19").
    """

    edit: EditParameters = field(default_factory=EditParameters)
    time: TimeParameters = field(default_factory=TimeParameters)
    confidence: ConfidenceParameters = field(default_factory=ConfidenceParameters)
    questionnaire: QuestionnaireParameters = field(default_factory=QuestionnaireParameters)
    fitted_on: str = DEFAULTS_FITTED_ON

    def as_record(self) -> dict[str, Any]:
        """Nested plain values (JSON-serialisable)."""
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.as_record(), sort_keys=True)

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> CrowdParameters:
        """The inverse of `as_record`; unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        extra = sorted(set(record) - known)
        if extra:
            raise ValidationError.from_problems(
                "CrowdParameters", [("keys", extra, f"expected {sorted(known)}")]
            )
        q = dict(record.get("questionnaire", {}))
        if "items" in q:
            q["items"] = tuple(QuestionnaireItem(**i) for i in q["items"])
        confidence: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in record.get("confidence", {}).items()
        }
        return cls(
            edit=EditParameters(**record.get("edit", {})),
            time=TimeParameters(**record.get("time", {})),
            confidence=ConfidenceParameters(**confidence),
            questionnaire=QuestionnaireParameters(**q),
            fitted_on=record.get("fitted_on", "unknown"),
        )

    @classmethod
    def from_json(cls, text: str) -> CrowdParameters:
        return cls.from_record(json.loads(text))
