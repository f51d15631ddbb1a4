"""The manifest: the commit record of the log, one checksummed line per committed batch.

A line is written completely or not at all: `append_commit` loops on short writes and reads
the line back; on any failure the caller truncates the manifest back to its size before (see
`log`), so an error never leaves a line behind that a later reader could take for a commit.
A torn or corrupt LAST line (a crash or a failed write while writing it) fails its checksum:
that batch never committed, and the next writer truncates the line away. A bad line followed
by other lines is not a torn write but damage: `read_commits` raises `StoreCorrupted` and
nothing is truncated.

Line format: `<json>\\t<crc32 of the json, 8 hex digits>\\n`, the json being
`{"first": <seq>, "last": <seq>, "files": [<path relative to the data dir>, ...],
"sizes": [<bytes>, ...], "crc32": [<crc32 of the file>, ...]}` for a batch (sizes and crc32, one
per file, since the one-flush append (`log`): how recovery and readers tell a segment whose
rename became durable before its data, after a power loss, from the file written; lines
without them are read as before),
or `{"compact": <event type>, "first": <seq>, "last": <seq>, "events": <n>}` for a compaction
(`compact`): the type's segments whose seq ranges lie in first..last were merged into the one
file `events/event_type=<type>/part-<first>-<last>.parquet` holding their `n` events. A
compaction adds no seq; it changes which file holds a seq (`CommitIndex.compact`).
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
from pipelines.store.layout import PART_RE, part_name

__all__ = ["Commit", "CommitIndex", "Compaction", "Record", "append_commit", "contained", "fsync_dir",
           "read_commits", "tail_commits", "tail_records"]


@dataclass(frozen=True, slots=True)
class Commit:
    """One committed batch: its seq range and its files (relative to the data directory)."""

    first: int
    last: int
    files: tuple[str, ...]
    sizes: tuple[int, ...] = ()  # each file's size in bytes (empty: an older line)
    crcs: tuple[int, ...] = ()  # each file's crc32 (empty: an older line)


@dataclass(frozen=True, slots=True)
class Compaction:
    """One committed compaction: `event_type`'s segments within seqs first..last now live in
    the one file `file` (relative to the data directory), which holds `events` events."""

    event_type: str
    first: int
    last: int
    events: int

    @property
    def file(self) -> str:
        return f"events/event_type={self.event_type}/{part_name(self.first, self.last)}"

    @property
    def files(self) -> tuple[str, ...]:  # (as a batch's: what must be in place)
        return (self.file,)


Record = Commit | Compaction


def _encode(c: Record) -> bytes:
    if isinstance(c, Compaction):
        d: dict = {"compact": c.event_type, "first": c.first, "last": c.last, "events": c.events}
    else:
        d = {"first": c.first, "last": c.last, "files": list(c.files)}
        if c.sizes:
            d["sizes"], d["crc32"] = list(c.sizes), list(c.crcs)
    body = json.dumps(d, separators=(",", ":")).encode()
    return body + b"\t" + f"{zlib.crc32(body):08x}".encode() + b"\n"


def _decode(line: bytes) -> Record | None:
    body, sep, crc = line.rpartition(b"\t")
    if not sep or len(crc) != 8:
        return None
    try:
        if int(crc, 16) != zlib.crc32(body):
            return None
        d = json.loads(body)
        if "compact" in d:
            t, first, last, n = d["compact"], d["first"], d["last"], d["events"]
            if not (isinstance(t, str) and t.isidentifier() and isinstance(first, int)
                    and isinstance(last, int) and isinstance(n, int) and 1 <= first < last
                    and 1 <= n <= last - first + 1):
                return None
            return Compaction(t, first, last, n)
        files = d["files"]
        if not (isinstance(files, list) and files and all(isinstance(f, str) for f in files)):
            return None
        first, last = d["first"], d["last"]
        if not (isinstance(first, int) and isinstance(last, int) and 1 <= first <= last):
            return None
        sizes, crcs = d.get("sizes", []), d.get("crc32", [])
        if not (isinstance(sizes, list) and isinstance(crcs, list)
                and len(sizes) == len(crcs) and len(sizes) in (0, len(files))
                and all(isinstance(v, int) and v >= 0 for v in sizes + crcs)):
            return None
        return Commit(first, last, tuple(files), tuple(sizes), tuple(crcs))
    except (ValueError, KeyError, TypeError, RecursionError):
        return None


def append_commit(path: Path, commit: Record, *, durable_line: bool = True) -> int:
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
                 ) -> tuple[list[Record], int, bool]:
    """The records (batches and compactions) from byte `offset` on.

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
    commits: list[Record] = []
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
    """The last `n` good batch commits (readers: cheap even for a long manifest)."""
    return [r for r in tail_records(path, n) if isinstance(r, Commit)][-n:]


def tail_records(path: Path, n: int = 2) -> list[Record]:
    """The good records from the `n`-th last batch commit on (the compactions after it too)."""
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
        good: list[Record] = []  # from the end back to the n-th batch commit
        batches = 0
        for line in reversed(lines):
            c = _decode(line) if line else None
            if c is not None:
                good.append(c)
                batches += isinstance(c, Commit)
                if batches == n:
                    return good[::-1]
        if start == 0:
            return good[::-1]
        chunk *= 4


class CommitIndex:
    """The committed batches in seq order, compact (two int64 per batch, the files of a
    one-file batch stored once per distinct folder): which files hold a given seq. Compactions
    (`compact`) map a folder's batch files within a merged range to the merged file."""

    __slots__ = ("_firsts", "_folder_of", "_folders", "_lasts", "_merged", "_multi")

    def __init__(self) -> None:
        self._firsts = array("q")
        self._lasts = array("q")
        self._folder_of = array("i")  # index into _folders, -1: several files (in _multi)
        self._folders: list[str] = []
        self._multi: dict[int, tuple[str, ...]] = {}
        # folder -> the merged ranges (firsts, lasts), sorted and disjoint
        self._merged: dict[str, tuple[list[int], list[int]]] = {}

    def compact(self, c: Compaction) -> None:
        """Record a compaction: a range containing earlier merged ranges replaces them."""
        folder = c.file.rpartition("/")[0]
        firsts, lasts = self._merged.setdefault(folder, ([], []))
        i = bisect.bisect_left(firsts, c.first)
        j = i
        while j < len(firsts) and lasts[j] <= c.last:
            j += 1
        firsts[i:j], lasts[i:j] = [c.first], [c.last]

    def merged(self, folder: str) -> list[tuple[int, int]]:
        """The merged ranges of a folder (`events/event_type=<T>`), in seq order."""
        firsts, lasts = self._merged.get(folder, ([], []))
        return list(zip(firsts, lasts, strict=True))

    def merged_by_type(self) -> dict[str, list[tuple[int, int]]]:
        """Event type -> its merged ranges, for every type a compaction touched."""
        return {folder.rpartition("=")[2]: self.merged(folder) for folder in self._merged}

    def resolve(self, rel: str, first: int, last: int) -> str:
        """The file that now holds batch first..last's rows of `rel`: `rel`, or the merged file
        whose range contains the batch's."""
        folder = rel.rpartition("/")[0]
        m = self._merged.get(folder)
        if m is None:
            return rel
        i = bisect.bisect_right(m[0], first) - 1
        if i >= 0 and m[1][i] >= last:
            return f"{folder}/{part_name(m[0][i], m[1][i])}"
        return rel

    def batch_files(self, i: int) -> tuple[str, ...]:
        """Batch `i`'s files as written (before any compaction)."""
        k = self._folder_of[i]
        return self._multi[i] if k < 0 else (
            f"{self._folders[k]}/{part_name(self._firsts[i], self._lasts[i])}",)

    def live_files_since(self, seq: int) -> dict[str, None]:
        """The files (as they are now, compactions applied) holding the batches after `seq`."""
        out: dict[str, None] = {}
        for i in range(bisect.bisect_right(self._lasts, seq), len(self._firsts)):
            first, last = self._firsts[i], self._lasts[i]
            out.update(dict.fromkeys(self.resolve(r, first, last) for r in self.batch_files(i)))
        return out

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
            first, last = self._firsts[i], self._lasts[i]
            out.update(dict.fromkeys(self.resolve(r, first, last) for r in self.batch_files(i)))
        return list(out)


def contained(names: Iterable[str]) -> tuple[list[tuple[int, int, str]], list[str]]:
    """Split one folder's segment names into the live ones ((first, last, name), seq order)
    and the ones whose seq range lies inside another's (merged by a compaction: never read)."""
    parsed = []
    for name in names:
        m = PART_RE.match(name)
        if m:
            parsed.append((int(m.group(1)), -int(m.group(2)), name))
    parsed.sort()
    live: list[tuple[int, int, str]] = []
    inside: list[str] = []
    reach = 0  # the last seq of the live files so far
    for first, neg_last, name in parsed:
        if -neg_last <= reach:
            inside.append(name)
        else:
            live.append((first, -neg_last, name))
            reach = -neg_last
    return live, inside


