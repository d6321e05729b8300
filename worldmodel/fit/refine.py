"""Orthogonal-distance refinement: ``scipy.optimize.least_squares`` on the true
point-to-surface distances of each primitive type.

Each ``refine_*`` takes points and a starting guess and returns the refined parameters;
each ``*_residual`` is the signed orthogonal distance (positive outside) used as the
least-squares residual. Directions are parameterised by two tilts in a frame fixed at the
start, so the problem has no gauge freedom.
"""

from __future__ import annotations

import numpy as np

from ..primitives import ellipsoid_signed_distance, orthonormal_frame


def least_squares(*args, **kwargs):
    """``scipy.optimize.least_squares``, imported on first use: the import costs about half
    a second, and a scan whose segments all come from the detector never needs it."""
    from scipy.optimize import least_squares as _least_squares

    return _least_squares(*args, **kwargs)

def _solve(fun, x0: np.ndarray, loss: str, f_scale: float, max_nfev: int = 25, jac=None) -> np.ndarray:
    """``least_squares`` from ``x0``; ``jac`` (analytic, same signature as ``fun``) replaces
    finite differences, so ``max_nfev`` counts iterations rather than evaluations."""
    jac_arg = "2-point" if jac is None else jac
    if loss == "linear":
        method = "lm" if fun(x0).size >= len(x0) else "trf"
        nfev = max_nfev * (len(x0) + 1) if jac is None or method != "lm" else max_nfev
        res = least_squares(fun, x0, jac=jac_arg, method=method, max_nfev=nfev, x_scale="jac")
    else:
        res = least_squares(fun, x0, jac=jac_arg, method="trf", loss=loss, f_scale=f_scale, max_nfev=max_nfev,
                            x_scale="jac")
    return res.x if np.all(np.isfinite(res.x)) else x0


def _direction(frame: np.ndarray, ab: np.ndarray) -> np.ndarray:
    v = frame @ np.array([ab[0], ab[1], 1.0])
    return v / np.linalg.norm(v)


def direction_jacobian(frame: np.ndarray, ab: np.ndarray) -> np.ndarray:
    """(3, 2) derivative of :func:`_direction` with respect to the two tilts."""
    v = frame @ np.array([ab[0], ab[1], 1.0])
    nv = float(np.linalg.norm(v))
    d = v / nv
    return (np.eye(3) - np.outer(d, d)) @ frame[:, :2] / nv


# ---- sphere ------------------------------------------------------------------------------

def sphere_residual(points: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    return np.linalg.norm(points - center, axis=1) - radius


def sphere_algebraic(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Linear sphere fit ``|x|^2 + 2 u . x + d = 0`` (exact for 4 points in general position)."""
    a = np.column_stack([2 * points, np.ones(len(points))])
    b = -np.sum(points**2, axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    center = -sol[:3]
    r2 = float(center @ center - sol[3])
    return center, float(np.sqrt(max(r2, 0.0)))


def refine_sphere(points: np.ndarray, center: np.ndarray, radius: float, loss: str = "linear",
                  f_scale: float = 1.0) -> tuple[np.ndarray, float]:
    def jac(p):
        d = points - p[:3]
        nd = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        return np.column_stack([-d / nd[:, None], -np.ones(len(points))])

    x = _solve(lambda p: sphere_residual(points, p[:3], p[3]), np.append(center, radius), loss, f_scale,
               jac=jac)
    return x[:3], abs(float(x[3]))


# ---- cylinder ----------------------------------------------------------------------------

def cylinder_residual(points: np.ndarray, point: np.ndarray, axis: np.ndarray, radius: float) -> np.ndarray:
    d = points - point
    perp = d - np.outer(d @ axis, axis)
    return np.linalg.norm(perp, axis=1) - radius


def refine_cylinder(points: np.ndarray, point: np.ndarray, axis: np.ndarray, radius: float,
                    loss: str = "linear", f_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Refine (point on axis, unit axis, radius); the point moves perpendicular to the axis."""
    frame = orthonormal_frame(axis)

    def unpack(p):
        return point + frame[:, :2] @ p[2:4], _direction(frame, p[:2]), p[4]

    def jac(p):
        c, a, _ = unpack(p)
        d = points - c
        h = d @ a
        perp = d - np.outer(h, a)
        rho = np.linalg.norm(perp, axis=1)
        inv = np.where(rho > 1e-300, 1.0 / np.maximum(rho, 1e-300), 0.0)
        u = perp * inv[:, None]
        # d rho / d axis = -(h / rho) d (the tangential part is what the tilt moves).
        return np.column_stack([(-(h * inv))[:, None] * d @ direction_jacobian(frame, p[:2]),
                                -u @ frame[:, :2], -np.ones(len(points))])

    x = _solve(lambda p: cylinder_residual(points, *unpack(p)), np.array([0, 0, 0, 0, radius], float),
               loss, f_scale, jac=jac)
    c, a, r = unpack(x)
    return c, a, abs(float(r))


# ---- cone --------------------------------------------------------------------------------

def cone_residual(points: np.ndarray, apex: np.ndarray, axis: np.ndarray, half_angle: float) -> np.ndarray:
    """Signed distance to the nappe along ``axis`` (exact where the foot point is on it)."""
    d = points - apex
    h = d @ axis
    rho = np.linalg.norm(d - np.outer(h, axis), axis=1)
    s, c = np.sin(half_angle), np.cos(half_angle)
    along = h * c + rho * s
    return np.where(along >= 0, rho * c - h * s, np.hypot(h, rho))


def refine_cone(points: np.ndarray, apex: np.ndarray, axis: np.ndarray, half_angle: float,
                loss: str = "linear", f_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    frame = orthonormal_frame(axis)

    def unpack(p):
        return apex + p[:3], _direction(frame, p[3:5]), p[5]

    def jac(p):
        a, ax, ha = unpack(p)
        d = points - a
        h = d @ ax
        perp = d - np.outer(h, ax)
        rho = np.linalg.norm(perp, axis=1)
        inv = np.where(rho > 1e-300, 1.0 / np.maximum(rho, 1e-300), 0.0)
        s, c = np.sin(ha), np.cos(ha)
        on = h * c + rho * s >= 0
        # On the nappe r = rho cos - h sin; beyond the apex r = |d|.
        dd = np.where(on[:, None], c * perp * inv[:, None] - s * ax,
                      d / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None])
        dax = np.where(on[:, None], (-(c * h * inv + s))[:, None] * d, 0.0) @ direction_jacobian(frame, p[3:5])
        dha = np.where(on, -rho * s - h * c, 0.0)
        return np.column_stack([-dd, dax, dha])

    x = _solve(lambda p: cone_residual(points, *unpack(p)), np.array([0, 0, 0, 0, 0, half_angle], float),
               loss, f_scale, jac=jac)
    a, ax, ha = unpack(x)
    return a, ax, float(ha)


# ---- ellipsoid ---------------------------------------------------------------------------

def ellipsoid_residual(points: np.ndarray, center: np.ndarray, rotation: np.ndarray,
                       radii: np.ndarray) -> np.ndarray:
    return ellipsoid_signed_distance((points - center) @ rotation, np.abs(radii))


def refine_ellipsoid(points: np.ndarray, center: np.ndarray, rotation: np.ndarray, radii: np.ndarray,
                     loss: str = "linear", f_scale: float = 1.0,
                     max_nfev: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    def unpack(p):
        return center + p[:3], rotation @ Rotation.from_rotvec(p[3:6]).as_matrix(), np.abs(p[6:9])

    x = _solve(lambda p: ellipsoid_residual(points, *unpack(p)), np.concatenate([np.zeros(6), radii]),
               loss, f_scale, max_nfev=max_nfev)
    return unpack(x)


# ---- plane -------------------------------------------------------------------------------

def plane_residual(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    return points @ normal - offset


# ---- general quadric ---------------------------------------------------------------------

def sampson_jacobian(z: np.ndarray, g: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sampson distances (N,) and their derivative (N, 10) with respect to the coefficients,
    from the monomials ``z`` (N, 10) and their gradients ``g`` (3, N, 10)
    (:func:`worldmodel.fit.algebraic.monomials`)."""
    f = z @ q
    grad = g @ q  # (3, N)
    gn = np.maximum(np.sqrt(np.sum(grad * grad, axis=0)), 1e-300)
    ggq = np.einsum("kn,knj->nj", grad, g)
    return f / gn, z / gn[:, None] - (f / gn**3)[:, None] * ggq


def refine_quadric(points: np.ndarray, q: np.ndarray, loss: str = "linear", f_scale: float = 1.0,
                   max_nfev: int = 30, design: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Refine all ten coefficients on the first-order orthogonal (Sampson) distance, which
    at scanner noise levels equals the true distance to well within the noise. The
    distance is homogeneous of degree 0 in the coefficients, so the scale gauge is free
    (its Jacobian is orthogonal to the coefficient vector) and the result is renormalised.
    ``design`` is the precomputed ``monomials(points)``."""
    from .algebraic import monomials

    z, g = monomials(points) if design is None else design

    def fun(p):
        return sampson_jacobian(z, g, p)[0]

    def jac(p):
        return sampson_jacobian(z, g, p)[1]

    x = _solve(fun, q / np.linalg.norm(q), loss, f_scale, max_nfev=max_nfev, jac=jac)
    return x / np.linalg.norm(x)
