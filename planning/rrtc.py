"""RRT-Connect in compiled code, for the compiled checker (``plan(..., engine="compiled")``).

OMPL's planners call back into Python for every state and motion check; on the compiled
checker a sphere robot's check costs about 1 us in the kernel and 3 us in the crossing, so
OMPL's RRTConnect spends most of its time in Python. :func:`rrt_connect` runs the same
algorithm (Kuffner and LaValle's RRT-Connect as OMPL implements it: uniform samples in the
bounds, EXTEND by at most OMPL's default range, a fifth of the space's diagonal, CONNECT by
repeated EXTEND, trees swapped every iteration; nearest neighbours by linear scan in the
Euclidean metric of the real-vector space) inside one compiled loop
(:func:`planning.kernels.rrt_connect_kernel`), every motion checked by the same fused dense
motion check as OMPL's motion validator uses (so the same guarantee, planner.py's module
doc), then the compiled shortcutting. Python regains control every ``CHUNK`` iterations to
watch the time limit. Real-vector robots only (spheres and arms); OMPL stays for SE(3)
bodies and the FCL checkers. Reproducible: the compiled random stream is seeded from OMPL's
seed stream, as the shortcutting is.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from ompl import util as ou

from .kernels import rrt_connect_kernel, rrt_connect_seed

#: Iterations per compiled call between looks at the clock.
CHUNK = 64
#: Initial capacity of each tree (doubled when full).
INITIAL_NODES = 1024
#: OMPL's RRTConnect range: this fraction of the space's maximum extent.
RANGE_FRACTION = 0.2


def available(robot: Any, checker: Any) -> bool:
    """Whether :func:`rrt_connect` can plan ``robot`` on ``checker`` (a compiled checker's
    program for a real-vector robot)."""
    program = getattr(checker, "program", None)
    return robot.space != "se3" and program is not None and program(robot) is not None


def rrt_connect(robot: Any, checker: Any, q_start: np.ndarray, q_goal: np.ndarray, time_limit: float, resolution: float,
                clearance: float = 0.0) -> dict[str, Any]:
    """Plan q_start -> q_goal (both valid) with the compiled RRT-Connect.

    Returns a dict: ``solved``, ``states`` ((m, dof) waypoints start to goal, empty when not
    solved), ``motions``, ``checked`` (states evaluated), ``iterations``, ``nodes``,
    ``seconds``.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.model import WorldModel
    >>> from worldmodel.primitives import Box
    >>> from planning.collision import FastChecker
    >>> from planning.robots import make_robot
    >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]), size=np.array([0.2, 1.0, 1.0]))
    >>> ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
    >>> out = rrt_connect(ball, FastChecker(WorldModel([wall])), np.array([-0.5, 0, 0.5]), np.array([0.5, 0, 0.5]),
    ...                   1.0, 0.01)
    >>> out["solved"], out["states"][0].tolist(), out["states"][-1].tolist()
    (True, [-0.5, 0.0, 0.5], [0.5, 0.0, 0.5])
    """
    fb, ib = checker.program(robot)
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    max_step = RANGE_FRACTION * float(np.linalg.norm(hi - lo))
    dof = len(lo)
    nodes = np.zeros((2, INITIAL_NODES, dof))
    parent = np.full((2, INITIAL_NODES), -1, dtype=np.int64)
    nodes[0, 0], nodes[1, 0] = q_start, q_goal
    counts = np.ones(2, dtype=np.int64)
    state = np.array([0, -1, -1, 0, 0, 0], dtype=np.int64)
    # numba's stream, seeded from OMPL's: reproducible with the plan's seed and run
    rrt_connect_seed(int(ou.RNG().uniformInt(0, 2**30)))
    t0 = time.perf_counter()
    solved = False
    while True:
        r = rrt_connect_kernel(nodes, parent, counts, state, float(resolution), fb, ib, float(clearance), max_step,
                               CHUNK)
        if r == 1:
            solved = True
            break
        if r == 2:  # a tree is full: double both
            n = nodes.shape[1]
            nodes = np.concatenate([nodes, np.zeros_like(nodes)], axis=1)
            parent = np.concatenate([parent, np.full((2, n), -1, dtype=np.int64)], axis=1)
        if time.perf_counter() - t0 >= time_limit:
            break
    states = np.zeros((0, dof))
    if solved:
        half = []
        for t in (0, 1):
            i, chain = int(state[1 + t]), []
            while i >= 0:
                chain.append(nodes[t, i].copy())
                i = int(parent[t, i])
            half.append(chain)
        # tree 0's chain runs meeting node -> start, tree 1's meeting node -> goal; the two
        # meeting nodes are the same state (CONNECT reached it)
        states = np.array(half[0][::-1] + half[1][1:])
    return {"solved": solved, "states": states, "motions": int(state[3]), "checked": int(state[4]),
            "iterations": int(state[5]), "nodes": int(counts.sum()), "seconds": time.perf_counter() - t0}


def path_length(states: np.ndarray) -> float:
    """Euclidean length of a real-vector path (OMPL's metric of the space)."""
    if len(states) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(states, axis=0), axis=1)))

