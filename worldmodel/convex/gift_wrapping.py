"""The handout's gift-wrapping 3-D hull: pivot a plane about hull edges, face to face.

The first point is the one with the least x (lexicographic minimum). The second comes from
rotating a plane about the line through it parallel to the z axis — exactly, this is one
step of 2-D gift wrapping on the (x, y) projection — and the first face from rotating the
plane about the line through the first two points. Every face found is the full polygon of
the points on its supporting plane (their planar hull, extreme points only), so coplanar
points never produce overlapping or sliver triangles; each unmatched polygon edge is
pivoted on until every edge has a face on both sides.

Pivoting uses exact orientation signs: the candidate point is replaced by any point on the
outer side of the candidate plane (the one the floating-point angles say rotates furthest,
to converge in one or two passes) until no point is outside.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ._planar import fan, planar_hull
from .predicates import collinear_batch, orient2d_batch, orient3d_batch


def _pivot(p: np.ndarray, a: int, b: int, c: int) -> tuple[int, np.ndarray]:
    """Rotate the plane through ``a, b, c`` about the line ``a b`` until no point lies on its
    positive side. Returns the last point hit and the exact signs of all points."""
    e = p[b] - p[a]
    e = e / np.linalg.norm(e)
    while True:
        s = orient3d_batch(p[a], p[b], p[c], p)
        out = np.flatnonzero(s > 0)
        if len(out) == 0:
            return c, s
        w0 = p[c] - p[a]
        u0 = w0 - (w0 @ e) * e
        u0 /= max(np.linalg.norm(u0), 1e-300)
        n0 = np.cross(e, u0)
        w = p[out] - p[a]
        c = int(out[np.argmax(np.arctan2(w @ n0, w @ u0))])


def _face_through(p: np.ndarray, s: np.ndarray) -> list[int]:
    """The polygon of the points with sign 0 (on the plane), oriented outward."""
    on = np.flatnonzero(s == 0)
    below = np.flatnonzero(s < 0)
    return planar_hull(p, on, inner=p[below[0]])


def _first_face(p: np.ndarray) -> list[int]:
    xy = p[:, :2]
    q = int(np.flatnonzero(np.any(xy != xy[0], axis=1))[0])
    while True:  # rotate a vertical plane about the z line through p[0]
        s = orient2d_batch(xy[0], xy[q], xy)
        right = np.flatnonzero(s < 0)
        if len(right) == 0:
            break
        d = xy[right] - xy[0]
        q = int(right[np.argmin(np.arctan2(d[:, 1], d[:, 0]))])
    on = np.flatnonzero(s == 0)
    inside = np.flatnonzero(s > 0)
    # the outer side of the vertical plane is to the right, so orient as seen from there
    if not np.all(collinear_batch(p[0], p[q], p[on])):
        return planar_hull(p, on, inner=p[inside[0]])
    a, b = int(on[0]), int(on[-1])  # the extremes of the touching segment: a hull edge
    _, s3 = _pivot(p, a, b, int(inside[0]))
    return _face_through(p, s3)


def gift_wrapping_hull(points: np.ndarray) -> np.ndarray:
    """Hull triangles of distinct points in lexicographic order that span 3-D.

    Parameters
    ----------
    points : (N, 3) float64, distinct, sorted lexicographically

    Returns
    -------
    (F, 3) int64 outward triangles, indices into ``points``.
    """
    polygons: list[list[int]] = []
    owner: dict[tuple[int, int], int] = {}
    queue: deque[tuple[int, int, int]] = deque()

    def add(poly: list[int]) -> None:
        pid = len(polygons)
        polygons.append(poly)
        m = len(poly)
        for j in range(m):
            u, w = poly[j], poly[(j + 1) % m]
            if (u, w) in owner:
                raise RuntimeError("gift wrapping: an edge was wrapped twice (inconsistent signs)")
            owner[(u, w)] = pid
            queue.append((u, w, poly[(j + 2) % m]))

    add(_first_face(points))
    while queue:
        u, w, c = queue.popleft()
        if (w, u) in owner:
            continue
        _, s = _pivot(points, w, u, c)
        poly = _face_through(points, s)
        k = poly.index(w) if w in poly else -1
        if k < 0 or poly[(k + 1) % len(poly)] != u:
            raise RuntimeError("gift wrapping: the pivoted face does not contain its edge")
        add(poly)
    return np.array([t for poly in polygons for t in fan(poly)], dtype=np.int64).reshape(-1, 3)
