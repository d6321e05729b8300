"""Orthogonal-distance refinement: ``scipy.optimize.least_squares`` on the true
point-to-surface distances of each primitive type.

Each ``refine_*`` takes points and a starting guess and returns the refined parameters;
each ``*_residual`` is the signed orthogonal distance (positive outside) used as the
least-squares residual. Directions are parameterised by two tilts in a frame fixed at the
start, so the problem has no gauge freedom.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..primitives import ellipsoid_signed_distance, orthonormal_frame
from ..quadric import sampson_distance


def _solve(fun, x0: np.ndarray, loss: str, f_scale: float, max_nfev: int = 25) -> np.ndarray:
    if loss == "linear":
        method = "lm" if fun(x0).size >= len(x0) else "trf"
        res = least_squares(fun, x0, method=method, max_nfev=max_nfev * (len(x0) + 1), x_scale="jac")
    else:
        res = least_squares(fun, x0, method="trf", loss=loss, f_scale=f_scale, max_nfev=max_nfev,
                            x_scale="jac")
    return res.x if np.all(np.isfinite(res.x)) else x0


def _direction(frame: np.ndarray, ab: np.ndarray) -> np.ndarray:
    v = frame @ np.array([ab[0], ab[1], 1.0])
    return v / np.linalg.norm(v)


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
    x = _solve(lambda p: sphere_residual(points, p[:3], p[3]), np.append(center, radius), loss, f_scale)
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

    x = _solve(lambda p: cylinder_residual(points, *unpack(p)), np.array([0, 0, 0, 0, radius], float),
               loss, f_scale)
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

    x = _solve(lambda p: cone_residual(points, *unpack(p)), np.array([0, 0, 0, 0, 0, half_angle], float),
               loss, f_scale)
    a, ax, ha = unpack(x)
    return a, ax, float(ha)


# ---- ellipsoid ---------------------------------------------------------------------------

def ellipsoid_residual(points: np.ndarray, center: np.ndarray, rotation: np.ndarray,
                       radii: np.ndarray) -> np.ndarray:
    return ellipsoid_signed_distance((points - center) @ rotation, np.abs(radii))


def refine_ellipsoid(points: np.ndarray, center: np.ndarray, rotation: np.ndarray, radii: np.ndarray,
                     loss: str = "linear", f_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    def unpack(p):
        return center + p[:3], rotation @ Rotation.from_rotvec(p[3:6]).as_matrix(), np.abs(p[6:9])

    x = _solve(lambda p: ellipsoid_residual(points, *unpack(p)), np.concatenate([np.zeros(6), radii]),
               loss, f_scale, max_nfev=12)
    return unpack(x)


# ---- plane -------------------------------------------------------------------------------

def plane_residual(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    return points @ normal - offset


# ---- general quadric ---------------------------------------------------------------------

def refine_quadric(points: np.ndarray, q: np.ndarray, loss: str = "linear", f_scale: float = 1.0,
                   max_nfev: int = 30) -> np.ndarray:
    """Refine all ten coefficients on the first-order orthogonal (Sampson) distance, which
    at scanner noise levels equals the true distance to well within the noise; the scale
    gauge is fixed by renormalising every evaluation."""
    def fun(p):
        return sampson_distance(p / np.linalg.norm(p), points)

    x = _solve(fun, q / np.linalg.norm(q), loss, f_scale, max_nfev=max_nfev)
    return x / np.linalg.norm(x)
