"""`pbd reach` and `pbd robots` end to end: good files in both formats, and every bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from pbd.cli import main
from robots import fk, load_robot

pytestmark = pytest.mark.e2e
COLUMNS = ["x", "y", "z", "qx", "qy", "qz", "qw"]


def _poses(robot: str = "pr2", side: str = "right", n: int = 6) -> np.ndarray:
    arm = load_robot(robot).arms[side]
    q = np.random.default_rng(1).uniform(arm.lower, arm.upper, (n, arm.dof))
    poses = fk(arm, q)
    poses[-1, :3] += 5.0  # far out of reach
    return poses


def _write(path: Path, poses: np.ndarray, columns: list[str] = COLUMNS, **extra) -> Path:
    table = pa.table({c: poses[:, i] for i, c in enumerate(columns)} | extra)
    if path.suffix == ".csv":
        pacsv.write_csv(table, path)
    else:
        pq.write_table(table, path)
    return path


@pytest.mark.parametrize(("robot", "side", "suffix"),
                         [("pr2", "right", ".csv"), ("pr2", "left", ".parquet"),
                          ("fetch", "right", ".parquet")])
def test_reach_writes_one_row_per_pose(tmp_path, capsys, robot, side, suffix) -> None:
    poses = _poses(robot, side)
    ids = [f"pose-{i}" for i in range(len(poses))]
    src = _write(tmp_path / f"poses{suffix}", poses, id=ids, note=np.arange(len(poses)))
    out = tmp_path / f"result{suffix}"
    assert main(["reach", "--robot", robot, "--arm", side, "--in", str(src), "--out", str(out)]) == 0
    table = pacsv.read_csv(out) if suffix == ".csv" else pq.read_table(out)
    arm = load_robot(robot).arms[side]
    joints = list(arm.joint_names)
    assert table.column_names == [*COLUMNS, "id", "note", "reachable", *joints]
    assert joints[0] == ("torso_lift_joint" if robot == "fetch" else f"{side[0]}_shoulder_pan_joint")
    assert table.column("id").to_pylist() == ids  # the input's extra columns survive, row by row
    assert table.column("note").to_pylist() == list(range(len(poses)))
    assert np.allclose(np.stack([np.asarray(table.column(c), float) for c in COLUMNS], axis=1), poses)
    ok = np.asarray(table.column("reachable"))
    assert ok[:-1].all() and not ok[-1]
    q = np.stack([np.asarray(table.column(j), float) for j in joints], axis=1)
    assert np.isnan(q[-1]).all() and np.isfinite(q[:-1]).all()
    back = fk(load_robot(robot).arms[side], q[:-1])
    assert np.abs(back[:, :3] - poses[:-1, :3]).max() < 1e-3
    assert "5 of 6 poses reachable" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([src.name, out.name])


@pytest.mark.parametrize("clash", ["reachable", "r_wrist_roll_joint"])
def test_reach_refuses_an_input_column_named_like_an_output_column(tmp_path, capsys, clash) -> None:
    poses = _poses("pr2", "right")
    src = _write(tmp_path / "poses.csv", poses, **{clash: np.arange(len(poses))})
    out = tmp_path / "result.csv"
    assert main(["reach", "--robot", "pr2", "--in", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert clash in err and "rename" in err and "Traceback" not in err
    assert not out.exists()


def _fails(tmp_path: Path, capsys, args: list[str], *needles: str) -> None:
    out = tmp_path / "result.csv"
    code = main(["reach", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    for needle in needles:
        assert needle in err, err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".result")]


def test_missing_columns_are_named(tmp_path, capsys) -> None:
    src = _write(tmp_path / "p.csv", _poses()[:, :6], COLUMNS[:6])
    _fails(tmp_path, capsys, ["--robot", "pr2", "--in", str(src)], "missing qw")


def test_non_finite_values_name_row_column_and_value(tmp_path, capsys) -> None:
    poses = _poses()
    poses[2, 1] = np.nan
    poses[4, 2] = np.inf
    src = _write(tmp_path / "p.parquet", poses)
    _fails(tmp_path, capsys, ["--robot", "pr2", "--in", str(src)],
           "row 2 column y", "nan", "row 4 column z", "inf")


def test_non_numeric_values_are_named(tmp_path, capsys) -> None:
    src = tmp_path / "p.csv"
    src.write_text("x,y,z,qx,qy,qz,qw\n0.5,0,1,0,0,0,1\n0.5,abc,1,0,0,0,1\n")
    _fails(tmp_path, capsys, ["--robot", "pr2", "--in", str(src)], "row 1 column y", "abc")


def test_non_unit_quaternions_are_named(tmp_path, capsys) -> None:
    poses = _poses()
    poses[3, 3:] *= 1.5
    src = _write(tmp_path / "p.csv", poses)
    _fails(tmp_path, capsys, ["--robot", "pr2", "--in", str(src)], "row 3", "quaternion norm 1.5")


def test_unknown_robot_or_arm_is_refused(tmp_path, capsys) -> None:
    src = _write(tmp_path / "p.csv", _poses())
    with pytest.raises(SystemExit) as exc:
        main(["reach", "--robot", "baxter", "--in", str(src), "--out", str(tmp_path / "r.csv")])
    assert exc.value.code == 2
    assert "baxter" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["reach", "--robot", "pr2", "--arm", "middle", "--in", str(src),
              "--out", str(tmp_path / "r.csv")])
    assert exc.value.code == 2 and "middle" in capsys.readouterr().err
    _fails(tmp_path, capsys, ["--robot", "fetch", "--arm", "left", "--in", str(src)],
           "no arm 'left'")


def test_unknown_formats_and_missing_files_are_refused(tmp_path, capsys) -> None:
    src = _write(tmp_path / "p.csv", _poses())
    code = main(["reach", "--robot", "pr2", "--in", str(src), "--out", str(tmp_path / "r.xlsx")])
    assert code == 2 and ".xlsx" in capsys.readouterr().err
    _fails(tmp_path, capsys, ["--robot", "pr2", "--in", str(tmp_path / "nope.csv")], "nope.csv")


def test_robots_lists_every_arm_with_frames_limits_and_torso(capsys) -> None:
    assert main(["robots", "--json"]) == 0
    records = json.loads(capsys.readouterr().out)
    by = {(r["robot"], r["arm"]): r for r in records}
    assert set(by) == {("pr2", "right"), ("pr2", "left"), ("fetch", "right")}
    assert by["pr2", "left"]["ee_frame"] == "l_wrist_roll_link"
    assert by["pr2", "right"]["torso_m"] == pytest.approx(0.0115071, abs=1e-6)
    assert by["fetch", "right"]["joints"][0]["name"] == "torso_lift_joint"
    assert by["pr2", "right"]["joints"][4]["type"] == "continuous"
    assert main(["robots"]) == 0
    assert "r_wrist_roll_link" in capsys.readouterr().out


@pytest.mark.parametrize("robot", ["pr2", "fetch"])
def test_bench_reachability_prints_its_figures_and_json_last(capsys, robot) -> None:
    code = main(["bench", "reachability", "--robot", robot, "--n", "400", "--naive-n", "4",
                 "--reference-n", "8", "--repeat", "1", "--single-n", "30", "--json"])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    for key in ("engine_queries_per_s", "naive_queries_per_s", "ratio_engine_to_naive",
                "agreement_with_reference", "false_positives"):
        assert key in figures
    assert figures["false_positives"] == 0
    assert figures["n"] == 400 and figures["robot"] == robot
    assert any("queries/s" in line for line in lines[:-1])
    # one pose per call, both paths, the same answers as the batched run
    assert figures["single_n"] == 30 and figures["single_same_answer"]
    assert figures["single_batched_path_same_answer"]
    assert 0 < figures["single_us_p50"] <= figures["single_us_p99"]
    assert any(line.strip().startswith("single pose") for line in lines[:-1])
