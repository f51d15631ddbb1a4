"""Questionnaire events: one answer to one item of an instrument (NASA-TLX, a Likert item ...)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type

__all__ = ["QuestionnaireAnswered"]


@event_type(
    stream="worker_id", keys=("worker_id", "instrument", "item"),
    references=((EntityKind.STUDY, ("study_id",)),),
)
@dataclass(frozen=True, slots=True)
class QuestionnaireAnswered(Event):
    """A worker (or local user) answered one questionnaire item, on a numeric scale."""

    worker_id: Annotated[str, "who answered (its stream)"]
    instrument: Annotated[str, "e.g. NASA-TLX, SUS, likert"]
    item: Annotated[str, "e.g. mental-demand"]
    value: Annotated[float, "the answer, within scale_min..scale_max"]
    scale_min: Annotated[float, "lowest value of the scale, e.g. 0 or 1"]
    scale_max: Annotated[float, "highest value of the scale, e.g. 100 or 7"]
    study_id: Annotated[str | None, "the study, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        if self.scale_min >= self.scale_max:
            return [("scale_min", self.scale_min, f"must be below scale_max={self.scale_max}")]
        if not self.scale_min <= self.value <= self.scale_max:
            return [("value", self.value, f"must be within {self.scale_min}..{self.scale_max}")]
        return []
