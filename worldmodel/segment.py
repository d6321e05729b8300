"""Automatic segmentation: region growing and an Efficient-RANSAC primitive detector.

The pipeline (Schnabel, Wahl & Klein, *Efficient RANSAC for Point-Cloud Shape Detection*,
2007, adapted to organized scans):

1. :func:`worldmodel.preprocess.preprocess`: outlier flags, oriented normals, curvature,
   spacing and a noise model; each point's inlier distance epsilon is three times the
   noise at its range, rescaled once by the residuals of the first plane found
   (correlated noise such as stereo's is rougher at a surface's scale than in a window).
2. **Region growing** on normals: connected components of the neighbour graph (the sensor
   grid, or k nearest neighbours) whose edges join points with similar normals and no
   depth jump between them. Regions smaller than the minimum support cannot hold a
   primitive and are skipped, which removes most clutter before any sampling.
3. **Primitive detection** in every region, largest first: candidates for planes,
   spheres, cylinders and cones from minimal samples with normals (3, 2, 2 and 3 points),
   the further samples drawn near the first (grid windows or octree-like cells of a few
   sizes: localized sampling); scores estimated on a random subset; the best candidates'
   largest connected component of inliers (grid connectivity with small holes bridged, or
   voxels of the cluster epsilon) refitted by geometric least squares while it grows;
   extracted once a larger shape would have been sampled with probability 1 - ``p_miss``
   (the paper's stopping rule, with earlier samples discounted as points are removed). A
   component that does not cover its surroundings is a band where a rough surface crosses
   the shape (vermiculite) and is dropped; a plane (or, for a cone, a cylinder) that
   explains about as many points about as closely, or all but a rough band beside it,
   replaces a curved shape (parsimony). Before sampling, an elongated region on an
   organized scan is tried as one **thin pipe**: a pipe a few grid cells across has
   normals smeared by their window, so a cylinder fitted to the whole region (axis from
   its principal direction) is judged by distance alone, and kept when it explains
   nearly all of it better than a plane and its limbs stand out of the scene (a crease
   between two surfaces does not).
4. A smooth region that several primitives share out (or one explains poorly, or none
   explains at all) but one general quadric explains, every primitive's points included,
   becomes one segment of kind ``None``: the fitting core decides.
5. **Merging** of fragments of one surface (coplanar patches split by an occluder, pieces
   of one pipe, a band of a large cylinder found as a sphere) when one refitted primitive
   explains their union; then of neighbouring curved pieces that one general quadric
   explains (the two nappes of an elliptic cone, apart at the apex where normals fail)
   into one segment of kind ``None``. Planes stay planes: two planes are the two-plane
   quadric classes with fewer parameters. Before that, smooth regions too small to be
   searched (a post's face cut into short pieces by the pipes in front of it, a pipe's
   end beyond a post) join a primitive they lie on, or, if planar, group with coplanar
   pieces into a plane of their own once together they reach the minimum support.
6. **Assignment** of every other point to the nearest primitive whose surface it lies on
   (within epsilon, compatible normal where the normal is reliable, connected to the
   primitive's points) or to unmodeled (-1), and a last refit of every primitive.

Every threshold defaults to a multiple of the scan's own spacing or noise estimate.
Vectorised numpy throughout: candidates are scored as a few matrix products (in single
precision on centred coordinates), components come from ``scipy.ndimage.label``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
# Imported with the module (only segmentation imports it), so that the stage times of a
# first segmentation measure its work, not scipy's first-use imports.
import scipy.ndimage  # noqa: F401
import scipy.spatial  # noqa: F401

from .errors import InputError
from .preprocess import Preprocessed, grid_image, preprocess
from .primitives import Primitive
from .scan import Scan

__all__ = ["Segmentation", "DetectedShape", "segment_scan", "region_grow", "detected_primitive", "KINDS"]

KINDS = ("plane", "sphere", "cylinder", "cone")
_SAMPLE_SIZE = {"plane": 3, "sphere": 2, "cylinder": 2, "cone": 3}
_SIMPLER = {"sphere": ("plane",), "cylinder": ("plane",), "cone": ("cylinder", "plane")}


@dataclass(frozen=True, eq=False)
class DetectedShape:
    """A primitive found by the detector (before the fitting core refines it).

    ``params`` by ``kind``: plane ``(nx, ny, nz, d)`` with ``n . x = d``; sphere
    ``(cx, cy, cz, r)``; cylinder ``(px, py, pz, ax, ay, az, r)`` (a point on the axis and
    the unit axis); cone ``(apex xyz, axis xyz, half_angle)`` (axis from the apex into the
    cone). Metres and radians, scan frame.
    """

    kind: str
    params: np.ndarray
    inliers: int
    rms: float


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The result of :func:`segment_scan`.

    Attributes
    ----------
    labels : (N,) int64
        Per finite point of the scan: segment id >= 0, or -1 unmodeled / outlier.
    kinds : dict of int to str or None
        Segment id -> ``'plane' | 'sphere' | 'cylinder' | 'cone'``, or None (fit auto).
    shapes : dict of int to DetectedShape
        The detector's primitive per segment (segments of kind None have none).
    normals : (N, 3) float64, unit, facing the viewpoint (zeros where unknown)
    outliers : (N,) bool, flagged by preprocessing
    epsilon : float, metres: the distance threshold used
    min_points : int: the minimum support used
    seconds : dict of str to float: time per stage
    duplicates : int: points merged into an exact or near duplicate before estimation
        (they share their representative's label, normal and outlier flag)
    """

    labels: np.ndarray
    kinds: dict[int, str | None]
    shapes: dict[int, DetectedShape] = field(default_factory=dict)
    normals: np.ndarray | None = None
    outliers: np.ndarray | None = None
    epsilon: float = 0.0
    min_points: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    duplicates: int = 0

    @property
    def segments(self) -> int:
        return len(self.kinds)


# ---- geometry of candidates (vectorised over candidates x points) -----------------------

def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1)
    return v / np.where(n > 0, n, 1.0)[..., None], n


def _shift_params(kind: str, params: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Parameters (C, P) of the same shapes in coordinates with ``origin`` at zero."""
    out = np.array(params, dtype=np.float64, copy=True)
    if kind == "plane":
        out[:, 3] -= out[:, :3] @ origin
    else:
        out[:, :3] -= origin
    return out


def _dist_normal(kind: str, params: np.ndarray, pts: np.ndarray, nrm: np.ndarray | None,
                 centre: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Distances (C, M) of points to C shapes (C, P), and |cos| between the point normals
    and the surface normals there (None when ``nrm`` is None).

    ``pts`` and ``nrm`` are (M, 3) (every shape against every point) or (C, M, 3) (shape c
    against its own points). Everything is written with dot products of the points with
    a few vectors per shape, so the all-pairs case is a handful of matrix products; the
    points are centred first so that squared norms do not cancel."""
    pr = np.asarray(params)
    if pts.ndim == 2:
        o = pts.mean(axis=0) if (centre and len(pts)) else np.zeros(3, pts.dtype)
        if centre:
            pts = pts - o

        # einsum rather than ``@``: with three columns a threaded BLAS call costs more
        # than it computes
        pts_t = np.ascontiguousarray(pts.T)
        nrm_t = None if nrm is None else np.ascontiguousarray(nrm.T)

        def pd(vec):
            return np.einsum("ci,im->cm", vec, pts_t)

        def nd(vec):
            return np.einsum("ci,im->cm", vec, nrm_t)

        pp = np.einsum("mi,mi->m", pts, pts)[None, :]
        pn = None if nrm is None else np.einsum("mi,mi->m", pts, nrm)[None, :]
    else:
        o = np.zeros(3, pts.dtype)

        def pd(vec):
            return np.einsum("cmi,ci->cm", pts, vec)

        def nd(vec):
            return np.einsum("cmi,ci->cm", nrm, vec)

        pp = np.einsum("cmi,cmi->cm", pts, pts)
        pn = None if nrm is None else np.einsum("cmi,cmi->cm", pts, nrm)
    if kind == "plane":
        n = pr[:, :3]
        d = np.abs(pd(n) - (pr[:, 3] - n @ o)[:, None])
        return d, (None if nrm is None else np.abs(nd(n)))
    c = pr[:, :3] - o
    cc = np.einsum("ci,ci->c", c, c)[:, None]
    vv = np.maximum(pp - 2.0 * pd(c) + cc, 0.0)
    vn = None if nrm is None else pn - nd(c)
    if kind == "sphere":
        r = np.sqrt(vv)
        d = np.abs(r - pr[:, 3:4])
        return d, (None if nrm is None else np.abs(vn) / np.maximum(r, 1e-30))
    a = pr[:, 3:6]
    h = pd(a) - np.einsum("ci,ci->c", c, a)[:, None]
    rho = np.sqrt(np.maximum(vv - h * h, 0.0))
    an = None if nrm is None else nd(a)
    if kind == "cylinder":
        d = np.abs(rho - pr[:, 6:7])
        return d, (None if nrm is None else np.abs(vn - h * an) / np.maximum(rho, 1e-30))
    if kind == "cone":
        s, co = np.sin(pr[:, 6:7]), np.cos(pr[:, 6:7])
        along = h * co + rho * s
        d = np.where(along >= 0, np.abs(rho * co - h * s), np.sqrt(vv))
        if nrm is None:
            return d, None
        # the surface normal there: radial unit * cos - axis * sin
        proj_r = (vn - h * an) / np.maximum(rho, 1e-30)
        return d, np.abs(proj_r * co - an * s)
    raise InputError(f"unknown shape kind {kind!r}")


def _signed_residual(kind: str, params: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Signed orthogonal residuals (M,) of one shape (P,) for least squares."""
    pr = params
    if kind == "plane":
        return np.einsum("mi,i->m", pts, pr[:3]) - pr[3]
    v = pts - pr[:3]
    vv = np.einsum("mi,mi->m", v, v)
    if kind == "sphere":
        return np.sqrt(vv) - pr[3]
    h = np.einsum("mi,i->m", v, pr[3:6])
    rho = np.sqrt(np.maximum(vv - h * h, 0.0))
    if kind == "cylinder":
        return rho - pr[6]
    if kind == "cone":
        return rho * math.cos(pr[6]) - h * math.sin(pr[6])
    if kind == "torus":  # (centre, axis, R, r): worldmodel.elbows
        return np.hypot(rho - pr[6], h) - pr[7]
    raise InputError(f"unknown shape kind {kind!r}")


def _solve_minimal(kind: str, p: np.ndarray, n: np.ndarray, eps: float, cos_a: float,
                   r_min: float, r_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Shapes from minimal samples with normals.

    Parameters
    ----------
    p, n : (C, k, 3) sample points and unit normals

    Returns
    -------
    params : (C, P) float64, valid : (C,) bool (consistent with its own samples)
    """
    c = len(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        if kind == "plane":
            nn, ln = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
            spread = np.maximum(np.linalg.norm(p[:, 1] - p[:, 0], axis=1),
                                np.linalg.norm(p[:, 2] - p[:, 0], axis=1))
            valid = ln > 1e-3 * spread ** 2
            params = np.column_stack([nn, np.einsum("ci,ci->c", nn, p[:, 0])])
        elif kind in ("sphere", "cylinder"):
            n0, n1 = n[:, 0], n[:, 1]
            p0, p1 = p[:, 0], p[:, 1]
            if kind == "cylinder":
                a, la = _unit(np.cross(n0, n1))
                valid = la > math.sin(math.radians(3.0))
                # Project onto the plane normal to the axis; the two normal lines meet there.
                p0 = p0 - np.einsum("ci,ci->c", p0, a)[:, None] * a
                p1 = p1 - np.einsum("ci,ci->c", p1, a)[:, None] * a
                n0, _ = _unit(n0 - np.einsum("ci,ci->c", n0, a)[:, None] * a)
                n1, _ = _unit(n1 - np.einsum("ci,ci->c", n1, a)[:, None] * a)
            w = p0 - p1
            b = np.einsum("ci,ci->c", n0, n1)
            d = np.einsum("ci,ci->c", n0, w)
            e = np.einsum("ci,ci->c", n1, w)
            den = 1.0 - b * b
            ok = den > 1e-6
            den = np.where(ok, den, 1.0)
            s = (b * e - d) / den
            t = (e - b * d) / den
            centre = 0.5 * (p0 + s[:, None] * n0 + p1 + t[:, None] * n1)
            r = 0.5 * (np.linalg.norm(p0 - centre, axis=1) + np.linalg.norm(p1 - centre, axis=1))
            if kind == "sphere":
                valid = ok
                params = np.column_stack([centre, r])
            else:
                valid &= ok
                params = np.column_stack([centre, a, r])
            valid &= (r > r_min) & (r < r_max)
        elif kind == "cone":
            b = np.einsum("cki,cki->ck", n, p)
            det = np.linalg.det(n)
            ok = np.abs(det) > 1e-3
            m = np.where(ok[:, None, None], n, np.eye(3))
            apex = np.linalg.solve(m, np.where(ok[:, None], b, 0.0)[..., None])[..., 0]
            u, _ = _unit(p - apex[:, None, :])
            ax, la = _unit(np.cross(u[:, 1] - u[:, 0], u[:, 2] - u[:, 0]))
            flip = np.einsum("cki,ci->c", u, ax) < 0
            ax[flip] *= -1
            ang = np.arccos(np.clip(np.einsum("cki,ci->ck", u, ax), -1, 1)).mean(axis=1)
            valid = ok & (la > 1e-6) & (ang > math.radians(4.0)) & (ang < math.radians(80.0))
            dist_apex = np.linalg.norm(p - apex[:, None, :], axis=2).max(axis=1)
            valid &= dist_apex < r_max
            params = np.column_stack([apex, ax, ang])
        else:
            raise InputError(f"unknown shape kind {kind!r}")
    params = np.where(np.isfinite(params), params, 0.0)
    valid &= np.all(np.isfinite(params), axis=1)
    if np.any(valid):
        # Every sample must lie on its own shape with a compatible normal.
        idx = np.nonzero(valid)[0]
        for j in range(p.shape[1]):
            dd, cc = _self_check(kind, params[idx], p[idx, j], n[idx, j])
            valid[idx] &= (dd < eps) & (cc > cos_a)
    return params[:c], valid


def _self_check(kind: str, params: np.ndarray, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and |cos| of one point (C, 3) per candidate (C, P) to that candidate."""
    d, c = _dist_normal(kind, params, p[:, None, :], n[:, None, :])
    return d[:, 0], c[:, 0]


def _frame(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector ``a`` to an orthonormal frame (written
    out: ``np.cross`` on two 3-vectors costs as much as a refit iteration on 1000 points)."""
    x, y, z = float(a[0]), float(a[1]), float(a[2])
    if abs(x) < 0.9:  # a x (1, 0, 0)
        u = np.array([0.0, z, -y])
    else:  # a x (0, 1, 0)
        u = np.array([-z, 0.0, x])
    u /= math.sqrt(u @ u)
    return u, np.array([y * u[2] - z * u[1], z * u[0] - x * u[2], x * u[1] - y * u[0]])


def _residual_jacobian(kind: str, params: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed residuals (M,) of a curved shape and their exact Jacobian (M, K) in a local
    parametrisation at ``params`` (see :func:`_local_step`): sphere (centre shift xyz,
    radius), cylinder (axis tilts along u, v; axis shifts along u, v; radius), cone (apex
    shift xyz; axis tilts along u, v; half-angle), with (a, u, v) the frame of the axis."""
    w = pts - params[:3]
    if kind == "sphere":
        d = np.sqrt(np.einsum("mi,mi->m", w, w))
        e = w / np.maximum(d, 1e-300)[:, None]
        return d - params[3], np.column_stack([-e, -np.ones(len(pts))])
    a = params[3:6]
    u, v = _frame(a)
    h = w @ a
    radial = w - h[:, None] * a
    rho = np.sqrt(np.einsum("mi,mi->m", radial, radial))
    e = radial / np.maximum(rho, 1e-300)[:, None]
    eu, ev = e @ u, e @ v
    if kind == "cylinder":
        # d rho / d axis-tilt = -h (e . t); d rho / d axis-point = -e
        return rho - params[6], np.column_stack([-h * eu, -h * ev, -eu, -ev, -np.ones(len(pts))])
    co, si = math.cos(params[6]), math.sin(params[6])
    along = h * co + rho * si
    jac = np.column_stack([-e * co + a * si, -eu * along, -ev * along, -along])
    return rho * co - h * si, jac


def _local_step(kind: str, params: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """The parameters after a step ``delta`` of :func:`_residual_jacobian`'s local
    parametrisation (axes renormalised)."""
    out = params.copy()
    if kind == "sphere":
        out[:3] += delta[:3]
        out[3] += delta[3]
        return out
    a = params[3:6]
    u, v = _frame(a)
    if kind == "cylinder":
        tilt, shift, last = delta[:2], delta[2:4], delta[4]
        out[:3] += shift[0] * u + shift[1] * v
    else:
        shift, tilt, last = delta[:3], delta[3:5], delta[5]
        out[:3] += shift
    axis = a + tilt[0] * u + tilt[1] * v
    out[3:6] = axis / np.linalg.norm(axis)
    out[6] += last
    return out


def _refit(kind: str, params: np.ndarray, pts: np.ndarray, iters: int = 8) -> np.ndarray:
    """Geometric least squares of one shape to points: a plane's eigenvector, else
    Levenberg-Marquardt on the orthogonal residuals with the exact Jacobian."""
    if kind == "plane":
        c = pts.mean(axis=0)
        d = pts - c
        n = np.linalg.eigh(np.einsum("mi,mj->ij", d, d))[1][:, 0]
        if n @ params[:3] < 0:
            n = -n
        return np.concatenate([n, [n @ c]])
    if len(pts) < 8:
        return params
    scale = float(np.linalg.norm(pts.std(axis=0))) or 1.0
    cur = np.asarray(params, np.float64).copy()
    r, jac = _residual_jacobian(kind, cur, pts)
    cost = r @ r
    lam = 1e-3
    for _ in range(iters):
        jtj = jac.T @ jac
        g = jac.T @ r
        improved = False
        delta = np.zeros(len(g))
        for _ in range(6):
            try:
                delta = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), g)
            except np.linalg.LinAlgError:
                break
            cand = _local_step(kind, cur, delta)
            rn, jn = _residual_jacobian(kind, cand, pts)
            cn = rn @ rn
            if np.isfinite(cn) and cn < cost:
                cur, r, jac, cost = cand, rn, jn, cn
                lam = max(lam / 10, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved or np.linalg.norm(delta) < 1e-9 * scale:
            break
    if kind == "cone":
        cur[6] = min(max(cur[6], 1e-3), math.pi / 2 - 1e-3)
    if kind in ("sphere", "cylinder"):
        cur[-1] = abs(cur[-1])
    return cur if np.all(np.isfinite(cur)) else params


# ---- neighbourhoods: the sensor grid or a k-nearest-neighbour graph ---------------------

# Grid neighbours for the graph: the 8-neighbourhood, each pair once.
_FORWARD4 = ((0, 1), (1, -1), (1, 0), (1, 1))
_FORWARD13 = tuple((i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                   if (i, j, k) > (0, 0, 0))


class _Topology:
    """Which points are neighbours: grid cells on organized scans, k nearest neighbours
    and voxels of the cluster epsilon otherwise."""

    def __init__(self, scan: Scan, cluster_eps: float, gap: int, knn: int = 8) -> None:
        self.points = scan.points
        self.organized = scan.is_organized
        self.gap = int(gap)
        self.cluster_eps = float(cluster_eps)
        if self.organized:
            h, w = scan.grid_shape
            self.h, self.w = h, w
            self.row = scan.grid_index // w
            self.col = scan.grid_index % w
            _, _, self.index = grid_image(scan)
        else:
            from scipy.spatial import cKDTree

            k = min(knn + 1, len(scan))
            _, nbr = cKDTree(scan.points).query(scan.points, k=k, workers=-1)
            self.nbr = np.asarray(nbr, np.int64).reshape(len(scan), k)[:, 1:]

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour pairs (i, j), each once: 8-connected grid cells, or k nearest neighbours."""
        if self.organized:
            h, w = self.h, self.w
            ii, jj = [], []
            for di, dj in _FORWARD4:
                a = self.index[0:h - di, max(0, -dj):w - max(0, dj)]
                b = self.index[di:h, max(0, dj):w - max(0, -dj)]
                ok = (a >= 0) & (b >= 0)
                ii.append(a[ok])
                jj.append(b[ok])
            return np.concatenate(ii), np.concatenate(jj)
        n, k = self.nbr.shape
        i = np.repeat(np.arange(n), k)
        j = self.nbr.ravel()
        keep = i < j
        return i[keep], j[keep]

    def graph_components(self, nodes: np.ndarray, ei: np.ndarray, ej: np.ndarray) -> np.ndarray:
        """Connected components (len(nodes),) of the graph on the points ``nodes`` with the
        edges (ei, ej) (point indices, from :meth:`edges`, both ends among ``nodes``).

        On grids the graph is drawn on an image of three times the resolution (a node at
        (3 r, 3 c), a kept edge as the two cells between its ends) and labelled by
        ``scipy.ndimage.label`` with 8-connectivity; only the two crossing diagonals of
        one 2 x 2 block, both kept, touch without sharing an end. Otherwise a sparse
        graph's components."""
        if len(nodes) == 0:
            return np.zeros(0, np.int64)
        if self.organized:
            from scipy import ndimage

            r, c = self.row[nodes], self.col[nodes]
            r0, c0 = r.min(), c.min()
            img = np.zeros((3 * (r.max() - r0) + 1, 3 * (c.max() - c0) + 1), bool)
            img[3 * (r - r0), 3 * (c - c0)] = True
            ra, ca = 3 * (self.row[ei] - r0), 3 * (self.col[ei] - c0)
            dr, dc = self.row[ej] - self.row[ei], self.col[ej] - self.col[ei]
            img[ra + dr, ca + dc] = True
            img[ra + 2 * dr, ca + 2 * dc] = True
            lab, _ = ndimage.label(img, structure=np.ones((3, 3), bool))
            return lab[3 * (r - r0), 3 * (c - c0)].astype(np.int64)
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = len(self.points)
        graph = coo_matrix((np.ones(len(ei), np.int8), (ei, ej)), shape=(n, n))
        _, comp = connected_components(graph, directed=False)
        return comp[nodes].astype(np.int64)

    def components(self, idx: np.ndarray) -> np.ndarray:
        """Connected-component labels (len(idx),) of the points ``idx``: 8-connected grid
        cells with gaps of up to ``gap`` cells bridged, or 26-connected voxels of edge
        ``cluster_eps``."""
        if len(idx) == 0:
            return np.zeros(0, np.int64)
        if self.organized:
            from scipy import ndimage

            r, c = self.row[idx], self.col[idx]
            g = self.gap
            r0, c0 = r.min() - g, c.min() - g
            mask = np.zeros((r.max() - r0 + g + 1, c.max() - c0 + g + 1), bool)
            mask[r - r0, c - c0] = True
            if g > 0:
                mask = ndimage.binary_dilation(mask, structure=np.ones((2 * g + 1, 2 * g + 1), bool))
            lab, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
            return lab[r - r0, c - c0].astype(np.int64)
        return _voxel_components(self.points[idx], self.cluster_eps)

    @classmethod
    def voxels(cls, points: np.ndarray, cluster_eps: float) -> "_Topology":
        """Connectivity by voxels only (no neighbour graph), for assigning every point of a
        down-sampled scan."""
        topo = cls.__new__(cls)
        topo.points, topo.organized, topo.gap, topo.cluster_eps = points, False, 0, float(cluster_eps)
        return topo

    def near(self, members: np.ndarray, others: np.ndarray) -> int:
        """How many of the points ``others`` (including ``members``) lie within two grid
        cells, or in the 27 voxels of edge ``cluster_eps`` around, of some member."""
        if len(members) == 0:
            return 0
        if self.organized:
            from scipy import ndimage

            r, c = self.row[members], self.col[members]
            r0, c0 = r.min() - 2, c.min() - 2
            mask = np.zeros((r.max() - r0 + 3, c.max() - c0 + 3), bool)
            mask[r - r0, c - c0] = True
            mask = ndimage.binary_dilation(mask, iterations=2)
            ro, co = self.row[others] - r0, self.col[others] - c0
            inside = (ro >= 0) & (ro < mask.shape[0]) & (co >= 0) & (co < mask.shape[1])
            return int(np.count_nonzero(mask[ro[inside], co[inside]]))
        lo = self.points[members].min(axis=0) - 2 * self.cluster_eps
        km = np.floor((self.points[members] - lo) / self.cluster_eps).astype(np.int64)
        ko = np.floor((self.points[others] - lo) / self.cluster_eps).astype(np.int64)
        dims = km.max(axis=0) + 3
        inside = np.all((ko >= 0) & (ko < dims), axis=1)
        ko = ko[inside]

        def key(k):
            return (k[:, 0] * dims[1] + k[:, 1]) * dims[2] + k[:, 2]

        shell = np.unique(np.concatenate([key(km + np.array(o)) for o in np.ndindex(3, 3, 3)]
                                         ) - key(np.ones((1, 3), np.int64))[0])
        return int(np.count_nonzero(np.isin(key(ko), shell)))

    def silhouette(self, members: np.ndarray, origin: np.ndarray, jump: float) -> float:
        """Organized scans: the share of the grid cells within two cells around the points
        ``members`` (inside the image, not members) that hold no point or a point whose
        range differs from the nearest member's by more than ``jump``: about 1 around an
        object standing out of the scene (a pipe's limbs), about 0 around a strip of a
        continuous surface (a crease)."""
        from scipy import ndimage

        r, c = self.row[members], self.col[members]
        r0, c0 = max(r.min() - 2, 0), max(c.min() - 2, 0)
        r1, c1 = min(r.max() + 3, self.h), min(c.max() + 3, self.w)
        mask = np.zeros((r1 - r0, c1 - c0), bool)
        mask[r - r0, c - c0] = True
        ring = ndimage.binary_dilation(mask, iterations=2) & ~mask
        if not np.any(ring):
            return 0.0
        _, (nr, nc) = ndimage.distance_transform_edt(~mask, return_indices=True)
        rr, cc = np.nonzero(ring)
        other = self.index[rr + r0, cc + c0]
        near = self.index[nr[rr, cc] + r0, nc[rr, cc] + c0]
        rng_near = np.linalg.norm(self.points[near] - origin, axis=1)
        rng_other = np.linalg.norm(self.points[np.maximum(other, 0)] - origin, axis=1)
        apart = (other < 0) | (np.abs(rng_other - rng_near) > jump)
        return float(np.mean(apart))

    def sampler(self, idx: np.ndarray, extent: float, spacing: float) -> "_GridSampler | _CellSampler":
        if self.organized:
            return _GridSampler(self.row[idx], self.col[idx])
        return _CellSampler(self.points[idx], extent, spacing)


def _voxel_components(pts: np.ndarray, cell: float) -> np.ndarray:
    """Components of points joined through 26-connected occupied voxels of edge ``cell``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    key3 = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64) + 1
    dims = key3.max(axis=0) + 2
    key = (key3[:, 0] * dims[1] + key3[:, 1]) * dims[2] + key3[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel()
    ux = uniq // (dims[1] * dims[2])
    uy = (uniq // dims[2]) % dims[1]
    uz = uniq % dims[2]
    a_list, b_list = [], []
    for dx, dy, dz in _FORWARD13:
        nk = ((ux + dx) * dims[1] + (uy + dy)) * dims[2] + (uz + dz)
        pos = np.searchsorted(uniq, nk)
        pos = np.minimum(pos, len(uniq) - 1)
        hit = uniq[pos] == nk
        a_list.append(np.nonzero(hit)[0])
        b_list.append(pos[hit])
    a = np.concatenate(a_list)
    b = np.concatenate(b_list)
    m = len(uniq)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    return comp[inv].astype(np.int64)


class _GridSampler:
    """Localized sampling on the sensor grid: further samples from square windows of
    radius 2, 4, 8, ... cells around the first (the grid's octree levels)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray) -> None:
        self.r0, self.c0 = rows.min(), cols.min()
        hh, ww = rows.max() - self.r0 + 1, cols.max() - self.c0 + 1
        self.img = np.full((hh, ww), -1, np.int64)
        self.rows = rows - self.r0
        self.cols = cols - self.c0
        self.img[self.rows, self.cols] = np.arange(len(rows))
        size = max(hh, ww)
        self.radii = np.array([2 ** (l + 1) for l in range(max(1, int(math.log2(max(size, 4)))))])
        self.levels = len(self.radii)

    def draw(self, seeds: np.ndarray, level: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        rad = self.radii[level]
        r = self.rows[seeds] + np.rint((rng.random(len(seeds)) * 2 - 1) * rad).astype(np.int64)
        c = self.cols[seeds] + np.rint((rng.random(len(seeds)) * 2 - 1) * rad).astype(np.int64)
        ok = (r >= 0) & (r < self.img.shape[0]) & (c >= 0) & (c < self.img.shape[1])
        out = np.full(len(seeds), -1, np.int64)
        out[ok] = self.img[r[ok], c[ok]]
        return out


class _CellSampler:
    """Localized sampling in unorganized clouds: further samples from the seed's cell of an
    octree-like grid hierarchy (cell edges extent / 2, / 4, ... down to a few spacings)."""

    def __init__(self, pts: np.ndarray, extent: float, spacing: float) -> None:
        lo = pts.min(axis=0)
        size = max(float(np.max(pts.max(axis=0) - lo)), spacing, 1e-12)
        cells = []
        edge = size / 2
        while edge >= 4 * spacing or not cells:
            cells.append(edge)
            edge /= 2
            if len(cells) >= 12:
                break
        self.levels = len(cells)
        n = len(pts)
        self.order = np.empty((self.levels, n), np.int64)
        self.start = np.empty((self.levels, n), np.int64)
        self.stop = np.empty((self.levels, n), np.int64)
        for l, e in enumerate(cells):
            k3 = np.floor((pts - lo) / e).astype(np.int64)
            dims = k3.max(axis=0) + 1
            key = (k3[:, 0] * dims[1] + k3[:, 1]) * dims[2] + k3[:, 2]
            order = np.argsort(key, kind="stable")
            sk = key[order]
            self.order[l] = order
            self.start[l] = np.searchsorted(sk, key, "left")
            self.stop[l] = np.searchsorted(sk, key, "right")

    def draw(self, seeds: np.ndarray, level: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        st = self.start[level, seeds]
        span = self.stop[level, seeds] - st
        pick = st + np.minimum((rng.random(len(seeds)) * span).astype(np.int64), span - 1)
        return self.order[level, pick]


# ---- region growing ---------------------------------------------------------------------

def region_grow(scan: Scan, pre: Preprocessed | None = None, *, angle: float = math.radians(12.0),
                max_curvature: float | None = None, min_points: int = 1,
                topology: _Topology | None = None) -> np.ndarray:
    """Smooth regions: connected components of the neighbour graph on normals and curvature.

    Two neighbours (grid cells, or k nearest neighbours) join when both have a normal
    (and curvature at most ``max_curvature``, if given), their normals differ by less than
    ``angle`` and no depth jump lies between them (six local spacings, the jump gate of
    preprocessing). Outliers belong to no region.

    Parameters
    ----------
    scan : Scan
    pre : Preprocessed, optional
        From :func:`worldmodel.preprocess.preprocess` (computed if not given).
    angle : float, radians
    max_curvature : float, optional
        Largest surface variation of a growing point; default none (small cylinders are
        curved at the scale of a normal's window, creases are cut by ``angle``).
    min_points : int
        Regions smaller than this are dropped (label -1).

    Returns
    -------
    (N,) int64 region id per point (0 = largest region), -1 for none
    """
    pre = preprocess(scan) if pre is None else pre
    topo = _Topology(scan, 3 * pre.spacing, 1) if topology is None else topology
    n = len(scan)
    ok = pre.normal_valid.copy()
    if max_curvature is not None:
        ok &= pre.curvature <= float(max_curvature)
    local = pre.spacing_at(scan.points, scan.viewpoint[:3]) * np.ones(n)
    if topo.organized:
        i, j = _grid_smooth_edges(topo, scan.points, pre.normals, ok, local, math.cos(angle))
    else:
        i, j = topo.edges()
        keep = ok[i] & ok[j]
        i, j = i[keep], j[keep]
        keep = np.einsum("ij,ij->i", pre.normals[i], pre.normals[j]) >= math.cos(angle)
        i, j = i[keep], j[keep]
        diff = scan.points[i] - scan.points[j]
        keep = np.einsum("ij,ij->i", diff, diff) <= (6.0 * local[i]) ** 2
        i, j = i[keep], j[keep]
    nodes = np.nonzero(ok)[0]
    comp = np.full(n, -1, np.int64)
    comp[nodes] = topo.graph_components(nodes, i, j)
    return _relabel_by_size(comp, min_points)


def _grid_smooth_edges(topo: _Topology, points: np.ndarray, normals: np.ndarray, ok: np.ndarray,
                       local: np.ndarray, cos_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Region growing's edges on a grid: 8-neighbour pairs (each once) of usable points
    whose normals differ by less than the angle and that are within six local spacings,
    tested on shifted images (slices, not gathers of every edge's ends)."""
    h, w = topo.h, topo.w
    index = np.where(topo.index >= 0, topo.index, 0)
    valid = (topo.index >= 0) & ok[index]
    nimg, pimg, limg = normals[index], points[index], (6.0 * local[index]) ** 2
    ii, jj = [], []
    for di, dj in _FORWARD4:
        sa = (slice(0, h - di), slice(max(0, -dj), w - max(0, dj)))
        sb = (slice(di, h), slice(max(0, dj), w - max(0, -dj)))
        keep = valid[sa] & valid[sb]
        keep &= np.einsum("hwk,hwk->hw", nimg[sa], nimg[sb]) >= cos_angle
        d = pimg[sa] - pimg[sb]
        keep &= np.einsum("hwk,hwk->hw", d, d) <= limg[sa]
        ii.append(index[sa][keep])
        jj.append(index[sb][keep])
    return np.concatenate(ii), np.concatenate(jj)


def _default_max_curvature(pre: Preprocessed) -> float:
    c = pre.curvature[pre.normal_valid]
    return float(5.0 * np.median(c)) if len(c) else 1.0


def _relabel_by_size(labels: np.ndarray, min_points: int) -> np.ndarray:
    """Ids 0, 1, ... by decreasing size; groups smaller than ``min_points`` become -1."""
    out = np.full(len(labels), -1, np.int64)
    ok = labels >= 0
    if not np.any(ok):
        return out
    uniq, inv, counts = np.unique(labels[ok], return_inverse=True, return_counts=True)
    order = np.lexsort((uniq, -counts))
    rank = np.empty(len(uniq), np.int64)
    rank[order] = np.arange(len(uniq))
    new = rank[inv.ravel()]
    new[counts[inv.ravel()] < min_points] = -1
    out[ok] = new
    return out


# ---- the detector -----------------------------------------------------------------------

@dataclass
class _Found:
    kind: str | None  # None: a smooth region that one general quadric explains
    params: np.ndarray
    members: np.ndarray  # global point indices


@dataclass
class _Context:
    points: np.ndarray
    normals: np.ndarray
    eps: np.ndarray  # (N,) inlier distance per point, metres
    cos_a: float
    tau: int
    r_min: float
    r_max: float
    p_miss: float
    kinds: tuple[str, ...]
    topo: _Topology
    spacing: float
    extent: float
    min_coverage: float = 0.6
    origin: np.ndarray | None = None  # the sensor's position
    subset: int = 2000
    batch: int = 200
    exact_per_round: int = 3


def _draws_needed(size: float, alive: int, k: int, p_miss: float) -> int:
    """Candidates of a kind with k-point samples needed so that a shape of ``size`` points
    among ``alive`` would have been sampled with probability 1 - p_miss.

    A sample hits the shape when its first point does (size / alive) and each further,
    locally drawn point stays on it (taken as 1/2, and 1/2 for the level of locality),
    Schnabel et al.'s conservative estimate."""
    p = min(1.0, size / max(alive, 1)) * 0.5 ** k
    if p >= 1.0:
        return 1
    return int(math.ceil(math.log(p_miss) / math.log1p(-p)))


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r))) if len(r) else 0.0


def _bounds(hits: np.ndarray, n_alive: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Two-sigma bounds of a shape's size from its hits on a random subset of m points."""
    spread = 2 * np.sqrt(hits) + 1
    return (hits - spread) * n_alive / m, (hits + spread) * n_alive / m


class _RegionDetector:
    """Efficient RANSAC inside one smooth region (local indices 0..n-1)."""

    def __init__(self, ctx: _Context, ridx: np.ndarray, ei: np.ndarray, ej: np.ndarray,
                 rng: np.random.Generator) -> None:
        self.ctx = ctx
        self.ridx = ridx
        self.p = ctx.points[ridx]
        self.n = ctx.normals[ridx]
        self.ei, self.ej = ei, ej
        self.rng = rng
        self.alive = np.ones(len(ridx), bool)
        self.sampler = ctx.topo.sampler(ridx, ctx.extent, ctx.spacing)
        self.eps = ctx.eps[ridx]
        self.origin = self.p.mean(axis=0)
        self.p32 = (self.p - self.origin).astype(np.float32)
        self.n32 = self.n.astype(np.float32)
        self.rough: list[np.ndarray] = []
        self.taken = np.zeros(len(ridx), bool)
        self.calibrated = False

    # -- candidates --
    def _generate(self, kind: str, count: int, alive_idx: np.ndarray) -> np.ndarray:
        k = _SAMPLE_SIZE[kind]
        rng = self.rng
        seeds = alive_idx[rng.integers(len(alive_idx), size=count)]
        level = rng.integers(self.sampler.levels, size=count)
        idx = [seeds]
        ok = np.ones(count, bool)
        for _ in range(k - 1):
            o = self.sampler.draw(seeds, level, rng)
            ok &= o >= 0
            o = np.where(ok, o, 0)
            ok &= self.alive[o]
            for prev in idx:
                ok &= o != prev
            idx.append(o)
        if not np.any(ok):
            return np.zeros((0, _NPARAMS[kind]))
        sel = np.stack(idx, axis=1)[ok]
        c = self.ctx
        eps = float(np.median(self.eps[sel[:, 0]]))
        params, valid = _solve_minimal(kind, self.p[sel], self.n[sel], eps, c.cos_a, c.r_min, c.r_max)
        return params[valid]

    def _score(self, kind: str, params: np.ndarray, sub: np.ndarray) -> np.ndarray:
        """Inliers of each candidate among the points ``sub``. Single precision is plenty
        for a score (centred coordinates, micrometre rounding) and twice as fast."""
        hits = np.zeros(len(params))
        step = max(1, 1_000_000 // max(len(sub), 1))
        ps, ns = self.p32[sub], self.n32[sub]
        es = self.eps[sub].astype(np.float32)
        shifted = _shift_params(kind, params, self.origin).astype(np.float32)
        for s in range(0, len(params), step):
            d, c = _dist_normal(kind, shifted[s:s + step], ps, ns, centre=False)
            hits[s:s + step] = np.count_nonzero((d < es) & (c > self.ctx.cos_a), axis=1)
        return hits

    # -- exact evaluation: largest connected component of the inliers, refitted --
    def _inliers(self, kind: str, params: np.ndarray, alive_idx: np.ndarray) -> np.ndarray:
        # single precision on centred coordinates, as for scores
        d, c = _dist_normal(kind, _shift_params(kind, params[None], self.origin).astype(np.float32),
                            self.p32[alive_idx], self.n32[alive_idx], centre=False)
        return alive_idx[(d[0] < self.eps[alive_idx]) & (c[0] > self.ctx.cos_a)]

    def _component(self, inl: np.ndarray) -> np.ndarray:
        if len(inl) < self.ctx.tau:
            return inl[:0]
        comp = self.ctx.topo.components(self.ridx[inl])
        counts = np.bincount(comp)
        return inl[comp == np.argmax(counts)]

    def exact(self, kind: str, params: np.ndarray, alive_idx: np.ndarray
              ) -> tuple[int, np.ndarray, np.ndarray]:
        """Size, members (local) and refitted parameters of a candidate; size 0 when its
        largest component is below the minimum support or does not cover its footprint
        (a band where a rough surface crosses the shape)."""
        members = self._component(self._inliers(kind, params, alive_idx))
        # refit and re-collect while the support still grows (a rough minimal-sample
        # candidate converges onto its surface in a few rounds)
        for _ in range(4):
            if len(members) < self.ctx.tau:
                break
            fit_idx = members if len(members) <= 1000 else self.rng.choice(members, 1000, replace=False)
            new = _refit(kind, params, self.p[fit_idx])
            if not _plausible(kind, new, self.ctx):
                break
            grown = self._component(self._inliers(kind, new, alive_idx))
            if len(grown) < len(members):
                break
            params, previous, members = new, len(members), grown
            if len(members) < 1.05 * previous:
                break
        if len(members) < self.ctx.tau:
            return 0, members, params
        if self._coverage(members) < self.ctx.min_coverage:
            # a band where a rough surface crosses the shape: those points hold no
            # primitive of this kind worth sampling again (assignment may still claim them)
            self.rough.append(members)
            return 0, members, params
        return len(members), members, params

    def noise_ratio(self, kind: str, params: np.ndarray) -> float:
        """Robust spread of the residuals of this region's points near a shape, in units of
        the preprocessing noise estimate: about 1 for white sensor noise, more where the
        noise is correlated (stereo), which a normal's small window does not see."""
        d, c = _dist_normal(kind, params[None], self.p, self.n)
        e = self.eps
        near = (d[0] < 4 * e) & (c[0] > self.ctx.cos_a)
        if np.count_nonzero(near) < 20:
            return 1.0
        r = _signed_residual(kind, params, self.p[near]) / (e[near] / 3.0)
        return 1.4826 * float(np.median(np.abs(r - np.median(r))))

    def _coverage(self, members: np.ndarray) -> float:
        """Share of the region's points near the members (two grid cells or one cluster
        voxel), other than those of shapes already extracted, that are members: ~1 on a
        real surface, low on a band where a rough surface crosses a shape."""
        near = self.ctx.topo.near(self.ridx[members], self.ridx[~self.taken])
        return len(members) / max(near, len(members))

    def _simpler(self, kind: str, params: np.ndarray, members: np.ndarray, alive_idx: np.ndarray
                 ) -> tuple[str, np.ndarray, np.ndarray]:
        """Parsimony: a plane (or a cylinder for a cone) that explains about as many points
        about as closely wins."""
        rms = _rms(_signed_residual(kind, params, self.p[members]))
        if kind == "sphere":
            # a band of a large cylinder also looks like a sphere locally: the cylinder
            # whose axis the members' normals are perpendicular to may explain more
            init = _cylinder_from_normals(self.p[members], self.n[members])
            if init is not None and _plausible("cylinder", init, self.ctx):
                size, mem, par = self.exact("cylinder", init, alive_idx)
                if size > 1.02 * len(members):
                    kind, params, members = "cylinder", par, mem
                    rms = _rms(_signed_residual(kind, params, self.p[members]))
        for simple in _SIMPLER.get(kind, ()):
            init = _simple_init(simple, kind, params, self.p[members])
            if init is None:
                continue
            size, mem, par = self.exact(simple, init, alive_idx)
            if size == 0 or _rms(_signed_residual(simple, par, self.p[mem])) > 1.25 * rms:
                continue
            if size >= 0.9 * len(members):
                return simple, par, mem
            # what the curved shape gains over the simpler one is a band of a rough
            # surface beside it (a plate's edge on vermiculite), not more of a surface
            gain = np.setdiff1d(members, mem)
            if size >= 0.5 * len(members) and self._coverage(gain) < self.ctx.min_coverage:
                return simple, par, mem
        return kind, params, members

    def run(self, calibrate: bool = False) -> list[_Found]:
        """Detect shapes. With ``calibrate``, the first plane found (planes fit exactly, so
        their residuals are noise) rescales every point's epsilon by its
        :meth:`noise_ratio` (clamped to [1, 3]) before it is extracted; ``calibrated``
        tells whether that happened."""
        ctx = self.ctx
        found: list[_Found] = []
        kinds = ctx.kinds
        draws = dict.fromkeys(kinds, 0)
        # pool entries: kind, params, score (lower bound, or exact size), exact?, members
        pool: list[tuple[str, np.ndarray, float, bool, np.ndarray | None]] = []
        if "cylinder" in kinds:
            thin = self._thin_cylinder()
            if thin is not None:
                found.append(thin)
                self._prune()
        alive_idx = np.nonzero(self.alive)[0]
        sub = self._subset(alive_idx)
        best_exact = 0
        for _ in range(1000):
            n_alive = len(alive_idx)
            if n_alive < ctx.tau:
                break
            # evaluate exactly, best first, the candidates that may beat the best exact one
            for _ in range(ctx.exact_per_round):
                cand = [(e, i) for i, (_, _, e, ex, _) in enumerate(pool) if not ex and e > best_exact]
                if not cand:
                    break
                _, i = max(cand)
                kind, params, _, _, _ = pool[i]
                size, members, params = self.exact(kind, params, alive_idx)
                pool[i] = (kind, params, float(size), True, members)
                best_exact = max(best_exact, size)
            pool = [t for t in pool if not (t[3] and t[2] < ctx.tau)]
            if self.rough:
                for band in self.rough:
                    self.alive[band] = False
                self.rough = []
                n_before = n_alive
                self._prune()
                alive_idx = np.nonzero(self.alive)[0]
                n_alive = len(alive_idx)
                keep = n_alive / max(n_before, 1)
                draws = {k: int(v * keep) for k, v in draws.items()}
                sub = self._subset(alive_idx)
                pool = self._rescore(pool, sub, n_alive) if n_alive else []
                best_exact = max([e for (_, _, e, ex, _) in pool if ex], default=0)
                if n_alive < ctx.tau:
                    break
            target = max(best_exact, ctx.tau)
            need = {k: _draws_needed(target, n_alive, _SAMPLE_SIZE[k], ctx.p_miss) - draws[k] for k in kinds}
            pending = any(not ex and e > best_exact for (_, _, e, ex, _) in pool)
            if all(v <= 0 for v in need.values()) and not pending:
                if best_exact < ctx.tau:
                    break
                # a larger shape would have been found by now: extract the best one
                i = int(np.argmax([e if ex else -1.0 for (_, _, e, ex, _) in pool]))
                kind, params, _, _, members = pool.pop(i)
                kind, params, members = self._simpler(kind, params, members, alive_idx)
                if calibrate and kind == "plane":
                    calibrate = False
                    self.calibrated = True
                    ratio = min(max(self.noise_ratio(kind, params), 1.0), 3.0)
                    if ratio > 1.05:
                        ctx.eps *= ratio
                        self.eps = ctx.eps[self.ridx]
                        size, mem, par = self.exact(kind, params, alive_idx)
                        if size >= len(members):
                            members, params = mem, par
                found.append(_Found(kind, params, self.ridx[members]))
                self.alive[members] = False
                self.taken[members] = True
                self._prune()
                # Earlier samples count for the points still alive only in proportion:
                # their first points were drawn from the old alive set.
                keep = np.count_nonzero(self.alive) / max(n_alive, 1)
                draws = {k: int(v * keep) for k, v in draws.items()}
                alive_idx = np.nonzero(self.alive)[0]
                sub = self._subset(alive_idx)
                pool = self._rescore(pool, sub, len(alive_idx))
                best_exact = 0
                continue
            for kind in kinds:
                if need[kind] <= 0:
                    continue
                b = int(min(max(need[kind], 32), ctx.batch))
                params = self._generate(kind, b, alive_idx)
                draws[kind] += b
                if len(params) == 0:
                    continue
                hits = self._score(kind, params, sub)
                lower, upper = _bounds(hits, n_alive, len(sub))
                for j in np.nonzero(upper >= ctx.tau)[0]:
                    pool.append((kind, params[j], float(lower[j]), False, None))
            if len(pool) > 200:
                pool.sort(key=lambda t: -t[2])
                pool = pool[:200]
        return found

    def _thin_cylinder(self) -> _Found | None:
        """A pipe only a few grid cells across, which sampling misses: the normals of a
        window wider than the pipe are smeared (their error is of the order of the angle
        the pipe turns across one cell). Before sampling, on organized scans, a region
        that is elongated and narrow gets a cylinder fitted to all of it (axis: its
        principal direction; circle: a linear fit across), judged by distance alone, and
        kept when it is thin, explains nearly all of the region, stands out of the scene
        (:meth:`_Topology.silhouette`) and a plane does not explain it as well."""
        ctx = self.ctx
        pts = self.p
        m = len(pts)
        if not ctx.topo.organized or m < ctx.tau:
            return None
        c0 = pts.mean(axis=0)
        cov = np.einsum("mi,mj->ij", pts - c0, pts - c0) / m
        var, vecs = np.linalg.eigh(cov)
        vt = vecs[:, ::-1].T
        # elongated, and no wider (spread across its axis) than a thin pipe
        if var[2] < 9.0 * var[1] or var[1] > (10.0 * ctx.spacing) ** 2:
            return None
        x, y = (pts - c0) @ vt[1], (pts - c0) @ vt[2]
        sol, *_ = np.linalg.lstsq(np.column_stack([2 * x, 2 * y, np.ones_like(x)]), x * x + y * y, rcond=None)
        r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
        if not r2 > 0:
            return None
        init = np.concatenate([c0 + sol[0] * vt[1] + sol[1] * vt[2], vt[0], [math.sqrt(r2)]])
        fit = pts if m <= 2000 else pts[self.rng.choice(m, 2000, replace=False)]
        params = _refit("cylinder", init, fit, iters=30)
        if not _plausible("cylinder", params, ctx) or not _thin("cylinder", params, ctx):
            return None
        eps = self.eps
        d, _ = _dist_normal("cylinder", params[None], pts, None)
        members = self._component(np.nonzero(d[0] < eps)[0])
        if len(members) < max(ctx.tau, 0.9 * m) or self._coverage(members) < ctx.min_coverage:
            return None
        # a pipe stands out of the scene, its limbs against what lies behind; a strip
        # along a crease between two surfaces that the window smeared does not
        if ctx.topo.silhouette(self.ridx[members], ctx.origin, 2.0 * ctx.topo.cluster_eps) < 0.5:
            return None
        # parsimony as in _simpler: a plane about as good wins (and is left to sampling)
        plane = _simple_init("plane", "cylinder", params, pts)
        rp = _signed_residual("plane", plane, pts)
        if (np.count_nonzero(np.abs(rp) < eps) >= 0.9 * len(members)
                and _rms(rp) <= 1.25 * _rms(_signed_residual("cylinder", params, self.p[members]))):
            return None
        self.alive[members] = False
        self.taken[members] = True
        return _Found("cylinder", params, self.ridx[members])

    def _subset(self, alive_idx: np.ndarray) -> np.ndarray:
        if len(alive_idx) <= self.ctx.subset:
            return alive_idx
        return np.sort(self.rng.choice(alive_idx, self.ctx.subset, replace=False))

    def _rescore(self, pool, sub: np.ndarray, n_alive: int):
        out = []
        if len(sub) == 0:
            return out
        for kind in self.ctx.kinds:
            items = [t for t in pool if t[0] == kind]
            if not items:
                continue
            params = np.stack([t[1] for t in items])
            hits = self._score(kind, params, sub)
            lower, upper = _bounds(hits, n_alive, len(sub))
            out.extend((kind, params[j], float(lower[j]), False, None)
                       for j in np.nonzero(upper >= self.ctx.tau)[0])
        return out

    def _prune(self) -> None:
        """Drop alive points in smooth pieces too small to hold a shape."""
        alive = np.nonzero(self.alive)[0]
        if len(alive) == 0:
            return
        keep = self.alive[self.ei] & self.alive[self.ej]
        comp = self.ctx.topo.graph_components(self.ridx[alive], self.ridx[self.ei[keep]], self.ridx[self.ej[keep]])
        counts = np.bincount(comp)
        self.alive[alive[counts[comp] < self.ctx.tau]] = False


_NPARAMS = {"plane": 4, "sphere": 4, "cylinder": 7, "cone": 7}


def _thin(kind: str, params: np.ndarray, ctx: _Context) -> bool:
    """A cylinder of at most 10 spacings' radius: a few grid cells across, where the
    normals are too smeared to test inliers by (distance alone decides)."""
    return kind == "cylinder" and params[6] <= 10.0 * ctx.spacing


def _plausible(kind: str, params: np.ndarray, ctx: _Context) -> bool:
    if not np.all(np.isfinite(params)):
        return False
    if kind == "sphere":
        return ctx.r_min < params[-1] < ctx.r_max
    if kind == "cylinder":
        # fitted to a whole thin piece, a pipe may be as thin as about one spacing
        # (minimal samples need the radius r_min for their normals to tell)
        return 0.5 * ctx.r_min < params[-1] < ctx.r_max
    if kind == "cone":
        return math.radians(2.0) < params[6] < math.radians(85.0)
    return True


def _cylinder_from_normals(pts: np.ndarray, nrm: np.ndarray) -> np.ndarray | None:
    """A cylinder through points with normals: the axis is the direction the normals are
    most perpendicular to (smallest eigenvector of their scatter), the circle a linear
    (Kasa) fit in the plane across it."""
    if len(pts) < 10:
        return None
    axis = np.linalg.eigh(np.einsum("mi,mj->ij", nrm, nrm))[1][:, 0]
    u, v = _frame(axis)
    c0 = pts.mean(axis=0)
    x, y = (pts - c0) @ u, (pts - c0) @ v
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, x * x + y * y, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    if not r2 > 0:
        return None
    centre = c0 + sol[0] * u + sol[1] * v
    return np.concatenate([centre, axis, [math.sqrt(r2)]])


def _simple_init(simple: str, kind: str, params: np.ndarray, pts: np.ndarray) -> np.ndarray | None:
    if simple == "plane":
        c = pts.mean(axis=0)
        d = pts - c
        n = np.linalg.eigh(np.einsum("mi,mj->ij", d, d))[1][:, 0]
        return np.concatenate([n, [n @ c]])
    if simple == "cylinder" and kind == "cone":
        a = params[3:6]
        v = pts - params[:3]
        h = np.einsum("mi,i->m", v, a)
        rho = np.linalg.norm(v - np.outer(h, a), axis=1)
        return np.concatenate([params[:3], a, [float(np.median(rho))]])
    return None


# ---- smooth regions that are one general quadric ----------------------------------------

def _quadric_fit(pts: np.ndarray, sample: int = 5000, rng: np.random.Generator | None = None,
                 normals: np.ndarray | None = None, cos_a: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic quadric through points (least squares with unit coefficient norm on the
    centred, scaled design matrix of at most ``sample`` of them) and the Sampson distances
    (M,) of all the points to it, metres. With ``normals``, points whose normal is more
    than ``acos(cos_a)`` off the quadric's gradient get an infinite distance."""
    c = pts.mean(axis=0)
    scale = float(np.sqrt(((pts - c) ** 2).sum(axis=1).mean())) or 1.0
    x, y, z = ((pts - c) / scale).T
    design = np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * z * x, 2 * x * y, 2 * x, 2 * y, 2 * z,
                              np.ones_like(x)])
    fit = design
    if len(design) > sample:
        rng = np.random.default_rng(0) if rng is None else rng
        fit = design[rng.choice(len(design), sample, replace=False)]
    # the smallest eigenvector of the 10 x 10 scatter matrix (data centred and scaled)
    q = np.linalg.eigh(np.einsum("mi,mj->ij", fit, fit))[1][:, 0]
    a, b, cc, f, g, h, u, v, w, _ = q
    grad = 2 * np.column_stack([a * x + h * y + g * z + u, h * x + b * y + f * z + v, g * x + f * y + cc * z + w])
    gnorm = np.maximum(np.linalg.norm(grad, axis=1), 1e-30)
    dist = np.abs(np.einsum("mi,i->m", design, q)) / gnorm * scale
    if normals is not None:
        cos = np.abs(np.einsum("mi,mi->m", grad, normals)) / gnorm
        dist[cos <= cos_a] = np.inf
    return q, dist


def _prefer_quadric(det: _RegionDetector, shapes: list[_Found]) -> _Found | None:
    """A smooth region that several primitives share out (or one explains poorly) but one
    general quadric explains: report it as one segment of kind None (parsimony: 9
    parameters against the primitives' sum). Two planes stay two planes (8 parameters)."""
    n = len(det.ridx)
    covered = sum(len(f.members) for f in shapes)
    params = sum(_NPARAMS[f.kind] for f in shapes)
    if len(shapes) >= 2:
        # fragments of one surface are one primitive, not a reason for a quadric
        shapes = _merge(shapes, det.ctx, det.rng)
        params = sum(_NPARAMS[f.kind] for f in shapes)
    several = len(shapes) >= 2 and params > 9
    poor = len(shapes) == 1 and shapes[0].kind != "plane" and covered < 0.8 * n
    # A smooth region no primitive explains (an elliptic paraboloid) is one quadric if
    # nearly all of it lies on one, normals included: clutter that a quadric's extra
    # freedom happens to follow does not pass that at three times the noise.
    bare = covered < 0.5 * n
    if not (several or poor or bare) or n < 20 or (bare and n < 2 * det.ctx.tau):
        return None
    _, dist = _quadric_fit(det.p, rng=det.rng, normals=det.n if bare else None, cos_a=det.ctx.cos_a)
    inl = dist < det.eps
    if np.mean(inl) < (0.95 if bare else 0.9):
        return None
    # and every primitive's points: a floor that is most of the region does not make a
    # quadric of the floor and the foot of a wall standing on it
    for f in shapes:
        if np.mean(inl[np.searchsorted(det.ridx, f.members)]) < 0.9:
            return None
    if poor:
        # compare like with like: the primitive's points by distance alone, as the quadric's
        d, _ = _dist_normal(shapes[0].kind, shapes[0].params[None], det.p, None)
        if np.count_nonzero(d[0] < det.eps) >= 0.9 * np.count_nonzero(inl):
            return None
    return _Found(None, np.zeros(0), det.ridx[inl])


# ---- merging fragments of one surface ---------------------------------------------------

def _compatible(a: _Found, b: _Found, eps: float) -> bool:
    pa, pb = a.params, b.params
    tol_angle = math.cos(math.radians(5.0))
    if a.kind == "plane":
        return abs(pa[:3] @ pb[:3]) > tol_angle
    if a.kind == "sphere":
        return (np.linalg.norm(pa[:3] - pb[:3]) < 4 * eps + 0.1 * pa[3]
                and abs(pa[3] - pb[3]) < 2 * eps + 0.1 * pa[3])
    if a.kind == "cylinder":
        if abs(pa[3:6] @ pb[3:6]) < tol_angle:
            return False
        v = pb[:3] - pa[:3]
        off = np.linalg.norm(v - (v @ pa[3:6]) * pa[3:6])
        return off < 4 * eps + 0.1 * pa[6] and abs(pa[6] - pb[6]) < 2 * eps + 0.1 * pa[6]
    if a.kind == "cone":
        return (abs(pa[3:6] @ pb[3:6]) > tol_angle and abs(pa[6] - pb[6]) < math.radians(5.0)
                and np.linalg.norm(pa[:3] - pb[:3]) < 10 * eps + 0.1 * np.linalg.norm(pa[:3]))
    return False


def _lies_on(piece: _Found, host: _Found, ctx: _Context) -> bool:
    """Do most of ``piece``'s points (a sample of 500) lie on ``host``'s surface?"""
    idx = piece.members[::max(1, len(piece.members) // 500)]
    d, c = _dist_normal(host.kind, host.params[None], ctx.points[idx], ctx.normals[idx])
    return bool(np.mean((d[0] < ctx.eps[idx]) & (c[0] > ctx.cos_a)) >= 0.8)


def _greedy_merge(shapes: list[_Found], join) -> list[_Found]:
    """Merge pairs, largest shapes first, while ``join(a, b)`` returns their merged shape
    (or None): after each merge the search starts again, the merged shape in a's place."""
    shapes = sorted(shapes, key=lambda f: -len(f.members))
    merged = True
    while merged:
        merged = False
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                new = join(shapes[i], shapes[j])
                if new is not None:
                    shapes[i] = new
                    del shapes[j]
                    merged = True
                    break
            if merged:
                break
    return shapes


def _merge(found: list[_Found], ctx: _Context, rng: np.random.Generator) -> list[_Found]:
    """Greedily merge primitives whose union one refitted primitive explains (coplanar
    patches split by an occluder, pieces of one pipe). Same-kind pairs need compatible
    parameters; a smaller piece of another kind must already lie on the larger one."""

    def join(a: _Found, b: _Found) -> _Found | None:
        if a.kind is None or b.kind is None:
            return None
        if a.kind == b.kind:
            eps = float(np.median(ctx.eps[np.concatenate([a.members[:100], b.members[:100]])]))
            if not _compatible(a, b, eps):
                return None
        else:
            # a piece detected as another kind (a band of a large cylinder found
            # as a sphere) joins a primitive that already runs through it
            if not _lies_on(b, a, ctx):
                if not _lies_on(a, b, ctx):
                    return None
                a, b = b, a
        union = np.concatenate([a.members, b.members])
        fit = union if len(union) <= 4000 else rng.choice(union, 4000, replace=False)
        params = _refit(a.kind, a.params, ctx.points[fit])
        if not _plausible(a.kind, params, ctx):
            return None
        d, c = _dist_normal(a.kind, params[None], ctx.points[union], ctx.normals[union])
        ok = (d[0] < ctx.eps[union]) & ((c[0] > ctx.cos_a) | _thin(a.kind, params, ctx))
        # each part must stay on the merged surface, not just the larger one
        na = np.count_nonzero(ok[:len(a.members)]) / len(a.members)
        nb = np.count_nonzero(ok[len(a.members):]) / len(b.members)
        return _Found(a.kind, params, union[ok]) if na >= 0.9 and nb >= 0.9 else None

    return _greedy_merge(found, join)


def _fragments(found: list[_Found], regions: np.ndarray, first: int, ctx: _Context,
               limit: int = 256) -> list[_Found]:
    """Pieces of the smooth regions too small to be searched (ids from ``first`` on),
    such as a post's face or a pipe's end cut off by what stands in front of them: each
    joins a primitive found in the scan that it lies on, or, if planar, groups with
    coplanar pieces into a new plane once together they reach the minimum support. Pieces
    below an eighth of the support, or on no primitive and not planar (90 % within
    epsilon), stay out. Distances decide, with the normals of most points compatible: on
    a face a few cells wide the window smears them.

    Returns ``found`` with the pieces added to their primitives, plus the new planes."""
    m_min = max(10, ctx.tau // 8)
    sel = np.nonzero(regions >= first)[0]
    if len(sel) == 0:
        return found
    order = np.argsort(regions[sel], kind="stable")
    sel = sel[order]
    bounds = np.searchsorted(regions[sel], np.arange(first, int(regions.max()) + 2))
    hosts: dict[str, list[int]] = {}
    for i, f in enumerate(found):
        if f.kind is not None:
            hosts.setdefault(f.kind, []).append(i)
    added: dict[int, list[np.ndarray]] = {}
    groups: list[tuple[np.ndarray, list[np.ndarray]]] = []  # plane, pieces
    for r in range(min(len(bounds) - 1, limit)):
        idx = sel[bounds[r]:bounds[r + 1]]
        if len(idx) < m_min:
            break  # regions come by decreasing size
        pts, nrm, eps = ctx.points[idx], ctx.normals[idx], ctx.eps[idx]
        best, host = 0.0, None
        for kind, members in hosts.items():
            d, c = _dist_normal(kind, np.stack([found[i].params for i in members]), pts, nrm)
            share = np.where(np.mean(c > ctx.cos_a, axis=1) >= 0.5, np.mean(d < eps, axis=1), 0.0)
            if share.max() > best:
                best, host = float(share.max()), members[int(np.argmax(share))]
        if best >= 0.9:
            added.setdefault(host, []).append(idx)
            continue
        plane = _refit("plane", np.array([0.0, 0.0, 1.0, 0.0]), pts)
        d, _ = _dist_normal("plane", plane[None], pts, None)
        if np.mean(d[0] < eps) < 0.9:
            continue
        if groups:
            d, c = _dist_normal("plane", np.stack([gp for gp, _ in groups]), pts, nrm)
            fits = np.nonzero((np.mean(d < eps, axis=1) >= 0.9) & (np.mean(c > ctx.cos_a, axis=1) >= 0.5))[0]
            if len(fits):
                g = int(fits[0])
                gp, members = groups[g]
                members.append(idx)
                groups[g] = (_refit("plane", gp, ctx.points[np.concatenate(members)]), members)
                continue
        groups.append((plane, [idx]))
    out = list(found)
    for i, pieces in added.items():
        out[i] = _Found(found[i].kind, found[i].params, np.concatenate([found[i].members, *pieces]))
    for gp, members in groups:
        union = np.concatenate(members)
        if len(members) >= 2 and len(union) >= ctx.tau:
            out.append(_Found("plane", gp, union))
    return out


def _grid_boxes_meet(topo: _Topology, a: np.ndarray, b: np.ndarray) -> bool:
    """Could the points ``a`` and ``b`` be within two grid cells (their bounding boxes)?"""
    ra, ca, rb, cb = topo.row[a], topo.col[a], topo.row[b], topo.col[b]
    return bool(ra.min() - 2 <= rb.max() and rb.min() - 2 <= ra.max()
                and ca.min() - 2 <= cb.max() and cb.min() - 2 <= ca.max())


def _close(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Do the point sets ``a`` and ``b`` come within ``gap`` of each other?"""
    if np.any(a.min(axis=0) - gap > b.max(axis=0)) or np.any(b.min(axis=0) - gap > a.max(axis=0)):
        return False
    from scipy.spatial import cKDTree

    small, large = (a, b) if len(a) <= len(b) else (b, a)
    d, _ = cKDTree(small).query(large, distance_upper_bound=gap)
    return bool(np.isfinite(d).any())


def _merge_quadrics(shapes: list[_Found], ctx: _Context, rng: np.random.Generator) -> list[_Found]:
    """Adjacent curved segments that one general quadric explains become one segment of
    kind None (parsimony: its 9 parameters against their sum): the two nappes of an
    elliptic cone found as two circular cones, a band of a hyperboloid found as a
    cylinder beside the rest of it. Planes stay out: a quadric through a plane and its
    neighbour is the two-plane class, which two planes describe with fewer parameters."""
    # pieces of one quadric may be apart by the band where normals fail (a cone's apex),
    # or neighbours in the image only (the far side of a hyperboloid seen past its rim)
    gap = 2.0 * ctx.topo.cluster_eps

    def join(a: _Found, b: _Found) -> _Found | None:
        if a.kind == "plane" or b.kind == "plane":
            return None
        if a.kind is not None and b.kind is not None and _NPARAMS[a.kind] + _NPARAMS[b.kind] <= 9:
            return None
        if (not _close(ctx.points[a.members], ctx.points[b.members], gap)
                and not (ctx.topo.organized and _grid_boxes_meet(ctx.topo, a.members, b.members)
                         and ctx.topo.near(a.members, b.members) > 0)):
            return None
        union = np.concatenate([a.members, b.members])
        _, dist = _quadric_fit(ctx.points[union], rng=rng, normals=ctx.normals[union], cos_a=ctx.cos_a)
        ok = dist < ctx.eps[union]
        na = len(a.members)
        if np.mean(ok[:na]) >= 0.9 and np.mean(ok[na:]) >= 0.9:
            return _Found(None, np.zeros(0), union[ok])
        return None

    return _greedy_merge(shapes, join)


# ---- assignment of every point ----------------------------------------------------------

def _assign(shapes: list[_Found], ctx: _Context, reliable: np.ndarray, topo: _Topology) -> np.ndarray:
    """Label every point with a primitive it lies on, or -1.

    Detected points keep their primitive. Any other point joins the nearest primitive
    whose surface it lies on: within epsilon, with a compatible normal where its normal is
    reliable (not on a crease or an edge), and connected to the primitive's detected
    points. Quadric segments (kind None) keep just their members."""
    n = len(ctx.points)
    labels = np.full(n, -1, np.int64)
    for s, f in enumerate(shapes):
        labels[f.members] = s
    free = np.nonzero(labels < 0)[0]
    best_d = np.full(len(free), np.inf)
    best_s = np.full(len(free), -1, np.int64)
    step = 1_000_000
    for s, f in enumerate(shapes):
        if f.kind is None:
            continue
        for a in range(0, len(free), step):
            idx = free[a:a + step]
            d, c = _dist_normal(f.kind, f.params[None], ctx.points[idx], ctx.normals[idx])
            d, c = d[0], c[0]
            ok = (d < ctx.eps[idx]) & ((c > ctx.cos_a) | ~reliable[idx]) & (d < best_d[a:a + step])
            best_d[a:a + step][ok] = d[ok]
            best_s[a:a + step][ok] = s
    for s, f in enumerate(shapes):
        cand = free[best_s == s]
        if f.kind is None or len(cand) == 0:
            continue
        idx = np.concatenate([f.members, cand])
        comp = topo.components(idx)
        seeded = np.zeros(comp.max() + 1, bool)
        seeded[comp[:len(f.members)]] = True
        joined = cand[seeded[comp[len(f.members):]]]
        labels[joined] = s
    return labels


# ---- the whole segmentation -------------------------------------------------------------

def segment_scan(scan: Scan, seed: int = 0, *, epsilon: float | None = None,
                 normal_angle: float = math.radians(25.0), min_points: int | None = None,
                 kinds: tuple[str, ...] = KINDS, p_miss: float = 0.01,
                 region_angle: float = math.radians(12.0), gap: int = 2,
                 cluster_epsilon: float | None = None, min_coverage: float = 0.6,
                 voxel: float | None = None, quadric_regions: bool = True,
                 preprocessed: Preprocessed | None = None,
                 merge_duplicates: bool = True, elbows: bool = True) -> Segmentation:
    """Segment a scan into primitive surfaces automatically.

    Parameters
    ----------
    scan : Scan
        Finite points; organized scans use their grid, others a k-d tree.
    seed : int
        Seeds every random choice (the result is deterministic for a seed).
    epsilon : float, metres, optional
        Distance threshold of an inlier, the same everywhere. Default: three times the
        preprocessing noise estimate at each point's range (at least a tenth of the
        local spacing), rescaled once by the residual spread of the first plane found
        (x1 to x3: correlated sensor noise such as stereo's).
    normal_angle : float, radians
        Largest angle between a point's normal and the surface normal of an inlier.
    min_points : int, optional
        Minimum support of a primitive. Default ``max(30, N / 500)``.
    kinds : tuple of str
        The primitive kinds to detect, from ``('plane', 'sphere', 'cylinder', 'cone')``.
    p_miss : float
        Stop when a shape of ``min_points`` would have been sampled with probability at
        least ``1 - p_miss``.
    region_angle : float, radians
        Region growing: largest normal difference between neighbours.
    gap : int
        Organized scans: grid cells of a hole bridged by the connectivity test.
    cluster_epsilon : float, metres, optional
        Unorganized scans: voxel edge of the connectivity test (default 3 spacings).
    min_coverage : float
        A primitive's points must make up this share of the region's points around them
        (two cells or one voxel): rough surfaces (vermiculite) cross a shape in bands.
    voxel : float, metres, optional
        Unorganized scans: detect on a voxel down-sampled copy, then assign every point.
    quadric_regions : bool
        Report a smooth region that one general quadric explains better than the
        primitives found in it as one segment of kind None.
    preprocessed : Preprocessed, optional
        Reuse a :func:`~worldmodel.preprocess.preprocess` result of this scan (then
        duplicates are not merged: the arrays describe every point).
    merge_duplicates : bool
        Merge exact duplicates (and, on unorganized scans, points closer than 2 % of the
        local spacing, :func:`~worldmodel.preprocess.find_duplicates`) before anything is
        estimated; they get their representative's label. Counted in ``duplicates``.
    elbows : bool
        Find each bend between two cylinders of one radius as one torus segment (kind
        ``"torus"``, :func:`worldmodel.elbows.find_elbows`).

    Returns
    -------
    Segmentation

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.scan import Scan
    >>> g = np.stack(np.meshgrid(np.arange(40.0), np.arange(40.0)), -1).reshape(-1, 2) * 0.01
    >>> pts = np.column_stack([g, np.zeros(len(g))]) + [0, 0, 1]
    >>> seg = segment_scan(Scan(points=np.concatenate([pts, pts])), seed=0)
    >>> seg.kinds, seg.duplicates, bool(np.all(seg.labels == 0))
    ({0: 'plane'}, 1600, True)
    """
    if merge_duplicates and preprocessed is None and len(scan):
        from .preprocess import find_duplicates

        t0 = time.perf_counter()
        dup = find_duplicates(scan.points, near=not scan.is_organized)
        t_dup = time.perf_counter() - t0
        if dup.count:
            seg = _segment_scan(scan.subset(dup.kept), seed, epsilon=epsilon, normal_angle=normal_angle,
                                min_points=min_points, kinds=kinds, p_miss=p_miss, region_angle=region_angle,
                                gap=gap, cluster_epsilon=cluster_epsilon, min_coverage=min_coverage,
                                voxel=voxel, quadric_regions=quadric_regions, elbows=elbows)
            rep = dup.representative
            shapes = {k: dataclasses.replace(v, inliers=int(np.count_nonzero(seg.labels[rep] == k)))
                      for k, v in seg.shapes.items()}
            return dataclasses.replace(
                seg, labels=seg.labels[rep], shapes=shapes, normals=seg.normals[rep],
                outliers=seg.outliers[rep], duplicates=dup.count,
                seconds={"duplicates": t_dup, **seg.seconds,
                         "total": seg.seconds.get("total", 0.0) + t_dup})
    return _segment_scan(scan, seed, epsilon=epsilon, normal_angle=normal_angle, min_points=min_points,
                         kinds=kinds, p_miss=p_miss, region_angle=region_angle, gap=gap,
                         cluster_epsilon=cluster_epsilon, min_coverage=min_coverage, voxel=voxel,
                         quadric_regions=quadric_regions, preprocessed=preprocessed, elbows=elbows)


def _segment_scan(scan: Scan, seed: int = 0, *, epsilon: float | None, normal_angle: float,
                  min_points: int | None, kinds: tuple[str, ...], p_miss: float, region_angle: float,
                  gap: int, cluster_epsilon: float | None, min_coverage: float, voxel: float | None,
                  quadric_regions: bool, preprocessed: Preprocessed | None = None,
                  elbows: bool = True) -> Segmentation:
    """:func:`segment_scan` on a scan without duplicates."""
    t_all = time.perf_counter()
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        raise InputError(f"kinds must be a non-empty subset of {KINDS}, got {kinds!r}")
    if not 0 < p_miss < 1:
        raise InputError(f"p_miss must be in (0, 1), got {p_miss}")
    if not 0 < normal_angle < math.pi / 2:
        raise InputError(f"normal_angle must be in (0, pi/2) radians, got {normal_angle}")
    if epsilon is not None and not epsilon > 0:
        raise InputError(f"epsilon must be positive, got {epsilon}")
    if min_points is not None and min_points < 3:
        raise InputError(f"min_points must be at least 3, got {min_points}")
    if gap < 0:
        raise InputError(f"gap must be >= 0, got {gap}")
    rng = np.random.default_rng(seed)
    n = len(scan)
    times: dict[str, float] = {}
    if n == 0:
        return Segmentation(np.zeros(0, np.int64), {}, {}, np.zeros((0, 3)), np.zeros(0, bool),
                            0.0, 0, {"total": 0.0})

    kept = None
    work = scan
    if voxel is None and not scan.is_organized and epsilon is None:
        from .preprocess import scan_line_gap

        # a cloud sampled in scan lines is segmented on a copy thinned to about the gap
        # between lines, where neighbourhoods reach across lines, and every point is
        # assigned afterwards: a pole's rings become one cylinder, not a stack of strips
        t0 = time.perf_counter()
        line_gap = scan_line_gap(scan.points, seed=seed)
        times["scan_lines"] = time.perf_counter() - t0
        if line_gap is not None:
            voxel = 0.7 * line_gap
    if voxel is not None and not scan.is_organized:
        from .preprocess import voxel_downsample

        kept = voxel_downsample(scan.points, voxel)
        work = scan.subset(kept)
    m = len(work)
    t0 = time.perf_counter()
    pre = preprocess(work, seed=seed) if preprocessed is None else preprocessed
    if len(pre.normals) != m:
        raise InputError("preprocessed arrays do not match the scan", scan.path)
    times["preprocess"] = time.perf_counter() - t0

    origin = np.asarray(scan.viewpoint[:3], float)
    spacing = pre.spacing if pre.spacing > 0 else max(pre.extent, 1e-3) / max(math.sqrt(m), 1.0)
    if epsilon is not None:
        eps = np.full(m, float(epsilon))
    else:
        eps = np.maximum(3.0 * pre.noise_at(work.points, origin),
                         0.1 * np.asarray(pre.spacing_at(work.points, origin)) * np.ones(m))
    tau = int(min_points) if min_points is not None else max(30, n // 500)
    c_eps = 3.0 * spacing if cluster_epsilon is None else float(cluster_epsilon)

    t0 = time.perf_counter()
    topo = _Topology(work, c_eps, gap)
    # all smooth regions, by decreasing size: those of the minimum support are searched for
    # primitives, the smaller ones may still be fragments of a plane cut up by occluders
    regions_all = region_grow(work, pre, angle=region_angle, min_points=1, topology=topo)
    sizes = np.bincount(regions_all[regions_all >= 0]) if np.any(regions_all >= 0) else np.zeros(0, np.int64)
    n_big = int(np.count_nonzero(sizes >= tau))
    regions = np.where(regions_all < n_big, regions_all, -1)
    times["regions"] = time.perf_counter() - t0

    eps_med = float(np.median(eps))
    ctx = _Context(points=work.points, normals=pre.normals, eps=eps, cos_a=math.cos(normal_angle),
                   tau=tau, r_min=max(2 * spacing, eps_med), r_max=max(pre.extent, 10 * eps_med),
                   p_miss=p_miss, kinds=tuple(kinds), topo=topo, spacing=spacing, extent=pre.extent,
                   min_coverage=float(min_coverage), origin=origin)

    t0 = time.perf_counter()
    found: list[_Found] = []
    n_regions = int(regions.max()) + 1 if np.any(regions >= 0) else 0
    if n_regions:
        from .progress import progress

        ei, ej = topo.edges()
        order = np.argsort(regions, kind="stable")
        bounds = np.searchsorted(regions[order], np.arange(-1, n_regions + 1))
        ri = regions[ei]
        same = (ri >= 0) & (ri == regions[ej])
        ei, ej, ri = ei[same], ej[same], ri[same]
        del same
        e_order = np.argsort(ri, kind="stable")
        e_i, e_j = ei[e_order], ej[e_order]
        e_bounds = np.searchsorted(ri[e_order], np.arange(n_regions + 1))
        del ei, ej, ri, e_order  # a large scan's edges are most of the memory here
        local = np.empty(m, np.int64)
        calibrate = epsilon is None
        for r in progress(range(n_regions), total=n_regions, desc="segment"):
            ridx = order[bounds[r + 1]:bounds[r + 2]]
            local[ridx] = np.arange(len(ridx))
            li = local[e_i[e_bounds[r]:e_bounds[r + 1]]]
            lj = local[e_j[e_bounds[r]:e_bounds[r + 1]]]
            det = _RegionDetector(ctx, ridx, li, lj, np.random.default_rng(rng.integers(2 ** 63)))
            shapes = det.run(calibrate=calibrate)
            calibrate = calibrate and not det.calibrated
            quad = _prefer_quadric(det, shapes) if quadric_regions else None
            found.extend([quad] if quad is not None else shapes)
    times["detect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    found = _fragments(found, regions_all, n_big, ctx)
    shapes = _merge(found, ctx, rng)
    if quadric_regions:
        shapes = _merge_quadrics(shapes, ctx, rng)
    if pre.quantization is not None:
        shapes = [f for f in shapes if not _one_depth_level(f.members, work.points, pre.quantization)]
    times["merge"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    reliable = pre.normal_valid & (pre.curvature <= _default_max_curvature(pre))
    if kept is None:
        labels = _assign(shapes, ctx, reliable, topo)
    else:
        labels = _assign_full(scan, kept, shapes, ctx)
    times["assign"] = time.perf_counter() - t0

    # a last geometric refit of every primitive on (a sample of) all its points
    t0 = time.perf_counter()
    for k, f in enumerate(shapes):
        if f.kind is None:
            continue
        idx = np.nonzero(labels == k)[0]
        if len(idx) >= 8:
            fit = idx if len(idx) <= 5000 else rng.choice(idx, 5000, replace=False)
            new = _refit(f.kind, f.params, work.points[fit] if kept is None else scan.points[fit])
            if _plausible(f.kind, new, ctx):
                f.params = new
    times["refit"] = time.perf_counter() - t0

    # segment ids by decreasing size; empty segments vanish
    final = _relabel_by_size(labels, 1)
    kinds_map: dict[int, str | None] = {}
    shape_map: dict[int, DetectedShape] = {}
    pts = scan.points
    for old, f in enumerate(shapes):
        sel = labels == old
        if not np.any(sel):
            continue
        new = int(final[np.argmax(sel)])
        kinds_map[new] = f.kind
        if f.kind is not None:
            res = _signed_residual(f.kind, f.params, pts[sel])
            shape_map[new] = DetectedShape(f.kind, f.params.copy(), int(sel.sum()),
                                           float(np.sqrt(np.mean(res ** 2))))
    times["total"] = time.perf_counter() - t_all
    normals, outliers = pre.normals, pre.outliers
    if kept is not None:
        normals = np.zeros((n, 3))
        normals[kept] = pre.normals
        outliers = np.zeros(n, bool)
        outliers[kept] = pre.outliers
    seg = Segmentation(labels=final, kinds=dict(sorted(kinds_map.items())),
                       shapes=dict(sorted(shape_map.items())), normals=normals, outliers=outliers,
                       epsilon=float(np.median(ctx.eps)), min_points=tau, seconds=times)
    if elbows:  # pipe elbows between two cylinders: one torus each (worldmodel.elbows)
        from .elbows import find_elbows

        t0 = time.perf_counter()
        seg = find_elbows(scan.points, seg, rng)
        seg.seconds["elbows"] = time.perf_counter() - t0
    return seg


def _one_depth_level(members: np.ndarray, points: np.ndarray, quant) -> bool:
    """Whether a shape's points lie on a single level of a quantized depth (their central
    90 % span less than half a level step): a depth layer, the quantization's artefact
    (a far floor seen as a staircase of flat steps facing the sensor), never a surface."""
    if len(members) < 3:
        return False
    pts = points[members]
    d = quant.depth(pts)
    lo, hi = np.percentile(d, [5, 95])
    return bool(hi - lo < 0.5 * float(np.median(quant.step_at(pts))))


def _assign_full(scan: Scan, kept: np.ndarray, shapes: list[_Found], ctx: _Context) -> np.ndarray:
    """Labels for every point of a down-sampled scan: primitives by distance (no normals)
    and voxel connectivity to their detected points; quadric segments keep their points."""
    eps = np.full(len(scan), float(np.median(ctx.eps)))
    full = _Context(points=scan.points, normals=np.zeros((len(scan), 3)), eps=eps, cos_a=ctx.cos_a,
                    tau=ctx.tau, r_min=ctx.r_min, r_max=ctx.r_max, p_miss=ctx.p_miss, kinds=ctx.kinds,
                    topo=ctx.topo, spacing=ctx.spacing, extent=ctx.extent)
    mapped = [_Found(f.kind, f.params, kept[f.members]) for f in shapes]
    topo = _Topology.voxels(scan.points, ctx.topo.cluster_eps)
    return _assign(mapped, full, np.zeros(len(scan), bool), topo)


def detected_primitive(shape: DetectedShape, points: np.ndarray, id: int = 0,
                       viewpoint: np.ndarray | None = None) -> Primitive:
    """The bounded primitive of a detected shape and its points.

    The detector's geometric least-squares parameters; extents as the fitting core bounds
    its primitives (a plane's polygon by the paper's sector algorithm, a cylinder's axis
    segment and a cone's range from projecting the points on the axis); orthogonal
    residuals of the points.

    Parameters
    ----------
    shape : DetectedShape
    points : (M, 3) float64, metres: the segment's points
    id : int
    viewpoint : (3,) float64, optional: plane normals are turned toward it

    Returns
    -------
    Primitive
    """
    from .fit import shapes as fit_shapes
    from .primitives import Cone, Cylinder, Sphere
    from .fit.plane import orient_normal, plane_primitive

    pts = np.asarray(points, dtype=np.float64)
    p = shape.params
    if shape.kind == "plane":
        n, o = orient_normal(p[:3], float(p[3]), np.zeros(3) if viewpoint is None else np.asarray(viewpoint)[:3])
        return plane_primitive(pts, n, o, id=id)
    r = _signed_residual(shape.kind, p, pts)
    kw = dict(id=id, inliers=len(pts), rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max()))
    if shape.kind == "sphere":
        return Sphere(center=p[:3], radius=float(p[3]), quadric_class="real_ellipsoid", **kw)
    if shape.kind == "cylinder":
        mid, height = fit_shapes.cylinder_extent(pts, p[:3], p[3:6])
        return Cylinder(center=mid, axis=p[3:6], radius=float(p[6]), height=height,
                        quadric_class="real_elliptic_cylinder", **kw)
    if shape.kind == "cone":
        axis, rng = fit_shapes.cone_extent(pts, p[:3], p[3:6])
        return Cone(apex=p[:3], axis=axis, half_angle=float(p[6]), range=rng, quadric_class="real_cone", **kw)
    if shape.kind == "torus":
        from .fit.torus import torus_angle_range
        from .primitives import Torus

        ref, span = torus_angle_range(pts, p[:3], p[3:6])
        return Torus(center=p[:3], axis=p[3:6], major_radius=float(p[6]), minor_radius=float(p[7]), ref=ref,
                     angle_range=span, **kw)
    raise InputError(f"unknown shape kind {shape.kind!r}")
