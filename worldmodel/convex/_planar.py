"""Convex polygons of coplanar 3-D points, shared by the hull algorithms."""

from __future__ import annotations

import numpy as np

from .predicates import orient3d


def planar_hull(points: np.ndarray, idx: np.ndarray, inner: np.ndarray) -> list[int]:
    """Extreme points of coplanar points as a polygon, counter-clockwise seen from the side
    opposite ``inner`` (Andrew's monotone chain with exact turns).

    Parameters
    ----------
    points : (N, 3) float64
    idx : (M,) int, M >= 3
        The coplanar points (rows of ``points``) in lexicographic order of coordinates:
        lexicographic order restricted to a plane is the order of a generic linear
        functional, which is all the monotone chain needs.
    inner : (3,) float64
        A point strictly off the plane; the polygon is oriented as an outward face of a
        solid that contains ``inner``.

    Returns
    -------
    Polygon vertices (indices into ``points``), collinear points removed.
    """
    def left(i: int, j: int, k: int) -> bool:
        return orient3d(points[i], points[j], points[k], inner) < 0

    lower: list[int] = []
    for i in idx:
        while len(lower) >= 2 and not left(lower[-2], lower[-1], i):
            lower.pop()
        lower.append(int(i))
    upper: list[int] = []
    for i in idx[::-1]:
        while len(upper) >= 2 and not left(upper[-2], upper[-1], i):
            upper.pop()
        upper.append(int(i))
    return lower[:-1] + upper[:-1]


def fan(polygon: list[int]) -> list[tuple[int, int, int]]:
    """Triangles of a convex polygon, fanned from its first vertex (orientation kept)."""
    return [(polygon[0], polygon[k], polygon[k + 1]) for k in range(1, len(polygon) - 1)]
