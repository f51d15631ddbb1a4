"""Handing freed memory back to the operating system between assets.

The whole graph runs in one process (`pbd materialize`, the sensor's runs), so what an asset
freed but the allocators kept counts against the next one: the process's peak RSS is the sum of
what each heap retained. Three heaps are involved:

- Python objects (pymalloc arenas, freed when empty) and NumPy buffers (glibc malloc):
  `release()` runs a full garbage collection and `malloc_trim(0)`, which returns the free pages
  of every glibc arena (not only the top of the heap).
- Polars' buffers (its bundled jemalloc, symbols prefixed and not exported, so it cannot be
  purged from here): jemalloc returns freed pages after its decay time (polars sets 0.5 s
  dirty, 1 s muzzy, and decay runs only while jemalloc allocates). `JEMALLOC_RETURN_AT_ONCE`
  in `JEMALLOC_CONF_VAR` makes it return them at once (polars appends the variable's value to
  its own defaults, and the last setting wins); jemalloc reads it when polars is first
  imported, so a process that wants it must set it before that (the benchmark's child
  processes do, see `pbd.benchmarks.study`; `jemalloc_return_at_once()` tells whether the running
  process has it). Measured: a 30 M-row frame freed leaves RSS at its peak with polars'
  defaults and back to the baseline with `JEMALLOC_RETURN_AT_ONCE`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
from collections.abc import Iterator

__all__ = [
    "JEMALLOC_CONF_VAR",
    "JEMALLOC_RETURN_AT_ONCE",
    "frozen_heap",
    "jemalloc_return_at_once",
    "release",
]

JEMALLOC_CONF_VAR = "_RJEM_MALLOC_CONF"  # polars' jemalloc is built with the `_rjem_` prefix
JEMALLOC_RETURN_AT_ONCE = "dirty_decay_ms:0,muzzy_decay_ms:0"

_LIBC: list[object] = []


def _malloc_trim() -> bool:
    if not _LIBC:
        try:
            _LIBC.append(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6"))
        except OSError:
            _LIBC.append(None)
    libc = _LIBC[0]
    trim = getattr(libc, "malloc_trim", None) if libc is not None else None
    if trim is None:  # not glibc (musl, macOS): nothing to trim
        return False
    trim(0)
    return True


def release() -> bool:
    """Collect garbage and give glibc's free pages back to the OS; True when trimmed."""
    gc.collect()
    return _malloc_trim()


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Within: the objects alive on entry (the imported modules, Dagster's definitions and
    instance: some 300,000) are left out of every garbage collection (`gc.freeze`), so the
    `release()` between assets and the collector's own full passes scan only what the assets
    made. Measured: a full collection after importing the graph cost 0.2 s of CPU fresh and up
    to ~0.6 s late in a run, ~10 ms frozen. Reference cycles among the frozen objects are not
    collected until the exit (`gc.unfreeze`); they are the run's long-lived objects anyway."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def jemalloc_return_at_once() -> bool:
    """Whether this process's environment asks polars' jemalloc to return freed pages at once
    (effective only when it was set before polars was imported)."""
    conf = os.environ.get(JEMALLOC_CONF_VAR, "")
    opts = dict(kv.split(":", 1) for kv in conf.split(",") if ":" in kv)  # the last setting wins
    return opts.get("dirty_decay_ms") == "0" and opts.get("muzzy_decay_ms") == "0"
