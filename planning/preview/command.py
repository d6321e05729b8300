"""``worldmodel preview``: the only module of the preview package that reads parsed
command-line arguments (the parser is :mod:`planning.commands`')."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from worldmodel.errors import InputError

from .inputs import prepare
from .layers import SceneOptions
from .render import record, serve
from .server import wait_for_stop


def _check_outputs(args: argparse.Namespace) -> None:
    """At least one output, and the page never overwrites an input."""
    if not args.output and not args.serve:
        raise InputError("worldmodel preview needs -o SCENE.html, --serve, or both")
    if args.output:
        out = Path(args.output).resolve()
        for name, src in (("model", args.model), ("scan", args.scan), ("path", args.path), ("labels", args.labels)):
            if src and Path(src).resolve() == out:
                raise InputError(f"the output would overwrite the {name} input", args.output)


def run_preview(args: argparse.Namespace) -> int:
    """Write the HTML (``-o``) and/or serve a live viewer until Ctrl-C (``--serve``).

    ``args`` holds every option of the ``preview`` parser: ``model``, ``scan``, ``units``,
    ``path``, ``robot``, ``output``, ``serve``, ``color``, ``labels``, ``max_points``,
    ``raw_mesh``, ``no_lod`` and ``seed``.
    """
    _check_outputs(args)
    t0 = time.perf_counter()
    scan = None
    if args.scan:
        from worldmodel.units import load_scan_in_metres

        scan = load_scan_in_metres(args.scan, args.units, "worldmodel preview")
    inputs = prepare(args.model, scan, args.path, args.robot)
    options = SceneOptions(labels=args.labels, color=args.color, max_points=args.max_points,
                           raw_mesh=args.raw_mesh, lod=not args.no_lod, seed=args.seed)
    html = summary = vis = None
    if args.output:
        html, summary = record(inputs, options)
    if args.serve:
        # Built before the page is written, as one step: a viewer that cannot start leaves
        # no page either.
        vis, summary = serve(inputs, options)
    try:
        if html is not None:
            from worldmodel.atomic import write_text

            write_text(args.output, html)
            pts = f", {summary.points_shown} of {summary.points_total} points ({summary.color_mode})" \
                if summary.points_total else ""
            print(f"{args.output}: {len(summary.paths)} scene objects{pts}, "
                  f"{len(html.encode('utf-8')) / 1e6:.2f} MB, {time.perf_counter() - t0:.2f} s")
        if vis is not None:
            server = vis.window.server
            print(f"meshcat viewer: {server.web_url}  (Ctrl-C to stop)", flush=True)
            print(summary.legend_text(), flush=True)
            wait_for_stop(server)
    finally:
        if vis is not None:
            vis.close()
    if vis is not None:
        print("meshcat viewer stopped", file=sys.stderr)
    return 0
