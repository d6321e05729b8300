"""Convex polyhedra with triangular faces: adjacency, checks, measures.

A :class:`ConvexPolyhedron` is the boundary of a 3-D convex polytope triangulated with
outward (counter-clockwise seen from outside) faces. Coplanar neighbouring triangles are
allowed (a cube has twelve), degenerate ones are not. Half-edges are numbered
``h = 3 f + k`` (the edge from ``faces[f, k]`` to ``faces[f, (k + 1) % 3]``, its left face
is ``f``), so only the twin table needs to be stored.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import InputError
from .predicates import orient3d_batch


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def half_edge_twins(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Twin of every half-edge (``-1`` where the opposite half-edge is missing).

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    (3F,) int64. Raises ``ValueError`` when a directed edge occurs twice (non-manifold or
    inconsistently oriented faces).
    """
    from ._kernels import half_edge_twins as _twins

    twin, ok = _twins(np.ascontiguousarray(faces, dtype=np.int64), int(n_vertices))
    if not ok:
        raise ValueError("a directed edge occurs in two faces (non-manifold or misoriented)")
    return twin


@dataclass(frozen=True, eq=False)
class ConvexPolyhedron:
    """A closed convex triangulated surface.

    Attributes
    ----------
    vertices : (V, 3) float64, the polyhedron's frame (metres for scans)
        Extreme points only: no vertex lies inside a face or an edge.
    faces : (F, 3) int64
        Indices into ``vertices``, counter-clockwise seen from outside.
    point_indices : (V,) int64 or None
        For a hull, the index of each vertex in the input points (first occurrence of
        duplicates); vertices are sorted by it.
    """

    vertices: np.ndarray
    faces: np.ndarray
    point_indices: np.ndarray | None = None

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=np.float64)
        f = np.array(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"faces must have shape (F, 3), got {f.shape}")
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise InputError("faces index vertices that do not exist")
        object.__setattr__(self, "vertices", _readonly(v))
        object.__setattr__(self, "faces", _readonly(f))
        if self.point_indices is not None:
            object.__setattr__(self, "point_indices",
                               _readonly(np.array(self.point_indices, dtype=np.int64)))

    # ---- adjacency -------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @cached_property
    def twins(self) -> np.ndarray:
        """(3F,) int64: the opposite half-edge of each half-edge ``3 f + k`` (-1 if none)."""
        return _readonly(half_edge_twins(self.faces, self.n_vertices))

    @cached_property
    def edges(self) -> np.ndarray:
        """(E, 2) int64 undirected edges, each once (smaller index first)."""
        a = self.faces.reshape(-1)
        b = self.faces[:, [1, 2, 0]].reshape(-1)
        n = max(self.n_vertices, 1)
        key = np.unique(np.minimum(a, b) * n + np.maximum(a, b))
        return _readonly(np.column_stack([key // n, key % n]))

    @cached_property
    def _used_vertices(self) -> int:
        return int(np.count_nonzero(np.bincount(self.faces.reshape(-1), minlength=self.n_vertices)))

    @cached_property
    def _rings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from ._kernels import vertex_rings

        if not self.is_closed_manifold:
            raise ValueError("neighbour rings need a closed 2-manifold")
        offsets, ring, hedge = vertex_rings(self.faces, self.twins, self.n_vertices)
        if len(offsets) == 0:
            raise ValueError("some vertex's faces do not form a single disk")
        return _readonly(offsets), _readonly(ring), _readonly(hedge)

    @property
    def neighbor_offsets(self) -> np.ndarray:
        """(V+1,) int64 CSR offsets of :attr:`neighbor_indices`."""
        return self._rings[0]

    @property
    def neighbor_indices(self) -> np.ndarray:
        """(2E,) int64: neighbours of vertex ``v`` are
        ``neighbor_indices[neighbor_offsets[v]:neighbor_offsets[v+1]]``, counter-clockwise
        seen from outside."""
        return self._rings[1]

    @property
    def outgoing_half_edges(self) -> np.ndarray:
        """(2E,) int64: the half-edge from ``v`` to each neighbour, in the same order."""
        return self._rings[2]

    def neighbors(self, v: int) -> np.ndarray:
        """Neighbours of vertex ``v`` in counter-clockwise order seen from outside."""
        o = self.neighbor_offsets
        return self.neighbor_indices[o[v]:o[v + 1]]

    @cached_property
    def degrees(self) -> np.ndarray:
        """(V,) int64 vertex degrees."""
        return _readonly(np.diff(self.neighbor_offsets))

    # ---- checks ----------------------------------------------------------------------
    @cached_property
    def is_closed_manifold(self) -> bool:
        """Every directed edge once, with its opposite present (a closed oriented surface)."""
        try:
            return bool(np.all(self.twins >= 0))
        except ValueError:
            return False

    @property
    def euler_characteristic(self) -> int:
        """V - E + F over the vertices that faces use."""
        return int(self._used_vertices - len(self.edges) + self.n_faces)

    def euler_check(self) -> bool:
        """Closed 2-manifold of genus 0 that uses every vertex: V - E + F = 2."""
        if not self.is_closed_manifold:
            return False
        # closed: every edge has exactly two half-edges, so E = 3F/2
        return (self._used_vertices - 3 * self.n_faces // 2 + self.n_faces == 2
                and self._used_vertices == self.n_vertices)

    def is_convex(self) -> bool:
        """Exactly whether every edge is convex or flat and the surface is a closed sphere
        oriented outward (positive volume). Uses exact orientation signs."""
        if not self.euler_check() or self.volume <= 0:
            return False
        f = self.faces
        # one sign per edge: both half-edges of an edge give the same tetrahedron
        h = np.flatnonzero(np.arange(3 * self.n_faces) < self.twins)
        t = self.twins[h]
        opposite = f[t // 3, (t % 3 + 2) % 3]  # vertex of the twin face not on the edge
        fa = f[h // 3]
        s = orient3d_batch(self.vertices[fa[:, 0]], self.vertices[fa[:, 1]],
                           self.vertices[fa[:, 2]], self.vertices[opposite])
        return bool(np.all(s <= 0))

    # ---- measures --------------------------------------------------------------------
    def face_planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward unit normals (F, 3) and offsets (F,) with ``normal . x = offset`` on a face."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        return n, np.einsum("ij,ij->i", n, a)

    @cached_property
    def area(self) -> float:
        """Surface area (units squared)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())

    @cached_property
    def volume(self) -> float:
        """Enclosed volume by the divergence theorem (about the vertex centroid, for accuracy)."""
        o = self.vertices.mean(axis=0)
        a, b, c = (self.vertices[self.faces[:, k]] - o for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    @property
    def scale(self) -> float:
        """Diagonal of the bounding box (the length tolerances are relative to)."""
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))

    def stats(self) -> dict:
        """JSON-safe summary: counts, Euler characteristic, volume, area."""
        return {"vertices": self.n_vertices, "faces": self.n_faces, "edges": len(self.edges),
                "euler_characteristic": self.euler_characteristic, "euler_ok": self.euler_check(),
                "volume": self.volume, "area": self.area}


def to_primitive(poly: ConvexPolyhedron, id: int = 0, inliers: int = 0, rms: float = 0.0,
                 max_residual: float | None = None):
    """The world-model ``convex`` primitive of a polyhedron.

    Parameters
    ----------
    poly : ConvexPolyhedron
    id, inliers, rms, max_residual
        The fit bookkeeping of :class:`worldmodel.primitives.Primitive`.

    Returns
    -------
    worldmodel.primitives.Convex
    """
    from ..primitives import Convex

    return Convex(id=id, inliers=inliers, rms=rms, max_residual=max_residual,
                  vertices=poly.vertices, faces=poly.faces)
