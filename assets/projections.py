"""Projection tables the rest of the graph reads: `demonstrations` (every demonstration's final
steps after its edits) and `scenarios` (every sampled scenario's landmark poses); per action,
`resolved_batches` streams the full demonstration x test scenario resolution that the
reachability matrix (`assets.matrix`) solves, in batches of whole demonstrations, never stored
whole (no table of resolved poses is kept: the matrix's two tables hold what was solved).

Folding rule for `demonstrations`: the domain's one fold (`pbd_model.projection.
DemonstrationFold`, which `project` and the recordings' edit timelines run too), fed the rows of
the event views: a child (a crowd fix or an
adaptation) starts from its parent's steps as of its start and appends the steps it records;
edits apply in `seq` order; consecutive `StepDuplicated` of one gesture append their copies at
the end of the arm (`adaptation.Duplicate`); `StepDeleted` splices the frame chain so that
dependents keep their absolute pose (`adaptation.Delete`); a `previous` frame is bound to the
step id it followed, so it survives reorder. The fold loops over events (some ten thousand in
the 2014 study), never over poses.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import polars as pl

from pbd_model.action import Arm, Demonstration, FrameRef, Step
from pbd_model.action import resolve as resolve_demo
from pbd_model.errors import ValidationError
from pbd_model.events.words import POSE_COLUMNS, FrameKind, Provider
from pbd_model.geometry import as_pose_array, checked_pose_rows, compose, identity
from pbd_model.landmarks import Landmark
from pbd_model.projection import DemonstrationFold, fold_demonstration_rows

__all__ = [
    "DEMONSTRATION_COLUMNS",
    "DEMONSTRATION_VIEWS",
    "FOLD_VIEWS",
    "ResolvedAction",
    "ResolvedPart",
    "build_demonstrations",
    "build_resolved_poses",
    "build_scenarios",
    "demonstration_objects",
    "iter_demonstration_objects",
    "resolved_batches",
    "resolved_parts",
]


POSE = list(POSE_COLUMNS)
DEMONSTRATION_COLUMNS = {
    "demo_id": pl.String,
    "action_id": pl.String,
    "robot": pl.String,
    "provider": pl.String,
    "parent_demo_id": pl.String,
    "task_id": pl.String,
    "worker_id": pl.String,
    "task_scenario_id": pl.String,
    "study_id": pl.String,
    "arm": pl.String,
    "step_index": pl.Int64,
    "step_id": pl.String,
    "frame": pl.String,
    "frame_landmark_id": pl.String,
    "frame_step_id": pl.String,
    **{c: pl.Float64 for c in POSE},
    "gripper": pl.String,
    "joint_angles": pl.List(pl.Float64),
    "edited": pl.Boolean,
}
# The event views the domain fold reads (scenes give a demonstration its landmarks).
FOLD_VIEWS = (
    "landmarks_observed",
    "demonstration_started",
    "step_recorded",
    "step_moved",
    "step_frame_changed",
    "step_duplicated",
    "step_deleted",
    "steps_reordered",
    "demonstration_completed",
)
# What `build_demonstrations` reads: the fold's views and the tasks (a fix's task and worker), in
# one place for the `demonstrations` asset and `pbd replay`'s on-demand recording.
DEMONSTRATION_VIEWS = (*FOLD_VIEWS, "task_assigned")


_EDIT_VIEWS = ("step_moved", "step_frame_changed", "step_duplicated", "step_deleted", "steps_reordered")


_FOLD_COLUMNS = (
    "seq", "demo_id", "parent_demo_id", "action_id", "robot", "provider", "task_id", "study_id",
    "step_id", "arm", "frame", "frame_landmark_id", "frame_step_id", *POSE, "gripper",
    "joint_angles", "new_step_id", "gesture_id", "step_ids",
)


def _fold_rows(events: Mapping[str, pl.DataFrame]) -> Iterator[tuple[int, str, dict]]:
    """(seq, view, row) of every demonstration event in seq order, one row at a time (one
    frame of the columns the fold reads, not a dict per event held at once)."""
    parts = []
    for view in ("demonstration_started", "step_recorded", *_EDIT_VIEWS):
        frame = events.get(view)
        if frame is not None and frame.height:
            cols = [c for c in _FOLD_COLUMNS if c in frame.columns]
            part = frame.select(cols).with_columns(_view=pl.lit(view))
            if view == "step_moved":  # every moved pose validated at once (the bulk of the log)
                checked, ok = checked_pose_rows(part.select(POSE).to_numpy())
                part = part.with_columns(
                    *[pl.when(pl.Series(ok)).then(pl.Series(checked[:, k])).otherwise(pl.col(c)).alias(c)
                      for k, c in enumerate(POSE)],
                    _checked=pl.Series(ok))
            parts.append(part)
    if not parts:
        return
    merged = pl.concat(parts, how="diagonal_relaxed").sort("seq")
    for r in merged.iter_rows(named=True):
        yield r["seq"], r["_view"], r


def _fold(events: Mapping[str, pl.DataFrame]) -> tuple[dict[str, dict], dict[str, DemonstrationFold]]:
    """(demo id -> its DemonstrationStarted fields, demo id -> its folded state) by the one
    fold, `pbd_model.projection.fold_demonstration_rows`. The final domain `Demonstration` of a
    state is `state.build()` (built one at a time by the caller: 46,500 of them at 100x the
    crowd)."""
    return fold_demonstration_rows(_fold_rows(events))


def _edited(events: Mapping[str, pl.DataFrame]) -> pl.DataFrame:
    """(demo_id, step_id) of every step an edit event names (its target, a duplicate's copy)."""
    parts = []
    for view in ("step_moved", "step_frame_changed", "step_duplicated", "step_deleted"):
        frame = events.get(view)
        if frame is not None and frame.height:
            parts.append(frame.select("demo_id", "step_id"))
            if view == "step_duplicated":
                parts.append(frame.select("demo_id", step_id=pl.col("new_step_id")))
    if not parts:
        return pl.DataFrame(schema={"demo_id": pl.String, "step_id": pl.String})
    return pl.concat(parts).unique()


def build_demonstrations(events: Mapping[str, pl.DataFrame]) -> pl.DataFrame:
    """One row per step of each demonstration's final state, folded by the domain.

    The fold is the domain's one (`pbd_model.projection.DemonstrationFold`, which `project`
    runs too), here with placeholder landmarks for the ids frames name (edits never read a
    landmark pose): a child
    starts from its parent's steps and appends its own `StepRecorded`; `StepDuplicated` of one
    gesture appends the copies at the end of the arm; `StepDeleted` splices the frame chain so
    dependents keep their absolute pose; `previous` frames are bound to the step id they
    followed when recorded (column `frame` = "step", `frame_step_id`), so they survive reorder.
    Pose columns are T_frame_step [m, unit quaternion] in the step's own frame; `joint_angles`
    the recorded joint angles [rad] (null when none were recorded). `edited` marks the steps an
    edit event names (and duplicates' copies). A `previous` frame with no step before it on its
    arm is refused (it used to become the base frame here, unlike the domain).

    Args:
        events: view name -> that event type's rows (envelope + payload columns, as
            `EventStoreResource.events` gives them) of `FOLD_VIEWS` plus `task_assigned`;
            missing views count as empty.

    Raises:
        ValidationError: an event that does not apply to the state before it (the domain's
            `ProjectionError`, naming the seq, the event and the field).
    """
    meta, final = _fold(events)
    if not final:
        return pl.DataFrame(schema=DEMONSTRATION_COLUMNS)
    tasks = events.get("task_assigned")
    workers, task_scenarios = {}, {}
    if tasks is not None and tasks.height:
        workers = dict(tasks.select("task_id", "worker_id").iter_rows())
        task_scenarios = dict(tasks.select("task_id", "scenario_id").iter_rows())
    # Rows come out in the table's order (action, demo, arm, step index) and are assembled from
    # arrays: per demonstration its fields once, per distinct Step object (a fix shares its
    # parent's unchanged steps) its fields once, then gathered by index. No per-row lists.
    order = sorted(final, key=lambda i: (meta[i]["action_id"] is not None, meta[i]["action_id"] or "", i))
    arm_order = sorted(Arm, key=lambda a: a.value)  # the table sorts arms by name
    code_of: dict[int, int] = {}
    distinct: list[Step] = []
    codes, counts, arm_runs = [], np.zeros(len(order), dtype=np.int64), []
    # A demonstration is validated by building it (`DemonstrationFold.build`), once per shape:
    # what the validation reads is its steps' ids, arms and frames (the poses, grippers and
    # joints are checked when a step is made), so a fix that only moved its parent's steps has
    # the shape of a demonstration built already (46,500 fixes of 3 seeds at 3,100 workers).
    shapes: set[tuple] = set()
    for k, demo_id in enumerate(order):
        fold = final.pop(demo_id)  # dropped after its rows are taken
        shape = tuple((arm, tuple((st.id, st.arm, st.frame) for st in v))
                      for arm, v in fold.steps.items() if v)
        if shape not in shapes:
            fold.build()  # validated (raises for a demonstration the domain refuses)
            shapes.add(shape)
        n_k = 0
        for arm in arm_order:
            steps = fold.steps.get(arm, ())
            if not steps:
                continue
            arm_runs.append(len(steps))
            n_k += len(steps)
            for st in steps:
                c = code_of.get(id(st))
                if c is None:
                    c = code_of[id(st)] = len(distinct)
                    distinct.append(st)  # (kept alive: ids stay unique)
                codes.append(c)
        counts[k] = n_k
    del final, shapes
    n = int(counts.sum())
    demo_k = pl.Series(np.repeat(np.arange(len(order), dtype=np.int32), counts))
    code_arr = np.asarray(codes, dtype=np.int32)
    step_k = pl.Series(code_arr)
    del codes
    runs = np.asarray(arm_runs, dtype=np.int64)
    step_index = np.arange(n, dtype=np.int64) - np.repeat(np.cumsum(runs) - runs, runs)
    # each distinct step's pose once (a fix shares its parent's unchanged steps), gathered
    pose = (np.stack([st.pose_array() for st in distinct]) if distinct else np.zeros((0, 7)))[code_arr]
    del code_arr
    per_demo = {
        "demo_id": order,
        **{c: [meta[i][c] for i in order] for c in ("action_id", "robot", "provider", "parent_demo_id")},
        "task_id": [meta[i]["task_id"] for i in order],
        "worker_id": [workers.get(meta[i]["task_id"]) for i in order],
        "task_scenario_id": [task_scenarios.get(meta[i]["task_id"]) for i in order],
        "study_id": [meta[i]["study_id"] for i in order],
    }
    kinds = [st.frame.kind.value for st in distinct]
    per_step = {
        "arm": [str(st.arm.value) for st in distinct],
        "step_id": [st.id for st in distinct],
        "frame": kinds,
        "frame_landmark_id": [
            st.frame.target if k == "landmark" else None for st, k in zip(distinct, kinds, strict=True)
        ],
        "frame_step_id": [
            st.frame.target if k == "step" else None for st, k in zip(distinct, kinds, strict=True)
        ],
        "gripper": [str(st.gripper.value) for st in distinct],
        "joint_angles": [None if st.joints is None else list(st.joints) for st in distinct],
    }
    del distinct, kinds
    columns: dict[str, pl.Series] = {}
    for c, t in DEMONSTRATION_COLUMNS.items():
        if c in per_demo:
            columns[c] = pl.Series(c, per_demo[c], dtype=t).gather(demo_k)
        elif c in per_step:
            columns[c] = pl.Series(c, per_step[c], dtype=t).gather(step_k)
        elif c == "step_index":
            columns[c] = pl.Series(c, step_index)
        elif c in POSE:
            columns[c] = pl.Series(c, pose[:, POSE.index(c)])
    del per_demo, per_step, pose, step_index
    frame = pl.DataFrame(list(columns.values()))
    del columns
    edited = _edited(events).with_columns(edited=pl.lit(True))
    flag = (
        frame.select("demo_id", "step_id")
        .join(edited, on=["demo_id", "step_id"], how="left", maintain_order="left")["edited"]
        .fill_null(False)
    )
    return frame.with_columns(flag).select(list(DEMONSTRATION_COLUMNS))


SCENARIO_COLUMNS = {
    "scenario_id": pl.String,
    "action_id": pl.String,
    "purpose": pl.String,
    "study_id": pl.String,
    "seed_demo_id": pl.String,
    "difficulty_recorded": pl.Int64,
    "sampler": pl.String,
    "seed": pl.Int64,
    "test_group": pl.String,
    "landmark_id": pl.String,
    "dim_x": pl.Float64,
    "dim_y": pl.Float64,
    "dim_z": pl.Float64,
    **{c: pl.Float64 for c in POSE},
}


def build_scenarios(sampled: pl.DataFrame) -> pl.DataFrame:
    """One row per (scenario, landmark) of every `ScenarioSampled`, with the scenario's fields.

    `test_group` is the scenario id up to its last "/" (the 2014 data's `test/gentest_N` folder);
    the position within the group is a difficulty stratum (see `assets.reachability`).
    """
    if sampled.height == 0:
        return pl.DataFrame(schema=SCENARIO_COLUMNS)
    flat = (
        sampled.select(
            "scenario_id",
            "action_id",
            "purpose",
            "study_id",
            "seed_demo_id",
            pl.col("difficulty").alias("difficulty_recorded"),
            "sampler",
            "seed",
            "landmarks",
        )
        .explode("landmarks")
        .unnest("landmarks")
        .with_columns(test_group=pl.col("scenario_id").str.replace(r"/[^/]*$", ""))
    )
    return flat.select([pl.col(c).cast(t) for c, t in SCENARIO_COLUMNS.items()]).sort(
        "action_id", "scenario_id", "landmark_id"
    )


def iter_demonstration_objects(
    demos: pl.DataFrame, landmarks: Mapping[str, Landmark] | None = None
) -> Iterator[tuple[str, Demonstration]]:
    """(demo id, domain `Demonstration`) of the `demonstrations` table, in demo id order (see
    `demonstration_objects`)."""
    landmarks = dict(landmarks or {})
    if demos.height == 0:
        return
    d = demos.sort("demo_id", "arm", "step_index")
    if "frame_step_id" not in d.columns:  # a table written before frames named their step
        d = d.with_columns(frame_step_id=pl.lit(None, dtype=pl.String))
    # `previous` (tables of older versions): the step before it on its arm, else the base
    d = d.with_columns(_prev=pl.col("step_id").shift(1).over("demo_id", "arm"))
    d = d.with_columns(
        _target=pl.when(pl.col("frame") == FrameKind.LANDMARK)
        .then(pl.col("frame_landmark_id"))
        .when(pl.col("frame") == FrameKind.STEP)
        .then(pl.col("frame_step_id"))
        .when(pl.col("frame") == FrameKind.PREVIOUS)
        .then(pl.col("_prev"))
        .otherwise(pl.lit(None, dtype=pl.String)),
    )
    d = d.with_columns(
        _kind=pl.when(pl.col("_target").is_null())
        .then(pl.lit("base"))
        .when(pl.col("frame") == FrameKind.LANDMARK)
        .then(pl.lit("landmark"))
        .otherwise(pl.lit("step"))
    )
    ids = d["demo_id"].to_list()
    step_ids, arms, grippers = d["step_id"].to_list(), d["arm"].to_list(), d["gripper"].to_list()
    kinds, targets = d["_kind"].to_list(), d["_target"].to_list()
    joints = d["joint_angles"].to_list() if "joint_angles" in d.columns else [None] * d.height
    poses = d.select(POSE).to_numpy()
    bounds = np.flatnonzero(np.r_[True, np.array(ids[1:], dtype=object) != np.array(ids[:-1], dtype=object)])
    ends = np.r_[bounds[1:], len(ids)]
    base = FrameRef.base()
    # Steps are frozen values: a fix's unchanged steps are its parent's, built once and shared
    # (Step validation is what costs, some 80 us a step).
    made: dict[tuple, Step] = {}
    for start, end in zip(bounds.tolist(), ends.tolist(), strict=True):
        steps = []
        lm_ids = set()
        for i in range(start, end):
            kind, target = kinds[i], targets[i]
            if kind == "landmark":
                frame = FrameRef.landmark(target)
                lm_ids.add(target)
            elif kind == "step":
                frame = FrameRef.step(target)
            else:
                frame = base
            joint = joints[i]
            q = None if joint is None else tuple(joint)
            key = (step_ids[i], arms[i], kind, target, grippers[i], poses[i].tobytes(), q)
            step = made.get(key)
            if step is None:
                step = made[key] = Step(step_ids[i], arms[i], poses[i], frame, grippers[i], q)
            steps.append(step)
        lms = tuple(
            landmarks.get(i) or Landmark(i, np.zeros(3), np.array([0, 0, 0, 0, 0, 0, 1.0]))
            for i in sorted(lm_ids)
        )
        yield ids[start], Demonstration(ids[start], steps, lms)


def demonstration_objects(
    demos: pl.DataFrame, landmarks: Mapping[str, Landmark] | None = None
) -> dict[str, Demonstration]:
    """Domain `Demonstration`s from the `demonstrations` table (for resolution and scoring), by
    demo id; `iter_demonstration_objects` yields them one at a time (bounded memory).

    Args:
        demos: rows of `build_demonstrations`.
        landmarks: landmark id -> Landmark of the recorded scene; a placeholder landmark (zero
            dims, identity pose) is used for referenced ids not given, which resolution in a
            scenario never reads (the scenario places every landmark).
    """
    return dict(iter_demonstration_objects(demos, landmarks))


RESOLVED_COLUMNS = {
    "action_id": pl.String,
    "demo_id": pl.String,
    "scenario_id": pl.String,
    "arm": pl.String,
    "step_index": pl.Int64,
    "step_id": pl.String,
    **{c: pl.Float64 for c in POSE},
}


def _seed_id(demos: pl.DataFrame, scenarios: pl.DataFrame) -> str | None:
    """The action's seed: the scenarios' `seed_demo_id` when recorded, else its local-user
    demonstration without a parent (the first by id)."""
    rec = scenarios.filter(pl.col("seed_demo_id").is_not_null())
    if rec.height:
        return rec["seed_demo_id"][0]
    cand = demos.filter((pl.col("provider") == Provider.LOCAL_USER) & pl.col("parent_demo_id").is_null())
    return cand["demo_id"].sort()[0] if cand.height else None


Pairs = Literal["matrix", "figures"]
BATCH_ROWS = 1_000_000  # resolved step rows per batch (the engine's working set follows it)


class _SeedShare:
    """Resolves a demonstration's steps in the action's scenarios, sharing the seed's work.

    A step whose frame is the base or a landmark resolves to a pose that depends only on its
    frame and its local pose: a fix's unmoved steps (most of them) are the seed's, and their
    resolved poses in any scenario are the seed's in that scenario. The seed is resolved once in
    every scenario (`pbd_model.action.resolve`); of another demonstration, a depth-0 step equal
    to one of the seed's (same frame, same local pose, bit for bit) is gathered from it, and each
    other step is composed from its landmark (`geometry.compose`, the product `resolve` takes,
    on the same normalised landmark poses), row for row the same numbers as resolving the whole
    demonstration. A demonstration with a step relative to another step (or one naming a
    landmark the scenarios lack) is resolved by `resolve` itself.
    """

    def __init__(self, seed: Demonstration | None, landmarks: Mapping[str, np.ndarray]) -> None:
        self.landmarks = landmarks
        self.normalised: dict[str, np.ndarray] = {}
        self.seed_abs: np.ndarray | None = None
        self.column: dict[tuple, int] = {}
        if seed is not None:
            seed_abs = resolve_demo(seed, dict(landmarks))
            self.seed_abs = seed_abs if seed_abs.ndim == 3 else None
            if self.seed_abs is not None:
                for j, step in enumerate(seed.all_steps):
                    self.column.setdefault(self._key(step), j)

    @staticmethod
    def _key(step: Step) -> tuple:
        return (step.frame.kind.value, step.frame.target, step.pose_array().tobytes())

    def _landmark(self, lid: str) -> np.ndarray:
        out = self.normalised.get(lid)
        if out is None:  # as `resolve` validates and normalises them
            out = self.normalised[lid] = as_pose_array(self.landmarks[lid], where=f"landmark_poses[{lid!r}]")
        return out

    def resolve(self, demo: Demonstration, idx: np.ndarray) -> np.ndarray:
        """(len(idx), n, 7): the demonstration's absolute poses in scenarios `idx`."""
        return self.resolve_shared(demo, idx)[0]

    def resolve_shared(self, demo: Demonstration, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the absolute poses of `resolve`, (n,) per step the seed's step column whose poses it
        took bit for bit, -1 for a step composed or resolved otherwise)."""
        flat = demo.all_steps
        depth0 = (FrameKind.BASE, FrameKind.LANDMARK)
        if (self.seed_abs is None or any(s.frame.kind not in depth0 for s in flat)
                or any(s.frame.kind is FrameKind.LANDMARK and s.frame.target not in self.landmarks
                       for s in flat)):
            out = resolve_demo(demo, {k: v[idx] for k, v in self.landmarks.items()})
            return out, np.full(len(flat), -1, dtype=np.int64)
        cols = [self.column.get(self._key(s)) for s in flat]
        out = np.empty((len(idx), len(flat), 7))
        shared = [j for j, c in enumerate(cols) if c is not None]
        if shared:
            take = np.array([cols[j] for j in shared], dtype=np.intp)
            out[:, shared] = self.seed_abs[np.ix_(idx, take)]
        base = [j for j, c in enumerate(cols) if c is None and flat[j].frame.kind is FrameKind.BASE]
        if base:
            out[:, base] = compose(identity(), np.stack([flat[j].pose_array() for j in base]))
        on_lm = [j for j, c in enumerate(cols) if c is None and flat[j].frame.kind is FrameKind.LANDMARK]
        if on_lm:
            frames = np.stack([self._landmark(str(flat[j].frame.target))[idx] for j in on_lm], axis=1)
            out[:, on_lm] = compose(frames, np.stack([flat[j].pose_array() for j in on_lm]))
        return out, np.array([-1 if c is None else c for c in cols], dtype=np.int64)


@dataclass(slots=True)
class ResolvedPart:
    """One demonstration's resolved steps in the scenarios `idx` (positions in `scenario_ids`
    of its `ResolvedAction`): `absolute` (len(idx), n, 7) base frame, per step its id, arm code
    (0 left, 1 right), index within its arm, and `seed_col`, the seed's step column whose poses
    it took bit for bit (-1: composed or resolved otherwise)."""

    demo_id: str
    step_ids: list[str]
    arms: np.ndarray
    index_in_arm: np.ndarray
    idx: np.ndarray
    absolute: np.ndarray
    seed_col: np.ndarray


@dataclass(slots=True)
class ResolvedAction:
    """What the parts of `resolved_parts` are relative to: the action's scenario ids (in the
    order `ResolvedPart.idx` indexes), the seed's id and its resolution in every scenario
    (`seed_abs` (S, n_seed, 7), None when no demonstration shares it), and the seed's steps
    (ids, arm codes, index within the arm) by column."""

    scenario_ids: list[str]
    seed_id: str | None
    seed_abs: np.ndarray | None
    seed_step_ids: list[str]
    seed_arms: np.ndarray
    seed_index_in_arm: np.ndarray


_ARM_CODE = {"left": 0, "right": 1}


def _arm_codes(flat: tuple[Step, ...]) -> tuple[np.ndarray, np.ndarray]:
    arms = np.array([_ARM_CODE[str(s.arm)] for s in flat], dtype=np.int32)
    index_in_arm = np.zeros(len(flat), dtype=np.int64)
    for arm in (0, 1):
        sel = arms == arm
        index_in_arm[sel] = np.arange(int(sel.sum()))
    return arms, index_in_arm


def resolved_parts(
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    action_id: str,
    *,
    pairs: Pairs = "matrix",
    batch_rows: int = BATCH_ROWS,
    demo_ids: Collection[str] | None = None,
) -> tuple[ResolvedAction | None, Iterator[list[ResolvedPart]]]:
    """The resolution of `resolved_batches` before it becomes rows: (the action's frame of
    reference, None when there is nothing to resolve; the batches as lists of `ResolvedPart`).
    The matrix (`assets.matrix`) works on these arrays; `resolved_batches` makes them rows."""
    d = demos.filter(pl.col("action_id") == action_id)
    sc = scenarios.filter(pl.col("action_id") == action_id)
    if d.height == 0 or sc.height == 0:
        return None, iter(())
    scenario_ids = sc["scenario_id"].unique(maintain_order=True).to_list()
    poses_by_landmark = {}
    for (lid,), part in sc.group_by(["landmark_id"], maintain_order=True):
        part = part.unique("scenario_id", keep="last")
        index = dict(zip(part["scenario_id"].to_list(), range(part.height), strict=True))
        missing = [s for s in scenario_ids if s not in index]
        if missing:
            raise ValidationError.from_problems(
                f"scenarios of {action_id!r}",
                [(f"landmark {lid!r}", missing[:5], "not placed in these scenarios")],
            )
        arr = part.select(POSE).to_numpy()
        poses_by_landmark[lid] = arr[[index[s] for s in scenario_ids]]
    n_s = len(scenario_ids)
    purpose = sc.unique("scenario_id", keep="first").select("scenario_id", "purpose")
    kinds = dict(purpose.iter_rows())
    test_idx = np.array([i for i, sid in enumerate(scenario_ids) if kinds.get(sid) == "test"], dtype=np.int64)
    if pairs == "figures":
        test_idx = np.zeros(0, dtype=np.int64)
    position = {sid: i for i, sid in enumerate(scenario_ids)}
    seed = _seed_id(d, sc)
    own = dict(d.select("demo_id", "task_scenario_id").unique("demo_id").iter_rows())
    mine_only = d
    if demo_ids is not None:
        mine_only = d.filter(pl.col("demo_id").is_in(pl.Series(list(demo_ids), dtype=pl.String).implode()))
    seed_rows = d.filter(pl.col("demo_id") == seed) if seed is not None else d.clear()  # no seed
    seed_demo = next((obj for _i, obj in iter_demonstration_objects(seed_rows)), None)
    share = _SeedShare(seed_demo, poses_by_landmark)
    seed_flat = seed_demo.all_steps if seed_demo is not None else ()
    seed_arms, seed_index = _arm_codes(seed_flat)
    frame = ResolvedAction(scenario_ids, seed, share.seed_abs, [s.id for s in seed_flat], seed_arms,
                           seed_index)

    def batches() -> Iterator[list[ResolvedPart]]:
        batch: list[ResolvedPart] = []
        rows = 0
        for demo_id, demo in iter_demonstration_objects(mine_only):
            # test scenarios for every demonstration ("matrix"); query scenarios for the seed
            # (difficulty) and, for a fix, the query scenario it was made in
            if demo_id == seed:
                idx = np.arange(n_s)
            else:
                mine = [position[own[demo_id]]] if own.get(demo_id) in position else []
                idx = np.sort(np.concatenate([test_idx, np.array(mine, dtype=np.int64)]))
            if len(idx) == 0:
                continue
            absolute, cols = share.resolve_shared(demo, idx)  # (S', n, 7)
            flat = demo.all_steps
            n, m = len(flat), len(idx)
            if absolute.ndim == 2:
                absolute = np.broadcast_to(absolute, (m, n, 7))
            arms, index_in_arm = _arm_codes(flat)
            batch.append(ResolvedPart(demo_id, [s.id for s in flat], arms, index_in_arm, idx, absolute, cols))
            rows += m * n
            if rows >= batch_rows:
                yield batch
                batch, rows = [], 0
        if batch:
            yield batch

    return frame, batches()


def resolved_batches(
    demos: pl.DataFrame,
    scenarios: pl.DataFrame,
    action_id: str,
    *,
    pairs: Pairs = "matrix",
    batch_rows: int = BATCH_ROWS,
    demo_ids: Collection[str] | None = None,
) -> Iterator[pl.DataFrame]:
    """The resolved steps of `action_id` in batches of whole demonstrations (each batch about
    `batch_rows` rows, at least one demonstration), `RESOLVED_COLUMNS`, base frame.

    Args:
        pairs: "matrix": every demonstration in every test scenario of the action, plus, in the
            query scenarios, the seed (their difficulty) and each fix in the query scenario it was
            made in (what `reachability` needs); "figures": the seed in every scenario and every
            other demonstration in its own query scenario only (what the recordings and figures
            show, the rows `step_reachability` keeps whole).
        batch_rows: rows per yielded batch (memory bound; the answer does not depend on it).
        demo_ids: only these demonstrations of the action (a task's share of the matrix,
            `assets.matrix`); the seed and the scenarios are still the action's. None: all.

    Raises:
        ValidationError: a scenario lacking a landmark a demonstration's steps reference.
    """
    frame, parts = resolved_parts(demos, scenarios, action_id, pairs=pairs, batch_rows=batch_rows,
                                  demo_ids=demo_ids)
    if frame is None:
        return
    scenario_series = pl.Series(frame.scenario_ids, dtype=pl.String)
    arm_series = pl.Series(["left", "right"], dtype=pl.String)
    for batch in parts:
        demo_names = pl.Series([b.demo_id for b in batch], dtype=pl.String)
        step_names = pl.Series([i for b in batch for i in b.step_ids], dtype=pl.String)
        demo_code, step_code, arm_code, index_code, scen_code, pose_parts = [], [], [], [], [], []
        step0 = 0
        for k, b in enumerate(batch):
            n, m = len(b.step_ids), len(b.idx)
            demo_code.append(np.full(m * n, k, dtype=np.int32))
            step_code.append(np.tile(np.arange(step0, step0 + n, dtype=np.int32), m))
            arm_code.append(np.tile(b.arms, m))
            index_code.append(np.tile(b.index_in_arm, m))
            scen_code.append(np.repeat(b.idx.astype(np.int32), n))
            pose_parts.append(b.absolute.reshape(-1, 7))
            step0 += n
        pose = np.concatenate(pose_parts)
        out = pl.DataFrame(
            {
                "action_id": pl.repeat(action_id, len(pose), dtype=pl.String, eager=True),
                "demo_id": demo_names.gather(pl.Series(np.concatenate(demo_code))),
                "scenario_id": scenario_series.gather(pl.Series(np.concatenate(scen_code))),
                "arm": arm_series.gather(pl.Series(np.concatenate(arm_code))),
                "step_index": np.concatenate(index_code),
                "step_id": step_names.gather(pl.Series(np.concatenate(step_code))),
                **{c: pose[:, k] for k, c in enumerate(POSE)},
            }
        )
        yield out.select([pl.col(c).cast(t) for c, t in RESOLVED_COLUMNS.items()])


def build_resolved_poses(
    demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str, *, pairs: Pairs = "matrix"
) -> pl.DataFrame:
    """Every batch of `resolved_batches` in one table (small studies and tests; the assets
    stream the batches)."""
    frames = list(resolved_batches(demos, scenarios, action_id, pairs=pairs))
    return pl.concat(frames) if frames else pl.DataFrame(schema=RESOLVED_COLUMNS)
