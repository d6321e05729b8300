"""Planning time on the corner scene, every representation side by side.

For the sphere robot and the Panda, ``--problems`` seeded start/goal pairs that are valid in
every representation and whose straight motion is blocked on the model are planned with
RRTConnect on: the model through the compiled fast path (``model-fast``), the model through
FCL (``model-fcl``), the raw triangulated scan (``raw_mesh``) and an occupancy octree
(``octree``). The representations take turns problem by problem, so a change of machine load
falls on all of them alike. Reports per representation the median and p90 of the planning
time (``plan_seconds``, OMPL's ``solve``) and of the total with path simplification, the
success rate and the validity checks per second.

Writes ``DIR/planning_cost.json``::

    .venv/bin/python benchmarks/planning_cost.py -o out/bench --problems 5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _problems(robot, reps, rng, n, min_distance, attempts=20000):
    """``n`` (start, goal) pairs valid everywhere, at least ``min_distance`` apart (the
    robot's configuration metric), the straight motion between them blocked on the model."""
    valid = {name: rep.validity_checker(robot) for name, rep in reps.items()}
    fast = reps["model-fast"]
    res = 0.01
    out = []
    for _ in range(attempts):
        if len(out) == n:
            break
        a, b = robot.random_configurations(rng, 2)
        if robot.distance(a, b) < min_distance or not all(v(a) and v(b) for v in valid.values()):
            continue
        if fast.motion_valid(robot, a, b, res)[0]:
            continue
        out.append((a, b))
    return out


def _stats(x):
    x = np.asarray(x, dtype=float)
    if len(x) == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))}


def run(out_dir: Path, problems: int, seed: int, time_limit: float) -> dict:
    from _corner import corner_setup

    from planning.planner import plan

    sim, reps, robots, machine = corner_setup(seed)
    # How far apart each robot's start and goal are, in its configuration-space metric.
    min_distances = {"sphere:0.05": 1.5, "panda": 2.0}
    results = {"format": "worldmodel-planning-cost", "version": 1, "scene": "corner", "seed": seed,
               "planner": "RRTConnect", "time_limit": time_limit,
               "machine": machine, "robots": {}}
    for rname, robot in robots.items():
        min_distance = min_distances[rname]
        pairs = _problems(robot, reps, np.random.default_rng(seed), problems, min_distance)
        runs = {name: [] for name in reps}
        for i, (a, b) in enumerate(pairs):
            for name, rep in reps.items():
                t0 = time.perf_counter()
                r = plan(robot, rep, a, b, time_limit=time_limit, seed=seed + i)
                wall = time.perf_counter() - t0
                runs[name].append({"solved": r.solved and r.exact, "plan_seconds": r.plan_seconds,
                                   "seconds": r.seconds, "wall_seconds": wall, "checks": r.validity_checks})
        row = {}
        for name, rs in runs.items():
            ok = [r for r in rs if r["solved"]]
            row[name] = {"problems": len(rs), "success_rate": len(ok) / max(len(rs), 1),
                         "plan_seconds": _stats([r["plan_seconds"] for r in rs]),
                         "seconds": _stats([r["seconds"] for r in rs]),
                         "checks_per_second": _stats([r["checks"] / max(r["plan_seconds"], 1e-9) for r in rs]),
                         "runs": rs}
        results["robots"][rname] = row
    out_dir.mkdir(parents=True, exist_ok=True)
    from worldmodel.atomic import write_text

    write_text(out_dir / "planning_cost.json", json.dumps(results, indent=1) + "\n")
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/bench")
    ap.add_argument("--problems", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=20.0, help="planning time limit per run, seconds")
    args = ap.parse_args()
    res = run(Path(args.output), args.problems, args.seed, args.time)
    print(f"corner scene, RRTConnect, {args.problems} problems per robot, limit {args.time:g} s")
    for rname, row in res["robots"].items():
        print(f"\n{rname}")
        print(f"{'representation':<12} {'plan s (median / p90)':>24} {'with simplify':>16} {'solved':>7} "
              f"{'checks/s':>10}")
        for name, r in row.items():
            p, s = r["plan_seconds"], r["seconds"]
            if p["median"] is None:
                print(f"{name:<12} {'no problems':>24}")
                continue
            print(f"{name:<12} {p['median']:>11.4f} / {p['p90']:<10.4f} {s['median']:>14.4f} "
                  f"{r['success_rate']:>7.0%} {r['checks_per_second']['median']:>10.0f}")


if __name__ == "__main__":
    main()
