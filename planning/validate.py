"""Dense re-checking of paths: is a path planned on one representation safe on another?

A path is a list of waypoints joined by straight motions in configuration space (linear
for joint spaces, linear position and spherical-linear rotation for SE(3), as OMPL
interpolates). :func:`check_path` re-checks it at states so close that no point of the
robot moves more than ``step`` metres between two of them (``robot.max_displacement``;
1 mm by default), against any checker with ``collide_batch`` — a
:class:`~planning.scene.CollisionScene` of the raw triangulated scan or of the ground truth,
or a :class:`~planning.checker.FastChecker`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from worldmodel.errors import InputError

from .kernels import bisection_order_kernel

# States per collide_batch call while re-checking (bounds memory for long paths).
_CHUNK = 4096


def bisection_order(n: int) -> np.ndarray:
    """Indices 0..n-1 in the order OMPL's discrete motion validator visits a motion's
    states (the end first, then midpoints of ever finer halves), so that a collision
    is found early. Compiled (:func:`planning.kernels.bisection_order_kernel`)."""
    return bisection_order_kernel(int(n))


def motion_parameters(robot: Any, q1: Sequence[float], q2: Sequence[float], resolution: float) -> np.ndarray:
    """Interpolation parameters ``t`` in (0, 1] of the states to check on ``q1 -> q2``.

    ``n = ceil(robot.max_displacement(q1, q2) / resolution)`` equal steps, so that no
    point of the robot moves more than ``resolution`` metres between two checked states
    (``max_displacement`` bounds the motion of any robot point and scales with the length
    of the motion). ``q1`` itself is not included.

    Returns
    -------
    (n,) float64, ending with 1.0
    """
    if not (resolution > 0 and math.isfinite(resolution)):
        raise InputError(f"motion-check resolution must be positive, got {resolution}")
    d = float(robot.max_displacement(np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)))
    n = max(1, int(math.ceil(d / resolution))) if math.isfinite(d) else 1
    return np.arange(1, n + 1, dtype=np.float64) / n


def interpolate_states(robot: Any, q1: Sequence[float], q2: Sequence[float], ts: np.ndarray) -> np.ndarray:
    """States (T, dof) on the straight motion ``q1 -> q2`` at parameters ``ts`` (T,).

    Real-vector robots: linear. SE(3) robots (``x, y, z, qw, qx, qy, qz``): linear
    position and slerp along the shorter arc, as OMPL's ``SE3StateSpace`` interpolates.
    """
    a = np.asarray(q1, dtype=np.float64)
    b = np.asarray(q2, dtype=np.float64)
    t = np.asarray(ts, dtype=np.float64)[:, None]
    if getattr(robot, "space", "realvector") != "se3":
        return a + t * (b - a)
    pos = a[:3] + t * (b[:3] - a[:3])
    qa = a[3:] / np.linalg.norm(a[3:])
    qb = b[3:] / np.linalg.norm(b[3:])
    dot = float(qa @ qb)
    if dot < 0:
        qb, dot = -qb, -dot
    if dot > 1 - 1e-12:
        rot = qa + t * (qb - qa)
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        rot = (np.sin((1 - t) * theta) * qa + np.sin(t * theta) * qb) / s
    rot /= np.linalg.norm(rot, axis=1, keepdims=True)
    return np.hstack([pos, rot])


@dataclass(frozen=True)
class PathCheck:
    """The result of :func:`check_path`.

    Attributes
    ----------
    valid : bool
        No checked state collides.
    checked : int
        States checked (waypoints included; up to the chunk of the first collision).
    first_invalid : int or None
        Index ``i`` of the first segment ``states[i] -> states[i+1]`` that holds a
        colliding state (0 also when the first waypoint collides); None when valid.
    first_invalid_state : list of float or None
        The first colliding configuration found.
    min_distance : float or None
        Smallest robot-obstacle distance over the checked states (metres, 0.0 in
        contact), when distances were asked for.
    step : float
        The robot-motion step used, metres.
    """

    valid: bool
    checked: int
    first_invalid: int | None
    first_invalid_state: list[float] | None
    min_distance: float | None
    step: float

    def to_dict(self) -> dict:
        return {"valid": self.valid, "checked": self.checked, "first_invalid": self.first_invalid,
                "min_distance": self.min_distance, "step": self.step}


def dense_states(robot: Any, states: Sequence[Sequence[float]], step: float) -> tuple[np.ndarray, np.ndarray]:
    """All states of a path at robot-motion spacing ``step`` and the segment of each.

    Returns
    -------
    states : (T, dof) float64
        The first waypoint, then the interpolated states of every segment (each segment
        ending at its waypoint).
    segment : (T,) int64
        The segment index of each state (0 for the first waypoint).
    """
    wp = [np.asarray(s, dtype=np.float64) for s in states]
    out = [wp[0][None, :]]
    seg = [np.zeros(1, dtype=np.int64)]
    for i in range(len(wp) - 1):
        ts = motion_parameters(robot, wp[i], wp[i + 1], step)
        out.append(interpolate_states(robot, wp[i], wp[i + 1], ts))
        seg.append(np.full(len(ts), i, dtype=np.int64))
    return np.vstack(out), np.concatenate(seg)


def check_path(robot: Any, scene_or_checker: Any, states: Sequence[Sequence[float]], step: float = 0.001,
               distances: bool = True) -> PathCheck:
    """Re-check a path densely against a scene or checker.

    Parameters
    ----------
    robot : planning.robots.Robot
    scene_or_checker : CollisionScene or FastChecker
        Anything with ``collide_batch(robot, qs)`` (and ``distance(robot, q)`` when
        ``distances``).
    states : sequence of (dof,) float
        The waypoints.
    step : float, metres
        No robot point moves more than this between two checked states.
    distances : bool
        Also compute the minimum distance over the checked states (one distance query per
        state: slower than the collision test).

    Returns
    -------
    PathCheck
        Environment collisions only: joint limits and self-collision are the planner's,
        and do not depend on the representation.
    """
    if len(states) == 0:
        raise InputError("the path has no states")
    dof = int(robot.dof)
    for s in states:
        if len(s) != dof:
            raise InputError(f"path state {list(s)!r} has {len(s)} values, the robot has {dof}")
    qs, seg = dense_states(robot, states, step)
    first_invalid, first_state, checked = None, None, 0
    for lo in range(0, len(qs), _CHUNK):
        chunk = qs[lo:lo + _CHUNK]
        hit = np.asarray(scene_or_checker.collide_batch(robot, chunk), dtype=bool)
        checked += len(chunk)
        if np.any(hit):
            k = lo + int(np.argmax(hit))
            first_invalid, first_state = int(seg[k]), qs[k].tolist()
            break
    min_d = None
    if distances:
        min_d = 0.0 if first_invalid is not None else float(min(scene_or_checker.distance(robot, q) for q in qs))
    return PathCheck(first_invalid is None, checked, first_invalid, first_state, min_d, float(step))
