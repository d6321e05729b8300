"""Shapes as parameter vectors: signed orthogonal residuals, their exact Jacobians and a
small Levenberg-Marquardt refit (the segmentation's geometric least squares).

A shape of ``kind`` is one float vector: plane ``(nx, ny, nz, d)`` with ``n . x = d``;
sphere ``(cx, cy, cz, r)``; cylinder ``(px, py, pz, ax, ay, az, r)`` (a point on the axis
and the unit axis); cone ``(apex xyz, axis xyz, half_angle)`` (axis from the apex into the
cone); torus ``(centre xyz, axis xyz, R, r)``. Metres and radians.

:mod:`worldmodel.fit.refine` refines the fitting core's primitives through
``scipy.optimize.least_squares`` (robust losses, any start); the refit here is the
detector's inner loop, run thousands of times on a few hundred points, where scipy's
per-call overhead would dominate, and its cone residual has no beyond-the-apex branch
(the detector only refits cones its inliers lie on).
"""

from __future__ import annotations

import math

import numpy as np

from .plane import plane_eigen

__all__ = ["axis_frame", "circle_kasa", "local_step", "refit_shape", "residual_jacobian", "signed_residual"]


def signed_residual(kind: str, params: np.ndarray, pts: np.ndarray) -> np.ndarray:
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
    raise ValueError(f"unknown shape kind {kind!r}")

def axis_frame(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector ``a`` to an orthonormal frame (written
    out: ``np.cross`` on two 3-vectors costs as much as a refit iteration on 1000 points)."""
    x, y, z = float(a[0]), float(a[1]), float(a[2])
    if abs(x) < 0.9:  # a x (1, 0, 0)
        u = np.array([0.0, z, -y])
    else:  # a x (0, 1, 0)
        u = np.array([-z, 0.0, x])
    u /= math.sqrt(u @ u)
    return u, np.array([y * u[2] - z * u[1], z * u[0] - x * u[2], x * u[1] - y * u[0]])

def residual_jacobian(kind: str, params: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed residuals (M,) of a curved shape and their exact Jacobian (M, K) in a local
    parametrisation at ``params`` (see :func:`local_step`): sphere (centre shift xyz,
    radius), cylinder (axis tilts along u, v; axis shifts along u, v; radius), cone (apex
    shift xyz; axis tilts along u, v; half-angle), with (a, u, v) the frame of the axis."""
    w = pts - params[:3]
    if kind == "sphere":
        d = np.sqrt(np.einsum("mi,mi->m", w, w))
        e = w / np.maximum(d, 1e-300)[:, None]
        return d - params[3], np.column_stack([-e, -np.ones(len(pts))])
    a = params[3:6]
    u, v = axis_frame(a)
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

def local_step(kind: str, params: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """The parameters after a step ``delta`` of :func:`residual_jacobian`'s local
    parametrisation (axes renormalised)."""
    out = params.copy()
    if kind == "sphere":
        out[:3] += delta[:3]
        out[3] += delta[3]
        return out
    a = params[3:6]
    u, v = axis_frame(a)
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

def refit_shape(kind: str, params: np.ndarray, pts: np.ndarray, iters: int = 8) -> np.ndarray:
    """Geometric least squares of one shape to points: a plane's eigenvector, else
    Levenberg-Marquardt on the orthogonal residuals with the exact Jacobian."""
    if kind == "plane":
        n, c = plane_eigen(pts)
        if n @ params[:3] < 0:
            n = -n
        return np.concatenate([n, [n @ c]])
    if len(pts) < 8:
        return params
    scale = float(np.linalg.norm(pts.std(axis=0))) or 1.0
    cur = np.asarray(params, np.float64).copy()
    r, jac = residual_jacobian(kind, cur, pts)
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
            cand = local_step(kind, cur, delta)
            rn, jn = residual_jacobian(kind, cand, pts)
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



def circle_kasa(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Linear (Kasa) circle fit ``x^2 + y^2 = 2 a x + 2 b y + c`` to plane coordinates:
    centre ``(a, b)`` and radius, or None when the points determine no circle.

    Examples
    --------
    >>> t = np.linspace(0, 6, 50)
    >>> [round(v, 6) for v in circle_kasa(1 + 2 * np.cos(t), -1 + 2 * np.sin(t))]
    [1.0, -1.0, 2.0]
    """
    sol, *_ = np.linalg.lstsq(np.column_stack([2 * x, 2 * y, np.ones_like(x)]), x * x + y * y, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    if not r2 > 0:
        return None
    return float(sol[0]), float(sol[1]), math.sqrt(r2)
