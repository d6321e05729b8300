"""Arm planning speed on the compiled checker, side by side: main's pipeline, certified
motion checks, compiled shortcutting, and VAMP (optional) on the same Panda problems.

The scene, its automatically fitted model, the robot and the start/goal problems are those of
``worldmodel bench SCENE --robot panda`` with the same seed (``planning.bench``: problems free
in every representation and outside the true solids, most with a blocked straight line).
Every problem is planned ``--runs`` times with RRTConnect in each mode, the modes taking turns
run by run (so machine load falls on all of them alike), each run starting OMPL's seed
stream afresh (:func:`planning.planner.restart_ompl_stream`):

- ``main``: dense motion checks, OMPL's ``simplifySolution`` (what main does);
- ``certified``: certified motion checks (conservative advancement), OMPL's simplification;
- ``compiled``: dense motion checks, compiled shortcutting;
- ``certified+compiled``: both (the planner's default on the fast checker).

Every solved path is re-checked at 1 mm steps against the raw triangulated scan and against
the model (:func:`planning.validate.check_path`).

VAMP (``pip install worldmodel[vamp]``, the ``vamp-planner`` sdist) gets the same fitted
model as its primitives, in the Panda's base frame: spheres as spheres; boxes, residual
boxes, bounded planes (each convex prism piece), convex hulls, cones, ellipsoids, torus
sectors and quadric patch triangles as the oriented box around the piece in its own frame
(a superset of it); cylinders as cylinders; a plane without extent as a 20 m slab; every
piece grown by its certified margin (a sphere's radius, a box's half sizes). Its RRT-Connect
and simplification run on the same starts and goals; its times are its own (``nanoseconds``
of the planning and simplification results). Skipped, with the reason, when ``vamp`` cannot
be imported.

``--robot sphere:0.05`` plans the sphere robot's problems instead (no VAMP). Writes
``-o FILE`` (JSON) and prints a table::

    .venv/bin/python benchmarks/vamp_compare.py --problems 3 --runs 2 -o out/bench/vamp_compare.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

MODES = {
    "main": {"motion_check": "dense", "simplifier": "ompl"},
    "certified": {"motion_check": "certified", "simplifier": "ompl"},
    "compiled": {"motion_check": "dense", "simplifier": "compiled"},
    "certified+compiled": {"motion_check": "certified", "simplifier": "compiled"},
}


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def vamp_environment(vamp: Any, checker: Any, base: np.ndarray) -> tuple[Any, dict[str, int]]:
    """The fast checker's pieces as VAMP primitives in the robot base frame (module doc)."""
    from scipy.spatial.transform import Rotation

    from worldmodel.pieces import piece_solid_vertices

    inv = np.linalg.inv(base)
    rot_b, off_b = inv[:3, :3], inv[:3, 3]
    env = vamp.Environment()
    counts: dict[str, int] = {}

    def add(kind: str) -> None:
        counts[kind] = counts.get(kind, 0) + 1

    def cuboid(center: np.ndarray, rotation: np.ndarray, half: np.ndarray, m: float) -> None:
        r = rot_b @ rotation
        c = rot_b @ center + off_b
        euler = Rotation.from_matrix(r).as_euler("xyz")
        env.add_cuboid(vamp.Cuboid(c.tolist(), euler.tolist(), (np.asarray(half) + m).tolist()))

    def obb(vertices: np.ndarray, rotation: np.ndarray, m: float) -> None:
        local = vertices @ rotation  # coordinates in the piece's frame
        lo, hi = local.min(axis=0), local.max(axis=0)
        cuboid(rotation @ (0.5 * (lo + hi)), rotation, 0.5 * (hi - lo), m)

    for piece in checker.pieces:
        p, m = piece.params, float(piece.margin)
        if piece.kind == "sphere":
            env.add_sphere(vamp.Sphere((rot_b @ p["center"] + off_b).tolist(), float(p["radius"]) + m))
            add("sphere")
        elif piece.kind == "box":
            cuboid(np.asarray(p["center"]), np.asarray(p["rotation"]), np.asarray(p["half"]), m)
            add("cuboid")
        elif piece.kind == "cylinder":
            axis = np.asarray(p["rotation"])[:, 2]
            c = np.asarray(p["center"])
            a, b = c - axis * p["half_height"], c + axis * p["half_height"]
            env.add_cylinder(vamp.Cylinder((rot_b @ a + off_b).tolist(), (rot_b @ b + off_b).tolist(),
                                           float(p["radius"]) + m))
            add("cylinder")
        elif piece.kind == "halfspace":
            n = np.asarray(p["normal"], float)
            rot = _frame_with_z(n)
            # the slab: 10 m behind the plane, 20 m wide
            cuboid(n * (p["offset"] - 10.0), rot, np.array([10.0, 10.0, 10.0]), m)
            add("halfspace slab")
        elif piece.kind == "mesh":
            v = np.asarray(p["vertices"])[np.asarray(p["faces"])].reshape(-1, 3)
            obb(v, np.eye(3), m)
            add("mesh box")
        else:  # prism, polytope, cone, ellipsoid, torus: the box around it in its own frame
            rotation = np.asarray(p.get("rotation", np.eye(3)))
            obb(piece_solid_vertices(piece), rotation, m)
            add(f"{piece.kind} box")
    return env, counts


def _frame_with_z(n: np.ndarray) -> np.ndarray:
    from worldmodel.primitives import orthonormal_frame

    return orthonormal_frame(n / np.linalg.norm(n))


def run_vamp(problems: list, checker: Any, base: np.ndarray, runs: int, quiet: bool) -> dict[str, Any]:
    try:
        import vamp  # noqa: F401
    except Exception as e:  # not installed, or its compiled module does not load
        reason = f"VAMP skipped: cannot import vamp ({e.__class__.__name__}: {e}); install worldmodel[vamp]"
        _say(reason, quiet)
        return {"skipped": reason}
    import vamp

    env, counts = vamp_environment(vamp, checker, base)
    module, planner_func, plan_settings, simp_settings = vamp.configure_robot_and_planner_with_kwargs("panda", "rrtc")
    rows = []
    for i, prob in enumerate(problems):
        for run in range(runs):
            sampler = module.halton()
            sampler.skip(run * 1000)
            r = planner_func(np.asarray(prob.start), np.asarray(prob.goal), env, plan_settings, sampler)
            solved = bool(r.path)
            simp_ns = 0
            if solved:
                s = module.simplify(r.path, env, simp_settings, sampler)
                simp_ns = int(s.nanoseconds)
            rows.append({"problem": i, "run": run, "solved": solved, "plan_seconds": r.nanoseconds * 1e-9,
                         "seconds": (r.nanoseconds + simp_ns) * 1e-9})
    return {"primitives": counts, "runs": rows}


def profile(robot: Any, fast: Any, problems: list, seed: int, time_limit: float) -> dict[str, Any]:
    """Where main's plan + simplify spends its time (cProfile over one run of every problem):
    the compiled checks (``fused_check``: kinematics, self-collision and distances), the
    Python callbacks around them, OMPL itself (the rest), for solve and simplification; and
    per state, the compiled check split into kinematics + self-collision (the same program
    on an empty model) and distances."""
    import cProfile
    import pstats

    from planning.collision import FastChecker
    from planning.kernels import fused_check
    from planning.planner import plan, restart_ompl_stream

    out: dict[str, Any] = {}
    for phase in ("solve", "simplify"):
        pr = cProfile.Profile()
        wall = 0.0
        for prob in problems:
            restart_ompl_stream(seed, 0)
            if phase == "solve":
                pr.enable()
                r = plan(robot, fast, prob.start, prob.goal, time_limit=time_limit, seed=seed, simplify=False,
                         **MODES["main"])
                pr.disable()
                wall += r.plan_seconds
            else:
                r = plan(robot, fast, prob.start, prob.goal, time_limit=time_limit, seed=seed, simplify=False,
                         **MODES["main"])
                restart_ompl_stream(seed, 0)
                pr.enable()
                r2 = plan(robot, fast, prob.start, prob.goal, time_limit=time_limit, seed=seed, **MODES["main"])
                pr.disable()
                wall += r2.simplify_seconds
        st = pstats.Stats(pr).stats  # type: ignore[attr-defined]
        total = sum(v[2] for v in st.values())
        compiled = sum(v[2] for k, v in st.items() if k[2] == "fused_check")
        python = sum(v[2] for k, v in st.items() if k[2] != "fused_check" and ("planning" in k[0]))
        out[phase] = {"profiled_seconds": total, "compiled_checks": compiled, "python_callbacks": python - 0.0,
                      "wall_seconds": wall}
    # per state: kinematics + self-collision vs distances
    qs = robot.random_configurations(np.random.default_rng(seed), 3000)
    fb, ib = fast._program(robot)
    fb0, ib0 = FastChecker([])._program(robot)
    for prog in ((fb, ib), (fb0, ib0)):
        fused_check(qs[0], qs[0], 0.0, prog[0], prog[1], 0.0, False)
    times = []
    for prog in ((fb, ib), (fb0, ib0)):
        t0 = time.perf_counter()
        for q in qs:
            fused_check(q, q, 0.0, prog[0], prog[1], 0.0, False)
        times.append((time.perf_counter() - t0) / len(qs) * 1e6)
    out["per_state_us"] = {"total": times[0], "kinematics_self_collision_call": times[1],
                           "distances": times[0] - times[1]}
    return out


def run(scene_name: str, problems_n: int, runs: int, seed: int, time_limit: float, quiet: bool,
        robot_spec: str = "panda") -> dict[str, Any]:
    from planning.bench.problems import make_problems
    from planning.bench.results import machine_info
    from planning.bench.scenes import bench_robot, build_representations, load_bench_scene
    from planning.collision.screened import ScreenedMesh, TruthScene
    from planning.planner import plan, restart_ompl_stream, seed_ompl
    from planning.validate import VALIDATION_STEP, check_path

    load0 = os.getloadavg()
    _say(f"loading {scene_name} and fitting its model ...", quiet)
    scene = load_bench_scene(scene_name, seed)
    robot = bench_robot(robot_spec, scene)
    checkers = build_representations(scene)
    truth = TruthScene(scene.sim) if scene.sim is not None else None
    problems = make_problems(checkers, robot, problems_n, seed, truth=truth)
    fast = checkers["model_fast"]
    screen = ScreenedMesh(checkers["raw_mesh"], scene.vertices, scene.faces, robot)
    seed_ompl(seed)
    # compile / load every kernel before the clock
    for mode in MODES.values():
        plan(robot, fast, problems[0].start, problems[0].goal, time_limit=time_limit, seed=seed, **mode)
    records = []
    for i, prob in enumerate(problems):
        for run_i in range(runs):
            for name, mode in MODES.items():
                restart_ompl_stream(seed, run_i)
                r = plan(robot, fast, prob.start, prob.goal, time_limit=time_limit, seed=seed, **mode)
                rec = {"problem": i, "run": run_i, "mode": name, "solved": bool(r.exact),
                       "plan_seconds": r.plan_seconds, "simplify_seconds": r.simplify_seconds, "seconds": r.seconds,
                       "motion_checks": r.motion_checks, "validity_checks": r.validity_checks,
                       "path_length": r.path_length if r.exact else None, "waypoints": len(r.states)}
                if r.exact:
                    rec["valid_vs_raw"] = bool(check_path(robot, screen, r.states, step=VALIDATION_STEP,
                                                          distances=False).valid)
                    rec["valid_vs_model"] = bool(check_path(robot, fast, r.states, step=VALIDATION_STEP,
                                                            distances=False).valid)
                records.append(rec)
            _say(f"problem {i + 1}/{len(problems)} run {run_i + 1}/{runs} done", quiet)
    vamp_result = (run_vamp(problems, fast, np.asarray(robot.base), runs, quiet) if robot_spec == "panda"
                   else {"skipped": f"VAMP skipped: its robots are arms, not {robot_spec}"})
    _say("profiling main's pipeline ...", quiet)
    prof = profile(robot, fast, problems, seed, time_limit)
    return {"format": "worldmodel-vamp-compare", "version": 1, "scene": scene_name, "robot": robot_spec, "seed": seed,
            "planner": "RRTConnect", "time_limit": time_limit, "machine": machine_info(),
            "load_average": [list(load0), list(os.getloadavg())],
            "problems": [p.to_dict() for p in problems], "records": records, "vamp": vamp_result,
            "profile": prof}


def summary(res: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for name in MODES:
        rs = [r for r in res["records"] if r["mode"] == name]
        ok = [r for r in rs if r["solved"]]
        rows.append({"mode": name, "runs": len(rs), "success": len(ok) / max(len(rs), 1),
                     "solve_ms": 1e3 * float(np.median([r["plan_seconds"] for r in rs])),
                     "total_ms": 1e3 * float(np.median([r["seconds"] for r in rs])),
                     "motions": float(np.median([r["motion_checks"] for r in rs])),
                     "states": float(np.median([r["validity_checks"] for r in rs])),
                     "length": float(np.median([r["path_length"] for r in ok])) if ok else None,
                     "valid_raw": float(np.mean([r["valid_vs_raw"] for r in ok])) if ok else None,
                     "valid_model": float(np.mean([r["valid_vs_model"] for r in ok])) if ok else None})
    v = res["vamp"]
    if "runs" in v:
        vr = v["runs"]
        rows.append({"mode": "vamp rrtc", "runs": len(vr), "success": float(np.mean([r["solved"] for r in vr])),
                     "solve_ms": 1e3 * float(np.median([r["plan_seconds"] for r in vr])),
                     "total_ms": 1e3 * float(np.median([r["seconds"] for r in vr])),
                     "motions": None, "states": None, "length": None, "valid_raw": None, "valid_model": None})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="corner")
    ap.add_argument("--robot", default="panda", help="robot spec (VAMP runs for the Panda only)")
    ap.add_argument("--problems", type=int, default=3)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=10.0, help="planning time limit per run, seconds")
    ap.add_argument("-o", "--output", default="out/bench/vamp_compare.json")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    res = run(args.scene, args.problems, args.runs, args.seed, args.time, args.quiet, args.robot)
    rows = summary(res)
    res["summary"] = rows
    from worldmodel.atomic import write_text

    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, json.dumps(res, indent=1) + "\n")
    base = rows[0]
    print(f"{args.scene}, {args.robot}, RRTConnect, {len(res['problems'])} problems x {args.runs} runs, "
          f"load average {res['load_average'][0][0]:.1f} -> {res['load_average'][1][0]:.1f}, "
          f"{time.perf_counter() - t0:.0f} s")
    print(f"{'mode':<20} {'solve ms':>9} {'+simplify ms':>13} {'x main':>7} {'success':>8} {'motions':>8} "
          f"{'states':>8} {'length':>7} {'valid raw/model':>16}")
    for r in rows:
        def f(v, fmt):
            return "-" if v is None else format(v, fmt)
        print(f"{r['mode']:<20} {r['solve_ms']:>9.2f} {r['total_ms']:>13.2f} {base['total_ms'] / r['total_ms']:>6.1f}x "
              f"{r['success']:>8.2f} {f(r['motions'], '.0f'):>8} {f(r['states'], '.0f'):>8} {f(r['length'], '.2f'):>7} "
              f"{f(r['valid_raw'], '.2f'):>7} / {f(r['valid_model'], '.2f'):<7}")
    pr = res["profile"]
    for phase in ("solve", "simplify"):
        p = pr[phase]
        t = p["profiled_seconds"]
        print(f"main, {phase}: compiled checks {p['compiled_checks'] / t:.0%}, Python callbacks "
              f"{p['python_callbacks'] / t:.0%}, OMPL and the rest {(t - p['compiled_checks'] - p['python_callbacks']) / t:.0%}"
              f" of {1e3 * t:.0f} ms profiled")
    ps = pr["per_state_us"]
    print(f"per state: {ps['total']:.1f} us = kinematics, self-collision and the call {ps['kinematics_self_collision_call']:.1f}"
          f" us + distances {ps['distances']:.1f} us")
    if "skipped" in res["vamp"]:
        print(res["vamp"]["skipped"])
    else:
        ours = rows[3]["total_ms"]
        vamp_row = rows[-1]
        print(f"certified+compiled / VAMP (plan + simplify medians): {ours / vamp_row['total_ms']:.1f}x")


if __name__ == "__main__":
    main()
