"""A tiny two-demonstration study as the asset graph's tables: a PR2 seed (3 right-arm steps,
two relative to a box), one crowd fix made in a query scenario where the box moved out of reach
(one edit: step 1 moved), a simulated execution and a physical one whose demo is unknown."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import polars as pl

POSE = ["x", "y", "z", "qx", "qy", "qz", "qw"]
T_BASE_BOX = np.array([0.75, -0.2, 0.75, 0, 0, 0, 1.0])
T_FAR_BOX = np.array([2.5, -0.2, 0.75, 0, 0, 0, 1.0])
DIMS = {"dim_x": 0.1, "dim_y": 0.12, "dim_z": 0.08}


def _seed_steps():
    from pbd_model.geometry import relative
    from robots.kinematics import fk, load_robot

    arm = load_robot("pr2").arm("right")
    q = np.zeros((3, 7))
    q[:, 3] = [-0.6, -0.8, -1.0]
    q[:, 5] = -0.5
    poses = fk(arm, q)
    return [
        ("s1", "landmark", "thing0", relative(T_BASE_BOX, poses[0]), "open"),
        ("s2", "landmark", "thing0", relative(T_BASE_BOX, poses[1]), "closed"),
        ("s3", "base", None, poses[2], "closed"),
    ], poses


def study_tables():
    """(demonstrations, scenarios, events by view) as the projections would give them."""
    steps, poses_base = _seed_steps()
    moved_local = __import__("pbd_model.geometry", fromlist=["relative"]).relative(T_FAR_BOX, poses_base[0])
    rows = []
    for demo_id, provider, parent, task, worker in (
        ("seed-1", "local_user", None, None, None),
        ("fix-1", "crowd_worker", "seed-1", "task-1", "w7"),
    ):
        for k, (sid, frame, lm, pose, grip) in enumerate(steps):
            if demo_id == "fix-1" and sid == "s1":
                pose = moved_local
            rows.append(
                {
                    "demo_id": demo_id,
                    "action_id": "action-1",
                    "robot": "pr2",
                    "provider": provider,
                    "parent_demo_id": parent,
                    "task_id": task,
                    "worker_id": worker,
                    "study_id": "s",
                    "arm": "right",
                    "step_index": k,
                    "step_id": sid,
                    "frame": frame,
                    "frame_landmark_id": lm,
                    **dict(zip(POSE, pose, strict=True)),
                    "gripper": grip,
                    "edited": demo_id == "fix-1" and k == 0,
                }
            )
    demos = pl.DataFrame(rows)
    scenarios = pl.DataFrame(
        [
            {
                "scenario_id": "query-1",
                "action_id": "action-1",
                "purpose": "query",
                "landmark_id": "thing0",
                **DIMS,
                **dict(zip(POSE, T_FAR_BOX, strict=True)),
            },
        ]
    )
    t0 = datetime(2014, 2, 28, 13, 46, 6, tzinfo=UTC)
    lm_struct = [{"landmark_id": "thing0", **DIMS, **dict(zip(POSE, T_BASE_BOX, strict=True))}]
    events = {
        "demonstration_started": pl.DataFrame(
            {"demo_id": ["seed-1", "fix-1"], "scene_id": ["scene-1", None]}
        ),
        "landmarks_observed": pl.DataFrame({"scene_id": ["scene-1"], "landmarks": [lm_struct]}),
        "task_assigned": pl.DataFrame({"task_id": ["task-1"], "scenario_id": ["query-1"]}),
        "task_opened": pl.DataFrame({"task_id": ["task-1"], "occurred_at": [t0]}),
        "fix_submitted": pl.DataFrame({"demo_id": ["fix-1"], "confidence": [80.0]}),
        "step_moved": pl.DataFrame(
            [
                {
                    "seq": 10,
                    "demo_id": "fix-1",
                    "step_id": "s1",
                    "occurred_at": t0 + timedelta(seconds=42),
                    **dict(zip(POSE, moved_local, strict=True)),
                }
            ]
        ),
        "execution_finished": pl.DataFrame(
            [
                {
                    "execution_id": "exec-1",
                    "demo_id": "fix-1",
                    "scenario_id": "query-1",
                    "outcome": "success",
                    "score": "s_o",
                    "rank": 1,
                    "failure_reason": None,
                    "source": "simulated",
                },
                {
                    "execution_id": "exec-2",
                    "demo_id": None,
                    "scenario_id": None,
                    "outcome": "failure",
                    "score": "s_d",
                    "rank": 2,
                    "failure_reason": "grip too weak",
                    "source": "physical",
                },
            ]
        ),
    }
    return demos, scenarios, events
