"""In-process time of ``fit_segment`` (model selection included) on 2,000 points of a half
cylinder, warm: the median of ``--repeats`` fits after one untimed fit, wall and CPU time,
with the fitted radius against the truth. Writes ``fit_speed.json``.

    python benchmarks/fit_speed.py -o out/benchmarks/fit_speed --repeats 20
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def half_cylinder(n: int, radius: float = 0.1, length: float = 0.4, noise: float = 0.0005,
                  seed: int = 0) -> np.ndarray:
    """(n, 3) points on half a cylinder (the side a scanner sees) with Gaussian noise, metres."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, np.pi, n)
    z = rng.uniform(-length / 2, length / 2, n)
    pts = np.column_stack([radius * np.cos(t), radius * np.sin(t), z])
    return pts + rng.normal(0, noise, (n, 3))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/fit_speed", help="output directory")
    ap.add_argument("--points", type=int, default=2000, help="points of the half cylinder (default: 2000)")
    ap.add_argument("--repeats", type=int, default=20, help="timed fits (default: 20)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the points (default: 0)")
    args = ap.parse_args(argv)
    from worldmodel.fit import fit_segment

    pts = half_cylinder(args.points, seed=args.seed)
    prim = fit_segment(pts, kind="auto", seed=0)  # warm: imports, caches
    wall, cpu = [], []
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        prim = fit_segment(pts, kind="auto", seed=0)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    out = {"points": args.points, "repeats": args.repeats, "type": prim.type,
           "radius_error": abs(float(getattr(prim, "radius", np.nan)) - 0.1) / 0.1,
           "wall_ms_median": 1e3 * float(np.median(wall)), "cpu_ms_median": 1e3 * float(np.median(cpu)),
           "wall_ms_min": 1e3 * float(np.min(wall)),
           "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
           "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    d = Path(args.output)
    d.mkdir(parents=True, exist_ok=True)
    (d / "fit_speed.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"fit_segment, {args.points} points of a half cylinder: {prim.type}, radius error "
          f"{100 * out['radius_error']:.3f} %; median of {args.repeats}: {out['wall_ms_median']:.1f} ms wall, "
          f"{out['cpu_ms_median']:.1f} ms CPU (load {out['load_average']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
