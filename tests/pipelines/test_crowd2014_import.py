"""The 2014 study imported into events: counts, spot checks against the files, FK of the seeds in
their demonstration-time scene, fixes reproduced by their derived edits, idempotency, bad files."""

from __future__ import annotations

import datetime as dt
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from pbd_model import geometry
from pbd_model.events import (
    DemonstrationStarted,
    Envelope,
    ExecutionFinished,
    FixSubmitted,
    LandmarksObserved,
    ScenarioSampled,
    StepFrameChanged,
    StepMoved,
    StepRecorded,
    TaskAssigned,
    TaskOpened,
)
from pbd_model.projection import project
from pipelines.importers.crowd2014.bags import BagAction, read_action_bag
from pipelines.importers.crowd2014.importer import ImportPlan, StudyImportError, build_import
from pipelines.store import MemoryStore

pytestmark = [pytest.mark.realdata, pytest.mark.slow]


@pytest.fixture(scope="module")
def plan(import_plan_2014) -> ImportPlan:
    return import_plan_2014  # built once per session (tests/conftest.py)


def _events(plan: ImportPlan, cls: type) -> list:
    return [e.event for e in plan.envelopes if isinstance(e.event, cls)]


def _envelope(plan: ImportPlan, event_id: str) -> Envelope:
    (env,) = [e for e in plan.envelopes if e.event_id == event_id]
    return env


def mirror(src: Path, dst: Path) -> Path:
    """A copy of the study as a tree of symlinks (fast); replace a link to break one file."""
    for dirpath, _, filenames in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        if "figures" in rel.parts or "snapshots" in rel.parts:
            continue
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for name in filenames:
            (dst / rel / name).symlink_to(Path(dirpath) / name)
    return dst


def _replace(path: Path, data: bytes) -> None:
    path.unlink()
    path.write_bytes(data)


# --- counts -----------------------------------------------------------------------------------


def test_counts_match_the_study(plan: ImportPlan) -> None:
    assert (plan.seeds, plan.workers, plan.fixes) == (3, 31, 465)
    assert (plan.query_scenarios, plan.test_scenarios) == (465, 1500)
    assert plan.skipped == ()
    seeds = [e for e in _events(plan, DemonstrationStarted) if e.provider == "local_user"]
    assert [e.demo_id for e in seeds] == ["seed/1/Action1", "seed/1/Action2", "seed/1/Action3"]
    steps = Counter(e.demo_id for e in _events(plan, StepRecorded))
    assert steps == {"seed/1/Action1": 16, "seed/1/Action2": 22, "seed/1/Action3": 28}  # 2 arms
    fixes = [e for e in _events(plan, DemonstrationStarted) if e.provider == "crowd_worker"]
    assert len(fixes) == 465 and len({e.demo_id for e in fixes}) == 465
    assert len(_events(plan, FixSubmitted)) == 465


def test_five_query_scenarios_per_worker_per_seed_and_100_test_sets_of_15(plan: ImportPlan
                                                                          ) -> None:
    scenarios = _events(plan, ScenarioSampled)
    per_worker_seed = Counter((s.scenario_id.split("/")[0], s.action_id) for s in scenarios
                              if s.purpose == "query")
    assert len(per_worker_seed) == 31 * 3 and set(per_worker_seed.values()) == {5}
    test_sets = Counter(s.scenario_id.split("/")[1] for s in scenarios if s.purpose == "test")
    assert len(test_sets) == 100 and set(test_sets.values()) == {15}
    by_action = Counter(len(s.landmarks) for s in scenarios if s.action_id.endswith("action3"))
    assert by_action == {3: 5 * 31 + 5 * 100}  # seed 3 has thing0..thing2


def test_ids_trace_back_to_the_source_paths(plan: ImportPlan) -> None:
    ids = {e.event_id for e in plan.envelopes}
    assert "crowd-pbd-2014:DemonstrationStarted:experiment7/Action4" in ids
    assert "crowd-pbd-2014:ScenarioSampled:test/gentest_12/Action3" in ids
    assert "crowd-pbd-2014:DemonstrationStarted:seed/1/Action2" in ids
    assert "crowd-pbd-2014:ScenarioSampled:experiment7/objects/Action4" in ids
    assert len(ids) == len(plan.envelopes)


# --- spot checks against the raw files ---------------------------------------------------------


def test_a_test_scenario_pose_is_the_files_line(plan: ImportPlan, dataset_2014: Path) -> None:
    line = (dataset_2014 / "objects/test/gentest_12/Action13.txt").read_text().splitlines()[1]
    values = [float(v) for v in line.split(",")]
    event = _envelope(plan, "crowd-pbd-2014:ScenarioSampled:test/gentest_12/Action13").event
    thing1 = event.landmarks[1]
    assert thing1.landmark_id == "thing1" and event.purpose == "test"
    assert [thing1.x, thing1.y, thing1.z, thing1.qx, thing1.qy, thing1.qz, thing1.qw] == values[:7]
    assert [thing1.dim_x, thing1.dim_y, thing1.dim_z] == values[7:]


def test_a_confidence_is_the_files_cell(plan: ImportPlan, dataset_2014: Path) -> None:
    rows = (dataset_2014 / "user_confidences.txt").read_text().splitlines()
    row = next(r.split("\t") for r in rows if r.split("\t")[0] == "9")
    event = _envelope(plan, "crowd-pbd-2014:FixSubmitted:experiment9/Action15").event
    assert event.confidence == float(row[15]) == 55.0
    assert event.confidence_scale == "percent"
    assert event.task_id == "experiment9/Action15/task"


def test_a_task_opened_time_is_the_log_line_in_pacific_time(plan: ImportPlan,
                                                            dataset_2014: Path) -> None:
    third = (dataset_2014 / "experiment7" / "actionLog.txt").read_text().splitlines()[2]
    assert third == "Fri Feb 28 14:52:47 2014,2"
    env = _envelope(plan, "crowd-pbd-2014:TaskOpened:experiment7/actionLog.txt:3")
    assert env.event.task_id == "experiment7/Action2/task"
    assert env.occurred_at == dt.datetime(2014, 2, 28, 22, 52, 47, tzinfo=dt.UTC)  # PST = UTC-8
    env = _envelope(plan, "crowd-pbd-2014:TaskOpened:experiment9/actionLog.txt:1")
    assert env.occurred_at == dt.datetime(2014, 3, 10, 15, 14, 31, tzinfo=dt.UTC)  # PDT = UTC-7
    assert env.actor_id == "experiment9"


def test_every_task_is_assigned_in_its_query_scenario(plan: ImportPlan) -> None:
    tasks = {e.task_id: e for e in _events(plan, TaskAssigned)}
    assert len(tasks) == 465
    task = tasks["experiment7/Action12/task"]
    assert (task.scenario_id, task.demo_id, task.worker_id) == (
        "experiment7/objects/Action12", "seed/1/Action3", "experiment7")
    assert {e.task_id for e in _events(plan, TaskOpened)} <= set(tasks)


# --- geometry ----------------------------------------------------------------------------------


def test_every_seed_step_in_its_demonstration_time_scene_matches_fk(plan: ImportPlan,
                                                                    pr2_fk) -> None:
    """Resolved with the scene the import recorded, each seed step matches the FK of its
    recorded joint angles within 1 mm / 0.01 rad; the two exceptions are base-frame steps whose
    pose and joints already disagree in the bag (docs/crowd2014.md)."""
    scenes = {e.scene_id: {lm.landmark_id: lm.pose for lm in e.landmarks}
              for e in _events(plan, LandmarksObserved)}
    off = []
    for step in _events(plan, StepRecorded):
        pose = np.array([step.x, step.y, step.z, step.qx, step.qy, step.qz, step.qw])
        if step.frame == "landmark":
            pose = geometry.compose(scenes[f"{step.demo_id}/scene"][step.frame_landmark_id], pose)
        else:
            assert step.frame == "base"
        (T_fk,) = pr2_fk(step.arm, np.array([step.joint_angles]))
        err_m = np.linalg.norm(pose[:3] - T_fk[:3])
        err_rad = geometry.angle_between(pose[3:], T_fk[3:])
        if err_m > 1e-3 or err_rad > 1e-2:
            off.append((step.demo_id, step.step_id))
    assert off == [("seed/1/Action1", "right/5"), ("seed/1/Action1", "right/6")]


@pytest.fixture(scope="module")
def fix_bags(dataset_2014: Path) -> dict[str, BagAction]:
    return {f"experiment{e}/Action{k}": read_action_bag(dataset_2014 / f"experiment{e}" /
                                                        f"Action{k}.bag")
            for e in range(4, 35) for k in range(1, 16)}


def test_the_projected_fixes_resolve_to_the_bags_poses_in_their_query_scenes(
    plan: ImportPlan, fix_bags: dict[str, BagAction]
) -> None:
    """Folded from the stored events (store + projection), each fix resolved in its query
    scene gives the absolute poses its bag holds (within the GUI's float32 round-off)."""
    store = MemoryStore()
    store.append(plan.envelopes)
    projection = project(store.read())
    worst = 0.0
    for demo_id, bag in fix_bags.items():
        state = projection.demonstrations[demo_id]
        assert state.scene_id == demo_id.replace("/Action", "/objects/Action")
        scene = {lm.id: lm.pose.as_array() for lm in projection.scenes[state.scene_id]}
        demo = projection.demonstration(demo_id)
        expected = {}
        for step in bag.steps:
            for arm in ("right", "left"):
                s = step.arm(arm)
                expected[f"{arm}/{step.index}"] = (
                    s.ee_pose if s.ref_object is None
                    else geometry.compose(scene[s.ref_object.name], s.ee_pose))
        resolved = demo.resolve(scene)
        wanted = np.array([expected[sid] for sid in demo.step_ids])
        worst = max(worst, float(np.abs(resolved[:, :3] - wanted[:, :3]).max()))
        assert geometry.angle_between(resolved[:, 3:], wanted[:, 3:]).max() < 1e-5, demo_id
    assert worst < 1e-6


def test_the_derived_edits_turn_each_seed_into_its_fix(plan: ImportPlan,
                                                       fix_bags: dict[str, BagAction]) -> None:
    seeds: dict[str, dict[str, tuple]] = {}
    for s in _events(plan, StepRecorded):
        seeds.setdefault(s.demo_id, {})[s.step_id] = (
            s.frame, s.frame_landmark_id, np.array([s.x, s.y, s.z, s.qx, s.qy, s.qz, s.qw]))
    parents = {e.demo_id: e.parent_demo_id for e in _events(plan, DemonstrationStarted)}
    fixes = {d: dict(seeds[p]) for d, p in parents.items() if p is not None}
    frame_changes = 0
    edits = [e.event for e in plan.envelopes if isinstance(e.event, StepMoved | StepFrameChanged)]
    for event in edits:  # in log order: a frame change, then the move that followed it
        frame, lm, _ = fixes[event.demo_id][event.step_id]
        if isinstance(event, StepFrameChanged):
            frame, lm = event.frame, event.frame_landmark_id
            frame_changes += 1
        pose = np.array([event.x, event.y, event.z, event.qx, event.qy, event.qz, event.qw])
        fixes[event.demo_id][event.step_id] = (frame, lm, pose)
    assert frame_changes == 3
    for demo, steps in fixes.items():
        bag = fix_bags[demo]
        for step in bag.steps:
            for arm in ("right", "left"):
                frame, lm, pose = steps[f"{arm}/{step.index}"]
                state = step.arm(arm)
                assert (lm or None) == (state.ref_object.name if state.ref_object else None)
                np.testing.assert_allclose(pose, state.ee_pose, rtol=0, atol=1e-6,
                                           err_msg=f"{demo} {arm}/{step.index}")


# --- guarantees --------------------------------------------------------------------------------


def test_importing_twice_adds_nothing(plan: ImportPlan, dataset_2014: Path, pr2_fk) -> None:
    store = MemoryStore()
    first = store.append(plan.envelopes)
    assert first.appended == len(plan.envelopes)
    again = build_import(dataset_2014, pr2_fk)
    second = store.append(again.envelopes)
    assert second.appended == 0 and len(second.duplicates) == len(plan.envelopes)


def test_a_truncated_bag_stops_the_import_naming_the_file(dataset_2014: Path, tmp_path: Path,
                                                          pr2_fk) -> None:
    copy = mirror(dataset_2014, tmp_path / "data")
    bag = copy / "experiment7" / "Action4.bag"
    _replace(bag, (dataset_2014 / "experiment7" / "Action4.bag").read_bytes()[:3000])
    with pytest.raises(StudyImportError, match=r"experiment7/Action4\.bag: .*truncated") as info:
        build_import(copy, pr2_fk)
    assert [p for p, _, _ in info.value.problems] == ["experiment7/Action4.bag"]

    plan = build_import(copy, pr2_fk, skip_bad=True)
    assert [s.path for s in plan.skipped] == ["experiment7/Action4.bag"]
    assert plan.fixes == 464 and plan.workers == 31
    ids = {e.event_id for e in plan.envelopes}
    assert "crowd-pbd-2014:DemonstrationStarted:experiment7/Action4" not in ids
    assert "crowd-pbd-2014:TaskAssigned:experiment7/Action4/task" in ids  # the task stays


def test_a_malformed_scenario_line_names_file_and_line(dataset_2014: Path, tmp_path: Path,
                                                       pr2_fk) -> None:
    copy = mirror(dataset_2014, tmp_path / "data")
    path = copy / "objects" / "test" / "gentest_12" / "Action3.txt"
    text = (dataset_2014 / "objects" / "test" / "gentest_12" / "Action3.txt").read_text()
    _replace(path, text.replace(",", ",,", 1).encode())
    missing = copy / "experiment9" / "objects" / "Action2.txt"
    missing.unlink()
    with pytest.raises(StudyImportError) as info:
        build_import(copy, pr2_fk)
    messages = dict((p, m) for p, m, _ in info.value.problems)
    assert set(messages) == {"objects/test/gentest_12/Action3.txt",
                             "experiment9/objects/Action2.txt"}
    assert "line 1=" in messages["objects/test/gentest_12/Action3.txt"]
    assert "got 11" in messages["objects/test/gentest_12/Action3.txt"]
    assert "not found" in messages["experiment9/objects/Action2.txt"]

    plan = build_import(copy, pr2_fk, skip_bad=True)
    assert plan.test_scenarios == 1499 and plan.fixes == 464 and plan.query_scenarios == 464


def test_skip_bad_drops_what_depends_on_a_bad_seed_and_reports_it(dataset_2014: Path,
                                                                  tmp_path: Path,
                                                                  pr2_fk) -> None:
    copy = mirror(dataset_2014, tmp_path / "data")
    _replace(copy / "seed" / "1" / "Action2.bag", b"#ROSBAG V2.0\n" + bytes(100))
    _replace(copy / "user_confidences.txt", b"4\t1\n")
    plan = build_import(copy, pr2_fk, skip_bad=True)
    assert (plan.seeds, plan.fixes, plan.query_scenarios, plan.test_scenarios) == (
        2, 310, 310, 1500)
    assert FixSubmitted.event_type not in plan.counts_by_type()  # no confidences to submit
    skipped = {s.path: s.reason for s in plan.skipped}
    assert set(skipped) == {"seed/1/Action2.bag", "user_confidences.txt",
                            "experiment4..34/Action6..10.bag and objects/Action6..10.txt"}
    assert skipped["user_confidences.txt"].startswith("line 1=")  # no absolute path prefix
    seeds = {e.demo_id for e in _events(plan, DemonstrationStarted) if e.parent_demo_id is None}
    assert seeds == {"seed/1/Action1", "seed/1/Action3"}
    tests_of_2 = [s for s in _events(plan, ScenarioSampled)
                  if s.purpose == "test" and s.action_id.endswith("action2")]
    assert len(tests_of_2) == 500 and all(s.seed_demo_id is None for s in tests_of_2)


def test_success_tests_become_physical_executions(plan: ImportPlan,
                                                   dataset_2014: Path) -> None:
    """Every non-empty cell of task{1,2,3}.txt is one physical execution (empty: not run); the
    files record action, score, test number and rank, not the demonstration; the layout's test
    scenario comes from notes.txt (tests/pipelines/test_crowd2014_physical_tests.py)."""
    runs = _events(plan, ExecutionFinished)
    assert plan.executions == len(runs) == 144 + 30 + 30  # task1: 150 cells, 6 empty (not run)
    assert {(e.source, e.demo_id, e.study_id) for e in runs} == {
        ("physical", None, "crowd-pbd-2014")}
    assert all(e.scenario_id and e.scenario_id.startswith("test/gentest_") for e in runs)
    per_cell = Counter((e.action_id, e.score, e.test_number) for e in runs)
    for a, ranks in ((1, 5), (2, 1), (3, 1)):
        cells = {k: n for k, n in per_cell.items() if k[0] == f"crowd-pbd-2014/action{a}"}
        assert len(cells) == 30  # 3 scores x 10 tests, each with up to `ranks` outcomes
        assert {k[2] for k in cells} == set(range(1, 11))
        assert max(cells.values()) == ranks
    # spot check against the file: task1's 9th row "9,1,1,0,," (s_o test 9): ranks 4, 5 not run
    row9 = {e.rank: e.outcome for e in runs
            if (e.action_id, e.score, e.test_number) == ("crowd-pbd-2014/action1", "s_o", 9)}
    assert row9 == {1: "success", 2: "success", 3: "failure"}
    assert "9,1,1,0,," in (dataset_2014 / "experimentTesting/graphing/task1.txt").read_text()
    env = _envelope(plan, "crowd-pbd-2014:ExecutionFinished:"
                          "experimentTesting/graphing/task1/s_d/test4/rank1")
    assert (env.event.outcome, env.event.source, env.event.rank) == ("success", "physical", 1)
    top1 = Counter((e.action_id[-1], e.score) for e in runs
                   if e.rank == 1 and e.outcome == "success")
    assert top1 == {("1", "s_o"): 6, ("1", "s_d"): 9, ("1", "s_c"): 4, ("2", "s_o"): 7,
                    ("2", "s_d"): 6, ("2", "s_c"): 5, ("3", "s_o"): 7, ("3", "s_d"): 6,
                    ("3", "s_c"): 5}


def test_derived_edits_name_their_bag_and_imported_scenarios_have_no_seed(
        plan: ImportPlan) -> None:
    edits = [e for e in (e.event for e in plan.envelopes)
             if isinstance(e, StepMoved | StepFrameChanged)]
    assert edits and all(e.derived_from == f"{e.demo_id}.bag" for e in edits)
    assert any(e.derived_from == "experiment7/Action4.bag" for e in edits)
    assert {s.seed for s in _events(plan, ScenarioSampled)} == {None}
