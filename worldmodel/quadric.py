"""Quadric surfaces: the 4x4 matrix form, rigid transforms, canonical form, the 17 classes.

A quadric is the 10-vector ``q = (a, b, c, f, g, h, u, v, w, d)`` of

    a x^2 + b y^2 + c z^2 + 2f yz + 2g zx + 2h xy + 2u x + 2v y + 2w z + d = 0,

or, with ``X = (x, y, z, 1)``, ``X^T E X = 0`` for the symmetric matrices of the seed paper::

        | a h g |          | a h g u |
    D = | h b f |      E = | h b f v |
        | g f c |          | g f c w |
                           | u v w d |

The classification follows the seed paper's table (Beyer, CRC Standard Mathematical Tables):
rank(D), rank(E), sign det(E) and whether the non-zero eigenvalues of D share a sign. It is
computed through the canonical form (rotate to D's eigenframe, complete the squares), which
yields the same ranks and signs stably and also the two criteria the table leaves out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: Default relative tolerance of :func:`classify_quadric` (exact or nearly exact coefficients).
DEFAULT_TOL = 1e-8


def check_coefficients(coefficients: np.ndarray) -> np.ndarray:
    """Return ``coefficients`` as a finite (10,) float64 array or raise :class:`InputError`."""
    q = np.asarray(coefficients, dtype=np.float64)
    if q.shape != (10,):
        raise InputError(f"quadric coefficients must have shape (10,), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError("quadric coefficients must be finite")
    return q


def quadric_matrix(coefficients: np.ndarray) -> np.ndarray:
    """The symmetric (4, 4) matrix ``E`` of the coefficient vector (order a b c f g h u v w d)."""
    a, b, c, f, g, h, u, v, w, d = check_coefficients(coefficients)
    return np.array([[a, h, g, u], [h, b, f, v], [g, f, c, w], [u, v, w, d]])


def matrix_coefficients(e: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quadric_matrix` (the matrix is symmetrised first)."""
    e = np.asarray(e, dtype=np.float64)
    if e.shape != (4, 4):
        raise InputError(f"quadric matrix must have shape (4, 4), got {e.shape}")
    s = 0.5 * (e + e.T)
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1], s[0, 3], s[1, 3], s[2, 3], s[3, 3]])


def transform_quadric(coefficients: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Coefficients of the quadric moved by the (4, 4) point map ``x' = T x``.

    The moved surface is ``E' = T^-T E T^-1`` (any invertible affine ``T``, not only rigid).
    """
    t = np.asarray(transform, dtype=np.float64)
    if t.shape != (4, 4):
        raise InputError(f"transform must have shape (4, 4), got {t.shape}")
    ti = np.linalg.inv(t)
    return matrix_coefficients(ti.T @ quadric_matrix(coefficients) @ ti)


def design_matrix(points: np.ndarray) -> np.ndarray:
    """(N, 10) monomials ``x^2 y^2 z^2 2yz 2zx 2xy 2x 2y 2z 1`` so that ``Z @ q = f(points)``."""
    x, y, z = np.asarray(points, dtype=np.float64).T
    one = np.ones_like(x)
    return np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * z * x, 2 * x * y, 2 * x, 2 * y, 2 * z, one])


def quadric_value(coefficients: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) algebraic value ``f(x)`` at each point."""
    return design_matrix(points) @ np.asarray(coefficients, dtype=np.float64)


def quadric_gradient(coefficients: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) gradient ``2 (D x + l)`` at each point."""
    e = quadric_matrix(coefficients)
    p = np.asarray(points, dtype=np.float64)
    return 2.0 * (p @ e[:3, :3] + e[:3, 3])


def sampson_distance(coefficients: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) signed first-order orthogonal distance ``f / |grad f|``."""
    val = quadric_value(coefficients, points)
    grad = np.linalg.norm(quadric_gradient(coefficients, points), axis=1)
    return val / np.maximum(grad, 1e-300)


def orthogonal_distance(coefficients: np.ndarray, points: np.ndarray, iterations: int = 12) -> np.ndarray:
    """(N,) signed orthogonal distance to the quadric surface (sign of ``f``).

    Solves the foot-point (Lagrange) equations ``x - p + t (D x + l) = 0``, ``f(x) = 0`` by
    Newton's method from the point itself, whose first step is the Sampson step. Points whose
    iteration does not settle (far from a strongly curved surface, or at a singular point of
    a degenerate quadric, where the gradient vanishes) keep the Sampson estimate.
    """
    e = quadric_matrix(coefficients)
    dm, lv = e[:3, :3], e[:3, 3]
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    first = sampson_distance(coefficients, p)
    if n == 0:
        return first
    x = p.copy()
    t = np.zeros(n)
    eye = np.eye(3)
    jac = np.zeros((n, 4, 4))
    ok = np.ones(n, bool)
    for _ in range(iterations):
        g = x @ dm + lv
        fval = np.einsum("ij,ij->i", x @ dm, x) + 2 * x @ lv + e[3, 3]
        res = np.concatenate([x - p + t[:, None] * g, fval[:, None]], axis=1)
        jac[:, :3, :3] = eye + t[:, None, None] * dm
        jac[:, :3, 3] = g
        jac[:, 3, :3] = 2 * g
        jac[:, 3, 3] = 0.0
        det = np.linalg.det(jac)
        good = np.abs(det) > 1e-300
        ok &= good
        step = np.zeros((n, 4))
        if np.any(good):
            step[good] = np.linalg.solve(jac[good], -res[good][:, :, None])[:, :, 0]
        x = x + step[:, :3]
        t = t + step[:, 3]
        # Newton converges quadratically: stop once every step is at rounding level.
        if np.all(np.abs(step[:, :3]) <= 1e-13 * (1.0 + np.abs(x))):
            break
    fval = np.einsum("ij,ij->i", x @ dm, x) + 2 * x @ lv + e[3, 3]
    g = x @ dm + lv
    scale = np.maximum(np.linalg.norm(g, axis=1) * np.linalg.norm(x - p, axis=1), 1e-300)
    dist = np.linalg.norm(x - p, axis=1)
    # Accept the foot point when it is on the surface and not absurdly far beyond the
    # first-order estimate (Newton can jump to a remote sheet).
    ok &= np.isfinite(dist) & (np.abs(fval) <= 1e-6 * scale + 1e-12 * np.abs(e).max())
    ok &= dist <= 10.0 * np.abs(first) + 1e-12
    out = np.where(ok, np.sign(first) * dist, first)
    return np.where(np.isfinite(out), out, first)


@dataclass(frozen=True)
class CanonicalForm:
    """A quadric reduced to ``sum_i lambda_i y_i^2 + 2 p y_k + constant = 0``.

    ``y = rotation^T (x - origin)``; the first ``rank_d`` columns of ``rotation`` are the
    eigenvectors of D with non-zero eigenvalues ``eigenvalues[:rank_d]`` (largest magnitude
    first); when ``p > 0`` the column ``rank_d`` is the direction of the remaining linear
    term (the paraboloid's axis) and ``constant`` is 0. Coefficients are normalised so that
    ``||E||_F = 1``.
    """

    eigenvalues: np.ndarray  # (3,), zeros beyond rank_d
    rotation: np.ndarray  # (3, 3) columns: principal directions, then null directions
    origin: np.ndarray  # (3,) centre (or vertex) of the quadric
    linear: float  # p >= 0
    constant: float
    rank_d: int
    rank_e: int


def canonical_form(coefficients: np.ndarray, tol: float = DEFAULT_TOL) -> CanonicalForm:
    """Reduce a quadric to its canonical form with ranks decided by relative tolerances.

    Parameters
    ----------
    coefficients : (10,) float64
    tol : float
        Relative tolerance: eigenvalues of D below ``tol`` (of the normalised ``||E||_F = 1``)
        count as zero; the remaining linear term ``p`` as zero below ``tol``; the completed
        constant as zero below ``tol`` times the magnitudes that cancelled in it.

    Raises
    ------
    InputError
        On coefficients whose quadratic part vanishes (a plane or nothing).
    """
    e = quadric_matrix(coefficients)
    norm = float(np.linalg.norm(e))
    if norm == 0.0:
        raise InputError("quadric coefficients are all zero")
    e = e / norm
    dm, lv, d0 = e[:3, :3], e[:3, 3], e[3, 3]
    lam, vec = np.linalg.eigh(dm)
    order = np.argsort(-np.abs(lam), kind="stable")
    lam, vec = lam[order], vec[:, order]
    rank_d = int(np.sum(np.abs(lam) > tol))
    if rank_d == 0:
        raise InputError("quadric has no quadratic part (a plane or no surface); "
                         "it is none of the 17 quadric classes")
    lp = vec.T @ lv
    shift = np.zeros(3)
    shift[:rank_d] = -lp[:rank_d] / lam[:rank_d]
    cancelled = abs(d0) + float(np.sum(lp[:rank_d] ** 2 / np.abs(lam[:rank_d])))
    const = d0 - float(np.sum(lp[:rank_d] ** 2 / lam[:rank_d]))
    null = lp[rank_d:]
    p = float(np.linalg.norm(null))
    lam_out = np.where(np.arange(3) < rank_d, lam, 0.0)
    rot = vec.copy()
    if p > tol:
        # Rotate the null space so that its first axis carries the linear term, then
        # translate along it to absorb the constant: sum lam y^2 + 2 p y_k = 0.
        k = rank_d
        ax = vec[:, k:] @ (null / p)
        rot[:, k] = ax
        if 3 - k == 2:
            rot[:, 2] = np.cross(rot[:, 0], rot[:, 1])
            rot[:, 2] /= np.linalg.norm(rot[:, 2])
        shift_y = np.zeros(3)
        shift_y[:k] = shift[:k]
        origin = rot[:, :k] @ shift_y[:k] + ax * (-const / (2 * p))
        return CanonicalForm(lam_out, rot, origin, p, 0.0, rank_d, rank_d + 2)
    origin = vec[:, :rank_d] @ shift[:rank_d]
    const_zero = abs(const) <= tol * max(cancelled, 1e-300)
    return CanonicalForm(lam_out, rot, origin, 0.0, 0.0 if const_zero else const, rank_d,
                         rank_d + (0 if const_zero else 1))


def class_from_canonical(form: CanonicalForm) -> str:
    """The class name of a canonical form (see :func:`classify_quadric`)."""
    lam = form.eigenvalues[: form.rank_d]
    same = bool(np.all(lam > 0) or np.all(lam < 0))
    s = float(np.sign(lam[0]))
    k = float(form.constant)
    if form.rank_d == 3:
        if form.rank_e == 3:
            return "imaginary_cone" if same else "real_cone"
        if same:
            return "real_ellipsoid" if s * k < 0 else "imaginary_ellipsoid"
        # det E = lam1 lam2 lam3 k; > 0 means one sheet.
        return "hyperboloid_one_sheet" if float(np.prod(lam)) * k > 0 else "hyperboloid_two_sheets"
    if form.rank_d == 2:
        if form.rank_e == 4:
            return "elliptic_paraboloid" if same else "hyperbolic_paraboloid"
        if form.rank_e == 3:
            if not same:
                return "hyperbolic_cylinder"
            return "real_elliptic_cylinder" if s * k < 0 else "imaginary_elliptic_cylinder"
        return "imaginary_intersecting_planes" if same else "real_intersecting_planes"
    if form.rank_e == 3:
        return "parabolic_cylinder"
    if form.rank_e == 2:
        return "real_parallel_planes" if s * k < 0 else "imaginary_parallel_planes"
    return "coincident_planes"


def classify_quadric(coefficients: np.ndarray, tol: float = DEFAULT_TOL) -> str:
    """Classify a quadric into one of the 17 classes of the seed paper's table.

    Decision procedure. The coefficients are scaled to ``||E||_F = 1``, D is diagonalised
    (``D = R diag(lambda) R^T``) and the squares are completed along the eigenvectors with
    non-zero eigenvalues, giving ``sum lambda_i y_i^2 + 2 p y_k + k = 0`` (``p`` the length of
    the linear term left in D's null space, ``k`` the completed constant). Then
    ``rank(D)`` = number of ``|lambda_i| > tol``; ``rank(E) = rank(D) + 2`` if ``p > tol``,
    else ``rank(D) + 1`` if ``|k| > tol`` times the magnitudes that cancelled in ``k``, else
    ``rank(D)``; and ``det(E) = prod(lambda) k`` (rank(D) = 3) or ``-lambda_1 lambda_2 p^2``.
    That reproduces the table:

    ======================== ======= ======= ========== ======================
    class                    rank(D) rank(E) sign det E lambda same sign
    ======================== ======= ======= ========== ======================
    real ellipsoid           3       4       -          yes
    imaginary ellipsoid      3       4       +          yes
    hyperboloid, one sheet   3       4       +          no
    hyperboloid, two sheets  3       4       -          no
    real cone                3       3                  no
    imaginary cone           3       3                  yes
    elliptic paraboloid      2       4       -          yes
    hyperbolic paraboloid    2       4       +          no
    real elliptic cylinder   2       3                  yes  (and lambda k < 0)
    imaginary ell. cylinder  2       3                  yes  (and lambda k > 0)
    hyperbolic cylinder      2       3                  no
    real intersecting planes 2       2                  no
    imag. intersect. planes  2       2                  yes
    parabolic cylinder       1       3
    real parallel planes     1       2                  (lambda k < 0)
    imaginary parallel pl.   1       2                  (lambda k > 0)
    coincident planes        1       1
    ======================== ======= ======= ========== ======================

    The table alone does not separate the real from the imaginary elliptic cylinder, nor
    the real from the imaginary parallel planes (same ranks, no determinant, all eigenvalues
    of one sign). The canonical form does: ``lambda_1 y_1^2 + lambda_2 y_2^2 = -k`` (or
    ``lambda y^2 = -k``) has real solutions exactly when ``k`` has the opposite sign of the
    eigenvalues. Every quantity used is unchanged by rigid motions, and scaling the
    coefficients by ``s != 0`` scales ``lambda``, ``p`` and ``k`` by ``s`` (removed by the
    normalisation up to sign, and every test above is a product of signs that ``s`` flips
    together), so the class is invariant to both.

    Parameters
    ----------
    coefficients : (10,) float64
        ``(a, b, c, f, g, h, u, v, w, d)``.
    tol : float
        Relative tolerance for the rank decisions (see :func:`canonical_form`).

    Returns
    -------
    str
        One of :data:`worldmodel.primitives.QUADRIC_CLASSES`.

    Raises
    ------
    InputError
        When the quadratic part vanishes (a plane or no surface at all).
    """
    return class_from_canonical(canonical_form(coefficients, tol))
