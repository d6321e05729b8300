"""Extents of planar patches: the seed paper's deformable circle, the convex hull, a concave
(alpha-shape) outline. All work on 2-D coordinates in the plane and return polygon vertex
indices, counter-clockwise."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

#: The paper leaves the number of sectors m to the operator; 16 keeps a rectangle's corners.
DEFAULT_SECTORS = 16

EXTENTS = ("circle", "hull", "concave")


def circle_extent(uv: np.ndarray, sectors: int = DEFAULT_SECTORS) -> np.ndarray:
    """The seed paper's deformable circle.

    The x-axis points from the centroid to the farthest point; each of ``sectors`` equal
    angular sectors contributes its farthest point. Empty sectors are skipped.

    Parameters
    ----------
    uv : (N, 2) float64
        Projected points in a right-handed in-plane frame (``u x v = normal``).
    sectors : int
        The paper's m.

    Returns
    -------
    (K,) int64
        Indices of the polygon's vertices, counter-clockwise.
    """
    if sectors < 3:
        raise InputError(f"sectors must be at least 3, got {sectors}")
    c = uv - uv.mean(axis=0)
    r = np.hypot(c[:, 0], c[:, 1])
    far = int(np.argmax(r))
    if r[far] == 0:
        return np.zeros(0, np.int64)
    ex = c[far] / r[far]
    ey = np.array([-ex[1], ex[0]])  # z x x, so the frame stays right-handed
    theta = np.mod(np.arctan2(c @ ey, c @ ex), 2 * np.pi)
    sector = np.minimum((theta * sectors / (2 * np.pi)).astype(np.int64), sectors - 1)
    # Farthest point per sector: sort by (sector, -r) and keep the first of each sector.
    order = np.lexsort((-r, sector))
    first = np.ones(len(order), bool)
    first[1:] = sector[order][1:] != sector[order][:-1]
    picked = order[first]
    return picked[r[picked] > 0].astype(np.int64)


def hull_extent(uv: np.ndarray) -> np.ndarray:
    """Vertices of the 2-D convex hull, counter-clockwise (indices into ``uv``)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(uv).vertices.astype(np.int64)  # CCW for 2-D input
    except (QhullError, ValueError):
        return circle_extent(uv)


def _spacing(uv: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(uv).query(uv, k=2)
    return float(np.median(d[:, 1]))


def concave_extent(uv: np.ndarray, alpha: float | None = None) -> np.ndarray:
    """Outline of the union of Delaunay triangles with circumradius <= ``alpha``.

    Follows notches and L-shapes that the hull and the circle bridge. The outer boundary
    loop of largest area is returned; at pinch vertices the walk turns as far left
    (counter-clockwise) as possible, which splits the boundary into simple loops.

    Parameters
    ----------
    uv : (N, 2) float64
    alpha : float, optional
        Circumradius limit; default 3 median nearest-neighbour spacings.

    Returns
    -------
    (K,) int64
        Polygon vertex indices, counter-clockwise; the convex hull when no loop forms.
    """
    from scipy.spatial import Delaunay, QhullError

    if len(uv) < 4:
        return hull_extent(uv)
    try:
        tri = Delaunay(uv)
    except (QhullError, ValueError):
        return circle_extent(uv)
    if alpha is None:
        alpha = 3.0 * _spacing(uv)
    s = tri.simplices
    a, b, c = uv[s[:, 0]], uv[s[:, 1]], uv[s[:, 2]]
    la = np.linalg.norm(b - c, axis=1)
    lb = np.linalg.norm(c - a, axis=1)
    lc = np.linalg.norm(a - b, axis=1)
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    area2 = np.abs(cross)
    radius = la * lb * lc / np.maximum(2 * area2, 1e-300)
    keep = radius <= alpha
    if keep.sum() < 1:
        return hull_extent(uv)
    s = s[keep]
    ccw = cross[keep] > 0
    s = np.where(ccw[:, None], s, s[:, [0, 2, 1]])
    edges = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    code = edges[:, 0] * len(uv) + edges[:, 1]
    rev = edges[:, 1] * len(uv) + edges[:, 0]
    boundary = edges[~np.isin(code, rev)]
    out: dict[int, list[int]] = {}
    for i, j in boundary:
        out.setdefault(int(i), []).append(int(j))
    used: set[tuple[int, int]] = set()
    best, best_area = None, 0.0
    for i0, j0 in boundary:
        if (int(i0), int(j0)) in used:
            continue
        loop = [int(i0)]
        prev, cur = int(i0), int(j0)
        used.add((prev, cur))
        while cur != loop[0] and len(loop) <= len(boundary):
            loop.append(cur)
            cands = [n for n in out.get(cur, []) if (cur, n) not in used]
            if not cands:
                break
            din = uv[cur] - uv[prev]
            if len(cands) > 1:
                # Sharpest left turn relative to the incoming direction.
                ang = [np.arctan2(din[0] * (uv[n] - uv[cur])[1] - din[1] * (uv[n] - uv[cur])[0],
                                  din @ (uv[n] - uv[cur])) for n in cands]
                nxt = cands[int(np.argmax(ang))]
            else:
                nxt = cands[0]
            used.add((cur, nxt))
            prev, cur = cur, nxt
        if cur != loop[0] or len(loop) < 3:
            continue
        p = uv[loop]
        area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
        if area > best_area:
            best, best_area = loop, area
    if best is None:
        return hull_extent(uv)
    return np.asarray(best, np.int64)


def polygon_extent(uv: np.ndarray, extent: str = "circle", sectors: int = DEFAULT_SECTORS,
                   alpha: float | None = None) -> np.ndarray:
    """Dispatch on ``extent`` (one of :data:`EXTENTS`); indices of a CCW polygon."""
    if extent == "circle":
        return circle_extent(uv, sectors)
    if extent == "hull":
        return hull_extent(uv)
    if extent == "concave":
        return concave_extent(uv, alpha)
    raise InputError(f"unknown extent {extent!r} (choose from {', '.join(EXTENTS)})")
