"""Certified margins: the distance from a primitive's surface within which its inliers lie.

A collision check inflates each fitted primitive by its ``margin``. The rms of the fit does
not bound the tail of the residuals (noise on a drum, mixed pixels along an edge), so the
margin is an order statistic of the inliers' orthogonal distances, chosen so that it is a
distribution-free upper tolerance bound:

    with confidence ``CONFIDENCE`` (95 %), at least ``SHARE`` (99.9 %) of the points of the
    same surface, seen by the same sensor, lie within ``margin`` of the fitted surface.

For ``n`` exchangeable distances the ``r``-th smallest covers a share ``>= p`` of the
distribution with probability ``P(Binomial(n, p) <= r - 1)`` (Wilks 1941), whatever the
distribution. The margin is the smallest such order statistic; where no order statistic
certifies it (fewer than 2995 inliers for 99.9 % at 95 %) the margin is the largest distance
(all inliers), the best a sample of that size can state.

What the margin must bound is the inliers' distance to the primitive's *solid*, the set the
collision checks inflate (:func:`solid_margin`), not to its surface: an inlier inside the
solid (behind a plane, within its prism's depth; inside a cylinder, a sphere, a box) is
contained with no margin at all. So the margin is one-sided where the solid continues
behind the surface: on a surface seen from one side it is the certified quantile of the
residuals towards the sensor (the free side), and a residual behind the surface counts
only by how far it lies beyond the solid's back. The guarantee reads: with confidence 95 %,
at least 99.9 % of the surface's points lie in the solid inflated by ``margin``.
"""

from __future__ import annotations

import numpy as np

from ..primitives import PLANE_DEPTH

__all__ = ["CONFIDENCE", "MAX_OFF_SURFACE_SHARE", "OFF_SURFACE_SIGMAS", "SHARE", "beyond_solid", "certified_margin",
           "off_surface", "solid_margin", "tolerance_rank"]

#: The share of a surface's points a margin bounds, and the confidence of that bound.
SHARE = 0.999
CONFIDENCE = 0.95


def tolerance_rank(n: int, share: float = SHARE, confidence: float = CONFIDENCE) -> int:
    """The smallest rank ``r`` (1-based) whose order statistic of ``n`` samples bounds
    ``share`` of the distribution with ``confidence``; ``n + 1`` when none does.

    Examples
    --------
    >>> tolerance_rank(100, 0.9, 0.95)
    96
    >>> tolerance_rank(1000, 0.999, 0.95)
    1001
    """
    # the binomial CDF as scipy.special's bdtr (= scipy.stats.binom.cdf to 1e-10): importing
    # scipy.stats would cost every ``worldmodel fit`` about 0.5 s of CPU
    from scipy.special import bdtr

    if n <= 0:
        return 1
    r = np.arange(1, n + 1)
    ok = bdtr(r - 1, n, share) >= confidence
    return int(r[np.argmax(ok)]) if ok.any() else n + 1


def certified_margin(distances: np.ndarray, share: float = SHARE, confidence: float = CONFIDENCE) -> float:
    """Margin (metres) that bounds ``share`` of a surface's residuals with ``confidence``.

    Parameters
    ----------
    distances : (N,) float64, metres
        Orthogonal distances of a primitive's inliers from its fitted surface.
    share, confidence : float in (0, 1)

    Returns
    -------
    float
        The certifying order statistic of ``|distances|`` (module doc), the largest distance
        when ``N`` is too small to certify ``share``; 0 for no distances.

    Examples
    --------
    >>> import numpy as np
    >>> d = np.abs(np.random.default_rng(0).normal(0, 0.001, 10000))
    >>> 0.0033 < certified_margin(d) < 0.0040   # the 99.9 % quantile of |N(0, 1 mm)| is 3.29 mm
    True
    """
    if not (0 < share < 1 and 0 < confidence < 1):
        raise ValueError(f"share and confidence must lie in (0, 1), got {share}, {confidence}")
    d = np.abs(np.asarray(distances, dtype=np.float64).ravel())
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return 0.0
    r = tolerance_rank(len(d), share, confidence)
    if r > len(d):
        return float(d.max())
    return float(np.partition(d, r - 1)[r - 1])


def beyond_solid(prim, points: np.ndarray, plane_thickness: float = PLANE_DEPTH) -> np.ndarray:
    """(N,) distance (metres, >= 0) of each point beyond the primitive's unbounded solid
    along its surface normal: 0 inside it.

    The solid is the one the consumers inflate (:func:`worldmodel.pieces.model_pieces`)
    before its lateral bounds (a plane's extent polygon, a cylinder's height, clips), which
    are the extent's business and the coverage stage's (:mod:`worldmodel.cover`): a plane
    is the slab ``plane_thickness`` deep behind its surface (the side its normal points
    away from, which the sensor did not see), a box, a sphere, a cylinder, an ellipsoid or
    a torus its closed solid. Other surfaces (cones, general quadrics, convex hulls) count
    their unsigned distance, as if seen from both sides.

    Examples
    --------
    >>> from worldmodel.primitives import Plane
    >>> beyond_solid(Plane(id=0, normal=[0, 0, 1], offset=0.0), np.array([[0, 0, 0.002], [0, 0, -0.003],
    ...              [0, 0, -0.013]])).round(4).tolist()
    [0.002, 0.0, 0.009]
    """
    from ..primitives import Box, Cylinder, Ellipsoid, Plane, Sphere, Torus, ellipsoid_signed_distance

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if isinstance(prim, Plane):
        s = prim.signed_distance(p)
        return np.maximum(np.maximum(s, -s - plane_thickness), 0.0)
    if isinstance(prim, (Box, Torus)):
        return np.maximum(prim.signed_distance(p), 0.0)
    if isinstance(prim, Cylinder):
        return np.maximum(prim.radial_distance(p) - prim.radius, 0.0)
    if isinstance(prim, Sphere):
        return np.maximum(np.linalg.norm(p - prim.center, axis=1) - prim.radius, 0.0)
    if isinstance(prim, Ellipsoid):
        return np.maximum(ellipsoid_signed_distance((p - prim.center) @ prim.rotation, prim.radii), 0.0)
    return np.abs(prim.distance(p))


def solid_margin(prim, points: np.ndarray, share: float = SHARE, confidence: float = CONFIDENCE,
                 plane_thickness: float = PLANE_DEPTH) -> float:
    """Margin (metres) that puts ``share`` of a primitive's points in its inflated solid.

    The certified order statistic (:func:`certified_margin`) of the points' distances
    beyond the primitive's solid (:func:`beyond_solid`: one-sided where the solid continues
    behind the surface). At most :func:`certified_margin` of their distances to the
    surface, since each point's distance beyond the solid is at most that.

    Parameters
    ----------
    prim : Primitive
        A fitted primitive.
    points : (N, 3) float64, metres
        Its inliers.
    share, confidence : float in (0, 1)
    plane_thickness : float, metres
        The plane prisms' depth the consumers use (``model_pieces``' default).

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(-1, 1, (10000, 2)), rng.normal(0, 0.001, 10000)])
    >>> plane = Plane(id=0, normal=[0, 0, 1], offset=0.0)
    >>> two_sided, one_sided = certified_margin(plane.distance(pts)), solid_margin(plane, pts)
    >>> 0.0030 < one_sided < two_sided   # the 99.9 % one-sided quantile of N(0, 1 mm): 3.09 mm
    True
    """
    return certified_margin(beyond_solid(prim, points, plane_thickness), share, confidence)


#: A plane's inlier is *off the surface* when its residual is more than this many robust
#: standard deviations (1.4826 x the residuals' median absolute deviation) from the median.
OFF_SURFACE_SIGMAS = 6.0
#: At most this share of a plane's inliers are taken off it (more: the segment is not one
#: surface with a tail, and the whole fit stays as it is).
MAX_OFF_SURFACE_SHARE = 0.10


def off_surface(prim, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the inliers of a plane that lie off its surface (a mixed segment's other
    surface, clutter on a floor, mixed pixels), which no certified margin should stretch to.

    A residual more than :data:`OFF_SURFACE_SIGMAS` robust standard deviations from the
    median residual, provided at most :data:`MAX_OFF_SURFACE_SHARE` of the inliers are so;
    all False for other primitives (their solids already hold such points or trimming does)
    and for planes whose residuals are one distribution. For Gaussian noise the test takes
    off 2e-9 of a surface's points; the build hands the points it takes off to the residual
    obstacles (:mod:`worldmodel.cover`), so no point leaves the obstacle set.

    Examples
    --------
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(-1, 1, (10000, 2)), rng.normal(0, 0.001, 10000)])
    >>> pts[:300, 2] += 0.05   # a box's top 5 cm above a table, in the table's segment
    >>> off = off_surface(Plane(id=0, normal=[0, 0, 1], offset=0.0), pts)
    >>> int(off.sum()), bool(off[:300].all())
    (300, True)
    """
    from ..primitives import Plane

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(p), bool)
    if not isinstance(prim, Plane) or len(p) < 20:
        return out
    r = prim.signed_distance(p)
    med = float(np.median(r))
    scale = 1.4826 * float(np.median(np.abs(r - med)))
    if scale <= 0:
        return out
    off = np.abs(r - med) > OFF_SURFACE_SIGMAS * scale
    return off if off.mean() <= MAX_OFF_SURFACE_SHARE else out
