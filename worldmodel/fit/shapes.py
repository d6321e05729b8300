"""Shape parameters from quadric coefficients, as the seed paper derives them.

For ``(x - x0)^T D (x - x0) = L``: the centre ``x0 = -D^-1 (u, v, w)``, the rotation from
the eigenvectors of D, and the radii ``sqrt(L / lambda_i)`` with the normalised constant
``L = x0^T D x0 - d``. When D is singular (cylinders) the centre is the least-norm
solution on the axis (the pseudo-inverse), the axis the null eigenvector; cones have
``L = 0`` and take their half-angles from eigenvalue ratios.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FitError
from ..quadric import quadric_matrix


def _eig(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    e = quadric_matrix(q)
    e = e / np.linalg.norm(e)
    lam, vec = np.linalg.eigh(e[:3, :3])
    return lam, vec, e[:3, 3], float(e[3, 3])


def ellipsoid_from_quadric(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre (3,), rotation (3, 3) (columns = principal axes, largest radius first) and
    radii (3,) of a real ellipsoid.

    Raises
    ------
    FitError
        When the coefficients are not a real ellipsoid (eigenvalues of mixed sign, or the
        constant of the wrong sign).
    """
    lam, vec, lv, d = _eig(q)
    if np.all(lam < 0):
        lam, lv, d = -lam, -lv, -d
    if not np.all(lam > 0):
        raise FitError("quadric is not an ellipsoid (eigenvalues of D differ in sign or vanish)")
    x0 = -np.linalg.solve(vec @ np.diag(lam) @ vec.T, lv)
    big_l = float(x0 @ (vec @ np.diag(lam) @ vec.T) @ x0 - d)
    if big_l <= 0:
        raise FitError("quadric is an imaginary ellipsoid")
    radii = np.sqrt(big_l / lam)
    order = np.argsort(-radii)
    rot = vec[:, order]
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1
    return x0, rot, radii[order]


def cylinder_from_quadric(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A point on the axis (3,), the unit axis (3,), the two radii (2,) and their directions
    (3, 2) of a real elliptic cylinder (D of rank 2; its smallest eigenvalue is dropped)."""
    lam, vec, lv, d = _eig(q)
    k = int(np.argmin(np.abs(lam)))
    keep = [i for i in range(3) if i != k]
    lam2, vec2 = lam[keep], vec[:, keep]
    if lam2[0] * lam2[1] <= 0:
        raise FitError("quadric is not an elliptic cylinder (eigenvalues differ in sign)")
    if lam2[0] < 0:
        lam2, lv, d = -lam2, -lv, -d
    x0 = -vec2 @ ((vec2.T @ lv) / lam2)
    big_l = float(np.sum(lam2 * (vec2.T @ x0) ** 2) - d)
    if big_l <= 0:
        raise FitError("quadric is an imaginary elliptic cylinder")
    return x0, vec[:, k], np.sqrt(big_l / lam2), vec2


def cone_from_quadric(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apex (3,), unit axis (3,) (sign undetermined) and the two half-angles (2,) of a real
    elliptic cone (rank(D) = 3, the constant of the completed square dropped)."""
    lam, vec, lv, _ = _eig(q)
    pos = lam > 0
    if pos.sum() == 2:
        lam, lv = -lam, -lv
        pos = ~pos
    if pos.sum() != 1:
        raise FitError("quadric is not a real cone (eigenvalues of D share a sign)")
    apex = -np.linalg.solve(vec @ np.diag(lam) @ vec.T, lv)
    i = int(np.flatnonzero(pos)[0])
    others = [j for j in range(3) if j != i]
    half = np.arctan(np.sqrt(lam[i] / -lam[others]))
    return apex, vec[:, i], half


def coincident_plane_from_quadric(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit normal and offset of the plane of ``(n . x - o)^2 = 0`` (D of rank 1)."""
    lam, vec, lv, _ = _eig(q)
    i = int(np.argmax(np.abs(lam)))
    n = vec[:, i]
    return n, float(-(lv @ n) / lam[i])


def cylinder_extent(points: np.ndarray, point: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (mid-point of the axis segment covered by ``points``) and full height: the
    paper's projection of the data onto the axis."""
    h = (points - point) @ axis
    lo, hi = float(h.min()), float(h.max())
    return point + axis * (0.5 * (lo + hi)), max(hi - lo, 1e-9)


def cone_extent(points: np.ndarray, apex: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis oriented into the nappe holding most of ``points`` and the covered ``[near, far]``
    range of distances from the apex along it."""
    h = (points - apex) @ axis
    if np.median(h) < 0:
        axis, h = -axis, -h
    hp = h[h > 0]
    if len(hp) == 0:
        raise FitError("no points lie on the cone's nappe")
    near, far = max(float(hp.min()), 0.0), float(hp.max())
    if far <= near:
        far = near + 1e-9 * max(1.0, far)
    return axis, np.array([near, far])


def circular_half_angle(half_angles: np.ndarray) -> float:
    """One half-angle for an elliptic cone: the angle of the mean tangent."""
    return float(math.atan(float(np.mean(np.tan(half_angles)))))
