"""A precomputed pose library per arm: FK of random joint configurations, looked up by nearest
neighbour to give each target a first guess of the free values (pan, roll, and Fetch's torso).

The library is a pure function of the arm and a fixed seed, built on first use (~0.2 s of CPU
per arm) and kept in a file cache (`cache_dir()`, keyed by a hash of everything it depends on),
so that later processes (`pbd replay`, `pbd reach`, a server's start, each test process) load it
in milliseconds instead of building it again:
LIBRARY_SIZE configurations uniform within the joint limits (continuous joints as angles in
[-pi, pi)), indexed by the voxel of their wrist centre [m] (see `features`, `PoseLibrary`).
A neighbour's free values are only a guess: the closed form at those values is exact, and a
miss falls through to the grid search.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from robots.kinematics import ArmChain, fk_matrices

__all__ = ["LIBRARY_SIZE", "VOXEL_M", "PoseLibrary", "cache_dir", "features", "pose_library"]

LIBRARY_SIZE: Final = 90_000
_SEED: Final = 20140228  # fixed: the library is the same on every run
FloatArray = NDArray[np.float64]


def features(R: FloatArray, p: FloatArray, d_ee: float) -> FloatArray:
    """(N, 3) lookup features: the wrist centres [m] of end-effector rotations (N, 3, 3) and
    positions (N, 3). Adding orientation axes raised the hit rate by 1-2 points at 3-4x the
    lookup cost (measured on the benchmark mix), so position alone it is."""
    return p - d_ee * R[:, :, 0]


@dataclass(frozen=True, slots=True, eq=False)
class PoseLibrary:
    """Random configurations of one arm, looked up by the voxel of the target's wrist centre.

    A nearest-neighbour query (scipy's cKDTree) cost ~2 us per pose, as much as a closed-form
    evaluation; a dense voxel table (VOXEL_M cells over the library's bounding box, each holding
    one library entry, empty cells filled from their neighbours) costs ~0.1 us.
    """

    table: NDArray[np.int32]  # (TABLES, nx, ny, nz) library entry per voxel, -1 where none
    origin: FloatArray  # (3,) [m] corner of voxel (0, 0, 0)
    free: FloatArray  # (LIBRARY_SIZE, D) free values of each entry
    d_ee: float

    def guesses(self, R: FloatArray, p: FloatArray, k: int = 1) -> FloatArray:
        """(N, k, D) free values of k library entries in each target's voxel (from k of the
        TABLES independent tables; NaN where a voxel has none)."""
        k = min(k, self.table.shape[0])
        vox = self.voxels(R, p)
        out = np.full((len(p), k, self.free.shape[1]), np.nan)
        for j in range(k):
            out[:, j] = self.guess(vox, j)
        return out

    def voxels(self, R: FloatArray, p: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Each target's voxel (N, 3) (clipped into the tables) and whether it lies inside."""
        ijk = np.floor((features(R, p, self.d_ee) - self.origin) / VOXEL_M).astype(np.intp)
        shape = np.asarray(self.table.shape[1:])
        inside: NDArray[np.bool_] = np.asarray(((ijk >= 0) & (ijk < shape)).all(axis=1))
        return np.clip(ijk, 0, shape - 1), inside

    def guess(self, vox: tuple[NDArray[np.intp], NDArray[np.bool_]], j: int,
              rows: NDArray[np.intp] | None = None) -> FloatArray:
        """(len(rows), D) free values of table j's entry in the voxels `vox` (of `voxels`) of
        `rows` (default all), NaN where a voxel has none: `guesses(...)[rows, j]`, asked for
        only where a pose is still unsolved."""
        ijk, inside = vox
        if rows is not None:
            ijk, inside = ijk[rows], inside[rows]
        entry = self.table[j, ijk[:, 0], ijk[:, 1], ijk[:, 2]]
        hit = inside & (entry >= 0)
        out = np.full((len(entry), self.free.shape[1]), np.nan)
        out[hit] = self.free[entry[hit]]
        return out


VOXEL_M: Final = 0.03  # [m] voxel edge of the lookup table
_FILL_PASSES: Final = 3  # empty voxels within 3 voxels of an entry borrow its values
TABLES: Final = 3  # independent tables: up to 3 different guesses per voxel


def _voxel_tables(x: FloatArray) -> tuple[NDArray[np.int32], FloatArray]:
    """TABLES voxel tables, table j from library entries j, j + TABLES, ..."""
    origin = x.min(axis=0) - VOXEL_M
    ijk = np.floor((x - origin) / VOXEL_M).astype(np.intp)
    shape = tuple(ijk.max(axis=0) + 2)
    ids = np.arange(len(x), dtype=np.int32)
    tables = []
    for j in range(TABLES):
        table = np.full(shape, -1, np.int32)
        sel = slice(j, None, TABLES)
        table[ijk[sel, 0], ijk[sel, 1], ijk[sel, 2]] = ids[sel]
        tables.append(_fill(table))
    return np.stack(tables), origin


def _fill(table: NDArray[np.int32]) -> NDArray[np.int32]:
    for _ in range(_FILL_PASSES):
        empty = table < 0
        if not empty.any():
            break
        grown = table.copy()
        for axis in range(3):
            for shift in (1, -1):
                moved = np.roll(table, shift, axis=axis)
                take = empty & (grown < 0) & (moved >= 0)
                grown[take] = moved[take]
        table = grown
    return table


_CACHE: dict[tuple[int, tuple[int, ...]], PoseLibrary] = {}
_LOCK = threading.Lock()
_FORMAT: Final = 1  # bump when the library's construction changes in a way the key does not see


def cache_dir() -> Path | None:
    """Where built libraries are kept: `$PBD_CACHE_DIR`, else `$XDG_CACHE_HOME/crowd-pbd`, else
    `~/.cache/crowd-pbd`. `PBD_CACHE_DIR=""` turns the file cache off (build every time)."""
    env = os.environ.get("PBD_CACHE_DIR")
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "crowd-pbd"


def _key(arm: ArmChain, free_columns: tuple[int, ...], d_ee: float) -> str:
    """A hash of every input of `_build`: the arm's limits and kinematics (FK's inputs), the
    free columns, d_ee, the construction's constants and numpy's version (its random stream)."""
    h = hashlib.sha256()
    for part in (
        _FORMAT, LIBRARY_SIZE, _SEED, VOXEL_M, TABLES, _FILL_PASSES, free_columns, float(d_ee),
        np.__version__, arm.robot, arm.name, arm.limits, arm.kinds, arm.torso,
    ):
        h.update(repr(part).encode() + b"\0")
    for a in (arm.lower, arm.upper, arm.continuous, arm.placements, arm.ee_placement):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:32]


def _build(arm: ArmChain, free_columns: tuple[int, ...], d_ee: float) -> PoseLibrary:
    rng = np.random.default_rng(_SEED)
    q = rng.uniform(arm.lower, arm.upper, (LIBRARY_SIZE, arm.dof))
    R, p = fk_matrices(arm, q)
    table, origin = _voxel_tables(features(R, p, d_ee))
    return PoseLibrary(table, origin, q[:, list(free_columns)].copy(), d_ee)


def _load(path: Path, d_ee: float) -> PoseLibrary | None:
    """The library kept at `path`, or None when it is missing or unreadable (then it is built)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            table, origin, free = f["table"], f["origin"], f["free"]
    except (OSError, KeyError, ValueError, EOFError):
        return None
    if table.dtype != np.int32 or table.ndim != 4 or free.shape[0] != LIBRARY_SIZE:
        return None
    return PoseLibrary(table, origin, free, d_ee)


def _save(path: Path, lib: PoseLibrary) -> None:
    """Keep `lib` at `path` atomically (a temporary file renamed into place); a cache that
    cannot be written (read-only home, full disk) is skipped: the library is only rebuilt."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".pose-library-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as out:
                np.savez(out, table=lib.table, origin=lib.origin, free=lib.free)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass


def pose_library(arm: ArmChain, free_columns: tuple[int, ...], d_ee: float) -> PoseLibrary:
    """The (cached) library of `arm`; `free_columns` are the q columns of the free values."""
    with _LOCK:
        lib = _CACHE.get((id(arm), free_columns))
        if lib is not None:
            return lib
        folder = cache_dir()
        path = folder / f"pose-library-{_key(arm, free_columns, d_ee)}.npz" if folder else None
        lib = _load(path, d_ee) if path is not None else None
        if lib is None:
            lib = _build(arm, free_columns, d_ee)
            if path is not None:
                _save(path, lib)
        _CACHE[(id(arm), free_columns)] = lib
        return lib
