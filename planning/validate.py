"""Dense re-checking of paths: is a path planned on one representation safe on another?

A path is a list of waypoints joined by straight motions in configuration space (linear
for joint spaces, linear position and spherical-linear rotation for SE(3), as OMPL
interpolates). :func:`check_path` re-checks it at states so close that no point of the
robot moves more than ``step`` metres between two of them (``robot.max_displacement``;
1 mm by default, :data:`VALIDATION_STEP`), against any checker with ``collide_batch`` — a
:class:`~planning.collision.scene.CollisionScene` of the raw triangulated scan or of the
ground truth, a :class:`~planning.collision.fast.FastChecker`, or the indexed raw scan
(:class:`~planning.collision.rawscan.RawScanChecker`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .collision.motion import motion_parameters
from .collision.protocol import BatchCollider, Checker, LocalizingChecker, RobotLike

#: Robot motion between two re-checked states of a path, metres (the commands' and the
#: benchmark's dense re-check against the raw scan; 1 mm: the contract).
VALIDATION_STEP = 0.001
# States per collide_batch call while re-checking (bounds memory for long paths).
_CHUNK = 4096
# Checkers that index their geometry (planning.collision.rawscan.RawScanChecker) report minimum
# distances up to this far (metres); beyond it a path counts as that far clear. The local
# scene grows through these reaches until the minimum lies within one (a path close to the
# scan needs only the triangles close to it).
DISTANCE_REACHES = (0.005, 0.01, 0.02, 0.05)
DISTANCE_REACH = DISTANCE_REACHES[-1]
# Coarse stride of min_over_path (states).
_STRIDE = 16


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
        contact), when distances were asked for; None also when it is beyond
        ``distance_reach``.
    step : float
        The robot-motion step used, metres.
    distance_reach : float or None
        Distances were computed up to this far only (an indexed checker such as
        :class:`~planning.collision.rawscan.RawScanChecker`); None: without limit.
    """

    valid: bool
    checked: int
    first_invalid: int | None
    first_invalid_state: list[float] | None
    min_distance: float | None
    step: float
    distance_reach: float | None = None

    def to_dict(self) -> dict:
        d = {"valid": self.valid, "checked": self.checked, "first_invalid": self.first_invalid,
             "min_distance": self.min_distance, "step": self.step}
        if self.distance_reach is not None:
            d["distance_reach"] = self.distance_reach
        return d


def dense_states(robot: RobotLike, states: Sequence[Sequence[float]], step: float) -> tuple[np.ndarray, np.ndarray]:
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
        out.append(robot.interpolate(wp[i], wp[i + 1], ts))
        seg.append(np.full(len(ts), i, dtype=np.int64))
    return np.vstack(out), np.concatenate(seg)


def min_over_path(distance: Callable[[int], float], n: int, step: float, stride: int = _STRIDE) -> float:
    """The minimum of ``distance(i)`` over states ``i = 0 .. n-1`` of a densely sampled
    path, evaluating few of them.

    Consecutive states are at most ``step`` metres of robot motion apart, so a distance
    changes by at most ``step`` from one to the next (it is 1-Lipschitz in the motion).
    Every ``stride``-th state is evaluated; a stretch between two evaluated states ``a <
    b`` cannot go below ``(d_a + d_b - (b - a) step) / 2``, and only stretches whose bound
    is below the best value so far are split further (branch and bound). The result is the
    minimum over all ``n`` states, as a full scan would find.

    Examples
    --------
    >>> d = [abs(i - 40) * 0.001 + 0.01 for i in range(100)]
    >>> min_over_path(lambda i: d[i], len(d), 0.001)
    0.01
    """
    import heapq

    if n <= 0:
        return math.inf
    values: dict[int, float] = {}

    def value(i: int) -> float:
        if i not in values:
            values[i] = float(distance(i))
        return values[i]

    marks = sorted(set(range(0, n, max(1, int(stride)))) | {n - 1})
    best = min(value(i) for i in marks)
    heap = []

    def push(a: int, b: int) -> None:
        if b - a > 1:
            bound = (value(a) + value(b) - (b - a) * step) / 2
            if bound < best:
                heapq.heappush(heap, (bound, a, b))

    for a, b in itertools.pairwise(marks):
        push(a, b)
    while heap:
        bound, a, b = heapq.heappop(heap)
        if bound >= best:
            break
        m = (a + b) // 2
        best = min(best, value(m))
        push(a, m)
        push(m, b)
    return best


def check_path(robot: RobotLike, scene_or_checker: Checker | BatchCollider | LocalizingChecker,
               states: Sequence[Sequence[float]], step: float = VALIDATION_STEP,
               distances: bool = True) -> PathCheck:
    """Re-check a path densely against a scene or checker.

    Parameters
    ----------
    robot : RobotLike
    scene_or_checker : Checker, BatchCollider or LocalizingChecker
        Anything with ``collide_batch(robot, qs)`` (a :class:`Checker`, with its
        ``distance(robot, q)``, when ``distances``), or a :class:`LocalizingChecker`, whose
        ``localized(robot, qs, reach)`` gives such a scene for the path's states
        (:class:`~planning.collision.rawscan.RawScanChecker`: the cost then follows the
        path, not the scan; distances up to :data:`DISTANCE_REACH`).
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
        raise ValueError("the path has no states")
    dof = int(robot.dof)
    for s in states:
        if len(s) != dof:
            raise ValueError(f"path state {list(s)!r} has {len(s)} values, the robot has {dof}")
    qs, seg = dense_states(robot, states, step)
    reach = None
    if isinstance(scene_or_checker, LocalizingChecker):
        reach = 0.0
        indexed, scene_or_checker = scene_or_checker, scene_or_checker.localized(robot, qs, 0.0)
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
    if distances and first_invalid is not None:
        min_d = 0.0
    elif distances and reach is None:
        min_d = float(min(scene_or_checker.distance(robot, q) for q in qs))
    elif distances:
        for reach in DISTANCE_REACHES:
            local = indexed.localized(robot, qs, reach)
            min_d = min_over_path(lambda i, local=local: local.distance(robot, qs[i]), len(qs), float(step))
            if min_d <= reach:
                break
        if min_d > reach:
            min_d = None  # farther than the indexed reach: clear by at least that
    return PathCheck(first_invalid is None, checked, first_invalid, first_state, min_d, float(step),
                     reach if distances and reach is not None else None)
