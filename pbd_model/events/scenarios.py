"""Scenario events: the configurations of an action's landmarks the robot asks or tests in."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, LandmarkPose, event_type
from pbd_model.events.words import Purpose

__all__ = ["ScenarioSampled"]


@event_type(
    stream="scenario_id", keys=("scenario_id",),
    creates=((EntityKind.SCENARIO, ("scenario_id",)),),
    references=((EntityKind.DEMONSTRATION, ("seed_demo_id",)), (EntityKind.STUDY, ("study_id",))),
)
@dataclass(frozen=True, slots=True)
class ScenarioSampled(Event):
    """A scenario was sampled (or hand-picked / imported) for an action, as a query or a test.

    `sampler_settings_json` is a JSON object of the sampler's settings (query it with DuckDB's
    json functions: `sampler_settings_json->>'$.max_tries'`); `seed` is the random seed that,
    with those settings, reproduces the scenario; null when the scenario was not drawn by this
    code (imported or hand-picked scenarios have no random seed).
    """

    scenario_id: Annotated[str, "the scenario's id (its stream)"]
    action_id: Annotated[str, "the action whose landmarks it places"]
    purpose: Annotated[Purpose, "query (sent to the crowd) | test (success tests)"]
    landmarks: Annotated[
        tuple[LandmarkPose, ...],
        "list<struct<landmark_id, dim_x, dim_y, dim_z, x, y, z, qx, qy, qz, qw>> in the base frame",
    ]
    sampler: Annotated[str, "the sampler's name, e.g. uniform-table or imported"]
    sampler_settings_json: Annotated[str, "JSON object of the sampler's settings"]
    seed: Annotated[int | None, "the random seed; null when there is none (imported scenarios)"]
    seed_demo_id: Annotated[str | None, "the seed demonstration difficulty refers to"] = None
    difficulty: Annotated[int | None, "number of seed poses unreachable here; null if unknown"] = None
    unreachable_step_ids: Annotated[tuple[str, ...], "list<string>: the seed's unreachable steps"] = ()
    study_id: Annotated[str | None, "the study, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        problems: list[tuple[str, object, str]] = []
        try:
            settings = json.loads(self.sampler_settings_json)
        except json.JSONDecodeError as err:
            settings = None
            problems.append(("sampler_settings_json", self.sampler_settings_json, f"not JSON: {err}"))
        if settings is not None and not isinstance(settings, dict):
            problems.append(("sampler_settings_json", self.sampler_settings_json, "must be an object"))
        if self.difficulty is not None and self.difficulty < 0:
            problems.append(("difficulty", self.difficulty, "must be >= 0"))
        ids = [lm.landmark_id for lm in self.landmarks]
        repeated = sorted({i for i in ids if ids.count(i) > 1})
        problems += [("landmarks.landmark_id", d, "repeated") for d in repeated]
        return problems
