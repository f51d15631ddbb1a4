"""Sets of event ids for the idempotency check, compact enough for tens of millions of events.

`HashedIdSet` keeps 64-bit hashes (polars' string hash with a fixed seed) in sorted numpy chunks
merged like a binary counter (so adding is amortised O(log n) per id and a batch lookup is a few
`searchsorted` calls); a hash hit is only a candidate, which the store confirms against the files
(so a collision never drops an event).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl

__all__ = ["HashedIdSet", "hash_ids"]

_SEED = 0x5EED_CB0D


def hash_ids(ids: Sequence[str] | pl.Series) -> np.ndarray:
    """uint64 hashes of the ids (stable within one process, which is all the index needs)."""
    s = ids if isinstance(ids, pl.Series) else pl.Series(ids, dtype=pl.String)
    return s.hash(_SEED).to_numpy()


class HashedIdSet:
    """A growing set of uint64 hashes, each with the seq of its event."""

    __slots__ = ("_chunks", "_size")

    def __init__(self) -> None:
        self._chunks: list[tuple[np.ndarray, np.ndarray]] = []  # (sorted hashes, their seqs)
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def add(self, hashes: np.ndarray, seqs: np.ndarray) -> None:
        if hashes.size == 0:
            return
        h = hashes.astype(np.uint64, copy=False)
        s = np.asarray(seqs, dtype=np.int64)
        order = np.argsort(h, kind="stable")
        new_h, new_s = h[order], s[order]
        self._size += new_h.size
        # merge while the last chunk is not bigger than the new one (binary counter)
        while self._chunks and self._chunks[-1][0].size <= new_h.size * 2:
            old_h, old_s = self._chunks.pop()
            both_h, both_s = np.concatenate([old_h, new_h]), np.concatenate([old_s, new_s])
            order = np.argsort(both_h, kind="stable")
            new_h, new_s = both_h[order], both_s[order]
        self._chunks.append((new_h, new_s))

    def maybe_contains(self, hashes: np.ndarray) -> np.ndarray:
        """Boolean mask: True where the hash is present (a candidate duplicate)."""
        hit = np.zeros(hashes.size, dtype=bool)
        for c, _ in self._chunks:
            pos = np.searchsorted(c, hashes)
            pos[pos >= c.size] = c.size - 1 if c.size else 0
            hit |= c[pos] == hashes
        return hit

    def seqs_of(self, hashes: np.ndarray) -> np.ndarray:
        """Every seq whose event id has one of these hashes (collisions included)."""
        out = []
        for c, s in self._chunks:
            lo = np.searchsorted(c, hashes, side="left")
            hi = np.searchsorted(c, hashes, side="right")
            for a, b in zip(lo[hi > lo], hi[hi > lo], strict=True):
                out.append(s[a:b])
        return np.concatenate(out) if out else np.zeros(0, np.int64)
