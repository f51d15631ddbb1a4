"""Where each file of the 2014 study is, and the ids that trace every event back to its file.

Layout (the dataset's README): `seed/1/Action{1,2,3}.bag`; workers `experiment4` ..
`experiment34` (the paper's N = 31), each with `Action1..15.bag` (fixes: 1-5 fix seed 1,
6-10 seed 2, 11-15 seed 3), `objects/Action{K}.txt` (the query scenario of fix K) and
`actionLog.txt`; `objects/test/gentest_{1..100}/Action{K}.txt` (test scenarios, K as above);
`user_confidences.txt`; `experimentTesting/graphing/task{1,2,3}.txt`.

Ids are the source paths without the `objects/` level and the suffix (issue 5):
fix `experiment7/Action4`, query scenario `experiment7/objects/Action4`, test scenario
`test/gentest_12/Action3`, seed `seed/1/Action2`. Derived ids append one path level: the
seed's demonstration-time scene `seed/1/Action2/scene`, a fix's task `experiment7/Action4/task`,
a worker's session `experiment7/session`, a step `right/3` (arm / 0-based index in the bag).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final

__all__ = [
    "ACTIONS_PER_SEED",
    "FIXES_PER_WORKER",
    "N_TEST_SETS",
    "SEEDS",
    "STUDY_ID",
    "WORKER_EXPERIMENTS",
    "StudyLayout",
    "action_id",
    "execution_id",
    "fix_id",
    "query_scenario_id",
    "scene_id",
    "seed_id",
    "seed_of_fix",
    "session_id",
    "step_id",
    "stored_scene_id",
    "task_id",
    "test_scenario_id",
    "worker_id",
]

STUDY_ID: Final = "crowd-pbd-2014"
SEEDS: Final = (1, 2, 3)
ACTIONS_PER_SEED: Final = 5
FIXES_PER_WORKER: Final = len(SEEDS) * ACTIONS_PER_SEED  # 15
WORKER_EXPERIMENTS: Final = tuple(range(4, 35))  # experiment4 .. experiment34: N = 31
N_TEST_SETS: Final = 100
SUCCESS_TASKS: Final = (1, 2, 3)


def seed_of_fix(k: int) -> int:
    """The seed (1-3) that fix / scenario number `k` (1-15) starts from: 1-5 -> 1, 6-10 -> 2."""
    return (k - 1) // ACTIONS_PER_SEED + 1


def action_id(seed: int) -> str:
    """The study's action (goal) demonstrated by seed `seed`: `crowd-pbd-2014/action1`, ..."""
    return f"{STUDY_ID}/action{seed}"


def seed_id(seed: int) -> str:
    return f"seed/1/Action{seed}"


def scene_id(seed: int) -> str:
    """The seed's demonstration-time scene (landmarks recovered from the joint angles)."""
    return f"{seed_id(seed)}/scene"


def stored_scene_id(seed: int) -> str:
    """The landmark poses as stored in the seed bag (not the demonstration-time ones)."""
    return f"{seed_id(seed)}/scene-as-stored"


def worker_id(experiment: int) -> str:
    return f"experiment{experiment}"


def fix_id(experiment: int, k: int) -> str:
    return f"experiment{experiment}/Action{k}"


def task_id(experiment: int, k: int) -> str:
    return f"{fix_id(experiment, k)}/task"


def session_id(experiment: int) -> str:
    return f"experiment{experiment}/session"


def query_scenario_id(experiment: int, k: int) -> str:
    return f"experiment{experiment}/objects/Action{k}"


def test_scenario_id(test_set: int, k: int) -> str:
    return f"test/gentest_{test_set}/Action{k}"


def step_id(arm: str, index: int) -> str:
    return f"{arm}/{index}"


def execution_id(task: int, score: str, test: int, rank: int) -> str:
    return f"experimentTesting/graphing/task{task}/{score}/test{test}/rank{rank}"


@dataclass(frozen=True, slots=True)
class StudyLayout:
    """The files of one copy of the study, and the folders that are reported but not imported."""

    root: Path

    def seed_bag(self, seed: int) -> Path:
        return self.root / "seed" / "1" / f"Action{seed}.bag"

    def worker_dir(self, experiment: int) -> Path:
        return self.root / f"experiment{experiment}"

    def fix_bag(self, experiment: int, k: int) -> Path:
        return self.worker_dir(experiment) / f"Action{k}.bag"

    def query_scenario(self, experiment: int, k: int) -> Path:
        return self.worker_dir(experiment) / "objects" / f"Action{k}.txt"

    def action_log(self, experiment: int) -> Path:
        return self.worker_dir(experiment) / "actionLog.txt"

    def test_scenario(self, test_set: int, k: int) -> Path:
        return self.root / "objects" / "test" / f"gentest_{test_set}" / f"Action{k}.txt"

    @property
    def user_confidences(self) -> Path:
        return self.root / "user_confidences.txt"

    def success_tests(self, task: int) -> Path:
        return self.root / "experimentTesting" / "graphing" / f"task{task}.txt"

    def relative(self, path: Path) -> str:
        """`path` relative to the study root (how reports and errors name files)."""
        try:
            return path.relative_to(self.root).as_posix()
        except ValueError:
            return str(path)

    def other_folders(self) -> list[tuple[str, str]]:
        """(folder, why it is not imported as workers) for every other top-level folder."""
        out = []
        if not self.root.is_dir():
            return out
        for entry in sorted(self.root.iterdir(), key=lambda p: _natural(p.name)):
            if not entry.is_dir():
                continue
            match = re.fullmatch(r"experiment(\d+)", entry.name)
            if match is None:
                if entry.name not in ("seed", "objects"):
                    out.append((entry.name, "not a worker folder (study figures or aggregates)"))
                continue
            n = int(match[1])
            if n in WORKER_EXPERIMENTS:
                continue
            if n < WORKER_EXPERIMENTS[0]:
                reason = "earlier run without per-fix scenario folders (not in the paper's N=31)"
            else:
                reason = "query scenarios only, no fixes"
            out.append((entry.name, reason))
        for pool in ("generated_*", "hand_picked"):
            found = sorted((self.root / "objects").glob(pool), key=lambda p: _natural(p.name))
            if found:
                name = (f"objects/{found[0].name} .. {found[-1].name} ({len(found)} folders)"
                        if len(found) > 1 else f"objects/{found[0].name}")
                out.append((name, "scenario pools the queries were drawn from, not imported"))
        return out


def _natural(name: str) -> tuple[str, int]:
    match = re.fullmatch(r"(\D*)(\d+)", name)
    return (match[1], int(match[2])) if match else (name, -1)
