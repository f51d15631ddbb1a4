"""Robot events: executions of a demonstration in a scenario (success tests)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, event_type
from pbd_model.events.words import ExecutionSource, Outcome, ScoreName

__all__ = ["ExecutionFinished"]


@event_type(
    stream="execution_id", keys=("execution_id",),
    references=(
        (EntityKind.DEMONSTRATION, ("demo_id",)),
        (EntityKind.SCENARIO, ("scenario_id",)),
        (EntityKind.STUDY, ("study_id",)),
    ),
)
@dataclass(frozen=True, slots=True)
class ExecutionFinished(Event):
    """A demonstration was executed in a scenario and judged against the action's goal.

    `demo_id` and `scenario_id` are null when the source did not record them (the 2014 physical
    success tests name the action, score, test number and rank, but neither the demonstration
    nor the test layout); a null id skips its reference check. `action_id` and `test_number`
    identify such a test without them.
    """

    execution_id: Annotated[str, "the execution's id (its stream)"]
    outcome: Annotated[Outcome, "success | failure | unreachable"]
    demo_id: Annotated[str | None, "the demonstration executed; null = not recorded"] = None
    scenario_id: Annotated[str | None, "the scenario it ran in; null = not recorded"] = None
    action_id: Annotated[str | None, "the action executed, when recorded"] = None
    test_number: Annotated[int | None, "1-based number of the test (layout) it ran in, when recorded"] = None
    score: Annotated[ScoreName | None, "s_o | s_d | s_c | manual | seed: which score chose it"] = None
    rank: Annotated[int | None, "1-based rank under that score (1 = top-1)"] = None
    failure_reason: Annotated[str | None, "why it failed, when it did"] = None
    source: Annotated[ExecutionSource, "physical | simulated"] = "simulated"
    study_id: Annotated[str | None, "the study, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        problems: list[tuple[str, object, str]] = []
        if self.rank is not None and self.rank < 1:
            problems.append(("rank", self.rank, "must be >= 1"))
        if self.test_number is not None and self.test_number < 1:
            problems.append(("test_number", self.test_number, "must be >= 1"))
        if self.outcome == "success" and self.failure_reason is not None:
            problems.append(("failure_reason", self.failure_reason, "must be null on success"))
        return problems
