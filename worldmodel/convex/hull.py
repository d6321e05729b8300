"""``convex_hull(points, method)``: the three hull algorithms behind one exact contract.

Whatever the method, the result is the hull of the distinct input points with exactly the
extreme points as vertices (no point inside a face or an edge, decided with exact signs),
triangulated with outward faces, vertices sorted by the index of their first occurrence in
the input. So all three methods return the same ``vertices`` array for the same input; only
the triangulation of coplanar faces may differ.

``qhull`` (the default) runs Qhull through scipy and then verifies its answer exactly:
facets Qhull merged are re-triangulated from the exact planar hull of their vertices, and
every edge, every triangle and every point Qhull called coplanar is checked with exact
signs. Should anything fail — near-degenerate input that Qhull's roundoff merged — the hull
is recomputed with the exact incremental algorithm from Qhull's vertices and coplanar points
(every other point is inside by more than roundoff). Qhull's joggle (``QJ``) is not used: it
moves points, so its vertex set may contain points that are not extreme.
"""

from __future__ import annotations

import numpy as np

from ..errors import FitError, InputError
from ._planar import fan, planar_hull
from .gift_wrapping import gift_wrapping_hull
from .incremental import incremental_hull
from .polyhedron import ConvexPolyhedron, half_edge_twins
from .predicates import collinear_batch, lexsort_unique, orient3d, orient3d_batch

METHODS = ("qhull", "incremental", "gift_wrapping")


def check_points(points, name: str = "points") -> np.ndarray:
    """``points`` as a finite (N, 3) float64 array, or an :class:`InputError` naming it."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be numeric (N, 3)") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} must be finite ({int(np.sum(~np.isfinite(p).all(1)))} rows are not)")
    return p


def _spanning(u: np.ndarray) -> int:
    """Index of the first lexicographically sorted distinct point off the plane of the ones
    before it (the incremental algorithm's apex); raises FitError when there is none."""
    n = len(u)
    if n < 4:
        raise FitError(f"a 3-D convex hull needs at least 4 distinct points, got {n}")
    off_line = np.flatnonzero(~collinear_batch(u[0], u[1], u))
    if len(off_line) == 0:
        raise FitError(f"all {n} distinct points are collinear: no 3-D hull")
    k = int(off_line[0])
    off_plane = np.flatnonzero(orient3d_batch(u[0], u[1], u[k], u) != 0)
    if len(off_plane) == 0:
        raise FitError(f"all {n} distinct points are coplanar: no 3-D hull")
    return int(off_plane[0])


def _qhull_faces(u: np.ndarray) -> np.ndarray | None:
    """Qhull's triangles made exact, or None when exact verification fails."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        h = ConvexHull(u, qhull_options="Qc")
    except QhullError:
        return None
    simp = h.simplices.astype(np.int64)
    a, b, c = (u[simp[:, k]] for k in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), h.equations[:, :3]) < 0
    simp[flip] = simp[flip][:, [0, 2, 1]]
    # Triangles of one merged facet share its hyperplane and are linked through neighbours.
    nb = h.neighbors
    same = np.all(h.equations[nb] == h.equations[:, None, :], axis=2)
    multi = same.any(axis=1)
    group = np.arange(len(simp))
    if np.any(multi):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        rows, cols = np.nonzero(same)
        graph = coo_matrix((np.ones(len(rows)), (rows, nb[rows, cols])), shape=(len(simp),) * 2)
        group = connected_components(graph, directed=False)[1]
    tris = [simp[~multi]]
    if np.any(multi):
        centre = u[h.vertices].mean(axis=0)
        order = np.argsort(group[multi], kind="stable")
        gs = group[multi][order]
        ts = simp[multi][order]
        cuts = np.flatnonzero(np.diff(gs)) + 1
        for block in np.split(ts, cuts):
            verts = np.unique(block)
            # a non-degenerate reference triangle and an exact off-plane point
            area = np.linalg.norm(np.cross(u[block[:, 1]] - u[block[:, 0]],
                                           u[block[:, 2]] - u[block[:, 0]]), axis=1)
            ref = block[int(np.argmax(area))]
            if collinear_batch(u[ref[0]], u[ref[1]], u[ref[2]]):
                return None
            if np.any(orient3d_batch(u[ref[0]], u[ref[1]], u[ref[2]], u[verts]) != 0):
                return None
            if orient3d(u[ref[0]], u[ref[1]], u[ref[2]], centre) >= 0:
                return None
            tris.append(np.array(fan(planar_hull(u, verts, inner=centre)), dtype=np.int64).reshape(-1, 3))
    faces = np.vstack(tris)
    if not _exactly_convex(u, faces):
        return None
    if len(h.coplanar) and not _inside_exactly(u, faces, h.coplanar[:, 0]):
        return None
    return faces


def _exactly_convex(u: np.ndarray, faces: np.ndarray) -> bool:
    """Closed sphere, non-degenerate triangles, every edge convex or flat (exact)."""
    try:
        twin = half_edge_twins(faces, len(u))
    except ValueError:
        return False
    if np.any(twin < 0):
        return False
    used = np.count_nonzero(np.bincount(faces.reshape(-1), minlength=len(u)))
    n_edges = len(faces) * 3 // 2
    if used - n_edges + len(faces) != 2:
        return False
    a, b, c = (u[faces[:, k]] for k in range(3))
    if np.any(collinear_batch(a, b, c)):
        return False
    # one sign per edge: the two half-edges of an edge give the same tetrahedron
    h = np.flatnonzero(np.arange(3 * len(faces)) < twin)
    t = twin[h]
    opp = faces[t // 3, (t % 3 + 2) % 3]
    f = faces[h // 3]
    return bool(np.all(orient3d_batch(u[f[:, 0]], u[f[:, 1]], u[f[:, 2]], u[opp]) <= 0))


def _inside_exactly(u: np.ndarray, faces: np.ndarray, points: np.ndarray) -> bool:
    """Whether the given points are inside or on the (exactly convex) surface."""
    a, b, c = (u[faces[:, k]][None] for k in range(3))
    chunk = max(1, 2_000_000 // len(faces))  # bounded memory for points x faces signs
    return all(not np.any(orient3d_batch(a, b, c, u[points[i:i + chunk]][:, None, :]) > 0)
               for i in range(0, len(points), chunk))


def hull_faces(u: np.ndarray, method: str) -> np.ndarray:
    """Outward hull triangles of distinct, lexicographically sorted points ``u``."""
    apex = _spanning(u)
    if method == "incremental":
        return incremental_hull(u, apex)
    if method == "gift_wrapping":
        return gift_wrapping_hull(u)
    faces = _qhull_faces(u)
    if faces is None:
        from scipy.spatial import ConvexHull, QhullError

        try:
            h = ConvexHull(u, qhull_options="Qc")
            cand = np.unique(np.concatenate([h.vertices, h.coplanar[:, 0]]))
        except QhullError:
            cand = np.arange(len(u))
        sub = u[cand]
        faces = cand[incremental_hull(sub, _spanning(sub))]
    return faces


def convex_hull(points, method: str = "qhull") -> ConvexPolyhedron:
    """Convex hull of 3-D points with exactly the extreme points as vertices.

    Parameters
    ----------
    points : (N, 3) float64, any frame/units
        Duplicates are allowed; the input is not modified.
    method : {"qhull", "incremental", "gift_wrapping"}
        ``qhull``: scipy's Qhull, verified and repaired exactly (fast, the default).
        ``incremental``: the handout's x-sorted incremental algorithm (exact, O(n^2) worst).
        ``gift_wrapping``: the handout's face-to-face plane pivoting (exact, O(n h)).

    Returns
    -------
    ConvexPolyhedron
        ``vertices`` (V, 3) in the order of their first occurrence in ``points``,
        ``point_indices`` (V,) those indices, ``faces`` (F, 3) outward.

    Raises
    ------
    InputError
        ``points`` is not a finite (N, 3) array or ``method`` is unknown.
    FitError
        Fewer than 4 distinct points, or all of them collinear or coplanar.

    Examples
    --------
    The corners of a unit cube and 50 points inside it: the hull keeps the corners only.

    >>> import numpy as np
    >>> cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    >>> inside = np.random.default_rng(0).uniform(0.1, 0.9, (50, 3))
    >>> hull = convex_hull(np.vstack([cube, inside]))
    >>> len(hull.vertices), len(hull.faces), hull.point_indices.tolist()
    (8, 12, [0, 1, 2, 3, 4, 5, 6, 7])
    >>> round(hull.volume, 12)
    1.0
    """
    if method not in METHODS:
        raise InputError(f"unknown hull method {method!r}; choose one of {', '.join(METHODS)}")
    p = check_points(points)
    order, _ = lexsort_unique(p)
    u = p[order] + 0.0
    faces = hull_faces(u, method)
    used = np.flatnonzero(np.bincount(faces.reshape(-1), minlength=len(u)))
    point_idx = order[used]
    by_input = np.argsort(point_idx, kind="stable")
    remap = np.empty(len(u), dtype=np.int64)
    remap[used[by_input]] = np.arange(len(used))
    return ConvexPolyhedron(vertices=u[used[by_input]], faces=remap[faces],
                            point_indices=point_idx[by_input])
