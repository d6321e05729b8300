"""Plane fits: the seed paper's implicit least squares and total least squares, with extents."""

from __future__ import annotations

import numpy as np

from ..errors import FitError
from ..primitives import Plane, orthonormal_frame
from ._common import check_points, check_spread
from .extent import DEFAULT_SECTORS, GROW_FACTORS, boundary_spacing, grow_polygon, polygon_extent

PLANE_METHODS = ("tls", "paper")

#: Chamfers shorter than this many spacings at convex corners of a grown extent are replaced
#: by the corner (see :func:`~worldmodel.fit.extent.grow_polygon`).
_CORNER = 3.0


def plane_tls(points: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Total least squares plane: unit normal (smallest principal axis of the centred,
    optionally weighted points) and offset ``normal . x = offset``."""
    w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
    c = (w[:, None] * points).sum(axis=0) / w.sum()
    _, _, vt = np.linalg.svd(np.sqrt(w)[:, None] * (points - c), full_matrices=False)
    n = vt[-1]
    return n, float(n @ c)


def plane_eigen(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares plane by the smallest eigenvector of the centred scatter matrix:
    unit normal (sign arbitrary) and centroid. :func:`plane_tls`'s plane, faster on many
    points (a 3 x 3 eigenproblem instead of an SVD of the points) and without weights.

    Examples
    --------
    >>> g = np.random.default_rng(0).uniform(size=(50, 2))
    >>> n, c = plane_eigen(np.column_stack([g, 0.5 * np.ones(50)]))
    >>> bool(abs(abs(n[2]) - 1.0) < 1e-12), float(c[2])
    (True, 0.5)
    """
    c = points.mean(axis=0)
    d = points - c
    return np.linalg.eigh(np.einsum("mi,mj->ij", d, d))[1][:, 0], c


def plane_paper(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The seed paper's fit of ``n . x = 1`` by its normal equations ``(sum x x^T) n = sum x``.

    Raises
    ------
    FitError
        When the plane passes through (or very near) the origin, which that form cannot
        represent (its normal equations become singular).
    """
    a = points.T @ points
    b = points.sum(axis=0)
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= 1e-12 * sv[0]:
        raise FitError("the paper's plane form n.x = 1 cannot represent a plane through the origin; "
                       "use method='tls'")
    n = np.linalg.solve(a, b)
    norm = float(np.linalg.norm(n))
    return n / norm, 1.0 / norm


def orient_normal(normal: np.ndarray, offset: float, toward: np.ndarray) -> tuple[np.ndarray, float]:
    """Flip ``(normal, offset)`` so the normal points to the side of ``toward``."""
    side = float(normal @ toward) - offset
    if side < 0 or (side == 0 and normal[np.argmax(np.abs(normal))] < 0):
        return -normal, -offset
    return normal, offset


def plane_polygon(points: np.ndarray, normal: np.ndarray, offset: float, extent: str = "circle",
                  sectors: int = DEFAULT_SECTORS, alpha: float | None = None,
                  grow: float | str | None = "auto") -> np.ndarray:
    """(K, 3) extent polygon of ``points`` projected onto the plane, CCW about ``normal``.

    The polygon of the outermost points (:func:`~worldmodel.fit.extent.polygon_extent`) is
    grown in the plane by ``grow`` sampling spacings (the median nearest-neighbour distance
    of the points along its boundary, :func:`~worldmodel.fit.extent.boundary_spacing`), and
    chamfered convex corners are restored, because the outermost points of a surface sampled
    at spacing s lie between 0 and about s inside its true edge. ``grow="auto"``: the
    extent's measured factor (:data:`~worldmodel.fit.extent.GROW_FACTORS`), with which it
    reaches the true edge in expectation. ``grow=None`` (or 0) keeps the outermost points
    themselves, the seed paper's polygon.
    """
    if isinstance(grow, str):
        if grow != "auto":
            raise ValueError(f"grow must be 'auto', None or a number of spacings >= 0, got {grow!r}")
        grow = GROW_FACTORS.get(extent, 0.0)
    elif grow is not None and not grow >= 0:
        raise ValueError(f"grow must be 'auto', None or a number of spacings >= 0, got {grow}")
    proj = points - np.outer(points @ normal - offset, normal)
    frame = orthonormal_frame(normal)
    uv = proj @ frame[:, :2]
    idx = polygon_extent(uv, extent, sectors, alpha)
    if not grow or len(idx) < 3:
        return proj[idx]
    poly = uv[idx]
    spacing = boundary_spacing(uv, poly)
    grown = grow_polygon(poly, grow * spacing, corner=_CORNER * spacing)
    return grown @ frame[:, :2].T + offset * normal


def fit_plane(points: np.ndarray, method: str = "tls", extent: str = "circle",
              sectors: int = DEFAULT_SECTORS, *, alpha: float | None = None,
              viewpoint: np.ndarray | None = None, id: int = 0,
              grow: float | str | None = "auto") -> Plane:
    """Fit a bounded plane to a segment of points.

    Parameters
    ----------
    points : (N, 3) float64, metres
        N >= 3 points, not all collinear.
    method : {"tls", "paper"}
        ``"tls"`` (default): total least squares on centred points (SVD), the orthogonal
        optimum, valid for every plane. ``"paper"``: the seed paper's ``n . x = 1`` through
        its normal equations, which fails for planes through the origin.
    extent : {"circle", "hull", "concave"}
        ``"circle"``: the paper's deformable circle of ``sectors`` sectors; ``"hull"``: the
        2-D convex hull; ``"concave"``: an alpha-shape outline (L-shapes, notches).
    sectors : int
        The paper's m (number of angular sectors) for ``extent="circle"``.
    alpha : float, optional
        Circumradius limit of ``extent="concave"`` (metres); default 3 point spacings.
    viewpoint : (3,) float64, optional
        The normal is oriented toward this point (default: the origin, the sensor in a
        scan's own frame).
    id : int
        The primitive id.
    grow : "auto", float or None
        The extent is the polygon of the outermost points grown in the plane by ``grow``
        sampling spacings (median nearest-neighbour distance of the points along the
        boundary), with chamfered convex corners restored, so it reaches the true edge in
        expectation: the outermost points of a surface sampled at spacing s lie between 0
        and about s inside its edge. ``"auto"`` (default): the factor measured for the
        extent against true rectangles by ``benchmarks/extent_growth.py``
        (:data:`~worldmodel.fit.extent.GROW_FACTORS`: circle 0.4, hull 0.1, concave 0.4).
        ``None`` or 0: no growth, the polygon's vertices are data points, as in the seed
        paper.

    Returns
    -------
    Plane
        Unit normal, offset, polygon (CCW about the normal), ``inliers`` = N, ``rms`` and
        ``max_residual`` the orthogonal residuals.

    Raises
    ------
    FitError
        Fewer than 3 points, coincident or collinear points, or ``method="paper"`` for a
        plane through the origin.

    Examples
    --------
    200 points of the plane z = 0.5 with 1 mm of noise:

    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(0, 1, (200, 2)), 0.5 + 0.001 * rng.normal(size=200)])
    >>> plane = fit_plane(pts)
    >>> np.round(np.abs(plane.normal), 2).tolist(), round(abs(plane.offset), 3), plane.inliers
    ([0.0, 0.0, 1.0], 0.5, 200)
    >>> bool(0.0005 < plane.rms < 0.0015), len(plane.polygon) >= 4
    (True, True)
    """
    p = check_points(points, 3, "plane")
    if method not in PLANE_METHODS:
        raise ValueError(f"unknown plane method {method!r} (choose from {', '.join(PLANE_METHODS)})")
    check_spread(p, "plane", need=2)
    normal, offset = plane_tls(p) if method == "tls" else plane_paper(p)
    toward = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, float).reshape(3)
    normal, offset = orient_normal(normal, offset, toward)
    return plane_primitive(p, normal, offset, extent, sectors, alpha, id=id, grow=grow)


def plane_primitive(points: np.ndarray, normal: np.ndarray, offset: float, extent: str = "circle",
                    sectors: int = DEFAULT_SECTORS, alpha: float | None = None, *, id: int = 0,
                    quadric_class: str | None = None, grow: float | str | None = "auto") -> Plane:
    """A :class:`Plane` with extent (grown by ``grow`` spacings, see :func:`fit_plane`) and
    orthogonal residuals of ``points``."""
    r = points @ normal - offset
    return Plane(id=id, inliers=len(points), rms=float(np.sqrt(np.mean(r**2))),
                 max_residual=float(np.abs(r).max()), quadric_class=quadric_class,
                 normal=normal, offset=offset,
                 polygon=plane_polygon(points, normal, offset, extent, sectors, alpha, grow))
