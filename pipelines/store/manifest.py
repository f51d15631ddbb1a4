"""The manifest: the commit record of the log, one checksummed line per committed batch.

A batch is committed when its line is durable (appended and fsynced). Its files are renamed into
`events/` right after; a crash in between is rolled forward by the next writer (`recover`), and
readers ignore a batch whose files are not all in place yet (`visible_head`). A torn last line
(a crash while writing it) fails its checksum: the batch never committed, and `recover`
truncates the line away.

Line format: `<json>\\t<crc32 of the json, 8 hex digits>\\n`, the json being
`{"first": <seq>, "last": <seq>, "files": [<path relative to the data dir>, ...]}`.
"""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Commit", "append_commit", "fsync_dir", "read_commits", "tail_commits"]


@dataclass(frozen=True, slots=True)
class Commit:
    """One committed batch: its seq range and its files (relative to the data directory)."""

    first: int
    last: int
    files: tuple[str, ...]


def fsync_dir(path: Path) -> None:
    """fsync a directory so that renames and creations inside it are durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _encode(c: Commit) -> bytes:
    body = json.dumps({"first": c.first, "last": c.last, "files": list(c.files)},
                      separators=(",", ":")).encode()
    return body + b"\t" + f"{zlib.crc32(body):08x}".encode() + b"\n"


def _decode(line: bytes) -> Commit | None:
    body, sep, crc = line.rpartition(b"\t")
    if not sep or len(crc) != 8:
        return None
    try:
        if int(crc, 16) != zlib.crc32(body):
            return None
        d = json.loads(body)
        return Commit(int(d["first"]), int(d["last"]), tuple(d["files"]))
    except (ValueError, KeyError, TypeError):
        return None


def append_commit(path: Path, commit: Commit, *, durable: bool = True) -> int:
    """Append one line (fsynced when `durable`); return the manifest's new size in bytes."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, _encode(commit))
        if durable:
            os.fsync(fd)
        return os.fstat(fd).st_size
    finally:
        os.close(fd)


def read_commits(path: Path, offset: int = 0) -> tuple[list[Commit], int, bool]:
    """The commits from byte `offset` on.

    Returns:
        (commits, end offset of the last good line, whether bytes after it are torn/corrupt).
    """
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            data = f.read()
    except FileNotFoundError:
        return [], offset, False
    commits: list[Commit] = []
    pos = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        if nl < 0:
            return commits, offset + pos, True
        c = _decode(data[pos:nl])
        if c is None:
            return commits, offset + pos, True
        commits.append(c)
        pos = nl + 1
    return commits, offset + pos, False


def tail_commits(path: Path, n: int = 2) -> list[Commit]:
    """The last `n` good commits (readers: cheap even for a long manifest)."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return []
    chunk = 1 << 16
    while True:
        start = max(0, size - chunk)
        with open(path, "rb") as f:
            f.seek(start)
            data = f.read(size - start)
        lines = data.split(b"\n")
        if start > 0:
            lines = lines[1:]  # may be a partial line
        good = [c for c in (_decode(line) for line in lines if line) if c is not None]
        if len(good) >= n or start == 0:
            return good[-n:]
        chunk *= 4
