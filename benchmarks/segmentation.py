"""Automatic segmentation: time and peak memory of ``worldmodel fit`` (no labels) against
Open3D's iterative RANSAC ``segment_plane`` (five largest planes) on the same scans.

Scans: the real mug scan (PCL's ``table_scene_mug_stereo_textured.pcd``), the simulated
scenes of ``fixtures.scenes`` and the corner scene simulated at about 1 M and 5 M rays (how
cost grows with size). Every case runs in a fresh process, as a user would run it: ours is
``worldmodel fit SCAN -o MODEL.json`` (imports, loading, preprocessing, segmentation,
bounding, raw-mesh count and writing all included); Open3D's is loading the same PCD,
dropping non-finite points and five ``segment_plane(0.01, 3, 1000)`` calls, each on the
points the previous planes left. On simulated scenes the point labels are compared with the
ground truth (adjusted Rand index, share of primitive points within 1 cm of their
primitive).

Usage: ``python benchmarks/segmentation.py [OUT_DIR] [--repeats N] [--sizes 1000000,5000000]
[--only mug,corner] [--side-by-side N]`` (default ``out/benchmarks/segmentation/``); writes
``segmentation.json`` and ``segmentation.png`` there and prints a table. Times are medians
over ``--repeats`` runs. With Open3D, the mug is also segmented in one process against
Open3D's five planes, the two alternated ``--side-by-side`` times (default 5) after one
warm-up each, so that both see the same load (wall and CPU time of all threads).
Open3D (``pip install open3d-cpu libusb-package``, the ``bench`` extra) is optional: without
it only our side is measured.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import fixtures
from fixtures.metrics import adjusted_rand_index
from worldmodel.atomic import atomic_path, write_text
from worldmodel.io import save_points
from worldmodel.model import WorldModel

# Peak resident memory of this process: VmHWM (reset by exec, unlike ru_maxrss, which a
# child inherits from the benchmark that forked it).
_PEAK = r"""
def peak_mb():
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
"""

# Run in a child: time from before the imports to the end, and the peak resident memory.
_OURS = _PEAK + r"""
import time
t0 = time.perf_counter()
import json, sys
from worldmodel.cli import main
code = main(["--quiet", "fit"] + sys.argv[1:])
print(json.dumps({"code": code, "seconds": time.perf_counter() - t0, "peak_mb": peak_mb()}))
"""

_OPEN3D = _PEAK + r"""
import time
t0 = time.perf_counter()
import json, sys
import numpy as np
import open3d as o3d
o3d.utility.random.seed(0)
pcd = o3d.io.read_point_cloud(sys.argv[1], remove_nan_points=True, remove_infinite_points=True)
t1 = time.perf_counter()
planes = []
rest = pcd
for _ in range(5):
    if len(rest.points) < 3:
        break
    model, inliers = rest.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=1000)
    planes.append(len(inliers))
    rest = rest.select_by_index(inliers, invert=True)
t2 = time.perf_counter()
print(json.dumps({"seconds": t2 - t0, "segment_seconds": t2 - t1, "points": len(pcd.points),
                  "planes": planes, "peak_mb": peak_mb()}))
"""


# In one child: our in-process segmentation of a scan (loaded once) and Open3D's five
# planes on the same file, warmed once each and then alternated, so that both see the same
# load; wall and CPU time (all threads) of every run, and whether the mug was found.
_SIDE_BY_SIDE = r"""
import json, statistics, sys, time
import numpy as np
import open3d as o3d
from worldmodel.io import load_scan
from worldmodel.progress import set_quiet
from worldmodel.segment import segment_scan
set_quiet(True)
path, repeats = sys.argv[1], int(sys.argv[2])
scan = load_scan(path)
pcd = o3d.io.read_point_cloud(path, remove_nan_points=True, remove_infinite_points=True)
def ours():
    return segment_scan(scan, seed=0)
def planes():
    o3d.utility.random.seed(0)
    rest = pcd
    for _ in range(5):
        model, inliers = rest.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=1000)
        rest = rest.select_by_index(inliers, invert=True)
def timed(f):
    w, c = time.perf_counter(), time.process_time()
    out = f()
    return time.perf_counter() - w, time.process_time() - c, out
seg = ours(); planes()
runs = {"ours": [], "open3d": []}
for _ in range(repeats):
    w, c, seg = timed(ours)
    runs["ours"].append((w, c))
    w, c, _ = timed(planes)
    runs["open3d"].append((w, c))
shapes = seg.shapes.values()
table = max((s for s in shapes if s.kind == "plane"), key=lambda s: s.inliers)
mug = [s for s in shapes if s.kind == "cylinder" and 0.035 <= s.params[6] <= 0.05
       and abs(s.params[3:6] @ table.params[:3]) > 0.98]
med = {k: {"wall": statistics.median(r[0] for r in v), "cpu": statistics.median(r[1] for r in v)}
       for k, v in runs.items()}
print(json.dumps({"repeats": repeats, "median": med, "runs": runs,
                  "mug_radius": round(float(max(mug, key=lambda s: s.inliers).params[6]), 4) if mug else None,
                  "kinds": sorted(str(k) for k in seg.kinds.values())}))
"""


def _side_by_side(scan_path: Path, repeats: int, env3d: dict) -> dict:
    """Our in-process segmentation against Open3D's five planes, alternated in one process."""
    r = _run(_SIDE_BY_SIDE, [str(scan_path), str(repeats)], env3d)
    r["ratio_wall"] = round(r["median"]["ours"]["wall"] / r["median"]["open3d"]["wall"], 3)
    r["ratio_cpu"] = round(r["median"]["ours"]["cpu"] / r["median"]["open3d"]["cpu"], 3)
    r["load_average"] = [round(v, 2) for v in os.getloadavg()]
    return r


def _open3d_env(tmp: Path) -> dict | None:
    """Environment for an Open3D child (libusb's folder on LD_LIBRARY_PATH), or None."""
    try:
        import libusb_package  # noqa: F401  (the bench extra)
    except ImportError:
        return None
    import libusb_package

    lib = Path(str(libusb_package.get_library_path()))
    libdir = tmp / "libusb"
    libdir.mkdir(exist_ok=True)
    link = libdir / "libusb-1.0.so.0"
    if not link.exists():
        link.symlink_to(lib)
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(libdir), str(lib.parent),
                                                         env.get("LD_LIBRARY_PATH", "")) if p)
    probe = subprocess.run([sys.executable, "-c", "import open3d"], env=env, capture_output=True)
    return env if probe.returncode == 0 else None


def _run(code: str, args: list[str], env: dict | None = None) -> dict:
    res = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"child failed: {res.stderr.strip().splitlines()[-1:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _write_scan(sim, path: Path) -> None:
    h, w = sim.scan.grid_shape
    full = np.full((h * w, 3), np.nan)
    full[sim.scan.source_index] = sim.points
    save_points(path, full, grid_shape=(h, w), viewpoint=sim.scan.viewpoint)


def _accuracy(sim, labels_file: Path, model: WorldModel) -> dict:
    labels = np.load(labels_file)[sim.scan.source_index]
    d = np.full(len(labels), np.inf)
    for p in model.primitives:
        sel = labels == p.id
        if np.any(sel):
            d[sel] = p.distance(sim.points[sel])
    on = sim.labels >= 0
    return {"adjusted_rand_index": round(adjusted_rand_index(labels, sim.labels), 4),
            "within_1cm": round(float(np.mean(d[on] < 0.01)), 4),
            "outliers_unmodeled": round(float(np.mean(labels[sim.outliers] < 0)), 4)}


def _case(name: str, scan_path: Path, tmp: Path, repeats: int, env3d: dict | None, sim=None) -> dict:
    out, lab = tmp / f"{name}.json", tmp / f"{name}.npy"
    runs = [_run(_OURS, [str(scan_path), "-o", str(out), "--point-labels", str(lab)]) for _ in range(repeats)]
    model = WorldModel.load(out)
    row = {
        "case": name, "input_points": model.source["points"], "finite_points": model.source["finite_points"],
        "ours": {"seconds": round(statistics.median(r["seconds"] for r in runs), 3),
                 "seconds_all": [round(r["seconds"], 3) for r in runs],
                 "peak_mb": round(max(r["peak_mb"] for r in runs), 1),
                 "segmentation_seconds": model.extra_stats.get("segmentation_seconds", {}),
                 "primitives": {t: sum(p.type == t for p in model.primitives)
                                for t in sorted({p.type for p in model.primitives})},
                 "unmodeled_points": model.unmodeled_points},
    }
    cyl = [p for p in model.primitives if p.type == "cylinder"]
    if name == "mug":
        table = max((p for p in model.primitives if p.type == "plane"), key=lambda p: p.inliers)
        mugs = [p for p in cyl if 0.035 <= p.radius <= 0.05 and abs(p.axis @ table.normal) > 0.98]
        row["ours"]["table_inliers"] = table.inliers
        row["ours"]["mug_radius"] = round(max(mugs, key=lambda p: p.inliers).radius, 4) if mugs else None
    if sim is not None:
        row["ours"]["accuracy"] = _accuracy(sim, lab, model)
    if env3d is not None:
        o3 = [_run(_OPEN3D, [str(scan_path)], env3d) for _ in range(repeats)]
        row["open3d"] = {"seconds": round(statistics.median(r["seconds"] for r in o3), 3),
                         "segment_seconds": round(statistics.median(r["segment_seconds"] for r in o3), 3),
                         "peak_mb": round(max(r["peak_mb"] for r in o3), 1),
                         "planes": o3[0]["planes"]}
    return row


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = [r["case"] for r in rows]
    x = np.arange(len(rows))
    ours = [r["ours"]["seconds"] for r in rows]
    ax1.bar(x - 0.2, ours, 0.4, label="worldmodel fit (planes, cylinders, spheres, cones)")
    if all("open3d" in r for r in rows):
        ax1.bar(x + 0.2, [r["open3d"]["seconds"] for r in rows], 0.4, label="Open3D segment_plane x5")
    ax1.set_xticks(x, names, rotation=30, ha="right")
    ax1.set_yscale("log")
    ax1.set_ylabel("wall time per run, s (fresh process)")
    ax1.legend(fontsize=8)
    pts = np.array([r["finite_points"] for r in rows], float)
    order = np.argsort(pts)
    ax2.loglog(pts[order], np.array(ours)[order], "o-", label="worldmodel fit")
    if all("open3d" in r for r in rows):
        ax2.loglog(pts[order], np.array([r["open3d"]["seconds"] for r in rows])[order], "s-", label="Open3D")
    ref = pts[order]
    ax2.loglog(ref, ours[order[-1]] * ref / ref[-1], "k:", label="linear")
    ax2.set_xlabel("finite points")
    ax2.set_ylabel("s")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/benchmarks/segmentation")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="1000000,5000000", help="rays of the large synthetic scans")
    ap.add_argument("--only", default=None, help="comma-separated cases to run (default: all)")
    ap.add_argument("--side-by-side", type=int, default=5, metavar="N",
                    help="in-process segmentation of the mug against Open3D's five planes, "
                         "alternated N times in one process (0: skip; needs Open3D)")
    args = ap.parse_args()
    from fixtures.scenes import load_scene

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        env3d = _open3d_env(tmp)
        scenes = ("corner", "bowl", "pipe_rack", "quadric_zoo", "elbow", "pipe_rack_elbows")
        specs = [("mug", None, {})] + [(n, n, {}) for n in scenes]
        for size in [int(s) for s in args.sizes.split(",") if s]:
            label = f"corner_{size // 1_000_000}M" if size >= 1_000_000 else f"corner_{size}"
            specs.append((label, "corner", {"rays": size}))
        if args.only:
            keep = set(args.only.split(","))
            specs = [s for s in specs if s[0] in keep]
        side = None
        if env3d is not None and args.side_by_side > 0:
            side = _side_by_side(Path(fixtures.MUG_SCAN), args.side_by_side, env3d)
            m = side["median"]
            print(f"mug in-process, median of {side['repeats']} alternated: segmentation "
                  f"{m['ours']['wall']:.3f} s wall {m['ours']['cpu']:.3f} s CPU | Open3D five planes "
                  f"{m['open3d']['wall']:.3f} s wall {m['open3d']['cpu']:.3f} s CPU | ratio "
                  f"{side['ratio_wall']:.2f} wall {side['ratio_cpu']:.2f} CPU | mug radius "
                  f"{side['mug_radius']} | load {side['load_average']}", flush=True)
        for name, scene, overrides in specs:
            sim = None
            path = fixtures.MUG_SCAN
            if scene is not None:  # simulate now, so the benchmark holds one scene at a time
                sim = load_scene(scene, **overrides)
                path = tmp / f"{name}.pcd"
                _write_scan(sim, path)
            repeats = args.repeats if sim is None or len(sim.points) < 200_000 else 1
            row = _case(name, Path(path), tmp, repeats, env3d, sim)
            rows.append(row)
            del sim
            o3 = row.get("open3d", {})
            print(f"{name:>14} {row['finite_points']:>9} pts  ours {row['ours']['seconds']:7.3f} s "
                  f"{row['ours']['peak_mb']:7.0f} MB {row['ours']['primitives']}"
                  + (f" | open3d {o3['seconds']:7.3f} s ({o3['segment_seconds']:.3f} s planes) "
                     f"{o3['peak_mb']:6.0f} MB" if o3 else "")
                  + (f" | {row['ours']['accuracy']}" if "accuracy" in row["ours"] else ""), flush=True)
    result = {
        "format": "worldmodel-bench-segmentation", "version": 1, "repeats": args.repeats,
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()},
        "open3d": env3d is not None, "cases": rows, "mug_in_process": side,
    }
    write_text(out_dir / "segmentation.json", json.dumps(result, indent=1) + "\n")
    _plot(rows, out_dir / "segmentation.png")
    print(f"wrote {out_dir / 'segmentation.json'} and {out_dir / 'segmentation.png'}")


if __name__ == "__main__":
    main()
