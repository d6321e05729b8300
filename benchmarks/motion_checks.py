"""Where the Panda's plan time goes on the compiled checker, and the advance motion check
against the dense one, on the problems of ``worldmodel bench SCENE --robot ROBOT``.

Three parts, all in one process on the same problems (the bench's: same scene, seed, start
and goal pairs):

- *Plans*: every problem planned ``--runs`` times with ``plan()``'s default (``auto``: the
  advance check, shortcuts on it) and with ``motion_check="dense"``, alternating; per mode the
  medians of OMPL's solve, the simplification, the total, the process time and the states
  evaluated. The two modes plan the same paths (the same verdicts); the script checks it.
- *Motions*: the motions OMPL asked the validator about in those plans, replayed through the
  dense check (``fused_check``) and the advance check (``advance_check``), valid and invalid
  ones apart: states evaluated and process time (the fastest of ``--repeats`` passes, so
  other processes' load does not enter).
- *Stages*: per motion, the state count's displacement bound; per state, the dense state
  check and the advance check's evaluation without distances (kinematics only).

    .venv/bin/python benchmarks/motion_checks.py --robot panda --runs 2 -o out/bench/motion_checks.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _best(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return float(best)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="corner")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--problems", type=int, default=3)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5, help="passes of each replay (the fastest is kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=5.0)
    ap.add_argument("-o", "--output", default="out/bench/motion_checks.json")
    args = ap.parse_args()

    import tempfile

    from vamp_side_by_side import prepare

    from planning import kernels as K
    from planning.planner import default_resolution, plan, restart_ompl_stream, seed_ompl
    from worldmodel.atomic import write_text

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        built = prepare(args.scene, args.robot, args.problems, args.seed, Path(tmp) / "job.pkl")
    robot, fast, problems = built["robot"], built["checkers"]["model_fast"], built["problems"]
    seed_ompl(args.seed)
    res = default_resolution(robot)
    fb, ib = fast.program(robot)
    motions: list[tuple[np.ndarray, np.ndarray]] = []
    dense_valid = fast.motion_valid

    def recording(robot_, a, b, r, c=0.0):
        motions.append((np.array(a), np.array(b)))
        return dense_valid(robot_, a, b, r, c)

    # warm: compile or load every kernel before the clock
    plan(robot, fast, problems[0].start, problems[0].goal, time_limit=args.time, seed=args.seed)
    records: dict[str, list[dict]] = {"auto": [], "dense": []}
    for i, p in enumerate(problems):
        for run in range(args.runs):
            for mode in ("auto", "dense"):
                restart_ompl_stream(args.seed, run)
                if mode == "dense":
                    fast.motion_valid = recording
                c0 = time.process_time()
                r = plan(robot, fast, p.start, p.goal, time_limit=args.time, seed=args.seed, motion_check=mode)
                cpu = time.process_time() - c0
                fast.motion_valid = dense_valid
                records[mode].append({"problem": i, "run": run, "solved": bool(r.exact), "solve_ms": 1e3 * r.plan_seconds,
                                      "simplify_ms": 1e3 * r.simplify_seconds, "total_ms": 1e3 * r.seconds,
                                      "cpu_ms": 1e3 * cpu, "states": r.validity_checks, "motions": r.motion_checks,
                                      "path": r.states})
    same = all(a["path"] == b["path"] for a, b in zip(records["auto"], records["dense"]))
    plans = {mode: {key: float(np.median([r[key] for r in rs])) for key in
                    ("solve_ms", "simplify_ms", "total_ms", "cpu_ms", "states", "motions")}
             | {"success": float(np.mean([r["solved"] for r in rs]))} for mode, rs in records.items()}

    verdict = [bool(K.fused_check(a, b, res, fb, ib, 0.0, True)[0]) for a, b in motions]
    replay = {}
    for kind in ("valid", "invalid"):
        sel = [m for m, v in zip(motions, verdict) if v == (kind == "valid")]
        dense = [K.fused_check(a, b, res, fb, ib, 0.0, True) for a, b in sel]
        adv = [K.advance_check(a, b, res, fb, ib, 0.0, False) for a, b in sel]
        assert all(x[0] == y[0] for x, y in zip(dense, adv)), "the advance check disagrees with the dense one"
        td = _best(lambda sel=sel: [K.fused_check(a, b, res, fb, ib, 0.0, True) for a, b in sel], args.repeats)
        ta = _best(lambda sel=sel: [K.advance_check(a, b, res, fb, ib, 0.0, False) for a, b in sel], args.repeats)
        replay[kind] = {"motions": len(sel), "dense_states": int(sum(x[1] for x in dense)),
                        "advance_evaluated": int(sum(x[1] for x in adv)), "dense_ms": 1e3 * td, "advance_ms": 1e3 * ta}
    ends = [b for _, b in motions]
    n_motions = max(len(motions), 1)
    t_count = _best(lambda: [K.advance_count(a, b, res, fb, ib) for a, b in motions], args.repeats)
    t_state = _best(lambda: [K.fused_check(q, q, res, fb, ib, 0.0, False) for q in ends], args.repeats)
    n_elem = len(fast._moving(robot) if fast._moving(robot) is not None else robot.sphere_radii) + \
        len(np.asarray(robot.self_collision_capsule_pairs).reshape(-1, 2))
    row, caps, none = np.empty(n_elem), np.zeros(n_elem), np.zeros(n_elem, dtype=bool)
    t_kin = _best(lambda: [K.advance_evaluate(q, row, caps, none, fb, ib, 0.0) for q in ends], args.repeats)
    stages = {"displacement_bound_us_per_motion": 1e6 * t_count / n_motions,
              "dense_state_check_us": 1e6 * t_state / max(len(ends), 1),
              "kinematics_only_evaluation_us": 1e6 * t_kin / max(len(ends), 1)}
    out = {"format": "worldmodel-motion-checks", "version": 1, "scene": args.scene, "robot": args.robot,
           "seed": args.seed, "resolution": res, "load_average": [list(load0), list(os.getloadavg())],
           "same_paths": same, "plans": plans, "replay": replay, "stages": stages}
    path = Path(args.output)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(out, indent=1) + "\n")
    print(f"{args.scene}, {args.robot}: {len(problems)} problems x {args.runs} runs, load average "
          f"{load0[0]:.1f} -> {os.getloadavg()[0]:.1f}; auto and dense plan the same paths: {same}")
    print(f"{'mode':<6} {'solve ms':>9} {'simplify ms':>12} {'total ms':>9} {'cpu ms':>8} {'states':>7} {'success':>8}")
    for mode, r in plans.items():
        print(f"{mode:<6} {r['solve_ms']:>9.2f} {r['simplify_ms']:>12.2f} {r['total_ms']:>9.2f} {r['cpu_ms']:>8.2f} "
              f"{r['states']:>7.0f} {r['success']:>8.2f}")
    for kind, r in replay.items():
        print(f"{kind} motions of the solves ({r['motions']}): dense {r['dense_states']} states {r['dense_ms']:.2f} ms, "
              f"advance {r['advance_evaluated']} evaluated {r['advance_ms']:.2f} ms")
    print(", ".join(f"{k} {v:.2f}" for k, v in stages.items()))


if __name__ == "__main__":
    main()
