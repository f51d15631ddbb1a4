"""The pose library's file cache (`robots.reachability.library`): a library loaded from the
cache is the library built from scratch, array for array, so every answer that uses it is the
same; a broken or unwritable cache only costs a rebuild; each limit set has its own entry."""

from __future__ import annotations

import numpy as np
import pytest

from robots import load_robot
from robots.reachability import library

COLUMNS = (0, 2)  # PR2: pan and upper-arm roll, the free values of its search


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PBD_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(library, "_CACHE", {})  # no in-process hit
    return tmp_path / "cache"


def _same(a: library.PoseLibrary, b: library.PoseLibrary) -> None:
    np.testing.assert_array_equal(a.table, b.table)
    np.testing.assert_array_equal(a.origin, b.origin)
    np.testing.assert_array_equal(a.free, b.free)
    assert a.d_ee == b.d_ee


def test_a_library_loaded_from_the_cache_is_the_built_one(cache) -> None:
    arm = load_robot("pr2").arm("right")
    built = library.pose_library(arm, COLUMNS, 0.18)
    files = list(cache.glob("pose-library-*.npz"))
    assert len(files) == 1
    library._CACHE.clear()
    loaded = library.pose_library(arm, COLUMNS, 0.18)
    assert loaded is not built
    _same(loaded, built)
    _same(loaded, library._build(arm, COLUMNS, 0.18))
    R = np.repeat(np.eye(3)[None], 4, axis=0)
    p = np.array([[0.6, -0.2, 0.0], [0.5, 0.1, 0.2], [0.7, -0.4, -0.1], [3.0, 0.0, 0.0]])
    np.testing.assert_array_equal(loaded.guesses(R, p, 3), built.guesses(R, p, 3))


def test_each_limit_set_and_arm_has_its_own_entry(cache) -> None:
    soft = load_robot("pr2").arm("right")
    hard = load_robot("pr2", limits="hard").arm("right")
    left = load_robot("pr2").arm("left")
    keys = {library._key(a, COLUMNS, 0.18) for a in (soft, hard, left)}
    keys.add(library._key(soft, (0,), 0.18))
    keys.add(library._key(soft, COLUMNS, 0.19))
    assert len(keys) == 5


def test_a_broken_cache_file_is_rebuilt_and_replaced(cache) -> None:
    arm = load_robot("pr2").arm("right")
    cache.mkdir(parents=True)
    path = cache / f"pose-library-{library._key(arm, COLUMNS, 0.18)}.npz"
    path.write_bytes(b"not a numpy file")
    lib = library.pose_library(arm, COLUMNS, 0.18)
    _same(lib, library._build(arm, COLUMNS, 0.18))
    library._CACHE.clear()
    _same(library.pose_library(arm, COLUMNS, 0.18), lib)  # the file now holds the library
    assert not list(cache.glob(".pose-library-*"))  # no temporary file left behind


def test_an_unwritable_or_disabled_cache_only_costs_a_rebuild(tmp_path, monkeypatch) -> None:
    arm = load_robot("pr2").arm("right")
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would be")
    monkeypatch.setattr(library, "_CACHE", {})
    monkeypatch.setenv("PBD_CACHE_DIR", str(blocker / "cache"))
    _same(library.pose_library(arm, COLUMNS, 0.18), library._build(arm, COLUMNS, 0.18))
    monkeypatch.setenv("PBD_CACHE_DIR", "")
    assert library.cache_dir() is None
    library._CACHE.clear()
    _same(library.pose_library(arm, COLUMNS, 0.18), library._build(arm, COLUMNS, 0.18))
