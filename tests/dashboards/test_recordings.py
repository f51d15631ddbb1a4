"""The recording builder, read back with rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest

from dashboards.recordings import EditTimeline, RecordingScene, StepTable, write_recording
from dashboards.recordings import layout as L
from dashboards.recordings.readback import read_recording
from dashboards.recordings.style import GREY_UNREACHABLE, step_colours
from pbd_model.errors import ValidationError


def _rgba(packed: int) -> tuple[int, int, int, int]:
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255, packed & 255)


def test_a_seed_recording_has_every_entity_of_the_layout(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    expected = {L.TABLE, L.LANDMARKS, L.CURRENT_STEP, L.STEP_LIST, L.UNREACHABLE_SERIES} | {
        L.step_entity(arm, part)
        for arm in ("right", "left")
        for part in ("markers", "axes", "grippers", "path", "landmark_links")
    }
    assert expected <= rec.entity_paths()
    assert rec.property("crowd_pbd")["n_steps"] == 6


def test_the_file_carries_a_blueprint_with_the_3d_view_and_the_viewer_adds_the_others(
        tmp_path, scene_factory):
    from dashboards.recordings.builder import default_eye
    from dashboards.recordings.readback import read_blueprint

    scene = scene_factory()
    rows = read_blueprint(write_recording(scene, tmp_path / "demo-1.rrd"))
    text = " ".join(str(r) for _, r in rows)
    assert L.WORLD in text
    assert "3D" in text or "Spatial3D" in text
    # The step list and the unreachable series get the viewer's own views (auto views: each
    # spelled-out view cost ~4 kB of every file), on the recording's main timeline.
    def values(field: str) -> list:
        return [v for _, r in rows for k, v in r.items() if k.endswith(field)]

    assert values("ViewportBlueprint:auto_views") == [[True]]
    assert values("TimePanelBlueprint:timeline") == [[L.TIMELINE_STEP]]
    entities = read_recording(tmp_path / "demo-1.rrd").entity_paths()
    assert {L.STEP_LIST, "/metrics/unreachable_steps"} <= entities
    # The default camera stands behind the robot (x < 0) and above the table, looking at its centre.
    eye = [r for _, r in rows if any("EyeControls3D:position" in k for k in r)]
    assert eye, "no eye controls in the blueprint"
    (position,) = next(v for k, v in eye[0].items() if k.endswith("EyeControls3D:position"))
    (target,) = next(v for k, v in eye[0].items() if k.endswith("EyeControls3D:look_target"))
    expected_eye, expected_target = default_eye(scene)
    assert position == pytest.approx(expected_eye.tolist(), abs=1e-5)
    assert target == pytest.approx(expected_target.tolist(), abs=1e-5)
    assert position[0] < 0 < target[0] and position[2] > target[2]


def test_each_arm_draws_one_marker_per_step_labelled_with_its_index(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    for arm, labels in (("right", ["1", "2", "3"]), ("left", ["4", "5", "6"])):
        rows = rec.rows(L.step_entity(arm, "markers"), "Points3D:positions", L.TIMELINE_STEP)
        assert len(rows) == 1 and len(rows[0][1]) == 3
        assert rec.rows(L.step_entity(arm, "markers"), "Points3D:labels", L.TIMELINE_STEP)[0][1] == labels
        axes = rec.rows(L.step_entity(arm, "axes"), "Arrows3D:vectors", L.TIMELINE_STEP)
        assert len(axes[0][1]) == 9  # x, y, z per step


def test_unreachable_steps_are_grey_and_the_others_follow_the_arm_colour_ramp(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    right = [_rgba(c) for c in rec.rows(L.step_entity("right", "markers"), "Points3D:colors", "step")[0][1]]
    left = [_rgba(c) for c in rec.rows(L.step_entity("left", "markers"), "Points3D:colors", "step")[0][1]]
    assert right[0] == (255, 255, 0, 255)  # first right step yellow
    assert right[1] == (255, 128, 0, 255)  # halfway to red
    assert right[2] == GREY_UNREACHABLE  # step 3 unreachable
    assert left[0] == (173, 216, 230, 255)  # light blue
    assert left[1] == GREY_UNREACHABLE
    assert left[2] == (0, 0, 139, 255)  # last left step dark blue


def test_the_ramp_reaches_red_on_the_last_reachable_right_step():
    colours = step_colours("right", np.ones(4, dtype=bool))
    assert tuple(colours[0]) == (255, 255, 0, 255) and tuple(colours[-1]) == (255, 0, 0, 255)
    assert tuple(step_colours("left", np.array([True]))[0]) == (173, 216, 230, 255)


def test_the_step_timeline_advances_both_arms_together_one_tick_per_step(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    assert rec.timeline_values(L.TIMELINE_STEP) == [0, 1, 2]  # 3 right and 3 left steps
    assert L.TIMELINE_EDIT not in rec.timelines()
    current = rec.rows(L.CURRENT_STEP, "Points3D:positions", L.TIMELINE_STEP)
    assert [len(points) for _, points in current] == [2, 2, 2]  # step k of each arm
    np.testing.assert_allclose([point[1] for point in current[0][1]], [-0.2, 0.2], atol=1e-6)  # y: R1, L1
    series = rec.rows(L.UNREACHABLE_SERIES, "Scalars:scalars", L.TIMELINE_STEP)
    assert [r[1][0] for r in series] == [0, 1, 2]  # left step 2 at tick 1, right step 3 at tick 2
    docs = rec.rows(L.STEP_LIST, "TextDocument:text", L.TIMELINE_STEP)
    assert len(docs) == 3 and "step 3 of 3" in docs[2][1][0] and "**no**" in docs[2][1][0]
    assert docs[0][1][0].count("▶") == 2


def test_a_single_arm_demonstration_has_one_tick_per_step(tmp_path, scene_factory, steps_factory):
    base = steps_factory()
    steps = steps_factory(arms=("right",) * 6, landmark_index=[0, 0, -1, 0, 0, -1])
    rec = read_recording(write_recording(scene_factory(steps=steps), tmp_path / "one-arm.rrd"))
    assert rec.timeline_values(L.TIMELINE_STEP) == list(range(6))
    assert len(base) == 6 and L.step_entity("left", "markers") not in rec.entity_paths()


def test_a_fix_replays_its_edits_on_the_edit_and_worker_clock_timelines(
    tmp_path, scene_factory, edits_for, steps_factory
):
    steps = steps_factory()
    scene = scene_factory(recording_id="fix-1", kind="fix", edits=edits_for(steps), simulated=True)
    rec = read_recording(write_recording(scene, tmp_path / "fix-1.rrd"))
    assert rec.timeline_values(L.TIMELINE_EDIT) == [0, 1, 2]
    clock = rec.timeline_values(L.TIMELINE_WORKER_CLOCK)
    assert [timedelta(seconds=s) for s in (0.0, 12.5, 30.0)] == [
        timedelta(microseconds=c.value // 1000) if hasattr(c, "value") else c for c in clock
    ]
    unreachable = rec.rows(L.UNREACHABLE_SERIES, "Scalars:scalars", L.TIMELINE_EDIT)
    assert [r[1][0] for r in unreachable] == [2, 1, 0]
    right = rec.rows(L.step_entity("right", "markers"), "Points3D:colors", L.TIMELINE_EDIT)
    assert [_rgba(right[e][1][2]) == GREY_UNREACHABLE for e in range(3)] == [True, False, False]
    moved = rec.rows(L.step_entity("right", "markers"), "Points3D:positions", L.TIMELINE_EDIT)
    assert moved[1][1][2][0] == pytest.approx(0.58 - 0.1, abs=1e-6)
    # The step timeline still shows the submitted fix, one tick per step of each arm.
    assert rec.timeline_values(L.TIMELINE_STEP) == [0, 1, 2]
    assert rec.property("crowd_pbd")["simulated"] is True


def test_only_landmark_relative_steps_get_a_green_line_to_their_landmark(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    links = rec.rows(L.step_entity("right", "landmark_links"), "LineStrips3D:strips", L.TIMELINE_STEP)[0][1]
    assert len(links) == 2  # steps 1 and 2 are relative to thing0, step 3 is absolute
    np.testing.assert_allclose(links[0][1], [0.6, -0.2, 0.7], atol=1e-6)
    path = rec.rows(L.step_entity("left", "path"), "LineStrips3D:strips", L.TIMELINE_STEP)[0][1]
    assert len(path) == 1 and len(path[0]) == 3  # one thin line through the arm's three steps


def test_landmarks_are_semi_transparent_green_boxes_on_a_dark_table(tmp_path, scene_factory):
    rec = read_recording(write_recording(scene_factory(), tmp_path / "demo-1.rrd"))
    colours = [_rgba(c) for c in rec.static(L.LANDMARKS, "Boxes3D:colors")]
    assert len(colours) == 2 and all(g > r and g > b and 0 < a < 255 for r, g, b, a in colours)
    assert rec.static(L.LANDMARKS, "Boxes3D:labels") == ["thing0", "thing1"]
    (table,) = rec.static(L.TABLE, "Boxes3D:half_sizes")
    assert table[2] < 0.02 and max(_rgba(rec.static(L.TABLE, "Boxes3D:colors")[0])[:3]) < 100


def test_a_bad_scene_names_every_problem_and_writes_nothing(tmp_path, steps_factory, scene_factory):
    with pytest.raises(ValidationError) as err:
        StepTable(
            arms=("right", "middle"),
            poses_base=np.zeros((2, 7)),
            reachable=[True],
            gripper_open=[True, False],
            landmark_index=[0, -1],
        )
    message = str(err.value)
    assert "arms[1]='middle'" in message and "reachable" in message and "quaternion" in message
    with pytest.raises(ValidationError, match="landmark_index"):
        RecordingScene("x", "seed", "t", steps_factory(landmark_index=[0, 0, -1, 5, 5, -1]))
    with pytest.raises(ValidationError, match="kind"):
        scene_factory(kind="movie")
    assert list(tmp_path.iterdir()) == []


def test_a_written_recording_leaves_no_partial_file(tmp_path, scene_factory):
    target = tmp_path / "sub" / "demo-1.rrd"
    write_recording(scene_factory(), target)
    write_recording(scene_factory(), target)  # overwrite in place
    assert sorted(p.name for p in target.parent.iterdir()) == ["demo-1.rrd"]


def test_writing_many_recordings_leaves_no_rerun_threads_behind(tmp_path, scene_factory):
    # rerun keeps a dropped stream's two threads running unless its orphans are released
    # (rerun-io/rerun#2116): a materialize writes 672 files, a server one per execution.
    import os

    def threads() -> int:
        return len(os.listdir("/proc/self/task"))

    write_recording(scene_factory(), tmp_path / "warm.rrd")  # rerun's own runtime threads start
    before = threads()
    for i in range(12):
        write_recording(scene_factory(), tmp_path / f"demo-{i}.rrd")
    assert threads() <= before + 1  # 24 more without the release


def test_a_frame_change_during_the_session_moves_the_green_lines(
    tmp_path, scene_factory, edits_for, steps_factory
):
    steps = steps_factory()
    e = edits_for(steps)
    lm = np.array([steps.landmark_index] * 3)
    lm[2, 0] = -1  # the last edit makes right step 1 absolute
    edits = EditTimeline(e.clock_s, e.poses_base, e.reachable, e.descriptions, lm)
    rec = read_recording(write_recording(scene_factory(kind="fix", edits=edits), tmp_path / "fix.rrd"))
    links = rec.rows(L.step_entity("right", "landmark_links"), "LineStrips3D:strips", L.TIMELINE_EDIT)
    assert [len(strips) for _, strips in links] == [2, 2, 1]
    docs = rec.rows(L.STEP_LIST, "TextDocument:text", L.TIMELINE_EDIT)
    assert "| 1 | right | thing0 |" in docs[0][1][0] and "| 1 | right | base |" in docs[2][1][0]
    with pytest.raises(ValidationError, match="landmark_index"):
        EditTimeline(e.clock_s, e.poses_base, e.reachable, e.descriptions, lm[:2])


@pytest.mark.slow
def test_two_writer_processes_write_what_one_writes(tmp_path, scene_factory):
    from dashboards.recordings import write_recordings

    scenes = [scene_factory(recording_id=f"demo-{i}", title=f"demo {i}") for i in range(11)]
    one = [tmp_path / "one" / f"{s.recording_id}.rrd" for s in scenes]
    two = [tmp_path / "two" / f"{s.recording_id}.rrd" for s in scenes]
    sizes_one = write_recordings(scenes, one, workers=1)
    sizes_two = write_recordings(scenes, two, workers=2)  # this process and a spawned one, 8 files a task
    assert sizes_one == [p.stat().st_size for p in one] and sizes_two == [p.stat().st_size for p in two]
    for a, b in zip(one, two, strict=True):
        assert read_recording(a).content() == read_recording(b).content()
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(p.name for p in two)


def test_a_failed_write_keeps_every_previous_file_and_leaves_no_partial(tmp_path, scene_factory, monkeypatch):
    import dashboards.recordings.builder as builder
    from dashboards.recordings import write_recordings

    scenes = [scene_factory(recording_id=f"demo-{i}") for i in range(3)]
    paths = [tmp_path / f"demo-{i}.rrd" for i in range(3)]
    write_recordings(scenes[:2], paths[:2])
    before = {p: p.read_bytes() for p in paths[:2]}
    real = builder.log_scene

    def log_scene(rec, scene):
        if scene.recording_id == "demo-2":
            raise RuntimeError("disk full")
        real(rec, scene)

    monkeypatch.setattr(builder, "log_scene", log_scene)
    with pytest.raises(RuntimeError, match="disk full"):
        write_recordings(scenes, paths)  # the first two are written again before the third fails
    assert {p: p.read_bytes() for p in paths[:2]} == before  # not one file renamed into place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo-0.rrd", "demo-1.rrd"]
