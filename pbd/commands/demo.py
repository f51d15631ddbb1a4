"""`pbd demo`: the main job, end to end.

Stage 1 runs in memory: it records a small pick-and-place seed (one box on the table, a bin at the
robot's right), matches the box in a new scene where it has moved and turned, adapts the action
the PbD+A way (copy it, group the copied grasp, move that group) and prints the resolved poses of
every stage. Stage 2 is the study: it imports the 2014 crowd study when its folder is there
(`$CROWD_PBD_2014`, default `../shared/datasets/crowd-pbd-2014`), otherwise writes a SIMULATED
crowd + PbD+A study (labelled simulated everywhere), materializes the whole asset graph into the
data directory and prints where the report, the SQL views and the Dagster UI are, with the key
figures (`pbd.commands.materialize.run_analyses`). Each stage is one function.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

from pbd.commands._options import add_data_option, add_dataset_option

if TYPE_CHECKING:  # imported where used: `pbd --help` imports no numpy, scipy or domain
    from pbd_model.action import Action, Demonstration, Scenario
    from pbd_model.adaptation import Edit

__all__ = ["DemoRun", "adapt", "build_seed", "new_scene", "register", "render_poses", "run"]

_DOWN = (0.0, math.pi / 2, 0.0)  # [rad] roll, pitch, yaw of a gripper pointing down
_BOX_DIMS = (0.075, 0.065, 0.07)  # [m] the adaptation paper's boxes
_RIGHT = -1.0  # the robot's right is base -y


@dataclass(frozen=True, slots=True)
class DemoRun:
    """Everything the demo computed, for tests and for later stages."""

    action: Action
    recorded: Scenario
    moved: Scenario
    adapted: Demonstration
    edits: tuple[Edit, ...]


def build_seed() -> Action:
    """A seed demonstration recorded at absolute gripper poses; frames are chosen automatically
    (the box within 0.40 m, else the base)."""
    from pbd_model.action import Action, Demonstration, Gripper, record_step
    from pbd_model.geometry import from_xyz_rpy
    from pbd_model.landmarks import Landmark

    box = Landmark("box", _BOX_DIMS, from_xyz_rpy([0.60, 0.10, 0.75, 0.0, 0.0, 0.0]))
    saved = [  # (id, x, y, z [m] in base, gripper after the pose)
        ("s1", 0.60, 0.10, 0.85, Gripper.OPEN),  # above the box
        ("s2", 0.60, 0.10, 0.77, Gripper.CLOSED),  # around the box, grasp
        ("s3", 0.60, 0.10, 0.90, Gripper.CLOSED),  # lift
        ("s4", 0.30, -0.60, 1.00, Gripper.CLOSED),  # above the bin (far from the box: base frame)
        ("s5", 0.30, -0.60, 1.00, Gripper.OPEN),  # release
    ]
    steps = [
        record_step(sid, "right", from_xyz_rpy([x, y, z, *_DOWN]), gripper, [box])
        for sid, x, y, z, gripper in saved
    ]
    return Action("pick-and-place", (Demonstration("seed", steps, (box,)),))


def new_scene(seed: Demonstration) -> Scenario:
    """The box observed again, 15 cm to the right and turned 90 degrees (the detector reports
    its length and width swapped), next to a bin; matched by the seed's own threshold."""
    from pbd_model.geometry import from_xyz_rpy
    from pbd_model.landmarks import Landmark

    observed = [
        Landmark("object-1", (0.47, 0.32, 0.20), from_xyz_rpy([0.30, -0.60, 0.55, 0.0, 0.0, 0.0])),
        Landmark("object-2", (0.066, 0.074, 0.07),
                 from_xyz_rpy([0.62, -0.05, 0.75, 0.0, 0.0, math.pi / 2])),
    ]
    return seed.match_scene(observed, "moved-box")


def adapt(seed: Demonstration, scene: Scenario) -> tuple[Demonstration, tuple[Edit, ...]]:
    """PbD+A as in the adaptation paper's scenario 1: copy every pose, make the copied grasp poses
    relative to their predecessors (a group), move the group's first pose 10 cm to the right
    (where a second box stands): three gestures, four edits, no demonstration."""
    from pbd_model.action import FrameRef
    from pbd_model.adaptation import ChangeFrame, Duplicate, MoveGroup, apply_edits

    edits: tuple[Edit, ...] = (
        Duplicate(("s1", "s2", "s3", "s4", "s5"), ("c1", "c2", "c3", "c4", "c5"), "copy"),
        ChangeFrame("c2", FrameRef.step("c1"), "group", scene),
        ChangeFrame("c3", FrameRef.step("c2"), "group", scene),
        MoveGroup(("c1",), 0.0, _RIGHT * 0.10, 0.0, 0.0, 0.0, 0.0, "move", scene),
    )
    return apply_edits(seed, edits), edits


def render_poses(title: str, demo: Demonstration, scene: Scenario, out: TextIO) -> None:
    """A table of every step: frame, gripper, absolute x, y, z [m] and roll, pitch, yaw [deg]."""
    import numpy as np

    from pbd_model.action import resolve
    from pbd_model.geometry import to_xyz_rpy

    absolute = to_xyz_rpy(resolve(demo, scene))
    print(f"\n{title} (scenario {scene.id!r}, poses in the base frame)", file=out)
    print(f"  {'step':<5} {'arm':<6} {'frame':<13} {'gripper':<7} {'x':>7} {'y':>7} {'z':>7}   "
          f"{'roll':>6} {'pitch':>6} {'yaw':>6}", file=out)
    print(f"  {'':<5} {'':<6} {'':<13} {'':<7} {'[m]':>7} {'[m]':>7} {'[m]':>7}   "
          f"{'[deg]':>6} {'[deg]':>6} {'[deg]':>6}", file=out)
    for step, row in zip(demo.all_steps, absolute, strict=True):
        x, y, z = np.round(row[:3], 3) + 0.0  # + 0.0 prints -0.0 as 0.0
        r, p, yw = np.round(np.degrees(row[3:]), 1) + 0.0
        print(f"  {step.id:<5} {step.arm.value:<6} {step.frame.label:<13} {step.gripper.value:<7} "
              f"{x:7.3f} {y:7.3f} {z:7.3f}   {r:6.1f} {p:6.1f} {yw:6.1f}", file=out)


def run(out: TextIO = sys.stdout) -> DemoRun:
    """Run every stage and print what each produced."""
    from pbd_model.adaptation import count_gestures

    print("crowd-pbd demo: a hand-built pick-and-place action, in memory (no study data, no files)",
          file=out)
    action = build_seed()
    seed = action.seed
    recorded = seed.recorded_scenario()
    render_poses(f"1. seed {seed.id!r} of action {action.id!r} as recorded", seed, recorded, out)

    moved = new_scene(seed)
    box = moved.landmark_poses["box"].as_array()
    print(f"\n2. new scene: 'box' matched to an object at x={box[0]:.3f} y={box[1]:.3f} m "
          f"(L1 of dims < {seed.match_threshold_l1_m:g} m, length and width compared as a footprint)",
          file=out)
    render_poses("   the seed resolved in the new scene: poses on the box follow it", seed, moved, out)

    adapted, edits = adapt(seed, moved)
    print(f"\n3. adaptation: {len(edits)} edits in {count_gestures(edits)} gestures (MOD), 0 DEMO:",
          file=out)
    for e in edits:
        print(f"   - {e.kind.value:<12} gesture {e.gesture_id!r}", file=out)
    render_poses("   the adapted demonstration", adapted, moved, out)
    print("\ndone: every pose above was resolved from step frames and landmark poses", file=out)
    return DemoRun(action, recorded, moved, adapted, edits)


def _main(args: argparse.Namespace) -> int:
    run(sys.stdout)
    if args.skip_study:
        return 0
    from pbd.commands.materialize import run_analyses

    print("\nthe study: import (or simulate), then materialize every analysis", flush=True)
    return run_analyses(args.data, dataset=args.dataset_2014)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the main job end to end: a small adapted action, then the study and its analyses",
        description="Example: pbd demo --data data   (prints the resolved poses of a small adapted "
        "action, imports the 2014 study or simulates one, materializes the analyses, and prints "
        "where the report, SQL views and Dagster UI are)",
    )
    add_data_option(parser)
    add_dataset_option(parser)
    parser.add_argument(
        "--skip-study", action="store_true", help="run only the in-memory stage (writes no file)"
    )
    parser.set_defaults(func=_main)
