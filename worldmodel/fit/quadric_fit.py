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

from ..errors import FitError
from ..primitives import Cone, Cylinder, Ellipsoid, Primitive, Quadric, Sphere, orthonormal_frame
from ..quadric import (
    canonical_form,
    class_from_canonical,
    classify_quadric,
    orthogonal_distance,
    quadric_matrix,
    sampson_distance,
    transform_quadric,
)
from . import refine, shapes
from . import robust as _robust
from ._common import check_points, check_spread, extent_size, is_flat, point_scale
from .algebraic import Moments, frame_map, paper_fit, taubin
from .plane import orient_normal, plane_primitive, plane_tls
from .refine import least_squares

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
#: A special shape is not refined when its starting fit is this many times the acceptance limit.
PRUNE_FACTOR = 3.0
#: The selected family is refitted on at most this many inliers (a seeded subsample).
REFIT_POINTS = 20000
#: Candidates ranked by their cheap (Sampson) rms get their orthogonal rms computed when
#: that is within this factor of the acceptance limit (the finalists): at scanner noise
#: the two agree to a few per cent, far inside this factor.
FINALIST_FACTOR = 2.0
_SHAPE_CLASS = {"coincident": "coincident_planes", "sphere": "real_ellipsoid", "ellipsoid": "real_ellipsoid",
                "cylinder": "real_elliptic_cylinder", "cone": "real_cone"}

# Monomial columns of the families fitted in a rotated frame (see algebraic.ALL).
_COLS_CYL = (0, 1, 5, 6, 7, 9)
_COLS_PARABOLOID = (0, 1, 5, 6, 7, 8, 9)
_COLS_PARABOLIC = (2, 6, 7, 8, 9)
_COLS_PARALLEL = (2, 8, 9)


@dataclass
class Candidate:
    """One fitted model, in the normalised frame.

    ``rms`` is the orthogonal rms once :func:`family_candidates` has ranked the candidates;
    a candidate far from the finalists keeps the rms of its ``cheap`` residual (the
    first-order Sampson distance of its quadric, when the orthogonal one is an iteration).
    """

    family: str
    coefficients: np.ndarray
    residual: Callable[[np.ndarray], np.ndarray]  # signed orthogonal distance
    params: tuple = ()
    rms: float = math.inf
    cheap: Callable[[np.ndarray], np.ndarray] | None = None  # an estimate of it, much cheaper
    exact: bool = True  # rms is of ``residual`` (not of ``cheap``)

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
        Orthogonal rms (metres) of every family that was fitted; the cheaper Sampson
        estimate for those ranked out before their orthogonal residual was needed (far
        from the acceptance limit, or outranked by a simpler family within the noise).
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


def _varpro_direction(mom: Moments, d0: np.ndarray, inner: Callable[[np.ndarray], np.ndarray],
                      max_nfev: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Search a unit direction (two tilts) minimising the Sampson residual of the linear
    fit ``inner(direction)`` over the points of ``mom``; returns (direction, coefficients)."""
    f0 = orthonormal_frame(d0)

    def fun(ab):
        return mom.sampson(inner(_tilt(f0, ab)))

    # A direction settled to 1e-7 rad is far inside any noise; tighter tolerances only
    # spend evaluations.
    res = least_squares(fun, np.zeros(2), method="lm", x_scale=1.0, max_nfev=max_nfev, ftol=1e-7, xtol=1e-7)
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
    def orthogonal(p: np.ndarray) -> np.ndarray:
        return orthogonal_distance(q, p)
    return orthogonal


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


def _planes_jacobian(x: np.ndarray, planes, tilt_jacs, layout) -> np.ndarray:
    """Jacobian of the nearest-plane residual: each point depends on its own plane only.
    ``layout[i]`` = (columns of plane i's two tilts, column of its offset)."""
    r = np.stack([x @ n - o for n, o in planes])
    own = np.argmin(np.abs(r), axis=0)
    n_par = 1 + max(max(t) for t, _ in layout)
    n_par = max(n_par, 1 + max(o for _, o in layout))
    jac = np.zeros((len(x), n_par))
    for i, (tcols, ocol) in enumerate(layout):
        m = own == i
        jac[m, tcols[0]:tcols[1] + 1] += x[m] @ tilt_jacs[i]
        jac[m, ocol] -= 1.0
    return jac


# ---- the families ------------------------------------------------------------------------

def _general(x: np.ndarray, method: str, mom: Moments | None = None) -> tuple[np.ndarray, str]:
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
    design = None if mom is None else (mom.z, mom.g)
    for q, name in found:
        q = refine.refine_quadric(x, q, design=design)
        # both are refined on the Sampson distance: compare them on it
        r = float(np.sqrt(np.mean((sampson_distance(q, x) if mom is None else mom.sampson(q)) ** 2)))
        if best is None or r < best[0]:
            best = (r, q, name)
    return best[1], best[2]


def _eigen(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = quadric_matrix(q)
    lam, vec = np.linalg.eigh(e[:3, :3])
    order = np.argsort(-np.abs(lam))
    return lam[order], vec[:, order]


def family_candidates(x: np.ndarray, method: str = "auto", families: tuple[str, ...] | None = None,
                      weights: np.ndarray | None = None, truncate: float = math.inf,
                      noise: float | None = None,
                      parsimony: float = DEFAULT_PARSIMONY) -> tuple[list[Candidate], str]:
    """Fit every family (or those named) to normalised points ``x``; each candidate has its
    orthogonal rms filled in, with residuals truncated at ``truncate`` (the MSAC score, so
    a few remaining outliers do not decide the selection). Returns the candidates and the
    seeding algebraic method.

    With ``noise`` (the independent noise estimate) the orthogonal refinement of a special
    shape is skipped when its starting fit is already more than :data:`PRUNE_FACTOR` times
    the selection's acceptance limit: refinement never wins that much, and the best rms
    (hence the limit) only falls as candidates are added. Such a candidate keeps its
    unrefined parameters and rms (it cannot be selected).
    """
    want = set(FAMILIES if families is None else families)
    out: list[Candidate] = []
    w = weights
    mom = Moments(x, w)
    if want <= {"coincident", "sphere"}:
        qg, seed_method = None, "taubin"
    else:
        qg, seed_method = _general(x, method, mom)
        lam, vec = _eigen(qg)
        v_small, v_big = vec[:, 2], vec[:, 0]

    def rms_of(residual: Callable[[np.ndarray], np.ndarray]) -> float:
        r = np.minimum(np.abs(residual(x)), truncate)
        return float(np.sqrt(np.mean(r * r))) if np.all(np.isfinite(r)) else math.inf

    def add(c: Candidate) -> None:
        if c.cheap is None and c.residual.__name__ == "orthogonal":
            c.cheap = lambda p, q=c.coefficients: mom.sampson(q) if p is x else sampson_distance(q, p)
        c.exact = c.cheap is None
        c.rms = rms_of(c.residual if c.exact else c.cheap)
        if c.family in ("parallel", "intersecting") and not _separated(c.params, x, c.rms):
            return
        out.append(c)

    def hopeless(start_rms: float) -> bool:
        if noise is None or not out:
            return False
        best = min(c.rms for c in out)
        return start_rms > PRUNE_FACTOR * max(best * (1 + parsimony), NOISE_FACTOR * noise)

    def settled(dof: int) -> bool:
        """A family of ``dof`` degrees of freedom cannot be selected: a simpler candidate's
        orthogonal rms is within the noise acceptance already (the acceptance limit never
        falls below it, and the selection prefers fewer degrees of freedom)."""
        return noise is not None and any(c.exact and c.dof < dof and c.rms <= NOISE_FACTOR * noise for c in out)

    def sampson_of(q: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        return lambda p: mom.sampson(q) if p is x else sampson_distance(q, p)

    # Cheap, simple families first, so that settled() can skip the costly complex ones.
    if "central" in want:
        add(Candidate("central", qg, _quadric_residual(qg)))
    if "coincident" in want:
        n, o = plane_tls(x, w)
        add(Candidate("coincident", _plane_pair(n, o, n, o), lambda p, n=n, o=o: p @ n - o, (n, o)))
    if "sphere" in want:
        c1, r1 = refine.sphere_algebraic(x)
        if not hopeless(rms_of(lambda p: refine.sphere_residual(p, c1, r1))):
            c1, r1 = refine.refine_sphere(x, c1, r1)
        add(_sphere_candidate(c1, r1))
    qcyl = None
    if want & {"conic_cylinder", "cylinder", "intersecting"} and not settled(FAMILIES["cylinder"]):
        axis, qcyl = _varpro_direction(mom, v_small, lambda d: _in_frame(mom, d, _COLS_CYL))
        cc = Candidate("conic_cylinder", qcyl, _quadric_residual(qcyl), (axis,))
        if "conic_cylinder" in want:
            add(cc)
        if "cylinder" in want:
            try:
                try:
                    p1, ax1, radii, _ = shapes.cylinder_from_quadric(qcyl)
                    r1 = float(np.mean(radii))
                except FitError:
                    # A shallow noisy arc can make the best conic a hyperbola; its axis is
                    # still the cylinder's, and a circle fit across it starts the cylinder.
                    p1, ax1, r1 = _circle_across(x, axis)
                if not hopeless(cc.rms if "conic_cylinder" in want else rms_of(sampson_of(qcyl))):
                    p1, ax1, r1 = refine.refine_cylinder(x, p1, ax1, r1)
                add(_cylinder_candidate(p1, ax1, r1))
            except FitError:
                pass
        if "intersecting" in want and not settled(FAMILIES["intersecting"]):
            cand = _intersecting(x, qcyl, axis)
            if cand is not None:
                add(cand)
    def hopeless_start(residual: Callable[[np.ndarray], np.ndarray]) -> bool:
        # the start's scale (its median residual, as a Gaussian sigma): truncation caps a
        # robust rms near the truncation level, where it no longer tells a poor start
        if not math.isfinite(truncate):
            return hopeless(rms_of(residual))
        r = np.abs(residual(x))
        return bool(np.all(np.isfinite(r))) and hopeless(1.4826 * float(np.median(r)))

    if "parallel" in want and not settled(FAMILIES["parallel"]):
        cand = _parallel(x, v_big, mom, hopeless_start)
        if cand is not None:
            add(cand)
    if want & {"quadric_cone", "cone"} and not settled(FAMILIES["cone"]):
        found = _quadric_cone(x, qg, lam, vec, mom)
        if found is not None:
            cone, apex = found
            qc = Candidate("quadric_cone", cone, _quadric_residual(cone), (apex,))
            if "quadric_cone" in want:
                add(qc)
            if "cone" in want:
                try:
                    a0, ax0, halves = shapes.cone_from_quadric(cone)
                    ax0, _ = shapes.cone_extent(x, a0, ax0)
                    a1, ax1, h1 = a0, ax0, shapes.circular_half_angle(halves)
                    if not hopeless(qc.rms if "quadric_cone" in want else rms_of(sampson_of(cone))):
                        a1, ax1, h1 = refine.refine_cone(x, a1, ax1, h1)
                    if 0 < h1 < math.pi / 2:
                        add(_cone_candidate(a1, ax1, h1))
                except FitError:
                    pass
    if "parabolic" in want and not settled(FAMILIES["parabolic"]):
        n, q = _varpro_direction(mom, v_big, lambda d: _in_frame(mom, d, _COLS_PARABOLIC))
        add(Candidate("parabolic", q, _quadric_residual(q), (n,)))
    if "paraboloid" in want and not settled(FAMILIES["paraboloid"]):
        axis, q = _varpro_direction(mom, v_small, lambda d: _in_frame(mom, d, _COLS_PARABOLOID))
        add(Candidate("paraboloid", q, _quadric_residual(q), (axis,)))
    if "ellipsoid" in want and not settled(FAMILIES["ellipsoid"]):
        try:
            c0, rot0, radii0 = shapes.ellipsoid_from_quadric(qg)
            q0 = _from_center(rot0 @ np.diag(radii0**-2.0) @ rot0.T, c0, 1.0)
            if hopeless(rms_of(sampson_of(q0))):
                # far from the finalists: ranked by its start's Sampson rms, not refined
                add(Candidate("ellipsoid", q0, lambda p: refine.ellipsoid_residual(p, c0, rot0, radii0),
                              (c0, rot0, radii0), cheap=sampson_of(q0)))
            else:
                # A short refinement ranks the ellipsoid (its finite-difference Jacobian is
                # the costliest); a winning ellipsoid is refined fully by refit_candidate.
                c1, rot1, radii1 = refine.refine_ellipsoid(x, c0, rot0, radii0, max_nfev=4)
                add(Candidate("ellipsoid", _from_center(rot1 @ np.diag(radii1**-2.0) @ rot1.T, c1, 1.0),
                              lambda p, c1=c1, rot1=rot1, radii1=radii1: refine.ellipsoid_residual(p, c1, rot1,
                                                                                                   radii1),
                              (c1, rot1, radii1)))
        except FitError:
            pass
    _rank_finalists(out, rms_of, noise, parsimony)
    return out, seed_method


def _rank_finalists(cands: list[Candidate], rms_of: Callable, noise: float | None, parsimony: float) -> None:
    """Give every candidate that may be selected its orthogonal rms: those whose cheap rms is
    within :data:`FINALIST_FACTOR` of the acceptance limit, repeated while the limit moves
    (the selection then compares orthogonal residuals only, as without the cheap ranking)."""
    while True:
        finite = [c.rms for c in cands if math.isfinite(c.rms)]
        if not finite:
            return
        limit = max(min(finite) * (1 + parsimony), NOISE_FACTOR * (noise or 0.0))
        # a candidate that a simpler one within the noise acceptance outranks cannot be
        # selected whatever its exact rms (the limit never falls below that acceptance)
        floor_dof = min((c.dof for c in cands if c.exact and noise is not None and c.rms <= NOISE_FACTOR * noise),
                        default=math.inf)
        todo = [c for c in cands if not c.exact and c.rms <= FINALIST_FACTOR * limit and c.dof <= floor_dof]
        if not todo:
            return
        for c in todo:
            c.rms = rms_of(c.residual)
            c.exact = True


def _circle_across(x: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A point on the axis, the axis and the radius of the algebraic (Kasa) circle fit to
    ``x`` projected on the plane perpendicular to ``axis``."""
    frame = orthonormal_frame(axis)
    uv = x @ frame[:, :2]
    a = np.column_stack([2 * uv, np.ones(len(uv))])
    sol, *_ = np.linalg.lstsq(a, np.sum(uv * uv, axis=1), rcond=None)
    r2 = float(sol[2] + sol[:2] @ sol[:2])
    if not r2 > 0:
        raise FitError("no circle fits the points across the cylinder axis")
    return frame[:, :2] @ sol[:2], frame[:, 2], math.sqrt(r2)


def _sphere_candidate(c1: np.ndarray, r1: float) -> Candidate:
    return Candidate("sphere", _from_center(np.eye(3), c1, r1 * r1),
                     lambda p: refine.sphere_residual(p, c1, r1), (c1, r1))


def _cylinder_candidate(p1: np.ndarray, ax1: np.ndarray, r1: float) -> Candidate:
    return Candidate("cylinder", _from_center(np.eye(3) - np.outer(ax1, ax1), p1, r1 * r1),
                     lambda p: refine.cylinder_residual(p, p1, ax1, r1), (p1, ax1, r1))


def _cone_candidate(a1: np.ndarray, ax1: np.ndarray, h1: float) -> Candidate:
    dm = math.cos(h1) ** 2 * np.eye(3) - np.outer(ax1, ax1)
    return Candidate("cone", _from_center(dm, a1, 0.0), lambda p: refine.cone_residual(p, a1, ax1, h1),
                     (a1, ax1, h1))


def refit_candidate(c: Candidate, x: np.ndarray, method: str = "auto") -> Candidate:
    """The family of ``c`` refitted to the points ``x``, warm-started from ``c``'s own
    parameters (the selection ran on a subsample; this uses all inliers). Falls back to
    the cold fit of that family, and to ``c`` itself when that fails."""
    try:
        f = c.family
        if f == "sphere":
            return _sphere_candidate(*refine.refine_sphere(x, *c.params))
        if f == "cylinder":
            return _cylinder_candidate(*refine.refine_cylinder(x, *c.params))
        if f == "cone":
            a1, ax1, h1 = refine.refine_cone(x, *c.params)
            if 0 < h1 < math.pi / 2:
                return _cone_candidate(a1, ax1, h1)
            return c
        if f == "ellipsoid":
            c1, rot1, radii1 = refine.refine_ellipsoid(x, *c.params)
            return Candidate("ellipsoid", _from_center(rot1 @ np.diag(radii1**-2.0) @ rot1.T, c1, 1.0),
                             lambda p: refine.ellipsoid_residual(p, c1, rot1, radii1), (c1, rot1, radii1))
        if f == "coincident":
            n, o = plane_tls(x)
            return Candidate(f, _plane_pair(n, o, n, o), lambda p: p @ n - o, (n, o))
        if f == "central":
            q = refine.refine_quadric(x, c.coefficients)
            return Candidate(f, q, _quadric_residual(q))
        cols = {"conic_cylinder": _COLS_CYL, "paraboloid": _COLS_PARABOLOID, "parabolic": _COLS_PARABOLIC}
        if f in cols:
            mom = Moments(x)
            d, q = _varpro_direction(mom, c.params[0], lambda d: _in_frame(mom, d, cols[f]), max_nfev=20)
            return Candidate(f, q, _quadric_residual(q), (d,))
        refit, _ = family_candidates(x, method, (f,))
        refit = [r for r in refit if r.family == f]
        return refit[0] if refit else c
    except FitError:
        return c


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

    res = least_squares(lambda a: mom.sampson(inner(a)), a0, method="lm", max_nfev=80)
    a = res.x if np.all(np.isfinite(res.x)) else a0
    return inner(a), a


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

    def jac(p):
        tj = [refine.direction_jacobian(frames[i], p[3 * i:3 * i + 2]) for i in range(2)]
        return _planes_jacobian(x, unpack(p), tj, [((0, 1), 2), ((3, 4), 5)])

    res = least_squares(lambda p: _planes_residual(unpack(p))(x), np.zeros(6), jac=jac, method="lm", max_nfev=60)
    pl = unpack(res.x if np.all(np.isfinite(res.x)) else np.zeros(6))
    if abs(pl[0][0] @ pl[1][0]) > 1 - 1e-9:
        return None
    return Candidate("intersecting", _plane_pair(pl[0][0], pl[0][1], pl[1][0], pl[1][1]), _planes_residual(pl),
                     tuple(pl))


def _parallel(x, n0, mom, hopeless: Callable | None = None) -> Candidate | None:
    """Two parallel planes: the normal searched, ``c t^2 + 2 w t + d = 0`` along it linear,
    the two planes then refined by orthogonal least squares unless ``hopeless(residual)`` of
    the starting pair says it cannot come near the finalists."""
    def inner(n):
        return _in_frame(mom, n, _COLS_PARALLEL)

    if hopeless is not None:
        q0 = inner(n0)
        if hopeless(lambda p: mom.sampson(q0)):
            return None  # the pair along the general fit's normal is far from the finalists
    n, q = _varpro_direction(mom, n0, inner)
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

    def jac(p):
        tj = refine.direction_jacobian(frame, p[:2])
        return _planes_jacobian(x, unpack(p), [tj, tj], [((0, 1), 2), ((0, 1), 3)])

    if hopeless is not None and hopeless(_planes_residual(unpack(np.zeros(4)))):
        planes = unpack(np.zeros(4))
    else:
        res = least_squares(lambda p: _planes_residual(unpack(p))(x), np.zeros(4), jac=jac, method="lm",
                            max_nfev=60)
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
    cands, seed = family_candidates(x, method, families, truncate=truncate, noise=noise, parsimony=parsimony)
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
        Screen gross outliers (distance to their neighbours' plane), select, then keep the
        points within 3 standard deviations of the Gaussian core of all orthogonal
        residuals (:func:`~worldmodel.fit.robust.inlier_scale`, a scale that truncation
        does not shrink); the selection is repeated once when that moves over 1 % of the
        points.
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
        refitted, warm-started, on the inliers (at most :data:`REFIT_POINTS` of them, a
        seeded subsample; residuals are reported on all inliers).

    Returns
    -------
    QuadricFit

    Raises
    ------
    FitError
        Fewer than 9 points, collinear points, or points that do not determine a unique
        quadric. Coplanar points give a well-defined degenerate result instead: the plane,
        class ``coincident_planes``.

    Examples
    --------
    500 points of a cylinder of radius 0.3 about the z axis:

    >>> rng = np.random.default_rng(0)
    >>> t, z = rng.uniform(0, 2 * np.pi, 500), rng.uniform(-0.5, 0.5, 500)
    >>> fit = fit_quadric(np.column_stack([0.3 * np.cos(t), 0.3 * np.sin(t), z]))
    >>> fit.quadric_class, type(fit.primitive).__name__, round(fit.primitive.radius, 4)
    ('real_elliptic_cylinder', 'Cylinder', 0.3)
    """
    p = check_points(points, 9, "quadric")
    if method not in ALGEBRAIC_METHODS:
        raise ValueError(f"unknown quadric method {method!r} (choose from {', '.join(ALGEBRAIC_METHODS)})")
    if families is not None:
        unknown = set(families) - set(FAMILIES)
        if unknown:
            raise ValueError(f"unknown quadric families {sorted(unknown)} (known: {', '.join(FAMILIES)})")
    center, scale = point_scale(p)
    sv = check_spread(p, "quadric", need=2)
    x = (p - center) / scale
    size = extent_size(p)
    floor = 1e-7 * size / scale
    if is_flat(sv, p):
        # Coplanar within the degeneracy tolerance: the quadric (n . x - o)^2 = 0, the paper's "coincident planes".
        families, select = ("coincident",), True
    inl = np.ones(len(p), bool)
    if not select:
        q, seed_method = _general(x, method)
        qclass = classify_quadric(q, tol if tol is not None else 1e-8)
        chosen = Candidate("central", q, _quadric_residual(q))
        cands = [chosen]
    else:
        # Select on a seeded subsample (model choice needs several hundred points, not all),
        # then refit the chosen family on the inliers, warm-started from the selection.
        rng = np.random.default_rng(seed)
        sub = np.arange(len(p))
        if len(p) > max_points:
            sub = np.sort(rng.choice(len(p), max_points, replace=False))
        xs = x[sub]
        ins = np.ones(len(sub), bool)
        if robust and len(sub) >= 20:
            _, _, own = robust_local(xs)
            ins = _robust.screen_outliers(xs, own, size / scale)
            if ins.sum() < 9:
                ins = np.ones(len(sub), bool)
        chosen, cands, seed_method = _run(xs[ins], method, families, parsimony, floor, robust)
        tiny = 1e-6 * size / scale
        if robust:
            # Inliers at 3 standard deviations of the Gaussian core of ALL residuals of the
            # current fit (a scale that truncation does not shrink); select again only when
            # that moves more than 1 % of the points (screening missed outliers).
            new = np.abs(r := chosen.residual(xs)) <= max(3.0 * _robust.inlier_scale(r), tiny)
            if new.sum() >= 9 and np.sum(new != ins) > 0.01 * len(ins):
                ins = new
                chosen, cands, seed_method = _run(xs[ins], method, families, parsimony, floor, robust)
        if len(sub) == len(p) and not robust:
            inl = ins
            if chosen.family == "ellipsoid":
                chosen = refit_candidate(chosen, x, method)
        else:
            if robust:
                r = chosen.residual(x)
                inl = np.abs(r) <= max(3.0 * _robust.inlier_scale(r), tiny)
                if inl.sum() < 9:
                    inl = np.ones(len(p), bool)
            fit_idx = np.flatnonzero(inl)
            if len(fit_idx) > REFIT_POINTS:
                fit_idx = np.sort(rng.choice(fit_idx, REFIT_POINTS, replace=False))
            if len(fit_idx) != len(sub) or not np.array_equal(sub[ins], fit_idx):
                chosen = refit_candidate(chosen, x[fit_idx], method)
                if robust:
                    r = chosen.residual(x)
                    new = np.abs(r) <= max(3.0 * _robust.inlier_scale(r), tiny)
                    if new.sum() >= 9:
                        inl = new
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
