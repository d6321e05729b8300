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


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors in one line with exit code 2."""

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


def _print_json(obj: object) -> None:
    print(json.dumps(obj, indent=1))


# ---- handlers ---------------------------------------------------------------------------

def _cmd_mesh(args: argparse.Namespace) -> int:
    from .io import load_scan
    from .mesh import check_mesh_path, save_mesh, triangulate_scan

    check_mesh_path(args.output, args.scan)
    scan = load_scan(args.scan)
    vertices, faces = triangulate_scan(scan, max_edge_factor=args.max_edge_factor)
    save_mesh(args.output, vertices, faces)
    print(f"{args.output}: {len(vertices)} vertices, {len(faces)} triangles "
          f"({scan.input_points} input points, {scan.dropped_points} non-finite dropped)")
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from .build import run_fit_command

    return run_fit_command(args)


def _cmd_fit_segment(args: argparse.Namespace) -> int:
    from .fit import fit_segment
    from .io import load_scan

    scan = load_scan(args.points)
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

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="worldmodel", description=(
        "Range scans to compact world models of fitted primitives; FCL collision scenes, "
        "OMPL planning, benchmarks against the raw triangulated scan, meshcat previews."))
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--version", action="version", version="worldmodel 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("fit", help="scan -> world model (automatic segmentation unless --labels)")
    s.add_argument("scan", metavar="SCAN")
    s.add_argument("-o", "--output", required=True, metavar="MODEL.json")
    s.add_argument("--labels", metavar="LABELS", help="per-point segment labels (NPY or text, -1 = unlabelled)")
    s.add_argument("--point-labels", metavar="OUT.npy", help="write each input point's primitive id")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--no-raw-mesh", action="store_true", help="skip counting the raw mesh triangles")
    s.add_argument("--no-regularize", action="store_true",
                   help="keep every fit as it is (default: snap near-parallel/orthogonal planes and axes to one frame)")
    s.set_defaults(func=_cmd_fit)

    s = sub.add_parser("fit-segment", help="fit one segmented set of points; print the primitive as JSON")
    s.add_argument("points", metavar="POINTS")
    s.add_argument("--kind", default="auto",
                   choices=["auto", "plane", "quadric", "sphere", "cylinder", "cone", "ellipsoid"])
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=_cmd_fit_segment)

    s = sub.add_parser("mesh", help="the raw triangulated scan (the baseline)")
    s.add_argument("scan", metavar="SCAN")
    s.add_argument("-o", "--output", required=True, metavar="RAW.ply", help=".ply (binary), .stl or .obj")
    s.add_argument("--max-edge-factor", type=float, default=None,
                   help="skip triangles with an edge longer than this many local point spacings (default 5; inf keeps all)")
    s.set_defaults(func=_cmd_mesh)

    s = sub.add_parser("plan", help="plan a motion around a world model")
    s.add_argument("model", metavar="MODEL.json")
    s.add_argument("--robot", required=True, help="sphere:R | box:X,Y,Z | urdf:PATH | panda")
    s.add_argument("--start", required=True, type=_floats)
    s.add_argument("--goal", required=True, type=_floats)
    s.add_argument("-o", "--output", required=True, metavar="PATH.json")
    s.add_argument("--planner", default="RRTConnect")
    s.add_argument("--time", type=float, default=5.0, help="time limit, seconds")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--margin", type=float, default=0.0, help="inflate primitives by this many rms")
    s.add_argument("--against", choices=["model", "raw", "octree"], default="model")
    s.add_argument("--scan", help="the scan the model came from (for raw/octree and validation)")
    s.add_argument("--base", type=_floats, default=None, help="robot base pose x,y,z[,roll,pitch,yaw]")
    s.add_argument("--checker", choices=["fast", "fcl"], default="fast",
                   help="with --against model: the compiled closed-form checker or FCL")
    s.add_argument("--octree-resolution", type=float, default=0.02, help="octree voxel size, m")
    s.add_argument("--bounds", type=_floats, default=None,
                   help="position bounds min x,y,z,max x,y,z for sphere/box robots (default: the scene's box)")
    s.add_argument("--clearance", type=float, default=0.0, help="distance every checked state keeps, m")
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("bench", help="planning and collision-cost benchmark: model vs raw scan")
    s.add_argument("scene", nargs="?", default="corner", help="a scan file or a fixture scene name")
    s.add_argument("-o", "--output", required=True, metavar="DIR")
    s.add_argument("--robot", default="sphere:0.05")
    s.add_argument("--planners", default="RRTConnect")
    s.add_argument("--problems", type=int, default=5)
    s.add_argument("--runs", type=int, default=3)
    s.add_argument("--time", type=float, default=5.0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--queries", type=int, default=1000,
                   help="configurations per collision-timing set (near surfaces, free space)")
    s.add_argument("--margin-k", type=float, default=3.0, help="model_margin: inflate primitives by k x rms")
    s.add_argument("--octree-resolution", type=float, default=None,
                   help="octree voxel size, m (default 1.5 x the median point spacing)")
    s.add_argument("--clearance", type=float, default=0.02, help="starts and goals keep this distance, m")
    s.add_argument("--rays", type=int, default=None, help="fixture scenes: scan with about this many rays")
    s.add_argument("--base", type=_floats, default=None,
                   help="robot base pose x,y,z[,roll,pitch,yaw] (arms default to the scene's robot base)")
    s.set_defaults(func=_cmd_bench)

    s = sub.add_parser("preview", help="self-contained meshcat scene (HTML) or a live viewer")
    s.add_argument("model", metavar="MODEL.json")
    s.add_argument("--scan", help="the scan the model came from (its points, sub-sampled)")
    s.add_argument("--path", metavar="PATH.json", help="a planned path: drawn, with the robot animated along it")
    s.add_argument("--robot", help="robot spec for the path (default: the path's own 'robot')")
    s.add_argument("-o", "--output", metavar="SCENE.html")
    s.add_argument("--serve", action="store_true", help="live viewer on 127.0.0.1 until Ctrl-C")
    s.add_argument("--color", default="auto", choices=["auto", "segment", "residual", "rgb"],
                   help="scan point colours (auto: the scan's rgb where it has colour, else segment)")
    s.add_argument("--labels", metavar="LABELS", help="point labels (primitive ids, -1 unmodeled), NPY or text")
    s.add_argument("--max-points", type=int, default=100_000, help="show at most this many scan points")
    s.add_argument("--raw-mesh", action="store_true", help="add the raw triangulated scan as a layer")
    s.add_argument("--no-lod", action="store_true", help="skip the convex hierarchy levels of detail")
    s.add_argument("--seed", type=int, default=0, help="seed of the displayed point sample")
    s.set_defaults(func=_cmd_preview)

    s = sub.add_parser("hull", help="convex hull and its Dobkin-Kirkpatrick hierarchy")
    s.add_argument("points", metavar="POINTS")
    s.add_argument("--method", default="qhull", choices=["qhull", "incremental", "gift_wrapping"])
    s.add_argument("--extreme", type=_vec3, metavar="DX,DY,DZ")
    s.add_argument("--contains", type=_vec3, metavar="X,Y,Z")
    s.add_argument("--json", action="store_true", help="print the statistics and answers as JSON")
    s.set_defaults(func=_cmd_hull)

    s = sub.add_parser("demo", help="the whole pipeline on the bundled fixtures")
    s.add_argument("-o", "--output", default="out", metavar="DIR")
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
