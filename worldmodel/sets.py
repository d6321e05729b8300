"""Set operations on integer arrays by sorting, for the hot paths of segmentation and
preprocessing.

NumPy 2's ``np.unique`` without ``return_*`` options goes through a hash table that, on
hundreds of thousands of distinct values, is 20-50x slower than sorting them (0.5 s
against 0.02 s for 200 000 point indices here); these helpers give the same sorted
results through ``np.sort`` and ``np.searchsorted``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["isin_sorted", "unique_sorted"]


def unique_sorted(a: np.ndarray) -> np.ndarray:
    """The sorted distinct values of ``a`` (as ``np.unique(a)``, by a sort).

    Parameters
    ----------
    a : array_like of int or float (any shape; flattened)

    Returns
    -------
    (K,) ndarray
        Ascending distinct values.

    Examples
    --------
    >>> unique_sorted(np.array([3, 1, 3, 2, 1])).tolist()
    [1, 2, 3]
    """
    s = np.sort(np.asarray(a).ravel())
    if len(s) == 0:
        return s
    keep = np.empty(len(s), bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def isin_sorted(a: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Which entries of ``a`` are among the ascending ``values`` (as ``np.isin``).

    Parameters
    ----------
    a : ndarray
    values : (K,) ndarray, ascending (e.g. from :func:`unique_sorted`)

    Returns
    -------
    bool ndarray of ``a``'s shape

    Examples
    --------
    >>> isin_sorted(np.array([5, 1, 4, 7]), np.array([1, 4, 6])).tolist()
    [False, True, True, False]
    """
    a = np.asarray(a)
    if len(values) == 0:
        return np.zeros(a.shape, bool)
    pos = np.minimum(np.searchsorted(values, a), len(values) - 1)
    return values[pos] == a
