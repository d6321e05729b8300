"""As-built regularisation: plane-pair and axis angles against the ground truth, before and
after :func:`worldmodel.fit.regularize.regularize`.

    python benchmarks/regularize.py [-o out/benchmarks/regularize] [--seeds 0,1,2] [--auto]
    python benchmarks/regularize.py --mosd ../shared/scans/mosd

For the simulated scenes ``corner``, ``pipe_rack`` and ``pipe_rack_elbows`` (ground-truth
labels, so primitive ids are the truth's surfaces): every pair of fitted planes and axes
whose true directions are parallel or orthogonal, the largest error of their angle (all pairs, and
pairs of primitives that joined a relation)
(degrees) without and with regularisation; the largest per-primitive rms growth; and the
room corner's gap (the distance of the three fitted walls' and floor's common point from
the true corner). Box primitives (assembled from the regularised faces afterwards) are
reported apart. Per plane in a pair left inexact, the rms it would have at its *true*
direction (offset refitted) over its own fit's: above 1.1, no snap honouring the 10 % guard
can make its pairs exact. ``--guard noise`` builds as ``worldmodel fit --regularize-guard
noise``; every row also gives the growth over the noise (:func:`growth_over_noise`: a
snapped primitive's rms over the larger of its own fit's and the noise's expected rms) and
the largest growth of a primitive of at least 100 points.

``--auto``: the same scenes segmented automatically (no labels; one segmentation,
regularised after): each fitted primitive stands for the true surface holding most of its
inliers (at least half, same type; the larger of two claiming one surface).

``--mosd DIR``: the mOSD box scans (``learn0``, ``learn10``, ``learn20`` by default),
segmented automatically; without ground-truth directions, per object (mOSD label // 10,
the table being object 0) the planes holding mostly its points, and the angles of every
pair of those planes and of each with the table, before and after, as their deviation from
the nearest of 0 and 90 degrees; and the rms growth. Per pair left inexact, what squaring it
would cost (:func:`square_cost`: the cheaper face turned the least way, its rms growth).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fixtures.scenes import load_scene
from worldmodel.atomic import write_text
from worldmodel.build import build_model_with_labels
from worldmodel.fit.regularize import edge_gaps, regularize
from worldmodel.primitives import Cylinder, Plane, Torus


def _dir(p):
    return p.normal if isinstance(p, Plane) else p.axis if isinstance(p, (Cylinder, Torus)) else None


def pair_errors(model, truth, only=None) -> list[float]:
    # primitives of the truth's type only (a labelled elbow is fitted as what model selection
    # picks, not a torus)
    prims = [p for p in model.primitives if _dir(p) is not None and p.id in truth and truth[p.id].type == p.type
             and (only is None or p.id in only)]
    out = []
    for i, a in enumerate(prims):
        for b in prims[i + 1:]:
            ct = abs(float(_dir(truth[a.id]) @ _dir(truth[b.id])))
            if ct > 1 - 1e-12 or ct < 1e-12:  # truly parallel or orthogonal
                cf = min(1.0, abs(float(_dir(a) @ _dir(b))))
                out.append(abs(math.degrees(math.acos(cf)) - math.degrees(math.acos(min(ct, 1.0)))))
    return out


def corner_gap(model) -> float | None:
    planes = {p.id: p for p in model.primitives if isinstance(p, Plane)}
    if not all(k in planes for k in (0, 1, 2)):
        return None
    n = np.array([planes[k].normal for k in (0, 1, 2)])
    o = np.array([planes[k].offset for k in (0, 1, 2)])
    return float(np.linalg.norm(np.linalg.solve(n, o)))  # the true corner is the origin


def pair_errors_by_id(model, truth) -> dict[tuple[int, int], float]:
    """:func:`pair_errors` keyed by the pair's ids."""
    prims = [p for p in model.primitives if _dir(p) is not None and p.id in truth and truth[p.id].type == p.type]
    out = {}
    for i, a in enumerate(prims):
        for b in prims[i + 1:]:
            ct = abs(float(_dir(truth[a.id]) @ _dir(truth[b.id])))
            if ct > 1 - 1e-12 or ct < 1e-12:
                cf = min(1.0, abs(float(_dir(a) @ _dir(b))))
                out[(a.id, b.id)] = abs(math.degrees(math.acos(cf)) - math.degrees(math.acos(min(ct, 1.0))))
    return out


def inexact_truth_ratios(model_before, model_after, truth, points, ids) -> dict:
    """Per plane in a pair left inexact (> 1e-4 deg) after: the rms it would have at its
    *true* normal (offset refitted) over its own fit's; above 1.1 no snap honouring the 10 %
    guard can make its pairs exact."""
    left = {i for pair, e in pair_errors_by_id(model_after, truth).items() if e > 1e-4 for i in pair}
    before = {p.id: p for p in model_before}
    out = {}
    for k in sorted(left):
        p, t = before.get(k), truth.get(k)
        if isinstance(p, Plane) and isinstance(t, Plane):
            r = points[ids == p.id] @ t.normal
            out[str(k)] = round(float(np.sqrt(np.mean((r - r.mean()) ** 2))) / p.rms, 3)
        else:
            out[str(k)] = None
    return out


def growth_over_noise(before_prims, after_prims, scan, ids, snaps: dict) -> dict:
    """Per snapped primitive, its rms after over the larger of its own fit's and the rms its
    points have about the true shape under the scan's noise
    (:func:`worldmodel.fit.regularize.expected_rms`, the noise estimated from the large
    planes as the noise guard does), minus 1: the growth a snap costs beyond what the noise
    itself costs a fit of that few points. The largest, its primitive, and that primitive's
    points; and the largest growth over its own rms among primitives of at least 100 points."""
    from worldmodel.fit.regularize import _NoiseModel, expected_rms

    vp = scan.viewpoint[:3]
    bef = {p.id: p for p in before_prims if p.source == "fit"}
    own = {}
    for pid, p in bef.items():
        pts = scan.points[ids == pid]
        if p.max_residual and len(pts):
            pts = pts[p.distance(pts) <= p.max_residual * (1 + 1e-9) + 1e-12]
        own[pid] = pts
    noise = _NoiseModel.estimate([(p, own[i]) for i, p in bef.items() if len(own[i])], vp)
    worst, worst_big = (0.0, None, 0), 0.0
    for p in after_prims:
        b = bef.get(p.id)
        if b is None or str(p.id) not in snaps or not b.rms or p.type == "box":
            continue
        pts = own[p.id]
        ref = max(b.rms, expected_rms(p, pts, noise.sigma, vp) if noise is not None else 0.0)
        g = p.rms / ref - 1
        if g > worst[0]:
            worst = (g, p.id, len(pts))
        if len(pts) >= 100:
            worst_big = max(worst_big, p.rms / b.rms - 1)
    return {"noise_sigma_m": noise.sigma if noise is not None else None, "max_rms_growth_over_noise": worst[0],
            "max_rms_growth_over_noise_id": worst[1], "max_rms_growth_over_noise_points": worst[2],
            "max_rms_growth_100_points": worst_big}


def gap_summary(before_prims, after_prims, points, ids_before, ids_after) -> dict:
    """Plane-to-plane edges (:func:`worldmodel.fit.regularize.edge_gaps`) found on the model
    before regularisation, and the same pairs after: how many, and the largest and median
    absolute outline gap of a side that ends at its edge (metres)."""
    before = edge_gaps(before_prims, points, ids_before)
    after = edge_gaps(after_prims, points, ids_after, [(e.a, e.b) for e in before])
    side = lambda es: [abs(g) for e in es for g in (e.gap_a, e.gap_b) if g is not None]  # noqa: E731
    gb, ga = side(before), side(after)
    return {"edges": len(before), "edge_sides": len(gb),
            "max_gap_before_m": max(gb, default=0.0), "median_gap_before_m": float(np.median(gb)) if gb else 0.0,
            "max_gap_after_m": max(ga, default=0.0), "median_gap_after_m": float(np.median(ga)) if ga else 0.0,
            "sides_closed": sum(g < 1e-6 for g in ga), "edges_after": len(after)}


def run_occluded(seed: int, noise: float, guard: str = "rms") -> dict:
    """The occluded pipe (``fixtures/occluded.py``), its two runs labelled apart: how far
    apart their axis lines are, and how far from the true axis, before and after."""
    from fixtures.occluded import PIPE_AXIS_POINT, PIPE_RADIUS, occluded_pipe, split_pipe_labels

    sim = occluded_pipe(seed, noise)
    model, ids = build_model_with_labels(sim.scan, split_pipe_labels(sim), seed=seed, regularize=False,
                                         cover=False, boxes=False)
    fits = [p for p in model.primitives if p.source == "fit"]
    after, snaps = regularize(fits, sim.scan.points, ids, guard=guard, viewpoint=sim.scan.viewpoint[:3])
    x = np.array([1.0, 0, 0])

    def apart(a, b):
        d = b.center - a.center
        return float(np.linalg.norm(d - (d @ a.axis) * a.axis)), math.degrees(math.acos(min(1.0, abs(float(a.axis @ b.axis)))))

    def off_truth(c):  # the axis line's largest distance from the true axis over the pipe's 3 m
        ends = [c.center + (s * 1.5 - c.center @ x) / (c.axis @ x) * c.axis for s in (-1, 1)]
        return max(float(np.linalg.norm((q - PIPE_AXIS_POINT) - ((q - PIPE_AXIS_POINT) @ x) * x)) for q in ends)

    cb = [p for p in fits if isinstance(p, Cylinder)]
    ca = [p for p in after if isinstance(p, Cylinder)]
    sn = {s.id: s for s in snaps}
    (sep_b, ang_b), (sep_a, ang_a) = apart(*cb), apart(*ca)
    return {"scene": "occluded_pipe", "seed": seed, "noise_m": noise, "cylinders": len(cb),
            "axis_gap_before_m": sep_b, "axis_angle_before_deg": ang_b,
            "axis_gap_after_m": sep_a, "axis_angle_after_deg": ang_a,
            "worst_off_truth_before_m": max(off_truth(c) for c in cb),
            "worst_off_truth_after_m": max(off_truth(c) for c in ca),
            "radius_error_before": [c.radius / PIPE_RADIUS - 1 for c in cb],
            "radius_error_after": [c.radius / PIPE_RADIUS - 1 for c in ca],
            "relations": [sn[c.id].relation for c in ca],
            "max_rms_growth": max(a.rms / b.rms - 1 for a, b in zip(ca, cb))}


def _deviation(a, b) -> float:
    """Angle between two directions (up to sign) from the nearest of parallel/orthogonal."""
    ang = math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))
    return min(ang, abs(90.0 - ang))


def run_auto(name: str, seed: int, guard: str = "rms") -> dict:
    """A scene segmented automatically; fitted primitives matched to the truth by inliers."""
    sim = load_scene(name, seed)
    model, ids = build_model_with_labels(sim.scan, seed=seed, regularize=False, cover=False, boxes=False)
    fits = [p for p in model.primitives if p.source == "fit"]
    after, snaps = regularize(fits, sim.scan.points, ids, guard=guard, viewpoint=sim.scan.viewpoint[:3])
    labels = sim.labels[sim.scan.source_index] if sim.labels.shape != (len(sim.scan),) else sim.labels
    owner: dict[int, tuple[int, int]] = {}  # truth id -> (fitted id, inliers)
    for p in fits:
        lab = labels[ids == p.id]
        lab = lab[lab >= 0]
        if len(lab) == 0:
            continue
        k = int(np.bincount(lab).argmax())
        if np.mean(lab == k) >= 0.5 and sim.surfaces[k].type == p.type and owner.get(k, (0, -1))[1] < len(lab):
            owner[k] = (p.id, len(lab))
    fit_to_truth = {f: k for k, (f, _) in owner.items()}

    def relabel(prims):
        class _M:
            primitives = [replace(p, id=fit_to_truth[p.id]) for p in prims if p.id in fit_to_truth]
        return _M

    from dataclasses import replace

    truth = {s.id: s for s in sim.surfaces}
    eb, ea = pair_errors(relabel(fits), truth), pair_errors(relabel(after), truth)
    rb = {p.id: p.rms for p in fits}
    growth = max((p.rms / rb[p.id] - 1 for p in after if rb.get(p.id)), default=0.0)
    rel: dict[str, int] = {}
    for s in snaps:
        rel[s.relation] = rel.get(s.relation, 0) + 1
    snapped = {fit_to_truth[s.id] for s in snaps if s.kept and s.relation != "none" and s.id in fit_to_truth}
    es = pair_errors(relabel(after), truth, snapped)
    gaps = gap_summary(fits, after, sim.scan.points, ids, ids)
    return {**gaps, "scene": name, "seed": seed, "segmentation": "automatic", "fitted": len(fits), "matched": len(owner),
            "pairs": len(eb), "max_pair_error_before_deg": max(eb, default=0.0),
            "max_pair_error_after_deg": max(ea, default=0.0), "snapped_pairs": len(es),
            "max_pair_error_after_snapped_deg": max(es, default=0.0), "max_rms_growth": growth,
            "rejected": sum(not s.kept for s in snaps), "relations": rel}


def square_cost(a, b, pts) -> float:
    """The rms growth of plane ``a`` over its own points (offset refitted) when its normal
    turns, the least way, to exactly parallel or orthogonal to plane ``b``'s (held)."""
    n, m = a.normal, b.normal
    c = float(n @ m)
    if abs(c) >= math.cos(math.pi / 4):  # nearest parallel
        t = m if c >= 0 else -m
    else:  # nearest orthogonal: n without its component along m
        t = n - c * m
        t = t / np.linalg.norm(t)
    r = pts @ t
    return float(np.sqrt(np.mean((r - r.mean()) ** 2))) / a.rms - 1


def run_mosd(path: Path, seed: int = 0, guard: str = "rms") -> dict:
    """An mOSD scan: angles between the planes of each labelled object and the table."""
    from worldmodel.io import load_scan

    scan = load_scan(path)
    label = scan.attributes["label"].astype(np.int64)  # per finite point
    model, ids = build_model_with_labels(scan, seed=seed, regularize=False, cover=False, boxes=False)
    fits = [p for p in model.primitives if p.source == "fit"]
    after, snaps = regularize(fits, scan.points, ids, guard=guard,
                              viewpoint=scan.viewpoint[:3] if guard == "noise" else None)
    by_snap = {s.id: s for s in snaps}
    obj = {}
    for p in fits:
        if not isinstance(p, Plane):
            continue
        lab = label[ids == p.id]
        lab = lab[lab > 0] // 10  # 0: the table (labels 1-9), 2, 3, ...: the objects
        if len(lab) and np.mean(lab == np.bincount(lab).argmax()) >= 0.5:
            obj.setdefault(int(np.bincount(lab).argmax()), []).append(p.id)
    table = max(obj.get(0, []), key=lambda i: next(p.inliers for p in fits if p.id == i), default=None)
    bef = {p.id: p for p in fits}
    aft = {p.id: p for p in after}
    pairs = []
    for o, faces in sorted(obj.items()):
        if o == 0:
            continue
        cand = faces + ([table] if table is not None else [])
        for i, a in enumerate(cand):
            for b in cand[i + 1:]:
                if a not in faces and b not in faces:
                    continue
                pairs.append({"object": o, "planes": [a, b], "with_table": table in (a, b),
                              "before_deg": round(_deviation(bef[a].normal, bef[b].normal), 4),
                              "after_deg": round(_deviation(aft[a].normal, aft[b].normal), 6),
                              "kept": [by_snap[i].kept for i in (a, b)],
                              "relations": [by_snap[i].relation for i in (a, b)]})
    growth = max((aft[i].rms / bef[i].rms - 1 for i in bef if bef[i].rms > 0), default=0.0)
    own = {}
    for i, p in bef.items():
        q = scan.points[ids == i]
        own[i] = q[p.distance(q) <= p.max_residual * (1 + 1e-9) + 1e-12] if p.max_residual else q
    for pr in pairs:  # what squaring a pair left inexact would cost: the cheaper face turned
        if pr["after_deg"] >= 1e-4:
            a, b = pr["planes"]
            pr["rms_growth_to_square"] = round(min(square_cost(bef[a], bef[b], own[a]),
                                                   square_cost(bef[b], bef[a], own[b])), 4)
    left_cost = [pr["rms_growth_to_square"] for pr in pairs if "rms_growth_to_square" in pr]
    return {"scene": path.stem, "segmentation": "automatic", "planes": sum(isinstance(p, Plane) for p in fits),
            "object_planes": {str(k): v for k, v in obj.items()}, "pairs": pairs,
            "max_pair_deviation_before_deg": max((p["before_deg"] for p in pairs), default=0.0),
            "max_pair_deviation_after_deg": max((p["after_deg"] for p in pairs), default=0.0),
            # pairs made exactly parallel/orthogonal, how far off they were, and those left
            "exact_pairs": sum(p["after_deg"] < 1e-4 for p in pairs),
            "max_before_of_exact_deg": max((p["before_deg"] for p in pairs if p["after_deg"] < 1e-4), default=0.0),
            "left_pairs_deg": sorted(p["after_deg"] for p in pairs if p["after_deg"] >= 1e-4),
            "max_rms_growth": growth, "rejected": sum(not s.kept for s in snaps),
            # of the pairs left inexact, how many one face could square within the 10 % guard
            "left_squarable_within_guard": sum(c <= 0.10 for c in left_cost),
            "min_left_rms_growth_to_square": min(left_cost, default=None),
            "snaps": {str(s.id): {"relation": s.relation, "moved_deg": round(s.moved_deg, 4), "kept": s.kept,
                                  "sigma_deg": round(s.sigma_deg, 4), "tolerance_deg": round(s.tolerance_deg, 3)}
                      for s in snaps}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/benchmarks/regularize")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scenes", default="corner,pipe_rack,pipe_rack_elbows")
    ap.add_argument("--auto", action="store_true", help="segment the scenes automatically (no labels)")
    ap.add_argument("--mosd", metavar="DIR", help="the mOSD scans' folder (../shared/scans/mosd)")
    ap.add_argument("--mosd-scans", default="learn0,learn10,learn20")
    ap.add_argument("--guard", choices=("rms", "noise"), default="rms",
                    help="the snaps' guard (worldmodel.fit.regularize.regularize): rms growth, or the noise model")
    ap.add_argument("--occluded", action="store_true",
                    help="the occluded pipe (two runs of one pipe) at 1 and 2.5 mm noise instead of the scenes")
    args = ap.parse_args(argv)
    rows = []
    if args.occluded:
        for noise in (0.001, 0.0025):
            for seed in (int(s) for s in args.seeds.split(",")):
                rows.append(run_occluded(seed, noise, args.guard))
                print(json.dumps(rows[-1]))
        args.scenes = ""
    if args.mosd:
        for stem in args.mosd_scans.split(","):
            row = run_mosd(Path(args.mosd) / f"{stem}.pcd", guard=args.guard)
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k not in ("pairs", "snaps")}))
    for name in ([] if args.mosd or not args.scenes else args.scenes.split(",")):
        if args.auto:
            for seed in (int(s) for s in args.seeds.split(",")):
                rows.append(run_auto(name, seed, args.guard))
                print(json.dumps(rows[-1]))
            continue
        for seed in (int(s) for s in args.seeds.split(",")):
            sim = load_scene(name, seed)
            truth = {s.id: s for s in sim.surfaces}
            before, before_ids = build_model_with_labels(sim.scan, sim.labels, seed=seed, regularize=False)
            # as `worldmodel fit [--regularize-guard noise]` builds it (boxes from the snapped faces)
            after, after_ids = build_model_with_labels(sim.scan, sim.labels, seed=seed, regularize_guard=args.guard)
            snaps = after.stats.get("regularization", {})
            eb, ea = pair_errors(before, truth), pair_errors(after, truth)
            rb = {p.id: p.rms for p in before.primitives}
            growth = max((p.rms / rb[p.id] - 1 for p in after.primitives if rb.get(p.id) and str(p.id) in snaps),
                         default=0.0)
            box_growth = max((p.rms / rb[p.id] - 1 for p in after.primitives if rb.get(p.id) and p.type == "box"
                              and str(p.id) in after.stats.get("boxes", {})), default=0.0)
            over_noise = growth_over_noise(before.primitives, after.primitives, sim.scan, before_ids, snaps)
            rel = {}
            for s in snaps.values():
                rel[s["relation"]] = rel.get(s["relation"], 0) + 1
            snapped = {int(k) for k, s in snaps.items() if s["kept"] and s["relation"] != "none"}
            es = pair_errors(after, truth, snapped)
            row = {"scene": name, "seed": seed, "pairs": len(eb), "max_pair_error_before_deg": max(eb, default=0.0),
                   "max_pair_error_after_deg": max(ea, default=0.0), "snapped_pairs": len(es),
                   "max_pair_error_after_snapped_deg": max(es, default=0.0), "max_rms_growth": growth,
                   "max_box_rms_growth": box_growth, **over_noise,
                   "rejected": sum(not s["kept"] for s in snaps.values()), "relations": rel,
                   "inexact_rms_ratio_at_truth": inexact_truth_ratios(before.primitives, after, truth,
                                                                      sim.scan.points, before_ids),
                   **gap_summary(before.primitives, after.primitives, sim.scan.points, before_ids, after_ids),
                   "max_moved_deg": max((s["moved_deg"] for s in snaps.values()), default=0.0)}
            # pairs left inexact that no infeasible primitive (rms at its true direction > 1.1 x
            # its own fit's) explains
            ratios = row["inexact_rms_ratio_at_truth"]
            infeasible = {k for k, v in ratios.items() if v is not None and v > 1.1}
            left = [e for (a, b), e in pair_errors_by_id(after, truth).items()
                    if e > 1e-4 and str(a) not in infeasible and str(b) not in infeasible]
            row["infeasible"] = sorted(infeasible, key=int)
            row["inexact_pairs_without_infeasible"] = len(left)
            row["max_error_without_infeasible_deg"] = max(left, default=0.0)
            if name == "corner":
                row["corner_gap_before_m"], row["corner_gap_after_m"] = corner_gap(before), corner_gap(after)
            rows.append(row)
            print(json.dumps(row))
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    name = "regularize-mosd.json" if args.mosd else "regularize-occluded.json" if args.occluded \
        else "regularize-auto.json" if args.auto else "regularize.json"
    if args.guard != "rms":
        name = name.replace(".json", f"-{args.guard}.json")
    write_text(out / name, json.dumps({"format": "worldmodel-regularize", "version": 1, "rows": rows},
                                                   indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
