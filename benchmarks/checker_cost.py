"""Collision cost per validity query on the corner scene, every representation side by side.

For the sphere robot and the Panda, the same seeded configurations (half near surfaces,
half anywhere in the workspace) are checked in a tight loop against: the model through FCL
(``model-fcl``), the model through the compiled fast path (``model-fast``), the raw
triangulated scan (``raw_mesh``, one BVH) and an occupancy octree (``octree``). Two costs
per query, in microseconds (median and p90 of per-query times):

- ``geometry_us``: the collision query alone, robot poses precomputed
  (``prepare`` / ``collide_prepared``);
- ``validity_us``: what the planner pays per state: bounds, self-collision, the robot's
  kinematics and the query (``validity_checker``).

Writes ``DIR/checker_cost.json`` and ``DIR/checker_cost.png``::

    .venv/bin/python benchmarks/checker_cost.py -o out/bench
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _near_surface(sim, robot, rng, n):
    """Configurations whose robot reference point sits near scanned surfaces."""
    pts = sim.scan.points[rng.integers(0, len(sim.scan.points), n)]
    return pts + rng.normal(scale=0.1, size=pts.shape)


def _configurations(sim, robot, rng, n):
    if robot.space == "realvector" and robot.dof == 3:
        near = _near_surface(sim, robot, rng, 4 * n)
        near = near[np.all((near >= robot.lower) & (near <= robot.upper), axis=1)][: n // 2]
        free = rng.uniform(robot.lower, robot.upper, size=(n - n // 2, 3))
        return np.vstack([near, free])
    return robot.random_configurations(rng, n)


def _time(fn, n):
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        out[i] = time.perf_counter_ns() - t0
    return out / 1000.0


def run(out_dir: Path, n: int, seed: int) -> dict:
    from _corner import corner_setup

    sim, reps, robots, machine = corner_setup(seed)
    results = {"format": "worldmodel-checker-cost", "version": 1, "scene": "corner", "queries": n, "seed": seed,
               "machine": machine,
               "representations": {k: r.size_stats() for k, r in reps.items()}, "robots": {}}
    for rname, robot in robots.items():
        rng = np.random.default_rng(seed)
        qs = _configurations(sim, robot, rng, n)
        row = {}
        for name, rep in reps.items():
            valid = rep.validity_checker(robot)
            valid(qs[0])  # per-robot set-up and compilation outside the clock
            prepared = rep.prepare(robot, qs)
            hits = np.array([rep.collide_prepared(robot, prepared, i) for i in range(n)])
            # the lambdas are called inside this iteration (B023 does not apply)
            g = _time(lambda i: rep.collide_prepared(robot, prepared, i), n)  # noqa: B023
            vt = _time(lambda i: valid(qs[i]), n)  # noqa: B023
            row[name] = {"geometry_us": {"median": float(np.median(g)), "p90": float(np.percentile(g, 90))},
                         "validity_us": {"median": float(np.median(vt)), "p90": float(np.percentile(vt, 90))},
                         "collision_fraction": float(hits.mean())}
        results["robots"][rname] = row
    out_dir.mkdir(parents=True, exist_ok=True)
    from worldmodel.atomic import atomic_path, write_text

    write_text(out_dir / "checker_cost.json", json.dumps(results, indent=1) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(robots), figsize=(5 * len(robots), 4))
    for ax, (rname, row) in zip(np.atleast_1d(axes), results["robots"].items()):
        names = list(row)
        x = np.arange(len(names))
        ax.bar(x - 0.2, [row[k]["geometry_us"]["median"] for k in names], 0.4, label="query only")
        ax.bar(x + 0.2, [row[k]["validity_us"]["median"] for k in names], 0.4, label="validity (with FK)")
        ax.set_xticks(x, names, rotation=20)
        ax.set_yscale("log")
        ax.set_ylabel("us per query (median)")
        ax.set_title(f"corner scene, {rname}")
        ax.legend()
    fig.tight_layout()
    with atomic_path(out_dir / "checker_cost.png") as tmp:
        fig.savefig(tmp, dpi=120)
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/bench")
    ap.add_argument("-n", "--queries", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    res = run(Path(args.output), args.queries, args.seed)
    print(f"corner scene, {args.queries} queries per representation (median / p90 us)")
    for rname, row in res["robots"].items():
        print(f"\n{rname}")
        print(f"{'representation':<12} {'query only':>18} {'validity (with FK)':>20} {'colliding':>10}")
        for name, r in row.items():
            g, v = r["geometry_us"], r["validity_us"]
            print(f"{name:<12} {g['median']:>8.2f} / {g['p90']:<8.2f} {v['median']:>9.2f} / {v['p90']:<9.2f}"
                  f" {r['collision_fraction']:>9.1%}")
        raw = row["raw_mesh"]
        for name in ("model-fast", "model-fcl"):
            r = row[name]
            print(f"raw_mesh / {name}: query {raw['geometry_us']['median'] / r['geometry_us']['median']:.1f}x, "
                  f"validity {raw['validity_us']['median'] / r['validity_us']['median']:.1f}x (median), "
                  f"{raw['validity_us']['p90'] / r['validity_us']['p90']:.1f}x (p90)")
    for name, s in res["representations"].items():
        print(f"{name}: {s['primitives']} primitives, {s['triangles']} triangles, "
              f"{s['memory_bytes'] / 1e6:.3f} MB, built in {s['build_seconds']:.3f} s")


if __name__ == "__main__":
    main()
