"""Crowd events: tasks sent to workers, their sessions, and the fixes they submit."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.words import ConfidenceScale, SessionEndReason

__all__ = [
    "FixSubmitted",
    "InstructionsViewed",
    "TaskAssigned",
    "TaskOpened",
    "WorkerSessionEnded",
    "WorkerSessionStarted",
]

_TASK = (EntityKind.TASK, ("task_id",))
_SESSION = (EntityKind.SESSION, ("session_id",))
_STUDY = (EntityKind.STUDY, ("study_id",))


@event_type(
    stream="task_id", keys=("task_id",), creates=(_TASK,),
    references=((EntityKind.SCENARIO, ("scenario_id",)), (EntityKind.DEMONSTRATION, ("demo_id",)), _STUDY),
)
@dataclass(frozen=True, slots=True)
class TaskAssigned(Event):
    """A query scenario is assigned to a worker, with the demonstration to fix in it."""

    task_id: Annotated[str, "the task's id (its stream)"]
    scenario_id: Annotated[str, "the query scenario"]
    worker_id: Annotated[str, "the crowd worker"]
    demo_id: Annotated[str, "the demonstration to fix (usually the seed)"]
    study_id: Annotated[str | None, "the study, if any"] = None


@event_type(stream="task_id", keys=("task_id",), references=(_TASK, _SESSION))
@dataclass(frozen=True, slots=True)
class TaskOpened(Event):
    """The worker opened (selected) the task in the GUI; may happen several times."""

    task_id: Annotated[str, "the task"]
    session_id: Annotated[str | None, "the worker session, if known"] = None


@event_type(
    stream="task_id", keys=("task_id", "demo_id"),
    references=(_TASK, (EntityKind.DEMONSTRATION, ("demo_id",))),
)
@dataclass(frozen=True, slots=True)
class FixSubmitted(Event):
    """The worker submitted a fix: the resulting demonstration and their confidence (s_o)."""

    task_id: Annotated[str, "the task"]
    demo_id: Annotated[str, "the resulting demonstration (the fix)"]
    confidence: Annotated[float, "the worker's confidence that the fix succeeds, on confidence_scale"]
    confidence_scale: Annotated[ConfidenceScale, "percent (0..100) | ordinal (integer rank >= 0)"]

    def _check(self) -> list[tuple[str, object, str]]:
        c = self.confidence
        if self.confidence_scale == "percent" and not 0.0 <= c <= 100.0:
            return [("confidence", c, "percent confidence must be within 0..100")]
        if self.confidence_scale == "ordinal" and (c < 0 or not math.isclose(c, round(c))):
            return [("confidence", c, "ordinal confidence must be an integer >= 0")]
        return []


@event_type(
    stream="session_id", keys=("session_id",),
    creates=((EntityKind.SESSION, ("session_id",)),), references=(_STUDY,),
)
@dataclass(frozen=True, slots=True)
class WorkerSessionStarted(Event):
    """A crowd worker starts a session (logs in to the fixing GUI)."""

    session_id: Annotated[str, "the session's id (its stream)"]
    worker_id: Annotated[str, "the crowd worker"]
    study_id: Annotated[str | None, "the study, if any"] = None


@event_type(stream="session_id", keys=("session_id",), references=(_SESSION,))
@dataclass(frozen=True, slots=True)
class WorkerSessionEnded(Event):
    """The session ends."""

    session_id: Annotated[str, "the session"]
    reason: Annotated[SessionEndReason, "completed | abandoned | timeout"] = "completed"


@event_type(stream="session_id", keys=("session_id", "page"), references=(_SESSION,))
@dataclass(frozen=True, slots=True)
class InstructionsViewed(Event):
    """The worker viewed an instructions page (or video) during a session."""

    session_id: Annotated[str, "the session"]
    page: Annotated[str, "which page, e.g. tutorial-1"]
    duration_s: Annotated[float | None, "[s] time spent on it, if measured"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        if self.duration_s is not None and self.duration_s < 0:
            return [("duration_s", self.duration_s, "must be >= 0 [s]")]
        return []
