"""The ``worldmodel`` command line.

Exit codes: 0 success, 2 bad usage or bad input (one line on stderr naming the file and
the problem), 1 internal error. This is the only module of ``worldmodel`` that imports
``planning``; it does so inside the handlers that need it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence

from .errors import InputError, NotAvailableError, WorldModelError
from .progress import set_quiet


class _HelpFormatter(argparse.HelpFormatter):
    """Help that states every option's default: ``(default: X)`` is appended to an
    option's help unless the option is required, a flag, has no default (None: its help
    says what happens instead) or its help already says ``default``."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (action.default is None or action.default is False or action.default is argparse.SUPPRESS
                or action.required
                or "default" in text.lower() or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors in one line with exit code 2, and states
    defaults in ``--help`` (:class:`_HelpFormatter`, also for every sub-command)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _vec3(text: str) -> list[float]:
    v = _floats(text)
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return v


def _add_units(s: argparse.ArgumentParser, what: str = "the scan") -> None:
    from .units import UNIT_CHOICES

    s.add_argument("--units", default="auto", choices=UNIT_CHOICES,
                   help=f"length unit of {what} (auto: metres, with a warning when its spacing and "
                        "extent say otherwise; models are always in metres)")


def _print_json(obj: object) -> None:
    print(json.dumps(obj, indent=1))


# ---- handlers ---------------------------------------------------------------------------

def _cmd_mesh(args: argparse.Namespace) -> int:
    from .mesh import check_mesh_path, save_mesh, triangulate_scan
    from .units import load_scan_in_metres

    check_mesh_path(args.output, args.scan)
    scan = load_scan_in_metres(args.scan, args.units, "worldmodel mesh")
    vertices, faces = triangulate_scan(scan, max_edge_factor=args.max_edge_factor)
    save_mesh(args.output, vertices, faces)
    print(f"{args.output}: {len(vertices)} vertices, {len(faces)} triangles "
          f"({scan.input_points} input points, {scan.dropped_points} non-finite dropped)")
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from .batch import is_batch, run_batch_fit_command

    if is_batch(args):
        return run_batch_fit_command(args)
    if args.workers is not None or args.scheduler is not None or args.resume:
        raise InputError("--workers, --scheduler and --resume are for a batch: several scans, a directory, "
                         "a glob, or -o DIR/")
    from .build import run_fit_command

    args.scan = args.scan[0]
    return run_fit_command(args)


def _cmd_fit_segment(args: argparse.Namespace) -> int:
    from .fit import fit_segment
    from .units import load_scan_in_metres

    scan = load_scan_in_metres(args.points, args.units, "worldmodel fit-segment")
    prim = fit_segment(scan.points, kind=args.kind, seed=args.seed)
    _print_json(prim.to_dict())
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    try:
        from planning.cli import run_plan
    except ModuleNotFoundError as e:
        raise NotAvailableError("worldmodel plan: motion planning has not landed yet (issue 6)") from e
    return run_plan(args)


def _cmd_bench(args: argparse.Namespace) -> int:
    try:
        from planning.bench import run_bench
    except ModuleNotFoundError as e:
        raise NotAvailableError("worldmodel bench: the planning benchmark has not landed yet (issue 7)") from e
    if len(args.scene) > 1 or args.workers is not None or args.scheduler is not None:
        from planning.bench import run_batch_bench

        return run_batch_bench(args)
    args.scene = args.scene[0]
    return run_bench(args)


def _cmd_preview(args: argparse.Namespace) -> int:
    try:
        from planning.preview import run_preview
    except ModuleNotFoundError as e:
        raise NotAvailableError("worldmodel preview: meshcat previews have not landed yet (issue 8)") from e
    return run_preview(args)


def _cmd_hull(args: argparse.Namespace) -> int:
    try:
        from .convex.command import run_hull
    except ModuleNotFoundError as e:
        raise NotAvailableError("worldmodel hull: convex hulls have not landed yet (issue 5)") from e
    return run_hull(args)


def _cmd_export(args: argparse.Namespace) -> int:
    from .export import run_export_command

    return run_export_command(args)


def _cmd_warmup(args: argparse.Namespace) -> int:
    from planning.warmup import run_warmup

    return run_warmup(args)


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    hooks = {}
    try:
        from planning.demo import demo_plan

        hooks["plan"] = demo_plan
    except ModuleNotFoundError:
        pass
    from planning.preview import preview

    hooks["preview"] = preview
    return run_demo(args, hooks)


# ---- parser -----------------------------------------------------------------------------

SCAN_FORMATS = ("PCD (ascii, binary, binary_compressed), PLY (ascii, binary), XYZ/CSV/TXT (3+ numeric "
                "columns, optional header line) or NPY (N x 3); metres")
ROBOTS = ("sphere:R (a ball of radius R m in R^3, q = x,y,z) | box:X,Y,Z (a box of full edges X,Y,Z m "
          "in SE(3), q = x,y,z,qw,qx,qy,qz) | mesh:PATH (a rigid body from a mesh file, in SE(3)) | "
          "urdf:PATH (an arm, one value per joint) | panda or panda:OPENING (the bundled Franka Panda, "
          "7 joints, fingers OPENING m each, 0.04 if omitted)")
BENCH_SCENES = "corner, bowl, pipe_rack, quadric_zoo (simulated, with ground truth), mug (the bundled real scan)"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="worldmodel", description=(
        "Range scans to compact world models of fitted primitives; FCL collision scenes, "
        "OMPL planning, benchmarks against the raw triangulated scan, meshcat previews."),
        epilog="Exit codes: 0 success, 2 bad usage or bad input, 3 no path found (plan), 1 internal error. "
               "'worldmodel COMMAND --help' describes each command.")
    p.add_argument("--quiet", action="store_true", help="no progress bars (shown on a terminal only anyway)")
    p.add_argument("--version", action="version", version="worldmodel 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("fit", help="scan -> world model (automatic segmentation unless --labels)",
                       description="Fit a world model of primitives to a scan (automatic segmentation unless "
                                   "--labels gives the segments).")
    s.add_argument("scan", metavar="SCAN", nargs="+",
                   help=f"the scan: {SCAN_FORMATS}; several files, a directory or a quoted glob make a batch")
    s.add_argument("-o", "--output", required=True, metavar="MODEL.json|DIR/",
                   help="the world model to write (JSON, format worldmodel version 1); for a batch, the "
                        "directory of DIR/<stem>.json and DIR/index.json")
    s.add_argument("--labels", metavar="LABELS",
                   help="per-point segment labels, one integer per input point in file order (NPY or text; "
                        "-1 = unlabelled); default: segment automatically")
    s.add_argument("--point-labels", metavar="OUT.npy|DIR/",
                   help="write, for every input point in file order, the id of its primitive (int64 NPY: "
                        "-1 unmodeled or outlier, -2 non-finite point); default: not written")
    s.add_argument("--seed", type=int, default=0, help="seeds segmentation and the robust fits")
    s.add_argument("--no-raw-mesh", action="store_true",
                   help="skip counting the raw mesh's triangles (the reduction statistics then lack them)")
    s.add_argument("--no-regularize", action="store_true",
                   help="keep every fit as it is (default: snap near-parallel/orthogonal planes and axes to one frame)")
    _add_units(s)
    from .batch import add_batch_arguments

    add_batch_arguments(s)
    s.set_defaults(func=_cmd_fit)

    s = sub.add_parser("fit-segment", help="fit one segmented set of points; print the primitive as JSON",
                       description="Fit one already-segmented set of points and print the primitive as JSON.")
    s.add_argument("points", metavar="POINTS", help=f"the segment's points: {SCAN_FORMATS}")
    s.add_argument("--kind", default="auto",
                   choices=["auto", "plane", "quadric", "sphere", "cylinder", "cone", "ellipsoid", "torus"],
                   help="what to fit: auto (plane or quadric, by model selection), or one family")
    s.add_argument("--seed", type=int, default=0, help="seeds the robust fit")
    _add_units(s, "the points")
    s.set_defaults(func=_cmd_fit_segment)

    s = sub.add_parser("mesh", help="the raw triangulated scan (the baseline)",
                       description="Triangulate a scan without decimation: the baseline the model is compared with.")
    s.add_argument("scan", metavar="SCAN", help=f"the scan: {SCAN_FORMATS}")
    s.add_argument("-o", "--output", required=True, metavar="RAW.ply", help="the mesh: .ply (binary), .stl or .obj")
    s.add_argument("--max-edge-factor", type=float, default=None,
                   help="skip triangles with an edge longer than this many local point spacings (default 5; "
                        "inf keeps all)")
    _add_units(s)
    s.set_defaults(func=_cmd_mesh)

    s = sub.add_parser("plan", help="plan a motion around a world model",
                       description="Plan a collision-free motion around a world model with OMPL, and re-check "
                                   "it at 1 mm steps against the raw scan when --scan is given.",
                       epilog="Exit codes: 0 a path was found; 3 no path (one line on stderr says why: start or "
                              "goal in collision, time limit); 2 bad input; 1 internal error. The path file is "
                              "written in every case ('solved': false when there is none).")
    s.add_argument("model", metavar="MODEL.json", help="a world model (from worldmodel fit)")
    s.add_argument("--robot", required=True, help=f"the robot: {ROBOTS}")
    s.add_argument("--start", required=True, type=_floats, metavar="Q1,Q2,...",
                   help="start configuration, comma-separated (a negative first value needs --start=-0.1,...)")
    s.add_argument("--goal", required=True, type=_floats, metavar="Q1,Q2,...",
                   help="goal configuration, comma-separated, as --start")
    s.add_argument("-o", "--output", required=True, metavar="PATH.json",
                   help="the path to write (JSON, format worldmodel-path version 1)")
    s.add_argument("--planner", default="RRTConnect", help="an OMPL geometric planner by name (RRT, RRTstar, PRM, ...)")
    s.add_argument("--time", type=float, default=5.0, help="planning time limit, seconds")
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
    s.add_argument("--base", type=_floats, default=None, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="robot base pose, metres and radians (URDF rpy); default: the origin")
    s.add_argument("--checker", choices=["fast", "fcl"], default="fast",
                   help="with --against model: the compiled closed-form checker or FCL")
    s.add_argument("--octree-resolution", type=float, default=0.02, help="with --against octree: voxel size, m")
    s.add_argument("--bounds", type=_floats, default=None, metavar="MINX,MINY,MINZ,MAXX,MAXY,MAXZ",
                   help="position bounds of sphere/box/mesh robots, m; default: the box around the model, the "
                        "scan, start and goal, grown by 0.1 m")
    s.add_argument("--clearance", type=float, default=0.0, help="distance every checked state keeps, m")
    s.add_argument("--verbose", action="store_true", help="show OMPL's own log (quiet otherwise)")
    _add_units(s, "--scan")
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("bench", help="planning and collision-cost benchmark: model vs raw scan",
                       description="Benchmark collision checking and planning on the fitted model against the raw "
                                   "triangulated scan and an octree, on the same seeded configurations and problems. "
                                   f"Scenes: {BENCH_SCENES}, or a scan file.")
    s.add_argument("scene", nargs="*", default=["corner"], metavar="SCENE",
                   help=f"a fixture scene ({BENCH_SCENES}) or a scan file (default: corner); several: one "
                        "benchmark each into DIR/<scene>/, and DIR/summary.md over all")
    s.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="directory for results.json, results.csv, summary.md, OMPL logs and plots")
    s.add_argument("--robot", default="sphere:0.05", help=f"the robot: {ROBOTS}")
    s.add_argument("--planners", default="RRTConnect", help="comma-separated OMPL planner names")
    s.add_argument("--quick", action="store_true",
                   help="a short run (about a minute): fewer problems, runs, queries and a shorter time limit; "
                        "explicit options still win")
    s.add_argument("--problems", type=int, default=None,
                   help="start/goal pairs (default: 3; 2 with --quick)")
    s.add_argument("--runs", type=int, default=None, help="runs per problem and representation (default: 2; 1 with --quick)")
    s.add_argument("--time", type=float, default=None,
                   help="planning time limit per run, seconds (default: 5; 2 with --quick)")
    s.add_argument("--seed", type=int, default=0, help="seeds the scan simulation, fit, problems, queries and OMPL")
    s.add_argument("--queries", type=int, default=None,
                   help="configurations per collision-timing set, near surfaces and in free space (default: 500; "
                        "200 with --quick)")
    s.add_argument("--motions", type=int, default=None,
                   help="straight motions timed through each representation's motion validator (default: 100; "
                        "30 with --quick)")
    s.add_argument("--margin-k", type=float, default=3.0, help="model_margin: inflate primitives by k x rms")
    s.add_argument("--octree-resolution", type=float, default=None,
                   help="octree voxel size, m (default 1.5 x the median point spacing)")
    s.add_argument("--clearance", type=float, default=0.02, help="starts and goals keep this distance, m")
    s.add_argument("--rays", type=int, default=None,
                   help="simulated scenes: scan with about this many rays (default: the scene's own grid)")
    s.add_argument("--base", type=_floats, default=None, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="robot base pose, metres and radians (default: arms stand on the scene's robot base)")
    s.add_argument("--model-source", choices=("auto", "ground_truth"), default="auto",
                   help="the model benchmarked: auto segments the scan (a failure is an error); ground_truth fits "
                        "a simulated scene's ground-truth labels (default: auto)")
    from .batch import add_bench_batch_arguments

    add_bench_batch_arguments(s)
    s.set_defaults(func=_cmd_bench)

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
    s.add_argument("--color", default="auto", choices=["auto", "segment", "residual", "rgb"],
                   help="scan point colours (auto: the scan's rgb where it has colour, else segment)")
    s.add_argument("--labels", metavar="LABELS",
                   help="point labels (primitive ids, -1 unmodeled, -2 non-finite; NPY or text, e.g. from "
                        "fit --point-labels); default: the nearest primitive within its tolerance")
    s.add_argument("--max-points", type=int, default=100_000, help="show at most this many scan points")
    s.add_argument("--raw-mesh", action="store_true", help="add the raw triangulated scan as a layer")
    s.add_argument("--no-lod", action="store_true", help="skip the convex hierarchy levels of detail")
    s.add_argument("--seed", type=int, default=0, help="seed of the displayed point sample")
    _add_units(s, "--scan")
    s.set_defaults(func=_cmd_preview)

    s = sub.add_parser("export", help="the model as URDF, SDF, MJCF, MoveIt .scene, glTF/GLB or USD")
    s.add_argument("model", metavar="MODEL.json", help="a world model (or, with --check, a .scene file)")
    s.add_argument("-o", "--output", metavar="OUT",
                   help=".urdf, .sdf, .xml/.mjcf, .scene, .glb/.gltf, .usda/.usd (the suffix picks the format); "
                        "no default (needed unless --check)")
    s.add_argument("--format", choices=["urdf", "sdf", "mjcf", "scene", "glb", "usd"],
                   help="override the suffix (default: the format the suffix names)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--margin", type=float, default=None, metavar="K",
                   help="inflate each primitive by K x its rms (default: the collision checks' default)")
    g.add_argument("--no-margin", action="store_true", help="the bare fitted surfaces, no inflation")
    s.add_argument("--plane-thickness", type=float, default=0.01, metavar="M",
                   help="thickness of the slab behind each bounded plane, m (default 0.01)")
    s.add_argument("--up", type=_vec3, default=[0.0, 0.0, 1.0], metavar="X,Y,Z",
                   help="the scan frame's up direction; glTF's root turns it onto +Y (default 0,0,1)")
    s.add_argument("--check", action="store_true", help="read MODEL as a MoveIt .scene file strictly and summarise it")
    s.set_defaults(func=_cmd_export)

    s = sub.add_parser("hull", help="convex hull and its Dobkin-Kirkpatrick hierarchy",
                       description="Convex hull of points and its Dobkin-Kirkpatrick hierarchy: statistics and "
                                   "queries.")
    s.add_argument("points", metavar="POINTS", help=f"the points: {SCAN_FORMATS}")
    s.add_argument("--method", default="qhull", choices=["qhull", "incremental", "gift_wrapping"],
                   help="hull algorithm")
    s.add_argument("--extreme", type=_vec3, metavar="DX,DY,DZ",
                   help="report the hull vertex farthest in this direction (default: no query)")
    s.add_argument("--contains", type=_vec3, metavar="X,Y,Z",
                   help="report whether the hull contains this point, and its distance (default: no query)")
    s.add_argument("--json", action="store_true", help="print the statistics and answers as JSON")
    _add_units(s, "the points")
    s.set_defaults(func=_cmd_hull)

    s = sub.add_parser("warmup", help="compile the numba kernels once (make install runs it)",
                       description="Compile every numba kernel the commands use (cached on disk, so a first "
                                   "demo or plan does not pay it); one progress line per stage on stderr.")
    s.set_defaults(func=_cmd_warmup)

    s = sub.add_parser("demo", help="the whole pipeline on the bundled fixtures",
                       description="Mesh, fit, plan and preview the bundled fixture scenes and the real mug scan.")
    s.add_argument("-o", "--output", default="out", metavar="DIR", help="output directory")
    s.set_defaults(func=_cmd_demo)
    return p


def _about_file(error: WorldModelError, args: argparse.Namespace) -> str:
    """The error's message, prefixed with the command's input file when the error does not
    name a file of its own (a fit that fails on the points of ``POINTS``, say)."""
    if getattr(error, "path", None) is None:
        for name in ("scan", "points", "model"):
            source = getattr(args, name, None)
            if isinstance(source, str):
                return f"{source}: {error}"
    return str(error)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is, so outputs unwind as on Ctrl-C."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (tests call ``main([...])``).

    SIGINT (Ctrl-C) and SIGTERM interrupt the command where it is: temporary files are
    removed, no output is left half-written, and the exit code is 130 or 143.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    set_quiet(args.quiet)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    try:
        return int(args.func(args) or 0)
    except WorldModelError as e:
        print(f"worldmodel {args.command}: error: {_about_file(e, args)}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"worldmodel {args.command}: terminated (SIGTERM); outputs left as they were", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"worldmodel {args.command}: interrupted; outputs left as they were", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as e:  # an internal error: one line unless debugging
        if os.environ.get("WORLDMODEL_DEBUG"):
            traceback.print_exc()
        print(f"worldmodel {args.command}: internal error: {e.__class__.__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
