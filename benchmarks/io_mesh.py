"""Scan loading and raw-mesh triangulation on the bundled real scans.

Usage: ``python benchmarks/io_mesh.py [OUT_DIR] [--repeats N]`` (default ``out/``); writes
``OUT_DIR/io_mesh.json`` and prints it. Times are medians over ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import fixtures
from worldmodel.atomic import write_text
from worldmodel.io import load_scan
from worldmodel.mesh import DEFAULT_MAX_EDGE_FACTOR, triangulate_scan


def _median_seconds(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rows = []
    for name, path in (("mug", fixtures.MUG_SCAN), ("milk", fixtures.MILK_SCAN), ("plane", fixtures.PLANE_SCAN)):
        load_s, scan = _median_seconds(lambda: load_scan(path), args.repeats)  # noqa: B023 (called here)
        mesh_s, (_, faces) = _median_seconds(lambda: triangulate_scan(scan), args.repeats)  # noqa: B023
        rows.append({
            "scan": name, "file": path.name, "input_points": scan.input_points, "finite_points": len(scan),
            "organized": scan.grid_shape is not None, "load_seconds": round(load_s, 4),
            "triangulate_seconds": round(mesh_s, 4), "triangles": int(len(faces)),
        })
    result = {
        "format": "worldmodel-bench-io-mesh", "version": 1, "repeats": args.repeats,
        "max_edge_factor": DEFAULT_MAX_EDGE_FACTOR,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "scans": rows,
    }
    out = Path(args.out) / "io_mesh.json"
    write_text(out, json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
