"""Geometric torus fit (pipe elbows): initialisation from the normal lines, or from the axes
of the two pipes an elbow joins, then Levenberg-Marquardt on the orthogonal distance.

The orthogonal distance from ``x`` to the torus of centre ``c``, unit axis ``a``, major
radius ``R`` and minor radius ``r`` is exact in closed form,

    f(x) = sqrt((rho - R)^2 + h^2) - r,   h = (x - c) . a,   rho = |x - c - h a|,

so the least-squares problem is solved on the true distances with their exact Jacobian
(Lukacs, Martin, Marshall 1998, "Faithful least-squares fitting of spheres, cylinders, cones
and tori"; Eberly, GeometricTools ``ApprTorus3``).

Initialisation. Every normal line of a surface of revolution meets its axis. Two lines with
Pluecker coordinates ``(d1, m1)``, ``(d2, m2)`` meet iff ``d1 . m2 + d2 . m1 = 0``, which is
linear in the axis's ``(a, m)``: the axis is the least singular vector of the stacked rows
``[p_i x n_i, n_i]`` (Lukacs et al.'s normal-line method). In the meridian half-plane
``(rho, h)`` about that axis the points lie on the tube's circle, whose algebraic (Kasa)
fit gives ``R``, ``r`` and the centre's height. Where an elbow joins two fitted pipes, their
axes give the torus axis (the normal of their common plane), and the centre lies on the
bisector of their corner (:func:`torus_from_cylinders`).

All fits run in centred and scaled coordinates (centroid, RMS radius), so tolerances are
relative to the data's scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import FitError
from ..primitives import Torus, orthonormal_frame
from . import robust
from ._common import check_points, check_spread, extent_size, point_scale
from .refine import _direction, _solve, direction_jacobian

__all__ = ["TorusParams", "fit_torus", "torus_angle_range", "torus_from_cylinders", "torus_from_normals",
           "torus_residual", "refine_torus"]

# Candidate axes tried in the pencil of the two least singular vectors (every 3.75 degrees).
_PENCIL = 48
#: Points a torus fit needs (7 parameters, and some redundancy for the normals' init).
MIN_POINTS = 12


@dataclass(frozen=True)
class TorusParams:
    """A torus's geometry: ``center``, unit ``axis``, ``major_radius``, ``minor_radius``."""

    center: np.ndarray
    axis: np.ndarray
    major_radius: float
    minor_radius: float


def torus_residual(points: np.ndarray, center: np.ndarray, axis: np.ndarray, major: float, minor: float) -> np.ndarray:
    """Signed orthogonal distance (positive outside the tube) of ``points`` to the torus.

    Examples
    --------
    >>> torus_residual(np.array([[1.5, 0, 0]]), np.zeros(3), np.array([0, 0, 1.0]), 1.0, 0.25)
    array([0.25])
    """
    d = points - center
    h = d @ axis
    rho = np.linalg.norm(d - np.outer(h, axis), axis=1)
    return np.hypot(rho - major, h) - minor


def _meridian_circle(rho: np.ndarray, h: np.ndarray) -> tuple[float, float, float]:
    """Kasa fit of the circle ``(rho - R)^2 + (h - h0)^2 = r^2``: (R, h0, r)."""
    a = np.column_stack([rho, h, np.ones(len(rho))])
    b = -(rho**2 + h**2)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    big, h0 = -sol[0] / 2, -sol[1] / 2
    r2 = big**2 + h0**2 - sol[2]
    if not (r2 > 0 and np.isfinite(r2)):
        raise FitError("the points' meridian sections are not a circle: not a torus")
    return float(big), float(h0), float(math.sqrt(r2))


def _from_axis_line(points: np.ndarray, axis: np.ndarray, point: np.ndarray) -> TorusParams:
    d = points - point
    h = d @ axis
    rho = np.linalg.norm(d - np.outer(h, axis), axis=1)
    big, h0, small = _meridian_circle(rho, h)
    if not big > small:
        raise FitError(f"the fitted tube (radius {small:.3g}) does not clear its axis (at {big:.3g}): not a ring torus")
    return TorusParams(point + h0 * axis, axis, big, small)


def torus_from_normals(points: np.ndarray, normals: np.ndarray, robust_fit: bool = False) -> TorusParams:
    """Initial torus from points and their (unoriented) unit normals: the axis as the line
    meeting all normal lines (least singular vector of ``[p x n, n]``), then the tube circle
    in the meridian plane.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Preferably centred and scaled (the rows are then balanced).
    robust_fit : bool
        Iteratively reweight the normal lines (Cauchy weights of their distance to the
        axis) and the meridian circle, so outliers' normal lines do not tilt the axis.

    Examples
    --------
    >>> u, v = np.meshgrid(np.linspace(0, 1.5, 20), np.linspace(0, 6.2, 20))
    >>> p = np.column_stack([((2 + 0.5 * np.cos(v)) * np.cos(u)).ravel(), ((2 + 0.5 * np.cos(v)) * np.sin(u)).ravel(),
    ...                      (0.5 * np.sin(v)).ravel()])
    >>> n = np.column_stack([(np.cos(v) * np.cos(u)).ravel(), (np.cos(v) * np.sin(u)).ravel(), np.sin(v).ravel()])
    >>> t = torus_from_normals(p, n)
    >>> round(t.major_radius, 6), round(t.minor_radius, 6), round(float(abs(t.axis[2])), 6)
    (2.0, 0.5, 1.0)
    """
    rows = np.hstack([np.cross(points, normals), normals])
    w = np.ones(len(rows))
    best: tuple[float, TorusParams] | None = None
    for _ in range(4 if robust_fit else 1):
        _, _, vt = np.linalg.svd(rows * w[:, None], full_matrices=False)
        # With noisy normals of a short, thin bend the two least singular values are close
        # (the normal lines nearly meet a second line, across the bend), so the axis is
        # searched in the pencil of the two least singular vectors, scored by the torus
        # each candidate axis gives.
        best = None
        for ang in np.linspace(0, np.pi, _PENCIL, endpoint=False):
            v = math.cos(ang) * vt[-1] + math.sin(ang) * vt[-2]
            na = float(np.linalg.norm(v[:3]))
            if na < 1e-9:
                continue
            a, m = v[:3] / na, v[3:] / na
            try:
                t = _from_axis_line(points, a, np.cross(a, m))  # m = o x a: o the nearest axis point
            except FitError:
                continue
            r = torus_residual(points, t.center, t.axis, t.major_radius, t.minor_radius)
            cost = float(np.median(np.abs(r)))
            if best is None or cost < best[0]:
                best = (cost, t)
        if best is None:
            raise FitError("the normal lines meet no common axis about which the points form a ring torus")
        if robust_fit:
            # reweight the normal lines by their distance to the chosen axis (Cauchy)
            t = best[1]
            res = np.abs(rows @ np.append(t.axis, np.cross(t.center, t.axis)))
            scale = max(1.4826 * float(np.median(res)), 1e-12)
            w = 1.0 / (1.0 + (res / (2.0 * scale)) ** 2)
    t = best[1]
    if robust_fit:
        for _ in range(5):
            r = torus_residual(points, t.center, t.axis, t.major_radius, t.minor_radius)
            keep = np.abs(r) <= 3.0 * max(1.4826 * float(np.median(np.abs(r))), 1e-12)
            if keep.sum() < MIN_POINTS:
                break
            try:
                t = _from_axis_line(points[keep], t.axis, t.center)
            except FitError:
                break
    return t


def torus_from_cylinders(points: np.ndarray, point1: np.ndarray, axis1: np.ndarray, point2: np.ndarray,
                         axis2: np.ndarray, radius: float | None = None,
                         threshold: float | None = None) -> TorusParams:
    """Initial torus of an elbow between two pipes of axes ``(point1, axis1)``, ``(point2,
    axis2)``: its axis is the normal of the plane of the two pipe axes, its centre on the
    bisector of their corner at the distance ``s`` where the torus tangent to both axes
    (bend radius ``s sin(half the corner angle)``) has the most ``points`` within
    ``threshold`` of it inside its wedge (between the tangent points), an MSAC score, so
    the pipes' own points beyond the bend do not count.

    Parameters
    ----------
    points : (N, 3) float64
        Points around the bend (may include some of the pipes' points).
    point1, axis1, point2, axis2 : (3,) float64
        The two pipe axes (they nearly meet at the corner); each point on the pipe's side
        of the corner (e.g. the middle of the pipe's points).
    radius : float, optional
        The tube radius (the pipes'); by default fitted in the meridian plane at each ``s``.
    threshold : float, optional
        Inlier distance of the score (default 5 % of the points' extent).

    Examples
    --------
    >>> u, v = np.meshgrid(np.linspace(0, np.pi / 2, 20), np.linspace(0, 6.2, 20))
    >>> p = np.column_stack([((2 + 0.5 * np.cos(v)) * np.cos(u)).ravel(), ((2 + 0.5 * np.cos(v)) * np.sin(u)).ravel(),
    ...                      (0.5 * np.sin(v)).ravel()])
    >>> t = torus_from_cylinders(p, np.array([2.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 2.0, 0]),
    ...                          np.array([1.0, 0, 0]), radius=0.5, threshold=0.01)
    >>> bool(np.allclose(t.center, 0, atol=1e-3)), round(t.major_radius, 3), t.minor_radius
    (True, 2.0, 0.5)
    """
    a1, a2 = np.asarray(axis1, float), np.asarray(axis2, float)
    a1, a2 = a1 / np.linalg.norm(a1), a2 / np.linalg.norm(a2)
    axis = np.cross(a1, a2)
    if np.linalg.norm(axis) < 1e-6:
        raise FitError("the two pipe axes are parallel: they bound no elbow")
    axis /= np.linalg.norm(axis)
    # corner: the closest points of the two axis lines (they meet for an elbow's pipes)
    p1, p2 = np.asarray(point1, float), np.asarray(point2, float)
    w = p1 - p2
    b = a1 @ a2
    t1 = (b * (a2 @ w) - (a1 @ w)) / (1 - b * b)
    t2 = ((a2 @ w) - b * (a1 @ w)) / (1 - b * b)
    corner = 0.5 * ((p1 + t1 * a1) + (p2 + t2 * a2))
    # directions from the corner toward each pipe
    d1 = a1 if (p1 - corner) @ a1 >= 0 else -a1
    d2 = a2 if (p2 - corner) @ a2 >= 0 else -a2
    bis = d1 + d2
    if np.linalg.norm(bis) < 1e-9:
        raise FitError("the two pipe axes are anti-parallel: they bound no elbow")
    bis /= np.linalg.norm(bis)
    half_sin = math.sqrt(max(0.0, 1.0 - float(bis @ d1) ** 2))  # sin of half the corner angle
    frame = orthonormal_frame(axis)
    size = max(extent_size(points), 1e-12)
    thr = 0.05 * size if threshold is None else float(threshold)

    def torus_at(s: float) -> TorusParams | None:
        c = corner + s * bis
        big = float(s * half_sin)
        if radius is not None:
            return TorusParams(c, axis, big, float(radius)) if big > radius else None
        d = points - c
        h = d @ axis
        rho = np.linalg.norm(d - np.outer(h, axis), axis=1)
        small = float(np.sqrt(np.median((rho - big) ** 2 + h**2)))
        return TorusParams(c, axis, big, small) if big > small else None

    def score(s: float) -> float:
        t = torus_at(s)
        if t is None:
            return 0.0
        # wedge between the tangent points c + s cos(.) (d_i - ...) : the feet on the axes
        feet = [corner + (s * float(bis @ d)) * d for d in (d1, d2)]
        ang = [math.atan2(*(((f - t.center) @ frame)[1::-1])) for f in feet]
        span = (ang[1] - ang[0]) % (2 * math.pi)
        a0 = ang[0]
        if span > math.pi:
            a0, span = ang[1], 2 * math.pi - span
        loc = (points - t.center) @ frame
        inside = np.mod(np.arctan2(loc[:, 1], loc[:, 0]) - a0, 2 * math.pi) <= span
        r = np.abs(torus_residual(points, t.center, t.axis, t.major_radius, t.minor_radius))
        return float(np.sum(inside * np.maximum(0.0, 1.0 - (r / thr) ** 2)))

    grid = np.linspace(0.02, 3.0, 150) * size
    scores = np.array([score(s) for s in grid])
    k = int(np.argmax(scores))
    if scores[k] <= 0:
        raise FitError("no torus fits between these two pipes")
    from scipy.optimize import minimize_scalar

    step = grid[1] - grid[0]
    s = minimize_scalar(lambda v: -score(v), bounds=(max(grid[k] - step, 1e-12), grid[k] + step), method="bounded",
                        options={"xatol": 1e-6 * size}).x
    if score(s) < scores[k]:
        s = grid[k]
    out = torus_at(s)
    if out is None:
        raise FitError("no torus fits between these two pipes")
    return out


def refine_torus(points: np.ndarray, init: TorusParams, loss: str = "linear", f_scale: float = 1.0) -> TorusParams:
    """Levenberg-Marquardt on the orthogonal distances with the exact Jacobian.

    Parameters: the centre (3), two tilts of the axis in a frame fixed at ``init`` (no
    gauge freedom), ``R`` and ``r``. With ``q = sqrt((rho - R)^2 + h^2)``,
    ``u = (rho - R) / q``, ``w = h / q`` and ``e`` the unit radial direction:
    ``df/dc = -(u e + w a)``, ``df/da = (w - u h / rho) (x - c)``, ``df/dR = -u``,
    ``df/dr = -1``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> u, v = rng.uniform(0, 6.28, (2, 500))
    >>> p = np.column_stack([(2 + 0.5 * np.cos(v)) * np.cos(u), (2 + 0.5 * np.cos(v)) * np.sin(u), 0.5 * np.sin(v)])
    >>> t = refine_torus(p, TorusParams(np.array([0.1, 0, 0]), np.array([0, 0.1, 1.0]) / np.linalg.norm([0, 0.1, 1]),
    ...                                 1.9, 0.6))
    >>> round(t.major_radius, 9), round(t.minor_radius, 9)
    (2.0, 0.5)
    """
    frame = orthonormal_frame(init.axis)

    def unpack(p):
        return init.center + p[:3], _direction(frame, p[3:5]), p[5], p[6]

    def fun(p):
        return torus_residual(points, *unpack(p))

    def jac(p):
        c, a, big, _ = unpack(p)
        d = points - c
        h = d @ a
        perp = d - np.outer(h, a)
        rho = np.linalg.norm(perp, axis=1)
        inv_rho = np.where(rho > 1e-300, 1.0 / np.maximum(rho, 1e-300), 0.0)
        e = perp * inv_rho[:, None]
        q = np.hypot(rho - big, h)
        inv_q = np.where(q > 1e-300, 1.0 / np.maximum(q, 1e-300), 0.0)
        u, w = (rho - big) * inv_q, h * inv_q
        dc = -(u[:, None] * e + w[:, None] * a)
        da = ((w - u * h * inv_rho)[:, None] * d) @ direction_jacobian(frame, p[3:5])
        return np.column_stack([dc, da, -u, -np.ones(len(points))])

    x = _solve(fun, np.array([0, 0, 0, 0, 0, init.major_radius, init.minor_radius], float), loss, f_scale,
               max_nfev=60, jac=jac)
    c, a, big, small = unpack(x)
    return TorusParams(c, a, float(big), abs(float(small)))


def torus_angle_range(points: np.ndarray, center: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``ref`` (unit, in the torus plane) and ``angle_range`` [0, span] covering the points:
    the complement of the widest empty gap of their angles about the axis (the whole ring,
    ``[0, 2 pi]``, when no gap exceeds 5 % of a turn)."""
    frame = orthonormal_frame(axis)
    local = (points - center) @ frame
    theta = np.sort(np.arctan2(local[:, 1], local[:, 0]))
    gaps = np.diff(np.append(theta, theta[0] + 2 * math.pi))
    k = int(np.argmax(gaps))
    if gaps[k] < 0.05 * 2 * math.pi:
        return frame[:, 0].copy(), np.array([0.0, 2 * math.pi])
    start = theta[(k + 1) % len(theta)]
    span = 2 * math.pi - float(gaps[k])
    ref = frame[:, 0] * math.cos(start) + frame[:, 1] * math.sin(start)
    return ref / np.linalg.norm(ref), np.array([0.0, max(span, 1e-9)])


def fit_torus(points: np.ndarray, *, robust_fit: bool = True, id: int = 0,
              init: TorusParams | None = None) -> tuple[Torus, np.ndarray]:
    """Fit a torus to one segment: (primitive, (N,) bool inlier mask).

    Parameters
    ----------
    points : (N, 3) float64, metres
    robust_fit : bool
        Re-threshold at 3 robust standard deviations of the residuals and refit on the
        inliers (gross outliers do not drag the fit).
    id : int
    init : TorusParams, optional
        A starting torus in metres (e.g. :func:`torus_from_cylinders` of the two pipes an
        elbow joins); by default the normal-line initialisation.

    Raises
    ------
    FitError
        Too few or degenerate points, or no ring torus explains them.

    Examples
    --------
    >>> u, v = np.meshgrid(np.linspace(0, np.pi / 2, 30), np.linspace(0, 2 * np.pi, 30, endpoint=False))
    >>> p = np.column_stack([((0.4 + 0.05 * np.cos(v)) * np.cos(u)).ravel(),
    ...                      ((0.4 + 0.05 * np.cos(v)) * np.sin(u)).ravel(), (0.05 * np.sin(v)).ravel()])
    >>> t, inliers = fit_torus(p)
    >>> round(t.major_radius, 6), round(t.minor_radius, 6), round(float(t.angle_range[1]), 3)
    (0.4, 0.05, 1.571)
    """
    p = check_points(points, MIN_POINTS, "torus")
    check_spread(p, "torus", need=3)
    centroid, scale = point_scale(p)
    x = (p - centroid) / scale
    if init is None:
        normals = robust.local_geometry(x, k=min(12, len(x) - 1))[0]
        start = torus_from_normals(x, normals, robust_fit=robust_fit)
    else:
        start = TorusParams((np.asarray(init.center, float) - centroid) / scale, np.asarray(init.axis, float),
                            init.major_radius / scale, init.minor_radius / scale)
    inl = np.ones(len(x), bool)
    if robust_fit:
        # a robust loss at the noise scale first: gross outliers barely pull the fit
        noise = max(robust.noise_level(x), 1e-6 * extent_size(x))
        t = refine_torus(x, start, loss="cauchy", f_scale=2.0 * noise)
    else:
        t = refine_torus(x, start)
    if robust_fit:
        r = torus_residual(x, t.center, t.axis, t.major_radius, t.minor_radius)
        inl = np.abs(r) <= max(3.0 * robust.inlier_scale(r), 1e-6 * extent_size(x))
        if inl.sum() < MIN_POINTS:
            raise FitError(f"too few points agree with any torus ({int(inl.sum())})")
        if not inl.all():
            t = refine_torus(x[inl], t)
    if not (t.major_radius > t.minor_radius > 0):
        raise FitError("the torus fit degenerated (tube radius not below the bend radius)")
    center = centroid + scale * t.center
    big, small = scale * t.major_radius, scale * t.minor_radius
    pts = p[inl]
    r = torus_residual(pts, center, t.axis, big, small)
    ref, rng = torus_angle_range(pts, center, t.axis)
    prim = Torus(id=id, center=center, axis=t.axis, major_radius=big, minor_radius=small, ref=ref, angle_range=rng,
                 inliers=int(inl.sum()), rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max()))
    return prim, inl
