"""Convex polyhedra: exact 3-D hulls and the Dobkin-Kirkpatrick hierarchy.

- :func:`convex_hull` — Qhull (verified exactly), the handout's incremental and
  gift-wrapping algorithms; all return the extreme points only.
- :class:`ConvexPolyhedron` — vertices, outward triangles, half-edges, cyclic neighbours,
  Euler check, volume, area.
- :class:`ConvexHierarchy` — P0 ... Pk by removing independent low-degree vertices;
  O(log n) extreme-vertex, rotating-plane contact, point-inclusion and distance queries.
- :func:`to_primitive` — the world model's ``convex`` primitive.

Owns exact convex geometry; imports numpy, scipy (Qhull), numba and, of worldmodel, only
its errors, tolerances and primitives.
"""

from .hierarchy import ConvexHierarchy
from .hull import METHODS, convex_hull
from .polyhedron import ConvexPolyhedron, to_primitive

__all__ = ["METHODS", "ConvexHierarchy", "ConvexPolyhedron", "convex_hull", "to_primitive"]
