"""Corrupt 2014 files (issue 12): every decoding error of one file is that file's error, never a
traceback, and the import names it (exit 2) or skips and lists it (`--skip-bad`)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.importers.crowd2014.bags import BagError, read_action_bag
from pipelines.importers.crowd2014.files import (
    StudyFileError,
    read_action_log,
    read_scenario,
    read_success_tests,
    read_user_confidences,
)

pytestmark = pytest.mark.realdata

BAGS = ["seed/1/Action1.bag", "experiment14/Action1.bag", "experiment20/Action7.bag"]


@pytest.mark.parametrize("rel", BAGS)
def test_random_bytes_anywhere_in_a_bag_are_that_bags_error(dataset_2014, tmp_path, rel):
    """The adversarial run's 70 trials found AssertionError, SerdeError (huge sequence length,
    bad UTF-8) and KeyError: 'geometry_msgs/msg/Vector3' escaping the reader."""
    data = (dataset_2014 / rel).read_bytes()
    rng = np.random.default_rng(12)
    target = tmp_path / "Action1.bag"
    outcomes = {"error": 0, "decoded": 0}
    for trial in range(120):
        d = bytearray(data)
        if trial % 3 == 0:  # header and index records: the reader's own structures
            offsets = rng.integers(0, min(len(d), 4200), 2)
        else:
            offsets = rng.integers(0, len(d), int(rng.integers(1, 5)))
        for off in offsets:
            n = int(rng.integers(1, 9))
            d[off:off + n] = rng.integers(0, 256, min(n, len(d) - off), dtype=np.uint8).tobytes()
        if trial % 10 == 9:
            d = d[: int(rng.integers(0, len(d)))]  # truncated
        target.write_bytes(bytes(d))
        try:
            read_action_bag(target)
            outcomes["decoded"] += 1
        except BagError as err:
            assert str(target) in str(err)
            outcomes["error"] += 1
    assert outcomes["error"] > 0


def test_a_bag_that_is_a_directory_or_empty_is_that_files_error(tmp_path):
    (tmp_path / "dir.bag").mkdir()
    (tmp_path / "empty.bag").write_bytes(b"")
    for name in ("dir.bag", "empty.bag"):
        with pytest.raises(BagError, match=name):
            read_action_bag(tmp_path / name)


@pytest.mark.parametrize("reader, content", [
    (read_scenario, b"0.5,0.1,\xff,0,0,0,1,0.1,0.1,0.1\n"),
    (read_scenario, b"1" * 5000 + b",0,0,0,0,0,1,0.1,0.1,0.1\n"),
    (read_scenario, b"\x00" * 100),
    (read_action_log, b"Fri Feb 28 13:46:06 2014," + b"9" * 5000 + b"\n"),
    (read_action_log, b"Fri Feb 99 13:46:06 2014,1\n"),
    (read_action_log, b"Fri Feb 28 13:46:06 99999,1\n"),
    (read_user_confidences, b"1" + b"\t" + b"9" * 5000 + b"\t0" * 14 + b"\n"),
    (read_success_tests, b"\xfe\xff" * 40),
    (read_success_tests, b"1," + b"1" * 5000 + b",0,0,0,0\n" * 30),
])
def test_corrupt_text_files_are_that_files_error(tmp_path, reader, content):
    p = tmp_path / "f.txt"
    p.write_bytes(content)
    with pytest.raises(StudyFileError, match=r"f\.txt"):
        reader(p)


def _with_joints(action, step: int, arm: str, joints):
    import dataclasses

    steps = list(action.steps)
    state = dataclasses.replace(steps[step].arm(arm), joint_pose=np.asarray(joints))
    steps[step] = dataclasses.replace(steps[step], **{arm: state})
    return dataclasses.replace(action, steps=tuple(steps))


def test_content_checks_hold_on_the_study_and_catch_changed_joint_angles(dataset_2014):
    from pbd.commands.import_cmd import _pr2_fk
    from pipelines.importers.crowd2014.bags import check_fix_against_seed, check_seed_fk

    fk = _pr2_fk()
    seeds = {k: read_action_bag(dataset_2014 / "seed" / "1" / f"Action{k}.bag") for k in (1, 2, 3)}
    assert all(check_seed_fk(a, fk) == [] for a in seeds.values())
    for e in (4, 14, 34):
        for n in range(1, 16):
            fix = read_action_bag(dataset_2014 / f"experiment{e}" / f"Action{n}.bag")
            assert check_fix_against_seed(fix, seeds[(n - 1) // 5 + 1]) == []
    seed = seeds[1]
    base_step = next(s.index for s in seed.steps if s.right.ref_frame == 0)
    joints = seed.steps[base_step].right.joint_pose.copy()
    joints[3] += 0.3  # elbow flex: the wrist moves by centimetres
    problems = check_seed_fk(_with_joints(seed, base_step, "right", joints), fk)
    assert [p[0] for p in problems] == [f"step {base_step} right arm ee_pose"]
    fix = read_action_bag(dataset_2014 / "experiment14" / "Action1.bag")
    joints = fix.steps[2].left.joint_pose.copy()
    joints[0] = np.nextafter(joints[0], 10.0)  # one bit
    problems = check_fix_against_seed(_with_joints(fix, 2, "left", joints), seed)
    assert [p[0] for p in problems] == ["step 2 left arm joint_pose"]
