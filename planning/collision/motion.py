"""How a straight motion is checked: the interpolation parameters of its states and the
order they are visited in (OMPL's discrete motion validator's).

Shared by the checkers' ``motion_valid`` (their reference paths; the fused kernels do the
same arithmetic, :func:`planning.kernels.fused_check`) and the dense re-check of
:mod:`planning.validate`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..kernels import bisection_order_kernel
from .protocol import RobotLike


def bisection_order(n: int) -> np.ndarray:
    """Indices 0..n-1 in the order OMPL's discrete motion validator visits a motion's
    states (the end first, then midpoints of ever finer halves), so that a collision
    is found early. Compiled (:func:`planning.kernels.bisection_order_kernel`).

    Examples
    --------
    >>> bisection_order(5).tolist()
    [4, 2, 1, 3, 0]
    """
    return bisection_order_kernel(int(n))


def check_resolution(resolution: float) -> None:
    """Raise ``ValueError`` unless ``resolution`` (metres of robot motion between checked
    states) is a positive finite number."""
    if not (resolution > 0 and math.isfinite(resolution)):
        raise ValueError(f"motion-check resolution must be positive, got {resolution}")


def motion_parameters(robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float) -> np.ndarray:
    """Interpolation parameters ``t`` in (0, 1] of the states to check on ``q1 -> q2``.

    ``n = ceil(robot.max_displacement(q1, q2) / resolution)`` equal steps, so that no
    point of the robot moves more than ``resolution`` metres between two checked states
    (``max_displacement`` bounds the motion of any robot point and scales with the length
    of the motion). ``q1`` itself is not included.

    Returns
    -------
    (n,) float64, ending with 1.0

    Raises
    ------
    ValueError
        ``resolution`` is not a positive number.
    """
    check_resolution(resolution)
    d = float(robot.max_displacement(np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)))
    n = max(1, math.ceil(d / resolution)) if math.isfinite(d) else 1
    return np.arange(1, n + 1, dtype=np.float64) / n
