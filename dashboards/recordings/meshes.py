"""Small robot meshes for recordings: a URDF's STL visuals welded, simplified and logged as
indexed `rr.Mesh3D` with vertex normals, instead of the files' raw bytes.

Why: rerun's URDF loader embeds every mesh file as an `Asset3D` blob, 1.4 MB for the PR2's 27
STL files (27,600 triangles, 50 bytes each), in every recording; 468 recordings of the 2014
study came to 635 MB. A recording only needs the robot's silhouette to show where the arms go,
so each mesh is reduced to `TRIANGLES_PER_MESH` triangles (quadric edge collapse, the
`fast-simplification` package) and stored indexed (shared vertices, float32): ~40 kB for the
PR2 instead of 1.4 MB, each link's silhouette kept (a simplified mesh's bounding box stays
within ~4 % of the link's size of the original's, 16 mm on the 0.63 m shoulder;
tests/dashboards/test_recording_meshes.py). Measured on the 2014 study with
`dashboards.recordings.robot` merging rigid bodies and files without footer: 468 recordings,
85 MB (mean 182 kB, max 204 kB), was 635 MB. With the 204 physical executions (672 files) it
was 117.8 MB; past that point a file's bytes are mostly rerun's framing (each chunk carries its
Arrow schema, ~1 kB, whatever its data), so the recordings now send fewer chunks: styles in the
rows instead of static chunks, one entity for an arm's markers, axes and grippers, a blueprint
of the 3D view only (the viewer adds the text and series views), fingertips riding on their
fingers: 94.7 MB for the 672 files (mean 141 kB).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

__all__ = ["TRIANGLES_PER_MESH", "SimpleMesh", "read_stl", "simplify"]

TRIANGLES_PER_MESH: Final = 32  # target triangles per visual mesh (the PR2's have ~1,000 each)
_WELD_M: Final = 1e-6  # [m] STL corners closer than this are one vertex
_STL_HEADER: Final = 80
_STL_RECORD: Final = 50  # normal (3 f32), 3 corners (9 f32), attribute (u16)


@dataclass(frozen=True, slots=True)
class SimpleMesh:
    """An indexed triangle mesh: (V, 3) float32 positions in the mesh file's frame (after the
    URDF's scale), (T, 3) uint32 triangles, (V, 3) float32 unit vertex normals."""

    positions: NDArray[np.float32]
    triangles: NDArray[np.uint32]
    normals: NDArray[np.float32]

    @property
    def nbytes(self) -> int:
        return int(self.positions.nbytes + self.triangles.nbytes + self.normals.nbytes)


def read_stl(blob: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(V, 3) welded vertices and (T, 3) triangles of a binary or ASCII STL file.

    Raises:
        ValueError: the bytes are not an STL mesh (the message says why).
    """
    corners = _stl_corners(blob)
    keys = np.round(corners / _WELD_M).astype(np.int64)
    # Vertices numbered in the lexicographic order of their keys, as `np.unique(keys, axis=0)`
    # numbers them (the simplifier's result depends on that order), by one lexsort: 4x faster.
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
    ranked = keys[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = (ranked[1:] != ranked[:-1]).any(axis=1)
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    first = np.zeros(int(inverse.max()) + 1 if inverse.size else 0, dtype=np.int64)
    first[inverse[::-1]] = np.arange(inverse.size)[::-1]
    return corners[first], inverse.reshape(-1, 3)


def _stl_corners(blob: bytes) -> NDArray[np.float64]:
    if len(blob) >= _STL_HEADER + 4:
        n = int(np.frombuffer(blob, dtype="<u4", count=1, offset=_STL_HEADER)[0])
        if len(blob) == _STL_HEADER + 4 + n * _STL_RECORD:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            tris = np.frombuffer(blob, dtype=rec, count=n, offset=_STL_HEADER + 4)
            return tris["v"].reshape(-1, 3).astype(np.float64)
    text = blob.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        raise ValueError(f"not an STL mesh ({len(blob)} bytes, neither binary nor ASCII STL)")
    values = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    if not values or len(values) % 3:
        raise ValueError(f"ASCII STL with {len(values)} vertices (a positive multiple of 3 expected)")
    return np.array(values, dtype=np.float64)


def simplify(
    positions: NDArray[np.float64], triangles: NDArray[np.int64], target: int = TRIANGLES_PER_MESH
) -> SimpleMesh:
    """The mesh reduced to about `target` triangles (unchanged when it has fewer), unused
    vertices dropped, with area-weighted vertex normals (rerun draws a mesh without normals
    unlit, which hides its shape)."""
    import fast_simplification

    pts = np.asarray(positions, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    if len(tri) > target:
        reduced = fast_simplification.simplify(pts, tri.astype(np.int32), target_count=target)
        pts, tri = reduced[0], np.asarray(reduced[1], dtype=np.int64)  # (points, faces[, collapses])
    used, tri = np.unique(tri, return_inverse=True)
    pts = np.asarray(pts, dtype=np.float64)[used]
    tri = tri.reshape(-1, 3)
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    face = np.cross(b - a, c - a)  # length = 2 x area: area weighting for free
    normals = np.zeros_like(pts)
    for k in range(3):
        np.add.at(normals, tri[:, k], face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.maximum(length, 1e-30), np.array([0.0, 0.0, 1.0]))
    return SimpleMesh(
        pts.astype(np.float32), tri.astype(np.uint32), normals.astype(np.float32)
    )
