"""In-process progress callbacks: assets report (asset, rows, seconds) when they finish, and
work done inside a long asset (`tick`: reachability's (demonstration, scenario) pairs), and a
caller running the graph in this process (`pbd materialize`, `pbd bench study`) may listen."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["computing", "listening", "notify", "report_compute", "tick"]

_LISTENERS: list[Callable[[str, int, float], None]] = []
_TICKS: list[Callable[[str, int, str], None]] = []
_COMPUTE: list[Callable[[str, dict], None]] = []


def notify(asset: str, rows: int, seconds: float) -> None:
    for fn in list(_LISTENERS):
        fn(asset, rows, seconds)


def tick(asset: str, done: int, unit: str) -> None:
    """`done` more `unit`s of `asset` are finished (e.g. 5,000 pairs of reachability)."""
    for fn in list(_TICKS):
        fn(asset, done, unit)


def report_compute(asset: str, info: dict) -> None:
    """Where `asset` computed: {"compute": how, "workers": {address: usage}} (the Dask workers'
    CPU seconds and peak RSS, `assets.matrix.worker_usage`)."""
    for fn in list(_COMPUTE):
        fn(asset, info)


@contextmanager
def computing(fn: Callable[[str, dict], None]) -> Iterator[None]:
    """Listen to `report_compute` (`pbd bench study --dask`)."""
    _COMPUTE.append(fn)
    try:
        yield
    finally:
        _COMPUTE.remove(fn)


@contextmanager
def listening(
    fn: Callable[[str, int, float], None], on_tick: Callable[[str, int, str], None] | None = None
) -> Iterator[None]:
    _LISTENERS.append(fn)
    if on_tick is not None:
        _TICKS.append(on_tick)
    try:
        yield
    finally:
        _LISTENERS.remove(fn)
        if on_tick is not None:
            _TICKS.remove(on_tick)
