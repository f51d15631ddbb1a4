"""The manifest: the commit record of the log, one checksummed line per committed batch.

A line is written completely or not at all: `append_commit` loops on short writes and reads
the line back; on any failure the caller truncates the manifest back to its size before (see
`log`), so an error never leaves a line behind that a later reader could take for a commit.
A torn or corrupt LAST line (a crash or a failed write while writing it) fails its checksum:
that batch never committed, and the next writer truncates the line away. A bad line followed
by other lines is not a torn write but damage: `read_commits` raises `StoreCorrupted` and
nothing is truncated.

Line format: `<json>\\t<crc32 of the json, 8 hex digits>\\n`, the json being
`{"first": <seq>, "last": <seq>, "files": [<path relative to the data dir>, ...]}`.
"""

from __future__ import annotations

import bisect
import json
import os
import zlib
from array import array
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from pipelines.store import durable
from pipelines.store.durable import fsync_dir
from pipelines.store.errors import StoreCorrupted
from pipelines.store.layout import part_name

__all__ = ["Commit", "CommitIndex", "append_commit", "fsync_dir", "read_commits", "tail_commits"]


@dataclass(frozen=True, slots=True)
class Commit:
    """One committed batch: its seq range and its files (relative to the data directory)."""

    first: int
    last: int
    files: tuple[str, ...]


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
        files = d["files"]
        if not (isinstance(files, list) and files and all(isinstance(f, str) for f in files)):
            return None
        first, last = d["first"], d["last"]
        if not (isinstance(first, int) and isinstance(last, int) and 1 <= first <= last):
            return None
        return Commit(first, last, tuple(files))
    except (ValueError, KeyError, TypeError, RecursionError):
        return None


def append_commit(path: Path, commit: Commit, *, durable_line: bool = True) -> int:
    """Append one line completely, fsynced when `durable_line`, and read it back.

    Returns:
        The manifest's size in bytes after the line.

    Raises:
        OSError: a failed write, fsync or read-back; the caller truncates the manifest back.
    """
    data = _encode(commit)
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        durable.write_all(fd, data, "manifest_write")
        end = os.fstat(fd).st_size
        if durable_line:
            durable.fsync(fd, "manifest_fsync")
        if os.pread(fd, len(data), end - len(data)) != data:
            raise OSError(5, f"{path}: the commit line did not read back as written")
        return end
    finally:
        os.close(fd)


def read_commits(path: Path, offset: int = 0, *, starts: list[int] | None = None
                 ) -> tuple[list[Commit], int, bool]:
    """The commits from byte `offset` on.

    Args:
        starts: if given, receives the byte offset of each returned commit's line.

    Returns:
        (commits, end offset of the last good line, whether the last line is torn/corrupt).

    Raises:
        StoreCorrupted: a bad line with more lines after it (damage, not a torn write).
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
        c = _decode(data[pos:nl]) if nl >= 0 else None
        if c is None:
            if nl >= 0 and nl + 1 < len(data):
                raise StoreCorrupted(
                    f"{path}: line at byte {offset + pos} is not a valid commit record but more "
                    "lines follow it (the manifest was damaged, not torn by a crash); nothing "
                    "was changed: restore the file from a backup")
            return commits, offset + pos, True
        if starts is not None:
            starts.append(offset + pos)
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


class CommitIndex:
    """The committed batches in seq order, compact (two int64 per batch, the files of a
    one-file batch stored once per distinct folder): which files hold a given seq."""

    __slots__ = ("_firsts", "_folder_of", "_folders", "_lasts", "_multi")

    def __init__(self) -> None:
        self._firsts = array("q")
        self._lasts = array("q")
        self._folder_of = array("i")  # index into _folders, -1: several files (in _multi)
        self._folders: list[str] = []
        self._multi: dict[int, tuple[str, ...]] = {}

    def __len__(self) -> int:
        return len(self._firsts)

    def add(self, commits: Iterable[Commit]) -> None:
        for c in commits:
            i = len(self._firsts)
            self._firsts.append(c.first)
            self._lasts.append(c.last)
            folder = c.files[0].rpartition("/")[0]
            if len(c.files) == 1 and c.files[0] == f"{folder}/{part_name(c.first, c.last)}":
                try:
                    k = self._folders.index(folder)
                except ValueError:
                    k = len(self._folders)
                    self._folders.append(folder)
                self._folder_of.append(k)
            else:
                self._folder_of.append(-1)
                self._multi[i] = c.files

    def files_holding(self, seqs: Iterable[int]) -> list[str]:
        """The files of the batches holding these seqs (relative paths, each once)."""
        out: dict[str, None] = {}
        for s in sorted(set(seqs)):
            i = bisect.bisect_right(self._firsts, s) - 1
            if i < 0 or s > self._lasts[i]:
                continue
            k = self._folder_of[i]
            files = self._multi[i] if k < 0 else (
                f"{self._folders[k]}/{part_name(self._firsts[i], self._lasts[i])}",)
            out.update(dict.fromkeys(files))
        return list(out)


