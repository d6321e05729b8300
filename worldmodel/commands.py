"""The sub-commands of ``worldmodel`` proper: ``fit``, ``fit-segment``, ``mesh``, ``export``, ``hull``.

:func:`register` adds them to the entry point's parser (:mod:`worldmodel.cli`). This is the
only module of the package that reads parsed arguments: each handler turns them into the
plain arguments of a library function, imported when the command runs, so building the
parser imports nothing heavy. Option defaults come from the library (:class:`FitOptions`,
the exporters' defaults), never written twice.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from dataclasses import fields
from pathlib import Path

from .cliargs import SCAN_FORMATS, add_units, vec3
from .errors import FitError, InputError
from .fitfile import FitOptions
from .primitives import PLANE_DEPTH

# ---- fit ------------------------------------------------------------------------------

BATCH_EXIT_CODES_HELP = (
    "Several scans (files, directories, quoted globs such as 'scans/*.pcd') or -o DIR/ make a batch: "
    "one model per scan in DIR/<stem>.json (--point-labels PLDIR/ alike) and DIR/index.json. "
    "Batch exit codes: 0 every scan fitted (or up to date), 4 some scans failed (each is "
    "named on stderr and in index.json, the others are written), 2 bad usage, an empty glob "
    "or an unreachable scheduler. Without --workers or --scheduler the batch runs serially "
    "in this process."
)


def _fit_options(args: argparse.Namespace) -> FitOptions:
    return FitOptions(**{f.name: vars(args)[f.name] for f in fields(FitOptions)})


def is_batch(scans: list[str], output: str) -> bool:
    """Whether ``worldmodel fit``'s SCANs and ``-o`` ask for a batch (else the single-scan form).

    A batch is several SCANs, a directory or a glob pattern as SCAN, or ``-o`` naming a
    directory (an existing one, or a path ending in ``/``).

    Examples
    --------
    >>> is_batch(["a.pcd", "b.pcd"], "models/"), is_batch(["a.pcd"], "a.json")
    (True, False)
    """
    if len(scans) != 1:
        return True
    one = scans[0]
    if Path(one).is_dir() or (glob.has_magic(one) and not Path(one).exists()):
        return True
    return output.endswith(("/", os.sep)) or Path(output).is_dir()


def _cmd_fit(args: argparse.Namespace) -> int:
    options = _fit_options(args)
    if is_batch(args.scan, args.output):
        return _fit_batch(args, options)
    if args.workers is not None or args.scheduler is not None or args.resume:
        raise InputError("--workers, --scheduler and --resume are for a batch: several scans, a directory, "
                         "a glob, or -o DIR/")
    from .fitfile import fit_file, model_table

    scan = args.scan[0]
    model = fit_file(scan, args.output, options, labels_path=args.labels, point_labels=args.point_labels)
    print(model_table(model))
    s = model.stats
    tri = s.get("triangle_reduction")
    par = s.get("point_to_parameter_reduction")
    print(f"{args.output}: {len(model.primitives)} primitives, {model.unmodeled_points} unmodeled points; "
          f"{s['input_points']} points ({model.source.get('finite_points', s['input_points'])} finite) -> "
          f"{s['parameters']} parameters"
          + (f" ({par:.0f}:1)" if par else "")
          + f"; raw mesh {s['raw_triangles']} triangles -> model {s['model_triangles']}"
          + (f" ({tri:.0f}:1)" if tri else ""))
    if s.get("duplicate_points"):
        print(f"worldmodel fit: warning: {scan}: {s['duplicate_points']} duplicate points "
              "(closer than 2 % of the local spacing to another) merged before fitting", file=sys.stderr)
    if "unfitted_segments" in s:
        print(f"not fitted: {len(s['unfitted_segments'])} segments", file=sys.stderr)
    return 0


def _fit_batch(args: argparse.Namespace, options: FitOptions) -> int:
    from .batch import EXIT_OK, EXIT_SOME_FAILED, batch_client, expand_scans, fit_many

    if args.labels:
        raise InputError("--labels holds one scan's labels; a batch fits with automatic segmentation")
    if Path(args.output).suffix.lower() == ".json" and not Path(args.output).is_dir():
        raise InputError("a batch writes one model per scan: -o must be a directory (DIR/)", args.output)
    pl = args.point_labels
    if pl and Path(pl).suffix.lower() == ".npy" and not Path(pl).is_dir():
        raise InputError("a batch writes one label file per scan: --point-labels must be a directory", pl)
    scans = expand_scans(args.scan)  # an empty pattern fails here, before any cluster starts
    with batch_client(args.workers, args.scheduler, dashboard=args.dashboard) as client:
        batch = fit_many(scans, args.output, client, point_labels_dir=pl, resume=args.resume, options=options)
    width = max(len(Path(r.scan).name) for r in batch.results)
    for r in batch.results:
        name = Path(r.scan).name.ljust(width)
        if r.ok:
            share = f"{100 * r.unmodeled_share:.1f} %" if r.unmodeled_share is not None else "-"
            note = "up to date" if r.status == "up_to_date" else f"{r.seconds:.2f} s"
            print(f"{name}  {r.primitives:>4} primitives  {share:>7} unmodeled  {note}")
        else:
            print(f"{name}  FAILED")
            print(f"worldmodel fit: error: {r.error}", file=sys.stderr)
    done = sum(r.status == "ok" for r in batch.results)
    kept = sum(r.status == "up_to_date" for r in batch.results)
    print(f"{batch.index}: {len(batch.results)} scans, {done} fitted, {kept} up to date, "
          f"{len(batch.failed)} failed; {batch.seconds:.1f} s on {batch.engine}")
    return EXIT_SOME_FAILED if batch.failed else EXIT_OK


def add_cluster_arguments(g: argparse._ArgumentGroup, what: str) -> None:
    """``--workers`` and ``--scheduler``: the Dask engine of a batch (fit or bench)."""
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"{what} on a local Dask cluster of N worker processes (one thread each); default: "
                        "serially, in this process")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help=f"{what} on an existing Dask cluster (workers must see the same paths); default: no cluster")


def _register_fit(sub) -> None:
    d = FitOptions()
    s = sub.add_parser("fit", help="scan -> world model (automatic segmentation unless --labels)",
                       description="Fit a world model of primitives to a scan (automatic segmentation unless "
                                   "--labels gives the segments).", epilog=BATCH_EXIT_CODES_HELP)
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
    s.add_argument("--seed", type=int, default=d.seed, help="seeds segmentation and the robust fits")
    s.add_argument("--no-raw-mesh", action="store_true",
                   help="skip counting the raw mesh's triangles (the reduction statistics then lack them)")
    s.add_argument("--no-regularize", action="store_true",
                   help="keep every fit as it is (default: snap near-parallel/orthogonal planes and axes to one frame)")
    s.add_argument("--regularize-guard", choices=("rms", "noise"), default=d.regularize_guard,
                   help="a snap may grow a primitive's rms by 10 %% at most (rms, the default), or also more "
                        "where its residuals are what the scan's noise gives (noise: small faces join the frame)")
    add_units(s)
    g = s.add_argument_group("batch (several scans, a directory or a glob, -o DIR/)")
    add_cluster_arguments(g, "fit")
    g.add_argument("--resume", action="store_true",
                   help="skip scans whose model in DIR is up to date (per DIR/index.json)")
    g.add_argument("--dashboard", action="store_true", help="with --workers: serve Dask's dashboard")
    s.set_defaults(func=_cmd_fit)


# ---- fit-segment, mesh ------------------------------------------------------------------

def _cmd_fit_segment(args: argparse.Namespace) -> int:
    from .fit import fit_segment
    from .units import load_scan_in_metres

    scan = load_scan_in_metres(args.points, args.units, "worldmodel fit-segment")
    prim = fit_segment(scan.points, kind=args.kind, seed=args.seed)
    print(json.dumps(prim.to_dict(), indent=1))
    return 0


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


def _register_fit_segment_and_mesh(sub) -> None:
    s = sub.add_parser("fit-segment", help="fit one segmented set of points; print the primitive as JSON",
                       description="Fit one already-segmented set of points and print the primitive as JSON.")
    s.add_argument("points", metavar="POINTS", help=f"the segment's points: {SCAN_FORMATS}")
    s.add_argument("--kind", default="auto",
                   choices=["auto", "plane", "quadric", "sphere", "cylinder", "cone", "ellipsoid", "torus"],
                   help="what to fit: auto (plane or quadric, by model selection), or one family")
    s.add_argument("--seed", type=int, default=0, help="seeds the robust fit")
    add_units(s, "the points")
    s.set_defaults(func=_cmd_fit_segment)

    s = sub.add_parser("mesh", help="the raw triangulated scan (the baseline)",
                       description="Triangulate a scan without decimation: the baseline the model is compared with.")
    s.add_argument("scan", metavar="SCAN", help=f"the scan: {SCAN_FORMATS}")
    s.add_argument("-o", "--output", required=True, metavar="RAW.ply", help="the mesh: .ply (binary), .stl or .obj")
    s.add_argument("--max-edge-factor", type=float, default=None,
                   help="skip triangles with an edge longer than this many local point spacings (default 5; "
                        "inf keeps all)")
    add_units(s)
    s.set_defaults(func=_cmd_mesh)


# ---- export -----------------------------------------------------------------------------

def _cmd_export(args: argparse.Namespace) -> int:
    from .export import export, format_for_path

    if args.check:
        from .export.moveit import check_scene_file

        print(check_scene_file(args.model))
        return 0
    if not args.output:
        raise InputError("-o/--output is required (or --check FILE.scene)")
    from .model import WorldModel

    src, dst = Path(args.model), Path(args.output)
    fmt = format_for_path(dst, args.format)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise InputError("the output would overwrite the input model", dst)
    model = WorldModel.load(src)
    if not model.primitives:
        raise InputError("the model has no primitives: nothing to export", src)
    margin = 0.0 if args.no_margin else args.margin
    r = export(model, dst, fmt, margin=margin, plane_thickness=args.plane_thickness, up=args.up)
    extra = f" + {len(r.files) - 1} mesh files" if len(r.files) > 1 else ""
    print(f"{r.path}: {r.format}, {r.bodies} bodies, {r.solids} collision solids{extra}")
    return 0


def _register_export(sub) -> None:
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
    s.add_argument("--plane-thickness", type=float, default=PLANE_DEPTH, metavar="M",
                   help=f"thickness of the slab behind each bounded plane, m (default {PLANE_DEPTH:g}, the "
                        "collision checks' and the certified margins')")
    s.add_argument("--up", type=vec3, default=[0.0, 0.0, 1.0], metavar="X,Y,Z",
                   help="the scan frame's up direction; glTF's root turns it onto +Y (default 0,0,1)")
    s.add_argument("--check", action="store_true", help="read MODEL as a MoveIt .scene file strictly and summarise it")
    s.set_defaults(func=_cmd_export)


# ---- hull -------------------------------------------------------------------------------

def _cmd_hull(args: argparse.Namespace) -> int:
    from .convex.report import hull_report, hull_text
    from .units import load_scan_in_metres

    points = load_scan_in_metres(args.points, args.units, "worldmodel hull").points
    try:
        rep = hull_report(points, args.method, args.extreme, args.contains)
    except FitError as e:
        raise InputError(str(e), args.points) from None
    print(json.dumps(rep, indent=1) if args.json else hull_text(rep, args.points))
    return 0


def _register_hull(sub) -> None:
    s = sub.add_parser("hull", help="convex hull and its Dobkin-Kirkpatrick hierarchy",
                       description="Convex hull of points and its Dobkin-Kirkpatrick hierarchy: statistics and "
                                   "queries.")
    s.add_argument("points", metavar="POINTS", help=f"the points: {SCAN_FORMATS}")
    s.add_argument("--method", default="qhull", choices=["qhull", "incremental", "gift_wrapping"],
                   help="hull algorithm")
    s.add_argument("--extreme", type=vec3, metavar="DX,DY,DZ",
                   help="report the hull vertex farthest in this direction (default: no query)")
    s.add_argument("--contains", type=vec3, metavar="X,Y,Z",
                   help="report whether the hull contains this point, and its distance (default: no query)")
    s.add_argument("--json", action="store_true", help="print the statistics and answers as JSON")
    add_units(s, "the points")
    s.set_defaults(func=_cmd_hull)


def register(sub) -> None:
    """Add ``fit``, ``fit-segment``, ``mesh``, ``export`` and ``hull`` to ``sub``
    (the entry point's ``add_subparsers()`` object)."""
    _register_fit(sub)
    _register_fit_segment_and_mesh(sub)
    _register_export(sub)
    _register_hull(sub)
