"""Rerun recordings of demonstrations, crowd fixes and executions (a leaf: only assets and the
`pbd replay` command import it).

Build a `RecordingScene` from plain arrays (or with `from_domain`), then `write_recording`.
The entity and timeline layout is documented in `dashboards.recordings.layout`.
"""

from dashboards.recordings.builder import (
    APPLICATION_ID,
    blueprint_for,
    log_scene,
    recording_uuid,
    write_recording,
    write_recordings,
)
from dashboards.recordings.scene import (
    ARMS,
    RECORDING_KINDS,
    Arm,
    EditTimeline,
    LandmarkBoxes,
    RecordingKind,
    RecordingScene,
    RobotPosture,
    StepTable,
    TableSurface,
)

__all__ = [
    "APPLICATION_ID",
    "ARMS",
    "RECORDING_KINDS",
    "Arm",
    "EditTimeline",
    "LandmarkBoxes",
    "RecordingKind",
    "RecordingScene",
    "RobotPosture",
    "StepTable",
    "TableSurface",
    "blueprint_for",
    "log_scene",
    "recording_uuid",
    "write_recording",
    "write_recordings",
]
