"""Scale-out on Dask: batch fit and benchmark planning, serial against a LocalCluster.

1. **Batch fit**: ``--scans`` simulated scans (the corner, bowl and pipe-rack scenes in turn,
   each with its own noise seed, at the scenes' default grids of 40-60 k points) written as
   PCD files, fitted by :func:`worldmodel.batch.fit_many` serially in this process and on a
   ``LocalCluster`` of ``--workers`` processes (one thread each). The cluster's start-up is
   timed apart from the batch; the models of the two runs are compared (timing fields aside).
   Both sides start warm: this process runs :func:`worldmodel.batch.warm_up` before its
   serial batch, as every worker does when it joins. A third run fits the same scans serially
   in a child process held to one core with one BLAS thread (a worker's budget and
   environment): serial / that run is how much of a core the serial process gets from its
   own threads (BLAS, the k-d tree queries, the raw-mesh count), and that run / the cluster's
   is the engine's own scaling.
2. **Benchmark planning**: the planning stage of ``worldmodel bench corner`` (``--problems``
   start/goal pairs x 5 representations x ``--runs``, RRTConnect, dense re-checks against
   the raw scan and the truth): :func:`planning.bench.run.run_planning` serially against
   :func:`planning.bench.batch.chunked_planning` on the same cluster, first with the workers
   building the scene (a fresh cluster), then again (scenes kept). Records are compared
   (timings aside).
3. **Capacity model** for a facility, from the per-point cost measured here and the README's
   segmentation table (1 M and 5 M points).

Usage: ``python benchmarks/scale_out.py [OUT_DIR] [--scans 8] [--workers 2] [--problems 40]``
(default ``out/benchmarks/scale_out/``); writes ``scale_out.json`` and prints the numbers. The
machine's load average is recorded before and after each timed part: on a shared machine
the speed-ups are only as good as the cores that were free.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from worldmodel.atomic import write_text


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _timeless(d):
    if isinstance(d, dict):
        return {k: _timeless(v) for k, v in d.items() if "seconds" not in k}
    if isinstance(d, list):
        return [_timeless(v) for v in d]
    return d


def make_scans(folder: Path, n: int) -> list[Path]:
    from fixtures.scenes import load_scene
    from worldmodel.io import save_points

    names = ["corner", "bowl", "pipe_rack"]
    paths = []
    for i in range(n):
        sim = load_scene(names[i % 3], seed=100 + i)
        pts = np.full((sim.scan.input_points, 3), np.nan)
        pts[sim.scan.source_index] = sim.scan.points
        p = folder / f"{names[i % 3]}_{i}.pcd"
        save_points(p, pts, grid_shape=sim.scan.grid_shape, viewpoint=sim.scan.viewpoint)
        paths.append(p)
    return paths


def batch_fit(scans: list[Path], work: Path, client) -> dict:
    from worldmodel.batch import fit_many

    load0 = _load()
    cpu0 = _cpu()
    t0 = time.perf_counter()
    batch = fit_many(scans, work, client)
    seconds = time.perf_counter() - t0
    assert not batch.failed, [r.error for r in batch.failed]
    # cores this process kept busy on average: its threads (BLAS, the raw-mesh count) make a
    # serial run use more than one core, though not all of it is useful work (OpenBLAS's
    # threads spin while they wait)
    return {"seconds": seconds, "load_before": load0, "load_after": _load(),
            "cores_used": (_cpu() - cpu0) / seconds, "scan_seconds": [r.seconds for r in batch.results]}


def one_core_fit(scans: list[Path], work: Path) -> dict:
    """:func:`batch_fit` serially in a child process on one core, one BLAS thread, warmed."""
    import subprocess

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, __file__, str(work), "--one-core-fit", *map(str, scans)]
    # the child pins itself (sched_setaffinity) before numpy starts any thread
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _one_core_child(work: Path, scans: list[Path]) -> int:
    from worldmodel.batch import warm_up
    from worldmodel.progress import set_quiet

    set_quiet(True)
    warm_up()
    print(json.dumps(batch_fit(scans, work, None)))
    return 0


def planning(problems_n: int, runs: int, client) -> dict:
    from planning.bench import BenchConfig, make_problems, run_planning
    from planning.bench.batch import chunked_planning, worker_scene

    config = BenchConfig(scene="corner", problems=problems_n, runs=runs, seed=0)
    t0 = time.perf_counter()
    robot, checkers, screen, truth = worker_scene(config)
    build = time.perf_counter() - t0
    problems = make_problems(checkers, robot, config.problems, config.seed, config.clearance, truth=truth)
    args = (checkers, robot, problems, config.planners, config.runs, config.time_limit, config.seed, screen, truth)
    out = {"scene_build_seconds": build, "plans": len(problems) * runs * len(checkers)}
    load0 = _load()
    t0 = time.perf_counter()
    cpu0 = _cpu()
    serial = run_planning(*args)
    seconds = time.perf_counter() - t0
    out["serial"] = {"seconds": seconds, "load_before": load0, "load_after": _load(),
                     "cores_used": (_cpu() - cpu0) / seconds}
    runner = chunked_planning(config, client)
    for name in ("cluster_fresh", "cluster_warm"):
        load0 = _load()
        t0 = time.perf_counter()
        spread = runner(*args)
        out[name] = {"seconds": time.perf_counter() - t0, "load_before": load0, "load_after": _load()}
    timing = ("plan_seconds", "simplify_seconds", "seconds")
    same = [{k: v for k, v in r.items() if k not in timing} for r in serial] == [
        {k: v for k, v in r.items() if k not in timing} for r in spread]
    out["records_identical"] = bool(same)
    out["speedup_fresh"] = out["serial"]["seconds"] / out["cluster_fresh"]["seconds"]
    out["speedup_warm"] = out["serial"]["seconds"] / out["cluster_warm"]["seconds"]
    return out


def capacity(per_point_s: float, bytes_per_point: float, scans: int = 500, points: float = 5e6,
             night_hours: float = 10.0, efficiency: float = 0.85) -> dict:
    """Workers for ``scans`` x ``points`` in a night: total work / (night x efficiency)."""
    work = scans * points * per_point_s
    workers = math.ceil(work / (night_hours * 3600 * efficiency))
    return {"scans": scans, "points": points, "seconds_per_point": per_point_s, "work_core_hours": work / 3600,
            "night_hours": night_hours, "efficiency": efficiency, "workers": workers,
            "memory_per_worker_gb": points * bytes_per_point / 1e9}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("out", nargs="?", default="out/benchmarks/scale_out")
    p.add_argument("--scans", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--problems", type=int, default=40)
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--one-core-fit", nargs="+", type=Path, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.one_core_fit:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        return _one_core_child(Path(a.out), a.one_core_fit)
    from worldmodel.batch import batch_client, warm_up
    from worldmodel.progress import set_quiet

    set_quiet(True)
    result = {"machine": {"nproc": os.cpu_count(), "python": sys.version.split()[0]}, "workers": a.workers}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "scans").mkdir()
        scans = make_scans(tmp / "scans", a.scans)
        from worldmodel.io import load_scan

        points = [len(load_scan(s)) for s in scans]
        result["fit"] = {"scans": len(scans), "finite_points": points}
        # warm as the workers are when they join (their warm-up is part of the cluster's start)
        warm_up()
        result["fit"]["serial"] = batch_fit(scans, tmp / "serial", None)
        result["fit"]["one_core"] = one_core_fit(scans, tmp / "one_core")
        t0 = time.perf_counter()
        with batch_client(workers=a.workers) as client:
            result["cluster_start_seconds"] = time.perf_counter() - t0
            result["fit"]["cluster"] = batch_fit(scans, tmp / "cluster", client)
            same = all(_timeless(json.loads((tmp / "serial" / f"{s.stem}.json").read_text()))
                       == _timeless(json.loads((tmp / run / f"{s.stem}.json").read_text()))
                       for s in scans for run in ("cluster", "one_core"))
            result["fit"]["models_identical"] = same
            f = result["fit"]
            f["speedup"] = f["serial"]["seconds"] / f["cluster"]["seconds"]
            f["speedup_over_one_core"] = f["one_core"]["seconds"] / f["cluster"]["seconds"]
            f["serial_own_threads_gain"] = f["one_core"]["seconds"] / f["serial"]["seconds"]
            f["speedup_with_start"] = f["serial"]["seconds"] / (f["cluster"]["seconds"]
                                                                 + result["cluster_start_seconds"])
            f["seconds_per_point"] = f["serial"]["seconds"] / sum(points)
            result["planning"] = planning(a.problems, a.runs, client)
    # README segmentation table: corner at 5 M rays, 38.9 s and 3.0 GB for 4 949 051 points
    readme_5m = {"seconds": 38.9, "points": 4_949_051, "peak_bytes": 3.0e9}
    per_point_5m = readme_5m["seconds"] / readme_5m["points"]
    result["capacity"] = {
        "from_readme_5M": capacity(per_point_5m, readme_5m["peak_bytes"] / readme_5m["points"]),
        "from_this_run": capacity(result["fit"]["seconds_per_point"], readme_5m["peak_bytes"] / readme_5m["points"]),
    }
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "scale_out.json", json.dumps(result, indent=1) + "\n")
    f, pl = result["fit"], result["planning"]
    print(f"cluster start ({a.workers} workers): {result['cluster_start_seconds']:.1f} s")
    print(f"batch fit of {f['scans']} scans ({sum(f['finite_points'])} points): serial {f['serial']['seconds']:.1f} s, "
          f"{a.workers} workers {f['cluster']['seconds']:.1f} s: {f['speedup']:.2f}x "
          f"({f['speedup_with_start']:.2f}x with the cluster's start; the serial run kept "
          f"{f['serial']['cores_used']:.2f} cores busy); on one core {f['one_core']['seconds']:.1f} s, so "
          f"{f['speedup_over_one_core']:.2f}x over one core and {f['serial_own_threads_gain']:.2f}x from the "
          f"serial process's own threads; models identical: {f['models_identical']}; "
          f"load {f['serial']['load_before']} -> {f['cluster']['load_after']}")
    print(f"planning {pl['plans']} plans: serial {pl['serial']['seconds']:.1f} s "
          f"({pl['serial']['cores_used']:.2f} cores busy), fresh cluster "
          f"{pl['cluster_fresh']['seconds']:.1f} s ({pl['speedup_fresh']:.2f}x), warm {pl['cluster_warm']['seconds']:.1f} s "
          f"({pl['speedup_warm']:.2f}x); records identical: {pl['records_identical']}; scene build "
          f"{pl['scene_build_seconds']:.1f} s")
    for k, c in result["capacity"].items():
        print(f"capacity ({k}): {c['scans']} scans x {c['points']:.0f} points x {c['seconds_per_point'] * 1e6:.2f} us = "
              f"{c['work_core_hours']:.1f} core-hours -> {c['workers']} workers for {c['night_hours']:g} h at "
              f"{c['efficiency']:.0%}, {c['memory_per_worker_gb']:.1f} GB each")
    return 0


if __name__ == "__main__":
    sys.exit(main())
