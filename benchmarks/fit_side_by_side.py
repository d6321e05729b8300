"""Wall and CPU time of the README's ``worldmodel fit`` of the mug scan, one fresh process per
run, checkouts alternated run by run so that they share the machine's load; the models
(timing fields aside) and point labels the checkouts write are compared. Writes
``fit_side_by_side.json`` and prints medians and ratios.

    python benchmarks/fit_side_by_side.py -o out/benchmarks/fit_side_by_side --runs 7 \\
        --checkout this=. --checkout base=/tmp/base

Each ``--checkout NAME=DIR`` runs ``PYTHON -m worldmodel --quiet fit SCAN -o MODEL
--point-labels LABELS`` with ``PYTHONPATH=DIR`` in ``DIR``, where ``PYTHON`` is
``DIR/.venv/bin/python`` if it exists, else ``--python`` (default: this interpreter), so a
bare ``git worktree`` of another commit runs in this checkout's environment. Every
checkout's modules are byte-compiled first where the folder is writable (a user's first
run writes them; a stale ``.pyc`` would charge one side for compiling), and each checkout
runs once untimed (the OS file cache).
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

import numpy as np

SCAN = "fixtures/data/table_scene_mug_stereo_textured.pcd"
#: Fields of a model file that are timings (they differ from run to run).
TIMING_FIELDS = ("seconds", "segmentation_seconds")


def _python(checkout: Path, default: str) -> str:
    own = checkout / ".venv" / "bin" / "python"
    return str(own) if own.exists() else default


def run_once(checkout: Path, python: str, scan: str, model: Path, labels: Path) -> tuple[float, float]:
    """Wall and CPU (user + system, all threads) seconds of one ``worldmodel fit`` process."""
    env = dict(os.environ, PYTHONPATH=str(checkout))
    cmd = [python, "-m", "worldmodel", "--quiet", "fit", scan, "-o", str(model), "--point-labels", str(labels)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}: {done.stderr.strip()}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def without_timings(value):
    """A model file's JSON without its timing fields (recursively)."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMING_FIELDS}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def _compile(checkout: Path, python: str) -> bool:
    folders = [str(checkout / f) for f in ("worldmodel", "planning", "fixtures") if (checkout / f).is_dir()]
    if not os.access(checkout / "worldmodel", os.W_OK):
        return False
    subprocess.run([python, "-m", "compileall", "-q", *folders], capture_output=True)
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/fit_side_by_side", help="output directory")
    ap.add_argument("--runs", type=int, default=7, help="timed runs per checkout (default: 7)")
    ap.add_argument("--checkout", action="append", metavar="NAME=DIR",
                    help="a checkout to time (repeatable; default: this=.)")
    ap.add_argument("--python", default=sys.executable,
                    help="interpreter for checkouts without a .venv (default: this one)")
    ap.add_argument("--scan", default=SCAN, help=f"scan, relative to each checkout (default: {SCAN})")
    args = ap.parse_args(argv)
    checkouts = {}
    for item in args.checkout or ["this=."]:
        name, _, directory = item.partition("=")
        checkouts[name] = Path(directory or name).resolve()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    pythons = {n: _python(d, args.python) for n, d in checkouts.items()}
    compiled = {n: _compile(d, pythons[n]) for n, d in checkouts.items()}
    files = {n: (out / f"{n}.json", out / f"{n}_labels.npy") for n in checkouts}
    load = [os.getloadavg()]
    for n, d in checkouts.items():  # warm-up, untimed
        run_once(d, pythons[n], args.scan, *files[n])
    walls: dict[str, list[float]] = {n: [] for n in checkouts}
    cpus: dict[str, list[float]] = {n: [] for n in checkouts}
    for r in range(args.runs):
        for n, d in checkouts.items():
            w, c = run_once(d, pythons[n], args.scan, *files[n])
            walls[n].append(w)
            cpus[n].append(c)
            print(f"run {r + 1}/{args.runs} {n}: {w:.2f} s wall, {c:.2f} s CPU", file=sys.stderr, flush=True)
    load.append(os.getloadavg())
    names = list(checkouts)
    models = {n: without_timings(json.loads(files[n][0].read_text())) for n in names}
    labels = {n: np.load(files[n][1]) for n in names}
    result = {
        "runs": args.runs, "scan": args.scan, "checkouts": {n: str(d) for n, d in checkouts.items()},
        "python": pythons, "byte_compiled": compiled,
        "load_average": {"before": [round(v, 2) for v in load[0]], "after": [round(v, 2) for v in load[1]]},
        "wall": {n: {"median": round(statistics.median(v), 3), "min": round(min(v), 3), "max": round(max(v), 3),
                     "all": [round(x, 3) for x in v]} for n, v in walls.items()},
        "cpu": {n: {"median": round(statistics.median(v), 3), "all": [round(x, 3) for x in v]}
                for n, v in cpus.items()},
        "same_model": {n: models[n] == models[names[0]] for n in names[1:]},
        "same_labels": {n: bool(np.array_equal(labels[n], labels[names[0]])) for n in names[1:]},
    }
    for n in names[1:]:
        result.setdefault("ratio_wall", {})[f"{names[0]}/{n}"] = round(
            statistics.median(walls[names[0]]) / statistics.median(walls[n]), 3)
        result.setdefault("ratio_cpu", {})[f"{names[0]}/{n}"] = round(
            statistics.median(cpus[names[0]]) / statistics.median(cpus[n]), 3)
    (out / "fit_side_by_side.json").write_text(json.dumps(result, indent=1) + "\n")
    for n in names:
        w, c = result["wall"][n], result["cpu"][n]
        print(f"{n:>8}: wall median {w['median']:.2f} s ({w['min']:.2f}-{w['max']:.2f}), CPU median {c['median']:.2f} s")
    for n in names[1:]:
        print(f"{names[0]}/{n}: wall {result['ratio_wall'][f'{names[0]}/{n}']}, CPU {result['ratio_cpu'][f'{names[0]}/{n}']}; "
              f"same model: {result['same_model'][n]}, same labels: {result['same_labels'][n]}")
    print(f"load average {result['load_average']['before']} -> {result['load_average']['after']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
