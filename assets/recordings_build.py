"""The recordings, built without Dagster: a rerun recording (`<data>/recordings/<id>.rrd`) of
every seed, every crowd fix (in its query scenario, with its edit timeline) and every execution
whose demonstration and scenario are known, plus the index table `derived/recordings.parquet`
(`recordings` in `pbd sql`).

What is recorded (decisions the issue left open):
- A seed is shown in the scene it was demonstrated in (`DemonstrationStarted.scene_id` ->
  `LandmarksObserved`); a seed without one is listed with status `skipped`.
- A crowd fix is shown in its task's query scenario. Its edit timeline starts from the parent's
  final steps and applies the fix's `StepMoved` / `StepFrameChanged` events in `seq` order; the
  worker clock is `occurred_at` minus the task's first `TaskOpened` (else the first edit), made
  non-decreasing. A fix whose edits change the step list (duplicate, delete, reorder) is recorded
  without an edit timeline (the index says so in `note`).
- Which fixes are written: every fix of a real study; of a simulated study (its
  `StudyDefined.simulated`, the simulator's mark; not a worker count), `SIMULATED_SAMPLE` per
  action, half the top-scored (`score_ranking`: first most often), half a seeded random sample
  (`sample_fixes`). The others are indexed `on_demand` (their steps, edit count and a note naming
  `pbd replay ID`, which writes any of them). Reason: the 3,100-worker study has 46,500 fixes;
  writing each (~50 ms of CPU a file, ~40 CPU-minutes, 46,500 files) is not what a researcher
  needs of a simulated study, and its planning held every state of every fix (4.27 GB). Seeds
  and executions are always written. The domain objects and edit rows of on-demand fixes are
  never built.
- The edit timeline is one pass of the fold (`_edit_states`): after each edit the edited step's
  local pose is read into a copy of the previous state's row; a `Demonstration` is built only
  where a frame changes (`EditSegment`); the states are resolved at once by
  `pbd_model.action.resolve(..., local=)`, the same bits as resolving each state built alone.
- An execution is recorded when its `demo_id` and `scenario_id` are known. The 2014 physical
  success tests carry their test scenario but not the demonstration: they are recorded with the
  one `success_tests` reconstructs (the r-th reachable by that score; the note says so, and
  how many were tied), and skipped with the reason where none was found.
- Recording ids are the demonstration id (seeds, fixes) or the execution id; a file's path is the
  id with its "/" as folders (`recordings/experiment7/Action4.rrd`); only a path component that
  is not a plain name (characters outside letters, digits and `._+=@-`, or `.`/`..`) is
  percent-quoted. `pbd replay ID` builds one recording on demand from the event log
  (`replay_from_events`: the events of that demonstration and its ancestors, folded as the
  `demonstrations` asset does) into the same file. Reachability and joint solutions come from
  `robots.reachability.reachable`, called once per (robot, arm) over every pose of every
  recording.

This module imports neither Dagster nor the Dagster resources (`pipelines.resources`):
`pbd replay` runs it alone (a test checks its import chain), and the `recordings` asset
(`assets.recordings`) is the thin Dagster wrapper around `build_recordings`. Events come from
any `EventSource` (the Dagster `EventStoreResource`, or `pipelines.event_frames.EventLogReader`
for the command line).
"""

from __future__ import annotations

import re
import tempfile
import urllib.parse
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Protocol

import numpy as np
import polars as pl

from assets.projections import DEMONSTRATION_VIEWS
from dashboards.recordings import RecordingScene, scene_fingerprint, write_recordings
from dashboards.recordings.from_domain import EditSegment, ReachabilityJob, RobotModel
from pbd_model.action import Demonstration, Scenario
from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS
from pbd_model.geometry import checked_pose_rows
from pbd_model.projection import DemonstrationFold
from pipelines.store.layout import Layout
from pipelines.store.location import S3Location

__all__ = [
    "ADHOC_DIR",
    "EVENT_VIEWS",
    "INDEX_COLUMNS",
    "RECORDINGS_DIR",
    "SIMULATED_SAMPLE",
    "EventSource",
    "ReplayWarning",
    "UnknownRecording",
    "build_recordings",
    "did_you_mean",
    "plan_recordings",
    "recording_file_name",
    "replay_from_events",
    "sample_fixes",
    "scene_for",
    "simulated_studies",
    "top_fix_counts",
    "with_reconstructed_demos",
]

RECORDINGS_DIR: Final = "recordings"  # under the data directory
POSE: Final = list(POSE_COLUMNS)
EVENT_VIEWS: Final = (
    "demonstration_started",
    "landmarks_observed",
    "task_assigned",
    "task_opened",
    "fix_submitted",
    "step_moved",
    "step_frame_changed",
    "step_duplicated",
    "step_deleted",
    "steps_reordered",
    "execution_finished",
    "study_defined",
)
INDEX_COLUMNS: Final = {
    "recording_id": pl.String,
    "kind": pl.String,
    "status": pl.String,  # written | skipped | on_demand (a simulated fix outside the sample)
    "path": pl.String,  # relative to the data directory; null when skipped
    "demo_id": pl.String,
    "scenario_id": pl.String,
    "action_id": pl.String,
    "robot": pl.String,
    "worker_id": pl.String,
    "n_steps": pl.Int64,
    "n_unreachable": pl.Int64,
    "n_edits": pl.Int64,
    "simulated": pl.Boolean,
    "outcome": pl.String,
    "bytes": pl.Int64,
    "note": pl.String,
    "fingerprint": pl.String,  # scene_fingerprint of a written file: its inputs, for the next build
}
_STEP_LIST_EDITS: Final = ("step_duplicated", "step_deleted", "steps_reordered")
# Recordings written per action of the fixes of a simulated study (`sample_fixes`): half the
# top-scored, half a seeded random sample; every other fix is `on_demand` (`pbd replay ID`).
SIMULATED_SAMPLE: Final = 20


_PLAIN: Final = re.compile(r"[A-Za-z0-9._+=@-]+")
ADHOC_DIR: Final = "adhoc"  # recordings/adhoc/: `pbd replay --scenario`, never removed by the asset


class UnknownRecording(ValidationError):
    """An id that names no recording (demonstration or execution) or no scenario."""


class ReplayWarning(UserWarning):
    """A replay that works but is likely not what was meant (a fix in another action's scenario)."""


def _path_component(part: str) -> str:
    if _PLAIN.fullmatch(part) and part not in (".", ".."):
        return part
    if part in ("", ".", ".."):  # quote() keeps dots: spell them out
        return "".join(f"%{ord(c):02X}" for c in part) or "%00"
    return urllib.parse.quote(part, safe="")


def recording_file_name(recording_id: str) -> str:
    """`<id>.rrd` relative to the recordings folder, its "/" kept as folders: a readable path
    (`experiment7/Action4.rrd`). A component that is not a plain name is percent-quoted, so
    distinct ids give distinct paths and none escapes the folder."""
    parts = recording_id.split("/")
    safe = [_path_component(p) for p in parts]
    if safe[0] == ADHOC_DIR:
        safe[0] = "%61dhoc"  # keep the ad hoc folder the command's own
    return "/".join(safe) + ".rrd"


def _fold(events: Mapping[str, pl.DataFrame]) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(demonstrations, scenarios) tables from events: THE fold, as the `demonstrations` and
    `scenarios` assets run it. The only place this module reaches the fold; when it moves to
    `pbd_model.projection`, this function and `_demonstration_objects` are the edit."""
    from assets.projections import build_demonstrations, build_scenarios

    return build_demonstrations(events), build_scenarios(_get(events, "scenario_sampled"))


def _demonstration_objects(demos: pl.DataFrame) -> dict[str, Demonstration]:
    """Domain demonstrations of a `demonstrations` table, by id (the fold's objects)."""
    from assets.projections import demonstration_objects

    return demonstration_objects(demos)


@dataclass(frozen=True, slots=True)
class _Planned:
    """One index row before writing; `job`/`pos` locate its scene (job None: skipped)."""

    row: dict
    job: str | None = None
    pos: int = -1


def _get(events: Mapping[str, pl.DataFrame], view: str) -> pl.DataFrame:
    return events.get(view, pl.DataFrame())


class _Scenarios(Mapping[str, tuple[Scenario, dict[str, np.ndarray]]]):
    """scenario id -> (Scenario, landmark id -> dims), each built on first use: a study holds
    thousands of scenarios and its recordings use a fraction (building all was ~1 s of CPU)."""

    def __init__(self, rows: pl.DataFrame) -> None:
        self._built: dict[str, tuple[Scenario, dict[str, np.ndarray]]] = {}
        if rows.height == 0:
            self._where: dict[str, tuple[int, int]] = {}
            return
        rows = rows.sort("scenario_id", maintain_order=True)
        sids = rows["scenario_id"].to_numpy()
        self._lids = rows["landmark_id"].to_list()
        self._poses = rows.select(POSE).to_numpy()
        self._dims = rows.select("dim_x", "dim_y", "dim_z").to_numpy()
        starts = np.flatnonzero(np.r_[True, sids[1:] != sids[:-1]])
        ends = np.r_[starts[1:], len(sids)]
        self._where = {
            str(sids[a]): (a, b) for a, b in zip(starts.tolist(), ends.tolist(), strict=True)
        }

    def __getitem__(self, sid: str | None) -> tuple[Scenario, dict[str, np.ndarray]]:
        if sid is None:  # (callers look ids up that may be null; `in` says False for them)
            raise KeyError(sid)
        got = self._built.get(sid)
        if got is None:
            a, b = self._where[sid]
            ids = self._lids[a:b]
            got = self._built[sid] = (
                Scenario(sid, dict(zip(ids, self._poses[a:b], strict=True))),
                dict(zip(ids, self._dims[a:b], strict=True)),
            )
        return got

    def __contains__(self, sid: object) -> bool:
        return sid in self._where

    def __iter__(self):
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)


def _scenarios(scen: pl.DataFrame) -> _Scenarios:
    """scenario id -> (Scenario, landmark id -> dims) from rows (scenario_id, landmark_id, dim_*,
    pose): one sort and numpy slices; each Scenario built when first asked for."""
    return _Scenarios(scen)


def _scenes(observed: pl.DataFrame) -> _Scenarios:
    if observed.height == 0:
        return _Scenarios(pl.DataFrame())
    flat = observed.select("scene_id", "landmarks").explode("landmarks").unnest("landmarks")
    flat = flat.rename({"scene_id": "scenario_id"})
    return _scenarios(flat.unique(["scenario_id", "landmark_id"], keep="last", maintain_order=True))


def _edit_states(
    fix: Demonstration, parent: Demonstration | None, fix_events: list[tuple[int, str, dict]]
) -> tuple[list[EditSegment], list[int], list[str]] | str:
    """The fix's states (as opened, then after each pose edit) as `EditSegment`s, their seq
    numbers and descriptions; or the reason there is no edit timeline.

    One pass of the fold (`DemonstrationFold`, the one fold) over the edits: after each edit
    only the edited step's local pose is read into the state's row (a copy of the row before);
    a `Demonstration` is built (and validated) only where the frame structure changes (the
    opening state and after a frame change). Linear in edits: building a `Demonstration` after
    every edit (what this did before) cost O(steps^2) per edit in its validation, and holding
    every state of every fix was the 4.27 GB of the 3,100-worker study."""
    if parent is None:
        return "no parent demonstration to start the edit timeline from"
    if parent.step_ids != fix.step_ids or any(v in _STEP_LIST_EDITS for _, v, _ in fix_events):
        return "edits change the step list: no edit timeline"
    labels = {}
    counts: dict[str, int] = {}
    for s in fix.all_steps:
        counts[str(s.arm)] = counts.get(str(s.arm), 0) + 1
        labels[s.id] = f"{'R' if str(s.arm) == 'right' else 'L'}{counts[str(s.arm)]}"
    # Intermediate states may reference landmarks of the parent that the fix no longer does.
    known = {lm.id: lm for lm in (*parent.landmarks, *fix.landmarks)}
    fold = DemonstrationFold(fix.id, parent.steps, tuple(known.values()))  # the one fold
    where = {sid: (arm, i) for arm, steps in fold.steps.items() for i, sid in enumerate(s.id for s in steps)}
    # The opening state is the parent's steps as they are: its frames are the parent's.
    segments: list[tuple[Demonstration, list[np.ndarray]]] = [(parent, [np.array(parent.local_poses)])]
    seqs: list[int] = []
    descriptions = ["task opened (the demonstration to fix)"]
    flat = parent.index_of
    for seq, view, r in fix_events:
        sid = r["step_id"]
        try:
            fold.apply(view, r)
            arm, i = where[sid]
        except KeyError as err:  # an unknown step, a `previous` frame with nothing before it
            raise ValidationError.from_problems(
                f"edits of {fix.id!r}", [(f"{view}.step_id", sid, str(err.args[0]))]
            ) from None
        step = fold.steps[arm][i]
        seqs.append(seq)
        if view == "step_moved":
            descriptions.append(f"moved {labels[sid]}")
            row = segments[-1][1][-1].copy()
            row[flat(sid)] = step.pose_array()
            segments[-1][1].append(row)
        else:
            descriptions.append(f"changed the frame of {labels[sid]} to {step.frame.label}")
            demo = fold.build()  # a new frame structure: validated once
            segments.append((demo, [np.array(demo.local_poses)]))
    return [EditSegment(d, np.stack(rows)) for d, rows in segments], seqs, descriptions


def _clock(edit_times: Sequence, opened_at) -> list[float]:
    """Seconds since the task opened for row 0 (opening) and each edit, non-decreasing."""
    times = [opened_at if opened_at is not None else (edit_times[0] if edit_times else None), *edit_times]
    if times[0] is None:
        return [0.0]
    t0 = times[0]
    secs = np.array([(t - t0).total_seconds() for t in times], dtype=np.float64)
    return np.maximum.accumulate(np.maximum(secs, 0.0)).tolist()


def simulated_studies(events: Mapping[str, pl.DataFrame]) -> set[str]:
    """Ids of the studies whose `StudyDefined` says `simulated` (the simulator's mark)."""
    defined = _get(events, "study_defined")
    if defined.height == 0 or "simulated" not in defined.columns:
        return set()
    return set(defined.filter(pl.col("simulated"))["study_id"].to_list())


def top_fix_counts(ranking: pl.DataFrame | None) -> dict[str, int]:
    """demo id -> in how many (test scenario, score) of `score_ranking` it ranks first (ties
    included): the fixes a researcher would execute."""
    if ranking is None or ranking.height == 0:
        return {}
    ranks = [c for c in ranking.columns if c.startswith("rank_")]
    if not ranks:
        return {}
    tops = ranking.select("demo_id", n=pl.sum_horizontal(*[(pl.col(c) == 1).cast(pl.Int64) for c in ranks]))
    tops = tops.group_by("demo_id").agg(pl.col("n").sum()).filter(pl.col("n") > 0)
    return dict(zip(tops["demo_id"].to_list(), tops["n"].to_list(), strict=True))


def sample_fixes(
    fixes_by_action: Mapping[str, Sequence[str]], tops: Mapping[str, int], per_action: int, seed: int = 0
) -> set[str]:
    """The fixes of a simulated study whose recordings are written (see `SIMULATED_SAMPLE`):
    per action, the `per_action // 2` (rounded up) fixes ranking first most often (`tops`;
    ties by id), then a seeded random sample of the rest up to `per_action` (the fixes of
    least blake2b(seed, id): deterministic, and stable when a study grows)."""
    import hashlib

    def draw(fix: str) -> bytes:
        return hashlib.blake2b(f"{seed}:{fix}".encode(), digest_size=8).digest()

    chosen: set[str] = set()
    for fixes in fixes_by_action.values():
        top = sorted((f for f in fixes if tops.get(f, 0) > 0), key=lambda f: (-tops[f], f))
        top = top[: (per_action + 1) // 2]
        rest = sorted((f for f in fixes if f not in set(top)), key=draw)
        chosen.update(top, rest[: max(per_action - len(top), 0)])
    return chosen


def plan_recordings(
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    events: Mapping[str, pl.DataFrame],
    *,
    only: Collection[str] | None = None,
    ranking: pl.DataFrame | None = None,
    simulated_sample: int | None = SIMULATED_SAMPLE,
    sample_seed: int = 0,
) -> tuple[dict[str, ReachabilityJob], list[_Planned]]:
    """Every recording to write, queued on one `ReachabilityJob` per robot.

    Args:
        only: these recording ids only (`pbd replay`: no sampling).
        ranking: `score_ranking` rows (demo_id, rank_*), for the top-scored part of the sample.
        simulated_sample: recordings written per action of the fixes of a simulated study
            (`sample_fixes`); the others are listed `on_demand`. None: every fix.
        sample_seed: the random part of the sample's seed.

    Returns:
        (jobs by robot name, planned index rows in a stable order: seeds, fixes, executions,
        each sorted by id).
    """
    meta = (
        demos.unique("demo_id", keep="first", maintain_order=True)
        .select("demo_id", "action_id", "robot", "provider", "parent_demo_id", "task_id", "worker_id",
                *(["study_id"] if "study_id" in demos.columns else []))
        .rows_by_key("demo_id", named=True, unique=True)
        if demos.height
        else {}
    )
    sim_studies = simulated_studies(events)
    simulated_fix = {
        d for d, m in meta.items() if m["provider"] == "crowd_worker" and m.get("study_id") in sim_studies
    }
    on_demand: set[str] = set()
    if only is None and simulated_sample is not None and simulated_fix:
        by_action: dict[str, list[str]] = {}
        for d in sorted(simulated_fix):
            by_action.setdefault(meta[d]["action_id"], []).append(d)
        on_demand = simulated_fix - sample_fixes(by_action, top_fix_counts(ranking), simulated_sample,
                                                 sample_seed)
    sizes: dict[str, tuple[int, int]] = {}  # on-demand fix -> (steps, edits), for its index row
    if on_demand:
        ids = sorted(on_demand)
        steps_of = demos.filter(pl.col("demo_id").is_in(ids)).group_by("demo_id").len()
        n_edits: dict[str, int] = {}
        for view in ("step_moved", "step_frame_changed", *_STEP_LIST_EDITS):
            frame = _get(events, view)
            if frame.height:
                got = frame.filter(pl.col("demo_id").is_in(ids)).group_by("demo_id").len()
                for d, n in got.iter_rows():
                    n_edits[d] = n_edits.get(d, 0) + n
        sizes = {d: (n, n_edits.get(d, 0)) for d, n in steps_of.iter_rows()}
    if on_demand:  # the domain objects of what is written only (and the parents of its fixes)
        keep = set(meta) - on_demand
        executed = _get(events, "execution_finished")
        if executed.height and "demo_id" in executed.columns:  # an execution shows its demonstration
            keep |= set(executed["demo_id"].drop_nulls().to_list())
        keep |= {meta[d]["parent_demo_id"] for d in keep if d in meta and meta[d]["parent_demo_id"]}
        demos = demos.filter(pl.col("demo_id").is_in(sorted(keep)))
    objects = _demonstration_objects(demos) if demos.height else {}
    scen = _scenarios(scenarios)
    scenes = _scenes(_get(events, "landmarks_observed"))
    started = _get(events, "demonstration_started")
    scene_of = (
        dict(zip(started["demo_id"].to_list(), started["scene_id"].to_list(), strict=True))
        if started.height
        else {}
    )
    tasks = _get(events, "task_assigned")
    task_scenario = (
        dict(zip(tasks["task_id"].to_list(), tasks["scenario_id"].to_list(), strict=True))
        if tasks.height
        else {}
    )
    opened = _get(events, "task_opened")
    opened_at: dict[str, object] = {}
    if opened.height:
        for tid, at in zip(opened["task_id"].to_list(), opened["occurred_at"].to_list(), strict=True):
            opened_at.setdefault(tid, at)
    confidences = {}
    submitted = _get(events, "fix_submitted")
    if submitted.height:
        confidences = dict(
            zip(submitted["demo_id"].to_list(), submitted["confidence"].to_list(), strict=True)
        )
    edits: dict[str, list[tuple[int, str, dict]]] = {}
    for view in ("step_moved", "step_frame_changed", *_STEP_LIST_EDITS):
        frame = _get(events, view)
        if frame.height and on_demand:
            frame = frame.filter(~pl.col("demo_id").is_in(sorted(on_demand)))
        if frame.height and view == "step_moved":  # moved poses validated in one pass (as the fold's
            checked, ok = checked_pose_rows(frame.select(POSE).to_numpy())  # table does)
            frame = frame.with_columns(
                *[pl.when(pl.Series(ok)).then(pl.Series(checked[:, k])).otherwise(pl.col(c)).alias(c)
                  for k, c in enumerate(POSE)],
                _checked=pl.Series(ok))
        if frame.height:
            for r in frame.iter_rows(named=True):
                edits.setdefault(r["demo_id"], []).append((r["seq"], view, r))
    for lst in edits.values():
        lst.sort(key=lambda e: e[0])

    jobs: dict[str, ReachabilityJob] = {}
    planned: list[_Planned] = []

    wanted = None if only is None else set(only)

    def queue(robot: str, row: dict, **kwargs) -> None:
        if wanted is not None and row["recording_id"] not in wanted:
            return
        job = jobs.setdefault(robot, ReachabilityJob())
        job.add(**kwargs)
        planned.append(_Planned(row | {"robot": robot}, robot, len(job.items) - 1))

    def skip(row: dict, note: str) -> None:
        if wanted is not None and row["recording_id"] not in wanted:
            return
        planned.append(_Planned(row | {"status": "skipped", "note": note}))

    def base_row(rid: str, kind: str, demo_id: str | None, scenario_id: str | None) -> dict:
        m = meta.get(demo_id, {}) if demo_id else {}
        return {
            "recording_id": rid,
            "kind": kind,
            "demo_id": demo_id,
            "scenario_id": scenario_id,
            "action_id": m.get("action_id"),
            "robot": m.get("robot") or "pr2",
            "worker_id": m.get("worker_id"),
        }

    for demo_id in sorted(
        d for d, m in meta.items() if m["provider"] == "local_user" and not m["parent_demo_id"]
    ):
        scene_id = scene_of.get(demo_id)
        row = base_row(demo_id, "seed", demo_id, scene_id)
        if scene_id not in scenes:
            skip(row, f"no recorded scene for the seed (scene_id={scene_id!r})")
            continue
        scenario, dims = scenes[scene_id]
        queue(
            row["robot"],
            row,
            recording_id=demo_id,
            kind="seed",
            title=f"seed {demo_id} ({row['action_id']}) in its recorded scene",
            demo=objects[demo_id],
            scenario=scenario,
            landmark_dims=dims,
        )

    for demo_id in sorted(d for d, m in meta.items() if m["provider"] == "crowd_worker"):
        if wanted is not None and demo_id not in wanted:
            continue
        m = meta[demo_id]
        scenario_id = task_scenario.get(m["task_id"])
        row = base_row(demo_id, "fix", demo_id, scenario_id)
        row["simulated"] = demo_id in simulated_fix
        if demo_id in on_demand:
            n_steps, n_edits_ = sizes.get(demo_id, (None, None))
            note = (f"simulated study: not among the {simulated_sample} fixes per action written "
                    f"(top-scored and seeded random); `pbd replay {demo_id}` writes it")
            planned.append(_Planned(
                row | {"status": "on_demand", "n_steps": n_steps, "n_edits": n_edits_, "note": note}
            ))
            continue
        if scenario_id not in scen:
            skip(
                row, f"the task's query scenario is unknown (task {m['task_id']!r}, scenario {scenario_id!r})"
            )
            continue
        scenario, dims = scen[scenario_id]
        fix = objects[demo_id]
        fix_events = edits.get(demo_id, [])
        parent = objects.get(m["parent_demo_id"]) if m["parent_demo_id"] else None
        timeline = _edit_states(fix, parent, fix_events)
        notes = [f"worker {m['worker_id']}", f"task {m['task_id']}"]
        if demo_id in confidences:
            notes.append(f"confidence {confidences[demo_id]:g}")
        kwargs: dict = {}
        if isinstance(timeline, str):
            row["note"] = timeline
        else:
            states, seqs, descriptions = timeline
            by_seq = {e[0]: e[2]["occurred_at"] for e in fix_events}
            kwargs = dict(
                edit_states=states,
                clock_s=_clock([by_seq[s] for s in seqs], opened_at.get(m["task_id"])),
                descriptions=descriptions,
            )
        queue(
            row["robot"],
            row,
            recording_id=demo_id,
            kind="fix",
            title=f"fix {demo_id} of {m['parent_demo_id']} in query scenario {scenario_id}",
            demo=fix,
            scenario=scenario,
            landmark_dims=dims,
            simulated=row["simulated"],
            notes=notes,
            **kwargs,
        )

    executions = _get(events, "execution_finished")
    if executions.height:
        for r in executions.sort("execution_id").iter_rows(named=True):
            row = base_row(r["execution_id"], "execution", r.get("demo_id"), r.get("scenario_id"))
            row.update(outcome=r["outcome"], simulated=r.get("source") != "physical")
            if not r.get("demo_id") or r["demo_id"] not in objects:
                skip(row, f"the executed demonstration is unknown (demo_id={r.get('demo_id')!r})")
                continue
            if r.get("scenario_id") not in scen:
                skip(row, f"the scenario it ran in is unknown (scenario_id={r.get('scenario_id')!r})")
                continue
            scenario, dims = scen[r["scenario_id"]]
            label = f"{r.get('score') or ''} rank {r['rank']}" if r.get("rank") else (r.get("score") or "")
            if r.get("reconstructed"):
                tied = r.get("rec_tied") or 1
                label += (" (demonstration reconstructed from the ranking"
                          + (f", one of {tied} tied" if tied > 1 else "") + ")")
            queue(
                row["robot"],
                row,
                recording_id=r["execution_id"],
                kind="execution",
                title=f"execution {r['execution_id']}: {r['demo_id']} in {r['scenario_id']}",
                demo=objects[r["demo_id"]],
                scenario=scenario,
                landmark_dims=dims,
                simulated=row["simulated"],
                outcome=r["outcome"],
                notes=[n for n in (label.strip(), r.get("failure_reason")) if n],
            )
    return jobs, planned


def _robot_inputs(name: str):
    from robots.kinematics import load_robot
    from robots.reachability import EngineReachability

    robot = load_robot(name)
    reach = EngineReachability(robot)
    return RobotModel.from_robot(robot), reach, reach.dof


def build_recordings(
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    events: Mapping[str, pl.DataFrame],
    data_dir: Path | S3Location,
    *,
    workers: int = 2,
    with_robot: bool = True,
    only: Collection[str] | None = None,
    target: Path | None = None,
    previous: pl.DataFrame | None = None,
    counts: dict[str, int] | None = None,
    ranking: pl.DataFrame | None = None,
    simulated_sample: int | None = SIMULATED_SAMPLE,
) -> pl.DataFrame:
    """Write every recording under `<data_dir>/recordings/` and return the index table.

    Args:
        workers: processes writing files (this one and `workers - 1` spawned).
        with_robot: draw the robot model (simplified meshes, ~50 kB of each PR2 file).
        only: restrict to these recording ids (None: all, and `.rrd` files in the folder that
            belong to no recording any more are removed).
        target: with `only` naming one recording, write it to this file instead.
        previous: the index this function returned last time (`derived/recordings.parquet`): a
            recording whose `fingerprint` (`scene_fingerprint`: every input of its file) and
            path are unchanged, and whose file is still there with the indexed size, is kept as
            it is, not written again. Ignored for an object store (everything is uploaded).
        counts: filled with "rewritten" (files written now) and "unchanged" (files kept).
        ranking, simulated_sample: which fixes of a simulated study are written
            (`plan_recordings`); the others are indexed `on_demand`.

    Raises:
        ValidationError: inconsistent inputs (an edit naming an unknown step, ...).
    """
    if target is not None and (only is None or len(set(only)) != 1):
        raise ValueError("build_recordings: `target` needs `only` naming one recording")
    jobs, planned = plan_recordings(
        demos, scenarios, events, only=only, ranking=ranking, simulated_sample=simulated_sample
    )
    scenes_by_robot: dict[str, list[RecordingScene]] = {}
    for name, job in jobs.items():
        model, reach, dof = _robot_inputs(name)
        job.solve(reach, dof)
        scenes_by_robot[name] = job.scenes(model if with_robot else None)
    remote: S3Location | None = None
    if isinstance(data_dir, S3Location):  # rerun writes local files: a scratch folder, uploaded below
        remote = data_dir
        scratch = tempfile.TemporaryDirectory(prefix="pbd-recordings-")
        data_dir = Path(scratch.name)
    out_dir = Layout(Path(data_dir)).recordings
    kept = _unchanged_files(previous, Path(data_dir)) if remote is None and target is None else {}
    to_write: list[RecordingScene] = []
    write_paths: list[Path] = []
    paths: list[Path] = []  # every file of the index, written now or kept
    rows = []
    for p in planned:
        row = dict(p.row)
        if p.job is not None:
            scene = scenes_by_robot[p.job][p.pos]
            path = target if target is not None else out_dir / recording_file_name(scene.recording_id)
            paths.append(path)
            row.update(
                status="written",
                path=(
                    str(path)
                    if target is not None
                    else f"{RECORDINGS_DIR}/{path.relative_to(out_dir).as_posix()}"
                ),
                n_steps=len(scene.steps),
                n_unreachable=int((~scene.steps.reachable).sum()),
                n_edits=0 if scene.edits is None else len(scene.edits) - 1,
                simulated=scene.simulated,
                outcome=scene.outcome,
                fingerprint=scene_fingerprint(scene),
            )
            same = kept.get(row["recording_id"])
            if same is not None and same[:2] == (row["path"], row["fingerprint"]):
                row["bytes"] = same[2]
            else:
                to_write.append(scene)
                write_paths.append(path)
        rows.append(row)
    seen: set[str] = set()
    dup = sorted({i for i in (r["recording_id"] for r in rows) if i in seen or seen.add(i)})  # O(n)
    if dup:
        raise ValidationError.from_problems(
            "recordings",
            [("recording_id", dup, "an execution id equals a demonstration id: ids must be unique")],
        )
    written = write_recordings(to_write, write_paths, workers=workers)
    sizes = dict(zip(map(str, write_paths), written, strict=True))
    for row, p in zip((r for r in rows if r.get("status") == "written"), paths, strict=True):
        if str(p) in sizes:
            row["bytes"] = sizes[str(p)]
    if counts is not None:
        counts.update(rewritten=len(to_write), unchanged=len(paths) - len(to_write))
    if remote is not None:
        try:
            if target is None:  # (a `target` is a local file the caller asked for: not uploaded)
                _upload_recordings(remote, out_dir, paths, prune=only is None)
        finally:
            scratch.cleanup()
    elif only is None and out_dir.is_dir():
        # The folder is this asset's output: files of recordings that no longer exist go.
        keep = {Path(p).resolve() for p in paths}
        for stale in out_dir.rglob("*.rrd"):
            if stale.resolve() not in keep and stale.relative_to(out_dir).parts[0] != ADHOC_DIR:
                stale.unlink()
    return pl.DataFrame(rows, schema=INDEX_COLUMNS) if rows else pl.DataFrame(schema=INDEX_COLUMNS)


def _unchanged_files(previous: pl.DataFrame | None, data_dir: Path) -> dict[str, tuple[str, str, int]]:
    """recording id -> (path, fingerprint, bytes) of the files of `previous` (an index) that are
    still on disk with the size it gives (a file removed or replaced since is written again)."""
    if previous is None or previous.height == 0 or "fingerprint" not in previous.columns:
        return {}
    out = {}
    rows = previous.filter(pl.col("status") == "written").select(
        "recording_id", "path", "fingerprint", "bytes"
    )
    for rid, path, fingerprint, size in rows.iter_rows():
        if path is None or fingerprint is None or size is None:
            continue
        try:
            if (data_dir / path).stat().st_size == size:
                out[rid] = (path, fingerprint, size)
        except OSError:  # gone: written again
            continue
    return out


def _upload_recordings(remote: S3Location, out_dir: Path, paths: list[Path], *, prune: bool) -> None:
    """Upload the recordings written under `out_dir` to `<remote>/recordings/` (each object
    whole or absent); with `prune`, objects of recordings that no longer exist go (as locally)."""
    target = remote / RECORDINGS_DIR  # (Layout(root).recordings, for an object store)
    keep = set()
    for p in paths:
        obj = target / p.relative_to(out_dir).as_posix()
        obj.upload(p)
        keep.add(obj.prefix)
    if prune:
        for stale in target.keys(".rrd"):
            if stale.prefix not in keep and stale.relative_to(target).parts[0] != ADHOC_DIR:
                stale.unlink()


def scene_for(
    demos: pl.DataFrame, scenarios: pl.DataFrame, demo_id: str, scenario_id: str, *, with_robot: bool = True
) -> RecordingScene:
    """The recording of demonstration `demo_id` in scenario `scenario_id` (any pair, built on
    demand by `pbd replay --scenario`)."""
    d = demos.filter(pl.col("demo_id") == demo_id)
    scen = _scenarios(scenarios.filter(pl.col("scenario_id") == scenario_id))
    problems = []
    if d.height == 0:
        problems.append(("demo_id", demo_id, "no such demonstration"))
    if scenario_id not in scen:
        problems.append(("scenario_id", scenario_id, "no such scenario"))
    if problems:
        raise ValidationError.from_problems("replay", problems)
    demo = _demonstration_objects(d)[demo_id]
    scenario, dims = scen[scenario_id]
    robot = d["robot"][0] or "pr2"
    job = ReachabilityJob()
    job.add(
        f"{demo_id}@{scenario_id}",
        "demonstration",
        f"{demo_id} in scenario {scenario_id}",
        demo,
        scenario,
        landmark_dims=dims,
    )
    model, reach, dof = _robot_inputs(robot)
    job.solve(reach, dof)
    return job.scenes(model if with_robot else None)[0]


class EventSource(Protocol):
    """Where the recordings read events: the data directory and one event type's rows
    (`EventStoreResource` for the asset, `pipelines.event_frames.EventLogReader` for
    `pbd replay`)."""

    @property
    def root(self) -> Path | S3Location: ...

    def events(self, view: str) -> pl.DataFrame: ...


# ------------------------------------------------------------------------- on demand (pbd replay)

# The event views one recording needs: the fold's inputs and the recordings' own.
_REPLAY_VIEWS: Final = (
    *DEMONSTRATION_VIEWS,
    "task_opened",
    "fix_submitted",
    "execution_finished",
    "scenario_sampled",
    "study_defined",
)


def did_you_mean(word: str, by_kind: Mapping[str, Sequence[str]], what: str) -> str:
    """"unknown <what> 'x'; did you mean ..." with the close ids of the one kind (seed, fix,
    execution, scenario ...) whose ids are closest to `word`, else how many are known."""
    import difflib

    best: tuple[float, str, list[str]] = (0.0, "", [])
    for kind, ids in by_kind.items():
        close = difflib.get_close_matches(word, list(ids), n=5, cutoff=0.5)
        if close:
            score = difflib.SequenceMatcher(None, word, close[0]).ratio()
            if score > best[0]:
                best = (score, kind, close)
    if best[2]:
        return f"unknown {what} {word!r}; did you mean {best[1]} ids: {', '.join(best[2])}?"
    counts = ", ".join(f"{len(ids)} {kind}" for kind, ids in by_kind.items() if len(ids))
    examples = [sorted(ids)[0] for ids in by_kind.values() if len(ids)]
    return f"unknown {what} {word!r}; known: {counts or 'none'}" + (
        f" (e.g. {', '.join(examples)})" if examples else ""
    )


def _isin(frame: pl.DataFrame, column: str, values: Collection[str]) -> pl.DataFrame:
    if frame.height == 0 or column not in frame.columns:
        return frame
    return frame.filter(pl.col(column).is_in(list(values)))


def replay_from_events(
    store: EventSource,
    recording_id: str,
    *,
    scenario_id: str | None = None,
    target: Path | None = None,
    with_robot: bool = True,
) -> dict:
    """Write one recording from the event log, no derived table needed: the events of the
    demonstration (and its ancestors, whose steps it starts from), of its task, scene and
    scenarios, folded (`_fold`) and recorded by the same builders as the `recordings` asset.

    Args:
        recording_id: a demonstration id (seed, fix, adaptation) or an execution id.
        scenario_id: record the demonstration in this scenario instead (any `ScenarioSampled`).
        target: the file to write; default `<data>/recordings/<id>.rrd` (the asset's file), with
            a scenario `<data>/recordings/adhoc/<id>@<scenario>.rrd`.

    Returns:
        The index row (`INDEX_COLUMNS`) with `path` the file written and `warnings` (list of
        messages, e.g. a fix recorded in a scenario of another action).

    Raises:
        UnknownRecording: an id that names nothing (with the close ids of the same kind), or a
            recording that cannot be drawn (the reason, e.g. an execution naming no demonstration).
    """
    started = store.events("demonstration_started")
    executions = store.events("execution_finished")
    sampled = store.events("scenario_sampled")
    parent = dict(zip(started["demo_id"].to_list(), started["parent_demo_id"].to_list(), strict=True))
    execution = executions.filter(pl.col("execution_id") == recording_id) if executions.height else executions
    if execution.height and scenario_id is None:
        demo_id = execution["demo_id"][0]
        if demo_id is None or demo_id not in parent:
            raise UnknownRecording.from_problems(
                "replay",
                [
                    (
                        "execution_finished.demo_id",
                        demo_id,
                        f"execution {recording_id!r} names no recorded demonstration (the 2014 "
                        "physical tests name only the action, score and rank): nothing to draw",
                    )
                ],
            )
    elif recording_id in parent:
        demo_id = recording_id
    else:
        kinds: dict[str, list[str]] = {}
        for started_id, prov in zip(started["demo_id"].to_list(), started["provider"].to_list(), strict=True):
            kind = "fix" if prov == "crowd_worker" else ("adaptation" if parent[started_id] else "seed")
            kinds.setdefault(kind, []).append(started_id)
        if scenario_id is None:
            kinds["execution"] = executions["execution_id"].to_list() if executions.height else []
        raise UnknownRecording(did_you_mean(recording_id, kinds, "recording id"))
    chain: list[str] = []
    d: str | None = demo_id
    while d is not None and d not in chain:
        chain.append(d)
        d = parent.get(d)
    own = started.filter(pl.col("demo_id").is_in(chain))
    tasks = set(own["task_id"].drop_nulls().to_list())
    scenes = set(own["scene_id"].drop_nulls().to_list())
    events: dict[str, pl.DataFrame] = {}
    for view in _REPLAY_VIEWS:
        frame = {"demonstration_started": started, "execution_finished": executions}.get(view)
        frame = store.events(view) if frame is None else frame
        if view in ("task_assigned", "task_opened"):
            frame = _isin(frame, "task_id", tasks)
        elif view == "landmarks_observed":
            frame = _isin(frame, "scene_id", scenes)
        elif view == "execution_finished":
            frame = _isin(frame, "execution_id", [recording_id] if scenario_id is None else [])
        elif view != "scenario_sampled":
            frame = _isin(frame, "demo_id", chain)
        events[view] = frame
    wanted = {scenario_id} if scenario_id else set()
    for view in ("task_assigned", "execution_finished"):
        if events[view].height:
            wanted |= set(events[view]["scenario_id"].drop_nulls().to_list())
    warnings_: list[str] = []
    if scenario_id is not None:
        known = set(sampled["scenario_id"].to_list()) if sampled.height else set()
        if scenario_id not in known:
            by_purpose: dict[str, list[str]] = {}
            if sampled.height:
                for sid, purpose in sampled.select("scenario_id", "purpose").iter_rows():
                    by_purpose.setdefault(f"{purpose} scenario", []).append(sid)
            raise UnknownRecording(did_you_mean(scenario_id, by_purpose, "scenario id"))
        s_action = sampled.filter(pl.col("scenario_id") == scenario_id)["action_id"][0]
        d_action = own.filter(pl.col("demo_id") == demo_id)["action_id"][0]
        if s_action != d_action:
            warnings_.append(
                f"scenario {scenario_id!r} belongs to action {s_action!r} but {demo_id!r} demonstrates "
                f"{d_action!r}: its landmarks may not be the ones the demonstration refers to"
            )
    events["scenario_sampled"] = _isin(sampled, "scenario_id", wanted)
    demos, scenarios = _fold(events)
    if scenario_id is not None:
        scene = scene_for(demos, scenarios, demo_id, scenario_id, with_robot=with_robot)
        out = target or store.root / RECORDINGS_DIR / ADHOC_DIR / recording_file_name(
            f"{demo_id}@{scenario_id}"
        )
        from dashboards.recordings import write_recording

        if isinstance(out, S3Location):  # rerun writes a local file: written, then one upload
            with tempfile.TemporaryDirectory(prefix="pbd-recordings-") as scratch:
                local = Path(scratch) / out.name
                write_recording(scene, local)
                out.upload(local)
        else:
            write_recording(scene, out)
        meta = own.filter(pl.col("demo_id") == demo_id).row(0, named=True)
        return {
            **dict.fromkeys(INDEX_COLUMNS),
            "recording_id": scene.recording_id,
            "kind": "demonstration",
            "status": "written",
            "path": str(out),
            "demo_id": demo_id,
            "scenario_id": scenario_id,
            "action_id": meta["action_id"],
            "robot": meta["robot"] or "pr2",
            "n_steps": len(scene.steps),
            "n_unreachable": int((~scene.steps.reachable).sum()),
            "n_edits": 0,
            "bytes": out.stat().st_size,
            "warnings": warnings_,
        }
    index = build_recordings(
        demos, scenarios, events, store.root, workers=1, with_robot=with_robot, only={recording_id},
        target=target,
    )
    rows = index.to_dicts()
    if not rows:
        raise UnknownRecording.from_problems(
            "replay", [("recording_id", recording_id, "not a seed, crowd fix or execution: use --scenario")]
        )
    row = rows[0]
    if row["status"] != "written":
        raise UnknownRecording.from_problems("replay", [("recording_id", recording_id, row["note"])])
    if target is None:
        row["path"] = str(store.root / row["path"])
    return {**row, "warnings": warnings_}


def with_reconstructed_demos(executions: pl.DataFrame, tests: pl.DataFrame | None) -> pl.DataFrame:
    """Executions whose `demo_id` is null get the demonstration `success_tests` reconstructed
    for their (scenario, score, rank); `reconstructed` marks them and `rec_tied` is the number
    of tied demonstrations the 2014 code drew among."""
    if tests is None or executions.height == 0 or "scenario_id" not in executions.columns:
        return executions
    rec = tests.filter(pl.col("demo_source") == "reconstructed").select(
        "scenario_id", "score", "rank", rec_demo="demo_id", rec_tied="tied"
    ).unique(["scenario_id", "score", "rank"])
    out = executions.join(rec, on=["scenario_id", "score", "rank"], how="left")
    return out.with_columns(
        reconstructed=pl.col("demo_id").is_null() & pl.col("rec_demo").is_not_null(),
        demo_id=pl.coalesce("demo_id", "rec_demo"),
    ).drop("rec_demo")
