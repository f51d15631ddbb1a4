"""`pbd demo` end to end: the command through `pbd.cli.main`, its printed poses checked."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from pbd.cli import main
from pbd.commands import demo as demo_cmd
from pbd_model.action import FrameRef, resolve

pytestmark = pytest.mark.e2e

_ROW = re.compile(
    r"^\s+(?P<step>\S+)\s+(?P<arm>right|left)\s+(?P<frame>\S+)\s+(?P<gripper>open|closed)"
    r"\s+(?P<x>-?\d+\.\d{3})\s+(?P<y>-?\d+\.\d{3})\s+(?P<z>-?\d+\.\d{3})"
    r"\s+(?P<roll>-?\d+\.\d)\s+(?P<pitch>-?\d+\.\d)\s+(?P<yaw>-?\d+\.\d)$"
)


def _tables(text: str) -> list[dict[str, dict[str, str]]]:
    """Each printed pose table as step id -> parsed row, in order of appearance."""
    tables: list[dict[str, dict[str, str]]] = []
    for line in text.splitlines():
        if "poses in the base frame" in line:
            tables.append({})
        m = _ROW.match(line)
        if m:
            tables[-1][m["step"]] = m.groupdict()
    return tables


def test_pbd_demo_prints_the_seed_the_moved_box_and_the_adaptation(capsys):
    assert main(["demo", "--skip-study"]) == 0
    out = capsys.readouterr().out
    seed, moved, adapted = _tables(out)
    assert list(seed) == ["s1", "s2", "s3", "s4", "s5"]
    # recording chose the frames: near the box -> relative to it, above the bin -> base
    assert [seed[s]["frame"] for s in seed] == ["landmark:box"] * 3 + ["base"] * 2
    # the box moved from (0.60, 0.10) to (0.62, -0.05) and turned: poses on it follow, the rest stay
    for s in ("s1", "s2", "s3"):
        assert (moved[s]["x"], moved[s]["y"]) == ("0.620", "-0.050") and moved[s]["yaw"] == "90.0"
        assert moved[s]["z"] == seed[s]["z"]
    for s in ("s4", "s5"):
        assert moved[s] == seed[s]
    # adapted: the copies of the grasp are 10 cm to the right (-y), grouped on the first copy
    assert list(adapted) == ["s1", "s2", "s3", "s4", "s5", "c1", "c2", "c3", "c4", "c5"]
    assert [adapted[c]["frame"] for c in ("c1", "c2", "c3")] == ["landmark:box", "step:c1", "step:c2"]
    for c, s in (("c1", "s1"), ("c2", "s2"), ("c3", "s3")):
        assert float(adapted[c]["y"]) == pytest.approx(float(adapted[s]["y"]) - 0.10, abs=1e-9)
        assert adapted[c]["x"] == adapted[s]["x"] and adapted[c]["z"] == adapted[s]["z"]
    assert "4 edits in 3 gestures (MOD), 0 DEMO" in out
    assert "L1 of dims < 0.075 m" in out


def test_demo_stages_are_consistent_with_the_domain():
    run = demo_cmd.run(out=io.StringIO())
    seed = run.action.seed
    # moving the box again moves the seed's grasp and the adapted group together
    further = run.moved.moved("box", np.array([0.7, 0.0, 0.75, 0.0, 0.0, 0.0, 1.0]))
    a, b = resolve(run.adapted, run.moved), resolve(run.adapted, further)
    on_box = [i for i, sid in enumerate(run.adapted.step_ids) if sid[1] in "123"]
    off_box = [i for i in range(len(run.adapted.step_ids)) if i not in on_box]
    assert not np.allclose(a[on_box], b[on_box])
    np.testing.assert_array_equal(a[off_box], b[off_box])
    assert seed.step("s1").frame == FrameRef.landmark("box")


def test_pbd_help_lists_demo(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    assert re.search(r"^\s+demo\s", capsys.readouterr().out, re.MULTILINE)
