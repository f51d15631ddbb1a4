"""The file-system calls of a commit, in one place: complete writes, fsyncs, renames.

Every call a commit makes goes through this module, each announced by its step name
(`STEPS`), so tests and `pbd bench store` inject faults where a real disk fails: a short
write, ENOSPC or EIO at any step (`inject`).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Final

__all__ = ["APPEND_STEPS", "STEPS", "fsync", "fsync_dir", "inject", "rename", "write_all",
           "write_file"]

# the steps of a commit, in order (see `log` and `compact`): a fault can be injected before
# any of them. An append makes `APPEND_STEPS` (its durable renames are its commit point); a
# compaction all of them (its fsynced manifest record is).
STEPS: Final = ("segment_write", "segment_fsync", "tmp_dir_fsync", "manifest_write",
                "manifest_fsync", "rename", "dir_fsync")
APPEND_STEPS: Final = tuple(s for s in STEPS if s not in ("tmp_dir_fsync", "manifest_fsync"))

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


def fsync(fd: int, step: str) -> None:
    _step(step)
    os.fsync(fd)


def fsync_dir(path: Path, step: str = "dir_fsync") -> None:
    """fsync a directory so that renames and creations inside it are durable."""
    _step(step)
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def rename(src: Path, dst: Path) -> None:
    """Move `src` to `dst` atomically, never replacing a file (FileExistsError if `dst` exists):
    a hard link then the unlink of `src` (a crash between leaves both; `dst` is the one)."""
    _step("rename")
    os.link(src, dst)
    os.unlink(src)
