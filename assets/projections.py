"""Projection tables the rest of the graph reads: `demonstrations` (every demonstration's final
steps after its edits), `scenarios` (every sampled scenario's landmark poses) and, per action,
`resolved_poses` (every step of every demonstration in every scenario, in the base frame).

Folding rule for `demonstrations` (DESIGN.md's event log): a demonstration's steps are its own
`StepRecorded` events; a demonstration with none that names a `parent_demo_id` (a crowd fix or
an adaptation) starts from its parent's final steps. Its edit events then apply in `seq` order:
`StepMoved` sets the pose, `StepFrameChanged` the frame and pose, `StepDuplicated` inserts a copy
(new id, same frame, pose and gripper) after the source (or `after_step_id`), `StepDeleted`
removes the step, `StepsReordered` sets an arm's order. The fold is a loop over events per
demonstration (some ten thousand events in the 2014 study), never over poses.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import polars as pl

from pbd_model.action import Demonstration, FrameRef, Step
from pbd_model.action import resolve as resolve_demo
from pbd_model.errors import ValidationError
from pbd_model.landmarks import Landmark

__all__ = [
    "DEMONSTRATION_COLUMNS",
    "build_demonstrations",
    "build_resolved_poses",
    "build_scenarios",
    "demonstration_objects",
]

POSE = ["x", "y", "z", "qx", "qy", "qz", "qw"]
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
    **{c: pl.Float64 for c in POSE},
    "gripper": pl.String,
    "edited": pl.Boolean,
}


def _rows(frame: pl.DataFrame) -> list[dict]:
    return frame.sort("seq").to_dicts() if frame.height else []


def build_demonstrations(events: Mapping[str, pl.DataFrame]) -> pl.DataFrame:
    """One row per step of each demonstration's final state.

    Args:
        events: view name -> that event type's rows (`demonstration_started`, `step_recorded`,
            `step_moved`, `step_frame_changed`, `step_duplicated`, `step_deleted`,
            `steps_reordered`, `task_assigned`); missing views count as empty.

    Raises:
        ValidationError: an edit or parent naming an unknown step or demonstration (all listed).
    """
    get = lambda v: events.get(v, pl.DataFrame())  # noqa: E731
    started = _rows(get("demonstration_started"))
    if not started:
        return pl.DataFrame(schema=DEMONSTRATION_COLUMNS)
    workers, task_scenarios = {}, {}
    if get("task_assigned").height:
        workers = dict(get("task_assigned").select("task_id", "worker_id").iter_rows())
        task_scenarios = dict(get("task_assigned").select("task_id", "scenario_id").iter_rows())
    steps: dict[str, list[dict]] = {s["demo_id"]: [] for s in started}
    edited: dict[str, set[str]] = {s["demo_id"]: set() for s in started}
    for r in _rows(get("step_recorded")):
        steps.setdefault(r["demo_id"], []).append(
            {k: r[k] for k in ["step_id", "arm", "frame", "frame_landmark_id", *POSE, "gripper"]}
        )
    edits: dict[str, list[tuple[int, str, dict]]] = {}
    for view in ("step_moved", "step_frame_changed", "step_duplicated", "step_deleted", "steps_reordered"):
        for r in _rows(get(view)):
            edits.setdefault(r["demo_id"], []).append((r["seq"], view, r))
    problems: list[tuple[str, object, str]] = []
    meta = {s["demo_id"]: s for s in started}
    final: dict[str, list[dict]] = {}

    def fold(demo_id: str, trail: tuple[str, ...] = ()) -> list[dict]:
        if demo_id in final:
            return final[demo_id]
        base = [dict(s) for s in steps.get(demo_id, [])]
        parent = meta.get(demo_id, {}).get("parent_demo_id")
        if not base and parent:
            if parent not in meta or parent in trail:
                problems.append((f"{demo_id}.parent_demo_id", parent, "unknown demonstration or a cycle"))
            else:
                base = [dict(s) for s in fold(parent, (*trail, demo_id))]
        for _seq, view, r in sorted(edits.get(demo_id, []), key=lambda e: e[0]):
            ids = [s["step_id"] for s in base]
            target = r.get("step_id")
            if view != "steps_reordered" and target not in ids:
                problems.append((f"{view}(demo_id={demo_id!r}).step_id", target, "not a step of the demo"))
                continue
            i = ids.index(target) if target in ids else -1
            edited[demo_id].add(target or "")
            if view == "step_moved":
                base[i].update({k: r[k] for k in POSE})
            elif view == "step_frame_changed":
                base[i].update({k: r[k] for k in ["frame", "frame_landmark_id", *POSE]})
            elif view == "step_deleted":
                base.pop(i)
            elif view == "step_duplicated":
                copy = dict(base[i], step_id=r["new_step_id"])
                after = r.get("after_step_id") or target
                j = ids.index(after) if after in ids else i
                base.insert(j + 1, copy)
                edited[demo_id].add(r["new_step_id"])
            else:  # steps_reordered: every step of one arm in its new order
                arm, order = r["arm"], list(r["step_ids"])
                arm_steps = {s["step_id"]: s for s in base if s["arm"] == arm}
                if sorted(order) != sorted(arm_steps):
                    problems.append(
                        (
                            f"steps_reordered(demo_id={demo_id!r}).step_ids",
                            order,
                            "must list every step of the arm",
                        )
                    )
                    continue
                it = iter(order)
                base = [arm_steps[next(it)] if s["arm"] == arm else s for s in base]
        final[demo_id] = base
        return base

    rows = []
    for demo_id, m in meta.items():
        per_arm: dict[str, int] = {}
        for s in fold(demo_id):
            k = per_arm.get(s["arm"], 0)
            per_arm[s["arm"]] = k + 1
            rows.append(
                {
                    "demo_id": demo_id,
                    "action_id": m["action_id"],
                    "robot": m["robot"],
                    "provider": m["provider"],
                    "parent_demo_id": m.get("parent_demo_id"),
                    "task_id": m.get("task_id"),
                    "worker_id": workers.get(m.get("task_id")),
                    "task_scenario_id": task_scenarios.get(m.get("task_id")),
                    "study_id": m.get("study_id"),
                    "step_index": k,
                    **s,
                    "edited": s["step_id"] in edited[demo_id],
                }
            )
    if problems:
        raise ValidationError.from_problems("demonstrations projection", problems)
    return pl.DataFrame(rows, schema=DEMONSTRATION_COLUMNS).sort("action_id", "demo_id", "arm", "step_index")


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


def demonstration_objects(
    demos: pl.DataFrame, landmarks: Mapping[str, Landmark] | None = None
) -> dict[str, Demonstration]:
    """Domain `Demonstration`s from the `demonstrations` table (for resolution and scoring).

    Args:
        demos: rows of `build_demonstrations`.
        landmarks: landmark id -> Landmark of the recorded scene; a placeholder landmark (zero
            dims, identity pose) is used for referenced ids not given, which resolution in a
            scenario never reads (the scenario places every landmark).
    """
    out = {}
    landmarks = dict(landmarks or {})
    for (demo_id,), part in demos.sort("arm", "step_index").group_by(["demo_id"], maintain_order=True):
        steps = []
        for r in part.iter_rows(named=True):
            if r["frame"] == "landmark":
                frame = FrameRef.landmark(r["frame_landmark_id"])
            elif r["frame"] == "previous":
                prev = part.filter(
                    (pl.col("arm") == r["arm"]) & (pl.col("step_index") == r["step_index"] - 1)
                )
                frame = FrameRef.step(prev["step_id"][0]) if prev.height else FrameRef.base()
            else:
                frame = FrameRef.base()
            steps.append(Step(r["step_id"], r["arm"], np.array([r[c] for c in POSE]), frame, r["gripper"]))
        ids = sorted({r for r in part["frame_landmark_id"].drop_nulls().to_list()})
        lms = tuple(
            landmarks.get(i) or Landmark(i, np.zeros(3), np.array([0, 0, 0, 0, 0, 0, 1.0])) for i in ids
        )
        out[demo_id] = Demonstration(demo_id, steps, lms)
    return out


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
    cand = demos.filter((pl.col("provider") == "local_user") & pl.col("parent_demo_id").is_null())
    return cand["demo_id"].sort()[0] if cand.height else None


def build_resolved_poses(demos: pl.DataFrame, scenarios: pl.DataFrame, action_id: str) -> pl.DataFrame:
    """Every step of every demonstration of `action_id` resolved with `pbd_model.action.resolve`
    (vectorized over scenarios) in every test scenario of the action; in the query scenarios,
    only the seed (their difficulty) and each fix in the query scenario it was made in.

    Raises:
        ValidationError: a scenario lacking a landmark a demonstration's steps reference.
    """
    d = demos.filter(pl.col("action_id") == action_id)
    sc = scenarios.filter(pl.col("action_id") == action_id)
    if d.height == 0 or sc.height == 0:
        return pl.DataFrame(schema=RESOLVED_COLUMNS)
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
    names = {"demo_id": [], "arm": [], "step_id": []}
    codes = {"demo_id": [], "arm": [], "step_id": []}
    scen_code, index_code, poses = [], [], []
    arm_names = {"left": 0, "right": 1}
    names["arm"] = ["left", "right"]
    purpose = sc.unique("scenario_id", keep="first").select("scenario_id", "purpose")
    kinds = dict(purpose.iter_rows())
    test_idx = np.array([i for i, sid in enumerate(scenario_ids) if kinds.get(sid) == "test"], dtype=np.int64)
    position = {sid: i for i, sid in enumerate(scenario_ids)}
    seed = _seed_id(d, sc)
    own = dict(d.select("demo_id", "task_scenario_id").unique("demo_id").iter_rows())
    for demo_id, demo in demonstration_objects(d).items():
        # test scenarios for every demonstration; query scenarios for the seed (difficulty) and,
        # for a fix, the query scenario it was made in
        if demo_id == seed:
            idx = np.arange(n_s)
        else:
            mine = [position[own[demo_id]]] if own.get(demo_id) in position else []
            idx = np.sort(np.concatenate([test_idx, np.array(mine, dtype=np.int64)]))
        absolute = resolve_demo(demo, {k: v[idx] for k, v in poses_by_landmark.items()})  # (S', n, 7)
        flat = demo.all_steps
        n = len(flat)
        m = len(idx)
        if absolute.ndim == 2:
            absolute = np.broadcast_to(absolute, (m, n, 7))
        arms = np.array([arm_names[str(s.arm)] for s in flat], dtype=np.int32)
        index_in_arm = np.zeros(n, dtype=np.int64)
        for arm in (0, 1):
            sel = arms == arm
            index_in_arm[sel] = np.arange(int(sel.sum()))
        step0 = len(names["step_id"])
        names["step_id"].extend(s.id for s in flat)
        names["demo_id"].append(demo_id)
        codes["demo_id"].append(np.full(m * n, len(names["demo_id"]) - 1, dtype=np.int32))
        codes["arm"].append(np.tile(arms, m))
        codes["step_id"].append(np.tile(np.arange(step0, step0 + n, dtype=np.int32), m))
        index_code.append(np.tile(index_in_arm, m))
        scen_code.append(np.repeat(idx.astype(np.int32), n))
        poses.append(absolute.reshape(-1, 7))
    pose = np.concatenate(poses)

    def gather(values: list[str], idx: list[np.ndarray]) -> pl.Series:
        return pl.Series(values, dtype=pl.String).gather(pl.Series(np.concatenate(idx)))

    frame = pl.DataFrame(
        {
            "action_id": pl.repeat(action_id, len(pose), dtype=pl.String, eager=True),
            "demo_id": gather(names["demo_id"], codes["demo_id"]),
            "scenario_id": gather(scenario_ids, scen_code),
            "arm": gather(names["arm"], codes["arm"]),
            "step_index": np.concatenate(index_code),
            "step_id": gather(names["step_id"], codes["step_id"]),
            **{c: pose[:, k] for k, c in enumerate(POSE)},
        }
    )
    return frame.select([pl.col(c).cast(t) for c, t in RESOLVED_COLUMNS.items()])
