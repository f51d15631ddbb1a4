"""The peer IK libraries of `pbd bench reachability --peers`: same chain, same limits, same FK."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from pbd.benchmarks import peers
from pbd.cli import main
from robots import fk, load_robot
from robots.reachability.targets import mixed_targets


@pytest.fixture(scope="module")
def pr2_right():
    return load_robot("pr2").arm("right")


def _fk_poses(arm, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    q = np.random.default_rng(seed).uniform(arm.lower, arm.upper, (n, arm.dof))
    return fk(arm, q), q


def test_tracik_has_the_arms_limits_and_its_fk_is_the_arms_fk(pr2_right) -> None:
    pytest.importorskip("pytracik")
    import pytracik

    s = peers.TracIkSolver(pr2_right)
    lo, hi = s._t.joint_limits
    lim = pr2_right.limited
    assert np.array_equal(lo[lim], pr2_right.lower[lim])
    assert np.array_equal(hi[lim], pr2_right.upper[lim])
    # what it read from the URDF before they were set (the pitfall the adapter guards against)
    assert not np.array_equal(s.limits_read[0][lim], pr2_right.lower[lim])
    poses, q = _fk_poses(pr2_right, 5, 1)
    T = s.T_base_chain.homogeneous
    for pose, qi in zip(poses, q, strict=True):
        M = T @ pytracik.fk(s._t._ik_solver, qi)
        assert np.allclose(M[:3, 3], pose[:3], atol=1e-9)


def test_tracik_answers_reproduce_the_targets_by_fk(pr2_right) -> None:
    pytest.importorskip("pytracik")
    poses, _ = _fk_poses(pr2_right, 8, 2)
    s = peers.TracIkSolver(pr2_right, timeout=0.05)
    row = peers._per_pose(pr2_right, "t", "", s.queries(poses), len(poses), 60.0)
    assert row.n == 8 and row.claimed.sum() >= 6  # reachable by construction; 50 ms is plenty
    assert peers.verify(pr2_right, row.q, poses)[row.claimed].all()
    assert np.isnan(row.q[~row.claimed]).all()


def test_ikpy_has_the_arms_joints_and_limits_and_its_answers_reproduce_the_targets(pr2_right
                                                                                   ) -> None:
    pytest.importorskip("ikpy")
    s = peers.IkpySolver(pr2_right)
    poses, q = _fk_poses(pr2_right, 3, 3)
    x = np.zeros(len(s._chain.links))
    x[s._active] = q[0]
    M = s.T_base_chain.homogeneous @ s._chain.forward_kinematics(x)
    assert np.allclose(M[:3, 3], poses[0, :3], atol=1e-9)
    row = peers._per_pose(pr2_right, "i", "", s.queries(poses), len(poses), 60.0)
    assert row.claimed.any()
    assert peers.verify(pr2_right, row.q, poses)[row.claimed].all()


def test_verify_rejects_a_solution_that_misses_the_pose_or_a_limit(pr2_right) -> None:
    poses, q = _fk_poses(pr2_right, 3, 4)
    bad = q.copy()
    bad[1, 0] += 0.01  # 1 cm-ish off at the shoulder
    bad[2, 3] = 0.1  # elbow past its upper limit (0)
    assert peers.verify(pr2_right, bad, poses).tolist() == [True, False, False]


@pytest.mark.slow
def test_the_json_line_has_one_row_per_solver_with_every_figure(capsys) -> None:
    code = main(["bench", "reachability", "--n", "300", "--naive-n", "2", "--reference-n", "2",
                 "--repeat", "1", "--peers", "--peers-n", "4", "--peer-budget-s", "3", "--json"])
    assert code == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    p = r["peers"]
    assert p["n"] == 4 and len(p["limits"]["lower"]) == 7
    names = [row["solver"] for row in p["rows"]]
    assert names[0] == "engine" and "Pinocchio CLIK loop" in names and "reference" in names
    for row in p["rows"]:
        if row["status"] != "ok":
            continue
        for key in ("n", "queries_per_cpu_s", "queries_per_s", "agreement_with_union",
                    "false_positives", "false_negatives_vs_union", "reachable_share"):
            assert key in row, (row["solver"], key)
        assert row["false_positives"] == 0
    engine = p["rows"][0]
    assert engine["agreement_with_union"] >= 0.75  # every row agrees on 4 mixed targets or so


def test_a_library_that_cannot_be_imported_gets_a_row_saying_so(monkeypatch, pr2_right) -> None:
    monkeypatch.setitem(sys.modules, "pytracik", None)  # import raises ImportError
    monkeypatch.setitem(sys.modules, "ikpy", None)
    monkeypatch.setitem(sys.modules, "ikpy.chain", None)
    poses, _, _ = mixed_targets(pr2_right, 2, np.random.default_rng(5))
    ok = np.zeros(2, bool)
    p = peers.run_peers(pr2_right, poses, ok, np.full((2, 7), np.nan), 1e5, 1e5,
                        rng=np.random.default_rng(0), budget_s=2.0, reference=False)
    rows = {r["solver"]: r for r in p["rows"]}
    assert rows["TRAC-IK"]["status"].startswith("not run: pytracik not installed")
    assert rows["ikpy"]["status"].startswith("not run: ikpy not installed")
    assert "queries_per_s" not in rows["TRAC-IK"]
    assert "TRAC-IK" in peers.table(p) and "not run" in peers.table(p)


def test_bad_peer_arguments_exit_2_naming_the_flag(capsys) -> None:
    assert main(["bench", "reachability", "--peers", "--peers-n", "0"]) == 2
    assert "--peers-n 0" in capsys.readouterr().err
