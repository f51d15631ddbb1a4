"""Factories and hypothesis strategies for landmarks, steps and demonstrations (domain tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from pbd_model.action import Arm, Demonstration, FrameKind, FrameRef, Gripper, Scenario, Step
from pbd_model.geometry import from_xyz_rpy
from pbd_model.landmarks import Landmark

from .conftest import poses

BOX_DIMS = (0.075, 0.065, 0.07)  # [m] the adaptation paper's boxes


def pose(x=0.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0) -> np.ndarray:
    return from_xyz_rpy([x, y, z, roll, pitch, yaw])


def make_landmark(lid="box", dims=BOX_DIMS, **xyz_rpy) -> Landmark:
    defaults = {"x": 0.6, "y": 0.0, "z": 0.75}
    defaults.update(xyz_rpy)
    return Landmark(lid, dims, pose(**defaults))


def make_step(sid="s1", arm="right", frame=None, gripper="open", **xyz_rpy) -> Step:
    return Step(sid, arm, pose(**xyz_rpy), frame or FrameRef.base(), gripper)


def pick_and_place(demo_id="d0", box=None) -> Demonstration:
    """The adaptation paper's source action of scenario 1: 4 poses on the box, 2 above the bin."""
    box = box or make_landmark()
    down = {"pitch": np.pi / 2}
    steps = [
        make_step("s1", frame=FrameRef.landmark(box.id), z=0.10, gripper="closed", **down),
        make_step("s2", frame=FrameRef.landmark(box.id), z=0.10, **down),
        make_step("s3", frame=FrameRef.landmark(box.id), z=0.02, **down),
        make_step("s4", frame=FrameRef.landmark(box.id), z=0.02, gripper="closed", **down),
        make_step("s5", x=0.3, y=-0.6, z=1.0, gripper="closed", **down),
        make_step("s6", x=0.3, y=-0.6, z=1.0, **down),
    ]
    return Demonstration(demo_id, steps, (box,))


# --------------------------------------------------------------------------- hypothesis


@st.composite
def demonstrations(draw, max_landmarks: int = 3, max_steps_per_arm: int = 6) -> Demonstration:
    """Random valid demonstrations: frames mix base, landmarks and (acyclic) step references,
    forward references included (a step may be relative to a later step)."""
    n_lm = draw(st.integers(0, max_landmarks))
    landmarks = tuple(
        Landmark(f"lm{k}", draw(st.tuples(*[st.floats(0.01, 0.5)] * 3)), draw(poses(1.0)))
        for k in range(n_lm)
    )
    steps: list[Step] = []
    arms = draw(st.sampled_from([(Arm.RIGHT,), (Arm.LEFT,), (Arm.RIGHT, Arm.LEFT)]))
    for arm in arms:
        n = draw(st.integers(1, max_steps_per_arm))
        ids = [f"{arm.value[0]}{k}" for k in range(n)]
        # A random "resolution order": a step may only reference steps earlier in it (acyclic),
        # which are not necessarily earlier in execution order.
        rank = draw(st.permutations(range(n)))
        for k, sid in enumerate(ids):
            earlier = [ids[j] for j in range(n) if rank[j] < rank[k]]
            choices = ["base"] + (["landmark"] if landmarks else []) + (["step"] if earlier else [])
            kind = draw(st.sampled_from(choices))
            if kind == "base":
                frame = FrameRef.base()
            elif kind == "landmark":
                frame = FrameRef.landmark(draw(st.sampled_from([lm.id for lm in landmarks])))
            else:
                frame = FrameRef.step(draw(st.sampled_from(earlier)))
            gripper = draw(st.sampled_from(list(Gripper)))
            steps.append(Step(sid, arm, draw(poses(0.5)), frame, gripper))
    return Demonstration("hyp", steps, landmarks)


@st.composite
def scenarios_for(draw, demo: Demonstration, n: int | None = None):
    """Landmark id -> (S, 7) poses for every landmark of `demo` (S drawn in 1..4 unless given)."""
    s = n if n is not None else draw(st.integers(1, 4))
    return {lm.id: np.stack([draw(poses(1.0)) for _ in range(s)]) for lm in demo.landmarks}


def root_of(demo: Demonstration, step_id: str) -> FrameRef:
    """The non-step frame at the end of a step's chain (reference implementation for tests)."""
    s = demo.step(step_id)
    while s.frame.kind is FrameKind.STEP:
        s = demo.step(s.frame.target)
    return s.frame


def scenario_of(landmark_poses: dict, k: int = 0, sid: str = "sc") -> Scenario:
    return Scenario(sid, {lid: arr[k] for lid, arr in landmark_poses.items()})
