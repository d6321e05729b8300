"""The Dobkin-Kirkpatrick hierarchy of a convex polyhedron (CS348a handout #36).

``P0`` is the polyhedron; ``P(i+1)`` is ``P(i)`` without a greedy maximal independent set
of vertices of degree <= 8 (Lemma 1: at least m/18 of its m vertices), each hole
re-triangulated by the convex hull of its boundary ring, the side facing the removed
vertex. The coarsening stops at a small constant size, so there are O(log n) levels and
O(n) data in total. Every face of ``P(i+1)`` that fills a hole records the removed vertex
(the hierarchy pointer of each half-edge is the one of its left face, the handout's rule),
and from those pointers each vertex of ``P(i+1)`` knows its removed neighbours in ``P(i)``.

Queries walk from ``P_k`` down to ``P0`` doing constant work per level on average:
:meth:`ConvexHierarchy.extreme_vertex` (where a plane moving along its normal first touches
P0), :meth:`ConvexHierarchy.first_contact` (a plane rotating about a line),
:meth:`ConvexHierarchy.contains` (the growing-sphere point-inclusion test) and, beyond the
handout, :meth:`ConvexHierarchy.distance` (the closest point of P0, the same descent).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import InputError
from .polyhedron import ConvexPolyhedron
from .predicates import collinear_batch, orient3d, orient3d_batch

#: Lemma 1's degree bound.
MAX_DEGREE = 8


def _vec3(value, name: str, nonzero: bool = False) -> np.ndarray:
    # plain-float checks: numpy reductions on 3 numbers would cost more than the query
    try:
        v = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be three numbers") from None
    if v.shape != (3,):
        raise InputError(f"{name} must be three numbers, got shape {v.shape}")
    x, y, z = v.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise InputError(f"{name} must be finite, got {[x, y, z]}")
    if nonzero and x == 0.0 and y == 0.0 and z == 0.0:
        raise InputError(f"{name} must be a non-zero vector")
    return v


def _spans_3d(p: np.ndarray) -> bool:
    if len(p) < 4:
        return False
    off = np.flatnonzero(~collinear_batch(p[0], p[1], p))
    return len(off) > 0 and bool(np.any(orient3d_batch(p[0], p[1], p[off[0]], p) != 0))


def _triangulate_hole_exact(p: np.ndarray, ring: np.ndarray, v: int) -> np.ndarray:
    """The kernel's dynamic programme over the ring polygon, with exact signs."""
    d = len(ring)

    def allowed(i: int, k: int, j: int) -> bool:
        a, b, c = p[ring[i]], p[ring[k]], p[ring[j]]
        sv = orient3d(a, b, c, p[v])
        if sv < 0:
            return False
        others = [orient3d(a, b, c, p[ring[m]]) for m in range(d) if m not in (i, k, j)]
        return all(s <= 0 for s in others) and (sv != 0 or any(s != 0 for s in others))

    ok = {(i, i + 1): None for i in range(d - 1)}
    for span in range(2, d):
        for i in range(d - span):
            j = i + span
            for k in range(i + 1, j):
                if (i, k) in ok and (k, j) in ok and allowed(i, k, j):
                    ok[(i, j)] = k
                    break
    if (0, d - 1) not in ok:
        raise RuntimeError(f"hierarchy: the hole of vertex {v} has no convex re-triangulation")
    tris, stack = [], [(0, d - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        k = ok[(i, j)]
        tris.append((ring[i], ring[k], ring[j]))
        stack += [(i, k), (k, j)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


class ConvexHierarchy:
    """Dobkin-Kirkpatrick hierarchy ``P0 ⊃ P1 ⊃ ... ⊃ Pk`` of a convex polyhedron.

    Parameters
    ----------
    polyhedron : ConvexPolyhedron
        P0, e.g. from :func:`worldmodel.convex_hull`.
    max_degree : int
        Only vertices of at most this degree are removed (Lemma 1 uses 8).
    min_vertices : int
        Stop once a level has at most this many vertices (the handout's constant p).

    Attributes
    ----------
    levels : list of ConvexPolyhedron
        P0 first; every level's vertices are P0 vertices (``level_vertex_ids``).
    level_vertex_ids : list of (V_i,) int64
        Index in P0 of each vertex of each level.
    removed : list of (|I_i|,) int64
        P0 indices of the independent set removed from level i to make level i+1.
    face_sources : list of (F_i,) int64
        For level i >= 1, the removed vertex (local index in level i-1) whose hole each face
        fills, -1 for faces kept from level i-1: the hierarchy pointer of every half-edge
        of that face. ``face_sources[0]`` is all -1.
    build_seconds : float

    Examples
    --------
    The hull of 2,000 points on the unit sphere; each level keeps about three quarters of
    the vertices above it, so a query visits O(log n) of them.

    >>> import numpy as np
    >>> from worldmodel.convex import convex_hull
    >>> d = np.random.default_rng(0).normal(size=(2000, 3))
    >>> hull = convex_hull(d / np.linalg.norm(d, axis=1)[:, None])
    >>> h = ConvexHierarchy(hull)
    >>> [len(level.vertices) for level in h.levels][:4], len(h.levels)
    ([2000, 1499, 1120, 854], 21)
    >>> i, visited = h.extreme_vertex([0.0, 0.0, 1.0])
    >>> bool(hull.vertices[i][2] > 0.999), visited < 100
    (True, True)
    >>> h.contains([0.0, 0.0, 0.0])[0], h.contains([0.0, 0.0, 2.0])[0]
    (True, False)
    >>> round(h.distance([0.0, 0.0, 2.0])[0], 3)
    1.001
    """

    def __init__(self, polyhedron: ConvexPolyhedron, max_degree: int = MAX_DEGREE,
                 min_vertices: int = 8) -> None:
        if not isinstance(polyhedron, ConvexPolyhedron):
            raise TypeError("ConvexHierarchy needs a ConvexPolyhedron (see worldmodel.convex_hull)")
        if not polyhedron.euler_check():
            raise ValueError("the polyhedron is not a closed genus-0 triangulated surface")
        if max_degree < 3 or min_vertices < 4:
            raise ValueError("max_degree must be >= 3 and min_vertices >= 4")
        t0 = time.perf_counter()
        self.max_degree = int(max_degree)
        self.min_vertices = int(min_vertices)
        self._build(polyhedron)
        self._pack()
        self.build_seconds = time.perf_counter() - t0

    # ---- construction ----------------------------------------------------------------
    def _build(self, p0: ConvexPolyhedron) -> None:
        from ._kernels import greedy_independent_set, triangulate_holes, unique_pairs_csr

        coords = np.ascontiguousarray(p0.vertices)
        self.levels = [p0]
        self.level_vertex_ids = [np.arange(p0.n_vertices, dtype=np.int64)]
        self.removed = []
        self.face_sources = [np.full(p0.n_faces, -1, dtype=np.int64)]
        self._up = [np.full(p0.n_vertices, -1, dtype=np.int64)]
        self._rn = [(np.zeros(p0.n_vertices + 1, np.int64), np.zeros(0, np.int64))]
        self._ring, self._cap = [], []
        poly = p0
        while poly.n_vertices > self.min_vertices:
            offsets, ring = poly.neighbor_offsets, poly.neighbor_indices
            deg = np.diff(offsets)
            chosen = greedy_independent_set(offsets, ring, self.max_degree)
            chosen_idx = np.flatnonzero(chosen)
            # Removing an independent set leaves a flat set only for a bipyramid's two apexes.
            while 0 < len(chosen_idx) <= 2 and not _spans_3d(poly.vertices[~chosen]):
                chosen[chosen_idx[-1]] = False
                chosen_idx = chosen_idx[:-1]
            if len(chosen_idx) == 0:
                break
            local = np.ascontiguousarray(poly.vertices)
            tris, counts, status = triangulate_holes(local, offsets, ring, chosen_idx)
            # splice in the holes the floating-point filter could not decide, done exactly
            pieces, done = [], 0
            ends = np.cumsum(counts)
            for t in np.flatnonzero(status):
                v = chosen_idx[t]
                pieces.append(tris[done:ends[t]])
                done = ends[t]
                exact = _triangulate_hole_exact(local, ring[offsets[v]:offsets[v + 1]], int(v))
                pieces.append(exact)
                counts[t] = len(exact)
            pieces.append(tris[done:])
            cap_tris, cap_counts = np.vstack(pieces), counts

            kept = ~chosen
            newidx = np.cumsum(kept) - 1
            keep_face = ~chosen[poly.faces].any(axis=1)
            faces = newidx[np.vstack([poly.faces[keep_face], cap_tris])]
            source = np.concatenate([np.full(int(keep_face.sum()), -1, np.int64),
                                     np.repeat(chosen_idx, cap_counts)])
            ids = self.level_vertex_ids[-1][kept]
            nxt = ConvexPolyhedron(coords[ids], faces, None if p0.point_indices is None
                                   else p0.point_indices[ids])
            if not nxt.euler_check():
                raise RuntimeError("hierarchy: a coarser level is not a closed surface")

            # removed neighbours of each new vertex, read off the hierarchy pointers
            new = source >= 0
            self._rn.append(unique_pairs_csr(faces[new].reshape(-1), np.repeat(source[new], 3),
                                             nxt.n_vertices, poly.n_vertices))
            owner = np.repeat(np.arange(poly.n_vertices), deg)
            self._ring.append((np.concatenate([[0], np.cumsum(np.where(chosen, deg, 0))]).astype(np.int64),
                               ring[chosen[owner]].astype(np.int64)))
            lengths = np.zeros(poly.n_vertices, np.int64)
            lengths[chosen_idx] = cap_counts
            self._cap.append((np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                              cap_tris.astype(np.int64)))

            self.removed.append(self.level_vertex_ids[-1][chosen_idx])
            self.levels.append(nxt)
            self.level_vertex_ids.append(ids)
            self.face_sources.append(source)
            self._up.append(np.flatnonzero(kept).astype(np.int64))
            if poly is not p0:  # adjacency of inner levels is cheap to recompute; free it
                for name in ("twins", "_rings", "degrees", "edges"):
                    poly.__dict__.pop(name, None)
            poly = nxt
        top = self.levels[-1]
        self._ring.append((np.zeros(top.n_vertices + 1, np.int64), np.zeros(0, np.int64)))
        self._cap.append((np.zeros(top.n_vertices + 1, np.int64), np.zeros((0, 3), np.int64)))

    def _pack(self) -> None:
        from .queries import distance_descent, extreme_descent

        self._extreme_kernel, self._distance_kernel = extreme_descent, distance_descent
        def cat_csr(parts):
            offs, vals, base = [], [], 0
            for o, v in parts:
                offs.append(o + base)
                vals.append(v)
                base += len(v)
            return np.concatenate(offs), (np.concatenate(vals) if vals else np.zeros(0, np.int64))

        self._coords = np.ascontiguousarray(self.levels[0].vertices)
        self._ids = np.concatenate(self.level_vertex_ids)
        self._ids_off = np.concatenate([[0], np.cumsum([len(i) for i in self.level_vertex_ids])]).astype(np.int64)
        self._up_cat = np.concatenate(self._up)
        self._rn_off, self._rn_idx = cat_csr(self._rn)
        self._ring_off, self._ring_idx = cat_csr(self._ring)
        self._cap_off, cap = cat_csr(self._cap)
        self._cap_idx = np.ascontiguousarray(cap.reshape(-1, 3))
        self._top = len(self.levels) - 1
        self._top_faces = np.ascontiguousarray(self.levels[-1].faces)
        self._scale = self.levels[0].scale
        self._zero = np.zeros(3)
        self._tol = 1e-9 * self._scale

    # ---- summary ---------------------------------------------------------------------
    @property
    def depth(self) -> int:
        """k, the index of the coarsest level."""
        return len(self.levels) - 1

    def stats(self) -> dict:
        """JSON-safe summary: level sizes, removed-set sizes, total size, build time."""
        return {"levels": len(self.levels),
                "level_vertices": [p.n_vertices for p in self.levels],
                "level_faces": [p.n_faces for p in self.levels],
                "removed": [len(r) for r in self.removed],
                "total_vertices": int(sum(p.n_vertices for p in self.levels)),
                "build_seconds": self.build_seconds}

    # ---- queries ---------------------------------------------------------------------
    def _extreme(self, c: np.ndarray, c0: float, e: np.ndarray, e0: float) -> tuple[int, int]:
        idx, visited = self._extreme_kernel(self._coords, self._ids, self._ids_off, self._up_cat,
                                       self._rn_off, self._rn_idx, self._top, c, float(c0), e, float(e0))
        return int(idx), int(visited)

    def extreme_vertex(self, direction) -> tuple[int, int]:
        """Vertex of P0 where a plane with normal ``direction``, moving along it from far
        away, first touches P0 (the maximiser of ``direction . v``).

        Parameters
        ----------
        direction : (3,) float, non-zero

        Returns
        -------
        (vertex index into ``levels[0].vertices``, vertices visited)
        """
        d = _vec3(direction, "direction", nonzero=True)
        return self._extreme(d, 0.0, self._zero, 1.0)

    def first_contact(self, line_point, line_direction, normal) -> tuple[int, float, int]:
        """Vertex where a plane rotating about a line first touches P0.

        The plane contains the line ``line_point + t line_direction`` and starts with unit
        normal ``n0`` (``normal`` made perpendicular to the line), with P0 strictly on the
        side ``n0 . (x - line_point) < 0``. It rotates right-handedly about
        ``line_direction``: ``n(θ) = cos θ n0 + sin θ (d × n0)``, until it touches P0 at
        angle ``θ`` in (0, π).

        Returns
        -------
        (vertex index into ``levels[0].vertices``, θ in radians, vertices visited)
        """
        o = _vec3(line_point, "line_point")
        d = _vec3(line_direction, "line_direction", nonzero=True)
        d /= np.linalg.norm(d)
        n0 = _vec3(normal, "normal", nonzero=True)
        n0 = n0 - (n0 @ d) * d
        if np.linalg.norm(n0) <= 1e-12 * np.linalg.norm(normal):
            raise InputError("normal must not be parallel to the rotation line")
        n0 /= np.linalg.norm(n0)
        front, visited = self.extreme_vertex(n0)
        if n0 @ (self._coords[front] - o) >= 0:
            raise InputError("the starting plane must have the polyhedron strictly behind it "
                             "(normal . (vertex - line_point) < 0 for all vertices)")
        m = np.cross(d, n0)
        idx, v2 = self._extreme(m, -(m @ o), -n0, n0 @ o)
        r = self._coords[idx] - o
        return idx, float(math.atan2(-(n0 @ r), m @ r)), visited + v2

    def _descent(self, point, tol: float):
        q = _vec3(point, "point")
        return self._distance_kernel(q, self._coords, self._ids, self._ids_off, self._up_cat,
                                self._rn_off, self._rn_idx, self._ring_off, self._ring_idx,
                                self._cap_off, self._cap_idx, self._top_faces, self._top, float(tol))

    def contains(self, point, tol: float | None = None) -> tuple[bool, int]:
        """Whether ``point`` is in P0 (solid, boundary included, within ``tol``).

        Parameters
        ----------
        point : (3,) float
        tol : float, optional
            Distance tolerance, same units; default 1e-9 of P0's bounding-box diagonal.

        Returns
        -------
        (inside, vertices visited)
        """
        inside, _, _, visited = self._descent(point, self._tol if tol is None else float(tol))
        return bool(inside), int(visited)

    def distance(self, point) -> tuple[float, np.ndarray, int]:
        """Euclidean distance from ``point`` to solid P0 and the closest point of P0.

        Returns
        -------
        (distance (0 inside), closest point (3,), vertices visited)
        """
        _, dist, x, visited = self._descent(point, 0.0)
        return float(dist), np.asarray(x), int(visited)
