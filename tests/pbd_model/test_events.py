"""The event vocabulary: construction-time validation, records, the reference rules, the docs."""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path

import pytest

from pbd_model.events import (
    EVENT_TYPES,
    ActorKind,
    ColumnType,
    DemonstrationStarted,
    Envelope,
    EventValidationError,
    LandmarkPose,
    ReferenceIndex,
    StepRecorded,
    envelope_from_record,
    event_type_named,
    example_event,
    example_study,
    record_of,
    render_markdown,
)
from pbd_model.events.envelope import RecordedEvent

REPO = Path(__file__).resolve().parents[2]

ISSUE_TYPES = {
    "StudyDefined", "LandmarksObserved", "DemonstrationStarted", "StepRecorded",
    "DemonstrationCompleted", "StepMoved", "StepFrameChanged", "StepDuplicated", "StepDeleted",
    "StepsReordered", "ScenarioSampled", "TaskAssigned", "TaskOpened", "FixSubmitted",
    "WorkerSessionStarted", "WorkerSessionEnded", "InstructionsViewed", "ExecutionFinished",
    "QuestionnaireAnswered",
}


def test_the_vocabulary_has_every_type_the_issue_names_with_snake_case_views():
    assert set(EVENT_TYPES) >= ISSUE_TYPES
    assert EVENT_TYPES["StepRecorded"].view_name == "step_recorded"
    assert EVENT_TYPES["FixSubmitted"].view_name == "fix_submitted"
    assert event_type_named("steps_reordered") is EVENT_TYPES["StepsReordered"]


def test_poses_are_seven_float_columns_and_ids_are_strings():
    for cls in EVENT_TYPES.values():
        cols = {c.name: c.type for c in cls.columns}
        if "qw" in cols:
            assert all(cols[f] is ColumnType.FLOAT64 for f in ("x", "y", "z", "qx", "qy", "qz", "qw"))
        assert all(t is ColumnType.STRING for n, t in cols.items() if n.endswith("_id")), cls
    reorder = {c.name: c.type for c in EVENT_TYPES["StepsReordered"].columns}
    assert reorder["step_ids"] is ColumnType.STRING_LIST


def test_edits_carry_a_gesture_id():
    for name in ("StepMoved", "StepFrameChanged", "StepDuplicated", "StepDeleted", "StepsReordered"):
        assert "gesture_id" in {c.name for c in EVENT_TYPES[name].columns}
        with pytest.raises(EventValidationError, match="gesture_id"):
            example_event(name, gesture_id="")


def test_events_are_frozen():
    e = example_event("StepMoved")
    with pytest.raises(AttributeError):
        e.x = 3.0  # type: ignore[misc]  # assigning a frozen field on purpose


@pytest.mark.parametrize("field, value, rule", [
    ("x", math.nan, "must be finite"),
    ("z", math.inf, "must be finite"),
    ("x", "0.5", "must be a number"),
    ("arm", "middle", "must be one of right, left"),
    ("gripper", True, "must be a string"),
    ("demo_id", "", "must be a non-empty id"),
    ("joint_angles", (0.1, math.nan), "must be finite"),
])
def test_bad_fields_are_refused_naming_event_field_and_value(field, value, rule):
    with pytest.raises(EventValidationError) as err:
        example_event("StepRecorded", **{field: value})
    msg = str(err.value)
    shown = "joint_angles[1]=nan" if field == "joint_angles" else f"{field}={value!r}"
    assert msg.startswith("StepRecorded(demo_id=") and shown in msg and rule in msg


def test_a_non_unit_quaternion_is_refused_with_its_norm():
    with pytest.raises(EventValidationError, match=r"quaternion norm 0.5, expected 1 \+/- 0.001"):
        example_event("StepMoved", qx=0.0, qy=0.0, qz=0.0, qw=0.5)
    with pytest.raises(EventValidationError, match="landmarks"):
        example_event("ScenarioSampled", landmarks=[dict(landmark_id="a", dim_x=0.1, dim_y=0.1, dim_z=0.1,
                                                         x=0, y=0, z=0, qx=0, qy=0, qz=1, qw=1)])
    # within the tolerance: stored normalised (README: the store keeps unit quaternions)
    assert example_event("StepMoved", qw=1.0005, qy=0.0).qw == 1.0


def test_every_problem_is_listed_at_once():
    with pytest.raises(EventValidationError) as err:
        example_event("QuestionnaireAnswered", worker_id="", value=math.nan, item=3)
    fields = {p[0] for p in err.value.problems}
    assert fields == {"worker_id", "value", "item"}


@pytest.mark.parametrize("name, overrides, needle", [
    ("StepRecorded", dict(frame="landmark", frame_landmark_id=None), "frame_landmark_id"),
    ("StepRecorded", dict(frame="base", frame_landmark_id="thing0"), "must be null when frame is base"),
    ("FixSubmitted", dict(confidence=120.0), "0..100"),
    ("FixSubmitted", dict(confidence=2.5, confidence_scale="ordinal"), "integer"),
    ("QuestionnaireAnswered", dict(value=101.0), "within"),
    ("ScenarioSampled", dict(sampler_settings_json="{oops"), "not JSON"),
    ("ScenarioSampled", dict(difficulty=-1), "difficulty"),
    ("StepsReordered", dict(step_ids=("s1", "s1")), "repeated"),
    ("StepDuplicated", dict(new_step_id="s1"), "must differ"),
    ("ExecutionFinished", dict(rank=0), "rank"),
    ("ExecutionFinished", dict(failure_reason="x"), "null on success"),
    ("DemonstrationStarted", dict(parent_demo_id="demo-seed"), "itself"),
    ("LandmarksObserved", dict(landmarks=(LandmarkPose("a", 1, 1, 1, 0, 0, 0, 0, 0, 0, 1),) * 2), "repeated"),
])
def test_type_rules(name, overrides, needle):
    with pytest.raises(EventValidationError, match=needle):
        example_event(name, **overrides)


def test_envelope_needs_a_timezone_an_id_and_a_known_actor():
    e = example_event("TaskOpened")
    with pytest.raises(EventValidationError) as err:
        Envelope(e, "", datetime(2014, 2, 28), "alien", "")  # type: ignore[arg-type]  # a bad actor kind on purpose
    fields = {p[0] for p in err.value.problems}
    assert fields == {"event_id", "occurred_at", "actor_kind", "actor_id"}
    ok = Envelope(e, "e1", datetime.fromisoformat("2014-02-28T13:46:06+01:00"), "crowd_worker", "w")
    assert ok.stream_id == "task-1" and ok.actor_kind is ActorKind.CROWD_WORKER
    assert ok.occurred_at.utcoffset().total_seconds() == 0


def test_records_round_trip_every_event_type():
    for i, env in enumerate(example_study(), start=1):
        rec = RecordedEvent(i, env.event_id, env.stream_id, 1, env.occurred_at, env.occurred_at,
                            env.actor_kind, env.actor_id, 1, env.event)
        flat = json.loads(json.dumps(record_of(rec)))
        back = envelope_from_record(flat, where=f"line {i}")
        assert back.event == env.event and back.event_id == env.event_id
        assert back.occurred_at == env.occurred_at and back.stream_id == env.stream_id


def test_records_with_unknown_types_fields_or_schema_versions_are_refused():
    good = {"event_type": "TaskOpened", "event_id": "e1", "occurred_at": "2014-02-28T13:46:06Z",
            "actor_kind": "crowd_worker", "actor_id": "w", "task_id": "t1"}
    assert envelope_from_record(good).event.task_id == "t1"
    with pytest.raises(EventValidationError, match="line 7: event: event_type='TaskClosed': unknown"):
        envelope_from_record({**good, "event_type": "TaskClosed"}, where="line 7")
    with pytest.raises(EventValidationError, match="colour='red': unknown field of TaskOpened"):
        envelope_from_record({**good, "colour": "red"})
    with pytest.raises(EventValidationError, match="schema_version=99"):
        envelope_from_record({**good, "schema_version": 99})
    with pytest.raises(EventValidationError, match="task_id=None: is required"):
        envelope_from_record({k: v for k, v in good.items() if k != "task_id"})
    with pytest.raises(EventValidationError, match="must carry a timezone"):
        envelope_from_record({**good, "occurred_at": "2014-02-28T13:46:06"})


def test_reference_index_copies_parent_steps_and_checks_reorders():
    idx = ReferenceIndex()
    study = [e.event for e in example_study()]
    problems, staged = idx.check(study)
    assert problems == []
    idx.commit(staged)
    assert idx.steps_of("demo-fix") == {"s1": "right", "s2": "right", "l1": "left", "l2": "left"}
    problems, _ = idx.check([example_event("StepsReordered", demo_id="demo-fix", step_ids=("s1",))])
    assert problems and "missing ['s2']" in problems[0].rule
    wrong_arm = example_event("StepsReordered", demo_id="demo-fix", step_ids=("s2", "s1", "l1"))
    problems, _ = idx.check([wrong_arm])
    assert problems and "not on the right arm" in problems[0].rule
    problems, _ = idx.check([example_event("StepFrameChanged", demo_id="demo-fix", step_id="s2",
                                           frame="step", frame_step_id="l1")])
    assert problems and problems[0].field == "frame_step_id"


def test_reference_index_from_rows_equals_from_events():
    study = [e.event for e in example_study()]
    a, b = ReferenceIndex(), ReferenceIndex()
    a.add(study)
    b.add_rows((e.event_type, {f: getattr(e, f) for f in ReferenceIndex.fields_needed(e.event_type)})
               for e in study)
    for demo in ("demo-seed", "demo-fix"):
        assert a.steps_of(demo) == b.steps_of(demo)
    assert ("task", "task-1") in b and ("scenario", "scenario-1") in b


def test_docs_events_md_is_current():
    assert (REPO / "docs" / "events.md").read_text() == render_markdown(), (
        "regenerate: python -c \"import pbd_model.events as e; print(e.render_markdown(), end='')\" "
        "> docs/events.md"
    )


def test_step_recorded_keeps_joint_angles_as_a_tuple():
    e = example_event("StepRecorded", joint_angles=[0.1, 0.2])
    assert isinstance(e, StepRecorded) and e.joint_angles == (0.1, 0.2)


def test_the_columnar_step_check_agrees_with_the_event_by_event_one():
    """Random StepRecorded runs (unknown demos, repeated steps, previous / step frames, steps
    already in the log): the set-based path gives the loop's problems and staged steps."""
    import random

    from pbd_model.events.references import _Overlay

    valid = invalid = 0
    for seed in range(300):
        rng = random.Random(seed)
        idx = ReferenceIndex()
        idx.add([DemonstrationStarted(demo_id=d, action_id="a", robot="pr2",
                                      provider="local_user") for d in ("d0", "d1")])
        idx.add([_step("d0", "old", "left", "base")])
        run = []
        for k in range(rng.randint(1, 12)):
            demo = rng.choice(["d0", "d1", "d1", "ghost"] if seed % 4 == 0 else ["d0", "d1"])
            step = rng.choice([f"s{k}", f"s{k}", "old", "s0"] if seed % 3 == 0 else [f"s{k}"])
            frame = rng.choice(["base", "base", "base", "previous"]
                               + (["step"] if seed % 5 == 0 else []))
            if frame == "step" and step == "old":
                frame = "base"  # a step cannot be relative to itself
            run.append(_step(demo, step, rng.choice(["left", "right"]), frame,
                             frame_step="old" if frame == "step" else None))
        fast, fast_staged = idx.check(run)
        slow_ov = _Overlay()
        assert fast == idx._recorded_loop(0, run, slow_ov), seed
        if not fast:
            assert fast_staged.steps == slow_ov.steps, seed
        valid, invalid = valid + (not fast), invalid + bool(fast)
    assert valid > 50 and invalid > 50  # both outcomes exercised


def _step(demo: str, step: str, arm: str, frame: str, frame_step: str | None = None):
    return StepRecorded(demo_id=demo, step_id=step, arm=arm, frame=frame, frame_landmark_id=None,
                        frame_step_id=frame_step, x=0.0, y=0.0, z=0.0, qx=0.0, qy=0.0, qz=0.0,
                        qw=1.0, gripper="open")
