"""Derived-table writes remove the temporaries a killed materialize left (issue 12)."""

from __future__ import annotations

import os
import time

import polars as pl

from pipelines.resources import atomic_write_parquet


def test_a_later_write_removes_leftovers_of_dead_runs_and_keeps_live_ones(tmp_path):
    d = tmp_path / "derived"
    d.mkdir()
    dead = d / ".coverage.999999999.0123abcd.tmp-write"  # no such pid: a kill -9 left it
    live = d / f".coverage.{os.getpid()}.4567cdef.tmp-write"  # a running writer's
    old_style = d / ".coverage.89abcdef0123.tmp-write"  # before pids were in the name
    fresh_old_style = d / ".matrix.fedcba987654.tmp-write"
    for p in (dead, live, old_style, fresh_old_style):
        p.write_bytes(b"x")
    hour_ago = time.time() - 7200
    os.utime(old_style, (hour_ago, hour_ago))
    atomic_write_parquet(pl.DataFrame({"a": [1]}), d / "coverage.parquet")
    assert sorted(p.name for p in d.iterdir()) == sorted(
        ["coverage.parquet", live.name, fresh_old_style.name])
