"""Verify a copy of the 2014 dataset against the sha256 of the published files (`dataset.sha256`).

A bag with a few changed bytes can still decode, into different events (the adversarial run of
issue 12: 4 bytes at offset 9353 of `experiment14/Action1.bag` imported an extra `StepMoved`);
no content rule can tell every such change from a worker's edit. The checksums can: each file
of the published dataset (mbforbes/pr2_pbd, branch da, commit 31df0fa) has its sha256 in
`dataset.sha256`, shipped in the repository.

Decision: a mismatch is reported, not refused. The import names every file that differs from
the published one, every published file that is missing and every extra file, first thing in
its report and on stderr; a researcher importing a corrected or extended copy is told exactly
what differs and goes on. `pbd import crowd-pbd-2014 --require-checksums` makes any
difference an error (exit 2, nothing written).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Final

__all__ = ["MANIFEST", "ChecksumReport", "read_manifest", "verify_checksums"]

MANIFEST: Final = Path(__file__).with_name("dataset.sha256")
_IGNORED: Final = frozenset({"README.md"})  # the copy's own description, not a data file


@dataclass(frozen=True, slots=True)
class ChecksumReport:
    """How a copy of the dataset differs from the published files (paths relative to its root).

    Attributes:
        checked: files of the manifest found and hashed.
        differ: files whose sha256 is not the published one.
        missing: published files absent from the copy.
        extra: files of the copy that the published dataset does not have.
    """

    checked: int
    differ: tuple[str, ...]
    missing: tuple[str, ...]
    extra: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not (self.differ or self.missing or self.extra)

    def lines(self, limit: int = 20) -> list[str]:
        """The report's lines: one summary, then each differing / missing / extra file."""
        if self.ok:
            return [f"checksums: all {self.checked} files are the published ones (sha256)"]
        out = [f"checksums: {len(self.differ)} file(s) differ from the published dataset, "
               f"{len(self.missing)} missing, {len(self.extra)} extra (of {self.checked} checked; "
               "this copy is not the published one)"]
        for what, paths in (("differs", self.differ), ("missing", self.missing),
                            ("extra", self.extra)):
            out += [f"  {p}: {what}" for p in paths[:limit]]
            if len(paths) > limit:
                out.append(f"  ... and {len(paths) - limit} more {what}")
        return out


def read_manifest(path: Path = MANIFEST) -> dict[str, str]:
    """relative path -> sha256 hex digest."""
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line and not line.startswith("#"):
            digest, rel = line.split("  ", 1)
            out[rel] = digest
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def verify_checksums(root: Path, manifest: Path = MANIFEST) -> ChecksumReport:
    """Hash every file under `root` and compare with the manifest (32 MB: ~0.4 s)."""
    published = read_manifest(manifest)
    present = {p.relative_to(root).as_posix(): p for p in sorted(root.rglob("*"))
               if p.is_file() and p.relative_to(root).as_posix() not in _IGNORED}
    differ = []
    checked = 0
    for rel, digest in published.items():
        p = present.get(rel)
        if p is None:
            continue
        checked += 1
        try:
            ok = _sha256(p) == digest
        except OSError:
            ok = False
        if not ok:
            differ.append(rel)
    missing = tuple(rel for rel in published if rel not in present)
    extra = tuple(rel for rel in present if rel not in published)
    return ChecksumReport(checked, tuple(differ), missing, extra)
