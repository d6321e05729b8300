"""Wall time of the README's mug ``worldmodel plan`` (with and without the raw-scan re-check
``--scan``), one fresh process per run, checkouts alternated run by run so that they share
the machine's load. Writes ``plan_latency.json`` and prints medians and ratios.

    python benchmarks/plan_latency.py -o out/benchmarks/plan_latency --runs 5 \\
        --checkout this=. --checkout main=/work/main

Each ``--checkout NAME=DIR`` runs ``DIR/.venv/bin/python -m worldmodel`` with
``PYTHONPATH=DIR`` in ``DIR`` (the model and scan paths are taken relative to each checkout;
``--model`` must exist in every one). Runs are warm: one untimed run per checkout and case
first (numba's kernel cache, the geometry cache of :mod:`worldmodel.cache`, the OS file
cache). Paths written by different checkouts are compared with their timings removed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

MODEL = "out/mug.json"
SCAN = "fixtures/data/table_scene_mug_stereo_textured.pcd"
# The README's example (README "Plan a motion").
PLAN = ["--quiet", "plan", MODEL, "--robot", "sphere:0.02", "--start=-0.08,0.07,0.77", "--goal", "0.19,0.07,0.77"]


def run_once(checkout: Path, args: list[str], output: Path) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one ``worldmodel`` process in ``checkout``
    (raises on failure). CPU time is less sensitive to other processes' load than wall time."""
    env = dict(os.environ, PYTHONPATH=str(checkout))
    cmd = [str(checkout / ".venv" / "bin" / "python"), "-m", "worldmodel", *args, "-o", str(output)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}: {done.stderr.strip()}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _without_timings(path: Path) -> dict:
    d = json.loads(path.read_text())
    d.pop("seconds", None)
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/plan_latency", help="output directory")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per checkout and case (default: 5)")
    ap.add_argument("--checkout", action="append", metavar="NAME=DIR",
                    help="a checkout to time (repeatable; default: this=.)")
    ap.add_argument("--model", default=MODEL, help=f"model, relative to each checkout (default: {MODEL})")
    ap.add_argument("--scan", default=SCAN, help=f"scan of the re-check, relative to each checkout (default: {SCAN})")
    args = ap.parse_args(argv)
    checkouts = {}
    for item in args.checkout or ["this=."]:
        name, _, directory = item.partition("=")
        checkouts[name] = Path(directory or name).resolve()
    plan = [args.model if a == MODEL else a for a in PLAN]
    cases = {"no_scan": plan, "scan": [*plan, "--scan", args.scan]}
    out_dir = Path(args.output).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    walls: dict[str, dict[str, list[float]]] = {c: {n: [] for n in checkouts} for c in cases}
    cpus: dict[str, dict[str, list[float]]] = {c: {n: [] for n in checkouts} for c in cases}
    loads = [os.getloadavg()[0]]
    for case, cmd in cases.items():
        for name, d in checkouts.items():  # warm-up, untimed
            run_once(d, cmd, out_dir / f"{case}-{name}.json")
        for _ in range(args.runs):
            for name, d in checkouts.items():
                wall, cpu = run_once(d, cmd, out_dir / f"{case}-{name}.json")
                walls[case][name].append(wall)
                cpus[case][name].append(cpu)
            loads.append(os.getloadavg()[0])
            print(f"{case}: " + ", ".join(f"{n} {w[-1]:.2f} s" for n, w in walls[case].items()),
                  file=sys.stderr, flush=True)
    names = list(checkouts)
    result = {"runs": args.runs, "checkouts": {n: str(d) for n, d in checkouts.items()},
              "load_average_1min": {"min": min(loads), "max": max(loads)}, "cases": {}}
    for case in cases:
        med = {n: statistics.median(walls[case][n]) for n in names}
        cpu = {n: statistics.median(cpus[case][n]) for n in names}
        same = all(_without_timings(out_dir / f"{case}-{n}.json") == _without_timings(out_dir / f"{case}-{names[0]}.json")
                   for n in names)
        result["cases"][case] = {"walls": walls[case], "median": med, "cpu": cpus[case], "cpu_median": cpu,
                                 "paths_identical": same}
        ratios = "".join(f", {names[0]}/{n} {med[names[0]] / med[n]:.2f} (CPU {cpu[names[0]] / cpu[n]:.2f})"
                         for n in names[1:])
        print(f"{case}: median wall " + ", ".join(f"{n} {med[n]:.2f} s ({min(walls[case][n]):.2f}-"
                                                    f"{max(walls[case][n]):.2f}; CPU {cpu[n]:.2f} s)" for n in names)
              + ratios + f"; paths identical: {same}")
    print(f"load average (1 min) {min(loads):.1f}-{max(loads):.1f}")
    (out_dir / "plan_latency.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
