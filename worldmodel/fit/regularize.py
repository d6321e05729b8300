"""As-built regularity after fitting: plane normals and cylinder/torus axes snapped to the
relations the world has (parallel, orthogonal, coplanar), then refitted.

Independently fitted walls, floors and pipes come out a fraction of a degree off each
other, which shows as slivers and gaps where they meet. :func:`regularize` (CGAL's
Shape_regularization does the plane half of this; here axes join the same frame):

1. **Uncertainty**: each fit's direction covariance (:func:`direction_covariance`, the
   Gauss-Newton covariance of its orthogonal-distance fit, or a delete-a-patch jackknife
   where larger: a long narrow post face is uncertain across its short side, a pipe axis
   along its length barely at all, a depth camera's face by its correlated error).
2. **Directions** (plane normals, cylinder and torus axes, up to sign) are clustered, most
   certain first: a direction joins the cluster whose information-weighted mean it is
   nearest to, if within the pair's tolerance: ``CONFIDENCE`` (3) standard deviations of
   their angle, the variance being both covariances along the discrepancy, and at least
   ``min_angle`` (as-built regularity), at most ``max_angle``.
3. **Frame**: the plane cluster that, with the clusters orthogonal to it, holds the most
   inliers (the floor with its walls, in a room) is the first axis; clusters orthogonal to
   it within their pair tolerance are made exactly orthogonal; the heaviest pair of those
   orthogonal to each other are the second and third axes, and the frame's rotation is
   fitted to all three axes' mean directions in their covariances; the remaining
   orthogonal clusters pair up the same way (a box turned on the floor). Clusters left
   outside the frame (a box standing a degree or two off square to the table, beyond the
   frame's tolerance) whose faces adjoin and are orthogonal to each other within their pair
   tolerance are made exactly orthogonal to each other (``"local-pair"``).
4. **Snap and refit**: every member takes its cluster's direction; a plane refits its offset
   (the mean of its inliers along the normal), planes of one direction whose offsets agree
   within 3 rms share one (coplanar); a cylinder refits its axis position and radius with
   the axis held (circle fit in the normal plane); a torus its centre and radii (Gauss-Newton), then
   an elbow moves onto its pipes: its centre into the plane of their axes and, between two
   pipes, onto their bisector at the bend radius from both (bend radius refitted).
5. **Guard**: a primitive whose rms (over its own inliers) would grow by more than
   ``max_rms_growth`` (default 10 %) leaves its relation and everything is solved again
   without it: first it stands alone (it may still join the frame as an axis of its own),
   and if refused again it keeps its own fit. ``guard="noise"`` also accepts a snap whose
   residuals the scan's range noise explains (:func:`noise_consistent`, a chi-square test:
   a fit of a few points overfits its noise by more than 10 %); under it the directions'
   covariances take the scan's noise variance as the floor of their residual variance (a
   small face's own residuals underrate its noise, and its tolerance with them).
6. **Coaxial**: parallel cylinders that are one pipe (radii and axis lines within
   ``CONFIDENCE`` standard deviations of their circle fits, bounded by
   :data:`MIN_COAXIAL`/:data:`MAX_COAXIAL` of the radius) share one exact axis line and
   radius, under the same guard.
7. **Corner gaps**: plane outlines are closed onto the intersection lines of the edges they
   end at, where both planes' points support the line (:func:`edge_gaps`,
   :func:`close_corners`).

Each primitive's relation, its standard error and tolerance, how far it moved, its coaxial
partners and its edges' gaps are reported (:class:`Snap`). Boxes assembled afterwards from
the snapped faces are held to the rms guard by :func:`guard_boxes`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..primitives import Cylinder, Plane, Primitive, Torus, orthonormal_frame

__all__ = ["Edge", "Snap", "close_corners", "direction_covariance", "edge_gaps", "expected_rms", "guard_boxes",
           "noise_consistent", "regularize"]

#: Largest angle (degrees) a direction is moved to join a relation, however uncertain its fit:
#: beyond this two directions are not "nearly" parallel or orthogonal.
MAX_ANGLE = 10.0
#: Smallest tolerance (degrees): as-built surfaces are regular to about this, beyond the noise
#: (and a fit's systematic error, e.g. from range noise along oblique rays, is below it).
MIN_ANGLE = 1.0
#: A pair's tolerance is this many standard deviations of its angle (from both fits' covariances).
CONFIDENCE = 3.0
#: A snap may grow a primitive's rms by at most this fraction.
MAX_RMS_GROWTH = 0.10
#: Bounds of the coaxial tolerance (the distance of two parallel axis lines, and the radii's
#: difference), as fractions of the pipe's radius: as-built runs of one pipe are straight to
#: about 2 % of its radius beyond the fits' noise (the lower bound), and two lines further
#: apart than a quarter radius are not "nearly" one pipe however uncertain the fits.
MIN_COAXIAL, MAX_COAXIAL = 0.02, 0.25


@dataclass(frozen=True)
class Snap:
    """What regularisation did to one primitive.

    Attributes
    ----------
    id : int
    relation : str
        ``"frame-1"``/``"frame-2"``/``"frame-3"`` (an axis of the common frame), ``"orthogonal"``
        (orthogonal to the first axis), ``"orthogonal-pair"`` (orthogonal to the first axis and
        to an ``"orthogonal"`` one), ``"parallel"`` (a direction shared with others),
        ``"coplanar"`` may be appended for planes sharing one offset, ``"elbow"`` for a torus
    moved onto its pipes (into their axes' plane, tangent to both); ``"none"``.
        ``"coaxial"`` for a cylinder sharing one exact axis line and radius with others (one
        pipe seen as several runs), ``"local-pair"`` (two directions outside the frame made
        exactly orthogonal to each other: a box standing off square to its support),
        ``"none"``.
    moved_deg : float
        Angle the direction turned.
    moved_m : float
        Largest displacement of the primitive's points' foot (plane offset change, cylinder
        axis shift).
    rms_before, rms_after : float, metres
    kept : bool
        False where the guard rejected the snap (the primitive is unchanged).
    sigma_deg : float
        The fit's angular standard error (largest, of its direction's covariance).
    tolerance_deg : float
        The tolerance of the relation it joined (0 for the first member of a cluster that
        joined no frame): ``CONFIDENCE`` standard deviations of the pair's angle, within
        ``[min_angle, max_angle]``.
    coaxial : tuple of int
        The ids of the other cylinders sharing its axis line (``"coaxial"``).
    edges : tuple of (int, float, float or None)
        For a plane, per edge that ends it (:func:`edge_gaps`): the other plane's id and
        the outline's gap from the intersection line before and after closing (metres;
        positive short of the line, negative past it).
    """

    id: int
    relation: str
    moved_deg: float
    moved_m: float
    rms_before: float
    rms_after: float
    kept: bool
    sigma_deg: float = 0.0
    tolerance_deg: float = 0.0
    coaxial: tuple[int, ...] = ()
    edges: tuple[tuple[int, float, float | None], ...] = ()


@dataclass(frozen=True)
class _Item:
    """A primitive with a direction: its index, direction, weight, direction covariance,
    inlier points, whether a plane, and the tolerance it joined its cluster at."""

    index: int
    dir: np.ndarray
    weight: int
    cov: np.ndarray
    pts: np.ndarray
    plane: bool
    join_tol: float = 0.0


@dataclass
class _Cluster:
    """Parallel directions (members index the items); mutable while the frame is built."""

    members: list[int]
    dir: np.ndarray
    cov: np.ndarray
    weight: int
    planes: int
    relation: str = "none"
    frame_tol: float = 0.0


def _mean_direction(members: list[_Item], m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The members' information-weighted mean direction (up to sign) and its covariance.

    Gauss-Newton on the tangent plane of the current mean ``m``: each member's direction is
    an observation of the mean with its own covariance, so a well-determined floor or pipe
    axis outweighs a small noisy face (which then moves most and the guard judges it).
    """
    for _ in range(3):
        e = orthonormal_frame(m)[:, :2]
        info = np.zeros((2, 2))
        rhs = np.zeros(2)
        for it in members:
            d = it.dir if it.dir @ m >= 0 else -it.dir
            c2 = e.T @ it.cov @ e + 1e-30 * np.eye(2)
            w = np.linalg.inv(c2)
            info += w
            rhs += w @ (e.T @ d)
        x = np.linalg.solve(info, rhs)
        m = m + e @ x
        m = m / np.linalg.norm(m)
    e = orthonormal_frame(m)[:, :2]
    return m, e @ np.linalg.inv(info) @ e.T


def _direction(p: Primitive) -> np.ndarray | None:
    if isinstance(p, Plane):
        return p.normal
    if isinstance(p, (Cylinder, Torus)):
        return p.axis
    return None


def _tilted(a: np.ndarray, e: np.ndarray, u: np.ndarray) -> np.ndarray:
    v = a + e @ u
    return v / np.linalg.norm(v)


def _residuals(p: Primitive, pts: np.ndarray):
    """``(r, k, e)``: the primitive's signed orthogonal residuals as a function of ``k`` local
    parameters (the first two tilt the direction along the columns of ``e``), zero = the fit."""
    f = orthonormal_frame(_direction(p))
    e, a = f[:, :2], f[:, 2]
    if isinstance(p, Cylinder):
        def r(t: np.ndarray) -> np.ndarray:
            n = _tilted(a, e, t[:2])
            d = pts - (p.center + e @ t[2:4])
            return np.linalg.norm(d - np.outer(d @ n, n), axis=1) - (p.radius + t[4])
        return r, 5, e

    def r(t: np.ndarray) -> np.ndarray:  # torus
        n = _tilted(a, e, t[:2])
        d = pts - (p.center + t[2:5])
        h = d @ n
        rho = np.linalg.norm(d - np.outer(h, n), axis=1)
        return np.hypot(rho - (p.major_radius + t[5]), h) - (p.minor_radius + t[6])
    return r, 7, e


def _ranks(x: np.ndarray) -> np.ndarray:
    """``np.argsort(np.argsort(x))`` with one sort: the inverse of a permutation is its
    argsort, so scattering the positions through the order gives the same ranks."""
    order = np.argsort(x)
    ranks = np.empty(len(x), dtype=np.int64)
    ranks[order] = np.arange(len(x))
    return ranks


def _block_jackknife(pts: np.ndarray, jac: np.ndarray, r: np.ndarray, jtj: np.ndarray,
                     blocks: int = 4) -> np.ndarray | None:
    """Delete-a-block jackknife (2 x 2) of the two tilt parameters, linearised at the fit.

    The points are cut into ``blocks`` x ``blocks`` patches of equal count along their two
    principal directions; leaving patch ``b`` out moves the Gauss-Newton estimate by
    ``(J^T J - J_b^T J_b)^-1 J_b^T r_b``. With independent noise this agrees with the
    analytic covariance; where the error is correlated over patches (depth-camera bias,
    quantisation bands, a bulging box face) it is larger, and the tolerance follows.
    ``None`` when there are too few points per patch.
    """
    n, k = jac.shape
    m = blocks * blocks
    if n < m * (k + 3):
        return None
    c = pts - pts.mean(axis=0)
    ax = np.linalg.eigh(c.T @ c)[1][:, ::-1]
    u, v = c @ ax[:, 0], c @ ax[:, 1]
    iu = np.minimum((_ranks(u) * blocks) // n, blocks - 1)
    label = np.empty(n, dtype=np.int64)
    for a in range(blocks):  # equal-count bins along the second direction within each first bin
        sel = np.flatnonzero(iu == a)
        label[sel] = a * blocks + np.minimum((_ranks(v[sel]) * blocks) // max(len(sel), 1), blocks - 1)
    deltas = []
    for b in range(m):
        s = label == b
        jb = jac[s]
        try:
            deltas.append(np.linalg.solve(jtj - jb.T @ jb, jb.T @ r[s])[:2])
        except np.linalg.LinAlgError:
            return None
    d = np.array(deltas)
    d -= d.mean(axis=0)
    return (m - 1) / m * (d.T @ d)


def direction_covariance(p: Primitive, pts: np.ndarray, *, max_angle: float = MAX_ANGLE,
                         noise_var: float | None = None) -> np.ndarray:
    """Covariance (radians squared, 3 x 3, in the plane orthogonal to the direction) of a
    fitted plane normal or cylinder/torus axis.

    The Gauss-Newton covariance of the orthogonal-distance fit, ``s^2 (J^T J)^-1`` restricted to
    the direction's two tilt parameters, with ``J`` the Jacobian of the point residuals with
    respect to all of the primitive's parameters (position and radii too, so their correlation
    with the direction counts) and ``s^2`` the residual variance (sum of squares over n - k).
    A plane's normal is closed form: ``s^2 (Q^T Q)^-1`` with ``Q`` the centred points in the
    plane's own coordinates, so a long narrow face is uncertain across its short side. An
    undetermined direction (too few points, a degenerate spread) gets ``max_angle`` squared.
    ``noise_var`` (metres squared), where given, is a floor for ``s^2``: the scan's noise
    variance along the surface's normals (:func:`expected_rms` squared, before its degrees of
    freedom), since a fit of a few dozen points overfits its noise (its own ``s^2`` can be a
    tenth of the noise's on a 9-point face) and would claim a direction it does not know.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(-1, 1, 400), rng.uniform(-0.05, 0.05, 400), rng.normal(0, 0.002, 400)])
    >>> c = direction_covariance(Plane(id=0, normal=[0, 0, 1.0], offset=0.0, rms=0.002), pts)
    >>> s = np.degrees(np.sqrt(np.abs(np.diag(c))))  # tilting toward x (the 2 m side), toward y (10 cm)
    >>> bool(s[0] < 0.02 < s[1] < 0.3), bool(abs(c[2, 2]) < 1e-15)
    (True, True)
    """
    d0 = _direction(p)
    big = math.radians(max_angle) ** 2 * (np.eye(3) - np.outer(d0, d0))
    k = 3 if isinstance(p, Plane) else 5 if isinstance(p, Cylinder) else 7
    if len(pts) <= k:
        return big
    if isinstance(p, Plane):
        e = orthonormal_frame(d0)[:, :2]
        r = pts @ d0 - p.offset
        jac = np.column_stack([(pts - pts.mean(axis=0)) @ e, -np.ones(len(pts))])
    else:
        fn, k, e = _residuals(p, pts)
        scale = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))) or 1.0
        t0 = np.zeros(k)
        r = fn(t0)
        jac = np.empty((len(pts), k))
        for j in range(k):  # central differences: tilts in radians, the rest in metres
            h = 1e-6 if j < 2 else 1e-6 * scale
            tp, tm = t0.copy(), t0.copy()
            tp[j] += h
            tm[j] -= h
            jac[:, j] = (fn(tp) - fn(tm)) / (2 * h)
    jtj = jac.T @ jac
    w = np.linalg.eigvalsh(jtj)
    if not np.all(np.isfinite(w)) or w[0] <= 1e-12 * max(w[-1], 1e-300):
        return big
    s2 = float(r @ r) / (len(pts) - k)
    if noise_var is not None:
        s2 = max(s2, float(noise_var))
    c2 = s2 * np.linalg.inv(jtj)[:2, :2]
    jk = _block_jackknife(pts, jac, r, jtj)
    if jk is not None and np.linalg.eigvalsh(jk)[-1] > np.linalg.eigvalsh(c2)[-1]:
        c2 = jk  # correlated error (a depth camera's bias over patches) beyond the noise
    c = e @ c2 @ e.T
    return big if np.linalg.eigvalsh(c)[-1] > math.radians(max_angle) ** 2 else c


def _sd(c: np.ndarray, u: np.ndarray) -> float:
    """Standard deviation (radians) of a direction with covariance ``c`` along unit ``u``."""
    return math.sqrt(max(float(u @ c @ u), 0.0))


def _unit_or_none(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-15 else None


def _circle_fit(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Kasa circle fit then Gauss-Newton on the geometric distance (2-D points)."""
    a = np.column_stack([2 * q, np.ones(len(q))])
    sol, *_ = np.linalg.lstsq(a, np.sum(q * q, axis=1), rcond=None)
    c = sol[:2]
    r = math.sqrt(max(sol[2] + c @ c, 1e-24))
    for _ in range(10):
        d = q - c
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        res = rho - r
        jac = np.column_stack([-d / rho[:, None], -np.ones(len(q))])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c, r = c + step[:2], r + step[2]
        if np.linalg.norm(step) < 1e-12 * max(r, 1e-12):
            break
    return c, abs(float(r))


def _refit(p: Primitive, d: np.ndarray, pts: np.ndarray) -> tuple[Primitive, float]:
    """The primitive with direction ``d`` (sign kept), refitted; and its largest move (m)."""
    from .shapes import cylinder_extent

    old = _direction(p)
    d = d if d @ old >= 0 else -d
    if isinstance(p, Plane):
        off = float(np.mean(pts @ d)) if len(pts) else float(p.offset)
        poly = p.polygon - np.outer(p.polygon @ d - off, d) if len(p.polygon) else p.polygon
        r = pts @ d - off
        moved = float(np.max(np.abs((pts @ old - p.offset) - r))) if len(pts) else 0.0
        return replace(p, normal=d, offset=off, polygon=poly, rms=float(np.sqrt(np.mean(r * r))),
                       max_residual=float(np.abs(r).max())), moved
    if isinstance(p, Cylinder):
        f = orthonormal_frame(d)
        q = (pts - p.center) @ f[:, :2]
        c2, rad = _circle_fit(q)
        point = p.center + f[:, :2] @ c2
        mid, height = cylinder_extent(pts, point, d)
        dd = pts - mid
        r = np.linalg.norm(dd - np.outer(dd @ d, d), axis=1) - rad
        return replace(p, axis=d, center=mid, radius=rad, height=height, rms=float(np.sqrt(np.mean(r * r))),
                       max_residual=float(np.abs(r).max())), float(np.linalg.norm(c2))
    if isinstance(p, Torus):
        ref = None
        if p.ref is not None:
            ref = p.ref - (p.ref @ d) * d
            ref = ref / np.linalg.norm(ref)
        # Gauss-Newton on the centre and both radii with the axis held
        x = np.concatenate([p.center, [p.major_radius, p.minor_radius]])

        def res(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            dd = pts - x[:3]
            h = dd @ d
            radial = dd - np.outer(h, d)
            rho = np.maximum(np.linalg.norm(radial, axis=1), 1e-300)
            q = np.maximum(np.hypot(rho - x[3], h), 1e-300)
            g = (rho - x[3]) / q  # d q / d rho
            jc = -(g[:, None] * radial / rho[:, None] + (h / q)[:, None] * d)
            return q - x[4], np.column_stack([jc, -g, -np.ones(len(pts))])

        for _ in range(20):
            r, jac = res(x)
            step = np.linalg.lstsq(jac, -r, rcond=None)[0]
            x = x + step
            if np.linalg.norm(step) < 1e-12 * max(x[3], 1e-12):
                break
        cand = p
        if 0 < x[4] < x[3]:
            cand = replace(p, center=x[:3], major_radius=float(x[3]), minor_radius=float(x[4]))
        t = replace(cand, axis=d, ref=ref)
        r = t.signed_distance(pts)
        return (replace(t, rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max())),
                float(np.linalg.norm(t.center - p.center)))
    return p, 0.0


def _frame_rotation(first: _Cluster, second: _Cluster | None, third: _Cluster | None) -> np.ndarray:
    """The rotation (columns: the frame's axes) nearest, in each cluster's own covariance, to
    the first, second and third axes' mean directions (up to sign).

    Start from ``first`` and ``second`` made orthogonal (Gram-Schmidt), then Gauss-Newton
    on a small rotation ``exp([w]x)``: the residual of each axis is its observed direction's
    tangent components, weighted by the inverse of its cluster's covariance, so the frame
    does not favour the first axis over better-determined others.
    """
    a = first.dir
    if second is None:
        return np.column_stack([a, orthonormal_frame(a)[:, :2]])
    b = second.dir - (second.dir @ a) * a
    b = b / np.linalg.norm(b)
    rot = np.column_stack([a, b, np.cross(a, b)])
    obs = [(0, first), (1, second)] + ([(2, third)] if third is not None else [])
    for _ in range(5):
        h = np.zeros((3, 3))
        g = np.zeros(3)
        for col, c in obs:
            x = rot[:, col]
            d = c.dir if c.dir @ x >= 0 else -c.dir
            e = orthonormal_frame(x)[:, :2]
            w = np.linalg.inv(e.T @ c.cov @ e + 1e-30 * np.eye(2))
            # d(R x)/dw = -[x]_x, projected on the tangent plane of x
            jx = -e.T @ np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
            r = e.T @ (d - x)
            h += jx.T @ w @ jx
            g += jx.T @ w @ r
        step = np.linalg.lstsq(h, g, rcond=None)[0]
        from scipy.spatial.transform import Rotation

        rot = Rotation.from_rotvec(step).as_matrix() @ rot
        if np.linalg.norm(step) < 1e-12:
            break
    return rot


#: Two point sets *adjoin* where they come within this fraction of the smaller one's rms
#: radius (about its centroid) of each other: two faces of one box meet along an edge.
ADJOIN_FRACTION = 0.25


def _adjoin(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two primitives' points come near each other (:data:`ADJOIN_FRACTION`)."""
    from scipy.spatial import cKDTree

    if not len(a) or not len(b):
        return False
    radius = min(float(np.sqrt(np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1)))) for q in (a, b))
    small, big = (a, b) if len(a) <= len(b) else (b, a)
    d, _ = cKDTree(big, balanced_tree=False, compact_nodes=False).query(  # distances only
        small, k=1, distance_upper_bound=ADJOIN_FRACTION * radius)
    return bool(np.any(np.isfinite(d)))


def _local_pairs(free: list[_Cluster], orthogonal_tol, adjoin) -> None:
    """Pair clusters outside the frame that are orthogonal to each other (within the pair's
    tolerance, ``orthogonal_tol(c, e) -> (angle from orthogonal, tolerance)``) and whose
    members adjoin (``adjoin(c, e)``: faces of one box, not two unrelated objects), the heaviest
    first and each with its nearest partner in units of the tolerance, and turn each pair to
    exactly orthogonal in the plane of their two directions: each turns by the share of the
    discrepancy its own variance along that plane bears (information weighting, as the
    frame's rotation), so a well-determined face barely moves. Relation ``"local-pair"``."""
    done: set[int] = set()
    for c in sorted(free, key=lambda c: -c.weight):
        if id(c) in done:
            continue
        best, best_z, best_t = None, math.inf, 0.0
        for e in free:
            if e is c or id(e) in done:
                continue
            ang, t = orthogonal_tol(c, e)
            if ang <= t and ang / t < best_z and adjoin(c, e):
                best, best_z, best_t = e, ang / t, t
        if best is None:
            continue
        e = best
        done.update((id(c), id(e)))
        d1 = c.dir
        d2 = e.dir if e.dir @ d1 >= 0 else -e.dir
        u1, u2 = _unit_or_none(d2 - (d2 @ d1) * d1), _unit_or_none(d1 - (d1 @ d2) * d2)
        if u1 is None or u2 is None:  # parallel, not a pair (cannot be within tolerance)
            continue
        v1, v2 = _sd(c.cov, u1) ** 2, _sd(e.cov, u2) ** 2
        delta = math.asin(min(1.0, float(d1 @ d2)))  # how far from orthogonal (towards each other)
        share = v1 / (v1 + v2) if v1 + v2 > 0 else 0.5
        # rotate d1 away from d2 by share * delta and d2 away from d1 by the rest, in their plane
        n1 = math.cos(share * delta) * d1 - math.sin(share * delta) * u1
        n2 = math.cos((1 - share) * delta) * d2 - math.sin((1 - share) * delta) * u2
        n2 = n2 - (n2 @ n1) * n1  # exact to round-off
        c.dir, e.dir = n1, n2 / np.linalg.norm(n2)
        c.relation = e.relation = "local-pair"
        c.frame_tol = e.frame_tol = best_t  # the tolerance the pair joined at


def regularize(primitives: list[Primitive], points: np.ndarray, ids: np.ndarray, *,
               max_angle: float = MAX_ANGLE, min_angle: float = MIN_ANGLE, confidence: float = CONFIDENCE,
               max_rms_growth: float = MAX_RMS_GROWTH, close_gaps: bool = True, guard: str = "rms",
               viewpoint: np.ndarray | None = None) -> tuple[list[Primitive], list[Snap]]:
    """Snap plane normals and cylinder/torus axes to a common frame and refit.

    Parameters
    ----------
    primitives : list of Primitive
    points : (N, 3) float64
        The scan's finite points.
    ids : (N,) int64
        Per point, the id of the primitive it is an inlier of (-1 none).
    max_angle, min_angle : float, degrees
        Tolerance bounds of a relation (see the module notes).
    confidence : float
        A pair's tolerance in standard deviations of its angle.
    max_rms_growth : float
        Largest accepted relative growth of a primitive's rms.
    close_gaps : bool
        Move plane outlines onto the intersection lines of the edges they meet along
        (:func:`close_corners`), reported per plane in :attr:`Snap.edges`.
    guard : {"rms", "noise"}
        ``"rms"``: a snap may grow a primitive's rms by ``max_rms_growth`` at most.
        ``"noise"``: or else, if its snapped residuals are what the scan's noise gives
        (:func:`noise_consistent`: a chi-square test against the range noise estimated from
        the large planes): a fit of a few dozen points overfits its noise by more than 10 %,
        so the rms guard refuses even its true direction. The rms of such a primitive may
        then grow by more than ``max_rms_growth``.
    viewpoint : (3,) float64, optional
        The sensor position, for the noise model's incidence angles (``guard="noise"``);
        without it the noise is taken as isotropic.

    Returns
    -------
    (primitives, snaps)
        The regularised primitives (same order and ids) and one :class:`Snap` per primitive
        with a direction.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> a = np.column_stack([rng.uniform(0, 1, (200, 2)), 0.01 * np.sin(np.arange(200))])  # ~z = 0
    >>> b = np.column_stack([0.01 * np.cos(np.arange(200)), rng.uniform(0, 1, (200, 2))])  # ~x = 0
    >>> tilt = np.array([0.01, 0.0, 1.0]) / np.linalg.norm([0.01, 0.0, 1.0])
    >>> prims = [Plane(id=0, normal=tilt, offset=0.0, inliers=200, rms=0.007),
    ...          Plane(id=1, normal=[1.0, 0, 0], offset=0.0, inliers=200, rms=0.007)]
    >>> out, snaps = regularize(prims, np.vstack([a, b]), np.repeat([0, 1], 200))
    >>> round(abs(float(out[0].normal @ out[1].normal)), 12)
    0.0
    """
    ids = np.asarray(ids)
    if guard not in ("rms", "noise"):
        raise ValueError(f"guard must be 'rms' or 'noise', got {guard!r}")
    own = []
    for k, p in enumerate(primitives):
        d = _direction(p)
        if d is None or p.source != "fit":
            continue
        pts = points[ids == p.id]
        if p.max_residual is not None and p.max_residual > 0 and len(pts):
            # the fit's own inliers (a robust fit leaves its segment's outliers out of its
            # rms): the guard compares rms over the same points before and after
            pts = pts[p.distance(pts) <= p.max_residual * (1 + 1e-9) + 1e-12]
        if len(pts) < 3:
            continue
        own.append((k, p, d, pts))
    if not own:
        return list(primitives), []
    noise = _NoiseModel.estimate([(p, pts) for _, p, _, pts in own], viewpoint) if guard == "noise" else None
    items = []
    for k, p, d, pts in own:
        # under the noise guard a small face's direction is as uncertain as the scan's noise
        # makes it, not as its own (overfitted) residuals claim: its tolerance widens to match
        var = None if noise is None else noise.variance(p, pts)
        items.append(_Item(k, d, max(p.inliers, 1),
                           direction_covariance(p, pts, max_angle=max_angle, noise_var=var), pts,
                           isinstance(p, Plane)))

    def accept(old: Primitive, new: Primitive, pts: np.ndarray) -> bool:
        """The guard: rms growth within the bound, or (``guard="noise"``) residuals
        consistent with the scan's noise."""
        if new.rms <= (1 + max_rms_growth) * old.rms + 1e-12:
            return True
        return noise is not None and noise.consistent(new, pts)

    lo, hi = math.radians(min_angle), math.radians(max_angle)

    def tol(var: float) -> float:
        """The pair's tolerance (radians) from its angular variance along the discrepancy."""
        return min(hi, max(lo, confidence * math.sqrt(var)))

    def parallel_tol(d: np.ndarray, cd: np.ndarray, m: np.ndarray, cm: np.ndarray) -> tuple[float, float]:
        """(angle, tolerance) between directions ``d`` and ``m`` (up to sign)."""
        d = d if d @ m >= 0 else -d
        u = _unit_or_none(d - m - ((d - m) @ m) * m)
        if u is None:
            return 0.0, lo
        ang = math.acos(min(1.0, float(d @ m)))
        return ang, tol(_sd(cd, u) ** 2 + _sd(cm, u) ** 2)

    def orthogonal_tol(c: _Cluster, a: _Cluster) -> tuple[float, float]:
        """(angle from orthogonal, tolerance) between two clusters' directions."""
        uc = _unit_or_none(a.dir - (a.dir @ c.dir) * c.dir)
        ua = _unit_or_none(c.dir - (c.dir @ a.dir) * a.dir)
        var = (_sd(c.cov, uc) ** 2 if uc is not None else 0.0) + (_sd(a.cov, ua) ** 2 if ua is not None else 0.0)
        return math.asin(min(1.0, abs(float(c.dir @ a.dir)))), tol(var)

    def solve(alone: set[int], fixed: set[int]):
        """One pass: clusters, frame, snaps. Items in ``alone`` form clusters of their own,
        items in ``fixed`` take no part."""
        # 1. clusters of parallel directions, most certain first; a direction joins the cluster it
        # is nearest to in units of the pair's own uncertainty, if within that pair's tolerance
        items = list(every)  # the join tolerances are this solve's own
        order = sorted(range(len(items)), key=lambda i: float(np.trace(items[i].cov)))
        clusters: list[_Cluster] = []
        for i in order:
            if i in fixed:
                continue
            it = items[i]
            best, best_z = None, math.inf
            for c in clusters if i not in alone else []:
                if c.members[0] in alone:
                    continue
                ang, t = parallel_tol(it.dir, it.cov, c.dir, c.cov)
                z = ang / t
                if z <= 1.0 and z < best_z:
                    best, best_z = c, z
            if best is None:
                # the weighted sum normalised, as a mean of one (the same bits as before the
                # covariance weighting: noise-free fits then keep their round-off residuals)
                first_dir = it.weight * it.dir.astype(float)
                clusters.append(_Cluster([i], first_dir / np.linalg.norm(first_dir), it.cov, it.weight,
                                         int(it.plane)))
                items[i] = replace(it, join_tol=0.0)
            else:
                items[i] = replace(it, join_tol=parallel_tol(it.dir, it.cov, best.dir, best.cov)[1])
                best.members.append(i)
                best.weight += it.weight
                best.planes += int(it.plane)
                best.dir, best.cov = _mean_direction([items[j] for j in best.members], best.dir)
        for c in clusters:
            c.relation = "parallel" if len(c.members) > 1 else "none"
        # 2. the frame: a plane cluster, the clusters orthogonal to it, and pairs of those
        # orthogonal to each other; chosen to hold the most inliers (a floor with its walls, not
        # a large ramp on its own), then its rotation refined from all three axes' members
        def is_orthogonal(c: _Cluster, f: _Cluster) -> bool:
            ang, t = orthogonal_tol(c, f)
            return ang <= t

        def pairs_of(a: _Cluster, ortho: list[_Cluster]) -> list[tuple[_Cluster, _Cluster | None, float]]:
            """Orthogonal clusters paired, heaviest first: (axis, its partner or None, tolerance)."""
            out, assigned = [], set()
            for c in sorted(ortho, key=lambda c: -c.weight):
                if id(c) in assigned:
                    continue
                assigned.add(id(c))
                third = _unit_or_none(np.cross(a.dir, c.dir))
                partner, ptol = None, 0.0
                if third is not None:
                    pt = np.eye(3) - np.outer(third, third)
                    ct = pt @ (a.cov + c.cov) @ pt  # the cross product inherits both tilts
                    best = math.inf
                    for e in ortho:
                        if id(e) not in assigned:
                            ang, t = parallel_tol(e.dir, e.cov, third, ct)
                            if ang <= t and ang / t < best:
                                partner, ptol, best = e, t, ang / t
                if partner is not None:
                    assigned.add(id(partner))
                out.append((c, partner, ptol))
            return out

        def frame_support(f: _Cluster) -> tuple[int, int, int]:
            ortho = [c for c in clusters if c is not f and is_orthogonal(c, f)]
            paired = pairs_of(f, ortho)
            best_pair = max((c.weight + (e.weight if e is not None else 0) for c, e, _ in paired), default=0)
            return f.weight + sum(c.weight for c in ortho), best_pair, f.weight

        plane_clusters = [c for c in clusters if c.planes]
        if plane_clusters:
            first = max(plane_clusters, key=frame_support)
            first.relation = "frame-1"
            ortho = [c for c in clusters if c is not first and is_orthogonal(c, first)]
            for c in ortho:
                c.frame_tol = orthogonal_tol(c, first)[1]
                c.relation = "orthogonal"
            paired = pairs_of(first, ortho)
            # the second axis: the pair holding the most inliers
            paired.sort(key=lambda ce: -(ce[0].weight + (ce[1].weight if ce[1] is not None else 0)))
            for rank, (c, e, ptol) in enumerate(paired):
                if rank == 0:
                    c.relation = "frame-2"
                if e is not None:
                    e.relation = "frame-3" if rank == 0 else "orthogonal-pair"
                    e.frame_tol = max(e.frame_tol, ptol)
            second, third = (paired[0][0], paired[0][1]) if paired else (None, None)
            # the first axis's tolerance: that of its relation to the other two (a symmetric test)
            first.frame_tol = max((orthogonal_tol(c, first)[1] for c in (second, third) if c is not None), default=0.0)
            rot = _frame_rotation(first, second, third)
            first.dir = rot[:, 0]
            for c, e, _ in paired:
                if c is second:
                    c.dir = rot[:, 1]
                else:
                    v = c.dir - (c.dir @ first.dir) * first.dir
                    c.dir = v / np.linalg.norm(v)
                if e is not None:
                    t = np.cross(first.dir, c.dir)
                    e.dir = t if e.dir @ t >= 0 else -t
        # 2b. local pairs: clusters the frame left out (a box standing a degree or two off
        # square to its support, beyond the frame's tolerance) that are orthogonal to each
        # other within their pair tolerance are made exactly orthogonal to each other
        _local_pairs([c for c in clusters if c.relation in ("none", "parallel")], orthogonal_tol,
                     lambda c, e: any(_adjoin(items[i].pts, items[j].pts) for i in c.members for j in e.members))
        # 3. snap, refit, guard
        out = list(primitives)
        snaps: dict[int, Snap] = {}
        growth: dict[int, float] = {}
        for c in clusters:
            for i in c.members:
                it = items[i]
                k, d, pts = it.index, it.dir, it.pts
                p = primitives[k]
                new, moved = _refit(p, c.dir, pts)
                turned = math.degrees(math.acos(min(1.0, abs(float(c.dir @ d)))))
                ok = accept(p, new, pts)
                growth[i] = new.rms / max(p.rms, 1e-300)
                out[k] = new if ok else p
                snaps[k] = Snap(p.id, c.relation, turned, moved, p.rms, new.rms if ok else p.rms, bool(ok),
                                sigma_deg=math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(it.cov)[-1]), 0.0))),
                                tolerance_deg=math.degrees(max(it.join_tol, c.frame_tol)))
        return clusters, items, out, snaps, growth

    # a refused snap takes its primitive out of its relation and the rest are solved again
    # (so one face that cannot follow does not drag its cluster's mean): first it stands
    # alone (it may still join the frame), then, if refused again, it keeps its own fit
    every = items
    alone: set[int] = set()
    fixed: dict[int, Snap] = {}
    while True:
        clusters, items, out, snaps, growth = solve(alone, set(fixed))
        refused = [(growth[i], i) for c in clusters for i in c.members if not snaps[items[i].index].kept]
        if not refused:
            break
        _, i = max(refused)
        if i in alone or not any(len(c.members) > 1 and i in c.members for c in clusters):
            fixed[i] = snaps[items[i].index]
        else:
            alone.add(i)
    for i, s in fixed.items():
        snaps[every[i].index] = s
    for c in clusters:
        # coplanar planes: one offset where they agree within 3 rms
        planes = [i for i in c.members if isinstance(out[items[i].index], Plane) and snaps[items[i].index].kept]
        done: set[int] = set()
        for i in planes:
            if i in done:
                continue
            ki = items[i].index
            base = out[ki]
            group = [j for j in planes if j not in done
                     and abs(out[items[j].index].offset * (out[items[j].index].normal @ base.normal) - base.offset)
                     <= 3 * max(base.rms, out[items[j].index].rms)]
            if len(group) < 2:
                continue
            n = out[ki].normal
            allpts = np.vstack([items[j].pts for j in group])
            off = float(np.mean(allpts @ n))
            trial = {}
            for j in group:
                kj = items[j].index
                pj = out[kj]
                sign = 1.0 if pj.normal @ n >= 0 else -1.0
                r = items[j].pts @ pj.normal - sign * off
                rms = float(np.sqrt(np.mean(r * r)))
                poly = pj.polygon - np.outer(pj.polygon @ pj.normal - sign * off, pj.normal) if len(pj.polygon) else pj.polygon
                cand = replace(pj, offset=sign * off, polygon=poly, rms=rms, max_residual=float(np.abs(r).max()))
                if not accept(primitives[kj], cand, items[j].pts):
                    trial = {}
                    break
                trial[kj] = cand
            for kj, pj in trial.items():
                out[kj] = pj
                s = snaps[kj]
                snaps[kj] = replace(s, relation=s.relation + "+coplanar", rms_after=pj.rms,
                                    moved_m=max(s.moved_m, abs(pj.offset - primitives[kj].offset)))
            done.update(group)
    # coaxial: parallel pipe runs of one radius whose axes are within tolerance of one line
    pts_of = {it.index: it.pts for it in every}
    for k, (new, partners, shift) in _coaxial(out, pts_of, primitives, snaps, confidence, max_rms_growth).items():
        s = snaps[k]
        out[k] = new
        snaps[k] = replace(s, relation=s.relation + "+coaxial", rms_after=new.rms, coaxial=partners,
                           moved_m=max(s.moved_m, shift))
    # elbows: a torus shares the plane of its pipes' axes and is tangent to them
    for k, p in enumerate(out):
        if isinstance(p, Torus) and k in pts_of and k in snaps:
            new = _elbow_fit(p, [q for q in out if isinstance(q, Cylinder) and q.source == "fit"], pts_of[k])
            if new is not None and new.rms <= (1 + max_rms_growth) * primitives[k].rms + 1e-12:
                s = snaps[k]
                turned = math.degrees(math.acos(min(1.0, abs(float(new.axis @ primitives[k].axis)))))
                snaps[k] = replace(s, relation=s.relation + "+elbow", rms_after=new.rms, kept=True,
                                   moved_deg=max(s.moved_deg, turned),
                                   moved_m=max(s.moved_m, float(np.linalg.norm(new.center - primitives[k].center))))
                out[k] = new
    if close_gaps:  # corner gaps: outlines onto the intersection lines of the snapped planes
        out, edges = close_corners(out, points, ids)
        index = {p.id: k for k, p in enumerate(out)}
        for before, after in edges:
            for pid, other, gb, ga in ((before.a, before.b, before.gap_a, after.gap_a),
                                       (before.b, before.a, before.gap_b, after.gap_b)):
                k = index[pid]
                if gb is None or k not in snaps:
                    continue
                s = snaps[k]
                snaps[k] = replace(s, edges=s.edges + ((int(other), round(float(gb), 9),
                                                         None if ga is None else round(float(ga), 9)),))
    return out, [snaps[k] for k in sorted(snaps)]


def _elbow_fit(t: Torus, cylinders: list[Cylinder], pts: np.ndarray) -> Torus | None:
    """The torus moved onto its pipes: its centre into the plane of their axes and, with two
    pipes, onto their bisector at the bend radius from both (tangent), the bend radius
    refitted (1-D) and the tube radius the mean; each only where a likelihood-ratio test on
    the torus's points accepts it; ``None`` without a pipe or when neither is accepted.

    A pipe of the elbow: a cylinder of the tube's radius (within 15 %), its axis in the torus
    plane (orthogonal to the torus axis within 1 degree, within a tube radius of the plane)
    and at the bend radius from the centre (within a tube radius).
    """
    from scipy.optimize import minimize_scalar

    from ..elbows import _axis_corner

    a, c0, big, small = t.axis, t.center, t.major_radius, t.minor_radius
    pipes = []
    for c in cylinders:
        if abs(c.radius - small) > 0.15 * small or abs(float(c.axis @ a)) > math.sin(math.radians(1.0)):
            continue
        d = c.center - c0
        h = float(d @ a)
        v = d - h * a
        v = v - (v @ c.axis) * c.axis  # from the centre to the axis line, in the torus plane
        if abs(h) <= small and abs(float(np.linalg.norm(v)) - big) <= small:
            pipes.append((c, h))
    if not pipes:
        return None
    if len(pipes) == 2:  # the elbow's axis: the normal of its pipes' axes (they bend in one plane)
        n = np.cross(pipes[0][0].axis, pipes[1][0].axis)
        if np.linalg.norm(n) > math.sin(math.radians(20.0)):
            n = n / np.linalg.norm(n)
            a = n if n @ a >= 0 else -n
            ref = None if t.ref is None else _unit_or_none(t.ref - (t.ref @ a) * a)
            t = replace(t, axis=a, ref=ref)
            pipes = [(c, float((c.center - c0) @ a)) for c, _ in pipes]
    w = np.array([c.inliers for c, _ in pipes], float)
    center = c0 + float(np.average([h for _, h in pipes], weights=w)) * a

    def shaped(centre: np.ndarray, major: float) -> Torus:
        d = pts - centre
        hh = d @ a
        rho = np.linalg.norm(d - np.outer(hh, a), axis=1)
        minor = float(np.mean(np.hypot(rho - major, hh)))
        if not 0 < minor < major:
            return t
        new = replace(t, center=centre, major_radius=major, minor_radius=minor)
        r = new.signed_distance(pts)
        return replace(new, rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max()))

    # a constrained elbow is taken only where the torus's own points allow it: a likelihood
    # ratio test against the fit with the axis held (its sum of squares may grow by the 99 %
    # chi-square quantile of the constraints' count, in units of the noise variance; a pipe
    # whose axis is poorly placed, a short riser, does not drag the elbow off)
    base = _refit(t, a, pts)[0]
    n = len(pts)
    s2 = n * base.rms**2 / max(n - 6, 1)

    def consistent(cand: Torus, dof: int) -> bool:
        return cand is not t and n * (cand.rms**2 - base.rms**2) <= {1: 6.63, 3: 11.34}[dof] * s2

    if len(pipes) == 2:
        (c1, _), (c2, _) = pipes
        u1, u2 = c1.axis - (c1.axis @ a) * a, c2.axis - (c2.axis @ a) * a
        u1, u2 = u1 / np.linalg.norm(u1), u2 / np.linalg.norm(u2)
        if abs(float(u1 @ u2)) < math.cos(math.radians(20.0)):  # a bend, not two pipes in line
            corner, _ = _axis_corner(c1.center, u1, c2.center, u2)
            corner = corner + float((center - corner) @ a) * a
            to_c = center - corner
            cands = [b / np.linalg.norm(b) for b in (u1 + u2, u1 - u2)]
            b = max(cands, key=lambda b: abs(float(b @ to_c)))
            b = b if b @ to_c >= 0 else -b
            s = abs(float(np.linalg.norm(np.cross(b, u1))))  # sin of the half bend

            def rms(major: float) -> float:
                return shaped(corner + (major / s) * b, major).rms

            res = minimize_scalar(rms, bounds=(0.5 * big, 1.5 * big), method="bounded",
                                  options={"xatol": 1e-6 * big})
            tangent = shaped(corner + (float(res.x) / s) * b, float(res.x))
            if consistent(tangent, 3):
                return tangent
    # in the pipes' plane only: the axis-held refit's centre moved into it
    free = _refit(t, a, pts)[0]
    plane = shaped(free.center + (float((center - free.center) @ a)) * a, free.major_radius)
    return plane if consistent(plane, 1) else None


def snap_stats(snaps: list[Snap]) -> dict:
    """The additive ``stats["regularization"]`` field: per primitive id its relation, move
    and rms before/after."""
    return {str(s.id): {k: (round(v, 9) if isinstance(v, float) else v) for k, v in asdict(s).items() if k != "id"}
            for s in snaps}


def _axis_position(p: Cylinder, f: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """The cylinder's axis point in the plane orthogonal to ``f[:, 2]`` (coordinates along
    ``f[:, :2]``), its radius, and their 3 x 3 Gauss-Newton covariance (axis held): the
    residual variance times ``(J^T J)^-1`` of the circle fit of the projected points."""
    q = pts @ f[:, :2]
    c = p.center @ f[:, :2]
    d = q - c
    rho = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    res = rho - p.radius
    jac = np.column_stack([-d / rho[:, None], -np.ones(len(q))])
    jtj = jac.T @ jac
    s2 = float(res @ res) / max(len(q) - 3, 1)
    try:
        cov = s2 * np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        cov = np.full((3, 3), np.inf)
    return c, float(p.radius), cov


def _coaxial(out: list[Primitive], pts_of: dict[int, np.ndarray], primitives: list[Primitive],
             snaps: dict[int, Snap], confidence: float, max_rms_growth: float
             ) -> dict[int, tuple[Cylinder, tuple[int, ...], float]]:
    """Cylinders that are one pipe, refitted about one exact common axis line and radius.

    Two fitted cylinders (whose directions regularisation left exactly parallel) are one pipe
    when their radii differ, and their axis lines lie apart (in the plane orthogonal to the
    common direction), by at most ``confidence`` standard deviations of that difference
    (from both circle fits' Gauss-Newton covariances, the axis held), bounded to
    [:data:`MIN_COAXIAL`, :data:`MAX_COAXIAL`] x the radius. Groups (connected through such
    pairs) take one circle fit over all their points; a member whose rms would grow by more
    than ``max_rms_growth`` (over its own inliers) leaves its group, the largest growth first,
    and the rest are fitted again. Returns, per index of ``out``, the refitted cylinder, the
    ids of its partners and how far its axis moved (metres).
    """
    from .shapes import cylinder_extent

    cyl = [k for k, p in enumerate(out) if isinstance(p, Cylinder) and k in pts_of and k in snaps
           and snaps[k].kept and p.source == "fit"]
    done: set[int] = set()
    result: dict[int, tuple[Cylinder, tuple[int, ...], float]] = {}
    for k0 in cyl:
        if k0 in done:
            continue
        d = out[k0].axis
        par = [k for k in cyl if k not in done and abs(float(out[k].axis @ d)) > 1 - 1e-12]
        if len(par) < 2:
            continue
        f = orthonormal_frame(d)
        est = {k: _axis_position(out[k], f, pts_of[k]) for k in par}
        # connected components of the "one pipe" pairs
        parent = {k: k for k in par}

        def root(k: int, parent: dict[int, int] = parent) -> int:
            while parent[k] != k:
                k = parent[k]
            return k

        for i, a in enumerate(par):
            for b in par[i + 1:]:
                (ca, ra, va), (cb, rb, vb) = est[a], est[b]
                r = 0.5 * (ra + rb)
                lo, hi = MIN_COAXIAL * r, MAX_COAXIAL * r
                gap = cb - ca
                dist = float(np.linalg.norm(gap))
                u = gap / dist if dist > 0 else np.array([1.0, 0.0])
                sd_pos = math.sqrt(max(float(u @ (va[:2, :2] + vb[:2, :2]) @ u), 0.0))
                sd_rad = math.sqrt(max(float(va[2, 2] + vb[2, 2]), 0.0))
                tol_pos = min(hi, max(lo, confidence * sd_pos))
                tol_rad = min(hi, max(lo, confidence * sd_rad))
                if dist <= tol_pos and abs(ra - rb) <= tol_rad:
                    parent[root(b)] = root(a)
        groups: dict[int, list[int]] = {}
        for k in par:
            groups.setdefault(root(k), []).append(k)
        for group in groups.values():
            done.update(group)
            members = list(group)
            while len(members) >= 2:
                q = np.vstack([pts_of[k] @ f[:, :2] for k in members])
                c2, rad = _circle_fit(q)
                point = f[:, :2] @ c2
                trial, worst = {}, (0.0, None)
                for k in members:
                    p, pts = out[k], pts_of[k]
                    mid, height = cylinder_extent(pts, point, p.axis)
                    dd = pts - mid
                    res = np.linalg.norm(dd - np.outer(dd @ p.axis, p.axis), axis=1) - rad
                    rms = float(np.sqrt(np.mean(res * res)))
                    growth = rms / max(primitives[k].rms, 1e-300)
                    if rms > (1 + max_rms_growth) * primitives[k].rms + 1e-12 and growth > worst[0]:
                        worst = (growth, k)
                    shift = float(np.linalg.norm(c2 - est[k][0]))
                    trial[k] = (replace(p, center=mid, radius=rad, height=height, rms=rms,
                                        max_residual=float(np.abs(res).max())), shift)
                if worst[1] is None:
                    for k in members:
                        partners = tuple(sorted(out[j].id for j in members if j != k))
                        result[k] = (trial[k][0], partners, trial[k][1])
                    break
                members.remove(worst[1])
    return result



# ---------------------------------------------------------------------------------------
# corner gaps: plane outlines that meet along their exact intersection line
# ---------------------------------------------------------------------------------------
#: Planes at least this far from parallel (degrees) can meet along an edge.
EDGE_MIN_ANGLE = 20.0
#: Where a plane's points come within this many point spacings (plus 3 rms) of an
#: intersection line, and do not cross it by more, they *support* the line as the plane's
#: edge: the outermost points of a surface sampled at spacing s lie up to about s inside its
#: true edge, more where mixed pixels at the corner were rejected or went to the other surface.
EDGE_SUPPORT_SPACINGS = 3.0
#: The line is examined in bins of this many support distances along it; a bin counts where
#: both planes' points support the line in it (a shadow on one of them, the floor behind a
#: drum, does not).
EDGE_BIN_SUPPORTS = 2.0
#: Share of a plane's points near the line allowed on its far side for the line to be the
#: plane's edge (noise, mixed pixels); beyond it the plane continues (a T-junction: the
#: floor under a box's face continues, the face ends on the floor).
EDGE_FAR_SHARE = 0.02


@dataclass(frozen=True)
class Edge:
    """Two fitted planes meeting along their intersection line.

    Attributes
    ----------
    a, b : int
        The planes' ids.
    gap_a, gap_b : float or None, metres
        For a plane whose *edge* the line is (its points end at it, on one side), the outline's
        largest distance from the line, in its plane, over the stretches where both planes'
        points support the line: positive where the outline stops short of it (a gap),
        negative where it crosses it (an overlap). ``None`` where the plane continues across
        the line (a T-junction).
    length : float, metres
        The length of those stretches.
    """

    a: int
    b: int
    gap_a: float | None
    gap_b: float | None
    length: float

    @property
    def gap(self) -> float:
        """The larger absolute gap of the two sides."""
        return max((abs(g) for g in (self.gap_a, self.gap_b) if g is not None), default=0.0)


def _spacing(pts: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    if len(pts) < 2:
        return 0.0
    sample = pts[:: max(1, len(pts) // 1000)]
    # distances only (the tree's shape does not enter them): the faster-built tree
    d, _ = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(sample, k=2)
    return float(np.median(d[:, 1]))


@dataclass(frozen=True)
class _Side:
    """One plane of an edge in the edge's coordinates: ``s`` the in-plane distance from the
    line (positive on the side holding the plane's points near it), ``t`` along it."""

    u: np.ndarray  # in-plane unit direction of increasing s
    x0: np.ndarray  # a point of the line
    line: np.ndarray  # the line's unit direction
    s: np.ndarray  # per inlier point
    t: np.ndarray

    def st(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (x - self.x0) @ self.u, (x - self.x0) @ self.line


def _line(a: Plane, b: Plane) -> tuple[np.ndarray, np.ndarray] | None:
    """A point and the unit direction of the intersection line of two planes."""
    d = np.cross(a.normal, b.normal)
    if float(np.linalg.norm(d)) < math.sin(math.radians(EDGE_MIN_ANGLE)):
        return None
    m = np.array([a.normal, b.normal, d])
    return np.linalg.solve(m, [a.offset, b.offset, 0.0]), d / np.linalg.norm(d)


def _side(p: Plane, x0: np.ndarray, line: np.ndarray, pts: np.ndarray, support: float) -> _Side:
    u = np.cross(line, p.normal)  # in p's plane, orthogonal to the line
    u = u / np.linalg.norm(u)
    proj = pts - np.outer(pts @ p.normal - p.offset, p.normal)
    s, t = (proj - x0) @ u, (proj - x0) @ line
    near = np.abs(s) <= 3 * support
    if np.count_nonzero(near) and np.median(s[near]) < 0:
        u, s = -u, -s
    return _Side(u, x0, line, s, t)


def _chords(p: Plane, side: _Side, ts: np.ndarray) -> np.ndarray:
    """Per position ``ts`` along the line, the outline's nearest signed distance from it (the
    smallest s where the outline crosses the line's normal through that position; NaN where
    the outline does not reach that position)."""
    s, t = side.st(p.polygon)
    s1, t1 = np.roll(s, -1), np.roll(t, -1)
    cross = ((t[None] - ts[:, None]) * (t1[None] - ts[:, None]) <= 0) & (t != t1)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (ts[:, None] - t[None]) / (t1 - t)[None]
    val = np.where(cross, s[None] + f * (s1 - s)[None], np.inf)
    out = val.min(axis=1)
    return np.where(np.isfinite(out), out, np.nan)


def _supported_runs(sa: _Side, sb: _Side, support_a: float, support_b: float) -> list[tuple[float, float]]:
    """Stretches ``[t1, t2]`` of the line where both planes' points support it as their
    meeting line: per bin, each plane has points within its support of the line."""
    width = EDGE_BIN_SUPPORTS * max(support_a, support_b)
    na, nb = np.abs(sa.s) <= support_a, np.abs(sb.s) <= support_b
    if np.count_nonzero(na) < 3 or np.count_nonzero(nb) < 3:
        return []
    lo = max(sa.t[na].min(), sb.t[nb].min())
    hi = min(sa.t[na].max(), sb.t[nb].max())
    if hi - lo < 2 * width:
        return []
    edges = np.arange(lo, hi + 1e-12 * max(1.0, abs(hi)), width)
    ia = np.bincount(np.clip(np.searchsorted(edges, sa.t[na]) - 1, 0, len(edges) - 1), minlength=len(edges))
    ib = np.bincount(np.clip(np.searchsorted(edges, sb.t[nb]) - 1, 0, len(edges) - 1), minlength=len(edges))
    ok = (ia[: len(edges) - 1] > 0) & (ib[: len(edges) - 1] > 0)
    runs, start = [], None
    for k, v in enumerate(list(ok) + [False]):
        if v and start is None:
            start = k
        elif not v and start is not None:
            if k - start >= 2:  # a run of at least two bins
                runs.append((float(edges[start]), float(edges[k])))
            start = None
    return runs


def _run_samples(runs: list[tuple[float, float]], step: float) -> np.ndarray:
    """Positions along the runs, about ``step`` apart, their ends left out (where an outline
    turns away from the line)."""
    return np.concatenate([np.linspace(a, b, max(3, int(math.ceil((b - a) / step)) + 1) + 2)[1:-1]
                           for a, b in runs]) if runs else np.zeros(0)


def _is_edge(p: Plane, side: _Side, runs, support: float) -> bool:
    """The line is the plane's edge along ``runs``: its points there lie on one side (at most
    :data:`EDGE_FAR_SHARE` beyond the support on the far side) and its outline does not
    cross the line by more than the support (an outline reaching on, past the line, says the
    plane continues: the floor under a box face)."""
    inside = np.zeros(len(side.t), bool)
    for a, b in runs:
        inside |= (side.t >= a) & (side.t <= b)
    near = inside & (np.abs(side.s) <= 3 * support)
    if np.count_nonzero(near) < 3 or float(np.mean(side.s[near] < -support)) > EDGE_FAR_SHARE:
        return False
    g = _chords(p, side, _run_samples(runs, support))
    return bool(np.all(np.isnan(g) | (g >= -support)))


def _planes_and_points(primitives: list[Primitive], points: np.ndarray, ids: np.ndarray,
                       cache: dict | None = None):
    """Per bounded fitted plane: its index, itself, its points and its support. ``cache``
    (per plane id: its points and their spacing) carries those over calls on the same
    points and ids: the outlines and rms change between the calls, the points do not."""
    out = []
    cache = {} if cache is None else cache
    for k, p in enumerate(primitives):
        if isinstance(p, Plane) and p.source == "fit" and len(p.polygon) >= 3:
            if p.id not in cache:
                pts = points[ids == p.id]
                cache[p.id] = (pts, _spacing(pts) if len(pts) >= 10 else 0.0)
            pts, spacing = cache[p.id]
            if len(pts) >= 10:
                out.append((k, p, pts, EDGE_SUPPORT_SPACINGS * spacing + 3 * p.rms))
    return out


def _candidate_pairs(planes) -> list[tuple[int, int]]:
    """Pairs of planes whose points' bounding boxes come within both supports."""
    lo = [q[2].min(axis=0) for q in planes]
    hi = [q[2].max(axis=0) for q in planes]
    out = []
    for i in range(len(planes)):
        for j in range(i + 1, len(planes)):
            r = planes[i][3] + planes[j][3]
            if np.all(lo[i] <= hi[j] + r) and np.all(lo[j] <= hi[i] + r):
                out.append((i, j))
    return out


def _meeting(a: Plane, b: Plane, pa: np.ndarray, pb: np.ndarray, ra: float, rb: float):
    """``(side_a, side_b, runs, a_ends, b_ends)`` for two planes that meet, else None."""
    ln = _line(a, b)
    if ln is None:
        return None
    sa, sb = _side(a, *ln, pa, ra), _side(b, *ln, pb, rb)
    runs = _supported_runs(sa, sb, ra, rb)
    if not runs:
        return None
    return sa, sb, runs, _is_edge(a, sa, runs, ra), _is_edge(b, sb, runs, rb)


def _gap(p: Plane, side: _Side, runs, step: float) -> float | None:
    g = _chords(p, side, _run_samples(runs, step))
    g = g[~np.isnan(g)]
    return float(g[np.argmax(np.abs(g))]) if len(g) else None


def edge_gaps(primitives: list[Primitive], points: np.ndarray, ids: np.ndarray,
              pairs: list[tuple[int, int]] | None = None, cache: dict | None = None) -> list[Edge]:
    """The plane-to-plane edges of a model and the gaps of their outlines.

    Two fitted planes (at least :data:`EDGE_MIN_ANGLE` apart) meet where both planes' inlier
    points come within their support (:data:`EDGE_SUPPORT_SPACINGS` point spacings plus 3
    rms) of their intersection line, along stretches of it (bins of
    :data:`EDGE_BIN_SUPPORTS` supports, at least two in a row). The line is a plane's *edge*
    when its points there lie on one side and its outline does not reach past; the gap of
    that side is its outline's largest signed distance from the line over those stretches
    (:class:`Edge`), the distance a robot would find open between the two surfaces' models
    where the scan says they meet.

    Parameters
    ----------
    primitives : list of Primitive
    points : (N, 3) float64
    ids : (N,) int64
        Per point, the primitive id it is an inlier of.
    pairs : list of (int, int), optional
        Only these pairs of plane ids (to measure one model's edges on another).
    cache : dict, optional
        Filled with each plane's points and point spacing, and read on later calls with the
        same ``points`` and ``ids`` (:func:`close_corners` measures before and after).

    Returns
    -------
    list of Edge
        Pairs where neither plane ends at the line are left out.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.fit.plane import fit_plane
    >>> g = np.stack(np.meshgrid(np.linspace(0.05, 1, 40), np.linspace(0, 1, 40)), -1).reshape(-1, 2)
    >>> floor = np.column_stack([g, np.zeros(len(g))])                 # z = 0, x from 5 cm
    >>> wall = np.column_stack([np.zeros(len(g)), g[:, 1], g[:, 0]])  # x = 0, z from 5 cm
    >>> a, b = fit_plane(floor, id=0, grow=None), fit_plane(wall, id=1, grow=None)
    >>> e = edge_gaps([a, b], np.vstack([floor, wall]), np.repeat([0, 1], 1600))
    >>> [round(g, 3) for g in (e[0].gap_a, e[0].gap_b)]
    [0.05, 0.05]
    """
    ids = np.asarray(ids)
    planes = _planes_and_points(primitives, points, ids, cache)
    want = None if pairs is None else {tuple(sorted(p)) for p in pairs}
    out = []
    for i, j in _candidate_pairs(planes):
        (_, a, pa, ra), (_, b, pb, rb) = planes[i], planes[j]
        if want is not None and tuple(sorted((a.id, b.id))) not in want:
            continue
        m = _meeting(a, b, pa, pb, ra, rb)
        if m is None or not (m[3] or m[4]):
            continue
        sa, sb, runs, ea, eb = m
        step = min(ra, rb)
        out.append(Edge(a.id, b.id, _gap(a, sa, runs, step) if ea else None, _gap(b, sb, runs, step) if eb else None,
                        float(sum(y - x for x, y in runs))))
    return out


def _close_run(poly: np.ndarray, side: _Side, t1: float, t2: float, margin: float) -> np.ndarray | None:
    """The outline with its chain nearest the line between ``t1`` and ``t2`` replaced by the
    line's segment there (joined to the outline by its normals at ``t1`` and ``t2``): the
    union of the outline and the strip between it and the line. Vertices past the line
    within ``margin`` of the stretch are first moved back onto it (the outline trimmed).
    None where the chain cannot be found."""
    s, t = side.st(poly)
    past = (s < 0) & (t >= t1 - margin) & (t <= t2 + margin)
    if np.any(past):
        poly = poly - np.outer(np.where(past, s, 0.0), side.u)
        s, t = side.st(poly)
    k = len(poly)
    # the stretch within the outline's own extent along the line (its points may reach a
    # little further than its outermost vertices)
    eps = 1e-9 * max(1.0, float(np.ptp(t)))
    t1, t2 = max(t1, float(t.min()) + eps), min(t2, float(t.max()) - eps)
    if t2 <= t1:
        return None
    s1, t1v = np.roll(s, -1), np.roll(t, -1)

    def crossing(tt: float):
        c = np.flatnonzero(((t - tt) * (t1v - tt) <= 0) & (t != t1v))
        if not len(c):
            return None
        f = (tt - t[c]) / (t1v[c] - t[c])
        sv = s[c] + f * (s1[c] - s[c])
        j = int(np.argmin(sv))
        return int(c[j]), float(f[j]), poly[c[j]] + f[j] * (poly[(c[j] + 1) % k] - poly[c[j]])

    a, b = crossing(t1), crossing(t2)
    if a is None or b is None:
        return None
    (i1, f1, c1), (i2, f2, c2) = a, b
    pos1, pos2 = i1 + f1, i2 + f2
    if abs(pos1 - pos2) < 1e-12:
        return None
    span = (pos2 - pos1) % k
    order1 = sorted(range(k), key=lambda j: (j - pos1) % k)  # vertices from c1 onward
    fwd = [j for j in order1 if (j - pos1) % k < span]  # between c1 and c2, forward
    back = sorted((j for j in range(k) if (j - pos1) % k >= span), key=lambda j: (j - pos2) % k)

    def on_line(x: np.ndarray) -> np.ndarray:
        return x - ((x - side.x0) @ side.u) * side.u

    tm = 0.5 * (t1 + t2)

    def near_at_middle(chain: np.ndarray) -> float:
        """The chain's (a polyline) nearest signed distance from the line half-way along
        the stretch (inf where it does not cross there)."""
        cs, ct = side.st(chain)
        a, b = ct[:-1], ct[1:]
        cross = ((a - tm) * (b - tm) <= 0) & (a != b)
        if not np.any(cross):
            return math.inf
        f = (tm - a[cross]) / (b[cross] - a[cross])
        return float(np.min(cs[:-1][cross] + f * (cs[1:][cross] - cs[:-1][cross])))

    l1, l2 = on_line(c1), on_line(c2)
    chain_f = np.vstack([[c1], poly[fwd], [c2]]) if fwd else np.array([c1, c2])
    chain_b = np.vstack([[c2], poly[back], [c1]]) if back else np.array([c2, c1])
    if near_at_middle(chain_f) <= near_at_middle(chain_b):  # the forward chain faces the line
        return np.vstack([[c1, l1, l2, c2], poly[back]]) if back else None
    return np.vstack([[c2, l2, l1, c1], poly[fwd]]) if fwd else None


def _close_side(p: Plane, side: _Side, runs, support: float) -> Plane | None:
    """The plane with its outline onto the line along ``runs``, or None where the result
    would not be a simple outline of the same orientation."""
    from ..polygon import clean_polygon, polygon_area2
    from .extent import _is_simple

    frame = orthonormal_frame(p.normal)[:, :2]
    poly = p.polygon
    area0 = polygon_area2(poly @ frame)
    for t1, t2 in runs:
        new = _close_run(poly, side, t1, t2, support)
        if new is None:
            continue
        uv = new @ frame
        scale = float(np.ptp(uv, axis=0).max()) or 1.0
        keep = np.linalg.norm(uv - np.roll(uv, 1, axis=0), axis=1) > 1e-9 * scale
        new, uv = new[keep], uv[keep]
        if len(uv) < 3 or not _is_simple(uv) or polygon_area2(uv) * area0 <= 0:
            continue
        clean = clean_polygon(uv, 1e-9 * scale)
        idx = [int(np.argmin(np.linalg.norm(uv - q, axis=1))) for q in clean]
        poly = new[idx]
    if poly is p.polygon:
        return None
    return replace(p, polygon=poly - np.outer(poly @ p.normal - p.offset, p.normal))


def close_corners(primitives: list[Primitive], points: np.ndarray, ids: np.ndarray
                  ) -> tuple[list[Primitive], list[tuple[Edge, Edge]]]:
    """Plane outlines extended (or trimmed) to the exact intersection lines of the edges
    they end at, where their points support it.

    Run after the planes are snapped (their intersection lines are then those of the
    as-built frame): for every edge of :func:`edge_gaps`, the side that ends at the line has
    its outline's chain nearest the line, over each stretch where both planes' points
    support the line, replaced by the line's segment (the outline grows by the strip between
    it and the line, or is trimmed to it where it reached past). A plane with several edges
    (a wall on the floor and at the next wall) is closed edge by edge, so its corner lands on
    the planes' common point. An outline that would not stay simple is left as it was.

    Returns
    -------
    (primitives, edges)
        The primitives (same order and ids) and, per edge, the :class:`Edge` before and
        after.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.fit.plane import fit_plane
    >>> g = np.stack(np.meshgrid(np.linspace(0.02, 1, 40), np.linspace(0, 1, 40)), -1).reshape(-1, 2)
    >>> floor = np.column_stack([g, np.zeros(len(g))])
    >>> wall = np.column_stack([np.zeros(len(g)), g[:, 1], g[:, 0]])
    >>> a, b = fit_plane(floor, id=0, grow=None), fit_plane(wall, id=1, grow=None)
    >>> out, edges = close_corners([a, b], np.vstack([floor, wall]), np.repeat([0, 1], 1600))
    >>> before, after = edges[0]
    >>> round(before.gap, 3), round(after.gap, 9)
    (0.02, 0.0)
    """
    ids = np.asarray(ids)
    out = list(primitives)
    cache: dict = {}
    planes = _planes_and_points(primitives, points, ids, cache)
    where = {p.id: (k, pts, r) for k, p, pts, r in planes}
    before = edge_gaps(primitives, points, ids, cache=cache)
    for e in before:
        (ka, pa, ra), (kb, pb, rb) = where[e.a], where[e.b]
        m = _meeting(out[ka], out[kb], pa, pb, ra, rb)
        if m is None:
            continue
        sa, sb, runs, ea, eb = m
        for k, side, ends, r in ((ka, sa, ea, ra), (kb, sb, eb, rb)):
            if ends:
                new = _close_side(out[k], side, runs, r)
                if new is not None:
                    out[k] = new
    after = {(e.a, e.b): e for e in edge_gaps(out, points, ids, [(e.a, e.b) for e in before], cache)}
    return out, [(e, after.get((e.a, e.b), Edge(e.a, e.b, None, None, 0.0))) for e in before]


# ---------------------------------------------------------------------------------------
# the noise guard
# ---------------------------------------------------------------------------------------
#: Planes with at least this many inliers estimate the scan's range noise.
NOISE_MIN_INLIERS = 200
#: Significance of the noise guard's chi-square test.
NOISE_QUANTILE = 0.99


def _cos2(pts: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray | None) -> np.ndarray:
    """Squared cosine of each point's incidence (ray against the surface normal), at least
    0.05 (grazing rays: the noise model's range error along a ray projects onto the normal
    by the cosine; a floor for the rays the fit's mixed pixels sit on)."""
    if viewpoint is None:
        return np.ones(len(pts))
    ray = pts - np.asarray(viewpoint, float)[:3]
    c = np.einsum("ij,ij->i", ray, normals) / np.maximum(np.linalg.norm(ray, axis=1), 1e-300)
    return np.maximum(c * c, 0.05)


def _normals(p: Primitive, pts: np.ndarray) -> np.ndarray:
    """Unit surface normals of a plane, cylinder or torus at (the feet of) the points."""
    if isinstance(p, Plane):
        return np.broadcast_to(p.normal, pts.shape)
    if isinstance(p, Cylinder):
        d = pts - p.center
        v = d - np.outer(d @ p.axis, p.axis)
    else:  # torus: from the tube's centre circle to the point
        d = pts - p.center
        h = d @ p.axis
        radial = d - np.outer(h, p.axis)
        rho = np.maximum(np.linalg.norm(radial, axis=1), 1e-300)
        v = d - (p.major_radius / rho)[:, None] * radial
    return v / np.maximum(np.linalg.norm(v, axis=1), 1e-300)[:, None]


_FREE = {"plane": 1, "cylinder": 3, "torus": 5}  # parameters refitted once the direction is held


@dataclass(frozen=True)
class _NoiseModel:
    """Range noise ``sigma`` (metres, along the rays) of a scan, estimated from its large
    planes: each plane's residual variance (over n - 3) over its points' mean squared
    incidence cosine, the median over the planes."""

    sigma: float
    viewpoint: np.ndarray | None

    @staticmethod
    def estimate(fits: list[tuple[Primitive, np.ndarray]], viewpoint: np.ndarray | None) -> _NoiseModel | None:
        est = []
        for p, pts in fits:
            if isinstance(p, Plane) and len(pts) >= NOISE_MIN_INLIERS:
                r = pts @ p.normal - p.offset
                c2 = _cos2(pts, _normals(p, pts), viewpoint)
                est.append(float(r @ r) / (len(pts) - 3) / float(np.mean(c2)))
        if not est:
            return None
        return _NoiseModel(math.sqrt(float(np.median(est))), viewpoint)

    def consistent(self, p: Primitive, pts: np.ndarray) -> bool:
        return noise_consistent(p, pts, self.sigma, self.viewpoint)

    def variance(self, p: Primitive, pts: np.ndarray) -> float:
        """The points' mean noise variance along the surface's normals (metres squared)."""
        return self.sigma**2 * float(np.mean(_cos2(pts, _normals(p, pts), self.viewpoint)))


def expected_rms(p: Primitive, pts: np.ndarray, sigma: float, viewpoint: np.ndarray | None = None) -> float:
    """The rms a primitive's points have about the *true* surface's shape, its direction held
    and its other parameters refitted, under a scanner's range noise ``sigma`` (metres):
    ``sigma`` times the root mean squared incidence cosine (:func:`noise_consistent`'s noise
    model), times ``sqrt((n - k) / n)`` for the ``k`` parameters refitted with the direction
    held (a plane's offset; a cylinder's axis position and radius; a torus's centre and radii).

    A least-squares fit of ``n`` points overfits its noise: its own rms is expected to be
    ``sqrt((n - k - 2) / (n - k))`` of this (0.87 on a 9-point face), and scatters about it
    by about ``1 / sqrt(2 n)``. So the rms growth a snap to the true direction costs a small
    face is measured against this, not against the face's own rms (the benchmark's
    "growth over the noise").

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> pts = np.zeros((10, 3))
    >>> round(expected_rms(Plane(id=0, normal=[0, 0, 1.0], offset=0.0), pts, sigma=0.002) * 1e3, 4)
    1.8974
    """
    n = len(pts)
    k = _FREE.get(p.type, 3)
    if n <= k or sigma <= 0:
        return 0.0
    c2 = float(np.mean(_cos2(pts, _normals(p, pts), viewpoint)))
    return float(sigma * math.sqrt(c2 * (n - k) / n))


def noise_consistent(p: Primitive, pts: np.ndarray, sigma: float, viewpoint: np.ndarray | None = None,
                     quantile: float = NOISE_QUANTILE) -> bool:
    """Whether a (snapped) primitive's residuals are what a scanner's range noise gives.

    Each point's residual is scaled by its expected standard deviation, ``sigma`` times the
    cosine of its incidence (range noise along the ray, seen along the surface normal); the
    sum of their squares is tested against the chi-square ``quantile`` with ``n - k``
    degrees of freedom, ``k`` the parameters refitted with the direction held (a plane's
    offset; a cylinder's axis position and radius; a torus's centre and radii). Unlike a
    bound on the rms growth over the primitive's own least-squares fit, which overfits its
    noise by ``k / n`` (a third on a 9-point face), this accepts a true direction whatever
    the number of points, and refuses one that the points contradict.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(0, 0.03, 9), rng.uniform(0, 0.03, 9), rng.normal(0, 0.002, 9)])
    >>> noise_consistent(Plane(id=0, normal=[0, 0, 1.0], offset=0.0), pts, sigma=0.002)
    True
    >>> noise_consistent(Plane(id=0, normal=[0, 0, 1.0], offset=0.01), pts, sigma=0.002)
    False
    """
    from scipy.stats import chi2

    if len(pts) <= _FREE.get(p.type, 3) or sigma <= 0:
        return False
    r = p.signed_distance(pts) if hasattr(p, "signed_distance") else p.distance(pts)
    z = float(np.sum(r * r / (sigma**2 * _cos2(pts, _normals(p, pts), viewpoint))))
    return z <= float(chi2.ppf(quantile, len(pts) - _FREE.get(p.type, 3)))



def guard_boxes(boxes: list, faces: list[list[int]], unsnapped: list[Primitive], points_of,
                sensor: np.ndarray | None = None, max_rms_growth: float = MAX_RMS_GROWTH) -> list:
    """Boxes assembled from snapped faces, each held to the regularisation's rms guard.

    A box (:func:`worldmodel.fit.boxes.assemble_boxes`) takes the nearest rotation to its
    faces' normals. Where one face snapped to the frame and another could not (the guard
    kept its own fit), that rotation fits neither and the box's rms over its faces' points
    can grow well beyond the bound its faces were held to (43 % on one pipe_rack box).
    Such a box is replaced by the box of its faces' own, unsnapped fits (the box
    ``--no-regularize`` gives), with its certified margin.

    Parameters
    ----------
    boxes : list of Box
        The boxes assembled from the snapped faces.
    faces : list of list of int
        Each box's face ids.
    unsnapped : list of Primitive
        The primitives before regularisation (the faces' own fits, by id).
    points_of : callable
        ``points_of(primitive_id) -> (M, 3)`` its inlier points.
    sensor : (3,) float64, optional
        The sensor position (the faces' normals are turned toward it, as the assembly does).
    max_rms_growth : float

    Returns
    -------
    list of Box
        Same order and ids.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.fit.plane import fit_plane
    >>> from worldmodel.fit.boxes import box_from_faces
    >>> g = np.stack(np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 0.5, 10)), -1).reshape(-1, 2)
    >>> front = np.column_stack([g[:, 0], np.zeros(len(g)), g[:, 1]])
    >>> side = np.column_stack([np.zeros(len(g)), g[:, 0] * 0.6, g[:, 1]])
    >>> f1 = fit_plane(front, viewpoint=np.array([0.5, -3, 0.2]), id=0)
    >>> f2 = fit_plane(side, viewpoint=np.array([-3, 0.3, 0.2]), id=1)
    >>> pts = {0: front, 1: side}
    >>> good = box_from_faces([f1, f2], [front, side], id=2)
    >>> from dataclasses import replace
    >>> from scipy.spatial.transform import Rotation
    >>> bad = replace(good, rotation=Rotation.from_rotvec([0, 0, 0.1]).as_matrix() @ good.rotation,
    ...               rms=3 * good.rms + 0.01)   # a box turned 5.7 degrees
    >>> out = guard_boxes([bad], [[0, 1]], [f1, f2], pts.__getitem__)
    >>> bool(np.allclose(out[0].rotation, good.rotation)), out[0].id
    (True, 2)
    """
    from .boxes import box_from_faces
    from .margins import certified_margin

    by_id = {p.id: p for p in unsnapped}
    out = []
    for box, ids in zip(boxes, faces):
        own = [by_id.get(i) for i in ids]
        if any(not isinstance(f, Plane) for f in own):
            out.append(box)
            continue
        pts = [points_of(i) for i in ids]
        if sensor is not None:  # normals toward the sensor, as the assembly turns them
            eye = np.asarray(sensor, float)[:3]
            own = [f if (eye - q.mean(axis=0)) @ f.normal >= 0 else f.with_fit(normal=-f.normal, offset=-f.offset)
                   for f, q in zip(own, pts)]
        base = box_from_faces(own, pts, id=box.id)
        if box.rms <= (1 + max_rms_growth) * base.rms + 1e-12:
            out.append(box)
            continue
        allp = np.vstack(pts)
        out.append(base.with_fit(margin=certified_margin(base.distance(allp))))
    return out
