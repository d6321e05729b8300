"""Plan times of this checkout beside another one's (main), on the same problems, in one run.

The scene, its fitted model, the robot and the start/goal problems are built once, here, as
``worldmodel bench SCENE --robot ROBOT`` builds them (same seed), and pickled (the model, the
robot spec and its bounds, the problems: only data that both checkouts read alike). Worker
processes then plan every problem ``--runs`` times with ``plan()``'s defaults (RRTConnect on
the compiled checker, OMPL's seed stream restarted per run), each worker importing
``planning`` from one checkout (``PYTHONPATH``); the checkouts take turns, ``--rounds``
workers each, so machine load falls on both alike. Every solved path (of either checkout)
is re-checked here at 1 mm steps against the raw triangulated scan and against the model
(:func:`planning.validate.check_path`). Prints medians per checkout and their ratio and writes
``-o FILE`` (JSON)::

    git clone -q /work/main /tmp/main   # or: git worktree add /tmp/main main
    .venv/bin/python benchmarks/vamp_side_by_side.py --baseline /tmp/main --robot panda \\
        --problems 3 --runs 2 --rounds 3 -o out/bench/side_by_side-panda.json

``--engine compiled`` plans this checkout's runs with ``plan(..., engine="compiled")`` (the
compiled RRT-Connect); ``--baseline .`` then compares the two engines of one checkout.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent.parent


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def prepare(scene_name: str, robot_spec: str, problems_n: int, seed: int, path: Path) -> dict[str, Any]:
    """Build the scene, model, robot and problems; pickle what the workers need to ``path``."""
    from planning.bench.problems import make_problems
    from planning.bench.scenes import bench_robot, build_representations, load_bench_scene
    from planning.collision.screened import TruthScene

    scene = load_bench_scene(scene_name, seed)
    robot = bench_robot(robot_spec, scene)
    checkers = build_representations(scene)
    truth = TruthScene(scene.sim) if scene.sim is not None else None
    problems = make_problems(checkers, robot, problems_n, seed, truth=truth)
    arm = not robot_spec.startswith(("sphere", "box", "mesh"))
    base_arg = list(((scene.sim.info if scene.sim is not None else None) or {})["robot_base"]) if arm else None
    job = {"model": scene.model, "spec": robot_spec, "base_arg": base_arg, "base": np.asarray(robot.base).tolist(),
           "lower": np.asarray(robot.lower).tolist(), "upper": np.asarray(robot.upper).tolist(),
           "problems": [(list(p.start), list(p.goal)) for p in problems], "seed": seed}
    with open(path, "wb") as f:
        pickle.dump(job, f)
    return {"scene": scene, "robot": robot, "checkers": checkers, "problems": problems}


def worker(job_path: str, runs: int, time_limit: float, engine: str | None = None) -> None:
    """Plan the pickled problems with this process's ``planning``; JSON records on stdout."""
    import planning
    from planning.collision import FastChecker
    from planning.planner import plan, restart_ompl_stream, seed_ompl
    from planning.robots import make_robot

    with open(job_path, "rb") as f:
        job = pickle.load(f)
    spec = job["spec"]
    robot = make_robot(spec, base=job["base_arg"])
    if job["base_arg"] is None:
        robot = robot.with_bounds(job["lower"], job["upper"])
    if not np.allclose(np.asarray(robot.base), np.asarray(job["base"])):
        raise SystemExit(f"robot base {np.asarray(robot.base).tolist()} differs from the job's")
    fast = FastChecker(job["model"])
    seed = int(job["seed"])
    seed_ompl(seed)
    options = {"engine": engine} if engine else {}
    start, goal = job["problems"][0]
    plan(robot, fast, start, goal, time_limit=time_limit, seed=seed, **options)  # compile / load the kernels
    records = []
    for i, (start, goal) in enumerate(job["problems"]):
        for run_i in range(runs):
            restart_ompl_stream(seed, run_i)
            r = plan(robot, fast, start, goal, time_limit=time_limit, seed=seed, **options)
            records.append({"problem": i, "run": run_i, "solved": bool(r.exact), "plan_seconds": r.plan_seconds,
                            "simplify_seconds": r.simplify_seconds, "seconds": r.seconds,
                            "motion_checks": r.motion_checks, "validity_checks": r.validity_checks,
                            "path_length": r.path_length if r.exact else None, "states": r.states})
    json.dump({"planning": str(Path(planning.__file__).resolve().parent), "records": records}, sys.stdout)


def run_worker(tree: Path, job: Path, runs: int, time_limit: float, engine: str | None = None) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(job), "--runs", str(runs),
                          "--time", str(time_limit)] + (["--engine", engine] if engine else []),
                         env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"worker for {tree} failed:\n{out.stderr[-2000:]}")
    res = json.loads(out.stdout)
    if Path(res["planning"]) != (tree / "planning").resolve():
        raise SystemExit(f"worker for {tree} imported planning from {res['planning']}")
    return res


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in records if r["solved"]]
    med = (lambda key: float(np.median([r[key] for r in records])))  # noqa: E731
    return {"runs": len(records), "success": len(ok) / max(len(records), 1),
            "solve_ms": 1e3 * med("plan_seconds"), "total_ms": 1e3 * med("seconds"),
            "simplify_ms": 1e3 * med("simplify_seconds"), "motions": med("motion_checks"),
            "states": med("validity_checks"),
            "length": float(np.median([r["path_length"] for r in ok])) if ok else None,
            "valid_raw": float(np.mean([r["valid_vs_raw"] for r in ok])) if ok else None,
            "valid_model": float(np.mean([r["valid_vs_model"] for r in ok])) if ok else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="the other checkout (its planning/ and worldmodel/ are imported)")
    ap.add_argument("--scene", default="corner")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--problems", type=int, default=3)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=10.0, help="planning time limit per run, seconds")
    ap.add_argument("-o", "--output", default="out/bench/side_by_side.json")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--engine", help="plan()'s engine for this checkout (ompl or compiled; the baseline keeps "
                    "its default): with --baseline . this compares the engines")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker, args.runs, args.time, args.engine)
        return
    if not args.baseline:
        ap.error("--baseline DIR is required")
    from planning.collision.screened import ScreenedMesh
    from planning.validate import VALIDATION_STEP, check_path
    from worldmodel.atomic import write_text

    t0 = time.perf_counter()
    load0 = os.getloadavg()
    trees = {"baseline": Path(args.baseline).resolve(), "this": HERE}
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp) / "job.pkl"
        _say(f"building {args.scene} and its problems ...", args.quiet)
        built = prepare(args.scene, args.robot, args.problems, args.seed, job)
        records: dict[str, list] = {k: [] for k in trees}
        for rnd in range(args.rounds):
            for name, tree in trees.items():
                res = run_worker(tree, job, args.runs, args.time, args.engine if name == "this" else None)
                for r in res["records"]:
                    r["round"] = rnd
                records[name].extend(res["records"])
                _say(f"round {rnd + 1}/{args.rounds}: {name} done", args.quiet)
    robot, fast = built["robot"], built["checkers"]["model_fast"]
    screen = ScreenedMesh(built["checkers"]["raw_mesh"], built["scene"].vertices, built["scene"].faces, robot)
    for recs in records.values():
        for r in recs:
            if r["solved"]:
                r["valid_vs_raw"] = bool(check_path(robot, screen, r["states"], step=VALIDATION_STEP,
                                                    distances=False).valid)
                r["valid_vs_model"] = bool(check_path(robot, fast, r["states"], step=VALIDATION_STEP,
                                                      distances=False).valid)
    rows = {k: summarise(v) for k, v in records.items()}
    out = {"format": "worldmodel-side-by-side", "version": 1, "scene": args.scene, "robot": args.robot,
           "engine_this": args.engine,
           "seed": args.seed, "trees": {k: str(v) for k, v in trees.items()},
           "load_average": [list(load0), list(os.getloadavg())], "summary": rows, "records": records,
           "problems": [p.to_dict() for p in built["problems"]]}
    path = Path(args.output)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(out, indent=1) + "\n")
    print(f"{args.scene}, {args.robot}, {len(built['problems'])} problems x {args.runs} runs x {args.rounds} rounds, "
          f"load average {load0[0]:.1f} -> {os.getloadavg()[0]:.1f}, {time.perf_counter() - t0:.0f} s")
    print(f"{'tree':<9} {'solve ms':>9} {'+simplify ms':>13} {'success':>8} {'motions':>8} {'states':>8} "
          f"{'length':>7} {'valid raw/model':>16}")
    for name, r in rows.items():
        def f(v, fmt):
            return "-" if v is None else format(v, fmt)
        print(f"{name:<9} {r['solve_ms']:>9.2f} {r['total_ms']:>13.2f} {r['success']:>8.2f} {r['motions']:>8.0f} "
              f"{r['states']:>8.0f} {f(r['length'], '.2f'):>7} {f(r['valid_raw'], '.2f'):>7} / "
              f"{f(r['valid_model'], '.2f'):<7}")
    b, t = rows["baseline"], rows["this"]
    print(f"speed-up (baseline / this): solve {b['solve_ms'] / t['solve_ms']:.2f}x, "
          f"plan + simplify {b['total_ms'] / t['total_ms']:.2f}x")


if __name__ == "__main__":
    main()
