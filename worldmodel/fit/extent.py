"""Extents of planar patches: the seed paper's deformable circle, the convex hull, a concave
(alpha-shape) outline. All work on 2-D coordinates in the plane and return polygon vertex
indices, counter-clockwise."""

from __future__ import annotations

import numpy as np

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
        raise ValueError(f"sectors must be at least 3, got {sectors}")
    c = uv - uv.mean(axis=0)
    r = np.hypot(c[:, 0], c[:, 1])
    far = int(np.argmax(r))
    if r[far] == 0:
        return np.zeros(0, np.int64)
    ex = c[far] / r[far]
    ey = np.array([-ex[1], ex[0]])  # z x x, so the frame stays right-handed
    theta = np.mod(np.arctan2(c @ ey, c @ ex), 2 * np.pi)
    sector = np.minimum((theta * sectors / (2 * np.pi)).astype(np.int64), sectors - 1)
    # Farthest point per sector, the lowest index among equally far ones (what the first of
    # each sector after a stable sort by (sector, -r) is), in sector order: one pass for
    # each sector's largest r, then the first point that reaches it (no sort of all points).
    best = np.full(sectors, -np.inf)
    np.maximum.at(best, sector, r)
    hit = np.flatnonzero(r == best[sector])  # ascending: lowest index first
    _, first = np.unique(sector[hit], return_index=True)
    picked = hit[first]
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

    d, _ = cKDTree(uv, balanced_tree=False, compact_nodes=False).query(uv, k=2)  # distances only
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
    raise ValueError(f"unknown extent {extent!r} (choose from {', '.join(EXTENTS)})")


#: Growth of each extent's polygon in boundary sampling spacings (median nearest-neighbour
#: distance of the points along the boundary), measured by ``benchmarks/extent_growth.py``:
#: the factor whose polygon's mean gap to the edges of true rectangles (regular and jittered
#: grids, spacings 1 and 3 cm) is smallest, so the extent reaches the true edge in
#: expectation. The circle keeps one point per sector, a typical rather than an extreme one,
#: and falls short by about 0.4 spacings; the hull's edges rest on the most extreme points
#: and fall short by only about 0.1; the concave outline, zigzagging along the boundary
#: points, by about 0.4.
GROW_FACTORS = {"circle": 0.4, "hull": 0.1, "concave": 0.4}
#: Points probed for the patch-wide spacing estimate.
SPACING_PROBES = 4000


def boundary_spacing(uv: np.ndarray, polygon: np.ndarray) -> float:
    """Median nearest-neighbour distance of the points near a polygon's boundary.

    The sampling spacing where it matters for the extent: a scan's spacing grows with range
    and incidence, so the spacing along the outline, not the patch average, says how far the
    outermost points may lie inside the true edge.

    Parameters
    ----------
    uv : (N, 2) float64
        The patch's projected points.
    polygon : (K, 2) float64
        Its extent polygon.

    Returns
    -------
    float
        The spacing (units of ``uv``); 0 for fewer than 2 distinct points.
    """
    from scipy.spatial import cKDTree

    if len(uv) < 2 or len(polygon) < 2:
        return 0.0
    # distances only: the tree's shape does not enter them, and sliding-midpoint splits
    # without shrunk boxes are 1.5x faster to build and to query
    tree = cKDTree(uv, balanced_tree=False, compact_nodes=False)
    # The patch-wide spacing from an evenly strided subsample: large patches (a 100k-point
    # table) need only a few thousand nearest-neighbour queries for a stable median.
    probe = uv[np.linspace(0, len(uv) - 1, min(len(uv), SPACING_PROBES)).astype(np.int64)]
    overall = float(np.median(tree.query(probe, k=2)[0][:, 1]))
    if overall <= 0:
        return 0.0
    # Sample the outline at a fraction of the spacing; points within 2 spacings of it are
    # the boundary band.
    a, b = polygon, np.roll(polygon, -1, axis=0)
    length = np.linalg.norm(b - a, axis=1)
    steps = np.minimum(np.ceil(length / (0.5 * overall)).astype(np.int64), 10_000) + 1
    samples = np.concatenate([a[i] + np.linspace(0.0, 1.0, steps[i], endpoint=False)[:, None] * (b[i] - a[i])
                              for i in range(len(a))])
    band = _near_samples(uv, samples, 2.0 * overall)
    if len(band) < 3:
        return overall
    return float(np.median(tree.query(uv[band], k=2)[0][:, 1]))


def _near_samples(uv: np.ndarray, samples: np.ndarray, radius: float) -> np.ndarray:
    """Indices (ascending) of the points ``uv`` within ``radius`` of some of ``samples``.

    Only points in the cells (of edge ``radius``) next to a sample's cell can be that
    close, so only they are queried: a large patch's interior, most of its points, is
    skipped without a tree query."""
    from scipy.spatial import cKDTree

    from ..sets import isin_sorted, unique_sorted

    lo = np.minimum(uv.min(axis=0), samples.min(axis=0)) - 2.0 * radius
    cs = np.floor((samples - lo) / radius).astype(np.int64)
    cu = np.floor((uv - lo) / radius).astype(np.int64)
    width = int(max(cs[:, 1].max(), cu[:, 1].max())) + 2
    occupied = unique_sorted(cs[:, 0] * width + cs[:, 1])
    offsets = np.array([di * width + dj for di in (-1, 0, 1) for dj in (-1, 0, 1)])
    shell = unique_sorted(occupied[:, None] + offsets[None, :])
    cand = np.flatnonzero(isin_sorted(cu[:, 0] * width + cu[:, 1], shell))
    if len(cand) == 0:
        return cand
    dist, _ = cKDTree(samples).query(uv[cand], k=1, distance_upper_bound=radius)
    return cand[dist <= radius]


def _signed_area(p: np.ndarray) -> float:
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def _is_simple(p: np.ndarray) -> bool:
    """No two non-adjacent edges of the closed polygon ``p`` intersect."""
    k = len(p)
    if k < 4:
        return True
    a, b = p, np.roll(p, -1, axis=0)
    i, j = np.triu_indices(k, 2)
    keep = ~((i == 0) & (j == k - 1))  # the closing edge touches edge 0
    i, j = i[keep], j[keep]

    def orient(p1, p2, p3):
        return (p2[:, 0] - p1[:, 0]) * (p3[:, 1] - p1[:, 1]) - (p2[:, 1] - p1[:, 1]) * (p3[:, 0] - p1[:, 0])

    d1 = orient(a[i], b[i], a[j])
    d2 = orient(a[i], b[i], b[j])
    d3 = orient(a[j], b[j], a[i])
    d4 = orient(a[j], b[j], b[i])
    return not bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def _covers(q: np.ndarray, pts: np.ndarray, tol: float) -> bool:
    """Whether every point of ``pts`` lies inside the simple polygon ``q`` or within ``tol``
    of its boundary (even-odd rule, then the distance to the nearest edge)."""
    a, b = q, np.roll(q, -1, axis=0)
    x, y = pts[:, 0:1], pts[:, 1:2]
    crosses = ((a[:, 1] > y) != (b[:, 1] > y)) & (
        x < (b[:, 0] - a[:, 0]) * (y - a[:, 1]) / np.where(b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1]) + a[:, 0])
    inside = np.count_nonzero(crosses, axis=1) % 2 == 1
    if inside.all():
        return True
    out = pts[~inside]
    ab = b - a
    t = np.clip(np.einsum("kij,ij->ki", out[:, None] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0, 1)
    d = np.linalg.norm(out[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
    return bool(np.all(d <= tol))


def _restore_corners(p: np.ndarray, tol: float) -> np.ndarray:
    """Replace short edges that chamfer a convex corner by the corner itself.

    A sampled corner is cut: its outline has a short edge between two convex vertices where
    the true surface has a vertex. Where the lines of the two neighbouring edges meet outside
    that edge, within ``tol`` of it, and the edge is shorter than ``tol``, its two endpoints
    become that meeting point (the polygon only gains the small triangle outside the edge).
    """
    p = p.copy()
    changed = True
    while changed and len(p) > 3:
        changed = False
        e = np.roll(p, -1, axis=0) - p
        length = np.linalg.norm(e, axis=1)
        for i in np.argsort(length):
            if length[i] >= tol:
                break
            k = len(p)
            a0, a1, b0, b1 = p[i - 1], p[i], p[(i + 1) % k], p[(i + 2) % k]
            da, db = a1 - a0, b1 - b0
            den = da[0] * db[1] - da[1] * db[0]
            # Convex at both ends of edge i (left turns) and the neighbours not parallel.
            ei = b0 - a1
            if den <= 1e-12 * np.linalg.norm(da) * np.linalg.norm(db):
                continue
            if da[0] * ei[1] - da[1] * ei[0] <= 0 or ei[0] * db[1] - ei[1] * db[0] <= 0:
                continue
            t = ((b0 - a0)[0] * db[1] - (b0 - a0)[1] * db[0]) / den
            x = a0 + t * da
            if t < 1.0 or np.linalg.norm(x - 0.5 * (a1 + b0)) > tol:
                continue
            q = np.delete(p, (i + 1) % k, axis=0)
            q[i if (i + 1) % k else i - 1] = x
            if _is_simple(q):
                p, changed = q, True
                break
    return p


def grow_polygon(polygon: np.ndarray, amount: float, max_miter: float = 3.0,
                 corner: float = 0.0) -> np.ndarray:
    """Offset a simple CCW polygon outward by ``amount``.

    Each edge moves outward along its normal by ``amount`` and neighbouring offset edges are
    intersected (a mitre join), which is the exact offset of a convex polygon; the mitre is
    capped at ``max_miter * amount`` at very sharp corners. Edges of zero length are dropped.
    When the mitred polygon is not simple (short edges at reflex vertices of a concave
    outline), or does not contain the input, each vertex moves by ``amount`` along its vertex
    normal instead, and if that fails too, the polygon is returned unchanged: the result is
    always simple, CCW, and contains every vertex of the input.

    Parameters
    ----------
    polygon : (K, 2) float64
        Counter-clockwise vertices.
    amount : float
        Offset distance (>= 0), units of ``polygon``.
    max_miter : float
        Cap on the vertex displacement, in units of ``amount``.
    corner : float
        Before the offset, edges shorter than ``corner`` that cut a convex corner are
        replaced by the corner where their neighbours' lines meet (within ``corner``): the
        outermost points of a sampled corner miss it by about a spacing. 0 keeps them.

    Returns
    -------
    (K', 2) float64
        The grown polygon, K' <= K, counter-clockwise.
    """
    p = np.asarray(polygon, float)
    if amount <= 0 or len(p) < 3:
        return p.copy()
    keep = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1) > 0
    p = p[keep]
    if len(p) < 3 or _signed_area(p) <= 0:
        return np.asarray(polygon, float).copy()
    if corner > 0:
        p = _restore_corners(p, corner)
    e = np.roll(p, -1, axis=0) - p
    n_out = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    n_in = np.roll(n_out, 1, axis=0)  # normal of the edge ending at each vertex
    bis = n_in + n_out
    norm = np.linalg.norm(bis, axis=1)
    # A vertex where the outline folds back on itself has no bisector: use the edge normal.
    bis = np.where(norm[:, None] > 1e-9, bis / np.maximum(norm, 1e-300)[:, None], n_out)
    cos_half = np.sum(bis * n_out, axis=1)
    miter = amount / np.maximum(cos_half, 1.0 / max_miter)
    original = np.asarray(polygon, float)
    tol = 1e-9 * max(float(np.abs(original).max()), float(amount))
    for shift in (miter, np.full(len(p), float(amount))):
        q = p + shift[:, None] * bis
        if _signed_area(q) >= _signed_area(p) and _is_simple(q) and _covers(q, original, tol):
            return q
    return p if _covers(p, original, tol) else original.copy()
