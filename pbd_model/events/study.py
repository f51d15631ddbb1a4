"""Study events: the study a log belongs to."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.words import RobotName

__all__ = ["StudyDefined"]


@event_type(stream="study_id", keys=("study_id",), creates=((EntityKind.STUDY, ("study_id",)),))
@dataclass(frozen=True, slots=True)
class StudyDefined(Event):
    """A study is defined: its robot, where its data comes from, and whether it is simulated."""

    study_id: Annotated[str, "the study's id (its stream)"]
    name: Annotated[str, "human-readable name"]
    robot: Annotated[RobotName, "pr2 | fetch"]
    source: Annotated[str, "where the data comes from, e.g. crowd-pbd-2014 or simulator:v1"]
    simulated: Annotated[bool, "true when the events are simulated (labelled wherever shown)"]
    description: Annotated[str, "free text"] = ""
