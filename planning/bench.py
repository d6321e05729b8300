"""``worldmodel bench``: planning time and collision cost on the fitted model vs the raw scan.

One scene (a fixture name or a scan file), one robot, six representations of the same
world, measured side by side in one process:

``model``
    The default (conservative) model as FCL geometry (:func:`planning.scene.model_scene`):
    every fitted primitive inflated by its certified margin, and the residual obstacles.
``model_fast``
    The same model through the compiled closed-form checker (:class:`planning.checker.FastChecker`).
``model_margin``
    The fitted primitives inflated by ``k x rms`` instead (``--margin-k``), residual
    obstacles included, compiled checker.
``model_bare``
    The bare fitted surfaces: no margins, no residual obstacles, compiled checker.
``raw_mesh``
    The raw triangulated scan as one FCL BVH (:func:`planning.scene.raw_mesh_scene`).
``octree``
    An occupancy octree of the scan points (:func:`planning.scene.octree_scene`) at a voxel
    size derived from the point spacing.

Measured for each: size (primitives, triangles, memory, build time); the collision cost of
one query, in a tight loop over the SAME configurations for every representation (the
robot's kinematics computed beforehand with ``prepare``, so only the collision query is
timed), near surfaces and in free space; the full validity query as the planner calls it
(kinematics, bounds, self-collision and the collision query); and planning with OMPL on
seeded problems that are free in every representation: time, success, path length,
validity checks, and ``valid_against_raw`` (the fraction of solved paths that stay
collision-free when re-checked at 1 mm steps against the raw triangulated scan).

Outputs (:func:`write_outputs`): ``results.json`` (format "worldmodel-bench", version 1,
interfaces.md), ``results.csv`` (one row per representation x planner), one OMPL benchmark
log per representation (``<repr>.log``, read by OMPL's ``ompl_benchmark_statistics.py``),
``summary.md`` (the tables as Markdown) and PNG plots (:mod:`planning.benchplots`).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.errors import InputError

REPRESENTATIONS = ("model", "model_fast", "model_margin", "model_bare", "raw_mesh", "octree")
FIXTURE_SCENES = ("corner", "bowl", "pipe_rack", "quadric_zoo", "mug")
#: The representation every path is re-checked against, and the baseline of the ratios.
BASELINE = "raw_mesh"

DEFAULT_MARGIN_K = 3.0
# Octree voxel = this many median nearest-neighbour point spacings: a voxel a little larger
# than the spacing keeps a sampled surface gap-free in the octree.
OCTREE_SPACING_FACTOR = 1.5
SPACING_SAMPLE = 20_000
# Configurations closer than this to the model (or touching it) are "near surfaces".
NEAR_BAND = 0.05
# Draws per wanted query configuration before the near/free sets are given up on.
MAX_DRAWS_PER_QUERY = 200
TIMING_PASSES = 3
# Validity queries (the planner's full per-state call) timed per representation.
VALIDITY_QUERIES = 300
# Start/goal candidates drawn per problem, and candidate pairs tried per problem.
CANDIDATES_PER_PROBLEM = 40
PAIRS_PER_PROBLEM = 30
DEFAULT_CLEARANCE = 0.02
VALIDATION_STEP = 0.001
# Workspace of a sphere or rigid-body robot: the scan's box between these percentiles.
WORKSPACE_PERCENTILES = (0.5, 99.5)
# The seed paper's corner scene (Feddema & Little 1997, section 4): points, triangles of a
# simple triangulation, polygons of the fitted model.
# The command's presets: its defaults (a single-scene bench in about 3 minutes on 2 shared
# cores, the Panda in the corner being the longest), and --quick (about a minute).
DEFAULTS = {"problems": 3, "runs": 2, "time": 5.0, "queries": 500, "motions": 100}
QUICK = {"problems": 2, "runs": 1, "time": 2.0, "queries": 200, "motions": 30}
PAPER_CORNER = {"input_points": 48000, "raw_triangles": 96000, "model_polygons": 500}


# ---- configuration --------------------------------------------------------------------------

@dataclass
class BenchConfig:
    """What one benchmark run measures (the ``worldmodel bench`` options).

    Attributes
    ----------
    scene : str
        A fixture name (:data:`FIXTURE_SCENES`) or a scan file.
    robot : str
        Robot spec (``sphere:R``, ``box:X,Y,Z``, ``panda``, ``urdf:PATH``).
    planners : list of str
    problems, runs : int
        Start/goal pairs, and runs of every planner on every problem and representation.
    time_limit : float, seconds
    seed : int
        Seeds the scan simulation, the fit, the problems, the query sets and OMPL.
    queries : int
        Configurations per query set (near surfaces, free space).
    margin_k : float
        Inflation of ``model_margin`` in rms of each primitive.
    octree_resolution : float or None, metres
        None: :data:`OCTREE_SPACING_FACTOR` x the scan's median point spacing.
    clearance : float, metres
        Starts and goals keep at least this distance from every representation.
    rays : int or None
        Fixture scenes only: scan with about this many rays (fast tests).
    base : list of float or None
        Robot base pose (arms default to the scene's ``robot_base``).
    motions : int
        Straight motions timed through every representation's motion validator (for an
        arm the largest part of the collision timing).
    """

    scene: str = "corner"
    robot: str = "sphere:0.05"
    planners: list[str] = field(default_factory=lambda: ["RRTConnect"])
    problems: int = 4
    runs: int = 2
    time_limit: float = 5.0
    seed: int = 0
    queries: int = 500
    margin_k: float = DEFAULT_MARGIN_K
    octree_resolution: float | None = None
    clearance: float = DEFAULT_CLEARANCE
    rays: int | None = None
    base: list[float] | None = None
    motions: int = 100

    def check(self) -> None:
        from .planner import PLANNERS

        for p in self.planners:
            if p not in PLANNERS:
                raise InputError(f"unknown planner {p!r} (available: {', '.join(sorted(PLANNERS))})")
        if not self.planners:
            raise InputError("--planners: give at least one planner")
        for name in ("problems", "runs", "queries", "motions"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"--{name} must be at least 1, got {getattr(self, name)}")
        if not (math.isfinite(self.time_limit) and self.time_limit > 0):
            raise InputError(f"--time must be positive, got {self.time_limit}")
        if not (math.isfinite(self.margin_k) and self.margin_k >= 0):
            raise InputError(f"--margin-k must be a non-negative number of rms, got {self.margin_k}")
        if self.octree_resolution is not None and not (math.isfinite(self.octree_resolution)
                                                        and self.octree_resolution > 0):
            raise InputError(f"--octree-resolution must be positive, got {self.octree_resolution}")
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise InputError(f"--clearance must be >= 0, got {self.clearance}")
        if self.rays is not None and self.rays < 1:
            raise InputError(f"--rays must be positive, got {self.rays}")


# ---- the scene -------------------------------------------------------------------------------

@dataclass
class BenchScene:
    """A scan, its raw triangulation and its fitted model.

    Attributes
    ----------
    name : str
    scan : worldmodel.scan.Scan
    sim : fixtures.scanner.SimulatedScan or None
        The ground truth, for simulated scenes.
    model : worldmodel.model.WorldModel
    model_source : str
        ``"automatic"`` (segmentation) or ``"ground_truth_labels"`` (the simulated scene's
        labels, when automatic segmentation was unavailable or failed; see ``model_note``).
    model_note : str
    vertices : (V, 3) float64, faces : (F, 3) int64
        The raw triangulated scan.
    fit_seconds, mesh_seconds : float
    """

    name: str
    scan: Any
    sim: Any
    model: Any
    model_source: str
    model_note: str
    vertices: np.ndarray
    faces: np.ndarray
    fit_seconds: float
    mesh_seconds: float


def load_bench_scene(scene: str, seed: int = 0, rays: int | None = None) -> BenchScene:
    """Load (or simulate) a scan, triangulate it, and fit its world model.

    Parameters
    ----------
    scene : str
        ``corner``, ``bowl``, ``pipe_rack``, ``quadric_zoo`` (simulated, with ground
        truth), ``mug`` (the bundled real PCL scan) or the path of a scan file.
    seed : int
        Seeds the simulated scan and the fit.
    rays : int, optional
        Simulated scenes: about this many rays instead of the scene's default grid.
    """
    import fixtures
    from worldmodel.build import build_model
    from worldmodel.io import load_scan
    from worldmodel.mesh import triangulate_scan

    sim = None
    if scene in FIXTURE_SCENES and scene != "mug":
        from fixtures.scenes import load_scene

        sim = load_scene(scene, seed=seed, **({"rays": rays} if rays else {}))
        scan, name = sim.scan, scene
    elif scene == "mug":
        scan, name = load_scan(fixtures.MUG_SCAN), "mug"
    elif os.path.exists(scene):
        scan, name = load_scan(scene), Path(scene).stem
    else:
        raise InputError(f"scene {scene!r} is neither a scan file nor a fixture ({', '.join(FIXTURE_SCENES)})",
                         scene)
    if rays and sim is None:
        raise InputError(f"--rays applies to simulated fixture scenes only, not {scene!r}", scene)
    t0 = time.perf_counter()
    vertices, faces = triangulate_scan(scan)
    mesh_seconds = time.perf_counter() - t0
    if len(faces) == 0:
        raise InputError(f"scene {scene!r}: the scan triangulates to no triangles", scene)

    t0 = time.perf_counter()
    source, note = "automatic", ""
    try:
        model = build_model(scan, seed=seed, raw_triangles=len(faces))
        if not model.primitives:
            raise ValueError("automatic segmentation found no primitives")
    except Exception as e:  # noqa: BLE001 - any failure of segmentation falls back, reported
        if sim is None:
            raise
        note = f"automatic segmentation failed ({e.__class__.__name__}: {e}); fitted the ground-truth labels"
        print(f"worldmodel bench: {scene}: {note}", file=sys.stderr)
        model = build_model(scan, labels=sim.labels, seed=seed, raw_triangles=len(faces))
        source = "ground_truth_labels"
    fit_seconds = time.perf_counter() - t0
    if not model.primitives:
        raise InputError(f"scene {scene!r}: the world model has no primitives", scene)
    return BenchScene(name, scan, sim, model, source, note, np.asarray(vertices), np.asarray(faces),
                      fit_seconds, mesh_seconds)


def point_spacing(points: np.ndarray, seed: int = 0, sample: int = SPACING_SAMPLE) -> float:
    """Median nearest-neighbour distance of (a seeded sample of) the points, metres."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        raise InputError("the scan needs at least two points")
    tree = cKDTree(pts)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(pts), size=min(sample, len(pts)), replace=False)
    d, _ = tree.query(pts[idx], k=2)
    d = d[:, 1]
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 0.0


def bench_robot(spec: str, scene: BenchScene, base: Sequence[float] | None = None):
    """The robot placed in the scene: arms at ``base`` or the scene's ``robot_base``; a
    sphere or rigid body bounded by the scan's box (:data:`WORKSPACE_PERCENTILES`)."""
    from .robots import make_robot

    if base is None and not spec.startswith(("sphere", "box", "mesh")):
        info = getattr(scene.sim, "info", None) or {}
        if "robot_base" not in info:
            raise InputError(f"scene {scene.name!r} has no robot base for {spec!r}; give --base x,y,z")
        base = list(info["robot_base"])
    robot = make_robot(spec, base=base)
    if not (np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper))):
        lo, hi = np.percentile(scene.scan.points, WORKSPACE_PERCENTILES, axis=0)
        b = np.asarray(robot.base)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        local = (corners - b[:3, 3]) @ b[:3, :3]
        robot = robot.with_bounds(local.min(axis=0), local.max(axis=0))
    return robot


def build_representations(scene: BenchScene, margin_k: float = DEFAULT_MARGIN_K,
                          octree_resolution: float | None = None, seed: int = 0) -> dict[str, Any]:
    """The checkers of :data:`REPRESENTATIONS`, each with ``size_stats()``."""
    from .checker import FastChecker
    from .scene import model_scene, octree_scene, raw_mesh_scene

    res = octree_resolution
    spacing = point_spacing(scene.scan.points, seed)
    if res is None:
        if spacing <= 0:
            raise InputError(f"scene {scene.name!r}: cannot derive an octree resolution (coincident points)")
        res = OCTREE_SPACING_FACTOR * spacing
    reps = {
        "model": model_scene(scene.model),
        "model_fast": FastChecker(scene.model),
        "model_margin": FastChecker(scene.model, margin=margin_k),
        "model_bare": FastChecker(scene.model, margin=0.0, residual=False),
        "raw_mesh": raw_mesh_scene(scene.vertices, scene.faces),
        "octree": octree_scene(scene.scan.points, res),
    }
    reps["octree"].stats["point_spacing"] = spacing
    return reps


# ---- query sets and their timing --------------------------------------------------------------

def digest(qs: np.ndarray) -> str:
    """A short fingerprint of a configuration array (which configurations were queried)."""
    a = np.ascontiguousarray(qs, dtype=np.float64)
    return hashlib.sha256(a.tobytes() + str(a.shape).encode()).hexdigest()[:16]


def sample_query_sets(robot: Any, reference: Any, n: int, seed: int,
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


def time_collision_queries(checkers: dict[str, Any], robot: Any, qs: np.ndarray,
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
                if dt < b[i]:
                    b[i] = dt
                h[i] = hit
    return {name: QueryTiming(best[name], hits[name], key) for name in checkers}


BATCH_CHUNK = 100


def time_batch_queries(checkers: dict[str, Any], robot: Any, qs: np.ndarray,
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
                if dt < b[k]:
                    b[k] = dt
    return {name: (float(best[name].sum() / len(qs)), hits[name]) for name in checkers}


def time_validity_queries(checkers: dict[str, Any], robot: Any, qs: np.ndarray) -> dict[str, np.ndarray]:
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


def sample_motions(robot: Any, qs: np.ndarray, n: int = MOTIONS, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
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


def time_motion_checks(checkers: dict[str, Any], robot: Any, motions: Sequence[tuple[np.ndarray, np.ndarray]]
                       ) -> dict[str, dict[str, Any]]:
    """Microseconds of ``motion_valid`` (the planner's motion validator) per checker on the
    same motions at the planner's default resolution: median, p90, and the median number of
    states each reports checked; the fastest of two passes."""
    from .planner import default_resolution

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
    return {name: {**_stats(best[name]), "states": float(np.median(states[name])) if len(motions) else None}
            for name in checkers}


def profile_kinematics(robot: Any, qs: np.ndarray, samples: int = 300) -> dict[str, float]:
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


# ---- problems ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Problem:
    """A start/goal pair free (with clearance) in every representation.

    ``straight_collides``: the straight motion between them collides in the raw scan
    (the planner has work to do).
    """

    start: list[float]
    goal: list[float]
    straight_collides: bool

    def to_dict(self) -> dict:
        return {"start": self.start, "goal": self.goal, "straight_collides": self.straight_collides}


def free_in_all(checkers: dict[str, Any], robot: Any, qs: np.ndarray, clearance: float) -> np.ndarray:
    """(B,) bool: valid (bounds, self-collision) and at least ``clearance`` from the scene
    in every checker."""
    ok = np.ones(len(qs), dtype=bool)
    valid = {name: c.validity_checker(robot) for name, c in checkers.items()}
    for i, q in enumerate(qs):
        for name, c in checkers.items():
            if not valid[name](q):
                ok[i] = False
                break
            if clearance > 0 and c.distance(robot, q) < clearance:
                ok[i] = False
                break
    return ok


def make_problems(checkers: dict[str, Any], robot: Any, n: int, seed: int,
                  clearance: float = DEFAULT_CLEARANCE, baseline: str = BASELINE, truth: Any = None) -> list[Problem]:
    """``n`` seeded start/goal pairs free in every checker (and outside the ground truth's
    solids, when ``truth`` is given), preferring pairs whose straight motion collides in
    ``baseline``.

    Raises
    ------
    InputError
        When fewer than ``2 n`` free configurations turn up (a scene the robot does not fit).
    """
    from .planner import default_resolution

    rng = np.random.default_rng([seed, 2])
    pool: list[np.ndarray] = []
    drawn = 0
    budget = CANDIDATES_PER_PROBLEM * n * 50
    # cheap pre-filter: the fast model checker first, then every representation
    pre = checkers.get("model_fast")
    while len(pool) < CANDIDATES_PER_PROBLEM * n // 4 + 2 * n and drawn < budget:
        qs = robot.random_configurations(rng, 4 * n)
        drawn += len(qs)
        if pre is not None:
            qs = qs[~pre.collide_batch(robot, qs)]
        if truth is not None and len(qs):
            qs = qs[~truth.collide_batch(robot, qs)]
        ok = free_in_all(checkers, robot, qs, clearance)
        pool.extend(qs[ok])
    if len(pool) < 2 * n:
        raise InputError(f"only {len(pool)} of {drawn} sampled configurations of robot {robot.name} are free "
                         f"(clearance {clearance} m) in every representation; {2 * n} needed")
    base = checkers[baseline]
    res = default_resolution(robot)
    used = np.zeros(len(pool), dtype=bool)
    hard: list[Problem] = []
    easy: list[Problem] = []
    order = rng.permutation(len(pool))
    tries = 0
    for a_i in range(len(order)):
        if len(hard) >= n or tries >= PAIRS_PER_PROBLEM * n:
            break
        a = order[a_i]
        if used[a]:
            continue
        for b_i in range(a_i + 1, len(order)):
            b = order[b_i]
            if used[b]:
                continue
            tries += 1
            ok, _ = base.motion_valid(robot, pool[a], pool[b], res)
            p = Problem(pool[a].tolist(), pool[b].tolist(), not ok)
            if not ok:
                hard.append(p)
                used[a] = used[b] = True
                break
            if len(easy) < n:
                easy.append(p)
            if tries >= PAIRS_PER_PROBLEM * n:
                break
    problems = hard[:n]
    for p in easy:
        if len(problems) >= n:
            break
        problems.append(p)
    # easy pairs may share configurations with each other; with no hard pair at all the
    # pool still gives n distinct pairs
    k = 0
    while len(problems) < n:
        problems.append(Problem(pool[order[k]].tolist(), pool[order[k + 1]].tolist(), False))
        k += 2
    return problems


# ---- dense validation against the raw scan -----------------------------------------------------

def _barycentric_grid(n: int) -> np.ndarray:
    """Barycentric weights (S, 3) of the points (i/n, j/n) with i + j <= n."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    a = i[keep] / n
    b = j[keep] / n
    return np.column_stack([1.0 - a - b, a, b])


def triangle_samples(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points (M, 3) on every triangle such that each point of the triangle lies within
    ``spacing`` of one of them (a barycentric grid whose cells' longest edge is <= spacing)."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    n = np.maximum(1, np.ceil(longest / spacing)).astype(np.int64)
    out = []
    for k in np.unique(n):
        w = _barycentric_grid(int(k))
        out.append(np.einsum("sk,tkd->tsd", w, tri[n == k]).reshape(-1, 3))
    return np.vstack(out) if out else np.zeros((0, 3))


class ScreenedMesh:
    """``collide_batch`` of a raw-mesh :class:`~planning.scene.CollisionScene` with an
    exact screen in front of FCL, for the dense re-checking of paths (thousands of states
    per path; through python-fcl an arm state against the raw BVH costs ~0.3 ms).

    The screen is a distance grid: the voxels (side ``h``) holding points sampled on every
    triangle no more than ``h / 2`` apart, and the Euclidean distance transform of the rest.
    For a point ``p`` in a voxel at grid distance ``D`` from the nearest occupied voxel, the
    distance from ``p`` to the mesh is at least ``D - (sqrt(3) + 1/2) h`` (half a voxel
    diagonal at each end, half a sample spacing). The robot's sphere cover contains its FCL
    shapes, so a state all of whose checked cover spheres clear that bound is collision-free
    in the FCL scene; only the other states go to FCL, and the answers are FCL's, state for
    state. The links the scene does not check (a mounted arm's base) are left out of the
    screen as they are out of the scene's check. Outside the grid (padded by the largest
    cover radius) nothing can touch the mesh.
    """

    MAX_VOXELS = 8_000_000
    MIN_CELL = 0.005

    def __init__(self, scene: Any, vertices: np.ndarray, faces: np.ndarray, robot: Any,
                 cell: float | None = None) -> None:
        from scipy.ndimage import distance_transform_edt

        self.scene = scene
        ignored = set(scene.ignored_links(robot))
        self.mask = np.array([robot.link_names[k] not in ignored for k in robot.sphere_links], dtype=bool)
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        self.screened = 0
        self.passed = 0
        self.grid = None
        if len(f) == 0 or not np.any(self.mask):
            return
        used = v[np.unique(f)]
        lo, hi = used.min(axis=0), used.max(axis=0)
        rmax = float(np.max(np.asarray(robot.sphere_radii)[self.mask]))
        extent = hi - lo
        if cell is None:
            cell = max(self.MIN_CELL, float(np.prod(extent + 2 * rmax) / self.MAX_VOXELS) ** (1 / 3))
        h = float(cell)
        pad = rmax + 2 * h
        self.cell = h
        self.origin = lo - pad
        self.shape = np.ceil((extent + 2 * pad) / h).astype(np.int64) + 1
        occupied = np.zeros(tuple(self.shape), dtype=bool)
        pts = triangle_samples(v, f, h / 2)
        idx = np.floor((pts - self.origin) / h).astype(np.int64)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        self.grid = (distance_transform_edt(~occupied) * h).astype(np.float32)
        self.slack = (math.sqrt(3.0) + 0.5) * h

    def collide_batch(self, robot: Any, qs: np.ndarray) -> np.ndarray:
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        out = np.zeros(len(qs), dtype=bool)
        if self.grid is None:
            return out
        c, r = robot.spheres_batch(qs)
        c = c[:, self.mask]
        r = np.asarray(r, dtype=np.float64)[self.mask]
        idx = np.floor((c - self.origin) / self.cell).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < self.shape), axis=2)
        idx = np.clip(idx, 0, self.shape - 1)
        d = np.where(inside, self.grid[idx[..., 0], idx[..., 1], idx[..., 2]].astype(np.float64), np.inf)
        cand = ~np.all(d - self.slack > r, axis=1)
        self.screened += int(np.sum(~cand))
        self.passed += int(np.sum(cand))
        if np.any(cand):
            out[cand] = self.scene.collide_batch(robot, qs[cand])
        return out


class TruthScene:
    """The ground truth of a simulated scene, for dense path checks: its objects (solid
    boxes and cylinders, plane prisms) and its rough surfaces (height fields, as BVHs) in
    FCL, against the robot's exact shapes (not the conservative cover the compiled
    checker tests). ``collide_batch`` like a scene."""

    def __init__(self, sim: Any) -> None:
        from .scene import model_scene, raw_mesh_scene

        self.objects = model_scene(sim.objects) if len(sim.objects) else None
        meshes = [h.to_mesh() for h in getattr(sim, "rough", [])]
        self.rough = [raw_mesh_scene(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
                      for m in meshes if len(m.faces)]

    def collide_batch(self, robot: Any, qs: np.ndarray) -> np.ndarray:
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        out = np.zeros(len(qs), dtype=bool)
        if self.objects is not None:
            out |= np.asarray(self.objects.collide_batch(robot, qs), dtype=bool)
        for scene in self.rough:
            todo = ~out
            if np.any(todo):
                out[todo] = scene.collide_batch(robot, qs[todo])
        return out


# ---- planning ---------------------------------------------------------------------------------

def status_index(status: str) -> int:
    """Index of an OMPL planner status text in :data:`planning.omplog.STATUS_ENUM`."""
    from .omplog import STATUS_ENUM

    s = status.strip().lower()
    for i, name in enumerate(STATUS_ENUM[1]):
        if s.startswith(name):
            return i
    return 0


def run_planning(checkers: dict[str, Any], robot: Any, problems: Sequence[Problem], planners: Sequence[str],
                 runs: int, time_limit: float, seed: int, raw: Any, truth: Any = None,
                 progress_desc: str = "plan", say: Any = None, first_problem: int = 0) -> list[dict]:
    """Plan every problem ``runs`` times with every planner on every checker.

    The loops interleave the representations (problem, run, representation, planner), so
    machine load falls on all of them alike. Every exact solution is re-checked densely
    against ``raw`` (:func:`planning.validate.check_path`, 1 mm of robot motion), and
    against ``truth`` (the simulated scene's ground truth) when given. Every plan starts
    OMPL's seed stream afresh for its run (:func:`planning.planner.restart_ompl_stream`),
    so a plan does not depend on the plans before it: a chunk of the problems (numbered
    from ``first_problem``) planned in another process gives the same records.

    ``say``, when given, gets one progress line per problem (all its runs on every
    representation).

    Returns
    -------
    list of dict
        One record per run (the ``states`` of the path included).
    """
    from worldmodel.progress import progress

    from .planner import plan, restart_ompl_stream
    from .validate import check_path

    records = []
    total = len(problems) * runs * len(checkers) * len(planners)
    bar = progress(total=total, desc=progress_desc)
    try:
        for p_i, prob in enumerate(problems):
            for run in range(runs):
                for name, checker in checkers.items():
                    for planner in planners:
                        restart_ompl_stream(seed, run)
                        r = plan(robot, checker, prob.start, prob.goal, planner=planner, time_limit=time_limit,
                                 seed=seed)
                        rec = {"problem": first_problem + p_i, "run": run, "representation": name, "planner": planner,
                               "solved": r.solved, "exact": r.exact, "status": r.status,
                               "plan_seconds": r.plan_seconds, "simplify_seconds": r.simplify_seconds,
                               "seconds": r.seconds, "validity_checks": r.validity_checks,
                               "motion_checks": r.motion_checks, "path_length": r.path_length if r.exact else None,
                               "waypoints": len(r.states), "valid_against_raw": None, "raw_checked_states": 0,
                               "raw_first_invalid": None, "valid_against_truth": None, "states": r.states}
                        if r.exact and r.states:
                            pc = check_path(robot, raw, r.states, step=VALIDATION_STEP, distances=False)
                            rec["valid_against_raw"] = pc.valid
                            rec["raw_checked_states"] = pc.checked
                            rec["raw_first_invalid"] = pc.first_invalid
                            if truth is not None:
                                tc = check_path(robot, truth, r.states, step=VALIDATION_STEP, distances=False)
                                rec["valid_against_truth"] = tc.valid
                        records.append(rec)
                        bar.update(1)
            if say is not None:
                mine = [r for r in records if r["problem"] == p_i]
                say(f"problem {p_i + 1}/{len(problems)}: {sum(r['exact'] for r in mine)} of {len(mine)} runs solved "
                    f"({runs} runs x {len(checkers)} representations x {len(planners)} planners)")
    finally:
        bar.close()
    return records


# ---- statistics ------------------------------------------------------------------------------

def _stats(values: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if len(v) == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


def _rate(values: Sequence[Any]) -> float | None:
    v = [bool(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not a or not math.isfinite(a) or not math.isfinite(b):
        return None
    return float(b) / float(a)


def planning_summary(records: Sequence[dict]) -> dict[str, Any]:
    """Aggregate run records (of one representation, maybe one planner)."""
    exact = [r for r in records if r["exact"]]
    return {
        "planning_seconds": _stats([r["plan_seconds"] for r in records]),
        "total_seconds": _stats([r["seconds"] for r in records]),
        "simplify_seconds": _stats([r["simplify_seconds"] for r in records]),
        "success_rate": float(len(exact) / len(records)) if records else None,
        "valid_against_raw": _rate([r["valid_against_raw"] for r in exact]),
        "valid_against_truth": _rate([r["valid_against_truth"] for r in exact]),
        "path_length": {"median": _stats([r["path_length"] for r in exact])["median"]},
        "validity_checks": _stats([r["validity_checks"] for r in records]),
        "runs": len(records),
        "solved_runs": len(exact),
        "approximate_runs": sum(1 for r in records if r["solved"] and not r["exact"]),
    }


def reduction_table(scene: BenchScene) -> dict[str, Any]:
    """The seed paper's data-reduction table for one scene."""
    m = scene.model
    s = m.stats
    points = int(scene.scan.input_points)
    raw_tris = int(len(scene.faces))
    model_tris = int(s["model_triangles"])
    params = int(s["parameters"])
    out = {
        "scene": scene.name, "input_points": points, "finite_points": int(len(scene.scan.points)),
        "raw_triangles": raw_tris, "model_primitives": len(m.primitives), "model_parameters": params,
        "model_triangles": model_tris, "unmodeled_points": int(m.unmodeled_points),
        "triangle_reduction": raw_tris / model_tris if model_tris else None,
        "point_to_parameter_reduction": 3 * points / params if params else None,
        "points_per_primitive": points / len(m.primitives) if m.primitives else None,
    }
    if scene.name == "corner":
        out["paper"] = dict(PAPER_CORNER, triangle_reduction=PAPER_CORNER["raw_triangles"]
                            / PAPER_CORNER["model_polygons"])
    return out


def model_safety(model: Any) -> dict[str, Any]:
    """What the build did for safety: residual obstacles, isolated outliers, support ratios,
    boxes from faces (the model's ``stats``)."""
    st = model.stats
    cov = st.get("coverage") or {}
    sup = st.get("support") or {}
    return {"fits": sum(p.source == "fit" for p in model.primitives),
            "residual_obstacles": sum(p.source == "residual" for p in model.primitives),
            "residual_points": cov.get("residual_points"), "isolated_outliers": cov.get("isolated_outliers"),
            "max_support_ratio": sup.get("max_ratio"), "support_changes": sup.get("changed") or {},
            "boxes_from_faces": len(st.get("boxes") or {})}


def machine_info() -> dict[str, Any]:
    """The machine the numbers come from."""
    import fcl
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    from importlib.metadata import PackageNotFoundError, version

    def ver(dist: str) -> str | None:
        try:
            return version(dist)
        except PackageNotFoundError:
            return None

    return {"cpu": cpu, "nproc": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__,
            "python-fcl": ver("python-fcl") or getattr(fcl, "__version__", None), "ompl": ver("ompl"),
            "numba": numba.__version__,
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


# ---- the benchmark ---------------------------------------------------------------------------

@dataclass
class BenchResult:
    """Everything one benchmark measured (``results`` is the results.json document)."""

    config: BenchConfig
    scene: BenchScene
    robot: Any
    checkers: dict[str, Any]
    queries: dict[str, np.ndarray]
    timings: dict[str, dict[str, QueryTiming]]
    problems: list[Problem]
    records: list[dict]
    results: dict[str, Any]
    seconds: float


def run_benchmark(config: BenchConfig, planning_runner: Any = None) -> BenchResult:
    """Measure one scene and robot (module doc); nothing is written.

    ``planning_runner``, when given, replaces :func:`run_planning` (same positional
    arguments and records; the serial runner also takes ``say`` for progress lines):
    :mod:`planning.bench_batch` plans the problems on a Dask cluster with it.
    """
    from worldmodel.progress import progress, status

    from .planner import seed_ompl

    config.check()
    t_start = time.perf_counter()
    load0 = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    stages = progress(total=5, desc=f"bench {config.scene}")
    stage_seconds: dict[str, float] = {}
    clock = [time.perf_counter()]

    def say(message: str) -> None:
        status(f"bench {config.scene} [{time.perf_counter() - t_start:6.1f} s] {message}")

    def done(name: str) -> None:
        now = time.perf_counter()
        stage_seconds[name] = now - clock[0]
        clock[0] = now
        stages.update(1)

    say(f"robot {config.robot}: {config.problems} problems x {config.runs} runs, {config.time_limit:g} s limit, "
        f"{config.queries} queries per set, {config.motions} motions")
    try:
        scene = load_bench_scene(config.scene, config.seed, config.rays)
        done("scene")
        say(f"scene: {len(scene.scan.points)} points, {len(scene.faces)} raw triangles, "
            f"{len(scene.model.primitives)} primitives ({stage_seconds['scene']:.1f} s)")
        robot = bench_robot(config.robot, scene, config.base)
        checkers = build_representations(scene, config.margin_k, config.octree_resolution, config.seed)
        for name, c in checkers.items():
            say(f"representation {name}: built in {c.build_seconds:.2f} s")
        screen = ScreenedMesh(checkers[BASELINE], scene.vertices, scene.faces, robot)
        truth = TruthScene(scene.sim) if scene.sim is not None else None
        done("representations")
        queries = sample_query_sets(robot, checkers["model_fast"], config.queries, config.seed)
        keys = {name: digest(qs) for name, qs in queries.items()}
        timings = {}
        for set_name, qs in queries.items():
            timings[set_name] = time_collision_queries(checkers, robot, qs)
            say(f"collision timing, {set_name} set: {len(qs)} configurations x {len(checkers)} representations")
        for set_name, per in timings.items():
            got = {t.digest for t in per.values()}
            if got != {keys[set_name]}:
                raise AssertionError(f"query set {set_name!r} differs between representations: {got}")
        all_qs = np.vstack([queries["near"], queries["free"]])
        batch = time_batch_queries(checkers, robot, all_qs)
        say("batched collision timing done")
        pick = np.random.default_rng([config.seed, 3]).permutation(len(all_qs))[:VALIDITY_QUERIES]
        validity_us = time_validity_queries(checkers, robot, all_qs[pick])
        profile = {"kinematics_us": profile_kinematics(robot, all_qs[pick])}
        motion_us = time_motion_checks(checkers, robot, sample_motions(robot, queries["free"], n=config.motions,
                                                                          seed=config.seed))
        overhead = timer_overhead_us()
        done("collision_timing")
        say(f"validity and motion-check timing done ({stage_seconds['collision_timing']:.1f} s of timing)")
        problems = make_problems(checkers, robot, config.problems, config.seed, config.clearance, truth=truth)
        done("problems")
        say(f"{len(problems)} problems chosen ({stage_seconds['problems']:.1f} s)")
        seeded = seed_ompl(config.seed)
        if planning_runner is None:
            records = run_planning(checkers, robot, problems, config.planners, config.runs, config.time_limit,
                                   config.seed, screen, truth, say=say)
        else:
            records = planning_runner(checkers, robot, problems, config.planners, config.runs,
                                      config.time_limit, config.seed, screen, truth)
        done("planning")
    finally:
        stages.close()
    seconds = time.perf_counter() - t_start
    profile["raw_validation_screen"] = {"cell": getattr(screen, "cell", None), "screened_states": screen.screened,
                                        "fcl_states": screen.passed}
    profile["stage_seconds"] = stage_seconds
    results = _results_document(config, scene, robot, checkers, queries, timings, batch, validity_us, motion_us,
                                profile, overhead, problems, records, seeded, seconds, load0)
    return BenchResult(config, scene, robot, checkers, queries, timings, problems, records, results, seconds)


def _results_document(config, scene, robot, checkers, queries, timings, batch, validity_us, motion_us, profile,
                      overhead, problems, records, seeded, seconds, load0) -> dict[str, Any]:
    base_hits = {s: timings[s][BASELINE].hits for s in queries}
    reps = []
    for name, c in checkers.items():
        size = c.size_stats()
        near, free = timings["near"][name], timings["free"][name]
        both = np.concatenate([near.us, free.us])
        hits = np.concatenate([near.hits, free.hits])
        base = np.concatenate([base_hits["near"], base_hits["free"]])
        mine = [r for r in records if r["representation"] == name]
        summary = planning_summary(mine)
        rep = {
            "name": name,
            "triangles": int(size["triangles"]),
            "primitives": int(size["primitives"]),
            "build_seconds": float(size["build_seconds"]),
            "collision_check_us": _stats(both),
            "planning_seconds": summary["planning_seconds"],
            "success_rate": summary["success_rate"],
            "valid_against_raw": summary["valid_against_raw"],
            "path_length": summary["path_length"],
            "valid_against_truth": summary["valid_against_truth"],
            # further fields
            "checker": "fcl" if name in ("model", "raw_mesh", "octree") else "fast",
            "objects": int(size["objects"]),
            "memory_bytes": int(size["memory_bytes"]),
            "input_seconds": scene.fit_seconds if name.startswith("model") else
            (scene.mesh_seconds if name == "raw_mesh" else 0.0),
            "collision_check_us_near": _stats(near.us),
            "collision_check_us_free": _stats(free.us),
            "validity_query_us": _stats(validity_us[name]),
            "batch_check_us": batch[name][0],
            "motion_check_us": motion_us[name],
            "batch_agrees_with_loop": bool(np.array_equal(batch[name][1], hits)),
            "collision_fraction": {"near": float(near.hits.mean()) if len(near.hits) else None,
                                   "free": float(free.hits.mean()) if len(free.hits) else None},
            "agreement_with_raw": {
                "same": float(np.mean(hits == base)) if len(hits) else None,
                "collides_only_here": float(np.mean(hits & ~base)) if len(hits) else None,
                "collides_only_in_raw": float(np.mean(~hits & base)) if len(hits) else None,
            },
            "query_digests": {s: timings[s][name].digest for s in queries},
            "total_seconds": summary["total_seconds"],
            "simplify_seconds": summary["simplify_seconds"],
            "validity_checks": summary["validity_checks"],
            "solved_runs": summary["solved_runs"],
            "approximate_runs": summary["approximate_runs"],
            "planners": {p: planning_summary([r for r in mine if r["planner"] == p]) for p in config.planners},
            "stats": {k: v for k, v in size.items()
                      if k not in ("name", "primitives", "triangles", "objects", "memory_bytes", "build_seconds")},
        }
        reps.append(rep)
    by = {r["name"]: r for r in reps}
    comparisons = {}
    for name in ("model", "model_fast", "model_margin", "model_bare", "octree"):
        a, b = by[name], by[BASELINE]
        comparisons[f"{name}_vs_{BASELINE}"] = {
            "collision_check_speedup": _ratio(a["collision_check_us"]["median"], b["collision_check_us"]["median"]),
            "validity_query_speedup": _ratio(a["validity_query_us"]["median"], b["validity_query_us"]["median"]),
            "batch_check_speedup": _ratio(a["batch_check_us"], b["batch_check_us"]),
            "motion_check_speedup": _ratio(a["motion_check_us"]["median"], b["motion_check_us"]["median"]),
            "planning_speedup": _ratio(a["planning_seconds"]["median"], b["planning_seconds"]["median"]),
            "planning_with_simplification_speedup": _ratio(a["total_seconds"]["median"], b["total_seconds"]["median"]),
            "success_rate_difference": (None if a["success_rate"] is None or b["success_rate"] is None
                                        else a["success_rate"] - b["success_rate"]),
        }
    machine = machine_info()
    machine["load_average_start"] = load0
    run_records = [{k: v for k, v in r.items() if k != "states"} for r in records]
    return {
        "format": "worldmodel-bench", "version": 1,
        "machine": machine,
        "problems": len(problems),
        "runs": int(config.runs),
        "representations": reps,
        "scene": scene.name,
        "robot": robot.name,
        "robot_dof": int(robot.dof),
        "robot_bounds": {"lower": np.asarray(robot.lower).tolist(), "upper": np.asarray(robot.upper).tolist()},
        "planners": list(config.planners),
        "time_limit": float(config.time_limit),
        "seed": int(config.seed),
        "ompl_seeded": bool(seeded),
        "margin_k": float(config.margin_k),
        "clearance": float(config.clearance),
        "model_source": scene.model_source,
        "model_note": scene.model_note,
        "fit_seconds": scene.fit_seconds,
        "mesh_seconds": scene.mesh_seconds,
        "data_reduction": reduction_table(scene),
        "model_safety": model_safety(scene.model),
        "queries": {s: int(len(q)) for s, q in queries.items()},
        "query_digests": {s: digest(q) for s, q in queries.items()},
        "near_band": NEAR_BAND,
        "timing_passes": TIMING_PASSES,
        "timer_overhead_us": overhead,
        "profile": profile,
        "validation_step": VALIDATION_STEP,
        "problem_list": [p.to_dict() for p in problems],
        "hard_problems": int(sum(p.straight_collides for p in problems)),
        "comparisons": comparisons,
        "run_records": run_records,
        "seconds": seconds,
    }


# ---- outputs ----------------------------------------------------------------------------------

CSV_COLUMNS = ("scene", "robot", "representation", "planner", "checker", "primitives", "triangles", "memory_bytes",
               "build_seconds", "collision_check_us_median", "collision_check_us_p90", "collision_check_us_near_median",
               "collision_check_us_free_median", "validity_query_us_median", "runs", "success_rate",
               "planning_seconds_median", "planning_seconds_p90", "total_seconds_median", "path_length_median",
               "validity_checks_median", "valid_against_raw", "valid_against_truth")


def csv_text(results: dict[str, Any]) -> str:
    """results.csv: one row per representation x planner."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for rep in results["representations"]:
        for planner, s in rep["planners"].items():
            w.writerow([results["scene"], results["robot"], rep["name"], planner, rep["checker"], rep["primitives"],
                        rep["triangles"], rep["memory_bytes"], _num(rep["build_seconds"]),
                        _num(rep["collision_check_us"]["median"]), _num(rep["collision_check_us"]["p90"]),
                        _num(rep["collision_check_us_near"]["median"]), _num(rep["collision_check_us_free"]["median"]),
                        _num(rep["validity_query_us"]["median"]), s["runs"], _num(s["success_rate"]),
                        _num(s["planning_seconds"]["median"]), _num(s["planning_seconds"]["p90"]),
                        _num(s["total_seconds"]["median"]), _num(s["path_length"]["median"]),
                        _num(s["validity_checks"]["median"]), _num(s["valid_against_raw"]),
                        _num(s["valid_against_truth"])])
    return buf.getvalue()


def _num(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def ompl_logs(result: BenchResult) -> dict[str, tuple[str, list]]:
    """Per representation: (experiment name, list of :class:`~planning.omplog.PlannerRuns`)."""
    from .omplog import PlannerRuns
    from .planner import default_resolution

    res = result.results
    reps = {r["name"]: r for r in res["representations"]}
    out = {}
    motion_res = default_resolution(result.robot)
    for name in result.checkers:
        rep = reps[name]
        planners = []
        for planner in result.config.planners:
            runs = []
            for r in result.records:
                if r["representation"] != name or r["planner"] != planner:
                    continue
                runs.append({
                    "time": r["plan_seconds"], "solved": r["solved"],
                    "approximate solution": r["solved"] and not r["exact"],
                    "solution length": r["path_length"], "validity checks": r["validity_checks"],
                    "collision check us": rep["collision_check_us"]["median"],
                    "valid against raw": r["valid_against_raw"], "status": status_index(r["status"]),
                    "simplification time": r["simplify_seconds"], "motion checks": r["motion_checks"],
                    "problem": r["problem"],
                })
            settings = {"representation": ("VARCHAR(128)", name), "motion resolution m": ("REAL", motion_res),
                        "checker": ("VARCHAR(128)", rep["checker"])}
            planners.append(PlannerRuns(f"geometric_{planner}", settings, runs))
        out[name] = (f"{res['scene']}_{res['robot'].replace(':', '_')}_{name}", planners)
    return out


def summary_markdown(results: dict[str, Any]) -> str:
    """The two tables (representations; data reduction) as Markdown."""
    m = results["machine"]
    lines = [f"Scene `{results['scene']}`, robot `{results['robot']}`, planners {', '.join(results['planners'])}, "
             f"{results['problems']} problems x {results['runs']} runs, {results['time_limit']:g} s limit, "
             f"seed {results['seed']}; model from {results['model_source'].replace('_', ' ')} segmentation"
             if results["model_source"] == "automatic" else
             f"Scene `{results['scene']}`, robot `{results['robot']}`, planners {', '.join(results['planners'])}, "
             f"{results['problems']} problems x {results['runs']} runs, {results['time_limit']:g} s limit, "
             f"seed {results['seed']}; model fitted to the ground-truth labels ({results['model_note']})",
             f"Machine: {m['cpu']}, {m['nproc']} cores, load average at start "
             f"{', '.join(f'{x:.1f}' for x in (m.get('load_average_start') or []))}.", "",
             "| representation | checker | primitives | triangles | memory | check us (median / p90) | near / free us "
             "| batch us | validity query us | motion check us | plan ms (median / p90) | plan + simplify ms "
             "| success | valid vs raw | valid vs truth "
             "| path length |",
             "| --- | --- " + "| ---: " * 14 + "|"]
    for r in results["representations"]:
        lines.append(
            f"| {r['name']} | {r['checker']} | {r['primitives']} | {r['triangles']} | {_mem(r['memory_bytes'])} "
            f"| {_f(r['collision_check_us']['median'])} / {_f(r['collision_check_us']['p90'])} "
            f"| {_f(r['collision_check_us_near']['median'])} / {_f(r['collision_check_us_free']['median'])} "
            f"| {_f(r['batch_check_us'])} | {_f(r['validity_query_us']['median'])} "
            f"| {_f(r['motion_check_us']['median'], 1)} "
            f"| {_ms(r['planning_seconds']['median'])} / {_ms(r['planning_seconds']['p90'])} "
            f"| {_ms(r['total_seconds']['median'])} "
            f"| {_f(r['success_rate'], 2)} | {_f(r['valid_against_raw'], 2)} | {_f(r['valid_against_truth'], 2)} "
            f"| {_f(r['path_length']['median'], 3)} |")
    d = results["data_reduction"]
    lines += ["", "| input points | raw triangles | model primitives | model parameters | model triangles "
                  "| triangle reduction | point-to-parameter reduction |",
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
              f"| {d['input_points']} | {d['raw_triangles']} | {d['model_primitives']} | {d['model_parameters']} "
              f"| {d['model_triangles']} | {_f(d['triangle_reduction'], 0)}:1 "
              f"| {_f(d['point_to_parameter_reduction'], 0)}:1 |"]
    c = results["comparisons"]
    lines += ["", "Against the raw mesh: " + "; ".join(
        f"{k.split('_vs_')[0]} checks {_f(v['collision_check_speedup'], 1)}x, batched checks "
        f"{_f(v['batch_check_speedup'], 1)}x, validity queries {_f(v['validity_query_speedup'], 1)}x, motion checks "
        f"{_f(v['motion_check_speedup'], 1)}x, planning {_f(v['planning_speedup'], 1)}x (with simplification "
        f"{_f(v['planning_with_simplification_speedup'], 1)}x) faster"
        for k, v in c.items()) + "."]
    return "\n".join(lines) + "\n"


def _f(v: Any, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}"


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1000:.1f}"


def _mem(n: int) -> str:
    for unit, size in (("MB", 1 << 20), ("kB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} B"


def write_outputs(result: BenchResult, output: str | os.PathLike) -> list[Path]:
    """Write results.json, results.csv, the OMPL logs, summary.md and the plots, all at
    once: they are staged beside ``output`` and moved in together (an interrupted run leaves
    ``output`` as it was)."""
    from worldmodel.atomic import staged_directory

    final = Path(output)
    if final.exists() and not final.is_dir():
        raise InputError(f"output {str(final)!r} exists and is not a directory", final)
    with staged_directory(final) as stage:
        names = [p.name for p in _write_all(result, stage)]
    return [final / n for n in names]


def _write_all(result: BenchResult, out: Path) -> list[Path]:
    from worldmodel.atomic import write_text

    from .benchplots import write_plots
    from .omplog import write_log

    res = result.results
    written = []
    for name, (experiment, planners) in ompl_logs(result).items():
        p = out / f"{name}.log"
        setup = (f"worldmodel bench: scene {res['scene']} ({res['model_source']} model), robot {res['robot']}, "
                 f"representation {name}, margin k {res['margin_k']}, clearance {res['clearance']} m")
        write_log(p, experiment, planners, time_limit=result.config.time_limit, seed=result.config.seed,
                  total_seconds=result.seconds, setup=setup)
        written.append(p)
    written += write_plots(res, out)
    write_text(out / "results.csv", csv_text(res))
    write_text(out / "summary.md", summary_markdown(res))
    write_text(out / "results.json", json.dumps(res, indent=1, default=_json_default) + "\n")
    written += [out / "results.csv", out / "summary.md", out / "results.json"]
    return written


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def print_summary(results: dict[str, Any], file=None) -> None:
    """The summary and data-reduction tables, plain text."""
    f = file or sys.stdout
    head = (f"{'representation':<14} {'checker':<7} {'prims':>5} {'tris':>7} {'memory':>9} {'check us':>15} "
            f"{'near/free us':>13} {'batch us':>8} {'valid us':>8} {'motion us':>9} {'plan ms med/p90':>17} "
            f"{'+simpl ms':>9} {'succ':>5} {'raw ok':>6} "
            f"{'true ok':>7} {'length':>7}")
    print(f"worldmodel bench: {results['scene']}, robot {results['robot']}, {results['problems']} problems "
          f"({results['hard_problems']} with a blocked straight line) x {results['runs']} runs x "
          f"{', '.join(results['planners'])}, {results['time_limit']:g} s limit; model: {results['model_source']}",
          file=f)
    print(head, file=f)
    for r in results["representations"]:
        cc, pl = r["collision_check_us"], r["planning_seconds"]
        print(f"{r['name']:<14} {r['checker']:<7} {r['primitives']:>5} {r['triangles']:>7} "
              f"{_mem(r['memory_bytes']):>9} "
              f"{_f(cc['median']):>7}/{_f(cc['p90']):<7} "
              f"{_f(r['collision_check_us_near']['median']):>6}/{_f(r['collision_check_us_free']['median']):<6} "
              f"{_f(r['batch_check_us']):>8} {_f(r['validity_query_us']['median'], 1):>8} "
              f"{_f(r['motion_check_us']['median'], 1):>9} "
              f"{_ms(pl['median']):>8}/{_ms(pl['p90']):<8} {_ms(r['total_seconds']['median']):>9} "
              f"{_f(r['success_rate']):>5} "
              f"{_f(r['valid_against_raw']):>6} {_f(r['valid_against_truth']):>7} "
              f"{_f(r['path_length']['median'], 3):>7}", file=f)
    d = results["data_reduction"]
    print(f"data reduction: {d['input_points']} input points, {d['raw_triangles']} raw triangles -> "
          f"{d['model_primitives']} primitives, {d['model_parameters']} parameters, {d['model_triangles']} display "
          f"triangles (triangles {_f(d['triangle_reduction'], 0)}:1, points to parameters "
          f"{_f(d['point_to_parameter_reduction'], 0)}:1)", file=f)
    for k, v in results["comparisons"].items():
        print(f"{k}: collision check {_f(v['collision_check_speedup'], 1)}x, batch "
              f"{_f(v['batch_check_speedup'], 1)}x, motion check {_f(v['motion_check_speedup'], 1)}x, validity query "
              f"{_f(v['validity_query_speedup'], 1)}x, planning {_f(v['planning_speedup'], 1)}x "
              f"(with simplification {_f(v['planning_with_simplification_speedup'], 1)}x)", file=f)


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """A :class:`BenchConfig` from the ``worldmodel bench`` arguments: an option left out
    (None) takes the :data:`DEFAULTS`, or the :data:`QUICK` preset with ``--quick``."""
    planners = [p.strip() for p in str(args.planners).split(",") if p.strip()]
    preset = QUICK if getattr(args, "quick", False) else DEFAULTS

    def pick(name: str) -> Any:
        value = getattr(args, name, None)
        return preset[name] if value is None else value

    return BenchConfig(
        scene=args.scene, robot=args.robot, planners=planners, problems=int(pick("problems")),
        runs=int(pick("runs")), time_limit=float(pick("time")), seed=int(args.seed),
        queries=int(pick("queries")), motions=int(pick("motions")),
        margin_k=float(DEFAULT_MARGIN_K if getattr(args, "margin_k", None) is None else args.margin_k),
        octree_resolution=getattr(args, "octree_resolution", None),
        clearance=float(DEFAULT_CLEARANCE if getattr(args, "clearance", None) is None else args.clearance),
        rays=getattr(args, "rays", None), base=getattr(args, "base", None))


def run_bench(args: argparse.Namespace) -> int:
    """The ``worldmodel bench`` handler: measure, write ``args.output``, print the tables."""
    config = config_from_args(args)
    config.check()
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(f"output {str(out)!r} exists and is not a directory", out)
    result = run_benchmark(config)
    write_outputs(result, out)
    print_summary(result.results)
    print(f"wrote {out}/results.json, results.csv, summary.md, {len(result.checkers)} OMPL logs and plots "
          f"({result.seconds:.0f} s)")
    return 0


def combined_markdown(result_files: Sequence[str | os.PathLike]) -> str:
    """One Markdown table over several ``results.json`` files (the standard set of
    ``make bench``): per scene and robot, the model's fast path and the raw mesh side by side,
    and the data reduction."""
    docs = [json.loads(Path(p).read_text(encoding="utf-8")) for p in result_files]
    lines = ["| scene | robot | model | check us: model_fast / model (FCL) / raw_mesh / octree | check speedup "
             "| plan ms (median): model_fast / model_margin / model / raw_mesh / octree | planning speedup "
             "| plan + simplify ms: model_fast / raw_mesh (speedup) "
             "| success: fast / margin / raw | valid vs raw: fast / margin / raw | valid vs truth: fast / margin / raw "
             "| points / raw triangles -> primitives (triangle reduction) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for d in docs:
        by = {r["name"]: r for r in d["representations"]}
        c = d["comparisons"]["model_fast_vs_raw_mesh"]
        red = d["data_reduction"]

        def us(n: str) -> str:
            return _f(by[n]["collision_check_us"]["median"], 1)

        def plan_s(n: str) -> str:
            return _ms(by[n]["planning_seconds"]["median"])

        lines.append(
            f"| {d['scene']} | {d['robot']} | {d['model_source'].replace('_', ' ')} "
            f"| {us('model_fast')} / {us('model')} / {us('raw_mesh')} / {us('octree')} "
            f"| {_f(c['collision_check_speedup'], 1)}x "
            f"| {plan_s('model_fast')} / {plan_s('model_margin')} / {plan_s('model')} / {plan_s('raw_mesh')} / "
            f"{plan_s('octree')} | {_f(c['planning_speedup'], 1)}x "
            f"| {_ms(by['model_fast']['total_seconds']['median'])} / {_ms(by['raw_mesh']['total_seconds']['median'])} "
            f"({_f(c.get('planning_with_simplification_speedup'), 1)}x) "
            f"| {_f(by['model_fast']['success_rate'])} / {_f(by['model_margin']['success_rate'])} / "
            f"{_f(by['raw_mesh']['success_rate'])} "
            f"| {_f(by['model_fast']['valid_against_raw'])} / {_f(by['model_margin']['valid_against_raw'])} / "
            f"{_f(by['raw_mesh']['valid_against_raw'])} "
            f"| {_f(by['model_fast'].get('valid_against_truth'))} / "
            f"{_f(by['model_margin'].get('valid_against_truth'))} / "
            f"{_f(by['raw_mesh'].get('valid_against_truth'))} "
            f"| {red['input_points']} / {red['raw_triangles']} -> {red['model_primitives']} "
            f"({_f(red['triangle_reduction'], 0)}:1) |")
    lines += ["", "| scene | robot | success: model / bare / raw | valid vs raw: model / bare / raw "
              "| valid vs truth: model / bare / raw | missed (raw collides, model free): model / bare "
              "| over-conservative (model collides, raw free): model / bare | residual obstacles (points) "
              "| check us: model / bare | max support ratio |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for d in docs:
        by = {r["name"]: r for r in d["representations"]}
        if "model_bare" not in by:
            continue
        saf = d.get("model_safety") or {}

        def three(key: str) -> str:
            return " / ".join(_f(by[n].get(key)) for n in ("model_fast", "model_bare", "raw_mesh"))

        def agree(key: str) -> str:
            return " / ".join(f"{100 * (by[n]['agreement_with_raw'][key] or 0):.1f} %" for n in ("model_fast", "model_bare"))

        lines.append(
            f"| {d['scene']} | {d['robot']} | {three('success_rate')} | {three('valid_against_raw')} "
            f"| {three('valid_against_truth')} | {agree('collides_only_in_raw')} | {agree('collides_only_here')} "
            f"| {saf.get('residual_obstacles', '-')} ({saf.get('residual_points', '-')}) "
            f"| {_f(by['model_fast']['collision_check_us']['median'], 1)} / "
            f"{_f(by['model_bare']['collision_check_us']['median'], 1)} | {_f(saf.get('max_support_ratio'))} |")
    if docs:
        m = docs[0]["machine"]
        lines += ["", f"Machine: {m['cpu']}, {m['nproc']} cores, Python {m['python']}, OMPL {m['ompl']}, "
                      f"python-fcl {m['python-fcl']}, numba {m['numba']}."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m planning.bench DIR...``: the combined table of several benchmark outputs
    (printed; also written to a Markdown file with ``-o``)."""
    p = argparse.ArgumentParser(prog="python -m planning.bench", description=main.__doc__)
    p.add_argument("dirs", nargs="+", help="benchmark output folders (each with results.json)")
    p.add_argument("-o", "--output", help="also write the table to this Markdown file")
    a = p.parse_args(argv)
    files = [Path(d) / "results.json" for d in a.dirs]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        print(f"python -m planning.bench: error: no results.json in {', '.join(missing)}", file=sys.stderr)
        return 2
    text = combined_markdown(files)
    print(text, end="")
    if a.output:
        from worldmodel.atomic import write_text

        write_text(a.output, text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
