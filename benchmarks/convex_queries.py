"""Dobkin-Kirkpatrick hierarchy queries against brute force, n = 10^3 ... 10^6 hull vertices.

Usage: ``python benchmarks/convex_queries.py [OUT_DIR] [--sizes 1000,10000,100000,1000000]
[--queries N] [--brute-queries N] [--seed S]`` (default ``out/benchmarks/convex/``).

Points are drawn on an ellipsoid (semi-axes 1, 2, 3), so every point is a hull vertex. For
each n it measures the Qhull hull and the hierarchy build, then per query: vertices visited
and microseconds for ``extreme_vertex`` (brute force: numpy argmax of ``V @ d``) and
``contains`` (brute force: the point against every face plane), checking every hierarchy
answer against brute force. It fits ``visits = a + b log2 n`` and writes
``OUT_DIR/convex_queries.json`` and ``OUT_DIR/convex_queries.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from worldmodel.atomic import atomic_path, write_text
from worldmodel.convex import ConvexHierarchy, convex_hull
from worldmodel.progress import progress

AXES = np.array([1.0, 2.0, 3.0])


def ellipsoid_points(n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * AXES


def _per_query_us(fn, items) -> float:
    t = time.perf_counter()
    for x in items:
        fn(x)
    return (time.perf_counter() - t) / len(items) * 1e6


def measure(n: int, queries: int, brute_queries: int, rng: np.random.Generator) -> dict:
    pts = ellipsoid_points(n, rng)
    t = time.perf_counter()
    poly = convex_hull(pts)
    hull_s = time.perf_counter() - t
    hier = ConvexHierarchy(poly)
    v = poly.vertices
    normals, offsets = poly.face_planes()
    tol = 1e-9 * poly.scale

    dirs = rng.normal(size=(queries, 3))
    # query points: uniform in the bounding box enlarged by 10 %, about half inside
    pts_q = rng.uniform(-1.1, 1.1, size=(queries, 3)) * AXES
    ext = [hier.extreme_vertex(d) for d in dirs]
    con = [hier.contains(q) for q in pts_q]
    ext_us = _per_query_us(hier.extreme_vertex, dirs)
    con_us = _per_query_us(hier.contains, pts_q)

    nb = min(brute_queries, queries)
    ext_brute_us = _per_query_us(lambda d: int(np.argmax(v @ d)), dirs[:nb])
    con_brute_us = _per_query_us(lambda q: bool(np.max(normals @ q - offsets) <= tol), pts_q[:nb])
    # correctness of every hierarchy answer (brute force vectorised over the queries)
    best = (dirs @ v.T).max(axis=1) if n <= 100_000 else np.array([np.max(v @ d) for d in dirs])
    got = np.einsum("ij,ij->i", v[[i for i, _ in ext]], dirs)
    ext_wrong = int(np.sum(got < best - 1e-12 * np.abs(best).max()))
    signed = np.array([np.max(normals @ q - offsets) for q in pts_q])
    clear = np.abs(signed) > 1e-6 * poly.scale
    inside = np.array([c for c, _ in con])
    con_wrong = int(np.sum(inside[clear] != (signed[clear] <= 0)))
    ev = np.array([k for _, k in ext])
    cv = np.array([k for _, k in con])
    return {
        "n": n, "hull_vertices": poly.n_vertices, "hull_faces": poly.n_faces,
        "hull_seconds": hull_s, "build_seconds": hier.build_seconds,
        "levels": len(hier.levels), "total_level_vertices": hier.stats()["total_vertices"],
        "extreme": {"visits_mean": float(ev.mean()), "visits_max": int(ev.max()), "us": ext_us,
                    "brute_us": ext_brute_us, "wrong": ext_wrong},
        "contains": {"visits_mean": float(cv.mean()), "visits_max": int(cv.max()), "us": con_us,
                     "brute_us": con_brute_us, "wrong": con_wrong,
                     "inside_fraction": float(inside.mean())},
    }


def fit_slope(rows: list[dict], key: str) -> dict:
    x = np.log2([r["hull_vertices"] for r in rows])
    y = np.array([r[key]["visits_mean"] for r in rows])
    b, a = np.polyfit(x, y, 1)
    return {"visits_per_doubling": float(b), "intercept": float(a)}


def plot(rows: list[dict], fits: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["hull_vertices"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for key, colour in (("extreme", "C0"), ("contains", "C1")):
        y = [r[key]["visits_mean"] for r in rows]
        ax1.plot(n, y, "o", color=colour, label=f"{key} (mean)")
        ax1.plot(n, [r[key]["visits_max"] for r in rows], "x", color=colour, alpha=0.6, label=f"{key} (max)")
        f = fits[key]
        xs = np.geomspace(n.min(), n.max(), 50)
        ax1.plot(xs, f["intercept"] + f["visits_per_doubling"] * np.log2(xs), "-", color=colour,
                 label=f"fit {f['visits_per_doubling']:.2f} per doubling")
        ax2.loglog(n, [r[key]["us"] for r in rows], "o-", color=colour, label=f"{key}: hierarchy")
        ax2.loglog(n, [r[key]["brute_us"] for r in rows], "s--", color=colour, label=f"{key}: brute force")
    ax1.set_xscale("log")
    ax1.set_xlabel("hull vertices n")
    ax1.set_ylabel("vertices visited per query")
    ax1.set_title("visits grow like log n")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("hull vertices n")
    ax2.set_ylabel("microseconds per query")
    ax2.set_title("time per query")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/benchmarks/convex")
    ap.add_argument("--sizes", default="1000,10000,100000,1000000")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--brute-queries", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    rng = np.random.default_rng(args.seed)
    # compile the kernels outside the measurements
    warm = ConvexHierarchy(convex_hull(ellipsoid_points(200, rng)))
    warm.extreme_vertex([1.0, 0, 0])
    warm.contains([0.0, 0, 0])
    rows = []
    for n in progress(sizes, desc="sizes"):
        rows.append(measure(n, args.queries, args.brute_queries, rng))
        r = rows[-1]
        print(f"n={r['hull_vertices']}: hull {r['hull_seconds']:.2f} s, build {r['build_seconds']:.2f} s, "
              f"{r['levels']} levels; extreme {r['extreme']['visits_mean']:.1f} visits "
              f"{r['extreme']['us']:.1f} us (brute {r['extreme']['brute_us']:.1f} us); contains "
              f"{r['contains']['visits_mean']:.1f} visits {r['contains']['us']:.1f} us "
              f"(brute {r['contains']['brute_us']:.1f} us)", flush=True)
    fits = {k: fit_slope(rows, k) for k in ("extreme", "contains")}
    result = {
        "format": "worldmodel-bench-convex-queries", "version": 1, "seed": args.seed,
        "shape": {"ellipsoid_semi_axes": AXES.tolist()}, "queries": args.queries,
        "brute_queries": args.brute_queries,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "numpy": np.__version__},
        "sizes": rows, "fits": fits,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "convex_queries.json", json.dumps(result, indent=1) + "\n")
    plot(rows, fits, out / "convex_queries.png")
    print(json.dumps(fits, indent=1))
    print(f"wrote {out / 'convex_queries.json'} and {out / 'convex_queries.png'}")


if __name__ == "__main__":
    main()
