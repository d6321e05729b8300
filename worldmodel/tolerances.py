"""Tolerances relative to the data's own scale, collected in one place.

Every geometric decision that compares a size with "zero" (is this point set collinear,
coplanar, a single point?) uses :func:`spread` and :data:`DEGENERACY_RTOL`; every reader
rejects coordinates beyond :data:`MAX_COORDINATE`.
"""

from __future__ import annotations

import numpy as np

#: Largest coordinate magnitude (metres) a range scan can hold: 10,000 km. A scan with a
#: larger coordinate is in other units (or corrupt); readers reject it naming the file.
MAX_COORDINATE = 1e7

#: Degeneracy tolerance, relative to the data's magnitude: a direction whose standard
#: deviation is at most ``DEGENERACY_RTOL * max(|x|_max, std_0)`` carries no information.
#: Scans are mostly stored as float32 (PCD, PLY), which rounds each coordinate by up to
#: ``eps32 / 2 * |x|``: an exactly collinear set then shows a spread across the line of
#: ``eps32 / sqrt(12) * |x| = 3.4e-8 |x|``, and printed text of 9 significant digits one of at
#: most ``2.9e-10 |x|``. The tolerance, 8 x eps32 = 9.5e-7, sits 28x above the float32 case;
#: the finest real range noise (0.1 mm at 1 m, 1e-4 relative) lies 100x above it.
DEGENERACY_RTOL = 8 * float(np.finfo(np.float32).eps)


def spread(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Standard deviations of the centred points along their principal axes, and the
    degeneracy tolerance (metres) they are judged by (see :data:`DEGENERACY_RTOL`).

    Parameters
    ----------
    points : (N, 3) float64, metres

    Returns
    -------
    std : (3,) float64, metres, decreasing
    tol : float, metres

    Examples
    --------
    >>> t = np.linspace(0, 1, 50)[:, None]
    >>> line = np.round(t * [1.0, 2.0, 3.0] + 100.0, 9)   # 9 decimals: rounding noise off the line
    >>> std, tol = spread(line)
    >>> bool(std[1] <= tol)
    True
    """
    c = points - points.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False) / np.sqrt(max(len(points), 1))
    sv = np.concatenate([sv, np.zeros(3 - len(sv))]) if len(sv) < 3 else sv
    return sv, degeneracy_tol(points, float(sv[0]))


def degeneracy_tol(points: np.ndarray, std0: float) -> float:
    """The tolerance of :func:`spread` for points whose largest principal spread is ``std0``."""
    magnitude = float(np.abs(points).max()) if len(points) else 0.0
    return DEGENERACY_RTOL * max(magnitude, std0)
