"""The questionnaire of the crowd task: NASA-TLX (six scales), the crowd-fixes paper's Likert items
(challenge and how well fixed, per action; whether the visualizations represent the actions) and
free text. Keys are what the browser sends; instrument / item are what `QuestionnaireAnswered`
stores, the names `questionnaire_summary` (Fig. 10) already reads."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

__all__ = ["FREE_TEXT_MAX_CHARS", "Item", "items_for"]

FREE_TEXT_MAX_CHARS: Final = 4000

_TLX: Final = (  # key, item, label, anchors (low, high); the standard 0..100 scale in steps of 5
    ("mental", "mental-demand", "How mentally demanding was the task?", ("very low", "very high")),
    ("physical", "physical-demand", "How physically demanding was the task?", ("very low", "very high")),
    (
        "temporal",
        "temporal-demand",
        "How hurried or rushed was the pace of the task?",
        ("very low", "very high"),
    ),
    (
        "performance",
        "performance",
        "How successful were you in accomplishing what you were asked to do?",
        ("perfect", "failure"),
    ),
    (
        "effort",
        "effort",
        "How hard did you have to work to accomplish your level of performance?",
        ("very low", "very high"),
    ),
    (
        "frustration",
        "frustration",
        "How insecure, discouraged, irritated, stressed and annoyed were you?",
        ("very low", "very high"),
    ),
)


@dataclass(frozen=True, slots=True)
class Item:
    """One item: the browser's key, its label and scale, and where the answer is stored."""

    key: str
    label: str
    kind: Literal["tlx", "likert", "text"]
    min: float
    max: float
    anchors: tuple[str, str]
    instrument: str
    item: str
    step: float = 1.0

    def as_json(self) -> dict[str, object]:
        return {
            "key": self.key,
            "label": self.label,
            "kind": self.kind,
            "min": self.min,
            "max": self.max,
            "step": self.step,
            "anchors": list(self.anchors),
        }


def items_for(n_actions: int) -> tuple[Item, ...]:
    """Every item of a study with `n_actions` actions, in the order the page shows them."""
    out = [
        Item(f"tlx.{k}", label, "tlx", 0, 100, anchors, "NASA-TLX", item, 5)
        for k, item, label, anchors in _TLX
    ]
    for a in range(1, n_actions + 1):
        out.append(
            Item(
                f"likert.challenge.action{a}",
                f"How challenging was it to fix action {a}?",
                "likert",
                1,
                5,
                ("not at all", "very"),
                "challenge",
                f"action{a}",
            )
        )
        out.append(
            Item(
                f"likert.fixed.action{a}",
                f"How well do you think you fixed action {a}?",
                "likert",
                1,
                5,
                ("not at all", "very well"),
                "fixed-well",
                f"action{a}",
            )
        )
    out.append(
        Item(
            "likert.visualizations",
            "The visualizations represented the actions well.",
            "likert",
            1,
            5,
            ("strongly disagree", "strongly agree"),
            "other",
            "visualizations-represent-actions",
        )
    )
    out.append(
        Item(
            "free_text",
            "Anything else you want to tell us (optional)?",
            "text",
            0,
            FREE_TEXT_MAX_CHARS,
            ("", ""),
            "free-text",
            "comments",
        )
    )
    return tuple(out)
