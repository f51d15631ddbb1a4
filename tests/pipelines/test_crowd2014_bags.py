"""The 2014 study's action bags decode into frozen records; bad bags fail naming file and step."""

from __future__ import annotations

import dataclasses
import pickle
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pipelines.importers.crowd2014.bags import (
    ACTION_MSGTYPE,
    ACTION_TOPIC,
    BagError,
    Gripper,
    RefFrame,
    read_action_bag,
    read_action_bags,
    stack_arm_states,
)

pytestmark = pytest.mark.realdata


def _seed(dataset: Path, k: int) -> Path:
    return dataset / "seed" / "1" / f"Action{k}.bag"


def test_the_three_seeds_have_8_11_and_14_steps(dataset_2014: Path) -> None:
    actions = read_action_bags(_seed(dataset_2014, k) for k in (1, 2, 3))
    assert [len(a.steps) for a in actions] == [8, 11, 14]
    assert [s.index for s in actions[2].steps] == list(range(14))


def test_seed_3_first_step_matches_the_raw_message(dataset_2014: Path) -> None:
    step0 = read_action_bag(_seed(dataset_2014, 3)).steps[0]
    # values printed straight from the deserialized message with rosbags
    np.testing.assert_allclose(
        step0.right.ee_pose,
        [0.1298200966771702, -0.6115446687529829, 0.9967175508023082,
         0.008861287543951601, 0.5564660496178736, 0.06468043751064934, 0.8283015478732203],
        rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        step0.right.joint_pose,
        [-1.71559419, -0.14428484, -0.87206987, -1.80526398, 11.37595748, -1.79596025,
         -9.23710635], atol=1e-8)
    assert step0.right.ref_frame is RefFrame.ROBOT_BASE
    assert step0.right.ref_object is None
    assert step0.left.joint_pose[4] == pytest.approx(196.233025, abs=1e-6)  # unwrapped roll


def test_seed_1_frames_grippers_and_landmark(dataset_2014: Path) -> None:
    action = read_action_bag(_seed(dataset_2014, 1))
    assert action.saved_at_ns == 1393466665688924074
    # right arm: base, then three steps relative to thing0, then base again
    frames = [s.right.ref_frame for s in action.steps]
    assert frames == [0, 3, 3, 3, 0, 0, 0, 0]
    assert [s.left.ref_frame for s in action.steps] == [0] * 8
    # open on approach, closed from the grasp, open on release (0 open, 1 closed)
    assert [s.right.gripper for s in action.steps] == [1, 0, 1, 1, 1, 0, 0, 0]
    assert action.steps[1].right.gripper is Gripper.OPEN
    thing0 = action.steps[1].right.ref_object
    assert thing0 is not None and thing0.name == "thing0"
    np.testing.assert_allclose(thing0.pose[:3], [0.6788, -0.2088, 0.6321], atol=1e-4)
    assert [lm.name for lm in action.landmarks] == ["thing0"]


def test_seed_3_references_three_landmarks_in_name_order(dataset_2014: Path) -> None:
    action = read_action_bag(_seed(dataset_2014, 3))
    assert [lm.name for lm in action.landmarks] == ["thing0", "thing1", "thing2"]
    left = action.arm_arrays("left")
    assert left.landmark_names[1] == "thing1" and left.landmark_names[7] == "thing2"
    assert left.landmark_names[0] == "" and left.ref_frames[0] == RefFrame.ROBOT_BASE
    assert left.ee_poses.shape == (14, 7) and left.joint_poses.shape == (14, 7)


def test_records_are_frozen_and_read_only(dataset_2014: Path) -> None:
    action = read_action_bag(_seed(dataset_2014, 1))
    with pytest.raises(dataclasses.FrozenInstanceError):
        action.steps[0].right.gripper = Gripper.CLOSED  # type: ignore[misc]  # a frozen field, on purpose
    with pytest.raises(ValueError, match="read-only"):
        action.steps[0].right.ee_pose[0] = 1.0


def test_stack_arm_states_keeps_only_the_requested_frame(dataset_2014: Path) -> None:
    actions = read_action_bags(_seed(dataset_2014, k) for k in (1, 2, 3))
    right_base = stack_arm_states(actions, "right", RefFrame.ROBOT_BASE)
    # seed 1: 5 base steps, seed 2: 7, seed 3: 14 (the right arm never references an object)
    assert right_base.ee_poses.shape == (5 + 7 + 14, 7)
    assert (right_base.ref_frames == RefFrame.ROBOT_BASE).all()
    left_all = stack_arm_states(actions, "left")
    assert left_all.joint_poses.shape == (8 + 11 + 14, 7)


def test_every_bag_of_the_study_decodes(dataset_2014: Path) -> None:
    paths = sorted(dataset_2014.glob("**/*.bag"))
    actions = read_action_bags(paths)
    assert len(actions) == 543  # 3 seeds + 31 x 15 fixes + 75 bags of experiments 1-3
    assert all(len(a.steps) in (8, 11, 14) for a in actions)


# --- bad input -------------------------------------------------------------------------------


def test_a_truncated_bag_is_an_error_naming_the_file(dataset_2014: Path, tmp_path: Path) -> None:
    data = _seed(dataset_2014, 2).read_bytes()
    bad = tmp_path / "Action2.bag"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=r"Action2\.bag.*truncated or corrupt") as info:
        read_action_bag(bad)
    assert info.value.path == bad


def test_a_file_that_is_not_a_bag_and_a_missing_file_are_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(BagError, match=r"junk\.bag"):
        read_action_bag(junk)
    with pytest.raises(BagError, match=r"missing\.bag: bag file not found"):
        read_action_bag(tmp_path / "missing.bag")


def test_the_study_s_definition_texts_share_one_typestore(dataset_2014: Path) -> None:
    """The bags embed one definition in several texts (trailing blank lines differ): each text
    parses to the types of its stripped text, so they share one cached store."""
    from pipelines.importers.crowd2014.bags import _typestore

    texts = {}
    for bag in [*sorted(dataset_2014.glob("experiment*/Action*.bag")), _seed(dataset_2014, 1)]:
        with Reader(bag) as reader:
            for conn in reader.connections:
                texts.setdefault(conn.msgdef.data, conn.msgtype)
    assert len(texts) > 1  # the case the shared store is for
    for text, msgtype in texts.items():
        assert get_types_from_msg(text, msgtype) == get_types_from_msg(text.rstrip(), msgtype)
    stores = {id(_typestore(msgtype, text)) for text, msgtype in texts.items()}
    assert len(stores) == len({(m, t.rstrip()) for t, m in texts.items()}) == 1


def _rewrite(src: Path, dst: Path, edit: Any) -> None:
    """Copy bag `src` to `dst` with `edit(message)` applied to its one action message."""
    with Reader(src) as reader:
        (conn,) = reader.connections
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        ((_, stamp, raw),) = list(reader.messages())
        message = store.deserialize_ros1(raw, conn.msgtype)
    message = edit(message)
    with Writer(dst) as writer:
        out = writer.add_connection(ACTION_TOPIC, ACTION_MSGTYPE, typestore=store,
                                    msgdef=conn.msgdef.data, md5sum=conn.digest)
        writer.write(out, stamp, store.serialize_ros1(message, conn.msgtype))


def test_an_unknown_ref_frame_names_file_step_arm_and_value(dataset_2014: Path,
                                                            tmp_path: Path) -> None:
    def edit(message: Any) -> Any:
        step = message.seq[4]
        arm = dataclasses.replace(step.armTarget.lArm, refFrame=7)
        step.armTarget = dataclasses.replace(step.armTarget, lArm=arm)
        return message

    bad = tmp_path / "Action1.bag"
    _rewrite(_seed(dataset_2014, 1), bad, edit)
    with pytest.raises(BagError, match=r"Action1\.bag: step 4 left arm refFrame=7: expected one of"):
        read_action_bag(bad)


def test_every_problem_of_a_bag_is_listed_at_once(dataset_2014: Path, tmp_path: Path) -> None:
    def edit(message: Any) -> Any:
        message.seq[0].gripperAction = dataclasses.replace(message.seq[0].gripperAction,
                                                           rGripper=5)
        message.seq[2].armTarget.rArm.joint_pose = np.zeros(6)
        return message

    bad = tmp_path / "Action1.bag"
    _rewrite(_seed(dataset_2014, 1), bad, edit)
    with pytest.raises(BagError) as info:
        read_action_bag(bad)
    fields = [field for field, _, _ in info.value.problems]
    assert fields == ["step 0 right arm gripperAction", "step 2 right arm joint_pose"]


def test_a_rewritten_but_unchanged_bag_decodes_the_same(dataset_2014: Path,
                                                        tmp_path: Path) -> None:
    copy = tmp_path / "Action3.bag"
    _rewrite(_seed(dataset_2014, 3), copy, lambda m: m)
    shutil.copy(_seed(dataset_2014, 3), tmp_path / "orig.bag")
    a, b = read_action_bag(copy), read_action_bag(tmp_path / "orig.bag")
    for sa, sb in zip(a.steps, b.steps, strict=True):
        np.testing.assert_array_equal(sa.left.ee_pose, sb.left.ee_pose)
        assert sa.left.ref_frame == sb.left.ref_frame


def test_bags_decoded_ahead_in_two_processes_equal_the_ones_read_here(dataset_2014: Path,
                                                                      tmp_path: Path) -> None:
    from pipelines.importers.crowd2014 import importer

    bags = sorted(dataset_2014.glob("experiment1[0-9]/Action*.bag"))[: importer.PREFETCH_MIN_BAGS]
    bad = tmp_path / "Action1.bag"
    bad.write_bytes(b"not a bag")  # fails in the other process: left out, re-read by the caller
    paths = [*bags, bad]
    ahead = importer._prefetch_bags(paths)
    assert set(ahead) == set(bags)
    for p in bags:  # the same steps bit for bit (arrays inside: compared as their pickles)
        assert pickle.dumps(ahead[p]) == pickle.dumps(read_action_bag(p))
