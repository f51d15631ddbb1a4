"""Derived-table I/O at bounded memory: partitions streamed into one file one at a time (the
others kept), column and distinct reads, and the memory release between assets."""

from __future__ import annotations

import gc
import weakref

import polars as pl
import pytest

from assets.memory import JEMALLOC_CONF_VAR, jemalloc_return_at_once, release
from pipelines.resources import EventStoreResource


def _part(action: str, n: int) -> pl.DataFrame:
    return pl.DataFrame(
        {"action_id": [action] * n, "demo_id": [f"{action}-d{i}" for i in range(n)], "v": range(n)}
    )


def test_partitions_are_streamed_one_at_a_time_and_the_others_kept(tmp_path):
    store = EventStoreResource(data_dir=str(tmp_path))
    path, rows, head = store.write_partitions("t", "action_id", {"a": _part("a", 3), "b": _part("b", 2)})
    assert rows == 5 and head.height == 5
    previous: list[weakref.ref] = []
    held = []

    def built():
        for key, n in (("b", 4), ("c", 1)):
            held.append([r() is not None for r in previous])  # is an earlier partition alive?
            frame = _part(key, n)
            previous.append(weakref.ref(frame))
            yield key, frame
            del frame

    path, rows, head = store.write_partitions("t", "action_id", built())
    out = pl.read_parquet(path).sort("action_id", "v")
    assert rows == out.height == 3 + 4 + 1  # a kept, b replaced, c added
    assert out.group_by("action_id").len().sort("action_id").rows() == [("a", 3), ("b", 4), ("c", 1)]
    assert out.schema == _part("a", 1).schema
    assert head.height == 8 and head["action_id"][0] == "b"  # the fresh partitions come first
    assert held == [[], [False]]  # "b" was written and dropped before "c" was built


def test_a_partition_given_twice_or_with_unknown_columns_writes_nothing(tmp_path):
    store = EventStoreResource(data_dir=str(tmp_path))
    store.write_partitions("t", "action_id", {"a": _part("a", 2)})
    before = pl.read_parquet(store.derived_path("t"))
    with pytest.raises(ValueError, match="'b' given twice"):
        store.write_partitions("t", "action_id", iter([("b", _part("b", 1)), ("b", _part("b", 1))]))
    with pytest.raises(ValueError, match=r"columns \['extra'\]"):
        store.write_partitions(
            "t", "action_id", iter([("b", _part("b", 1)), ("c", _part("c", 1).with_columns(extra=1))])
        )
    assert pl.read_parquet(store.derived_path("t")).equals(before)
    assert [p.name for p in store.derived_dir.iterdir()] == ["t.parquet"]  # no temp file left


def test_kept_rows_of_an_older_schema_are_aligned_to_the_new_one(tmp_path):
    store = EventStoreResource(data_dir=str(tmp_path))
    store.write_derived("t", _part("a", 2).drop("v").with_columns(old=pl.lit(1)))
    path, rows, _head = store.write_partitions("t", "action_id", {"b": _part("b", 2)})
    out = pl.read_parquet(path)
    assert out.columns == ["action_id", "demo_id", "v"] and rows == 4
    assert out.filter(pl.col("action_id") == "a")["v"].null_count() == 2


def test_read_derived_columns_and_distinct(tmp_path):
    store = EventStoreResource(data_dir=str(tmp_path))
    store.write_derived("t", pl.concat([_part("a", 3), _part("a", 3), _part("b", 2)]))
    cols = store.read_derived("t", columns=["v", "action_id"], rows=pl.col("v") > 0)
    assert cols.columns == ["v", "action_id"] and cols.height == 2 * 2 + 1
    d = store.read_derived("t", columns=["action_id", "demo_id"], distinct=True).sort("demo_id")
    assert d.height == 5 and d["demo_id"].to_list() == ["a-d0", "a-d1", "a-d2", "b-d0", "b-d1"]


def test_release_collects_garbage_and_the_jemalloc_setting_is_parsed(monkeypatch):
    class Cycle:
        def __init__(self) -> None:
            self.me = self

    Cycle()
    assert isinstance(release(), bool)
    assert not [o for o in gc.get_objects() if isinstance(o, Cycle)]
    monkeypatch.setenv(JEMALLOC_CONF_VAR, "dirty_decay_ms:500,muzzy_decay_ms:1000")
    assert not jemalloc_return_at_once()
    monkeypatch.setenv(
        JEMALLOC_CONF_VAR, "dirty_decay_ms:500,muzzy_decay_ms:1000,dirty_decay_ms:0,muzzy_decay_ms:0"
    )
    assert jemalloc_return_at_once()
