"""As-built regularisation: plane-pair and axis angles against the ground truth, before and
after :func:`worldmodel.fit.regularize.regularize`.

    python benchmarks/regularize.py [-o out/benchmarks/regularize] [--seeds 0,1,2]

For the simulated scenes ``corner``, ``pipe_rack`` and ``pipe_rack_elbows`` (ground-truth
labels, so primitive ids are the truth's surfaces): every pair of fitted planes and axes
whose true directions are parallel or orthogonal, the largest error of their angle (all pairs, and
pairs of primitives that joined a relation)
(degrees) without and with regularisation; the largest per-primitive rms growth; and the
room corner's gap (the distance of the three fitted walls' and floor's common point from
the true corner). Writes ``regularize.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fixtures.scenes import load_scene
from worldmodel.atomic import write_text
from worldmodel.build import build_model
from worldmodel.primitives import Cylinder, Plane, Torus


def _dir(p):
    return p.normal if isinstance(p, Plane) else p.axis if isinstance(p, (Cylinder, Torus)) else None


def pair_errors(model, truth, only=None) -> list[float]:
    # primitives of the truth's type only (a labelled elbow is fitted as what model selection
    # picks, not a torus)
    prims = [p for p in model.primitives if _dir(p) is not None and p.id in truth and truth[p.id].type == p.type
             and (only is None or p.id in only)]
    out = []
    for i, a in enumerate(prims):
        for b in prims[i + 1:]:
            ct = abs(float(_dir(truth[a.id]) @ _dir(truth[b.id])))
            if ct > 1 - 1e-12 or ct < 1e-12:  # truly parallel or orthogonal
                cf = min(1.0, abs(float(_dir(a) @ _dir(b))))
                out.append(abs(math.degrees(math.acos(cf)) - math.degrees(math.acos(min(ct, 1.0)))))
    return out


def corner_gap(model) -> float | None:
    planes = {p.id: p for p in model.primitives if isinstance(p, Plane)}
    if not all(k in planes for k in (0, 1, 2)):
        return None
    n = np.array([planes[k].normal for k in (0, 1, 2)])
    o = np.array([planes[k].offset for k in (0, 1, 2)])
    return float(np.linalg.norm(np.linalg.solve(n, o)))  # the true corner is the origin


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/regularize")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scenes", default="corner,pipe_rack,pipe_rack_elbows")
    args = ap.parse_args(argv)
    rows = []
    for name in args.scenes.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            sim = load_scene(name, seed)
            truth = {s.id: s for s in sim.surfaces}
            before = build_model(sim.scan, sim.labels, seed=seed, regularize=False)
            after = build_model(sim.scan, sim.labels, seed=seed)
            eb, ea = pair_errors(before, truth), pair_errors(after, truth)
            rb = {p.id: p.rms for p in before.primitives}
            growth = max((p.rms / rb[p.id] - 1 for p in after.primitives if rb.get(p.id)), default=0.0)
            snaps = after.stats.get("regularization", {})
            rel = {}
            for s in snaps.values():
                rel[s["relation"]] = rel.get(s["relation"], 0) + 1
            snapped = {int(k) for k, s in snaps.items() if s["kept"] and s["relation"] != "none"}
            es = pair_errors(after, truth, snapped)
            row = {"scene": name, "seed": seed, "pairs": len(eb), "max_pair_error_before_deg": max(eb, default=0.0),
                   "max_pair_error_after_deg": max(ea, default=0.0), "snapped_pairs": len(es),
                   "max_pair_error_after_snapped_deg": max(es, default=0.0), "max_rms_growth": growth,
                   "rejected": sum(not s["kept"] for s in snaps.values()), "relations": rel,
                   "max_moved_deg": max((s["moved_deg"] for s in snaps.values()), default=0.0)}
            if name == "corner":
                row["corner_gap_before_m"], row["corner_gap_after_m"] = corner_gap(before), corner_gap(after)
            rows.append(row)
            print(json.dumps(row))
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "regularize.json", json.dumps({"format": "worldmodel-regularize", "version": 1, "rows": rows},
                                                   indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
