"""Sets of event ids for the idempotency check, compact enough for tens of millions of events.

`HashedIdSet` keeps 64-bit hashes (`hash_ids`) in sorted numpy chunks merged like a binary
counter (so adding is amortised O(log n) per id and a batch lookup is a few `searchsorted`
calls); a hash hit is only a candidate, which the store confirms against the files (so a
collision never drops an event).

The hash is the store's own (not polars' or Python's), computed two ways that give the same
value for the same id: in Python for a few ids (a one-event web edit: ~5 us, where a polars
call costs ~0.2 ms and wakes its thread pool) and vectorised in numpy over an Arrow string
column for many (catch-up over millions of ids; ids longer than `_LONG` bytes go the Python
way). The words of the id's UTF-8 bytes (8 bytes, little-endian, the last zero-padded) are
folded by `h = (h ^ w) * P` mod 2^64, the byte length mixed in, then splitmix64's finaliser.
`tests/pipelines/test_store.py` checks both ways agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa

__all__ = ["HashedIdSet", "hash_ids"]

_SEED = 0x5EED_CB0D_1D5E_7A11
_P = 0x100_0000_01B3  # FNV-1a's 64-bit prime
_M = (1 << 64) - 1
_FEW = 32  # ids; up to this many, hashed in Python
_LONG = 256  # bytes; longer ids are hashed in Python (they would widen the padded copy)
_CHUNK = 1 << 17  # ids per vectorised pass (bounds the padded copy of their bytes)


def _hash_one(event_id: str) -> int:
    b = event_id.encode("utf-8", "surrogatepass")
    n = len(b)
    h = _SEED
    for k in range(0, n, 8):
        h = ((h ^ int.from_bytes(b[k:k + 8], "little")) * _P) & _M
    h ^= n
    h = ((h ^ (h >> 30)) * 0xBF58476D1CE4E5B9) & _M
    h = ((h ^ (h >> 27)) * 0x94D049BB133111EB) & _M
    return h ^ (h >> 31)


def _hash_column(col: pa.Array) -> np.ndarray:
    """`_hash_one` of every string of an Arrow string column, vectorised (no nulls)."""
    arr = col if col.type in (pa.string(), pa.large_string()) else col.cast(pa.large_string())
    wide = arr.type == pa.large_string()
    out = np.empty(len(arr), dtype=np.uint64)
    for start in range(0, len(arr), _CHUNK):
        part = arr.slice(start, _CHUNK)
        if not len(part):
            continue
        bufs = part.buffers()
        offsets = np.frombuffer(bufs[1], dtype=np.int64 if wide else np.int32)[
            part.offset:part.offset + len(part) + 1].astype(np.int64)
        data = np.frombuffer(bufs[2], dtype=np.uint8)[offsets[0]:offsets[-1]] if bufs[2] \
            else np.zeros(0, np.uint8)
        h = _hash_words(data, offsets[:-1] - offsets[0], np.diff(offsets))
        for i in np.flatnonzero(np.diff(offsets) > _LONG):
            h[i] = _hash_one(part[int(i)].as_py())
        out[start:start + len(part)] = h
    return out


def _hash_words(data: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The hashes of the strings at `starts` (`lengths` bytes each) in `data`, one pass per
    distinct length (the ids of a log mostly share a few lengths); a string longer than
    `_LONG` bytes gets no value here (the caller computes it)."""
    h = np.zeros(len(lengths), dtype=np.uint64)
    p = np.uint64(_P)
    short = lengths[lengths <= _LONG]
    distinct = [int(short[0])] if len(short) and short.min() == short.max() \
        else np.flatnonzero(np.bincount(short)).tolist() if len(short) else []
    for n in distinct:
        rows = slice(None) if lengths[0] == n and lengths[-1] == n and (lengths == n).all() \
            else np.flatnonzero(lengths == n)
        words = -(-n // 8)
        mat = np.zeros((len(h[rows]), max(words, 1) * 8), dtype=np.uint8)
        if isinstance(rows, slice) and len(data) == n * len(lengths):  # back to back
            mat[:, :n] = data.reshape(-1, n) if n else mat[:, :0]
        else:
            mat[:, :n] = data[starts[rows][:, None] + np.arange(n)]
        w = np.ascontiguousarray(mat.view("<u8").T)  # word k of every row: w[k]
        g = np.full(mat.shape[0], _SEED, dtype=np.uint64)
        for k in range(words):
            g = (g ^ w[k]) * p
        g ^= np.uint64(n)
        g = (g ^ (g >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        g = (g ^ (g >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h[rows] = g ^ (g >> np.uint64(31))
    return h


def hash_ids(ids: Sequence[str] | pl.Series | pa.Array | pa.ChunkedArray) -> np.ndarray:
    """uint64 hashes of the ids (the same for an id however it is given)."""
    col: Any = ids.to_arrow() if isinstance(ids, pl.Series) else ids  # (Array or ChunkedArray)
    if isinstance(col, pa.ChunkedArray):
        return _hash_column(col.combine_chunks() if col.num_chunks != 1 else col.chunk(0))
    if isinstance(col, pa.Array):
        return _hash_column(col)
    if len(ids) <= _FEW:
        return np.array([_hash_one(i) for i in ids], dtype=np.uint64)
    return _hash_column(pa.array(ids, pa.large_string()))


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
