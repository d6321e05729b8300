"""Input checks and small linear-algebra helpers shared by the fitting modules."""

from __future__ import annotations

import numpy as np

from ..errors import FitError, InputError
from ..tolerances import degeneracy_tol, spread  # noqa: F401  (spread: re-exported)


def check_points(points: np.ndarray, min_points: int, what: str) -> np.ndarray:
    """Validate ``points`` as finite (N, 3) float64 with at least ``min_points`` rows.

    Raises
    ------
    InputError
        Wrong shape or non-finite values (misuse).
    FitError
        Fewer points than the model ``what`` has parameters to determine.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("points must be finite")
    if len(p) < min_points:
        raise FitError(f"a {what} fit needs at least {min_points} points, got {len(p)}")
    return p


def point_scale(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and RMS distance from it (the length unit of the normalised fits)."""
    c = points.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((points - c) ** 2, axis=1))))
    return c, s


def extent_size(points: np.ndarray) -> float:
    """Diagonal of the axis-aligned bounding box (the data's size, metres)."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0


def check_spread(points: np.ndarray, what: str, need: int = 3) -> np.ndarray:
    """Singular-value spread of the centred points (standard deviations per principal axis,
    metres); raise :class:`FitError` when they span fewer than ``need`` dimensions
    (coincident, collinear or, for ``need=3``, coplanar points) by the tolerance of
    :func:`spread`, relative to the data's own scale."""
    sv, tol = spread(points)
    if sv[0] <= tol:
        raise FitError(f"all points coincide: a {what} is not determined")
    if need >= 2 and sv[1] <= tol:
        raise FitError(f"points are collinear (spread across the line {sv[1]:.3g} m, below the "
                       f"tolerance {tol:.3g} m): a {what} is not determined")
    if need >= 3 and sv[2] <= tol:
        raise FitError(f"points are coplanar (spread off the plane {sv[2]:.3g} m, below the "
                       f"tolerance {tol:.3g} m): a {what} is not determined")
    return sv


def is_flat(sv: np.ndarray, points: np.ndarray) -> bool:
    """Whether a spread from :func:`check_spread` is planar within the degeneracy tolerance."""
    return bool(sv[2] <= degeneracy_tol(points, float(sv[0])))


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
