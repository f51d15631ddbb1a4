"""Rerun recordings of demonstrations, crowd fixes and executions (a leaf: only assets and the
`pbd replay` command import it).

Build a `RecordingScene` from plain arrays, or from domain objects with a `ReachabilityJob`
(one engine call per arm for many recordings), then `write_recording(s)`; `read_recording`
reads a file back with rerun's own reader.
The entity and timeline layout is documented in `dashboards.recordings.layout`.
"""

import os

# Files are written without a footer (see `write_recording`); rerun's file sink warns about it
# on every file. Its log filter is read once, when rerun is first imported: quiet that one
# message unless the user chose a filter.
os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")

from dashboards.recordings.builder import (
    APPLICATION_ID,
    blueprint_for,
    log_scene,
    recording_uuid,
    scene_fingerprint,
    write_recording,
    write_recordings,
)
from dashboards.recordings.from_domain import EditSegment, ReachabilityJob, RobotModel
from dashboards.recordings.readback import RecordingContents, read_recording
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
    "EditSegment",
    "EditTimeline",
    "LandmarkBoxes",
    "ReachabilityJob",
    "RecordingContents",
    "RecordingKind",
    "RecordingScene",
    "RobotModel",
    "RobotPosture",
    "StepTable",
    "TableSurface",
    "blueprint_for",
    "log_scene",
    "read_recording",
    "recording_uuid",
    "scene_fingerprint",
    "write_recording",
    "write_recordings",
]
