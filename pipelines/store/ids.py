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
    """A growing set of uint64 hashes."""

    __slots__ = ("_chunks", "_size")

    def __init__(self) -> None:
        self._chunks: list[np.ndarray] = []
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def add(self, hashes: np.ndarray) -> None:
        if hashes.size == 0:
            return
        new = np.sort(hashes.astype(np.uint64, copy=False))
        self._size += new.size
        # merge while the last chunk is not bigger than the new one (binary counter)
        while self._chunks and self._chunks[-1].size <= new.size * 2:
            new = np.sort(np.concatenate([self._chunks.pop(), new]), kind="stable")
        self._chunks.append(new)

    def maybe_contains(self, hashes: np.ndarray) -> np.ndarray:
        """Boolean mask: True where the hash is present (a candidate duplicate)."""
        hit = np.zeros(hashes.size, dtype=bool)
        for c in self._chunks:
            pos = np.searchsorted(c, hashes)
            pos[pos >= c.size] = c.size - 1 if c.size else 0
            hit |= c[pos] == hashes
        return hit
