"""Compile every numba kernel the commands use, once, ahead of their first real use.

The kernels are compiled with ``cache=True`` (planning/kernels.py, worldmodel/convex/), so
a compiled kernel is reused by every later process; but the first call of each in a fresh
checkout compiles it (tens of seconds in all on two shared cores), which a first
``worldmodel demo`` or ``plan`` would otherwise pay silently. :func:`warm_up` runs each
family of kernels on tiny inputs through the same public calls (so with the same argument
types) the commands make, and reports each stage with its time. ``worldmodel warmup`` is
the command (``make install`` runs it after pip).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .robots import Robot


def _model():
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Box, Cone, Cylinder, Ellipsoid, Plane, Sphere

    prims = [
        Plane(id=0, normal=[0, 0, 1], offset=0.0, polygon=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
              rms=0.001, inliers=10),
        Box(id=1, center=[0.5, 0.5, 0.2], size=[0.2, 0.2, 0.4], rms=0.001, inliers=10),
        Sphere(id=2, center=[-0.5, 0.5, 0.3], radius=0.1, rms=0.001, inliers=10),
        Cylinder(id=3, center=[0.5, -0.5, 0.3], axis=[0, 0, 1], radius=0.1, height=0.6, rms=0.001, inliers=10),
        Cone(id=4, apex=[-0.5, -0.5, 0.6], axis=[0, 0, -1], half_angle=0.4, range=[0.1, 0.5], rms=0.001,
             inliers=10),
        Ellipsoid(id=5, center=[0.0, 0.8, 0.3], rotation=np.eye(3), radii=[0.1, 0.05, 0.08], rms=0.001,
                  inliers=10),
    ]
    return WorldModel(primitives=prims)


def _mesh() -> tuple[np.ndarray, np.ndarray]:
    """A small height-field grid mesh (a raw scan's kind of triangles)."""
    n = 12
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    verts = np.column_stack([u.ravel(), v.ravel(), 0.02 * np.sin(3 * u.ravel())])
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            faces += [[a, a + 1, a + n], [a + 1, a + n + 1, a + n]]
    return verts, np.array(faces, dtype=np.int64)


def _convex() -> None:
    from worldmodel.convex import ConvexHierarchy, convex_hull

    pts = np.random.default_rng(0).normal(size=(300, 3))
    for method in ("qhull", "incremental", "gift_wrapping"):
        poly = convex_hull(pts[:60] if method != "qhull" else pts, method=method)
    hier = ConvexHierarchy(convex_hull(pts))
    hier.extreme_vertex(np.array([0.0, 0.0, 1.0]))
    hier.contains(np.array([0.0, 0.0, 0.0]))
    hier.distance(np.array([5.0, 0.0, 0.0]))
    del poly


def _robots(robots: list[Robot]) -> None:
    rng = np.random.default_rng(0)
    for robot in robots:
        qs = robot.random_configurations(rng, 4)
        robot.shape_transforms_batch(qs)
        robot.shape_transforms(qs[0])
        robot.spheres(qs[0])
        robot.spheres_batch(qs)
        robot.capsules(qs[0])
        robot.capsules_batch(qs)
        robot.max_displacement(qs[0], qs[1])
        if len(robot.self_collision_pairs):
            robot.in_self_collision(qs[0])


def _checkers(robots: list[Robot]) -> None:
    from .collision import FastChecker

    model = _model()
    rng = np.random.default_rng(1)
    for margin in (0.0, 3.0):
        for cover in ("spheres", "capsules"):
            checker = FastChecker(model, margin=margin, cover=cover)
            for robot in robots:
                qs = robot.random_configurations(rng, 4)
                valid = checker.validity_checker(robot)
                valid(qs[0])
                checker.validity_checker(robot, 0.02)(qs[0])
                checker.motion_valid(robot, qs[0], qs[1], 0.01)
                checker.collide_batch(robot, qs)
                checker.min_distance_batch(robot, qs)
                checker.collide_prepared(robot, checker.prepare(robot, qs), 0)
                checker.distance(robot, qs[0])


def _whole_motions(robots: list[Robot]) -> None:
    """The compiled checker's kernels over whole paths (shortcutting, certified motions): the
    largest compiled units, so the second process takes them."""
    from .collision import FastChecker

    model = _model()
    rng = np.random.default_rng(3)
    for cover in ("spheres", "capsules"):
        checker = FastChecker(model, cover=cover)
        for robot in robots:
            qs = robot.random_configurations(rng, 3)
            checker.certified_motion_valid(robot, qs[0], qs[1], 0.01)
            checker.shortcut(robot, qs, 0.01, attempts=2)


def _scenes(robots: list[Robot]) -> None:
    from .collision import RawScanChecker, model_scene, octree_scene, raw_mesh_scene
    from .validate import check_path

    v, f = _mesh()
    scenes = [model_scene(_model()), raw_mesh_scene(v, f), octree_scene(v, 0.05)]
    raw = RawScanChecker(v, f)
    rng = np.random.default_rng(2)
    for robot in robots:
        qs = robot.random_configurations(rng, 3)
        for scene in scenes:
            scene.validity_checker(robot)(qs[0])
            scene.motion_valid(robot, qs[0], qs[1], 0.05)
            scene.collide_batch(robot, qs)
        check_path(robot, raw, qs.tolist(), step=0.05)


def _plan(robots: list[Robot]) -> None:
    from .collision import FastChecker
    from .planner import plan

    checker = FastChecker(_model())
    sphere = robots[0]
    plan(sphere, checker, [-0.8, -0.8, 0.5], [0.8, 0.8, 0.5], time_limit=0.5, seed=0)
    # the compiled RRT-Connect (planning.rrtc)
    plan(sphere, checker, [-0.8, -0.8, 0.5], [0.8, 0.8, 0.5], time_limit=0.5, seed=0, engine="compiled")


def _stages(robots: list[Robot]) -> list[tuple[str, Callable[[], None]]]:
    from .robots import make_robot

    def make_robots() -> None:
        robots.extend([make_robot("sphere:0.05").with_bounds([-1, -1, 0], [1, 1, 1]),
                       make_robot("box:0.1,0.05,0.02").with_bounds([-1, -1, 0], [1, 1, 1]),
                       make_robot("panda")])
        _robots(robots)

    return [
        ("convex hulls and the Dobkin-Kirkpatrick hierarchy", _convex),
        ("robots: sphere, rigid box and the Panda arm", make_robots),
        ("the compiled closed-form checker", lambda: _checkers(robots)),
        ("FCL scenes and the raw-scan grid", lambda: _scenes(robots)),
        ("the compiled checker's shortcutting and certified motions", lambda: _whole_motions(robots)),
        ("OMPL planning", lambda: _plan(robots)),
    ]


#: Stages a second process compiles beside the others, in this order (numba compiles in one
#: thread, so two processes on two cores take about half the time): the convex kernels, the
#: compiled checker's whole-path kernels and then planning, which needs them (by then the
#: first process has compiled the checker's state and motion kernels). Cold, on 2 idle cores:
#: 71 s; 79 s with the FCL scenes here too, 120 s with planning and the whole-path kernels
#: in the first process. Those stages need the robots, so that process builds them too,
#: unreported (their kinematics kernels are then compiled by both at once: numba writes its
#: cache files by atomic rename).
SIDE_STAGES = (0, 4, 5)
ROBOTS_STAGE = 1


def _run(indices: Sequence[int], say: Callable[[str], None]) -> None:
    robots: list[Robot] = []
    stages = _stages(robots)
    if ROBOTS_STAGE not in indices and any(k > ROBOTS_STAGE for k in indices):
        stages[ROBOTS_STAGE][1]()
    for k in indices:
        name, fn = stages[k]
        t0 = time.perf_counter()
        fn()
        say(f"warm-up {k + 1}/{len(stages)}: {name} ({time.perf_counter() - t0:.1f} s)")


def warm_up(say: Callable[[str], None] = print, parallel: bool | None = None) -> float:
    """Compile (or load from numba's cache) every kernel the commands use; one line per
    stage through ``say``. Returns the seconds it took.

    Parameters
    ----------
    say : callable
        Receives each line (a stage's name and seconds, then the total).
    parallel : bool, optional
        Run some stages in a second Python process at the same time (default: when the
        machine has more than one core).

    Examples
    --------
    >>> lines = []
    >>> seconds = warm_up(say=lines.append)  # from numba's cache once `make install` has run
    >>> lines[-1].startswith("warm-up done")
    True
    """
    t_all = time.perf_counter()
    if parallel is None:
        parallel = (os.cpu_count() or 1) > 1
    if not parallel:
        _run(range(len(_stages([]))), say)
    else:
        with subprocess.Popen([sys.executable, "-m", "planning.warmup", *map(str, SIDE_STAGES)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as side:
            err: list[str] = []
            readers = [threading.Thread(target=lambda: [say(line.rstrip("\n")) for line in side.stdout]),
                       threading.Thread(target=lambda: err.extend(side.stderr))]
            for r in readers:
                r.start()
            try:
                _run([k for k in range(len(_stages([]))) if k not in SIDE_STAGES], say)
            except BaseException:
                side.kill()
                raise
            finally:
                for r in readers:
                    r.join()
            if side.wait() != 0:
                last = err[-1].strip() if err else f"exit code {side.returncode}"
                raise RuntimeError(f"warm-up's second process failed: {last}")
    total = time.perf_counter() - t_all
    say(f"warm-up done in {total:.1f} s: later runs load the compiled kernels from numba's cache")
    return total


if __name__ == "__main__":  # pragma: no cover - the second process of warm_up(parallel=True)
    _run([int(a) for a in sys.argv[1:]], lambda line: print(line, flush=True))
