"""Pipe elbows in automatic segmentation: every elbow of the ``elbow`` and
``pipe_rack_elbows`` scenes found as one torus?

    python benchmarks/elbows.py [-o out/benchmarks/elbows] [--seeds 0,1,2] [--noise 0.001,0.0025]

For each scene, scanner seed and noise level: ``build_model`` without labels, then against
the ground truth: per elbow the fitted torus nearest its centre (major and minor radius
errors in %, axis error in degrees, or a miss), per straight pipe the number of fitted
cylinders along it, and the spurious primitives (fitted primitives whose points mostly lie
on no ground-truth surface, or on one a larger primitive of the same surface already
explains, or of another type; the residual obstacles are counted apart). Writes
``elbows.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from fixtures.scenes import load_scene
from worldmodel.atomic import write_text
from worldmodel.build import build_model_with_labels
from worldmodel.primitives import Cylinder, Torus


def _angle(a, b) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


def evaluate(name: str, seed: int, noise: float) -> dict:
    sim = load_scene(name, seed, noise_sigma=noise)
    t0 = time.perf_counter()
    model, ids = build_model_with_labels(sim.scan, seed=seed)
    seconds = time.perf_counter() - t0
    tori = [p for p in model.primitives if isinstance(p, Torus)]
    elbows = []
    for t in (s for s in sim.surfaces if isinstance(s, Torus)):
        best = min(tori, key=lambda f: np.linalg.norm(f.center - t.center), default=None)
        if best is None or np.linalg.norm(best.center - t.center) > t.minor_radius:
            elbows.append({"found": False})
            continue
        elbows.append({"found": True, "major_pct": 100 * (best.major_radius / t.major_radius - 1),
                       "minor_pct": 100 * (best.minor_radius / t.minor_radius - 1),
                       "axis_deg": _angle(best.axis, t.axis)})
    cyls = [p for p in model.primitives if isinstance(p, Cylinder)]
    pipes = []
    for c in (s for s in sim.surfaces if isinstance(s, Cylinder) and s.inliers >= 50):
        pipes.append(sum(1 for f in cyls if _angle(f.axis, c.axis) < 3 and abs(f.radius - c.radius) < 0.2 * c.radius
                         and np.linalg.norm(np.cross(f.center - c.center, c.axis)) < c.radius))
    spurious, claimed = 0, set()
    # fitted primitives only: the residual obstacles (source "residual") cover what no
    # primitive explains and are counted apart
    for p in sorted((p for p in model.primitives if p.source == "fit"), key=lambda p: -p.inliers):
        lab = sim.labels[ids == p.id]
        lab = lab[lab >= 0]
        if len(lab) == 0:
            spurious += 1
            continue
        k = int(np.bincount(lab).argmax())
        if k in claimed or sim.surfaces[k].type != p.type or np.mean(lab == k) < 0.5:
            spurious += 1
        claimed.add(k)
    return {"scene": name, "seed": seed, "noise": noise, "seconds": seconds,
            "primitives": sum(p.source == "fit" for p in model.primitives),
            "residual_obstacles": sum(p.source != "fit" for p in model.primitives),
            "elbows": elbows, "cylinders_per_pipe": pipes, "spurious": spurious}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/elbows")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--noise", default="0.001,0.0025")
    ap.add_argument("--scenes", default="elbow,pipe_rack_elbows")
    args = ap.parse_args(argv)
    rows = []
    for name in args.scenes.split(","):
        for nz in (float(v) for v in args.noise.split(",")):
            for seed in (int(v) for v in args.seeds.split(",")):
                r = evaluate(name, seed, nz)
                rows.append(r)
                el = ", ".join("miss" if not e["found"] else
                               f"R {e['major_pct']:+.2f} % r {e['minor_pct']:+.2f} % axis {e['axis_deg']:.2f} deg"
                               for e in r["elbows"])
                print(f"{name:<17} noise {nz * 1e3:.1f} mm seed {seed}: {r['primitives']} primitives, "
                      f"{r['spurious']} spurious, cylinders per pipe {r['cylinders_per_pipe']}; elbows: {el}")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "elbows.json", json.dumps({"format": "worldmodel-elbows", "version": 1, "rows": rows}, indent=1)
               + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
