"""Removing the segments a compaction merged, so that a reader listing the folders at the same
time never misses an event.

A directory listing (`readdir`) that runs while entries are added and removed returns every
entry that was neither added nor removed exactly once, but may or may not return the others.
So a reader listing while a compaction removes merged segments could miss the merged file
(just added) and some removed segment both. Hence the stamp `store/compacted`: whoever removes
merged segments first replaces it (a new inode), and only then unlinks. A reader takes the
stamp before and after its listing (`Store.files`) and lists again when it changed: a listing
with an unchanged stamp either ended before any removal (every old segment listed) or began
after the merged file was in place (it is listed, and the old ones it contains are ignored).
A reader that opens a file removed after its listing gets FileNotFoundError and lists again.
"""

from __future__ import annotations

import bisect
import contextlib
import os
import time
from pathlib import Path

from pipelines.store.layout import PART_RE, Layout, part_name

__all__ = ["bump", "stamp", "sweep"]


def stamp(lay: Layout) -> tuple[int, int] | None:
    """The compaction stamp (inode, mtime in ns), None before the first compaction."""
    try:
        st = os.stat(lay.compacted)
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


def bump(lay: Layout) -> None:
    """Replace the stamp by a new file (a new inode: readers listing now will list again).

    Raises:
        OSError: the stamp could not be replaced (then nothing may be removed).
    """
    tmp = lay.store / f"compacted.{os.getpid()}.tmp"
    with open(tmp, "w", encoding="ascii") as f:
        f.write(f"{time.time_ns()}\n")
    os.replace(tmp, lay.compacted)


def sweep(lay: Layout, merged: dict[str, list[tuple[int, int]]]) -> int:
    """Remove the segments of each type whose seq range lies inside one of its committed merged
    ranges (`merged`: type -> ranges from the manifest, `CommitIndex.merged`), when that merged
    file is in place; the stamp first. Returns how many were removed. Only a writer holding the
    lock calls this, once the compaction is committed and its merged file durable."""
    doomed = []
    for t, ranges in merged.items():
        d = lay.type_dir(t)
        try:
            names = [e.name for e in os.scandir(d)]
        except FileNotFoundError:
            continue
        present = set(names)
        ranges = [(a, b) for a, b in ranges if part_name(a, b) in present]
        if not ranges:
            continue
        firsts = [a for a, _ in ranges]
        for name in names:
            m = PART_RE.match(name)
            if not m:
                continue
            first, last = int(m.group(1)), int(m.group(2))
            i = bisect.bisect_right(firsts, first) - 1
            if i >= 0 and last <= ranges[i][1] and (first, last) != ranges[i]:
                doomed.append(d / name)
    if not doomed:
        return 0
    bump(lay)
    removed = 0
    for p in doomed:
        with contextlib.suppress(FileNotFoundError):
            _unlink(p)
            removed += 1
    return removed


def _unlink(p: Path) -> None:  # (one place: the crash trials kill a compaction in the middle)
    os.unlink(p)
