"""Fitting accuracy study: class accuracy and parameter error of the quadric fits against
noise level and outlier fraction, on partial patches as a scanner sees them; the confusion
matrix; the seed paper's data-reduction figures for its corner scene (ground-truth labels).

    python benchmarks/accuracy.py [-o out/benchmarks/accuracy] [--trials 8] [--points 500]

Writes ``accuracy.json``, ``confusion.png`` and ``accuracy.png`` to the output directory.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fixtures.quadrics import CLASSES, CONE_HALF_ANGLE, SHAPES, TORUS_MINOR, sample
from worldmodel.atomic import atomic_path, write_text
from worldmodel.errors import FitError
from worldmodel.fit import fit_quadric, fit_segment
from worldmodel.primitives import Cone, Cylinder, Plane, Sphere, Torus
from worldmodel.progress import progress


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


def parameter_errors(kind: str, prim, r: np.ndarray, s: float) -> dict:
    """Errors of a special shape against the truth (None where the wrong type came back)."""
    axis = r[:, 2]
    if kind == "sphere" and isinstance(prim, Sphere):
        return {"radius_rel": abs(prim.radius - s) / s}
    if kind == "cylinder" and isinstance(prim, Cylinder):
        return {"radius_rel": abs(prim.radius - s) / s, "axis_deg": _angle(prim.axis, axis)}
    if kind == "cone" and isinstance(prim, Cone):
        return {"half_angle_deg": abs(math.degrees(prim.half_angle - CONE_HALF_ANGLE)),
                "axis_deg": _angle(prim.axis, axis)}
    if kind == "plane" and isinstance(prim, Plane):
        return {"normal_deg": _angle(prim.normal, axis)}
    if kind == "torus" and isinstance(prim, Torus):
        return {"major_rel": abs(prim.major_radius - s) / s,
                "minor_rel": abs(prim.minor_radius - TORUS_MINOR * s) / (TORUS_MINOR * s),
                "axis_deg": _angle(prim.axis, axis)}
    return {}


def run_torus(noise: float, outliers: float, trials: int, n: int, seed: int) -> list[dict]:
    """The geometric torus fit (``fit_segment(kind="torus")``; a torus is not a quadric, so
    the quadric model selection does not see it) on elbow patches."""
    rows = []
    rng = np.random.default_rng([seed, 99, int(noise * 1e5), int(outliers * 100)])
    for _ in range(trials):
        pts, r, s, _ = sample("torus", rng, n, noise, outliers)
        t0 = time.perf_counter()
        try:
            prim = fit_segment(pts, kind="torus", seed=seed, robust_fit=outliers > 0)
            got = "torus" if isinstance(prim, Torus) else prim.type
        except FitError:
            got, prim = "error", None
        rows.append({"kind": "torus", "truth": "torus", "predicted": got, "noise": noise, "outliers": outliers,
                     "seconds": time.perf_counter() - t0, **parameter_errors("torus", prim, r, s)})
    return rows


def run_condition(kinds, noise: float, outliers: float, trials: int, n: int, seed: int):
    rows = []
    for kind in progress(kinds, desc=f"noise {noise:g} outliers {outliers:g}"):
        truth = SHAPES.get(kind, kind)
        rng = np.random.default_rng([seed, kinds.index(kind), int(noise * 1e5), int(outliers * 100)])
        for _ in range(trials):
            pts, r, s, _ = sample(kind, rng, n, noise, outliers)
            t0 = time.perf_counter()
            try:
                fit = fit_quadric(pts, robust=outliers > 0)
                got, prim = fit.quadric_class, fit.primitive
            except FitError:
                got, prim = "error", None
            rows.append({"kind": kind, "truth": truth, "predicted": got, "noise": noise, "outliers": outliers,
                         "seconds": time.perf_counter() - t0, **parameter_errors(kind, prim, r, s)})
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    keys = sorted({(r["kind"], r["noise"], r["outliers"]) for r in rows})
    for kind, noise, outl in keys:
        sel = [r for r in rows if (r["kind"], r["noise"], r["outliers"]) == (kind, noise, outl)]
        s = {"kind": kind, "noise": noise, "outliers": outl, "trials": len(sel),
             "class_accuracy": float(np.mean([r["predicted"] == r["truth"] for r in sel])),
             "seconds_median": float(np.median([r["seconds"] for r in sel]))}
        for p in ("radius_rel", "axis_deg", "half_angle_deg", "normal_deg", "major_rel", "minor_rel"):
            vals = [r[p] for r in sel if p in r]
            if vals:
                s[p + "_median"] = float(np.median(vals))
                s[p + "_max"] = float(np.max(vals))
        out.append(s)
    return out


def corner_reduction(seed: int) -> dict | None:
    """The paper's corner scene with ground-truth labels: points -> primitives."""
    try:
        from fixtures.scenes import load_scene
    except ImportError:
        return None
    from worldmodel.build import build_model
    from worldmodel.mesh import raw_triangle_count

    sim = load_scene("corner", seed)
    raw = raw_triangle_count(sim.scan)
    t0 = time.perf_counter()
    model = build_model(sim.scan, sim.labels, seed=seed, raw_triangles=raw)
    st = model.stats
    truth = {p.id: p for p in sim.surfaces}
    prims = []
    for p in model.primitives:
        g = truth.get(p.id)
        d = {"id": p.id, "type": p.type, "truth_type": g.type if g else None, "inliers": p.inliers, "rms": p.rms}
        if isinstance(p, Cylinder) and isinstance(g, Cylinder):
            d["radius_error"] = abs(p.radius - g.radius)
            d["axis_deg"] = _angle(p.axis, g.axis)
        if isinstance(p, Plane) and isinstance(g, Plane):
            d["normal_deg"] = _angle(p.normal, g.normal)
        prims.append(d)
    return {"points": st["input_points"], "finite_points": len(sim.scan), "raw_triangles": raw,
            "model_triangles": st["model_triangles"], "parameters": st["parameters"],
            "primitives": len(model.primitives), "unmodeled_points": model.unmodeled_points,
            "triangle_reduction": st["triangle_reduction"], "seconds": time.perf_counter() - t0,
            "per_primitive": prims}


def plot(summary: list[dict], rows: list[dict], outdir: Path, noise0: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = CLASSES + ["error"]
    truths = CLASSES
    mat = np.zeros((len(truths), len(labels)))
    for r in rows:
        if r["noise"] == noise0 and r["outliers"] == 0:
            mat[truths.index(r["truth"]), labels.index(r["predicted"]) if r["predicted"] in labels else -1] += 1
    mat = mat / np.maximum(mat.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(9, 7.5))
    im = ax.imshow(mat, cmap="Blues", vmin=0, vmax=1)
    short = [c.replace("_", " ") for c in labels]
    ax.set_xticks(range(len(labels)), short, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(truths)), short[:-1], fontsize=8)
    for i in range(len(truths)):
        for j in range(len(labels)):
            if mat[i, j] > 0:
                ax.text(j, i, f"{mat[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if mat[i, j] > 0.5 else "black")
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class (partial patch)")
    ax.set_title(f"Quadric class confusion, noise {noise0 * 100:g} % of size (sphere/cylinder/cone/plane pooled)")
    fig.colorbar(im, fraction=0.04)
    fig.tight_layout()
    with atomic_path(outdir / "confusion.png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    clean = [s for s in summary if s["outliers"] == 0]
    noises = sorted({s["noise"] for s in clean})
    for kind in sorted({s["kind"] for s in clean}):
        acc = [next(s["class_accuracy"] for s in clean if s["kind"] == kind and s["noise"] == nz) for nz in noises]
        axes[0].plot([nz * 100 for nz in noises], acc, marker="o", label=kind.replace("_", " "))
    axes[0].set_xscale("log")
    axes[0].set_xlabel("noise (% of object size)")
    axes[0].set_ylabel("class accuracy")
    axes[0].legend(fontsize=6, ncol=2)
    for kind, key in (("sphere", "radius_rel"), ("cylinder", "radius_rel")):
        pts = [(s["noise"] * 100, s.get(key + "_median")) for s in clean if s["kind"] == kind]
        pts = [(a, b * 100) for a, b in pts if b is not None]
        if pts:
            axes[1].plot(*zip(*pts), marker="o", label=f"{kind} radius error (%)")
    for kind, key in (("cylinder", "axis_deg"), ("cone", "half_angle_deg"), ("plane", "normal_deg")):
        pts = [(s["noise"] * 100, s.get(key + "_median")) for s in clean if s["kind"] == kind]
        pts = [(a, b) for a, b in pts if b is not None]
        if pts:
            axes[1].plot(*zip(*pts), marker="s", ls="--", label=f"{kind} {key.replace('_deg', '')} error (deg)")
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("noise (% of object size)")
    axes[1].set_ylabel("median error")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(outdir / "accuracy.png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/accuracy")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--points", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", default="0.001,0.002,0.005,0.01", help="noise levels (fractions of size)")
    ap.add_argument("--outliers", default="0.1,0.2", help="outlier fractions (at the second noise level)")
    ap.add_argument("--no-corner", action="store_true")
    args = ap.parse_args(argv)
    outdir = Path(args.output)
    outdir.mkdir(parents=True, exist_ok=True)
    noises = [float(v) for v in args.noise.split(",")]
    outls = [float(v) for v in args.outliers.split(",") if v]
    noise0 = noises[1] if len(noises) > 1 else noises[0]
    kinds = CLASSES + list(SHAPES)
    t0 = time.perf_counter()
    rows = []
    for nz in noises:
        rows += run_condition(kinds, nz, 0.0, args.trials, args.points, args.seed)
    for of in outls:
        rows += run_condition(kinds, noise0, of, args.trials, args.points, args.seed)
    summary = summarise(rows)
    torus_rows = []
    for nz in noises:
        torus_rows += run_torus(nz, 0.0, args.trials, args.points, args.seed)
    for of in outls:
        torus_rows += run_torus(noise0, of, args.trials, args.points, args.seed)
    corner = None if args.no_corner else corner_reduction(args.seed)
    doc = {"format": "worldmodel-accuracy", "version": 1,
           "command": " ".join(["python", "benchmarks/accuracy.py", *(argv if argv is not None else sys.argv[1:])]),
           "machine": {"python": platform.python_version(), "platform": platform.platform(),
                       "processor": platform.processor()},
           "points_per_patch": args.points, "trials": args.trials, "seconds": time.perf_counter() - t0,
           "summary": summary, "torus": summarise(torus_rows), "corner": corner}
    write_text(outdir / "accuracy.json", json.dumps(doc, indent=1) + "\n")
    plot(summary, rows, outdir, noise0)
    print(f"{outdir}/accuracy.json, confusion.png, accuracy.png ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
