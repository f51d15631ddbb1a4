"""With the soft limits, the seed's unreachable-pose count in each 2014 scenario file is the
target the 2014 generator re-sampled it to (`robots.scenes.stratum_2014`), real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robots import load_robot, reachable
from robots.scenes import stratum_2014

pytestmark = [pytest.mark.realdata, pytest.mark.slow]

AGREEMENT: float = 0.95  # issue 11: the seed's count equals the file's target this often


def _seed_counts(root: Path, purpose: str, limits: str) -> list[tuple[str, int, int]]:
    """(scenario id, K, the seed's unreachable poses) of every test or query scenario file."""
    from pipelines.importers.crowd2014 import read_scenario
    from pipelines.importers.crowd2014.layout import (
        N_TEST_SETS,
        WORKER_EXPERIMENTS,
        StudyLayout,
        query_scenario_id,
        test_scenario_id,
    )
    from pipelines.simulate.data2014 import load_seeds

    lay = StudyLayout(root)
    robot = load_robot("pr2", limits=limits)
    out = []
    for s, seed in load_seeds(root).items():
        ks = range((s - 1) * 5 + 1, s * 5 + 1)
        if purpose == "test":
            files = [(test_scenario_id(t, k), k, lay.test_scenario(t, k))
                     for t in range(1, N_TEST_SETS + 1) for k in ks]
        else:
            files = [(query_scenario_id(e, k), k, lay.query_scenario(e, k))
                     for e in WORKER_EXPERIMENTS for k in ks]
        a = seed.arrays
        poses = a.resolve(np.stack([read_scenario(f).poses for _, _, f in files]))  # (S, J, 7)
        miss = np.zeros(poses.shape[:2], bool)
        for i, name in enumerate(a.arm_names):
            sel = a.arm == i
            ok, _ = reachable(robot.arm(name), poses[:, sel].reshape(-1, 7))
            miss[:, sel] = ~ok.reshape(len(files), -1)
        out += [(sid, k, int(m.sum())) for (sid, k, _), m in zip(files, miss, strict=True)]
    return out


@pytest.mark.parametrize(("purpose", "n"), [("test", 1500), ("query", 465)])
def test_the_seeds_unreachable_count_is_the_files_target(dataset_2014: Path, purpose, n) -> None:
    rows = _seed_counts(dataset_2014, purpose, "soft")
    assert len(rows) == n
    differ = [(sid, count, stratum_2014(k)) for sid, k, count in rows if count != stratum_2014(k)]
    share = 1.0 - len(differ) / n
    print(f"{purpose}: {n - len(differ)} of {n} ({share:.1%}) at their file's target; differing "
          f"(scenario, seed's count, target): {differ}")
    assert share >= AGREEMENT, differ


def test_the_hard_limits_would_miss_the_targets(dataset_2014: Path) -> None:
    """The comparison that shows why: with the hard limits the seed reaches far more."""
    rows = _seed_counts(dataset_2014, "query", "hard")
    share = np.mean([count == stratum_2014(k) for _, k, count in rows])
    assert share < 0.8
