"""`pbd reach --limits soft|hard`: the soft (safety controller) set by default, the hard by name."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pbd.cli import main
from robots import fk, load_robot
from robots.kinematics import within_limits

pytestmark = pytest.mark.e2e


def _beyond_soft_poses(tmp_path):
    hard = load_robot("pr2", limits="hard").arm("right")
    soft = load_robot("pr2").arm("right")
    q = np.random.default_rng(5).uniform(hard.lower, hard.upper, (400, 7))
    q = q[~within_limits(soft, q)]
    poses = fk(hard, q)
    src = tmp_path / "poses.parquet"
    cols = ["x", "y", "z", "qx", "qy", "qz", "qw"]
    pq.write_table(pa.table({c: poses[:, i] for i, c in enumerate(cols)}), src)
    return src, soft


def test_reach_uses_the_soft_limits_by_default_and_the_hard_ones_by_name(tmp_path, capsys) -> None:
    src, soft = _beyond_soft_poses(tmp_path)
    counts = {}
    for limits in (None, "soft", "hard"):
        out = tmp_path / f"{limits}.parquet"
        extra = [] if limits is None else ["--limits", limits]
        assert main(["reach", "--robot", "pr2", "--in", str(src), "--out", str(out), *extra]) == 0
        said = capsys.readouterr().out
        assert f"({limits or 'soft'} limits)" in said
        t = pq.read_table(out)
        ok = np.asarray(t.column("reachable"))
        q = np.stack([np.asarray(t.column(j), float) for j in soft.joint_names], axis=1)
        counts[limits] = int(ok.sum())
        if limits != "hard":
            assert within_limits(soft, q[ok], tol=0.0).all()
    assert counts["hard"] == len(ok)  # FK of configurations inside the hard limits
    assert counts[None] == counts["soft"] < counts["hard"]


def test_an_unknown_limit_set_exits_2_naming_it(tmp_path, capsys) -> None:
    src, _ = _beyond_soft_poses(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["reach", "--robot", "pr2", "--limits", "medium", "--in", str(src),
              "--out", str(tmp_path / "r.csv")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--limits" in err and "medium" in err
    assert not (tmp_path / "r.csv").exists()
