"""Robust estimation: local normals and noise, gross-outlier screening, and MSAC with
minimal samples for planes (3 points), spheres (4 points), cylinders (2 points with
normals) and cones (3 points with normals).

The seed paper reports that outliers make its least squares pick the wrong quadric; these
tools give the fits an inlier set to work on (see :mod:`worldmodel.fit.select`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import refine

MSAC_KINDS = ("plane", "sphere", "cylinder", "cone")
_SAMPLE = {"plane": 3, "sphere": 4, "cylinder": 2, "cone": 3}


def neighbourhoods(points: np.ndarray, k: int = 12) -> np.ndarray:
    """(N, k) indices of each point's k nearest other points."""
    from scipy.spatial import cKDTree

    k = min(k, len(points) - 1)
    _, idx = cKDTree(points).query(points, k=k + 1)
    return idx[:, 1:]


def local_geometry(points: np.ndarray, k: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: unit normal of its neighbourhood (N, 3), the neighbourhood's thickness
    (sqrt of the smallest covariance eigenvalue, (N,)) and the point's own distance to the
    neighbours' plane (N,)."""
    idx = neighbourhoods(points, k)
    nb = points[idx]
    c = nb.mean(axis=1)
    d = nb - c[:, None]
    # batched matrix products: several times faster than einsum on (N, k, 3) stacks
    cov = np.matmul(d.transpose(0, 2, 1), d) / idx.shape[1]
    lam, vec = np.linalg.eigh(cov)
    normals = vec[:, :, 0]
    thick = np.sqrt(np.maximum(lam[:, 0], 0.0))
    own = np.abs(np.einsum("ni,ni->n", points - c, normals))
    return normals, thick, own


def noise_scale(thickness: np.ndarray) -> float:
    """A robust noise level (metres) from the neighbourhood thicknesses."""
    return float(np.median(thickness))


def screen_outliers(points: np.ndarray, own: np.ndarray, size: float, factor: float = 4.0) -> np.ndarray:
    """Mask of points that are NOT gross outliers: a point is flagged when it lies far off
    the plane of its own neighbours compared with how far points usually do."""
    s = 1.4826 * float(np.median(own))
    return own <= factor * s + 1e-9 * size


def inlier_scale(residuals: np.ndarray, k: float = 3.0, iterations: int = 50) -> float:
    """Standard deviation (same unit as ``residuals``) of their Gaussian core, robust to
    gross outliers and consistent under the truncation that rejects them.

    The fixed point of ``s = median(|r| : |r| <= k s) / c_k``, where ``c_k`` is the median
    of ``|N(0, 1)|`` truncated at ``k``, started from ``1.4826 median |r|`` (an upper bound
    when outliers are present). Because ``c_k`` accounts for the truncation, a scale that
    is too small grows back instead of shrinking further each pass (re-thresholding at
    ``k`` MADs of already-truncated residuals shrinks the inlier set without end).
    """
    from scipy.special import ndtr, ndtri

    a = np.abs(np.asarray(residuals, dtype=np.float64))
    if len(a) == 0:
        return 0.0
    c_k = float(ndtri(0.5 + 0.5 * (ndtr(k) - 0.5)))
    s = 1.4826 * float(np.median(a))
    for _ in range(iterations):
        if s <= 0:
            return 0.0
        new = float(np.median(a[a <= k * s])) / c_k
        if abs(new - s) <= 1e-4 * s:
            return new
        s = new
    return s


@dataclass(frozen=True)
class MsacResult:
    kind: str
    params: tuple
    inliers: np.ndarray  # (N,) bool
    score: float  # mean truncated squared residual over all points


def _hypothesis(kind: str, p: np.ndarray, n: np.ndarray) -> tuple | None:
    """Primitive parameters from a minimal sample, or None when the sample is degenerate."""
    if kind == "plane":
        nn = np.cross(p[1] - p[0], p[2] - p[0])
        norm = np.linalg.norm(nn)
        if norm < 1e-12:
            return None
        nn /= norm
        return (nn, float(nn @ p[0]))
    if kind == "sphere":
        a = np.column_stack([2 * p, np.ones(4)])
        if abs(np.linalg.det(a)) < 1e-12:
            return None
        center, radius = refine.sphere_algebraic(p)
        return (center, radius) if radius > 0 else None
    if kind == "cylinder":
        axis = np.cross(n[0], n[1])
        norm = np.linalg.norm(axis)
        if norm < 1e-3:
            return None
        axis /= norm
        # The axis is where the normal lines of the two points cross in the plane
        # perpendicular to it (least squares: the lines may be skew under noise).
        a = np.column_stack([n[0], -n[1]])
        t, *_ = np.linalg.lstsq(a, p[1] - p[0], rcond=None)
        point = 0.5 * (p[0] + t[0] * n[0] + p[1] + t[1] * n[1])
        point = point - axis * ((point - p[0]) @ axis)
        radius = float(np.mean(np.linalg.norm(np.cross(p - point, axis), axis=1)))
        return (point, axis, radius) if radius > 0 else None
    if kind == "cone":
        if abs(np.linalg.det(n)) < 1e-6:
            return None
        apex = np.linalg.solve(n, np.einsum("ij,ij->i", n, p))
        dirs = p - apex
        lens = np.linalg.norm(dirs, axis=1)
        if np.any(lens < 1e-12):
            return None
        dirs /= lens[:, None]
        axis = np.cross(dirs[1] - dirs[0], dirs[2] - dirs[0])
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            return None
        axis /= norm
        if np.mean(dirs @ axis) < 0:
            axis = -axis
        half = float(np.mean(np.arccos(np.clip(dirs @ axis, -1, 1))))
        if not (1e-3 < half < np.pi / 2 - 1e-3):
            return None
        return (apex, axis, half)
    raise ValueError(kind)


def residual(kind: str, params: tuple, points: np.ndarray) -> np.ndarray:
    """Signed orthogonal distance of ``points`` to the primitive ``kind`` with ``params``."""
    if kind == "plane":
        return refine.plane_residual(points, *params)
    if kind == "sphere":
        return refine.sphere_residual(points, *params)
    if kind == "cylinder":
        return refine.cylinder_residual(points, *params)
    return refine.cone_residual(points, *params)


def msac(points: np.ndarray, normals: np.ndarray, kind: str, threshold: float, seed: int = 0,
         max_iterations: int = 400, confidence: float = 0.999, score_points: int = 2000) -> MsacResult | None:
    """MSAC (truncated quadratic cost) with minimal samples for one primitive kind.

    Parameters
    ----------
    points, normals : (N, 3) float64
    kind : one of :data:`MSAC_KINDS`
    threshold : float, metres
        Inlier distance; residuals are truncated at it in the score.
    seed : int
        Seeds the sampler.

    Returns
    -------
    MsacResult or None
        The best hypothesis, refitted by orthogonal least squares on its inliers; None when
        no non-degenerate sample was found.
    """
    rng = np.random.default_rng(seed)
    n = len(points)
    s = _SAMPLE[kind]
    if n < s:
        return None
    sub = rng.choice(n, size=min(score_points, n), replace=False)
    best, best_cost = None, np.inf
    needed = max_iterations
    t2 = threshold**2
    it = 0
    while it < min(needed, max_iterations):
        it += 1
        pick = rng.choice(n, size=s, replace=False)
        hyp = _hypothesis(kind, points[pick], normals[pick])
        if hyp is None:
            continue
        r = residual(kind, hyp, points[sub])
        cost = float(np.mean(np.minimum(r * r, t2)))
        if cost < best_cost:
            best, best_cost = hyp, cost
            w = float(np.mean(r * r < t2))
            if 0 < w < 1:
                needed = int(np.ceil(np.log(1 - confidence) / np.log(max(1 - w**s, 1e-12))))
            elif w == 1:
                needed = 0
    if best is None:
        return None
    inl = np.abs(residual(kind, best, points)) < threshold
    params = best
    if inl.sum() >= s + 2:
        params = refit(kind, params, points[inl])
        inl = np.abs(residual(kind, params, points)) < threshold
    r = residual(kind, params, points)
    return MsacResult(kind, params, inl, float(np.mean(np.minimum(r * r, t2))))


def refit(kind: str, params: tuple, points: np.ndarray) -> tuple:
    """Orthogonal least squares of ``kind`` on ``points`` from ``params``."""
    if kind == "plane":
        from .plane import plane_tls

        nn, off = plane_tls(points)
        if nn @ params[0] < 0:
            nn, off = -nn, -off
        return (nn, off)
    if kind == "sphere":
        return refine.refine_sphere(points, *params)
    if kind == "cylinder":
        return refine.refine_cylinder(points, *params)
    return refine.refine_cone(points, *params)


def noise_level(points: np.ndarray, k: int = 20) -> float:
    """Robust estimate (metres) of the points' noise standard deviation normal to the surface.

    Each neighbourhood of ``k`` points is fitted by a quadratic height field over its
    tangent plane (so curvature does not count as noise); the median of the per-point
    residual variances, corrected for the fitted parameters and for the median of a
    chi-square, estimates the noise variance. Gross outliers barely move a median.
    """
    n = len(points)
    if n < 10:
        return 0.0
    k = min(k, n - 1)
    idx = neighbourhoods(points, k)
    nb = np.concatenate([points[:, None, :], points[idx]], axis=1)
    c = nb.mean(axis=1, keepdims=True)
    d = nb - c
    # batched matrix products (matmul): several times faster than the same einsums here
    _, vec = np.linalg.eigh(np.matmul(d.transpose(0, 2, 1), d))
    local = np.matmul(d, vec)
    u, v, h = local[:, :, 2], local[:, :, 1], local[:, :, 0]
    a = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=2)
    at = a.transpose(0, 2, 1)
    ata = np.matmul(at, a) + 1e-12 * np.eye(6)
    atb = np.matmul(at, h[:, :, None])[:, :, 0]
    try:
        coef = np.linalg.solve(ata, atb[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return 0.0
    res = h - np.matmul(a, coef[:, :, None])[:, :, 0]
    dof = max(k + 1 - 6, 1)
    var = np.sum(res * res, axis=1) / dof
    median_ratio = (1 - 2 / (9 * dof)) ** 3
    return float(np.sqrt(np.median(var) / median_ratio))
