"""The handout's incremental 3-D hull: points sorted by x, each joined to the hull of the
previous ones through orientation-determinant sign tests.

Points arrive in lexicographic (x, y, z) order, so the new point ``p[i]`` is always outside
the hull of ``p[0..i-1]`` (a point lexicographically larger than all of a set is not in its
convex hull) and always a vertex of the new hull; the previous point ``p[i-1]``, the
lexicographic maximum so far, is a vertex of the current hull and at least one of its faces
is visible from ``p[i]`` (the handout's "edge from p[i+1] to the closest point"). From there
a search over faces collects every face ``p[i]`` sees or is coplanar with — taking the
coplanar ones too is what keeps points inside faces and edges out of the vertex set — and
the horizon of that region is joined to ``p[i]``.
"""

from __future__ import annotations

import numpy as np

from ._planar import fan, planar_hull
from .predicates import orient3d


class _Mesh:
    """A closed triangulated surface under construction: faces, directed-edge map."""

    def __init__(self, points: np.ndarray) -> None:
        self.p = points
        self.faces: dict[int, tuple[int, int, int]] = {}
        self.edge: dict[tuple[int, int], int] = {}
        self.vface: dict[int, int] = {}
        self._next = 0

    def add(self, a: int, b: int, c: int) -> int:
        f = self._next
        self._next += 1
        self.faces[f] = (a, b, c)
        for u, w in ((a, b), (b, c), (c, a)):
            self.edge[(u, w)] = f
            self.vface[u] = f
        return f

    def remove(self, f: int) -> None:
        a, b, c = self.faces.pop(f)
        for u, w in ((a, b), (b, c), (c, a)):
            del self.edge[(u, w)]

    def sign(self, f: int, q: int) -> int:
        a, b, c = self.faces[f]
        return orient3d(self.p[a], self.p[b], self.p[c], self.p[q])

    def faces_around(self, v: int):
        f0 = self.vface[v]
        f = f0
        while True:
            yield f
            a, b, c = self.faces[f]
            prev = {a: c, b: a, c: b}[v]  # the edge (prev, v) of f; its twin (v, prev) is next
            f = self.edge[(v, prev)]
            if f == f0:
                return

    def insert(self, q: int, near: int) -> None:
        """Join point ``q`` (outside the current hull) to the hull; ``near`` is a vertex with
        a face visible from ``q``."""
        signs: dict[int, int] = {}
        start = None
        for f in self.faces_around(near):
            signs[f] = s = self.sign(f, q)
            if s > 0:
                start = f
                break
        if start is None:  # cannot happen for lexicographic insertion; stay correct anyway
            start = next((f for f in self.faces if self.sign(f, q) > 0), None)
            if start is None:
                raise RuntimeError("incremental hull: a new point sees no face")
        visible = {start}
        stack = [start]
        horizon: list[tuple[int, int]] = []
        while stack:
            f = stack.pop()
            a, b, c = self.faces[f]
            for u, w in ((a, b), (b, c), (c, a)):
                g = self.edge[(w, u)]
                if g in visible:
                    continue
                s = signs.get(g)
                if s is None:
                    signs[g] = s = self.sign(g, q)
                if s >= 0:
                    visible.add(g)
                    stack.append(g)
                else:
                    horizon.append((u, w))
        if len({u for u, _ in horizon}) != len(horizon):
            raise RuntimeError("incremental hull: the visible region is not a disk")
        for f in visible:
            self.remove(f)
        for u, w in horizon:
            self.add(u, w, q)

    def triangles(self) -> np.ndarray:
        return np.array(list(self.faces.values()), dtype=np.int64).reshape(-1, 3)


def incremental_hull(points: np.ndarray, apex: int) -> np.ndarray:
    """Hull triangles of distinct points in lexicographic order.

    Parameters
    ----------
    points : (N, 3) float64
        Distinct, sorted lexicographically by (x, y, z).
    apex : int
        Index of the first point off the plane of ``points[:apex]`` (which are coplanar and
        not all collinear).

    Returns
    -------
    (F, 3) int64 outward triangles, indices into ``points``.
    """
    mesh = _Mesh(points)
    base = planar_hull(points, np.arange(apex), inner=points[apex])
    for tri in fan(base):
        mesh.add(*tri)
    for j in range(len(base)):
        mesh.add(base[(j + 1) % len(base)], base[j], apex)
    for i in range(apex + 1, len(points)):
        mesh.insert(i, near=i - 1)
    return mesh.triangles()
