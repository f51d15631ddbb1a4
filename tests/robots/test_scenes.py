"""Scenes: the 2014 tabletop's numbers recomputed from the data; the PbD+A Fetch setup."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_model.errors import ValidationError
from pbd_model.landmarks import dimension_distances
from robots import pbda, scenes


@pytest.mark.realdata
def test_the_2014_table_height_and_region_are_what_the_data_says(dataset_2014):
    # experimentTesting/task*/objects/ holds the 30 physical-test layouts: copies of test scenario
    # files (their notes.txt names the source), so they are left out of the count and checked
    # to be copies instead.
    copies = sorted(dataset_2014.glob("experimentTesting/**/Action*.txt"))
    sources = [p for p in dataset_2014.glob("**/Action*.txt") if "experimentTesting" not in p.parts]
    assert len(copies) == 30
    contents = {p.read_text().strip() for p in sources}
    assert all(c.read_text().strip() in contents for c in copies)
    rows = []
    for path in sources:
        for line in path.read_text().splitlines():
            if line.strip():
                rows.append([float(v) for v in line.split(",")])
    a = np.array(rows)
    assert len(a) == 4450
    assert np.abs(a[:, 3:5]).max() == 0.0  # upright boxes: bottom = z - h/2
    bottoms = np.unique(np.round(a[:, 2] - a[:, 9] / 2, 6))
    assert len(bottoms) == 5
    assert np.median(bottoms) == pytest.approx(scenes.TABLE_2014_HEIGHT_M, abs=1e-6)
    assert np.ptp(bottoms) / 2 < scenes.TABLE_2014_TOLERANCE_M
    # every sampled centre stands on the table; its far and left edges are the largest centres
    table = scenes.tabletop_2014().surfaces[0]
    assert table.covers(a[:, :2]).all()
    assert 0.0 <= scenes.TABLE_2014_X_M[1] - a[:, 0].max() < 0.01
    assert 0.0 <= scenes.TABLE_2014_Y_M[1] - a[:, 1].max() < 0.01
    # the footprints reach further (documented, not used: sampled boxes overhang the table)
    yaw = 2 * np.arctan2(a[:, 5], a[:, 6])
    hx = np.abs(np.cos(yaw)) * a[:, 7] / 2 + np.abs(np.sin(yaw)) * a[:, 8] / 2
    hy = np.abs(np.sin(yaw)) * a[:, 7] / 2 + np.abs(np.cos(yaw)) * a[:, 8] / 2
    np.testing.assert_allclose([(a[:, 0] - hx).min(), (a[:, 0] + hx).max(), (a[:, 1] - hy).min(),
                                (a[:, 1] + hy).max()], [0.2242, 1.1052, -0.6074, 0.7389], atol=1e-4)


@pytest.mark.realdata
def test_the_2014_table_footprint_is_consistent_with_what_the_seeds_did_on_the_robot(dataset_2014):
    """The near and right edges (module docstring): the seeds' demonstration-time objects and seed
    2's placed plate stand on the table; every seed tool point below the table top is off it."""
    from pbd_model.geometry import quat_rotate
    from pipelines.simulate.seeds import PR2_TOOL_OFFSET_M, seeds_2014

    table = scenes.tabletop_2014().surfaces[0]
    low = []
    for seed in seeds_2014(dataset_2014):
        assert table.covers(seed.scene_poses[:, :2]).all()
        for og in seed.goal.objects:
            if og.region.frame == "base":
                assert table.covers(og.region.centre[:2]).all()  # where the seed put its objects
        T = seed.arrays.resolve(seed.scene_poses[None])[0]
        tool = T[:, :3] + quat_rotate(T[:, 3:], np.array([PR2_TOOL_OFFSET_M, 0.0, 0.0]))
        below = tool[:, 2] < table.height_m - table.tolerance_m
        assert not table.covers(tool[below, :2]).any()
        low += tool[below].tolist()
    # seed 1's parked left arm is the one tool point below the top; the near edge is between it
    # and seed 2's placement at x 0.392 m
    low = np.array(low)
    np.testing.assert_allclose(low, np.tile([0.323, 0.651, 0.572], (len(low), 1)), atol=2e-3)
    assert low[0, 0] + 0.01 < scenes.TABLE_2014_X_M[0] < 0.392

def test_the_pbda_setup_has_the_papers_dimensions():
    b, surface = scenes.pbda_bin("right")
    assert b.dims_m == (0.47, 0.32, 0.20) and b.bottom_m == surface.height_m == 0.365
    assert b.xy_m[1] < 0  # to the robot's right
    table = scenes.pbda_table()
    assert table.height_m == 0.745
    box = scenes.box("b", (0.7, 0.0))
    np.testing.assert_allclose(box.dims, [0.075, 0.065, 0.07])
    assert box.pose[2] - box.dims[2] / 2 == pytest.approx(0.745)


def test_boxes_are_ten_cm_apart_left_to_right():
    ys = [o.pose[1] for o in scenes.pbda_boxes(3)]
    np.testing.assert_allclose(np.diff(ys), [-0.10, -0.10])


def test_the_bath_toy_matches_a_box_landmark_but_is_not_a_box():
    toy = scenes.bath_toy("toy", (0.7, 0.1))
    d = dimension_distances(toy.dims, np.array(scenes.BOX_DIMS_M))[0, 0]
    assert d < 0.075
    assert len(toy.parts) == 2
    corners = toy.corners_base()
    assert corners[:, 2].min() == pytest.approx(0.745) and corners[:, 2].max() == pytest.approx(0.745 + 0.085)


def test_objects_dropped_in_the_bin_stack_and_objects_on_the_table_rest_on_it():
    scene = pbda.start_scene(1, "target")
    b = scene.bin("bin_right")
    assert scene.support_height(b.xy_m) == pytest.approx(b.floor_m)
    assert scene.support_height((0.7, 0.1)) == pytest.approx(0.745 + 0.07)  # on top of box1
    assert scene.support_height((0.7, 0.3)) == pytest.approx(0.745)
    assert scene.support_height((-1.0, 0.0)) == 0.0


def test_the_scenes_reject_bad_input():
    with pytest.raises(Exception, match="dims"):
        scenes.SceneObject("x", np.array([0.1, -0.1, 0.1]), np.array([0, 0, 0, 0, 0, 0, 1.0]))
    with pytest.raises(Exception, match="used more than once"):
        twins = (scenes.box("a", (0.7, 0)), scenes.box("a", (0.7, 0.1)))
        scenes.Scene("s", (scenes.pbda_table(),), (), twins)
    with pytest.raises(Exception, match="side"):
        scenes.pbda_bin("up")


def test_the_2014_strata_are_the_generators_per_file_targets():
    # issue 11 item 2: Action 1 (files 1-5), Action 2 (6-10), Action 3 (11-15)
    assert [scenes.stratum_2014(k) for k in range(1, 6)] == [2, 1, 3, 1, 2]
    assert [scenes.stratum_2014(k) for k in range(6, 11)] == [4, 2, 3, 5, 1]
    assert [scenes.stratum_2014(k) for k in range(11, 16)] == [3, 1, 2, 5, 4]
    assert scenes.stratum_2014(np.int64(9)) == 5
    for bad in (0, 16, -1, 2.0, "3", True, None):
        with pytest.raises(ValidationError, match="file_index"):
            scenes.stratum_2014(bad)
