"""In-process progress callbacks: assets report (asset, rows, seconds) when they finish, and a
caller running the graph in this process (`pbd materialize`, `pbd bench study`) may listen."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["listening", "notify"]

_LISTENERS: list[Callable[[str, int, float], None]] = []


def notify(asset: str, rows: int, seconds: float) -> None:
    for fn in list(_LISTENERS):
        fn(asset, rows, seconds)


@contextmanager
def listening(fn: Callable[[str, int, float], None]) -> Iterator[None]:
    _LISTENERS.append(fn)
    try:
        yield
    finally:
        _LISTENERS.remove(fn)
