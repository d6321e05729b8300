"""Summary statistics of the benchmark's measurements (None where there is nothing to summarise)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def median_p90(values: Sequence[float | None] | np.ndarray) -> dict[str, float | None]:
    """Median and 90th percentile of the values that are not None.

    Examples
    --------
    >>> median_p90([1.0, None, 3.0, 2.0])
    {'median': 2.0, 'p90': 2.8}
    >>> median_p90([])
    {'median': None, 'p90': None}
    """
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if len(v) == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


def rate(values: Sequence[Any]) -> float | None:
    """Share of true values among those that are not None.

    Examples
    --------
    >>> rate([True, False, None, True, True])
    0.75
    """
    v = [bool(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def ratio(a: float | None, b: float | None) -> float | None:
    """``b / a`` (how many times faster ``a`` is than ``b``), None without two finite times.

    Examples
    --------
    >>> ratio(2.0, 10.0), ratio(None, 1.0), ratio(0.0, 1.0)
    (5.0, None, None)
    """
    if a is None or b is None or not a or not math.isfinite(a) or not math.isfinite(b):
        return None
    return float(b) / float(a)
