"""What every derived table is: its grain, each column's type, unit and meaning, which ids join
to what, and the traps. One entry per table (`TABLES`); `docs/tables.md` is generated from it
(`render_markdown`, checked by tests/assets/test_table_docs.py) and the Dagster assets carry the
same as their description and column schema (`column_schema`, attached in
`assets.definitions`). A new derived table adds one `TableDoc` here.

Regenerate the page with
`python -c "import assets.tables as t; print(t.render_markdown(), end='')" > docs/tables.md`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

__all__ = ["TABLES", "TRAPS", "Column", "TableDoc", "column_schema", "description", "render_markdown"]


@dataclass(frozen=True, slots=True)
class Column:
    """One column: name, type (polars spelling: String, Int64, Float64, Boolean, List(String)),
    unit ("" when none) and meaning."""

    name: str
    type: str
    unit: str
    meaning: str


@dataclass(frozen=True, slots=True)
class TableDoc:
    """One derived table (`data/derived/<name>.parquet`, view `<name>` in `pbd sql`)."""

    name: str
    grain: str  # "one row per ..."
    summary: str
    columns: tuple[Column, ...]
    joins: tuple[str, ...] = ()
    asset: str | None = None  # the Dagster asset writing it (default: the table's name)


def _c(name: str, type_: str, unit: str, meaning: str) -> Column:
    return Column(name, type_, unit, meaning)


_POSE = (
    _c("x", "Float64", "m", "position, x"),
    _c("y", "Float64", "m", "position, y"),
    _c("z", "Float64", "m", "position, z"),
    _c("qx", "Float64", "", "orientation, unit quaternion x (scalar last)"),
    _c("qy", "Float64", "", "orientation, unit quaternion y"),
    _c("qz", "Float64", "", "orientation, unit quaternion z"),
    _c("qw", "Float64", "", "orientation, unit quaternion w"),
)


def _pose(frame: str) -> tuple[Column, ...]:
    return tuple(Column(c.name, c.type, c.unit, f"{c.meaning}, {frame}") for c in _POSE)


TRAPS: Final = (
    "`task_assigned.demo_id` is the demonstration the worker is asked to fix (usually the seed); "
    "`fix_submitted.demo_id` is the fix the worker made. Join a fix to its task through "
    "`task_id`, and to the demonstration it fixes through `demonstrations.parent_demo_id`.",
    "File index vs action: in a 2014 fix id `experimentN/ActionK` (and its query scenario "
    "`experimentN/objects/ActionK`), K = 1..15 is the file's index in the worker's folder, not "
    "the action: the action is `action_id` (`crowd-pbd-2014/action<ceil(K/5)>`, files 1-5 fix "
    "seed/1/Action1, 6-10 seed/1/Action2, 11-15 seed/1/Action3). The same holds for the test "
    "scenarios `test/gentest_T/ActionK`.",
    "`difficulty` is computed here: the number of the seed's poses unreachable in the scenario "
    "(by our IK). `difficulty_recorded` is what the study's own files said. `test_stratum` is the "
    "position of a 2014 test scenario in its `test/gentest_N` group, the stratum the study sampled "
    "by; it is not a difficulty and is null for scenarios outside such a group.",
    "`reachability.reachable` is every pose of the demonstration reachable in the scenario; a "
    "demonstration that is reachable can still fail a physical success test (`success_tests`).",
)

_ACTION = _c("action_id", "String", "", "the action (`<study>/<action>`, e.g. crowd-pbd-2014/action1)")
_DEMO = _c("demo_id", "String", "", "the demonstration (seed, crowd fix or adaptation); joins demonstrations")
_SCEN = _c("scenario_id", "String", "", "the scenario; joins scenarios.scenario_id")

TABLES: Final[tuple[TableDoc, ...]] = (
    TableDoc(
        "demonstrations",
        "one row per step of each demonstration's final state (arm, step_index order)",
        "Every demonstration (seeds, crowd fixes, adaptations) folded from its recording and edit "
        "events; each step's pose in the step's own frame.",
        (
            _DEMO,
            _ACTION,
            _c("robot", "String", "", "pr2 | fetch"),
            _c("provider", "String", "", "local_user (seed, adaptation) | crowd_worker (fix)"),
            _c("parent_demo_id", "String", "", "the demonstration it started from (a fix: the one it fixes); null for a seed"),
            _c("task_id", "String", "", "the crowd task a fix was made in; joins task_assigned, worker_times"),
            _c("worker_id", "String", "", "the crowd worker of the task"),
            _c("task_scenario_id", "String", "", "the task's query scenario (the scene the worker saw)"),
            _c("study_id", "String", "", "the study"),
            _c("arm", "String", "", "right | left"),
            _c("step_index", "Int64", "", "0-based position of the step on its arm"),
            _c("step_id", "String", "", "the step's id within the demonstration (stable across edits)"),
            _c("frame", "String", "", "base | landmark | step: what the pose is relative to"),
            _c("frame_landmark_id", "String", "", "with frame = landmark: the landmark id"),
            _c("frame_step_id", "String", "", "with frame = step: the step the pose follows (PbD+A relative)"),
            *_pose("in the step's frame (T_frame_step)"),
            _c("gripper", "String", "", "open | closed after the step"),
            _c("joint_angles", "List(Float64)", "rad", "the joint angles recorded with the step (the arm's joints in order); null when none were recorded"),
            _c("edited", "Boolean", "", "an edit event named the step (or it is a duplicate's copy)"),
        ),
        ("parent_demo_id -> demonstrations.demo_id", "task_id -> task_assigned.task_id",
         "task_scenario_id -> scenarios.scenario_id", "demo_id -> reachability, lineage, recordings"),
    ),
    TableDoc(
        "lineage",
        "one row per demonstration",
        "Each demonstration's chain of parents, from the root (the seed) to itself, and the edits "
        "it made to its parent's steps.",
        (
            _DEMO,
            _ACTION,
            _c("provider", "String", "", "local_user | crowd_worker"),
            _c("parent_demo_id", "String", "", "the demonstration it started from; null for a root"),
            _c("root_demo_id", "String", "", "the first demonstration of the chain (the seed)"),
            _c("depth", "Int64", "", "number of parents above it (0: a seed)"),
            _c("chain", "List(String)", "", "demo ids from the root to this demonstration"),
            _c("task_id", "String", "", "the crowd task (fixes)"),
            _c("worker_id", "String", "", "the crowd worker (fixes)"),
            _c("recorded_steps", "Int64", "", "StepRecorded events of its own (a seed records all its steps)"),
            _c("moved", "Int64", "", "StepMoved events: poses it moved relative to its parent"),
            _c("frame_changes", "Int64", "", "StepFrameChanged events"),
            _c("duplicated", "Int64", "", "StepDuplicated events"),
            _c("deleted", "Int64", "", "StepDeleted events"),
            _c("reordered", "Int64", "", "StepsReordered events"),
            _c("edits", "Int64", "", "all edit events above (moved + frame_changes + duplicated + deleted + reordered)"),
            _c("edited_step_ids", "List(String)", "", "distinct step ids its edits named, in order of first edit"),
        ),
        ("demo_id -> demonstrations.demo_id", "parent_demo_id, root_demo_id -> lineage.demo_id",
         "task_id -> task_assigned.task_id"),
    ),
    TableDoc(
        "step_reachability",
        "one row per (demonstration, scenario, arm, step) of the grain named in `grain`: the seed in "
        "every scenario, each fix in its own query scenario, and only the unreachable steps of the "
        "other (demonstration, test scenario) pairs",
        "Per step: reachable by the robot's arm (default soft joint limits) and, if not, why: "
        "outside the arm's reach by `reach_m`, or the joint limits that block it (`blocking_joints`). "
        "Partitioned by action.",
        (
            _ACTION,
            _DEMO,
            _SCEN,
            _c("purpose", "String", "", "the scenario's purpose: test | query"),
            _c("is_seed", "Boolean", "", "the demonstration is the action's seed"),
            _c("grain", "String", "", "seed | own_scenario | unreachable (which rows of the pair are stored)"),
            _c("arm", "String", "", "right | left"),
            _c("step_index", "Int64", "", "0-based position of the step on its arm"),
            _c("step_id", "String", "", "the step's id within the demonstration"),
            _c("reachable", "Boolean", "", "the step's pose, resolved in the scenario, has an IK solution"),
            _c("reason_kind", "String", "", "null (reachable) | reach | limits | unexplained"),
            _c("reason_detail", "String", "", "one line: by how much, or which joints by how much"),
            _c("reach_m", "Float64", "m", "with reason_kind = reach: how far beyond the arm's reach the wrist centre lies"),
            _c("blocking_joints", "String", "", "with reason_kind = limits: comma-separated joints, largest excess first"),
        ),
        ("demo_id -> demonstrations.demo_id", "scenario_id -> scenarios.scenario_id",
         "(demo_id, scenario_id) -> reachability (its per-arm counts equal the unreachable rows)"),
    ),
    TableDoc(
        "scenarios",
        "one row per (scenario, landmark)",
        "Every sampled scenario (query scenarios sent to the crowd, test scenarios for success "
        "tests) with each landmark's box and pose in the robot base frame.",
        (
            _SCEN,
            _ACTION,
            _c("purpose", "String", "", "query | test"),
            _c("study_id", "String", "", "the study"),
            _c("seed_demo_id", "String", "", "the seed the recorded difficulty refers to"),
            _c("difficulty_recorded", "Int64", "", "the study's own difficulty (seed poses unreachable), if it recorded one"),
            _c("sampler", "String", "", "the sampler's name (uniform-table, imported ...)"),
            _c("seed", "Int64", "", "the sampler's random seed; null for imported scenarios"),
            _c("test_group", "String", "", "the id up to its last '/' (2014: test/gentest_N)"),
            _c("landmark_id", "String", "", "the landmark placed"),
            _c("dim_x", "Float64", "m", "landmark box length"),
            _c("dim_y", "Float64", "m", "landmark box width"),
            _c("dim_z", "Float64", "m", "landmark box height"),
            *_pose("landmark centre in the base frame"),
        ),
        ("scenario_id -> reachability, score_ranking, success_tests, worker_times",),
    ),
    TableDoc(
        "reachability",
        "one row per (demonstration, scenario) of an action: the full matrix",
        "Whether each demonstration is reachable in each scenario of its action (IK within the "
        "soft joint limits for every pose), with the unreachable counts per arm.",
        (
            _ACTION, _DEMO, _SCEN,
            _c("purpose", "String", "", "the scenario's purpose: query | test"),
            _c("is_seed", "Boolean", "", "the demonstration is the action's seed"),
            _c("provider", "String", "", "local_user | crowd_worker"),
            _c("unreachable_left", "Int64", "", "left-arm poses without an IK solution"),
            _c("unreachable_right", "Int64", "", "right-arm poses without an IK solution"),
            _c("unreachable_total", "Int64", "", "left + right"),
            _c("reachable", "Boolean", "", "unreachable_total = 0"),
            _c("difficulty", "Int64", "", "seed poses unreachable in this scenario (ours; see traps)"),
            _c("difficulty_recorded", "Int64", "", "the study's own difficulty of the scenario"),
            _c("test_stratum", "Int64", "", "position in the 2014 test group (a sampling stratum, not a difficulty)"),
        ),
        ("demo_id -> demonstrations", "scenario_id -> scenarios"),
    ),
    TableDoc(
        "generalization_curve",
        "one row per (action, test set, difficulty, number of demonstrations n)",
        "Fig. 4: the share of test scenarios with at least one reachable crowd demonstration among "
        "n sampled at random, mean and std over the resamples.",
        (
            _ACTION,
            _c("protocol", "String", "", "study_2014 (the 2014 analysis: grouped by the file's stratum; the default for the 2014 study) | ours (our engine's difficulty)"),
            _c("test_set", "String", "", "which test scenarios: all"),
            _c("difficulty", "Int64", "", "the scenarios' difficulty (ours)"),
            _c("scenarios", "Int64", "", "test scenarios of that difficulty"),
            _c("n", "Int64", "", "crowd demonstrations sampled"),
            _c("mean", "Float64", "share 0..1", "mean covered share over the resamples"),
            _c("std", "Float64", "share 0..1", "standard deviation over the resamples"),
            _c("resamples", "Int64", "", "random resamples per n"),
            _c("seed", "Int64", "", "the resampling's random seed"),
        ),
        ("(action_id, difficulty) -> coverage",),
    ),
    TableDoc(
        "coverage",
        "one row per (action, test set, difficulty)",
        "Fig. 5: with every crowd demonstration, the share of test scenarios covered and the mean "
        "share of scenarios each demonstration reaches.",
        (
            _ACTION,
            _c("protocol", "String", "", "study_2014 (the 2014 analysis: grouped by the file's stratum; the default for the 2014 study) | ours (our engine's difficulty)"),
            _c("test_set", "String", "", "which test scenarios: all"),
            _c("difficulty", "Int64", "", "the scenarios' difficulty (ours)"),
            _c("scenarios", "Int64", "", "test scenarios of that difficulty"),
            _c("demonstrations", "Int64", "", "crowd demonstrations of the action"),
            _c("covered_share", "Float64", "share 0..1", "scenarios with at least one reachable crowd demonstration"),
            _c("demo_share_mean", "Float64", "share 0..1", "mean over demonstrations of the share of scenarios each reaches"),
            _c("demo_share_std", "Float64", "share 0..1", "its standard deviation"),
        ),
    ),
    TableDoc(
        "score_ranking",
        "one row per (test scenario, crowd demonstration reachable there)",
        "Fig. 6: the score functions s_o (the worker's confidence), s_d (closeness to the seed) and "
        "s_c (combined) of each candidate and its rank under each.",
        (
            _ACTION, _SCEN, _DEMO,
            _c("difficulty", "Int64", "", "the scenario's difficulty (ours)"),
            _c("test_stratum", "Int64", "", "position in the 2014 test group"),
            _c("stratum_2014", "Int64", "", "the 2014 generator's target unreachable-seed-pose count of the scenario's file (robots.scenes.stratum_2014); null outside the 2014 files"),
            _c("score_function", "String", "", "the variant scored with: study_code_2014 (marker point, lower is better) for the 2014 study, else paper_equations"),
            _c("s_o", "Float64", "", "confidence score (paper eq. 1)"),
            _c("s_d", "Float64", "1/m", "similarity to the seed (eq. 2)"),
            _c("s_c", "Float64", "", "combined score (eq. 3)"),
            _c("rank_s_o", "Int64", "", "1-based rank in the scenario under s_o (1 = top-1)"),
            _c("rank_s_d", "Int64", "", "rank under s_d"),
            _c("rank_s_c", "Int64", "", "rank under s_c"),
            _c("tie_s_o", "Int64", "", "how many demonstrations share this s_o in the scenario (1: no tie)"),
            _c("tie_s_d", "Int64", "", "how many demonstrations share this s_d in the scenario (1: no tie)"),
            _c("tie_s_c", "Int64", "", "how many demonstrations share this s_c in the scenario (1: no tie)"),
        ),
        ("(scenario_id, demo_id) -> reachability", "demo_id -> demonstrations"),
    ),
    TableDoc(
        "success_tests",
        "one row per execution of a demonstration in a test (ExecutionFinished)",
        "Fig. 6's success tests: each execution's outcome beside the rank our scoring gives the "
        "demonstration it ran (when the source names it).",
        (
            _ACTION,
            _c("scenario_id", "String", "", "the scenario it ran in; null when not recorded (2014 physical tests)"),
            _c("test_id", "String", "", "the test: its test_number when carried, else the scenario id"),
            _c("score", "String", "", "which score chose it: s_o | s_d | s_c | manual | seed"),
            _c("rank", "Int64", "", "its rank under that score when executed (1 = top-1)"),
            _c("demo_id", "String", "", "the demonstration executed; null when not recorded"),
            _c("demo_source", "String", "", "recorded | reconstructed (the 2014 physical tests: the rank-th reachable demonstration by that score)"),
            _c("tied", "Int64", "", "demonstrations tied at that rank (a reconstruction among ties is a draw)"),
            _c("reachable_demos", "Int64", "", "demonstrations reachable in the test scenario"),
            _c("score_function", "String", "", "the score variant that ranked them"),
            _c("outcome", "String", "", "success | failure | unreachable"),
            _c("success", "Boolean", "", "outcome = success"),
            _c("source", "String", "", "physical | simulated"),
            _c("difficulty", "Int64", "", "the scenario's difficulty (ours), when known"),
            _c("stratum_2014", "Int64", "", "the 2014 file's target (see score_ranking)"),
            _c("our_rank", "Int64", "", "the rank score_ranking gives the demonstration in that scenario"),
        ),
        ("demo_id -> demonstrations", "scenario_id -> scenarios"),
    ),
    TableDoc(
        "confidence_vs_difficulty",
        "one row per (action, protocol, difficulty, confidence bin)",
        "Fig. 9: crowd fixes per worker-confidence bin and the query scenario's difficulty.",
        (
            _ACTION,
            _c("protocol", "String", "", "study_2014 (grouped by the query file's stratum, as the 2014 figure; the default for the 2014 study) | ours (our engine's difficulty)"),
            _c("difficulty", "Int64", "", "study_2014: the query file's stratum; ours: the query scenario's difficulty (the recorded one when ours is missing)"),
            _c("bin_low", "Float64", "%", "confidence bin, lower edge"),
            _c("bin_high", "Float64", "%", "confidence bin, upper edge"),
            _c("fixes", "Int64", "", "fixes submitted with a confidence in the bin"),
        ),
    ),
    TableDoc(
        "worker_times",
        "one row per (worker, task)",
        "Figs. 7-8: the time each worker spent on each task, in the order they did them.",
        (
            _c("worker_id", "String", "", "the crowd worker"),
            _c("task_id", "String", "", "the task; joins task_assigned, demonstrations.task_id"),
            _c("scenario_id", "String", "", "the task's query scenario"),
            _ACTION,
            _c("position", "Int64", "", "1-based order of the task in the worker's session"),
            _c("openings", "Int64", "", "TaskOpened events of the task (consecutive openings summed)"),
            _c("seconds", "Float64", "s", "time on the task"),
            _c("open_ended", "Boolean", "", "the last task of a session without an end time (time to the session end or unknown)"),
            _c("difficulty", "Int64", "", "the query scenario's difficulty (markers to move)"),
            _c("stratum_2014", "Int64", "", "the 2014 file's target unreachable-seed-pose count (the 2014 protocol divides by it)"),
            _c("markers", "Int64", "", "the markers the time is divided by: the 2014 file's target (stratum_2014) where known, else our difficulty"),
            _c("seconds_per_marker", "Float64", "s", "seconds / markers (Fig. 8, the 2014 protocol)"),
            _c("seconds_per_marker_difficulty", "Float64", "s", "seconds divided by our difficulty (our protocol)"),
            _c("action_switch", "Boolean", "", "the task's action differs from the previous task's"),
        ),
        ("task_id -> task_assigned.task_id", "scenario_id -> scenarios"),
    ),
    TableDoc(
        "learning_effect",
        "one row per (scope, measure)",
        "Fig. 8: power-law fit T = a n^-b of time per task (or per marker) against the task's "
        "position n, pooled and per worker, with confidence intervals.",
        (
            _c("scope", "String", "", "all (pooled) | a worker id"),
            _c("measure", "String", "", "seconds | seconds_per_marker"),
            _c("a", "Float64", "s", "time of the first task"),
            _c("b", "Float64", "", "learning exponent"),
            _c("a_low", "Float64", "s", "a, lower confidence bound"),
            _c("a_high", "Float64", "s", "a, upper confidence bound"),
            _c("b_low", "Float64", "", "b, lower confidence bound"),
            _c("b_high", "Float64", "", "b, upper confidence bound"),
            _c("r2", "Float64", "", "coefficient of determination of the log-log fit"),
            _c("n_obs", "Int64", "", "tasks in the fit"),
            _c("level", "Float64", "", "confidence level of the bounds (0.95)"),
            _c("mean_ratio_switch", "Float64", "", "mean observed / fitted time at action switches"),
            _c("mean_ratio_other", "Float64", "", "mean observed / fitted time elsewhere"),
        ),
    ),
    TableDoc(
        "questionnaire_summary",
        "one row per (instrument, item)",
        "Fig. 10: questionnaire answers (NASA-TLX and the study's items), mean and sample std.",
        (
            _c("instrument", "String", "", "the questionnaire (nasa_tlx, ...)"),
            _c("item", "String", "", "the item"),
            _c("answers", "Int64", "", "workers who answered (the last answer counts)"),
            _c("mean", "Float64", "scale units", "mean answer"),
            _c("std", "Float64", "scale units", "sample standard deviation"),
            _c("scale_min", "Float64", "scale units", "lowest answer possible"),
            _c("scale_max", "Float64", "scale units", "highest answer possible"),
        ),
    ),
    TableDoc(
        "adaptation_effort",
        "one row per demonstration of a PbD+A study session (and other demonstrations, nulls for the grouping)",
        "Table I: DEMO and MOD gesture counts and programming time per demonstration.",
        (
            _c("study_id", "String", "", "the study"),
            _ACTION, _DEMO,
            _c("provider", "String", "", "local_user | crowd_worker"),
            _c("actor_id", "String", "", "who programmed it"),
            _c("scenario", "Int64", "", "Table I scenario 1..4 (PbD+A sessions)"),
            _c("phase", "String", "", "source | target"),
            _c("system", "String", "", "the system used: baseline | pbda"),
            _c("user_group", "String", "", "expert | non-expert"),
            _c("trial", "Int64", "", "the trial number"),
            _c("demo_gestures", "Int64", "", "DEMO: gestures that recorded poses"),
            _c("mod_gestures", "Int64", "", "MOD: gestures that edited poses"),
            _c("seconds", "Float64", "s", "programming time"),
        ),
        ("demo_id -> demonstrations, lineage",),
    ),
    TableDoc(
        "recordings",
        "one row per recording: every seed, crowd fix and execution",
        "The index of the rerun recordings under <data>/recordings/ (written or skipped, and why).",
        (
            _c("recording_id", "String", "", "the demonstration id (seed, fix) or the execution id"),
            _c("kind", "String", "", "seed | fix | execution"),
            _c("status", "String", "", "written | skipped | on_demand (a simulated fix outside the sample)"),
            _c("path", "String", "", "the file relative to the data directory; null when skipped"),
            _c("demo_id", "String", "", "the demonstration shown"),
            _c("scenario_id", "String", "", "the scene it is shown in"),
            _ACTION,
            _c("robot", "String", "", "pr2 | fetch"),
            _c("worker_id", "String", "", "the crowd worker (fixes)"),
            _c("n_steps", "Int64", "", "steps shown"),
            _c("n_unreachable", "Int64", "", "steps without an IK solution in the scene"),
            _c("n_edits", "Int64", "", "edits on the fix's edit timeline"),
            _c("simulated", "Boolean", "", "an execution that was simulated"),
            _c("outcome", "String", "", "an execution's outcome"),
            _c("bytes", "Int64", "B", "file size"),
            _c("note", "String", "", "why it was skipped, or what the recording leaves out"),
            _c("fingerprint", "String", "", "digest of every input of the file (scene, writer and rerun "
               "versions, robot model): a re-materialization keeps a file whose fingerprint is unchanged"),
        ),
        ("recording_id -> demonstrations.demo_id or execution_finished.execution_id",),
    ),
)


def _by_name() -> dict[str, TableDoc]:
    return {t.name: t for t in TABLES}


def description(name: str) -> str:
    """The asset description: summary, grain, joins."""
    t = _by_name()[name]
    joins = f" Joins: {'; '.join(t.joins)}." if t.joins else ""
    return f"{t.summary} Grain: {t.grain}.{joins} Columns: docs/tables.md#{t.name}."


def column_schema(name: str):
    """The table's `dagster.TableSchema` (type, then unit and meaning as the description)."""
    import dagster as dg

    return dg.TableSchema(
        columns=[
            dg.TableColumn(c.name, c.type, description=f"[{c.unit}] {c.meaning}" if c.unit else c.meaning)
            for c in _by_name()[name].columns
        ]
    )


def render_markdown() -> str:
    """docs/tables.md."""
    out = [
        "# Derived tables",
        "",
        "Generated from `assets/tables.py` (a test checks it is current and that every materialized",
        "table has exactly these columns); regenerate with",
        "`python -c \"import assets.tables as t; print(t.render_markdown(), end='')\" > docs/tables.md`.",
        "",
        "Each table is `data/derived/<name>.parquet`, the SQL view `<name>` in `pbd sql`, and the",
        "Dagster asset of the same name (its description and column schema say the same). Poses are",
        "`x, y, z` [m] and a unit quaternion `qx, qy, qz, qw` (scalar last). The event views",
        "(`step_recorded`, `task_assigned`, ...) are described in `docs/events.md`.",
        "",
        "## Traps",
        "",
        *(f"- {t}" for t in TRAPS),
        "",
        "## Tables",
        "",
        "| table | one row per |",
        "| --- | --- |",
        *(f"| [`{t.name}`](#{t.name}) | {t.grain.removeprefix('one row per ')} |" for t in TABLES),
    ]
    for t in TABLES:
        out += ["", f"## {t.name}", "", t.summary, "", f"Grain: {t.grain}.", ""]
        if t.joins:
            out += ["Joins: " + "; ".join(f"`{j}`" for j in t.joins) + ".", ""]
        out += ["| column | type | unit | meaning |", "| --- | --- | --- | --- |"]
        out += [f"| `{c.name}` | {c.type} | {c.unit} | {c.meaning} |" for c in t.columns]
    return "\n".join(out) + "\n"
