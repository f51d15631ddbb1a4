"""Perception events: the landmarks the robot observed in a scene."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pbd_model.events.base import EntityKind, Event, LandmarkPose, event_type

__all__ = ["LandmarksObserved"]


@event_type(stream="scene_id", keys=("scene_id",), creates=((EntityKind.SCENE, ("scene_id",)),),
            references=((EntityKind.STUDY, ("study_id",)),))
@dataclass(frozen=True, slots=True)
class LandmarksObserved(Event):
    """The landmarks detected in one scene (a demonstration's table, or a scenario's layout).

    Landmark ids must be unique within the scene.
    """

    scene_id: Annotated[str, "the scene's id (its stream); a scenario uses its scenario id"]
    landmarks: Annotated[
        tuple[LandmarkPose, ...],
        "list<struct<landmark_id, dim_x, dim_y, dim_z [m], x, y, z [m], qx, qy, qz, qw>> in the base frame",
    ]
    study_id: Annotated[str | None, "the study, if any"] = None

    def _check(self) -> list[tuple[str, object, str]]:
        ids = [lm.landmark_id for lm in self.landmarks]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        return [("landmarks.landmark_id", d, "repeated within the scene") for d in dupes]
