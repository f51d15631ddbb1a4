"""The one atomic-write helper of the data directory: a file appears whole or not at all, and
survives a crash once the call returns.

The bytes go to a dot-prefixed temporary file beside the target (same file system, so the
rename is atomic; a suffix no reader's glob matches), which is fsynced, renamed over the target
(`os.replace`) and then the directory is fsynced so the rename itself is durable. On an error
the temporary file is removed and the target is untouched. Used by the derived tables
(`pipelines.resources.atomic_write_parquet`) and the report (`assets.report.write_report`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import overload

from pipelines.store.location import S3Location
from pipelines.store.manifest import fsync_dir

__all__ = ["TMP_SUFFIX", "atomic_write", "atomic_write_text", "temporary_for"]

TMP_SUFFIX = ".tmp-write"  # never matches a reader's *.parquet or *.html glob


def temporary_for(path: Path, suffix: str = TMP_SUFFIX) -> Path:
    """A fresh `.<stem>.<pid>.<uuid><suffix>` beside `path`, after removing the ones a killed
    earlier writer left (their pid is gone; a name without a pid: older than an hour). A live
    writer's temporary file is never removed."""
    for old in path.parent.glob(f".*{suffix}"):
        parts = old.name.removesuffix(suffix).rsplit(".", 2)  # [.stem, pid, uuid]
        pid = parts[1] if len(parts) == 3 else ""
        with contextlib.suppress(OSError):
            if pid.isdigit():
                if not Path(f"/proc/{pid}").exists():
                    old.unlink()
            elif time.time() - old.stat().st_mtime > 3600:
                old.unlink()
    return path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex}{suffix}")


@overload
def atomic_write(path: Path, write: Callable[[Path], object], *, suffix: str = TMP_SUFFIX) -> Path: ...
@overload
def atomic_write(path: S3Location, write: Callable[[Path], object], *,
                 suffix: str = TMP_SUFFIX) -> S3Location: ...
def atomic_write(path: Path | S3Location, write: Callable[[Path], object], *,
                 suffix: str = TMP_SUFFIX) -> Path | S3Location:
    """Make `path` by `write(tmp)` on a temporary file beside it, then fsync, rename, fsync the
    directory. Returns `path`. An `S3Location` (`s3://` data directory) is written to a local
    temporary file, then uploaded: an object appears whole or not at all, no rename needed."""
    if isinstance(path, S3Location):
        with tempfile.TemporaryDirectory(prefix="pbd-upload-") as d:
            tmp = Path(d) / path.name
            write(tmp)
            path.upload(tmp)
        return path
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_for(path, suffix)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    fsync_dir(path.parent)
    return path


@overload
def atomic_write_text(path: Path, text: str) -> Path: ...
@overload
def atomic_write_text(path: S3Location, text: str) -> S3Location: ...
def atomic_write_text(path: Path | S3Location, text: str) -> Path | S3Location:
    """`atomic_write` of a UTF-8 text."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
