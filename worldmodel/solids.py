"""Distances from points to the solids of :class:`~worldmodel.pieces.Piece` s, in numpy.

What the compiled checker (:mod:`planning.kernels`) computes per robot sphere, computed here
per scan point, so the build can tell which points the obstacle set already contains (a
point is *covered* when its distance to some piece is at most that piece's margin). Exact
Euclidean distances outside every convex piece; inside, a negative value (the depth for
spheres, boxes, cylinders, cones and prisms, a lower bound of it elsewhere: the sign is what
coverage needs).
"""

from __future__ import annotations

import math

import numpy as np

from .pieces import Piece
from .primitives import ellipsoid_signed_distance

__all__ = ["covered", "piece_distance", "pieces_distance", "polygon_signed_distance", "triangles_distance"]


def polygon_signed_distance(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) from 2-D points to a convex CCW polygon.

    Parameters
    ----------
    q : (N, 2) float64
    poly : (K, 2) float64, convex, counter-clockwise, K >= 3

    Examples
    --------
    >>> sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    >>> polygon_signed_distance(np.array([[0.5, 0.5], [2.0, 0.5], [2.0, 2.0]]), sq).round(4).tolist()
    [-0.5, 1.0, 1.4142]
    """
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(poly, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v  # (K, 2)
    length = np.maximum(np.linalg.norm(e, axis=1), 1e-300)
    n = np.column_stack([e[:, 1], -e[:, 0]]) / length[:, None]  # outward for CCW
    rel = q[:, None, :] - v[None, :, :]  # (N, K, 2)
    out = np.einsum("nkj,kj->nk", rel, n).max(axis=1)
    # Outside points only: their distance is to the nearest edge segment (most points a
    # coverage test asks about lie inside some prism, and need nothing more).
    far = np.flatnonzero(out > 0)
    if len(far):
        rel = rel[far]
        t = np.clip(np.einsum("nkj,kj->nk", rel, e) / (length**2)[None, :], 0.0, 1.0)
        out[far] = np.linalg.norm(rel - t[..., None] * e[None, :, :], axis=2).min(axis=1)
    return out


def _local(points: np.ndarray, origin: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    return (points - origin) @ rotation


def _box_sdf(local: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(local) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def _extrusion(d2: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Signed distance to (2-D set) x (interval) from the two factors' signed distances."""
    return np.where((d2 > 0) | (dz > 0), np.hypot(np.maximum(d2, 0), np.maximum(dz, 0)), np.maximum(d2, dz))


def piece_distance(piece: Piece, points: np.ndarray, within: float = np.inf) -> np.ndarray:
    """Distance (N,) from each point to the piece's solid, metres (negative inside; margin
    not subtracted). Quadric patch meshes are surfaces: their distance is unsigned.

    Parameters
    ----------
    piece : Piece
    points : (N, 3) float64, metres, model frame
    within : float, metres
        For patch meshes: points farther than this from every triangle may get ``inf``
        (the exact distance is needed only nearer than it).

    Examples
    --------
    >>> from worldmodel.pieces import model_pieces
    >>> from worldmodel.primitives import Box
    >>> [piece] = model_pieces([Box(id=0, center=[0, 0, 0], size=[2, 2, 2])])
    >>> piece_distance(piece, np.array([[3.0, 0, 0], [0.5, 0, 0]])).tolist()
    [2.0, -0.5]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    par, k = piece.params, piece.kind
    if k == "sphere":
        return np.linalg.norm(p - par["center"], axis=1) - par["radius"]
    if k == "box":
        return _box_sdf(_local(p, par["center"], par["rotation"]), par["half"])
    if k == "cylinder":
        loc = _local(p, par["center"], par["rotation"])
        return _extrusion(np.hypot(loc[:, 0], loc[:, 1]) - par["radius"], np.abs(loc[:, 2]) - par["half_height"])
    if k == "ellipsoid":
        return ellipsoid_signed_distance(_local(p, par["center"], par["rotation"]), par["radii"])
    if k == "cone":
        loc = _local(p, par["apex"], par["rotation"])
        tan = math.tan(par["half_angle"])
        near, far = par["near"], par["far"]
        # the solid of revolution: distance in the (rho, h) half-plane to its trapezoid
        trap = np.array([[0.0, near], [near * tan, near], [far * tan, far], [0.0, far]])
        if near <= 0:
            trap = trap[1:]
        q = np.column_stack([np.hypot(loc[:, 0], loc[:, 1]), loc[:, 2]])
        return polygon_signed_distance(q, trap)
    if k == "prism":
        loc = _local(p, par["origin"], par["rotation"])
        d2 = polygon_signed_distance(loc[:, :2], par["polygon"])
        t = par["thickness"]
        dz = np.abs(loc[:, 2] + t / 2) - t / 2  # the slab [-t, 0] along the normal
        return _extrusion(d2, dz)
    if k == "halfspace":
        return p @ par["normal"] - par["offset"]
    if k in ("polytope", "mesh", "torus"):  # a torus sector: the hull FCL and the exports use
        v, f = par["vertices"], par["faces"]
        out = np.empty(len(p))
        if k != "mesh":
            a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
            n = np.cross(b - a, c - a)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            worst = (p @ n.T - np.einsum("ij,ij->i", n, a)).max(axis=1)
            out[:] = worst
            # outside, the farthest face plane is a lower bound of the distance (convexity):
            # only points nearer than ``within`` need the exact one
            far = (worst > 0) & (worst <= within)
        else:
            far = np.ones(len(p), bool)
        if k != "mesh" and np.any(far):
            # the nearest point is usually the foot of the perpendicular on the farthest
            # face plane: when that foot lies in the solid, the plane distance is exact and
            # only the rest (near edges and vertices) needs the triangles
            top = np.argmax(p[far] @ n.T - np.einsum("ij,ij->i", n, a), axis=1)
            foot = p[far] - out[far, None] * n[top]
            slack = 1e-9 * max(float(np.abs(v).max(initial=0.0)), 1.0)
            on = (foot @ n.T - np.einsum("ij,ij->i", n, a)).max(axis=1) <= slack
            far[np.flatnonzero(far)[on]] = False
        if np.any(far):
            out[far] = triangles_distance(p[far], v[f], within=within)
        return out
    raise ValueError(f"unknown piece kind {k!r}")


def _pair_distance(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from points q (..., 3) to triangles tri (..., 3, 3), broadcast together.

    The closest point of each triangle by its Voronoi regions (Ericson, *Real-Time Collision
    Detection*, 5.1.5)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    ab, ac = b - a, c - a
    ap, bp, cp = q - a, q - b, q - c
    d1, d2 = np.sum(ap * ab, -1), np.sum(ap * ac, -1)
    d3, d4 = np.sum(bp * ab, -1), np.sum(bp * ac, -1)
    d5, d6 = np.sum(cp * ab, -1), np.sum(cp * ac, -1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        t_ab = np.clip(np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0), 0, 1)
        t_ac = np.clip(np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0), 0, 1)
        t_bc = np.clip(np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0), 0, 1)
    # edge regions, then vertex regions (the more specific test wins)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    v, w = np.where(m, t_ab, v), np.where(m, 0.0, w)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    v, w = np.where(m, 0.0, v), np.where(m, t_ac, w)
    m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    v, w = np.where(m, 1 - t_bc, v), np.where(m, t_bc, w)
    m = (d1 <= 0) & (d2 <= 0)
    v, w = np.where(m, 0.0, v), np.where(m, 0.0, w)
    m = (d3 >= 0) & (d4 <= d3)
    v, w = np.where(m, 1.0, v), np.where(m, 0.0, w)
    m = (d6 >= 0) & (d5 <= d6)
    v, w = np.where(m, 0.0, v), np.where(m, 1.0, w)
    closest = a + v[..., None] * ab + w[..., None] * ac
    return np.linalg.norm(q - closest, axis=-1)


def triangles_distance(points: np.ndarray, tri: np.ndarray, chunk: int = 1 << 20,
                       within: float = np.inf) -> np.ndarray:
    """Unsigned distance (N,) from each point to the nearest of the triangles (F, 3, 3).

    With a finite ``within``, only triangles that can be nearer than it are evaluated
    (a k-d tree of the triangles' centroids), and points farther from every triangle get
    ``inf``; otherwise every point-triangle pair is, in chunks of ``chunk`` pairs.

    Examples
    --------
    >>> t = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    >>> triangles_distance(np.array([[0.2, 0.2, 1.0], [2.0, 0, 0], [-1.0, -1, 0]]), t).round(4).tolist()
    [1.0, 1.0, 1.4142]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(tri, dtype=np.float64).reshape(-1, 3, 3)
    out = np.full(len(p), np.inf)
    if len(tri) == 0 or len(p) == 0:
        return out
    if np.isfinite(within):
        from scipy.spatial import cKDTree

        cen = tri.mean(axis=1)
        reach = float(np.linalg.norm(tri - cen[:, None, :], axis=2).max())
        lists = cKDTree(cen).query_ball_point(p, reach + within)
        counts = np.array([len(x) for x in lists], dtype=np.int64)
        if counts.sum() == 0:
            return out
        pi = np.repeat(np.arange(len(p)), counts)
        ti = np.fromiter((t for x in lists for t in x), dtype=np.int64, count=int(counts.sum()))
        d = _pair_distance(p[pi], tri[ti])
        np.minimum.at(out, pi, d)
        return out
    rows = max(1, chunk // len(tri))
    for s in range(0, len(p), rows):
        out[s:s + rows] = _pair_distance(p[s:s + rows, None, :], tri[None, :, :, :]).min(axis=1)
    return out


def _piece_box(piece: Piece) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box that contains the piece's solid (infinite for a half-space)."""
    from .pieces import piece_solid_vertices

    par, k = piece.params, piece.kind
    if k == "sphere":
        r = par["radius"]
        return par["center"] - r, par["center"] + r
    if k == "box":
        ext = np.abs(par["rotation"]) @ par["half"]
        return par["center"] - ext, par["center"] + ext
    if k == "cylinder":
        axis = par["rotation"][:, 2]
        ext = par["radius"] * np.sqrt(np.maximum(1 - axis**2, 0)) + par["half_height"] * np.abs(axis)
        return par["center"] - ext, par["center"] + ext
    if k == "ellipsoid":
        ext = np.sqrt((par["rotation"] ** 2) @ (par["radii"] ** 2))
        return par["center"] - ext, par["center"] + ext
    if k in ("cone", "prism", "polytope", "torus"):
        v = piece_solid_vertices(piece)
        return v.min(axis=0), v.max(axis=0)
    if k == "mesh":
        return par["vertices"].min(axis=0), par["vertices"].max(axis=0)
    return np.full(3, -np.inf), np.full(3, np.inf)


def pieces_distance(pieces: list[Piece], points: np.ndarray, cap: float = np.inf) -> np.ndarray:
    """min over pieces of (distance - margin) for each point, capped at ``cap``.

    Pieces whose bounding box (grown by margin) is ``cap`` or more away from a point are not
    evaluated for it, so a small ``cap`` makes a coverage test cheap.

    Parameters
    ----------
    pieces : list of Piece
    points : (N, 3) float64, metres
    cap : float, metres

    Returns
    -------
    (N,) float64
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    best = np.full(len(p), cap, dtype=np.float64)
    for piece in pieces:
        lo, hi = _piece_box(piece)
        grow = piece.margin + (cap if math.isfinite(cap) else 0.0)
        if math.isfinite(cap):
            near = np.all((p >= lo - grow) & (p <= hi + grow), axis=1)
            idx = np.flatnonzero(near)
        else:
            idx = np.arange(len(p))
        if len(idx) == 0:
            continue
        d = piece_distance(piece, p[idx], within=piece.margin + cap) - piece.margin
        best[idx] = np.minimum(best[idx], d)
    return best


def covered(pieces: list[Piece], points: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """(N,) bool: the point lies in some piece's solid inflated by its margin (+ ``tol``).

    The same answer as ``pieces_distance(pieces, points, cap) <= tol``, faster: a point
    some piece holds is not tested against the others, and the pieces go largest first
    (a scan's big planes hold most of its points).

    Examples
    --------
    >>> from worldmodel.pieces import model_pieces
    >>> from worldmodel.primitives import Box
    >>> pieces = model_pieces([Box(id=0, center=[0, 0, 0], size=[2, 2, 2], margin=0.5)])
    >>> covered(pieces, np.array([[1.4, 0, 0], [1.6, 0, 0]])).tolist()
    [True, False]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cap = max(tol, 0.0) + 1e-12
    out = np.zeros(len(p), dtype=bool)
    boxes = [_piece_box(piece) for piece in pieces]
    volume = [float(np.prod(np.minimum(hi - lo, 1e9))) for lo, hi in boxes]
    for i in np.argsort(volume, kind="stable")[::-1]:
        piece, (lo, hi) = pieces[i], boxes[i]
        grow = piece.margin + cap
        todo = np.flatnonzero(~out)
        if len(todo) == 0:
            break
        q = p[todo]
        idx = todo[np.all((q >= lo - grow) & (q <= hi + grow), axis=1)]
        if len(idx):
            out[idx] = piece_distance(piece, p[idx], within=grow) - piece.margin <= tol
    return out
