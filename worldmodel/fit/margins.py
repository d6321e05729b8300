"""Certified margins: the distance from a primitive's surface within which its inliers lie.

A collision check inflates each fitted primitive by its ``margin``. The rms of the fit does
not bound the tail of the residuals (noise on a drum, mixed pixels along an edge), so the
margin is an order statistic of the inliers' orthogonal distances, chosen so that it is a
distribution-free upper tolerance bound:

    with confidence ``CONFIDENCE`` (95 %), at least ``SHARE`` (99.9 %) of the points of the
    same surface, seen by the same sensor, lie within ``margin`` of the fitted surface.

For ``n`` exchangeable distances the ``r``-th smallest covers a share ``>= p`` of the
distribution with probability ``P(Binomial(n, p) <= r - 1)`` (Wilks 1941), whatever the
distribution. The margin is the smallest such order statistic; where no order statistic
certifies it (fewer than 2995 inliers for 99.9 % at 95 %) the margin is the largest distance
(all inliers), the best a sample of that size can state.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONFIDENCE", "SHARE", "certified_margin", "tolerance_rank"]

#: The share of a surface's points a margin bounds, and the confidence of that bound.
SHARE = 0.999
CONFIDENCE = 0.95


def tolerance_rank(n: int, share: float = SHARE, confidence: float = CONFIDENCE) -> int:
    """The smallest rank ``r`` (1-based) whose order statistic of ``n`` samples bounds
    ``share`` of the distribution with ``confidence``; ``n + 1`` when none does.

    Examples
    --------
    >>> tolerance_rank(100, 0.9, 0.95)
    96
    >>> tolerance_rank(1000, 0.999, 0.95)
    1001
    """
    # the binomial CDF as scipy.special's bdtr (= scipy.stats.binom.cdf to 1e-10): importing
    # scipy.stats would cost every ``worldmodel fit`` about 0.5 s of CPU
    from scipy.special import bdtr

    if n <= 0:
        return 1
    r = np.arange(1, n + 1)
    ok = bdtr(r - 1, n, share) >= confidence
    return int(r[np.argmax(ok)]) if ok.any() else n + 1


def certified_margin(distances: np.ndarray, share: float = SHARE, confidence: float = CONFIDENCE) -> float:
    """Margin (metres) that bounds ``share`` of a surface's residuals with ``confidence``.

    Parameters
    ----------
    distances : (N,) float64, metres
        Orthogonal distances of a primitive's inliers from its fitted surface.
    share, confidence : float in (0, 1)

    Returns
    -------
    float
        The certifying order statistic of ``|distances|`` (module doc), the largest distance
        when ``N`` is too small to certify ``share``; 0 for no distances.

    Examples
    --------
    >>> import numpy as np
    >>> d = np.abs(np.random.default_rng(0).normal(0, 0.001, 10000))
    >>> 0.0033 < certified_margin(d) < 0.0040   # the 99.9 % quantile of |N(0, 1 mm)| is 3.29 mm
    True
    """
    if not (0 < share < 1 and 0 < confidence < 1):
        raise ValueError(f"share and confidence must lie in (0, 1), got {share}, {confidence}")
    d = np.abs(np.asarray(distances, dtype=np.float64).ravel())
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return 0.0
    r = tolerance_rank(len(d), share, confidence)
    if r > len(d):
        return float(d.max())
    return float(np.partition(d, r - 1)[r - 1])
