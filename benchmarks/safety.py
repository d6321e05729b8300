"""Safety of the world model on scans: coverage, support ratios, missed and over-conservative
collisions of a sphere against the model and the raw triangulated scan.

    python benchmarks/safety.py SCAN... -o out/benchmarks/safety [--radius 0.05] [--queries 2000]

For each scan (a file, or a fixture scene name): build the model (timed), then

- coverage: finite points outside the obstacle set (the compiled checker's distance to the
  model, margins applied, above 0), and the isolated outliers the build dropped;
- raw triangles outside: the share of the raw mesh's triangles (a seeded sample of 100 000)
  whose centroid or an edge's midpoint lies outside the obstacle set
  (:func:`raw_triangles_outside`), and the plane inliers the build took off their surface
  to the residual obstacles (``stats["off_surface_points"]``);
- support: the largest support ratio of any primitive (solid extent / inliers' extent along
  their principal axes, ``stats["support"]``) and what the post-fit stage changed;
- sphere queries (radius ``--radius``), half whose sphere comes within 5 cm of the scan
  points (or touches them) and half farther, uniformly in the scan's bounding box (as
  ``worldmodel bench`` samples its near and free sets): the share where
  the raw mesh collides and the model is free (missed), and where the model collides and the
  raw mesh is free (over-conservative), for the default conservative model and the bare fits;
- how near the measured points the over-conservative spheres near the surfaces are (their
  clearance to the nearest scan point, percentiles);
- where the over-conservatism comes from: each such query is charged to the first of the
  build's stages (:data:`STAGES`, cumulative obstacle sets: the bare fitted solids, their
  certified margins, the boxes from faces, the residual boxes, their inflation) that blocks
  it; and the share of it in space the sensor saw (:func:`seen_free`: the line of sight to
  the sphere's centre passes no scan point), beside the issue's definition, which also counts
  space behind seen surfaces (unknown, where the raw mesh is hollow).

Writes ``safety.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _scan(name: str):
    import fixtures
    from worldmodel.io import load_scan

    if name == "mug":
        return load_scan(fixtures.MUG_SCAN)
    if os.path.exists(name):
        return load_scan(name)
    from fixtures.scenes import load_scene

    return load_scene(name, seed=0).scan


def queries(points: np.ndarray, n: int, seed: int, radius: float, near: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """n/2 sphere centres whose sphere comes within ``near`` of the points (or touches them)
    and n/2 farther, uniformly in the points' box (0.5-99.5 percentiles), as the bench's
    near and free sets."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    lo, hi = np.percentile(points, [0.5, 99.5], axis=0)
    tree = cKDTree(points[rng.choice(len(points), min(len(points), 200_000), replace=False)])
    got_near, got_far = [], []
    while sum(map(len, got_near)) < n // 2 or sum(map(len, got_far)) < n // 2:
        c = rng.uniform(lo, hi, (20 * n, 3))
        d, _ = tree.query(c, k=1)
        got_near.append(c[d - radius <= near])
        got_far.append(c[d - radius > near])
    return np.vstack(got_near)[: n // 2], np.vstack(got_far)[: n // 2]


def measure(name: str, radius: float, n: int, seed: int) -> dict:
    from planning.collision import FastChecker, raw_mesh_scene
    from planning.robots import make_robot
    from worldmodel.build import build_model
    from worldmodel.mesh import triangulate_scan

    scan = _scan(name)
    t0 = time.perf_counter()
    model = build_model(scan, seed=seed)
    build_s = time.perf_counter() - t0
    fast = FastChecker(model)
    bare = FastChecker(model, margin=0.0, residual=False)
    outside = fast.point_distance(scan.points) > 1e-9
    cov = model.stats.get("coverage", {})
    sup = model.stats.get("support", {})
    v, f = triangulate_scan(scan)
    raw = raw_mesh_scene(v, f)
    tri_out = raw_triangles_outside(model, v, f, seed=seed)
    robot = make_robot(f"sphere:{radius}")
    out = {"scan": name, "finite_points": int(len(scan)), "build_seconds": build_s,
           "fits": sum(p.source == "fit" for p in model.primitives),
           "residual_obstacles": cov.get("residual_obstacles"), "isolated_outliers": cov.get("isolated_outliers"),
           "points_outside": int(outside.sum()),
           "points_outside_not_dropped": int(outside.sum()) - int(cov.get("isolated_outliers", 0)),
           "max_support_ratio": sup.get("max_ratio"), "support_changes": sup.get("changed"),
           "boxes": model.stats.get("boxes", {}), "raw_triangles": int(len(f)),
           "raw_triangles_outside": tri_out, "off_surface_points": model.stats.get("off_surface_points")}
    stages = breakdown_stages(model)
    from scipy.spatial import cKDTree

    tree = cKDTree(scan.points)
    for set_name, qs in zip(("near", "away"), queries(scan.points, n, seed, radius)):
        r = raw.collide_batch(robot, qs)
        for label, c in (("model", fast), ("bare", bare)):
            m = c.collide_batch(robot, qs)
            out[f"{set_name}_{label}_missed"] = float(np.mean(r & ~m))
            out[f"{set_name}_{label}_over"] = float(np.mean(m & ~r))
        out[f"{set_name}_raw_collides"] = float(np.mean(r))
        m = fast.collide_batch(robot, qs)
        over = m & ~r
        seen = seen_free(scan.points, scan.viewpoint[:3], qs[:, :3])
        out[f"{set_name}_seen"] = float(np.mean(seen))
        # the judgement-call measure beside the issue's: over-conservative only where the
        # sensor saw the sphere's centre (its line of sight reached it through free space)
        out[f"{set_name}_model_over_seen"] = float(np.mean(over & seen))
        gap = tree.query(qs[:, :3], k=1)[0] - radius  # the sphere's clearance to the scan points
        out[f"{set_name}_over_holds_point"] = float(np.mean(over & (gap < 0)))
        # how near the measured points the over-conservative spheres are: within a few mm
        # the raw mesh's "free" is one noisy sample of the surface, not knowledge
        out[f"{set_name}_over_clearance_mm"] = (np.round(np.quantile(gap[over], [0.1, 0.5, 0.9]) * 1e3, 1).tolist()
                                                if over.any() else None)
        out[f"{set_name}_over_by_stage"] = attribute(stages, robot, qs, over)
    return out


def raw_triangles_outside(model, vertices: np.ndarray, faces: np.ndarray, sample: int = 100_000,
                          seed: int = 0) -> float:
    """Share of the raw mesh's triangles (a seeded sample of ``sample``) with a point outside
    the conservative model's obstacle set: their centroid or an edge's midpoint (the
    vertices are scan points, which the coverage column counts)."""
    from worldmodel.pieces import model_pieces
    from worldmodel.solids import covered

    if len(faces) == 0:
        return 0.0
    rng = np.random.default_rng(seed)
    f = faces if len(faces) <= sample else faces[rng.choice(len(faces), sample, replace=False)]
    t = vertices[f]  # (F, 3, 3)
    probes = np.concatenate([t.mean(axis=1)[:, None], (t + np.roll(t, -1, axis=1)) / 2], axis=1)  # (F, 4, 3)
    inside = covered(model_pieces(model), probes.reshape(-1, 3)).reshape(len(f), 4)
    return float(np.mean(~inside.all(axis=1)))


#: Stages of the conservative model, in build order; a query's over-conservatism is charged
#: to the first stage whose obstacle set (cumulative) makes it collide.
STAGES = ("fitted solids", "margin band", "boxes from faces", "residual boxes", "residual inflation")


def breakdown_stages(model) -> list[list]:
    """The cumulative primitive lists of :data:`STAGES` (margins 0 where a stage adds them)."""
    import dataclasses

    face_boxes = {int(k) for k in model.stats.get("boxes", {})}
    fits = [p for p in model.primitives if p.source != "residual" and p.id not in face_boxes]
    faces = [p for p in model.primitives if p.id in face_boxes]
    res = [p for p in model.primitives if p.source == "residual"]

    def bare(ps):
        return [dataclasses.replace(p, margin=0.0) for p in ps]

    return [bare(fits), fits, fits + faces, fits + faces + bare(res), fits + faces + res]


def attribute(stages: list[list], robot, qs: np.ndarray, over: np.ndarray) -> dict:
    """Share of the queries whose over-conservatism each stage first causes."""
    from planning.collision import FastChecker

    out, before = {}, np.zeros(len(qs), bool)
    for name, prims in zip(STAGES, stages):
        hit = FastChecker(prims).collide_batch(robot, qs) if prims else np.zeros(len(qs), bool)
        out[name] = float(np.mean(over & hit & ~before))
        before |= hit
    return out


def seen_free(points: np.ndarray, viewpoint: np.ndarray, centres: np.ndarray, spacings: float = 2.0) -> np.ndarray:
    """(M,) bool: the sensor's line of sight to each centre passes no scan point before it
    (no point within ``spacings`` median angular spacings of its direction is nearer the
    sensor): space the scanner saw, as opposed to space behind seen surfaces (unknown)."""
    from scipy.spatial import cKDTree

    vp = np.asarray(viewpoint, dtype=np.float64)
    rel = points - vp
    rng = np.linalg.norm(rel, axis=1)
    ok = rng > 0
    u, rng = rel[ok] / rng[ok, None], rng[ok]
    tree = cKDTree(u)
    d, _ = tree.query(u[:: max(1, len(u) // 20000)], k=2)
    nz = d[:, 1][d[:, 1] > 0]
    tol = spacings * float(np.median(nz)) if len(nz) else 1e-3
    crel = centres - vp
    cr = np.linalg.norm(crel, axis=1)
    cu = crel / np.maximum(cr, 1e-12)[:, None]
    out = np.ones(len(centres), bool)
    for i, lst in enumerate(tree.query_ball_point(cu, tol)):
        if lst and rng[lst].min() < cr[i]:
            out[i] = False
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scans", nargs="+")
    ap.add_argument("-o", "--output", default="out/benchmarks/safety")
    ap.add_argument("--radius", type=float, default=0.05)
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for s in args.scans:
        rows.append(measure(s, args.radius, args.queries, args.seed))
        print(json.dumps(rows[-1]), file=sys.stderr)
    os.makedirs(args.output, exist_ok=True)
    from worldmodel.atomic import write_text

    write_text(os.path.join(args.output, "safety.json"), json.dumps({"radius": args.radius, "rows": rows}, indent=1))
    print("| scan | points | fits + residual | outside (dropped outliers) | off-surface points "
          "| raw triangles outside | max support ratio "
          "| missed near / away: model (bare) | over-conservative near / away: model (bare) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for r in rows:
        off = r.get("off_surface_points")
        print(f"| {os.path.basename(r['scan'])} | {r['finite_points']:,} | {r['fits']} + {r['residual_obstacles']} "
              f"| {r['points_outside']} ({r['isolated_outliers']}) | {'-' if off is None else f'{off:,}'} "
              f"| {r['raw_triangles_outside']:.2%} | {r['max_support_ratio']:.2f} "
              f"| {r['near_model_missed']:.1%} / {r['away_model_missed']:.1%} "
              f"({r['near_bare_missed']:.1%} / {r['away_bare_missed']:.1%}) "
              f"| {r['near_model_over']:.1%} / {r['away_model_over']:.1%} "
              f"({r['near_bare_over']:.1%} / {r['away_bare_over']:.1%}) |")
    print()
    print("Over-conservative near / away, by the stage that first blocks the query (cumulative: "
          + ", ".join(STAGES) + "), and only where the sensor saw the sphere's centre:")
    print()
    print("| scan | " + " | ".join(STAGES) + " | total | in seen space |")
    print("| --- |" + " ---: |" * (len(STAGES) + 2))
    for r in rows:
        cells = [f"{r['near_over_by_stage'][k]:.1%} / {r['away_over_by_stage'][k]:.1%}" for k in STAGES]
        print(f"| {os.path.basename(r['scan'])} | " + " | ".join(cells)
              + f" | {r['near_model_over']:.1%} / {r['away_model_over']:.1%}"
              f" | {r['near_model_over_seen']:.1%} / {r['away_model_over_seen']:.1%} |")
    print()
    print("Clearance (mm) from the over-conservative spheres near the surfaces to the nearest scan "
          "point, 10th / 50th / 90th percentile:")
    print()
    for r in rows:
        c = r["near_over_clearance_mm"]
        print(f"- {os.path.basename(r['scan'])}: " + ("-" if c is None else " / ".join(f"{v:.1f}" for v in c)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
