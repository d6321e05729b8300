"""Algebraic quadric fits: the seed paper's 9-parameter fit (d = -1) and Taubin's
normalisation-free fit, on any subset of the ten monomials (for constrained families).

Every function here but :func:`sampson_quadric` (which centres and scales itself) works on
centred and scaled points (the caller normalises)."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..errors import FitError
from ._common import point_scale

# Monomial order of the coefficient vector: x^2 y^2 z^2 2yz 2zx 2xy 2x 2y 2z 1.
ALL = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9)


def monomials(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Design matrix (N, 10) and its gradient (3, N, 10) with respect to x, y, z."""
    x, y, z = points.T
    one, zero = np.ones_like(x), np.zeros_like(x)
    z_ = np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * z * x, 2 * x * y, 2 * x, 2 * y, 2 * z, one])
    gx = np.column_stack([2 * x, zero, zero, zero, 2 * z, 2 * y, 2 * one, zero, zero, zero])
    gy = np.column_stack([zero, 2 * y, zero, 2 * z, zero, 2 * x, zero, 2 * one, zero, zero])
    gz = np.column_stack([zero, zero, 2 * z, 2 * y, 2 * x, zero, zero, zero, 2 * one, zero])
    return z_, np.stack([gx, gy, gz])


def taubin(points: np.ndarray, columns: tuple[int, ...] = ALL,
           weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Taubin's fit on the monomials ``columns``: minimise ``sum w f^2 / sum w |grad f|^2``.

    The constant term (column 9), when present, has no gradient and is eliminated first
    (``d = -mean(Z) q``), which leaves a symmetric-definite generalised eigenproblem.

    Returns
    -------
    q : (10,) float64
        Coefficients (zeros outside ``columns``), unit norm.
    gap : float
        Ratio of the smallest to the second-smallest generalised eigenvalue: near 1 when
        the points do not determine a unique surface of this family.
    """
    z_all, g_all = monomials(points)
    w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
    cols = list(columns)
    has_const = 9 in cols
    vcols = [c for c in cols if c != 9]
    z = z_all[:, vcols]
    g = g_all[:, :, vcols]
    sw = w.sum()
    if has_const:
        mean = (w[:, None] * z).sum(axis=0) / sw
        zc = z - mean
    else:
        zc = z
    m = (zc * w[:, None]).T @ zc / sw
    n = sum((gi * w[:, None]).T @ gi for gi in g) / sw
    n = n + np.eye(len(vcols)) * (1e-12 * np.trace(n) / len(vcols) + 1e-300)
    try:
        vals, vecs = scipy.linalg.eigh(m, n)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise FitError(f"quadric fit is degenerate ({e})") from None
    q1 = vecs[:, 0]
    q = np.zeros(10)
    q[vcols] = q1
    if has_const:
        q[9] = -float(mean @ q1)
    gap = float(max(vals[0], 0.0) / max(vals[1], 1e-300)) if len(vals) > 1 else 0.0
    return q / np.linalg.norm(q), gap


class Moments:
    """Second moments of the monomials of a point set, so that Taubin fits in any rotated
    or translated frame cost 10 x 10 algebra instead of a pass over the points.

    A frame change maps local coefficients linearly to world ones (``q = A q_local``,
    :func:`frame_map`); algebraic error and gradient norms are frame-invariant for rigid
    changes, so the local problem's matrices are ``A^T M A`` and ``A^T N A``.
    """

    def __init__(self, points: np.ndarray, weights: np.ndarray | None = None) -> None:
        z, g = monomials(points)
        #: The monomials (N, 10) and their gradients (3, N, 10), kept for Sampson distances.
        self.z, self.g = z, g
        w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
        sw = w.sum()
        self.m = (z * w[:, None]).T @ z / sw
        self.n = sum((gi * w[:, None]).T @ gi for gi in g) / sw

    def sampson(self, q: np.ndarray) -> np.ndarray:
        """(N,) Sampson distances of the points to the quadric ``q`` (no monomial rebuild)."""
        grad = self.g @ q
        return (self.z @ q) / np.maximum(np.sqrt(np.sum(grad * grad, axis=0)), 1e-300)

    def taubin(self, a: np.ndarray, const: int | None) -> np.ndarray:
        """Unit local coefficients minimising Taubin's ratio; ``a`` is (10, k) (columns of
        the frame map), ``const`` the local index of the constant term or None."""
        m = a.T @ self.m @ a
        n = a.T @ self.n @ a
        k = a.shape[1]
        if const is not None:
            keep = [i for i in range(k) if i != const]
            mvc = m[keep, const]
            ms = m[np.ix_(keep, keep)] - np.outer(mvc, mvc) / m[const, const]
            ns = n[np.ix_(keep, keep)]
        else:
            keep, ms, ns = list(range(k)), m, n
        ns = ns + np.eye(len(keep)) * (1e-12 * np.trace(ns) / len(keep) + 1e-300)
        vals, vecs = scipy.linalg.eigh(ms, ns)
        q = np.zeros(k)
        q[keep] = vecs[:, 0]
        if const is not None:
            q[const] = -float(mvc @ vecs[:, 0]) / m[const, const]
        return q / np.linalg.norm(q)


_BASIS = np.zeros((10, 4, 4))
for _k, (_i, _j) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1), (0, 3), (1, 3), (2, 3), (3, 3)]):
    _BASIS[_k, _i, _j] = _BASIS[_k, _j, _i] = 1.0
_PICK = ([0, 1, 2, 1, 0, 0, 0, 1, 2, 3], [0, 1, 2, 2, 2, 1, 3, 3, 3, 3])


def frame_map(rotation: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
    """(10, 10) linear map from coefficients in the frame ``y = R^T (x - origin)`` to world
    coefficients (``E_world = T^-T E_local T^-1`` for every basis quadric at once)."""
    ti = np.eye(4)
    ti[:3, :3] = rotation.T
    if origin is not None:
        ti[:3, 3] = -rotation.T @ origin
    e = ti.T @ _BASIS @ ti  # (10, 4, 4): every basis quadric at once
    return e[:, _PICK[0], _PICK[1]].T


def paper_fit(points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The seed paper's least squares with ``d = -1``: solve ``A theta = b`` (its Eq. 17-18)
    for the 9 coefficients; returns the (10,) vector with ``d = -1``.

    Raises
    ------
    FitError
        When the normal equations are singular (the quadric passes through the origin of
        the normalised frame, i.e. the centroid, which ``d = -1`` cannot represent).
    """
    z, _ = monomials(points)
    w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
    a9 = z[:, :9] * np.sqrt(w)[:, None]
    b = np.sqrt(w)
    sv = np.linalg.svd(a9, compute_uv=False)
    if sv[-1] <= 1e-10 * sv[0]:
        raise FitError("the paper's quadric fit (d = -1) is singular for these points")
    theta, *_ = np.linalg.lstsq(a9, b, rcond=None)
    q = np.append(theta, -1.0)
    return q / np.linalg.norm(q)


def sampson_quadric(pts: np.ndarray, sample: int = 5000, rng: np.random.Generator | None = None,
                    normals: np.ndarray | None = None, cos_a: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic quadric through points (least squares with unit coefficient norm on the
    centred, scaled design matrix of at most ``sample`` of them) and the Sampson distances
    (M,) of all the points to it, metres. With ``normals``, points whose normal is more
    than ``acos(cos_a)`` off the quadric's gradient get an infinite distance."""
    c, scale = point_scale(pts)
    scale = scale or 1.0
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
