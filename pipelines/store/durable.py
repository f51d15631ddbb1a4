"""The file-system calls of a commit, in one place: complete writes, fsyncs, renames.

Every call a commit makes goes through this module, each announced by its step name
(`STEPS`), so tests and `pbd bench store` inject faults where a real disk fails: a short
write, ENOSPC or EIO at any step (`inject`).

`fsync_all` and `fsync_dirs` fsync several files (directories) at once, one thread each: the
file system commits them in one journal transaction and the disk flushes once, so a commit of
N files waits for about one flush instead of N (measured on this project's ext4 / virtio disk:
a flush is 4-5 ms at p50, 12 ms at p99; two files fsynced in turn took twice one file's time,
at once about one file's). Every fsync is still made and checked: what is durable, and when,
is the same as fsyncing them in turn; only the waits overlap.

`fsync_commit` is an append's one flush wait (`log`, `ONE_FLUSH`): its segments and the
directories they were renamed into, all at once. `flush_waits` counts the waits every call
of this module made (a call that fsyncs several files at once is one wait), for the benchmarks.
"""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Final

__all__ = ["APPEND_STEPS", "STEPS", "create_file", "fsync", "fsync_all", "fsync_commit", "fsync_dir",
           "fsync_dirs", "inject", "rename", "write_all", "write_file"]

# the steps of a commit (see `log` and `compact`): a fault can be injected before any of them.
# A compaction makes all of `STEPS`, in this order (its fsynced manifest record is its commit
# point); an append makes `APPEND_STEPS`, in this order (`log`: the segments and the renames
# fsynced at once, one flush wait, are its commit point; with `ONE_FLUSH` False, the protocol
# before: segment_write, segment_fsync, manifest_write, rename, dir_fsync).
STEPS: Final = ("segment_write", "segment_fsync", "tmp_dir_fsync", "manifest_write",
                "manifest_fsync", "rename", "dir_fsync")
APPEND_STEPS: Final = ("segment_write", "manifest_write", "rename", "segment_fsync", "dir_fsync")

# True: an append fsyncs its segments and its directories at once after the renames, one flush
# wait (`log` module docstring); False: the segments first, then the directories (two waits; the
# protocol before, kept for `pbd bench store`'s A/B)
ONE_FLUSH = True

# the flush waits made so far by this process's calls of this module (benchmarks read the delta)
flush_waits = 0

# the hook: called with the step name before each step (raise OSError to fail it); and the
# write call itself, so a test can make it write fewer bytes than asked
_hook: Callable[[str], None] | None = None
_write: Callable[[int, memoryview], int] = os.write


def inject(hook: Callable[[str], None] | None = None,
           write: Callable[[int, memoryview], int] | None = None) -> None:
    """Install (or, without arguments, remove) a fault hook and a replacement `os.write`."""
    global _hook, _write
    _hook = hook
    _write = write or os.write


def _step(name: str) -> None:
    if _hook is not None:
        _hook(name)


def write_all(fd: int, data: bytes, step: str) -> None:
    """Write every byte of `data` (looping on short writes; a write of 0 bytes is an error).

    Raises:
        OSError: the write failed (ENOSPC, EFBIG under `ulimit -f`, EIO ...).
    """
    _step(step)
    view = memoryview(data)
    while view:
        n = _write(fd, view)
        if n <= 0:
            raise OSError(errno.EIO, f"write returned {n} with {len(view)} bytes to go")
        view = view[n:]


def write_file(path: Path, data: bytes) -> None:
    """Create `path` (it must not exist), write `data` completely and fsync it."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        write_all(fd, data, "segment_write")
        fsync(fd, "segment_fsync")
    finally:
        os.close(fd)


def _load_sync_file_range() -> Callable[[int], None] | None:
    """libc's `sync_file_range(fd, 0, 0, SYNC_FILE_RANGE_WRITE)` (Linux; None elsewhere)."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        f = libc.sync_file_range
    except (OSError, AttributeError):
        return None
    f.argtypes = [ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_uint]
    f.restype = ctypes.c_int

    def start(fd: int) -> None:
        f(fd, 0, 0, 2)  # SYNC_FILE_RANGE_WRITE; a failure is harmless (the fsync does it all)

    return start


# start a file's writeback (the disk writes, and ext4's block allocation, now: in the journal
# transaction that also holds the batch's renames) without waiting for it, so the one
# `fsync_commit` after the renames waits for one journal commit; only a hint, never relied on.
# Off: measured quietly (`pbd bench serve`, 50 concurrent crowd workers, 2 cores), it made the
# crowd app's edits wait far longer for their commit (edit p50 148.8 / p99 799.9 ms with it,
# 37.3 / 196.0 without; commit wait p50 61.2 against 14.3 ms): `sync_file_range` blocks while
# the device's queue is busy, and it is called by the writer holding the store's lock.
START_WRITEBACK = False
_start_writeback: Callable[[int], None] | bool | None = False  # False: not looked up yet


def create_file(path: Path, data: bytes) -> int:
    """Create `path` (it must not exist) and write `data` completely, starting its writeback
    (`START_WRITEBACK`); returns the open file descriptor (the caller fsyncs it, e.g. with
    others by `fsync_commit`, and closes it)."""
    global _start_writeback
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        write_all(fd, data, "segment_write")
    except BaseException:
        os.close(fd)
        raise
    if START_WRITEBACK:
        if _start_writeback is False:
            _start_writeback = _load_sync_file_range()
        if callable(_start_writeback):
            _start_writeback(fd)
    return fd


def fsync(fd: int, step: str) -> None:
    global flush_waits
    _step(step)
    flush_waits += 1
    os.fsync(fd)


# False: `fsync_all` fsyncs one file after the other (the protocol before; `pbd bench store`
# measures both in one run)
CONCURRENT_FSYNCS = True

_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    """In a forked child: the parent's threads do not exist there (a pool inherited would queue
    fsyncs no thread runs); the child makes its own on its first `fsync_all`."""
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def _fsync_pool() -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=8, thread_name_prefix="pbd-fsync")
        return _pool


def fsync_all(fds: Sequence[int], step: str) -> None:
    """fsync every file of `fds` at once (module docstring); returns when all are durable.

    The step is announced once per file, all before the first fsync (a fault injected at the
    k-th fails the call before any file is fsynced).

    Raises:
        OSError: the first failure (after every fsync started has finished: no thread is left
            touching a file the caller may roll back).
    """
    for _ in fds:
        _step(step)
    _fsync_at_once(fds)


def _fsync_at_once(fds: Sequence[int]) -> None:
    global flush_waits
    if not fds:
        return
    flush_waits += 1 if CONCURRENT_FSYNCS else len(fds)
    if len(fds) == 1 or not CONCURRENT_FSYNCS:
        for fd in fds:
            os.fsync(fd)
        return
    futures = [_fsync_pool().submit(os.fsync, fd) for fd in fds[1:]]
    failure: OSError | None = None
    try:
        if fds:
            os.fsync(fds[0])
    except OSError as err:
        failure = err
    for f in futures:
        try:
            f.result()
        except OSError as err:
            failure = failure or err
    if failure is not None:
        raise failure


def fsync_commit(fds: Sequence[int], dirs: Sequence[Path], *, recovery: bool = False) -> None:
    """An append's one flush wait: fsync the segments `fds` and the directories `dirs` (that
    they were renamed into) all at once (`fsync_all`); returns when every one is durable.

    Announces `segment_fsync` once per file, then `dir_fsync` once per directory, all before
    the first fsync (`recovery`: `recovery_fsync` for each, a writer making a dead writer's
    batch durable, no step of its own commit).

    Raises:
        OSError: the first failure (every fsync started has finished).
    """
    for _ in fds:
        _step("recovery_fsync" if recovery else "segment_fsync")
    for _ in dirs:
        _step("recovery_fsync" if recovery else "dir_fsync")
    dfds: list[int] = []
    try:
        for p in dirs:
            dfds.append(os.open(p, os.O_RDONLY))
        _fsync_at_once([*fds, *dfds])
    finally:
        for fd in dfds:
            os.close(fd)


def fsync_dir(path: Path, step: str = "dir_fsync") -> None:
    """fsync a directory so that renames and creations inside it are durable."""
    global flush_waits
    _step(step)
    flush_waits += 1
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dirs(paths: Sequence[Path], step: str = "dir_fsync") -> None:
    """fsync several directories at once (`fsync_all`), so that renames into them are durable."""
    fds: list[int] = []
    try:
        for p in paths:
            fds.append(os.open(p, os.O_RDONLY))
        fsync_all(fds, step)
    finally:
        for fd in fds:
            os.close(fd)


def rename(src: Path, dst: Path) -> None:
    """Move `src` to `dst` atomically, never replacing a file (FileExistsError if `dst` exists):
    a hard link then the unlink of `src` (a crash between leaves both; `dst` is the one)."""
    _step("rename")
    os.link(src, dst)
    os.unlink(src)
