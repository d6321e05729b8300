"""Collision-cost timing: seeded query sets, then the collision query, the batched query,
the planner's validity query and its motion validator, each timed over the same
configurations for every representation (passes alternate between the checkers, so machine
load falls on all alike), and the timer's own overhead."""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .config import MAX_DRAWS_PER_QUERY, NEAR_BAND, TIMING_PASSES, Checker
from .stats import median_p90

if TYPE_CHECKING:
    from planning.robots import Robot

def digest(qs: np.ndarray) -> str:
    """A short fingerprint of a configuration array (which configurations were queried)."""
    a = np.ascontiguousarray(qs, dtype=np.float64)
    return hashlib.sha256(a.tobytes() + str(a.shape).encode()).hexdigest()[:16]


def sample_query_sets(robot: Robot, reference: Checker, n: int, seed: int,
                      band: float = NEAR_BAND) -> dict[str, np.ndarray]:
    """Seeded configuration sets for collision timing.

    ``near``: configurations whose robot is within ``band`` metres of the model or touching
    it (``reference.min_distance_batch``: the fast checker of the unmargined model);
    ``free``: at least ``band`` away. Uniform in the robot's bounds, sorted into the two
    sets until each has ``n`` (or the draws run out: a set may then be shorter).

    Returns
    -------
    dict with ``"near"`` and ``"free"``: (<= n, dof) float64
    """
    rng = np.random.default_rng([seed, 1])
    near, free = [], []
    have_near = have_free = 0
    draws = 0
    batch = max(4 * n, 256)
    while (have_near < n or have_free < n) and draws < MAX_DRAWS_PER_QUERY * n:
        qs = robot.random_configurations(rng, batch)
        draws += batch
        d = reference.min_distance_batch(robot, qs)
        is_near = d < band
        near.append(qs[is_near][: n - have_near])
        free.append(qs[~is_near][: n - have_free])
        have_near += len(near[-1])
        have_free += len(free[-1])
    dof = int(robot.dof)
    return {"near": np.vstack(near).reshape(-1, dof)[:n], "free": np.vstack(free).reshape(-1, dof)[:n]}


@dataclass
class QueryTiming:
    """Per-configuration collision-query times of one representation on one query set.

    Attributes
    ----------
    us : (Q,) float64
        Fastest of the passes, per configuration, microseconds.
    hits : (Q,) bool
        The query's answers (collision).
    digest : str
        :func:`digest` of the configurations the loop ran over.
    """

    us: np.ndarray
    hits: np.ndarray
    digest: str


def timer_overhead_us(samples: int = 20_000) -> float:
    """Median cost of one ``perf_counter_ns`` pair, microseconds (included in every timing)."""
    clock = time.perf_counter_ns
    d = np.empty(samples)
    for i in range(samples):
        t0 = clock()
        d[i] = clock() - t0
    return float(np.median(d)) / 1000.0


def time_collision_queries(checkers: dict[str, Checker], robot: Robot, qs: np.ndarray,
                           passes: int = TIMING_PASSES) -> dict[str, QueryTiming]:
    """Time ``collide_prepared`` of every checker over the same configurations.

    Each checker prepares its robot data (shape transforms, or sphere/capsule centres) for
    all configurations first, so the loop times the collision query alone. Passes
    alternate between the checkers (machine load falls on all alike); each
    configuration keeps its fastest pass.
    """
    qs = np.ascontiguousarray(qs, dtype=np.float64)
    key = digest(qs)
    clock = time.perf_counter_ns
    prepared = {name: c.prepare(robot, qs) for name, c in checkers.items()}
    best = {name: np.full(len(qs), np.inf) for name in checkers}
    hits = {name: np.zeros(len(qs), dtype=bool) for name in checkers}
    for name, c in checkers.items():  # warm up: compilation, caches, lazily built robot bodies
        if len(qs):
            c.collide_prepared(robot, prepared[name], 0)
    for _ in range(passes):
        for name, c in checkers.items():
            fn, prep, b, h = c.collide_prepared, prepared[name], best[name], hits[name]
            for i in range(len(qs)):
                t0 = clock()
                hit = fn(robot, prep, i)
                t1 = clock()
                dt = (t1 - t0) * 1e-3
                b[i] = min(b[i], dt)
                h[i] = hit
    return {name: QueryTiming(best[name], hits[name], key) for name in checkers}


BATCH_CHUNK = 100


def time_batch_queries(checkers: dict[str, Checker], robot: Robot, qs: np.ndarray,
                       passes: int = TIMING_PASSES, chunk: int = BATCH_CHUNK) -> dict[str, tuple[float, np.ndarray]]:
    """Microseconds per configuration of ``collide_batch(robot, qs)`` (the robot's
    kinematics included, computed for the whole batch at once), and its answers.

    The configurations go in batches of ``chunk``; each batch keeps its fastest pass (the
    passes alternate between the checkers), so a pre-emption by another process spoils
    one batch of one pass, not the figure. The compiled checker answers a batch in one
    call; an FCL scene poses the robot and calls its manager once per configuration.
    """
    qs = np.ascontiguousarray(qs, dtype=np.float64)
    if len(qs) == 0:
        return {name: (math.nan, np.zeros(0, dtype=bool)) for name in checkers}
    starts = range(0, len(qs), chunk)
    best = {name: np.full(len(starts), np.inf) for name in checkers}
    hits = {name: np.zeros(len(qs), dtype=bool) for name in checkers}
    clock = time.perf_counter_ns
    for _ in range(passes):
        for name, c in checkers.items():
            b, h = best[name], hits[name]
            for k, lo in enumerate(starts):
                part = qs[lo:lo + chunk]
                t0 = clock()
                got = c.collide_batch(robot, part)
                dt = (clock() - t0) * 1e-3
                h[lo:lo + chunk] = np.asarray(got, dtype=bool)
                b[k] = min(b[k], dt)
    return {name: (float(best[name].sum() / len(qs)), hits[name]) for name in checkers}


def time_validity_queries(checkers: dict[str, Checker], robot: Robot, qs: np.ndarray) -> dict[str, np.ndarray]:
    """Microseconds of the planner's full per-state call ``validity_checker(robot)(q)``
    (kinematics, bounds, self-collision, collision) on the same configurations (as lists,
    the way the OMPL callback passes them); the fastest of two passes."""
    states = [list(map(float, q)) for q in qs]
    clock = time.perf_counter_ns
    out = {}
    valid = {name: c.validity_checker(robot) for name, c in checkers.items()}
    best = {name: np.full(len(states), np.inf) for name in checkers}
    for _ in range(2):
        for name, fn in valid.items():
            b = best[name]
            for i, q in enumerate(states):
                t0 = clock()
                fn(q)
                b[i] = min(b[i], (clock() - t0) * 1e-3)
    for name in checkers:
        out[name] = best[name]
    return out


MOTIONS = 200
# Motion length as a fraction of the configuration space's diagonal (OMPL's default range
# of RRT-type planners is 0.2 of the space's maximum extent).
MOTION_FRACTION = 0.2


def sample_motions(robot: Robot, qs: np.ndarray, n: int = MOTIONS, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded straight motions from configurations of ``qs`` towards others, each at most
    :data:`MOTION_FRACTION` of the bounds' diagonal long (real-vector spaces; SE(3): the
    position part)."""
    if len(qs) < 2:
        return []
    rng = np.random.default_rng([seed, 4])
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    step = MOTION_FRACTION * float(np.linalg.norm(hi - lo))
    k = len(lo)
    out = []
    for _ in range(n):
        i, j = rng.choice(len(qs), size=2, replace=False)
        a, b = qs[i].copy(), qs[j].copy()
        d = float(np.linalg.norm(b[:k] - a[:k]))
        if d > step:
            b[:k] = a[:k] + (b[:k] - a[:k]) * (step / d)
        out.append((a, b))
    return out


def time_motion_checks(checkers: dict[str, Checker], robot: Robot, motions: Sequence[tuple[np.ndarray, np.ndarray]]
                       ) -> dict[str, dict[str, float | None]]:
    """Microseconds of ``motion_valid`` (the planner's motion validator) per checker on the
    same motions at the planner's default resolution: median, p90, and the median number of
    states each reports checked; the fastest of two passes."""
    from planning.planner import default_resolution

    res = default_resolution(robot)
    clock = time.perf_counter_ns
    best = {name: np.full(len(motions), np.inf) for name in checkers}
    states = {name: np.zeros(len(motions)) for name in checkers}
    for _ in range(2):
        for name, c in checkers.items():
            for k, (a, b) in enumerate(motions):
                t0 = clock()
                _, n = c.motion_valid(robot, a, b, res)
                best[name][k] = min(best[name][k], (clock() - t0) * 1e-3)
                states[name][k] = n
    return {name: {**median_p90(best[name]), "states": float(np.median(states[name])) if len(motions) else None}
            for name in checkers}


def profile_kinematics(robot: Robot, qs: np.ndarray, samples: int = 300) -> dict[str, float]:
    """Median microseconds of the robot's per-state kinematics that the checkers call:
    ``shape_transforms`` (FCL scenes) and ``spheres`` (the fast checker)."""
    clock = time.perf_counter_ns
    out = {}
    for name in ("shape_transforms", "spheres"):
        fn = getattr(robot, name)
        d = []
        for q in qs[:samples]:
            x = np.asarray(q, dtype=np.float64)
            t0 = clock()
            fn(x)
            d.append((clock() - t0) * 1e-3)
        out[name] = float(np.median(d)) if d else math.nan
    return out

