"""One benchmark run (``worldmodel bench``): planning time and collision cost on the fitted
model vs the raw scan.

One scene (a fixture name or a scan file), one robot, six representations of the same
world, measured side by side in one process:

``model``
    The default (conservative) model as FCL geometry (:func:`planning.collision.model_scene`):
    every fitted primitive inflated by its certified margin, and the residual obstacles.
``model_fast``
    The same model through the compiled closed-form checker (:class:`planning.collision.FastChecker`).
``model_margin``
    The fitted primitives inflated by ``k x rms`` instead (``--margin-k``), residual
    obstacles included, compiled checker.
``model_bare``
    The bare fitted surfaces: no margins, no residual obstacles, compiled checker.
``raw_mesh``
    The raw triangulated scan as one FCL BVH (:func:`planning.collision.raw_mesh_scene`).
``octree``
    An occupancy octree of the scan points (:func:`planning.collision.octree_scene`) at a voxel
    size derived from the point spacing.

Measured for each: size (primitives, triangles, memory, build time); the collision cost of
one query, in a tight loop over the SAME configurations for every representation (the
robot's kinematics computed beforehand with ``prepare``, so only the collision query is
timed), near surfaces and in free space; the full validity query as the planner calls it
(kinematics, bounds, self-collision and the collision query); and planning with OMPL on
seeded problems that are free in every representation: time, success, path length,
validity checks, and ``valid_against_raw`` (the fraction of solved paths that stay
collision-free when re-checked at 1 mm steps against the raw triangulated scan).
:func:`run_planning` plans the problems; :func:`run_benchmark` measures it all.

Outputs (:func:`planning.bench.report.write_outputs`): ``results.json`` (format "worldmodel-bench", version 1,
interfaces.md), ``results.csv`` (one row per representation x planner), one OMPL benchmark
log per representation (``<repr>.log``, read by OMPL's ``ompl_benchmark_statistics.py``),
``summary.md`` (the tables as Markdown) and PNG plots (:mod:`planning.bench.plots`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from planning.collision.screened import ScreenedMesh, TruthScene
from planning.defaults import DEFAULT_ENGINE
from planning.validate import VALIDATION_STEP

from .config import BASELINE, VALIDITY_QUERIES, BenchConfig, Checker
from .problems import Problem, make_problems
from .results import results_document
from .scenes import BenchScene, bench_robot, build_representations, load_bench_scene
from .timing import (
    QueryTiming,
    digest,
    profile_kinematics,
    sample_motions,
    sample_query_sets,
    time_batch_queries,
    time_collision_queries,
    time_motion_checks,
    time_validity_queries,
    timer_overhead_us,
)

if TYPE_CHECKING:
    from planning.robots import Robot

#: A replacement of :func:`run_planning` for :func:`run_benchmark` (same positional
#: arguments, same records): ``checkers, robot, problems, planners, runs, time_limit, seed,
#: raw, truth``.
PlanningRunner = Callable[..., list[dict]]


def run_planning(checkers: dict[str, Checker], robot: Robot, problems: Sequence[Problem], planners: Sequence[str],
                 runs: int, time_limit: float, seed: int, raw: ScreenedMesh | Checker, truth: TruthScene | None = None,
                 progress_desc: str = "plan", say: Callable[[str], None] | None = None,
                 first_problem: int = 0, engine: str = DEFAULT_ENGINE) -> list[dict]:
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
    from planning.collision import FastChecker
    from planning.planner import plan, restart_ompl_stream
    from planning.validate import check_path
    from worldmodel.progress import progress

    records = []
    total = len(problems) * runs * len(checkers) * len(planners)
    bar = progress(total=total, desc=progress_desc)
    try:
        for p_i, prob in enumerate(problems):
            for run in range(runs):
                for name, checker in checkers.items():
                    for planner in planners:
                        restart_ompl_stream(seed, run)
                        eng = engine if isinstance(checker, FastChecker) else DEFAULT_ENGINE
                        r = plan(robot, checker, prob.start, prob.goal, planner=planner, time_limit=time_limit,
                                 seed=seed, engine=eng)
                        rec = {"problem": first_problem + p_i, "run": run, "representation": name, "planner": planner,
                               "engine": eng,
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



@dataclass
class BenchResult:
    """Everything one benchmark measured (``results`` is the results.json document)."""

    config: BenchConfig
    scene: BenchScene
    robot: Robot
    checkers: dict[str, Checker]
    queries: dict[str, np.ndarray]
    timings: dict[str, dict[str, QueryTiming]]
    problems: list[Problem]
    records: list[dict]
    results: dict[str, Any]
    seconds: float


def run_benchmark(config: BenchConfig, planning_runner: PlanningRunner | None = None) -> BenchResult:
    """Measure one scene and robot (module doc); nothing is written.

    ``planning_runner``, when given, replaces :func:`run_planning` (same positional
    arguments and records; the serial runner also takes ``say`` for progress lines):
    :mod:`planning.bench.batch` plans the problems on a Dask cluster with it.
    """
    from planning.planner import seed_ompl
    from worldmodel.progress import progress, status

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
        scene = load_bench_scene(config.scene, config.seed, config.rays, config.model_source, config.units)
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
                raise RuntimeError(f"query set {set_name!r} differs between representations: {got}")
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
                                   config.seed, screen, truth, say=say, engine=config.engine)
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
    results = results_document(config, scene, robot, checkers, queries, timings, batch, validity_us, motion_us,
                                profile, overhead, problems, records, seeded, seconds, load0)
    return BenchResult(config, scene, robot, checkers, queries, timings, problems, records, results, seconds)
