"""`pbd robots [--json]`: each robot and arm with its frames, joints, limits and torso value."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used: `pbd --help` loads no kinematics
    from robots.kinematics import ArmChain

__all__ = ["describe_arms", "register"]


def _arm_record(arm: ArmChain) -> dict:
    joints = []
    for name, lo, hi, cont, kind in zip(arm.joint_names, arm.lower, arm.upper, arm.continuous,
                                        arm.kinds, strict=True):
        joints.append({
            "name": name,
            "type": "continuous" if cont else ("prismatic" if kind[0] == "p" else "revolute"),
            "lower": None if cont else float(lo),
            "upper": None if cont else float(hi),
            "unit": "m" if kind[0] == "p" else "rad",
        })
    return {
        "robot": arm.robot,
        "arm": arm.name,
        "base_frame": arm.base_frame,
        "ee_frame": arm.ee_frame,
        "dof": arm.dof,
        "torso_m": arm.torso,
        "torso": "fixed" if arm.torso is not None else "joint 0 (variable)",
        "urdf": arm.urdf,
        "joints": joints,
    }


def describe_arms() -> list[dict]:
    """One record per (robot, arm): frames, joint names, limits, the torso value used."""
    from robots import ROBOT_NAMES, load_robot

    return [_arm_record(arm) for name in ROBOT_NAMES for arm in load_robot(name).arms.values()]


def _run(args: argparse.Namespace) -> int:
    records = describe_arms()
    if args.json:
        print(json.dumps(records, indent=2))
        return 0
    for r in records:
        torso = f"torso {r['torso_m']:.6f} m (fixed)" if r["torso_m"] is not None else \
            "torso: joint 0 (variable)"
        print(f"{r['robot']} {r['arm']}: {r['base_frame']} -> {r['ee_frame']}, "
              f"{r['dof']} joints, {torso}")
        for j in r["joints"]:
            rng = "continuous" if j["lower"] is None else \
                f"[{j['lower']:+.4f}, {j['upper']:+.4f}] {j['unit']}"
            print(f"    {j['name']:<24} {j['type']:<10} {rng}")
        print(f"    model: {r['urdf']}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "robots",
        help="list the robots and arms: frames, joints, limits, torso value",
        description="Example: pbd robots --json",
    )
    p.add_argument("--json", action="store_true", help="print one JSON array instead of text")
    p.set_defaults(func=_run)
