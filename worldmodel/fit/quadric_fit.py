"""Quadric fits with classification by model selection.

The seed paper fits the 9-parameter quadric with ``d = -1`` and reads the class off the
coefficients. With noise, the coefficients of a cylinder are never exactly rank 2, so
reading ranks off one fit picks generic classes (and outliers flip it, as the paper
reports). Here the class is a model choice: every structural family of the 17-class
table that real points can lie on is fitted (each a linear fit in a frame found by a
small nonlinear search, then measured by its true orthogonal residual), together with the
paper's special shapes (plane, sphere, circular cylinder, circular cone, ellipsoid), and
the most parsimonious one whose residual is within a small factor of the best wins.

=================== ==== =====================================================
family              dof  classes it yields
=================== ==== =====================================================
coincident          3    coincident_planes (a plane)
sphere              4    real_ellipsoid (a sphere)
parallel            4    real_parallel_planes
cylinder            5    real_elliptic_cylinder (a circular cylinder)
cone                6    real_cone (a circular cone)
intersecting        6    real_intersecting_planes
parabolic           6    parabolic_cylinder
conic_cylinder      7    real elliptic / hyperbolic cylinder
quadric_cone        8    real_cone (elliptic)
paraboloid          8    elliptic / hyperbolic paraboloid
ellipsoid           9    real_ellipsoid
central             9    the general fit: ellipsoid, hyperboloids (or whatever it is)
=================== ==== =====================================================
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..errors import FitError, InputError
from ..primitives import Cone, Cylinder, Ellipsoid, Primitive, Quadric, Sphere, orthonormal_frame
from ..quadric import (canonical_form, class_from_canonical, classify_quadric, orthogonal_distance,
                       quadric_matrix, sampson_distance, transform_quadric)
from . import refine, shapes
from . import robust as _robust
from ._common import check_points, check_spread, extent_size, point_scale
from .algebraic import Moments, frame_map, paper_fit, taubin
from .plane import orient_normal, plane_primitive, plane_tls

FAMILIES: dict[str, int] = {
    "coincident": 3, "sphere": 4, "parallel": 4, "cylinder": 5, "cone": 6, "intersecting": 6,
    "parabolic": 6, "conic_cylinder": 7, "quadric_cone": 8, "paraboloid": 8, "ellipsoid": 9,
    "central": 9,
}
ALGEBRAIC_METHODS = ("auto", "taubin", "paper")
#: Accept a simpler model when its rms is within this fraction of the best model's.
DEFAULT_PARSIMONY = 0.2
#: ... or when its rms is below this multiple of the estimated noise level.
NOISE_FACTOR = 1.3
_SHAPE_CLASS = {"coincident": "coincident_planes", "sphere": "real_ellipsoid", "ellipsoid": "real_ellipsoid",
                "cylinder": "real_elliptic_cylinder", "cone": "real_cone"}

# Monomial columns of the families fitted in a rotated frame (see algebraic.ALL).
_COLS_CYL = (0, 1, 5, 6, 7, 9)
_COLS_PARABOLOID = (0, 1, 5, 6, 7, 8, 9)
_COLS_PARABOLIC = (2, 6, 7, 8, 9)
_COLS_PARALLEL = (2, 8, 9)


@dataclass
class Candidate:
    """One fitted model, in the normalised frame."""

    family: str
    coefficients: np.ndarray
    residual: Callable[[np.ndarray], np.ndarray]  # signed orthogonal distance
    params: tuple = ()
    rms: float = math.inf

    @property
    def dof(self) -> int:
        return FAMILIES[self.family]


@dataclass(frozen=True)
class QuadricFit:
    """Result of :func:`fit_quadric`.

    Attributes
    ----------
    coefficients : (10,) float64
        ``(a, b, c, f, g, h, u, v, w, d)`` in the original frame of the points, scaled to
        ``||E||_F = 1``.
    quadric_class : str
        One of the 17 class names.
    rms, max_residual : float, metres
        Orthogonal residuals of the inliers.
    primitive : Primitive or None
        The plane, sphere, ellipsoid, circular cylinder or circular cone it is (bounded by
        the inliers), or None for other classes.
    inliers : (N,) bool
        The points the model was fitted to (all of them unless ``robust``).
    family : str
        The selected model family (see the module table).
    method : str
        Which algebraic fit seeded the general quadric ("taubin" or "paper").
    candidates : dict of str to float
        Orthogonal rms (metres) of every family that was fitted.
    """

    coefficients: np.ndarray
    quadric_class: str
    rms: float
    max_residual: float
    primitive: Primitive | None
    inliers: np.ndarray
    family: str
    method: str
    candidates: dict[str, float] = field(default_factory=dict)
    bounds: np.ndarray | None = None

    def to_primitive(self, id: int = 0, general: bool = False) -> Primitive:
        """The fitted primitive, or (``general`` or no special shape) a bounded
        :class:`~worldmodel.primitives.Quadric` patch."""
        if self.primitive is not None and not general:
            return self.primitive.with_fit(id=id)
        return Quadric(id=id, inliers=int(self.inliers.sum()), rms=self.rms, max_residual=self.max_residual,
                       quadric_class=self.quadric_class, coefficients=self.coefficients, bounds=self.bounds)


# ---- helpers -----------------------------------------------------------------------------

def _rotate_back(q_local: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Coefficients in the world frame of a quadric given in ``y = frame^T x``."""
    t = np.eye(4)
    t[:3, :3] = frame
    return transform_quadric(q_local, t)


def _from_center(dm: np.ndarray, center: np.ndarray, big_l: float) -> np.ndarray:
    """Coefficients of ``(x - c)^T D (x - c) = L``."""
    e = np.zeros((4, 4))
    e[:3, :3] = dm
    e[:3, 3] = e[3, :3] = -dm @ center
    e[3, 3] = center @ dm @ center - big_l
    q = np.array([e[0, 0], e[1, 1], e[2, 2], e[1, 2], e[0, 2], e[0, 1], e[0, 3], e[1, 3], e[2, 3], e[3, 3]])
    return q / np.linalg.norm(q)


def _plane_pair(n1: np.ndarray, o1: float, n2: np.ndarray, o2: float) -> np.ndarray:
    """Coefficients of ``(n1 . x - o1)(n2 . x - o2) = 0``."""
    a, b = np.append(n1, -o1), np.append(n2, -o2)
    e = 0.5 * (np.outer(a, b) + np.outer(b, a))
    q = np.array([e[0, 0], e[1, 1], e[2, 2], e[1, 2], e[0, 2], e[0, 1], e[0, 3], e[1, 3], e[2, 3], e[3, 3]])
    return q / np.linalg.norm(q)


def _tilt(frame: np.ndarray, ab: np.ndarray) -> np.ndarray:
    v = frame @ np.array([ab[0], ab[1], 1.0])
    return v / np.linalg.norm(v)


def _varpro_direction(x: np.ndarray, d0: np.ndarray, inner: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Search a unit direction (two tilts) minimising the Sampson residual of the linear
    fit ``inner(direction)``; returns (direction, coefficients)."""
    f0 = orthonormal_frame(d0)

    def fun(ab):
        return sampson_distance(inner(_tilt(f0, ab)), x)

    res = least_squares(fun, np.zeros(2), method="lm", x_scale=1.0, max_nfev=60)
    ab = res.x if np.all(np.isfinite(res.x)) else np.zeros(2)
    d = _tilt(f0, ab)
    return d, inner(d)


def _in_frame(mom: Moments, d: np.ndarray, cols: tuple[int, ...]) -> np.ndarray:
    """Taubin fit of the monomials ``cols`` in a frame whose third axis is ``d``, in world
    coefficients."""
    a = frame_map(orthonormal_frame(d))[:, list(cols)]
    ql = mom.taubin(a, cols.index(9) if 9 in cols else None)
    q = a @ ql
    return q / np.linalg.norm(q)


def _quadric_residual(q: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    return lambda p: orthogonal_distance(q, p)


def _separated(planes, x: np.ndarray, rms: float) -> bool:
    """Whether a plane pair explains two surfaces rather than splitting one plane's noise:
    each plane holds >= 5 % of the points, and the points lie well off the other plane."""
    r = np.abs(np.stack([x @ n - o for n, o in planes]))
    own = np.argmin(r, axis=0)
    other = r[1 - own, np.arange(len(x))]
    share = np.bincount(own, minlength=2) / len(x)
    return bool(share.min() >= 0.05 and np.median(other) > 6.0 * rms)


def _planes_residual(planes: list[tuple[np.ndarray, float]]) -> Callable[[np.ndarray], np.ndarray]:
    def fun(p):
        r = np.stack([p @ n - o for n, o in planes])
        return r[np.argmin(np.abs(r), axis=0), np.arange(len(p))]
    return fun


# ---- the families ------------------------------------------------------------------------

def _general(x: np.ndarray, method: str) -> tuple[np.ndarray, str]:
    """The best general quadric: Taubin and/or the paper's fit, refined on the Sampson
    distance, kept by the lower orthogonal residual."""
    found = []
    if method in ("auto", "taubin"):
        # A small eigen-gap (a noisy plane, points on a curve) makes this fit arbitrary;
        # the simpler families then win the selection, so it is not an error here.
        q, _ = taubin(x)
        found.append((q, "taubin"))
    if method in ("auto", "paper"):
        try:
            found.append((paper_fit(x), "paper"))
        except FitError:
            if method == "paper":
                raise
    best = None
    for q, name in found:
        q = refine.refine_quadric(x, q)
        r = float(np.sqrt(np.mean(orthogonal_distance(q, x) ** 2)))
        if best is None or r < best[0]:
            best = (r, q, name)
    return best[1], best[2]


def _eigen(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = quadric_matrix(q)
    lam, vec = np.linalg.eigh(e[:3, :3])
    order = np.argsort(-np.abs(lam))
    return lam[order], vec[:, order]


def family_candidates(x: np.ndarray, method: str = "auto", families: tuple[str, ...] | None = None,
                      weights: np.ndarray | None = None, truncate: float = math.inf) -> tuple[list[Candidate], str]:
    """Fit every family (or those named) to normalised points ``x``; each candidate has its
    orthogonal rms filled in, with residuals truncated at ``truncate`` (the MSAC score, so
    a few remaining outliers do not decide the selection). Returns the candidates and the
    seeding algebraic method."""
    want = set(FAMILIES if families is None else families)
    out: list[Candidate] = []
    w = weights
    mom = Moments(x, w)
    if want <= {"coincident", "sphere"}:
        qg, seed_method = None, "taubin"
    else:
        qg, seed_method = _general(x, method)
        lam, vec = _eigen(qg)
        v_small, v_big = vec[:, 2], vec[:, 0]

    def add(c: Candidate) -> None:
        r = np.minimum(np.abs(c.residual(x)), truncate)
        c.rms = float(np.sqrt(np.mean(r * r))) if np.all(np.isfinite(r)) else math.inf
        if c.family in ("parallel", "intersecting") and not _separated(c.params, x, c.rms):
            return
        out.append(c)

    if "central" in want:
        add(Candidate("central", qg, _quadric_residual(qg)))
    if "ellipsoid" in want:
        try:
            c0, rot0, radii0 = shapes.ellipsoid_from_quadric(qg)
            c1, rot1, radii1 = refine.refine_ellipsoid(x, c0, rot0, radii0)
            add(Candidate("ellipsoid", _from_center(rot1 @ np.diag(radii1**-2.0) @ rot1.T, c1, 1.0),
                          lambda p, c1=c1, rot1=rot1, radii1=radii1: refine.ellipsoid_residual(p, c1, rot1, radii1),
                          (c1, rot1, radii1)))
        except FitError:
            pass
    if "coincident" in want:
        n, o = plane_tls(x, w)
        add(Candidate("coincident", _plane_pair(n, o, n, o), lambda p, n=n, o=o: p @ n - o, (n, o)))
    if "sphere" in want:
        c0, r0 = refine.sphere_algebraic(x)
        c1, r1 = refine.refine_sphere(x, c0, r0)
        q = _from_center(np.eye(3), c1, r1 * r1)
        add(Candidate("sphere", q, lambda p, c1=c1, r1=r1: refine.sphere_residual(p, c1, r1), (c1, r1)))
    qcyl = None
    if want & {"conic_cylinder", "cylinder", "intersecting"}:
        axis, qcyl = _varpro_direction(x, v_small, lambda d: _in_frame(mom, d, _COLS_CYL))
        if "conic_cylinder" in want:
            add(Candidate("conic_cylinder", qcyl, _quadric_residual(qcyl), (axis,)))
        if "cylinder" in want:
            try:
                p0, ax0, radii, _ = shapes.cylinder_from_quadric(qcyl)
                p1, ax1, r1 = refine.refine_cylinder(x, p0, ax0, float(np.mean(radii)))
                dm = np.eye(3) - np.outer(ax1, ax1)
                add(Candidate("cylinder", _from_center(dm, p1, r1 * r1),
                              lambda p, p1=p1, ax1=ax1, r1=r1: refine.cylinder_residual(p, p1, ax1, r1),
                              (p1, ax1, r1)))
            except FitError:
                pass
        if "intersecting" in want:
            cand = _intersecting(x, qcyl, axis)
            if cand is not None:
                add(cand)
    if "paraboloid" in want:
        axis, q = _varpro_direction(x, v_small, lambda d: _in_frame(mom, d, _COLS_PARABOLOID))
        add(Candidate("paraboloid", q, _quadric_residual(q), (axis,)))
    if want & {"quadric_cone", "cone"}:
        cone = _quadric_cone(x, qg, lam, vec, mom)
        if cone is not None:
            if "quadric_cone" in want:
                add(Candidate("quadric_cone", cone, _quadric_residual(cone)))
            if "cone" in want:
                try:
                    a0, ax0, halves = shapes.cone_from_quadric(cone)
                    ax0, _ = shapes.cone_extent(x, a0, ax0)
                    a1, ax1, h1 = refine.refine_cone(x, a0, ax0, shapes.circular_half_angle(halves))
                    if 0 < h1 < math.pi / 2:
                        dm = math.cos(h1) ** 2 * np.eye(3) - np.outer(ax1, ax1)
                        add(Candidate("cone", _from_center(dm, a1, 0.0),
                                      lambda p, a1=a1, ax1=ax1, h1=h1: refine.cone_residual(p, a1, ax1, h1),
                                      (a1, ax1, h1)))
                except FitError:
                    pass
    if "parabolic" in want:
        n, q = _varpro_direction(x, v_big, lambda d: _in_frame(mom, d, _COLS_PARABOLIC))
        add(Candidate("parabolic", q, _quadric_residual(q), (n,)))
    if "parallel" in want:
        cand = _parallel(x, v_big, mom)
        if cand is not None:
            add(cand)
    return out, seed_method


def _quadric_cone(x, qg, lam, vec, mom) -> np.ndarray | None:
    """Cone family: ``(x - a)^T A (x - a) = 0`` with the apex ``a`` searched from the general
    fit's centre and ``A`` the linear (homogeneous Taubin) fit for each apex."""
    e = quadric_matrix(qg)
    if abs(lam[2]) <= 1e-9 * abs(lam[0]):
        return None
    a0 = -np.linalg.solve(e[:3, :3], e[:3, 3])
    if not np.all(np.isfinite(a0)) or np.linalg.norm(a0) > 1e3:
        return None

    def inner(a):
        amap = frame_map(np.eye(3), a)[:, :6]
        q = amap @ mom.taubin(amap, None)
        return q / np.linalg.norm(q)

    res = least_squares(lambda a: sampson_distance(inner(a), x), a0, method="lm", max_nfev=80)
    a = res.x if np.all(np.isfinite(res.x)) else a0
    return inner(a)


def _intersecting(x, qcyl, axis) -> Candidate | None:
    """Two planes through a line: started from the asymptotes of the cylinder family's
    conic (when it is a hyperbola), refined by orthogonal least squares."""
    frame = orthonormal_frame(axis)
    ql = transform_quadric(qcyl, np.block([[frame.T, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    e = quadric_matrix(ql)
    d2 = e[:2, :2]
    lam, vec = np.linalg.eigh(d2)
    if lam[0] * lam[1] >= 0:
        return None
    c2 = -np.linalg.solve(d2, e[:2, 3])
    planes = []
    for sgn in (1.0, -1.0):
        m = math.sqrt(abs(lam[0])) * vec[:, 0] + sgn * math.sqrt(abs(lam[1])) * vec[:, 1]
        n = frame[:, :2] @ (m / np.linalg.norm(m))
        planes.append((n, float(n @ (frame[:, :2] @ c2))))
    frames = [orthonormal_frame(n) for n, _ in planes]

    def unpack(p):
        return [(_tilt(frames[i], p[3 * i:3 * i + 2]), planes[i][1] + p[3 * i + 2]) for i in range(2)]

    res = least_squares(lambda p: _planes_residual(unpack(p))(x), np.zeros(6), method="lm", max_nfev=200)
    pl = unpack(res.x if np.all(np.isfinite(res.x)) else np.zeros(6))
    if abs(pl[0][0] @ pl[1][0]) > 1 - 1e-9:
        return None
    return Candidate("intersecting", _plane_pair(pl[0][0], pl[0][1], pl[1][0], pl[1][1]), _planes_residual(pl),
                     tuple(pl))


def _parallel(x, n0, mom) -> Candidate | None:
    """Two parallel planes: the normal searched, ``c t^2 + 2 w t + d = 0`` along it linear."""
    def inner(n):
        return _in_frame(mom, n, _COLS_PARALLEL)

    n, q = _varpro_direction(x, n0, inner)
    frame = orthonormal_frame(n)
    ql = transform_quadric(q, np.block([[frame.T, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    c, ww, d = ql[2], ql[8], ql[9]
    disc = ww * ww - c * d
    if c == 0 or disc <= 0:
        return None
    roots = [(-ww + s * math.sqrt(disc)) / c for s in (1.0, -1.0)]
    planes = [(n, float(r)) for r in roots]

    def unpack(p):
        nn = _tilt(frame, p[:2])
        return [(nn, roots[0] + p[2]), (nn, roots[1] + p[3])]

    res = least_squares(lambda p: _planes_residual(unpack(p))(x), np.zeros(4), method="lm", max_nfev=200)
    planes = unpack(res.x if np.all(np.isfinite(res.x)) else np.zeros(4))
    return Candidate("parallel", _plane_pair(planes[0][0], planes[0][1], planes[1][0], planes[1][1]),
                     _planes_residual(planes), tuple(planes))


def select_candidate(cands: list[Candidate], parsimony: float = DEFAULT_PARSIMONY, floor: float = 1e-9,
                     noise: float = 0.0) -> Candidate:
    """The most parsimonious candidate whose rms is within ``parsimony`` of the best, or
    within ``NOISE_FACTOR`` of the independently estimated ``noise`` (ties in degrees of
    freedom go to the lower rms).

    The noise test matters because models with two nearby sheets (parallel planes, thin
    parabolic cylinders, hyperboloids near their asymptotes) can straddle one noisy
    surface and "explain" part of its noise, beating the true model's rms by tens of
    per cent; a model already as good as the noise needs no such help."""
    ok = [c for c in cands if math.isfinite(c.rms)]
    if not ok:
        raise FitError("no quadric family could be fitted to these points")
    best = min(c.rms for c in ok)
    limit = max(best * (1 + parsimony), NOISE_FACTOR * noise) + floor
    accept = [c for c in ok if c.rms <= limit]
    return min(accept, key=lambda c: (c.dof, c.rms))


def candidate_class(c: Candidate) -> str:
    if c.family in _SHAPE_CLASS:
        return _SHAPE_CLASS[c.family]
    return class_from_canonical(canonical_form(c.coefficients))


# ---- the public fit ----------------------------------------------------------------------

def _denormalise_q(q: np.ndarray, center: np.ndarray, scale: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] *= scale
    t[:3, 3] = center
    out = transform_quadric(q, t)
    return out / np.linalg.norm(out)


def _primitive(c: Candidate, pts: np.ndarray, center: np.ndarray, scale: float, rms: float,
               mx: float, n_in: int, qclass: str) -> Primitive | None:
    """The candidate's special shape in the original frame, bounded by the points ``pts``."""
    kw = dict(inliers=n_in, rms=rms, max_residual=mx, quadric_class=qclass)
    if c.family == "coincident":
        n, o = c.params
        n, o = orient_normal(n, scale * o + float(n @ center), np.zeros(3))
        return plane_primitive(pts, n, o, quadric_class=qclass).with_fit(rms=rms, max_residual=mx)
    if c.family == "sphere":
        return Sphere(center=center + scale * c.params[0], radius=scale * c.params[1], **kw)
    if c.family == "ellipsoid":
        c1, rot, radii = c.params
        return Ellipsoid(center=center + scale * c1, rotation=rot, radii=scale * radii, **kw)
    if c.family == "cylinder":
        p1, ax, r = c.params
        mid, height = shapes.cylinder_extent(pts, center + scale * p1, ax)
        return Cylinder(center=mid, axis=ax, radius=scale * r, height=height, **kw)
    if c.family == "cone":
        a1, ax, h = c.params
        apex = center + scale * a1
        ax, rng = shapes.cone_extent(pts, apex, ax)
        return Cone(apex=apex, axis=ax, half_angle=h, range=rng, **kw)
    return None


def _run(x: np.ndarray, method: str, families, parsimony: float, floor: float, robust: bool):
    noise = _robust.noise_level(x)
    truncate = max(3.0 * noise, floor) if robust else math.inf
    cands, seed = family_candidates(x, method, families, truncate=truncate)
    return select_candidate(cands, parsimony, floor, noise), cands, seed


def fit_quadric(points: np.ndarray, *, method: str = "auto", select: bool = True, robust: bool = False,
                families: tuple[str, ...] | None = None, parsimony: float = DEFAULT_PARSIMONY,
                seed: int = 0, tol: float | None = None, max_points: int = 2000) -> QuadricFit:
    """Fit a quadric surface to a segment of points and classify it.

    The points are centred and scaled to unit RMS radius; the general quadric is the
    better (by orthogonal residual) of the seed paper's ``d = -1`` fit and Taubin's
    normalisation-free fit (which also represents quadrics through the centroid, such as
    cones and saddles), refined on the first-order orthogonal distance. With ``select``
    the class is chosen among the structural families of the module table by orthogonal
    residual and parsimony; without it, the class is read off the general fit with
    :func:`~worldmodel.quadric.classify_quadric` (the paper's procedure).

    Parameters
    ----------
    points : (N, 3) float64, metres
        N >= 9 points spanning three dimensions.
    method : {"auto", "taubin", "paper"}
        Algebraic fit of the general quadric.
    select : bool
        Model selection over the families (default) or the plain general fit.
    robust : bool
        Screen gross outliers (distance to their neighbours' plane), then alternate fit and
        inlier selection at 3 robust standard deviations of the orthogonal residual.
    families : tuple of str, optional
        Restrict the selection to these families (keys of :data:`FAMILIES`).
    parsimony : float
        A model with fewer degrees of freedom wins when its rms is within this fraction
        of the best rms.
    seed : int
        Seeds the subsample on which the model is selected (when N > ``max_points``).
    tol : float, optional
        Tolerance of :func:`classify_quadric` when ``select`` is False.
    max_points : int
        The family is selected on at most this many points (a seeded subsample) and then
        refitted on all inliers.

    Returns
    -------
    QuadricFit

    Raises
    ------
    FitError
        Fewer than 9 points, collinear points, or points that do not determine a unique
        quadric. Coplanar points give a well-defined degenerate result instead: the plane,
        class ``coincident_planes``.
    """
    p = check_points(points, 9, "quadric")
    if method not in ALGEBRAIC_METHODS:
        raise InputError(f"unknown quadric method {method!r} (choose from {', '.join(ALGEBRAIC_METHODS)})")
    if families is not None:
        unknown = set(families) - set(FAMILIES)
        if unknown:
            raise InputError(f"unknown quadric families {sorted(unknown)} (known: {', '.join(FAMILIES)})")
    center, scale = point_scale(p)
    sv = check_spread(p, "quadric", need=2)
    x = (p - center) / scale
    size = extent_size(p)
    floor = 1e-7 * size / scale
    if sv[2] <= 1e-9 * sv[0]:
        # Exactly coplanar: the quadric (n . x - o)^2 = 0, the paper's "coincident planes".
        families, select = ("coincident",), True
    inl = np.ones(len(p), bool)
    if not select:
        q, seed_method = _general(x, method)
        qclass = classify_quadric(q, tol if tol is not None else 1e-8)
        chosen = Candidate("central", q, _quadric_residual(q))
        cands = [chosen]
    else:
        # Select on a seeded subsample (model choice needs a few thousand points, not all),
        # then refit the chosen family on every inlier.
        sub = np.arange(len(p))
        if len(p) > max_points:
            sub = np.sort(np.random.default_rng(seed).choice(len(p), max_points, replace=False))
        xs = x[sub]
        ins = np.ones(len(sub), bool)
        if robust and len(sub) >= 20:
            _, _, own = robust_local(xs)
            ins = _robust.screen_outliers(xs, own, size / scale)
            if ins.sum() < 9:
                ins = np.ones(len(sub), bool)
        chosen, cands, seed_method = _run(xs[ins], method, families, parsimony, floor, robust)
        sigma = None
        if robust:
            for _ in range(2):
                r = chosen.residual(xs)
                sigma = 1.4826 * float(np.median(np.abs(r[ins])))
                new = np.abs(r) <= max(3.0 * sigma, 1e-6 * size / scale)
                if new.sum() < 9 or np.array_equal(new, ins):
                    break
                ins = new
                chosen, cands, seed_method = _run(xs[ins], method, families, parsimony, floor, robust)
            sigma = 1.4826 * float(np.median(np.abs(chosen.residual(xs[ins]))))
        if len(sub) == len(p):
            inl = ins
        else:
            if robust:
                inl = np.abs(chosen.residual(x)) <= max(3.0 * sigma, 1e-6 * size / scale)
            refit, _ = family_candidates(x[inl], method, (chosen.family,))
            refit = [c for c in refit if c.family == chosen.family]
            if refit:
                chosen = refit[0]
        qclass = candidate_class(chosen)
    r = chosen.residual(x[inl]) * scale
    rms = float(np.sqrt(np.mean(r * r)))
    mx = float(np.abs(r).max())
    coeffs = _denormalise_q(chosen.coefficients, center, scale)
    pts = p[inl]
    prim = _primitive(chosen, pts, center, scale, rms, mx, int(inl.sum()), qclass)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.02 * (hi - lo) + 1e-9 * size
    return QuadricFit(coefficients=coeffs, quadric_class=qclass, rms=rms, max_residual=mx, primitive=prim,
                      inliers=inl, family=chosen.family, method=seed_method,
                      candidates={c.family: c.rms * scale for c in cands},
                      bounds=np.array([lo - pad, hi + pad]))


def robust_local(x: np.ndarray):
    """Local normals, thickness and own-plane distances (see :func:`.robust.local_geometry`)."""
    return _robust.local_geometry(x, k=12)
