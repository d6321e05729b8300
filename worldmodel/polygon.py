"""Simple 2-D polygons: clean-up, ear-clipping triangulation, convex decomposition.

Plane extents are polygons in the plane's own frame; display meshes triangulate them and
collision scenes split them into convex pieces (FCL's prisms must be convex).
"""

from __future__ import annotations

import numpy as np

POLY_TOL = 1e-9  # relative to the polygon's extent


def polygon_area2(p: np.ndarray) -> float:
    """Twice the signed area of a closed 2-D polygon (positive counter-clockwise)."""
    x, y = p[:, 0], p[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def is_convex_ccw(p: np.ndarray, tol: float) -> bool:
    """Whether a counter-clockwise polygon turns left (or straight, within ``tol``) everywhere."""
    e = np.roll(p, -1, axis=0) - p
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(cross >= -tol))


def clean_polygon(p: np.ndarray, tol: float) -> np.ndarray:
    """Drop repeated and collinear vertices of a closed 2-D polygon (K, 2)."""
    keep = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1) > tol
    p = p[keep]
    changed = True
    while changed and len(p) >= 3:
        e0 = p - np.roll(p, 1, axis=0)
        e1 = np.roll(p, -1, axis=0) - p
        cross = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
        scale = np.linalg.norm(e0, axis=1) * np.linalg.norm(e1, axis=1)
        flat = np.abs(cross) <= tol * np.maximum(scale, tol)
        changed = bool(np.any(flat))
        if changed:
            p = p[~flat]
    return p


def ear_clip(p: np.ndarray) -> list[list[int]]:
    """Triangulate a simple counter-clockwise polygon (K, 2) by ear clipping.

    Returns index triples into ``p``, counter-clockwise. A self-intersecting polygon has
    no ear at some point; the rest is then fanned (best effort, documented).
    """
    idx = list(range(len(p)))
    tris: list[list[int]] = []

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3 and guard < 10 * len(p) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = p[i0], p[i1], p[i2]
            if cross(a, b, c) <= 0:
                continue
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                q = p[j]
                if cross(a, b, q) >= 0 and cross(b, c, q) >= 0 and cross(c, a, q) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append([i0, i1, i2])
                idx.pop(k)
                break
        else:
            tris.extend([idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1))
            return tris
    tris.append(idx[:3])
    return tris


def merge_convex(p: np.ndarray, tris: list[list[int]], tol: float) -> list[list[int]]:
    """Hertel-Mehlhorn: merge triangles across diagonals while the union stays convex."""
    polys = [list(t) for t in tris]
    merged = True
    while merged:
        merged = False
        for a in range(len(polys)):
            for b in range(a + 1, len(polys)):
                pa, pb = polys[a], polys[b]
                shared = None
                for i in range(len(pa)):
                    u, v = pa[i], pa[(i + 1) % len(pa)]
                    for j in range(len(pb)):
                        if pb[j] == v and pb[(j + 1) % len(pb)] == u:
                            shared = (i, j)
                            break
                    if shared:
                        break
                if not shared:
                    continue
                i, j = shared
                ra = pa[i + 1:] + pa[:i + 1]  # from v round to u
                rb = pb[j + 1:] + pb[:j + 1]  # from u round to v
                union = ra[:-1] + rb[:-1]
                if is_convex_ccw(p[union], tol):
                    polys[a] = union
                    polys.pop(b)
                    merged = True
                    break
            if merged:
                break
    return polys


def _prepared(polygon2d: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The cleaned, counter-clockwise polygon and the area tolerance, or None if degenerate."""
    p = np.asarray(polygon2d, dtype=np.float64)
    scale = float(np.ptp(p, axis=0).max()) if len(p) else 0.0
    if len(p) < 3 or scale <= 0:
        return None
    tol = POLY_TOL * scale
    p = clean_polygon(p, tol)
    if len(p) < 3 or abs(polygon_area2(p)) <= tol * scale:
        return None
    if polygon_area2(p) < 0:
        p = p[::-1].copy()
    return p, tol * scale


def convex_polygon_pieces(polygon2d: np.ndarray) -> list[np.ndarray]:
    """Split a simple 2-D polygon into convex counter-clockwise pieces.

    Parameters
    ----------
    polygon2d : (K, 2) float64
        Vertices in order (either orientation).

    Returns
    -------
    list of (M, 2) float64
        Convex pieces; empty for a degenerate (zero-area) polygon.
    """
    prep = _prepared(polygon2d)
    if prep is None:
        return []
    p, area_tol = prep
    if is_convex_ccw(p, area_tol):
        return [p]
    return [p[poly] for poly in merge_convex(p, ear_clip(p), area_tol) if abs(polygon_area2(p[poly])) > area_tol]


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (M,) of points ``q`` (M, 2) from the segment ``a``-``b``."""
    ab = b - a
    t = np.clip((q - a) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[:, None] * ab), axis=1)


def _left(o: np.ndarray, u: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(M,) twice the signed area of (o, u, q) per point q: positive left of o -> u."""
    return (u[0] - o[0]) * (q[:, 1] - o[1]) - (u[1] - o[1]) * (q[:, 0] - o[0])


def fill_notches(polygon2d: np.ndarray, depth: float) -> np.ndarray:
    """Fill the polygon's notches no deeper than ``depth``: a superset whose outline stays
    within ``depth`` of the original one, with fewer reflex vertices.

    A reflex vertex is cut off (its two edges replaced by the chord between its
    neighbours) when every original vertex the chord replaces lies within ``depth`` of
    the chord, and no remaining vertex lies in the triangle the cut adds (so the polygon
    stays simple). Every added point then lies within ``depth`` of the original outline,
    and the polygon only grows. Collision scenes split plane extents into convex prisms;
    a ragged outline of a scan's plane splits into many, and filling the notches that a
    primitive's own margin already covers (the margin inflates the prism by ``depth``
    everywhere) makes fewer, larger pieces.

    Parameters
    ----------
    polygon2d : (K, 2) float64
        A simple polygon, vertices in order (either orientation).
    depth : float
        The largest distance (same unit) from the original outline that a filled point may have.

    Returns
    -------
    (L, 2) float64
        A subsequence of the cleaned, counter-clockwise vertices (all of them when
        ``depth <= 0`` or nothing qualifies); the input itself if degenerate.

    Examples
    --------
    A 1 x 1 square with a 1 cm deep, 0.2 wide notch in its top edge:

    >>> sq = np.array([[0, 0], [1, 0], [1, 1], [0.6, 1], [0.5, 0.99], [0.4, 1], [0, 1.0]])
    >>> len(fill_notches(sq, 0.02)), len(fill_notches(sq, 0.005))
    (4, 7)
    """
    prep = _prepared(polygon2d)
    if prep is None:
        return np.asarray(polygon2d, dtype=np.float64)
    p, area_tol = prep
    if not depth > 0:
        return p
    n = len(p)
    idx = list(range(n))  # the remaining vertices, as indices into p (in order)
    changed = True
    while changed and len(idx) > 3:
        changed = False
        for k in range(len(idx)):
            m = len(idx)
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % m]
            a, b, c = p[i0], p[i1], p[i2]
            cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            if cross >= -area_tol:
                continue  # convex (or straight): not a notch
            replaced = p[np.arange(i0 + 1, i0 + 1 + (i2 - i0 - 1) % n) % n]  # every original vertex between i0 and i2
            if np.any(_segment_distance(replaced, a, c) > depth):
                continue
            others = p[[j for j in idx if j not in (i0, i1, i2)]]
            # the added triangle (a, c, b), counter-clockwise: no remaining vertex in it or
            # on its boundary
            if len(others) and np.any((_left(a, c, others) >= -area_tol) & (_left(c, b, others) >= -area_tol)
                                      & (_left(b, a, others) >= -area_tol)):
                continue
            idx.pop(k)
            changed = True
            break
    return clean_polygon(p[idx], POLY_TOL * float(np.ptp(p, axis=0).max()))


def triangulate_polygon(polygon2d: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) of a simple polygon (K, 2): indices into the input, each
    counter-clockwise in the plane (whatever the input's orientation); empty for a
    degenerate polygon."""
    p = np.asarray(polygon2d, dtype=np.float64)
    if len(p) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    area = polygon_area2(p)
    if abs(area) <= POLY_TOL * float(np.ptp(p, axis=0).max()) ** 2:
        return np.zeros((0, 3), dtype=np.int64)
    order = np.arange(len(p)) if area > 0 else np.arange(len(p))[::-1]
    tris = np.asarray(ear_clip(p[order]), dtype=np.int64).reshape(-1, 3)
    tris = order[tris]
    return tris
