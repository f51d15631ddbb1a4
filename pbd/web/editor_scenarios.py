"""The adaptation paper's four scenarios as editor scripts (API tests, browser test, benchmark).

Each `Script` opens a source demonstration of the simulated PbD+A study (`pbda-sim`, written by
`pbd.web.testing.editor_app`) in the target scene and performs the target action's operations
the way the paper's section V-D lists them:

- PbD+A (`system="pbda"`), MOD gestures only:
  1. duplicate the six poses, group the first four copies (each relative to the one before it),
     move the first copy 10 cm to the right; again with 20 cm (6 MOD);
  2. make the close pose relative to the grasp pose, lower the grasp pose by 2.5 cm (2 MOD);
  3. group the first box's three place poses, move the three boxes' place poses 5 cm back (2 MOD);
  4. reorder: the rightmost box's six poses first (1 MOD).
- Baseline (`system="baseline"`), DEMO gestures only: every step recorded at the pose the
  scripted user of `pbd_model.pbda_study` records it (scenario 1 builds on its source; the others
  start from scratch): 12, 6, 21, 12 DEMO.

An op is a dict of the contract's operation fields with `rows` (0-based rows of the list view at
that moment) in place of step ids; `to_body(op, editor)` turns it into the POST body fields.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from pbd_model.pbda_study import TABLE_I, DemoGesture, program_scenario

__all__ = ["EXPECTED", "SCENARIOS", "STUDY", "Script", "script", "to_body"]

STUDY: Final = "pbda-sim"
_SIX = list(range(6))


@dataclass(frozen=True)
class Script:
    scenario: int
    system: str
    source_demo_id: str | None
    scene_id: str
    action_id: str
    provider: str
    ops: tuple[dict[str, Any], ...]

    def demo_id(self, user: str = "alice", trial: int = 1, prefix: str = "editor") -> str:
        """A demo id whose tail `adaptation_effort` parses into Table I's grouping."""
        return f"{prefix}/s{self.scenario}/target/{self.system}/{user}/t{trial}"


def _pbda_ops(n: int) -> tuple[dict[str, Any], ...]:
    if n == 1:
        return (
            {"op": "duplicate", "rows": _SIX},
            {"op": "group", "rows": [6, 7, 8, 9]},
            {"op": "move", "rows": [6], "delta": {"dy": -0.10}},
            {"op": "duplicate", "rows": _SIX},
            {"op": "group", "rows": [12, 13, 14, 15]},
            {"op": "move", "rows": [12], "delta": {"dy": -0.20}},
        )
    if n == 2:
        return (
            {"op": "change_frame", "rows": [3], "frame": {"kind": "previous"}},
            {"op": "move", "rows": [2], "delta": {"dz": -0.025}},
        )
    if n == 3:
        return (
            {"op": "group", "rows": [4, 5, 6]},
            {"op": "move", "rows": [4, 11, 18], "delta": {"dy": -0.05}},
        )
    return ({"op": "reorder", "arm": "right", "rows": [6, 7, 8, 9, 10, 11, 0, 1, 2, 3, 4, 5]},)


def _baseline_ops(n: int) -> tuple[dict[str, Any], ...]:
    from robots import pbda

    _, target = program_scenario(pbda.layout(), n, "baseline")
    demo = target.demonstration
    resolved = demo.resolve(demo.recorded_scenario())
    ops = []
    for g in target.gestures:
        if isinstance(g, DemoGesture):
            pose = resolved[demo.index_of(g.step.id)]
            ops.append(
                {
                    "op": "record",
                    "pose_base": [float(v) for v in pose],
                    "gripper": g.step.gripper.value,
                    "description": g.description,
                }
            )
    return tuple(ops)


def script(n: int, system: str) -> Script:
    if system == "pbda":
        src = f"{STUDY}/pbda/s{n}/source/pbda/expert/t1"
        return Script(
            n, system, src, f"{STUDY}/pbda/s{n}/target", f"pbda/s{n}/target", "adaptation", _pbda_ops(n)
        )
    src = f"{STUDY}/pbda/s1/source/baseline/expert/t1" if n == 1 else None
    return Script(
        n, system, src, f"{STUDY}/pbda/s{n}/target", f"pbda/s{n}/target", "local_user", _baseline_ops(n)
    )


SCENARIOS: Final = tuple(
    (n, s) for n in (1, 2, 3, 4) for s in ("pbda", "baseline")
)  # build each with script()
EXPECTED: Final = {(r.scenario, r.system): (r.demo, r.mod) for r in TABLE_I if r.phase == "target"}


def to_body(op: Mapping[str, Any], editor: Mapping[str, Any]) -> dict[str, Any]:
    """The POST /api/e/ops fields of a script op, its `rows` named by the list view `editor`."""
    ids = [editor["steps"][r]["step_id"] for r in op.get("rows", ())]
    body = {k: v for k, v in op.items() if k not in ("rows", "description")}
    if op["op"] == "reorder":
        body["order"] = ids
    elif op["op"] == "change_frame":
        body["step_id"] = ids[0]
    elif ids:
        body["step_ids"] = ids
    return body
