"""The sub-commands of the planning layer: ``plan``, ``bench``, ``preview``, ``warmup`` and ``demo``.

:func:`register` adds them to the ``worldmodel`` entry point's parser (the one hook
:mod:`worldmodel.cli` has into this package). Only the command modules read parsed
arguments: this one, :mod:`planning.bench.command` and :mod:`planning.preview.command`.
Handlers import what they run when they run, so building the parser stays cheap.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.cliargs import SCAN_FORMATS, add_units, floats
from worldmodel.commands import add_cluster_arguments
from worldmodel.errors import InputError

from .defaults import DEFAULT_ENGINE, DEFAULT_OCTREE_RESOLUTION, DEFAULT_PLANNER, DEFAULT_TIME_LIMIT, ENGINES
from .workspace import workspace_bounds

ROBOTS = ("sphere:R (a ball of radius R m in R^3, q = x,y,z) | box:X,Y,Z (a box of full edges X,Y,Z m "
          "in SE(3), q = x,y,z,qw,qx,qy,qz) | mesh:PATH (a rigid body from a mesh file, in SE(3)) | "
          "urdf:PATH (an arm, one value per joint) | panda or panda:OPENING (the bundled Franka Panda, "
          "7 joints, fingers OPENING m each, 0.04 if omitted)")
#: Exit code of a plan that finds no path (interfaces.md).
NO_PATH_EXIT = 3

# ---- plan -------------------------------------------------------------------------------

def no_path_reason(result: Any, robot: Any, start: np.ndarray, goal: np.ndarray, against: str,
                   margin: float | None, clearance: float, time_limit: float) -> str:
    """One line saying why ``result`` (a :class:`~planning.planner.PlanResult` without an
    exact path) has none: the start or goal in collision (with the obstacles or the robot
    itself), or the time limit. ``margin``: None for the primitives' certified margins, else
    the ``--margin`` K (x rms)."""
    from planning.collision import has_self_collision

    status = result.status.lower()
    for what, q in (("start", start), ("goal", goal)):
        if status.startswith(f"invalid {what}"):
            if has_self_collision(robot) and robot.in_self_collision(q):
                return f"the {what} configuration is in self-collision"
            where = "the model" if against == "model" else ("the raw scan" if against == "raw" else "the octree")
            if against == "model" and margin is None:
                where += " inflated by its certified margins"
            elif against == "model" and margin > 0:
                where += f" inflated by {margin:g} x rms (--margin)"
            close = f" or closer than --clearance {clearance:g} m to it" if clearance > 0 else ""
            return f"the {what} configuration is in collision with {where}{close}"
    if result.solved:
        gap = float(np.linalg.norm(np.asarray(result.states[-1], dtype=np.float64) - goal))
        return (f"no exact path within the time limit of {time_limit:g} s (--time): the best path found ends "
                f"{gap:.3g} from the goal in configuration space")
    return f"no path found within the time limit of {time_limit:g} s ({result.status}; try a longer --time)"



def _checker(kind: str, model: Any, margin: float | None, checker: str, scan: Any, resolution: float):
    # the model's pieces and the scan's triangles come from the on-disk cache
    # (worldmodel.cache) when this model or scan was seen before: the same arrays, bit for bit
    from planning.collision import model_scene, octree_scene, raw_mesh_scene

    if kind == "model":
        if checker == "fast":
            from planning.collision import FastChecker

            return FastChecker(model, margin=margin, cache=True)
        return model_scene(model, margin=margin, cache=True)
    if scan is None:
        raise InputError(f"--against {kind} needs --scan (the scan the model came from)")
    if kind == "raw":
        from planning.collision import RawScanChecker

        raw = RawScanChecker.from_scan(scan)
        return raw_mesh_scene(raw.vertices, raw.faces)
    return octree_scene(scan.points, resolution)



@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the block.

    A plan is a short process whose work is mostly importing and initialising numba (about a
    million long-lived objects): the collector's full passes over them cost about a tenth of
    a warm plan's CPU time and free nothing (peak memory is the same without them; reference
    counting still frees everything that is not in a cycle). On the way out the block's
    objects move to the oldest generation unexamined (``gc.freeze`` then ``unfreeze``):
    otherwise the first allocation after re-enabling starts a young-generation pass over all
    of them (0.05-0.1 s, as the process is about to end); a later full collection still
    frees any cycle among them."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.freeze()
            gc.unfreeze()
            gc.enable()


def _cmd_plan(args: argparse.Namespace) -> int:
    """Plan a motion around a world model and write the path JSON (interfaces.md)."""
    from worldmodel import quickexit

    with _collector_paused():
        code = _plan(args)
    quickexit.request()  # the path is written and closed; no threads: skip the teardown
    return code


def _plan(args: argparse.Namespace) -> int:
    from worldmodel.lightimports import defer_imports, defer_numpy_extras, light_kernel_loads, preload_cython_blas

    defer_numpy_extras()
    defer_imports()  # yaml (numba's config file), ompl.tools: before numba and OMPL are imported
    # cached kernels load without numba's registry modules; numba.np.arraymath, whose BLAS
    # check imports scipy.linalg, is one of them: only a kernel that is compiled (a cache
    # miss, seconds anyway) imports it, and then the whole of scipy.linalg
    if not light_kernel_loads():
        preload_cython_blas()  # before numba's first kernel: it need not import all of scipy.linalg
    from planning.pathio import path_dict, write_path
    from planning.planner import plan, set_ompl_log
    from planning.robots import make_robot
    from planning.validate import VALIDATION_STEP, check_path
    from worldmodel.model import WorldModel

    # None: every primitive's certified margin (the model's own); K: K x rms of each fit
    margin = args.margin
    if margin is not None and not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"--margin must be a non-negative number of rms, got {margin}")
    set_ompl_log(args.verbose)
    model = WorldModel.load(args.model)
    robot = make_robot(args.robot, base=args.base)
    scan = None
    if args.scan:
        from worldmodel.units import load_scan_in_metres

        scan = load_scan_in_metres(args.scan, args.units, "worldmodel plan")
    start = robot.check_configuration(args.start, "--start")
    goal = robot.check_configuration(args.goal, "--goal")
    bounds = args.bounds
    if bounds is not None:
        if len(bounds) != 6:
            raise InputError(f"--bounds needs 6 numbers (min x,y,z, max x,y,z), got {len(bounds)}")
        robot = robot.with_bounds(bounds[:3], bounds[3:])
    elif not (np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper))):
        base = np.asarray(robot.base)
        ends = [base[:3, :3] @ q[:3] + base[:3, 3] for q in (start, goal)]
        lo, hi = workspace_bounds(model, None if scan is None else scan.points, ends)
        # bounds are in the robot's base frame; the box is in the scene frame
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        local = (corners - base[:3, 3]) @ base[:3, :3]
        robot = robot.with_bounds(local.min(axis=0), local.max(axis=0))

    against = args.against
    checker_kind = args.checker
    checker = _checker(against, model, margin, checker_kind, scan, args.octree_resolution)
    result = plan(robot, checker, start, goal, planner=args.planner, time_limit=args.time, seed=args.seed,
                  clearance=args.clearance, engine=args.engine)

    raw_check = None
    if scan is not None and result.solved and result.states:
        if against == "raw":
            raw = checker
        else:
            # the path's neighbourhood only (planning.collision.rawscan): as safe as the whole scan
            from planning.collision import RawScanChecker

            raw = RawScanChecker.from_scan(scan)
        raw_check = check_path(robot, raw, result.states, step=VALIDATION_STEP)

    extra = {"margin": "model" if margin is None else margin, "against": against,
             "checker": checker_kind if against == "model" else "fcl",
             "valid_against_raw": None if raw_check is None else raw_check.valid}
    if raw_check is not None:
        extra["raw_check"] = raw_check.to_dict()
    if args.base is not None:
        extra["base"] = [float(v) for v in args.base]  # previews place the robot with it
    write_path(args.output, path_dict(result, robot.name, **extra))

    verdict = "exact" if result.exact else ("approximate" if result.solved else "no")
    print(f"solved: {verdict} ({result.status}) with {result.planner} on {against}"
          f"{' (' + checker_kind + ')' if against == 'model' else ''}")
    print(f"time: {result.seconds:.3f} s, validity checks: {result.validity_checks}, "
          f"waypoints: {len(result.states)}, path length: {result.path_length:.4g}")
    if raw_check is None:
        why = "no --scan given" if scan is None else "no path"
        print(f"raw-scan validation: not run ({why})")
    elif raw_check.valid:
        dist = (f"min distance {raw_check.min_distance:.4f} m" if raw_check.min_distance is not None
                else f"min distance > {raw_check.distance_reach:g} m")
        print(f"raw-scan validation: collision-free at {VALIDATION_STEP * 1000:g} mm steps "
              f"({raw_check.checked} states, {dist})")
    else:
        print(f"raw-scan validation: COLLIDES in segment {raw_check.first_invalid} "
              f"({raw_check.checked} states checked at {VALIDATION_STEP * 1000:g} mm steps)")
    print(f"wrote {args.output}")
    if not result.exact:
        reason = no_path_reason(result, robot, start, goal, against, margin,
                                args.clearance, args.time)
        print(f"worldmodel plan: no path: {reason}", file=sys.stderr)
        return NO_PATH_EXIT
    return 0


def _register_plan(sub) -> None:
    s = sub.add_parser("plan", help="plan a motion around a world model",
                       description="Plan a collision-free motion around a world model with OMPL, and re-check "
                                   "it at 1 mm steps against the raw scan when --scan is given.",
                       epilog="Exit codes: 0 a path was found; 3 no path (one line on stderr says why: start or "
                              "goal in collision, time limit); 2 bad input; 1 internal error. The path file is "
                              "written in every case ('solved': false when there is none).")
    s.add_argument("model", metavar="MODEL.json", help="a world model (from worldmodel fit)")
    s.add_argument("--robot", required=True, help=f"the robot: {ROBOTS}")
    s.add_argument("--start", required=True, type=floats, metavar="Q1,Q2,...",
                   help="start configuration, comma-separated (a negative first value needs --start=-0.1,...)")
    s.add_argument("--goal", required=True, type=floats, metavar="Q1,Q2,...",
                   help="goal configuration, comma-separated, as --start")
    s.add_argument("-o", "--output", required=True, metavar="PATH.json",
                   help="the path to write (JSON, format worldmodel-path version 1)")
    s.add_argument("--planner", default=DEFAULT_PLANNER,
                   help="an OMPL geometric planner by name (RRT, RRTstar, PRM, ...)")
    s.add_argument("--time", type=float, default=DEFAULT_TIME_LIMIT, help="planning time limit, seconds")
    s.add_argument("--seed", type=int, default=0, help="OMPL's seed")
    s.add_argument("--margin", type=float, default=None, metavar="K",
                   help="inflate fitted primitives by K x their rms instead of their certified margins "
                        "(0: the bare fitted surfaces); default: each primitive's certified margin")
    s.add_argument("--against", choices=["model", "raw", "octree"], default="model",
                   help="plan on the model, the raw triangulated scan or an octree of the scan (the latter two "
                        "need --scan)")
    s.add_argument("--scan", metavar="SCAN",
                   help="the scan the model came from: the raw scan the path is re-checked against, and the "
                        "geometry of --against raw/octree; default: no re-check")
    s.add_argument("--base", type=floats, default=None, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="robot base pose, metres and radians (URDF rpy); default: the origin")
    s.add_argument("--checker", choices=["fast", "fcl"], default="fast",
                   help="with --against model: the compiled closed-form checker or FCL")
    s.add_argument("--octree-resolution", type=float, default=DEFAULT_OCTREE_RESOLUTION,
                   help="with --against octree: voxel size, m")
    s.add_argument("--bounds", type=floats, default=None, metavar="MINX,MINY,MINZ,MAXX,MAXY,MAXZ",
                   help="position bounds of sphere/box/mesh robots, m; default: the box around the model, the "
                        "scan, start and goal, grown by 0.1 m")
    s.add_argument("--engine", choices=ENGINES, default=DEFAULT_ENGINE,
                   help="the planning loop: OMPL's, or 'compiled', the compiled RRT-Connect and shortcutting "
                        "(RRTConnect on --checker fast; real-vector robots)")
    s.add_argument("--clearance", type=float, default=0.0, help="distance every checked state keeps, m")
    s.add_argument("--verbose", action="store_true", help="show OMPL's own log (quiet otherwise)")
    add_units(s, "--scan")
    s.set_defaults(func=_cmd_plan)


# ---- bench ------------------------------------------------------------------------------

def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench.command import run_batch_bench, run_bench

    if len(args.scene) > 1 or args.workers is not None or args.scheduler is not None:
        return run_batch_bench(args)
    args.scene = args.scene[0]
    return run_bench(args)


def _register_bench(sub) -> None:
    from .bench.config import DEFAULTS, FIXTURE_SCENES, MODEL_SOURCES, QUICK

    def preset(name: str, what: str) -> str:  # the help of an option --quick changes
        return f"{what} (default: {DEFAULTS[name]:g}; {QUICK[name]:g} with --quick)"

    scenes = f"{', '.join(FIXTURE_SCENES)} (simulated, with ground truth, except mug: the bundled real scan)"
    s = sub.add_parser("bench", help="planning and collision-cost benchmark: model vs raw scan",
                       description="Benchmark collision checking and planning on the fitted model against the raw "
                                   "triangulated scan and an octree, on the same seeded configurations and problems. "
                                   f"Scenes: {scenes}, or a scan file.")
    s.add_argument("scene", nargs="*", default=["corner"], metavar="SCENE",
                   help=f"a fixture scene ({', '.join(FIXTURE_SCENES)}) or a scan file (default: corner); several: "
                        "one benchmark each into DIR/<scene>/, and DIR/summary.md over all")
    s.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="directory for results.json, results.csv, summary.md, OMPL logs and plots")
    s.add_argument("--robot", default=DEFAULTS["robot"], help=f"the robot: {ROBOTS}")
    s.add_argument("--planners", default=DEFAULTS["planners"], help="comma-separated OMPL planner names")
    s.add_argument("--quick", action="store_true",
                   help="a short run (about a minute): fewer problems, runs, queries and a shorter time limit; "
                        "explicit options still win")
    # None: the default or, with --quick, the preset (planning.bench.command.config_from_args)
    s.add_argument("--problems", type=int, default=None, help=preset("problems", "start/goal pairs"))
    s.add_argument("--runs", type=int, default=None, help=preset("runs", "runs per problem and representation"))
    s.add_argument("--time", type=float, default=None, help=preset("time", "planning time limit per run, seconds"))
    s.add_argument("--seed", type=int, default=DEFAULTS["seed"],
                   help="seeds the scan simulation, fit, problems, queries and OMPL")
    s.add_argument("--queries", type=int, default=None,
                   help=preset("queries", "configurations per collision-timing set, near surfaces and in free space"))
    s.add_argument("--motions", type=int, default=None,
                   help=preset("motions", "straight motions timed through each representation's motion validator"))
    s.add_argument("--margin-k", type=float, default=DEFAULTS["margin_k"],
                   help="model_margin: inflate primitives by k x rms")
    s.add_argument("--octree-resolution", type=float, default=DEFAULTS["octree_resolution"],
                   help="octree voxel size, m (default 1.5 x the median point spacing)")
    s.add_argument("--clearance", type=float, default=DEFAULTS["clearance"],
                   help="starts and goals keep this distance, m")
    s.add_argument("--rays", type=int, default=DEFAULTS["rays"],
                   help="simulated scenes: scan with about this many rays (default: the scene's own grid)")
    s.add_argument("--base", type=floats, default=DEFAULTS["base"], metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="robot base pose, metres and radians (default: arms stand on the scene's robot base)")
    s.add_argument("--engine", choices=ENGINES, default=DEFAULTS["engine"],
                   help="who plans on the compiled-checker representations: OMPL, or the compiled "
                        "RRT-Connect and shortcutting (the FCL representations always plan with OMPL)")
    s.add_argument("--model-source", choices=MODEL_SOURCES, default=DEFAULTS["model_source"],
                   help="the model benchmarked: auto segments the scan (a failure is an error); ground_truth "
                        "fits a simulated scene's ground-truth labels")
    add_units(s, "a scan-file SCENE")
    g = s.add_argument_group("scale-out (several SCENEs: one benchmark each into DIR/<scene>/, "
                             "DIR/summary.md over all)")
    add_cluster_arguments(g, "run")
    g.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="one scene on a cluster: problems per planning task (default: about 4 tasks per worker)")
    s.epilog = ("One SCENE with --workers or --scheduler: its problems are planned in chunks on the cluster "
                "(records equal a serial run's, timings aside). Several SCENEs: one benchmark each, on the "
                "cluster or serially. Exit codes: 0 done, 4 some scenes failed (each named on stderr; the "
                "others are written), 2 bad usage or input, an unreachable scheduler.")
    s.set_defaults(func=_cmd_bench)


# ---- preview ----------------------------------------------------------------------------

def _cmd_preview(args: argparse.Namespace) -> int:
    from .preview.command import run_preview

    return run_preview(args)


#: ``planning.preview.style``'s ``COLOR_MODES`` and ``DEFAULT_MAX_POINTS``, stated here for the
#: parser: importing ``planning.preview`` (its package loads the HTML layers and the convex
#: hierarchy) would cost every command 10-25 ms of start-up. tests/test_cli_help.py checks
#: that they are the preview's own.
PREVIEW_COLOR_MODES = ("auto", "segment", "residual", "rgb")
PREVIEW_MAX_POINTS = 100_000


def _register_preview(sub) -> None:
    s = sub.add_parser("preview", help="self-contained meshcat scene (HTML) or a live viewer",
                       description="A meshcat scene of the model (and scan, path): a self-contained HTML file or a "
                                   "live viewer.")
    s.add_argument("model", metavar="MODEL.json", help="a world model (from worldmodel fit)")
    s.add_argument("--scan", metavar="SCAN", help=f"the scan the model came from (its points, sub-sampled): "
                                                  f"{SCAN_FORMATS}; default: no points")
    s.add_argument("--path", metavar="PATH.json",
                   help="a planned path: drawn, with the robot animated along it (default: none)")
    s.add_argument("--robot", help="robot spec for the path (default: the path's own 'robot')")
    s.add_argument("-o", "--output", metavar="SCENE.html", help="the HTML file to write (default: none, with --serve)")
    s.add_argument("--serve", action="store_true", help="live viewer on 127.0.0.1 until Ctrl-C")
    s.add_argument("--color", default=PREVIEW_COLOR_MODES[0], choices=PREVIEW_COLOR_MODES,
                   help="scan point colours (auto: the scan's rgb where it has colour, else segment)")
    s.add_argument("--labels", metavar="LABELS",
                   help="point labels (primitive ids, -1 unmodeled, -2 non-finite; NPY or text, e.g. from "
                        "fit --point-labels); default: the nearest primitive within its tolerance")
    s.add_argument("--max-points", type=int, default=PREVIEW_MAX_POINTS, help="show at most this many scan points")
    s.add_argument("--raw-mesh", action="store_true", help="add the raw triangulated scan as a layer")
    s.add_argument("--no-lod", action="store_true", help="skip the convex hierarchy levels of detail")
    s.add_argument("--seed", type=int, default=0, help="seed of the displayed point sample")
    add_units(s, "--scan")
    s.set_defaults(func=_cmd_preview)


# ---- warmup, demo -----------------------------------------------------------------------

def _cmd_warmup(args: argparse.Namespace) -> int:
    from worldmodel.progress import status

    from .warmup import warm_up

    warm_up(say=status)
    return 0


class _DemoHooks:
    """:class:`worldmodel.demo.DemoHooks`: the demo's planning and preview stages."""

    @staticmethod
    def plan(model, scan, sim, outdir: Path) -> str:
        from .demo import demo_plan

        return demo_plan(model, scan, sim, outdir)

    @staticmethod
    def preview(model, *, scan, path: str | None) -> str:
        from .preview import preview_html

        return preview_html(model, scan=scan, path=path)


def _cmd_demo(args: argparse.Namespace) -> int:
    import fixtures
    from fixtures.scenes import load_scene
    from worldmodel.demo import run_demo
    from worldmodel.io import load_scan

    return run_demo(args.output, _DemoHooks(), corner=load_scene("corner", seed=0), mug=load_scan(fixtures.MUG_SCAN))


def _register_warmup_and_demo(sub) -> None:
    s = sub.add_parser("warmup", help="compile the numba kernels once (make install runs it)",
                       description="Compile every numba kernel the commands use (cached on disk, so a first "
                                   "demo or plan does not pay it); one progress line per stage on stderr.")
    s.set_defaults(func=_cmd_warmup)

    s = sub.add_parser("demo", help="the whole pipeline on the bundled fixtures",
                       description="Mesh, fit, plan and preview the bundled fixture scenes and the real mug scan.")
    s.add_argument("-o", "--output", default="out", metavar="DIR", help="output directory")
    s.set_defaults(func=_cmd_demo)


def register(sub) -> None:
    """Add ``plan``, ``bench``, ``preview``, ``warmup`` and ``demo`` to ``sub`` (the
    entry point's ``add_subparsers()`` object)."""
    _register_plan(sub)
    _register_bench(sub)
    _register_preview(sub)
    _register_warmup_and_demo(sub)
