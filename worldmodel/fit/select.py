"""One segment in, one primitive out: :func:`fit_segment` and its model selection."""

from __future__ import annotations

import numpy as np

from ..errors import FitError
from ..primitives import Cone, Cylinder, Primitive, Sphere
from . import robust, shapes
from ._common import check_points, check_spread, extent_size, is_flat, point_scale
from .plane import fit_plane, orient_normal, plane_primitive
from .quadric_fit import fit_quadric

SEGMENT_KINDS = ("auto", "plane", "quadric", "sphere", "cylinder", "cone", "ellipsoid", "torus")
_MIN_POINTS = {"plane": 3, "sphere": 4, "cylinder": 6, "cone": 7}


def fit_segment(points: np.ndarray, kind: str = "auto", seed: int = 0, *, robust_fit: bool = True,
                id: int = 0) -> Primitive:
    """Fit one already-segmented set of points.

    Parameters
    ----------
    points : (N, 3) float64, metres
    kind : {"auto", "plane", "quadric", "sphere", "cylinder", "cone", "ellipsoid", "torus"}
        ``"auto"``: model selection by orthogonal residual and parsimony over planes,
        spheres, cylinders, cones, ellipsoids and every quadric family (see
        :mod:`worldmodel.fit.quadric_fit`); a slightly noisy plane is a plane. The special
        shapes come back as their primitive type, other quadric classes as a bounded
        :class:`~worldmodel.primitives.Quadric`. ``"quadric"``: always the bounded general
        quadric patch of the selected class. ``"plane"``, ``"sphere"``, ``"cylinder"``,
        ``"cone"``: MSAC with minimal samples, then orthogonal least squares on the
        inliers. ``"ellipsoid"``: the ellipsoid family only. ``"torus"``: the geometric
        torus fit of :mod:`worldmodel.fit.torus` (a pipe elbow; not a quadric, so
        ``"auto"`` does not consider it).
    seed : int
        Seeds the MSAC sampler.
    robust_fit : bool
        Reject gross outliers (default); the primitive's ``inliers`` counts the rest.
    id : int
        The primitive id.

    Raises
    ------
    FitError
        Too few points for the model, collinear points, or no model of the requested
        kind fits (e.g. ``kind="ellipsoid"`` on a saddle).
    """
    if kind not in SEGMENT_KINDS:
        raise ValueError(f"unknown kind {kind!r} (choose from {', '.join(SEGMENT_KINDS)})")
    from ..blasthreads import blas_threads

    # one BLAS thread, as the whole fit's: the same result, and no spinning threads between
    # the selection's small products (2.6x the wall time with two on this 2-core machine)
    with blas_threads(1):
        return fit_segment_with_inliers(points, kind, seed, robust_fit=robust_fit, id=id)[0]


def fit_segment_with_inliers(points: np.ndarray, kind: str = "auto", seed: int = 0, *,
                             robust_fit: bool = True, id: int = 0) -> tuple[Primitive, np.ndarray]:
    """:func:`fit_segment` that also returns the (N,) bool inlier mask."""
    if kind == "torus":
        from .torus import fit_torus

        return fit_torus(points, robust_fit=robust_fit, id=id)
    if kind in _MIN_POINTS:
        return _msac_primitive(points, kind, seed, robust_fit, id)
    p = check_points(points, 9, "quadric")
    if kind == "auto" and len(p) >= 3:
        sv = check_spread(p, "surface", need=2)
        if is_flat(sv, p):
            return fit_plane(p, id=id), np.ones(len(p), bool)
    families = ("ellipsoid",) if kind == "ellipsoid" else None
    fit = fit_quadric(p, robust=robust_fit, families=families, seed=seed)
    if kind == "ellipsoid" and fit.primitive is None:
        raise FitError("the points are not an ellipsoid")
    return fit.to_primitive(id=id, general=(kind == "quadric")), fit.inliers


def _msac_primitive(points: np.ndarray, kind: str, seed: int, robust_fit: bool,
                    id: int) -> tuple[Primitive, np.ndarray]:
    p = check_points(points, _MIN_POINTS[kind], kind)
    check_spread(p, kind, need=2 if kind == "plane" else 3)
    center, scale = point_scale(p)
    x = (p - center) / scale
    size = extent_size(x)
    if robust_fit:
        normals = robust.local_geometry(x, k=12)[0] if kind in ("cylinder", "cone") else np.zeros_like(x)
        threshold = max(3.0 * robust.noise_level(x), 1e-6 * size)
        res = robust.msac(x, normals, kind, threshold, seed=seed)
        if res is None:
            raise FitError(f"no {kind} hypothesis could be formed from these points")
        params, inl = res.params, res.inliers
        if inl.sum() < _MIN_POINTS[kind]:
            raise FitError(f"too few points agree with any {kind} ({int(inl.sum())})")
        # Re-threshold on the refined model's own residual scale, estimated from the
        # residuals of all points (not only the truncated inliers, whose spread is smaller).
        r = robust.residual(kind, params, x)
        inl = np.abs(r) <= max(3.0 * robust.inlier_scale(r), 1e-6 * size)
        if inl.sum() >= _MIN_POINTS[kind]:
            params = robust.refit(kind, params, x[inl])
    else:
        inl = np.ones(len(p), bool)
        fit = fit_quadric(p, families=(_FAMILY[kind],)) if kind != "plane" else None
        if kind == "plane":
            return fit_plane(p, id=id), inl
        if fit.primitive is None:
            raise FitError(f"the points are not a {kind}")
        return fit.primitive.with_fit(id=id), inl
    r = robust.residual(kind, params, x[inl]) * scale
    kw = dict(id=id, inliers=int(inl.sum()), rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max()))
    pts = p[inl]
    if kind == "plane":
        n, o = params
        n, o = orient_normal(n, scale * o + float(n @ center), np.zeros(3))
        prim = plane_primitive(pts, n, o, id=id).with_fit(rms=kw["rms"], max_residual=kw["max_residual"])
        return prim, inl
    if kind == "sphere":
        c, rad = params
        return Sphere(center=center + scale * c, radius=scale * rad, quadric_class="real_ellipsoid", **kw), inl
    if kind == "cylinder":
        pt, ax, rad = params
        mid, height = shapes.cylinder_extent(pts, center + scale * pt, ax)
        return Cylinder(center=mid, axis=ax, radius=scale * rad, height=height,
                        quadric_class="real_elliptic_cylinder", **kw), inl
    apex, ax, half = params
    apex = center + scale * apex
    ax, rng = shapes.cone_extent(pts, apex, ax)
    if not 0 < half < np.pi / 2:
        raise FitError("the cone fit degenerated (half-angle outside (0, pi/2))")
    return Cone(apex=apex, axis=ax, half_angle=half, range=rng, quadric_class="real_cone", **kw), inl


_FAMILY = {"sphere": "sphere", "cylinder": "cylinder", "cone": "cone"}
