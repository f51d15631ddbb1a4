"""The on-disk layout of a data directory, in one place.

```
DATA/
  events/event_type=<Type>/part-<first seq>-<last seq>.parquet   committed, immutable
  store/lock            fcntl.flock'ed by the one writer at a time
  store/manifest.log    one checksummed line per committed batch (the commit record)
  store/tmp/            segments being written (<name>.parquet.tmp), outside every glob root
  store/compacted       replaced (new inode) before a compaction removes merged files (`sweep`)
  derived/**/*.parquet  derived tables, one SQL view per file name
  reports/index.html    the static report (the `report` asset)
  recordings/<id>.rrd   rerun recordings (the `recordings` asset)
```

`first seq` / `last seq` are the seq range of the BATCH a file belongs to (zero-padded to 12
digits so names sort by seq); every file of one batch shares them. Temporary files live under
`store/`, never under `events/`: DuckDB's `*.parquet` globs match dot-files, and a staging
folder inside the hive tree breaks partition discovery (DESIGN.md pitfalls).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final

__all__ = ["PART_RE", "Layout", "part_name"]

PART_RE: Final = re.compile(r"^part-(\d{12})-(\d{12})\.parquet$")


def part_name(first_seq: int, last_seq: int) -> str:
    """`part-000000000001-000000010000.parquet`."""
    return f"part-{first_seq:012d}-{last_seq:012d}.parquet"


@dataclass(frozen=True, slots=True)
class Layout:
    """Paths of one data directory."""

    root: Path

    @property
    def events(self) -> Path:
        return self.root / "events"

    @property
    def derived(self) -> Path:
        return self.root / "derived"

    @property
    def reports(self) -> Path:
        return self.root / "reports"

    @property
    def report(self) -> Path:
        return self.reports / "index.html"

    @property
    def recordings(self) -> Path:
        return self.root / "recordings"

    @property
    def store(self) -> Path:
        return self.root / "store"

    @property
    def lock(self) -> Path:
        return self.store / "lock"

    @property
    def manifest(self) -> Path:
        return self.store / "manifest.log"

    @property
    def compacted(self) -> Path:
        return self.store / "compacted"

    @property
    def tmp(self) -> Path:
        return self.store / "tmp"

    def type_dir(self, event_type: str) -> Path:
        return self.events / f"event_type={event_type}"

    def part(self, event_type: str, first_seq: int, last_seq: int) -> Path:
        return self.type_dir(event_type) / part_name(first_seq, last_seq)

    def relative(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()
