"""Real scans as they come: ``worldmodel fit`` on every scan of a folder, one table per scan.

For each PCD under the scans folder (default ``../shared/scans``, mOSD's in ``mosd/``) and,
for organized mOSD scans, the same scan with its grid stripped (``*-nogrid``), the scan is
fitted as ``worldmodel fit SCAN -o MODEL.json --no-raw-mesh`` would (load, duplicates,
preprocessing, segmentation, fitting; timed from loading to the model, in this process)
and reported: points, organized or not, seconds, fitted primitives by type (assembled boxes
included) and the residual obstacles' count, the unmodelled
share, duplicates merged, the units check, the detected depth quantization, the smallest
plane rms over the noise model at its points (median over the plane's points of
``Preprocessed.noise_at``), and on mOSD's labelled scenes the table's share on one plane
and the IoU of every labelled object part with the primitive covering most of it (once
more with every assembled box holding its faces' points: mOSD labels a box's visible faces
as one part).

Usage: ``python benchmarks/real_scans.py [SCANS_DIR] [-o OUT_DIR] [--only NAMES] [--parts]``
(default ``out/benchmarks/real_scans/``); writes ``real_scans.json`` and ``real_scans.md``
there and prints the Markdown table; ``--parts`` prints per labelled part the primitives
holding its points and what else they hold (also in the JSON, ``parts_detail``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from fixtures.mosd import mosd_scores, part_breakdown
from worldmodel.atomic import write_text
from worldmodel.build import build_model_with_labels
from worldmodel.io import load_scan
from worldmodel.preprocess import preprocess
from worldmodel.progress import set_quiet
from worldmodel.scan import Scan
from worldmodel.units import units_warning


def strip_grid(scan: Scan) -> Scan:
    """The same points without their sensor grid (what an unorganized file gives)."""
    return Scan(points=scan.points, source_index=scan.source_index, input_points=scan.input_points,
                attributes=scan.attributes, viewpoint=scan.viewpoint, path=scan.path)


def run_one(name: str, scan: Scan, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    model, ids = build_model_with_labels(scan, seed=seed)
    seconds = time.perf_counter() - t0
    pre = preprocess(scan)  # the noise model the ratio refers to (the segmentation's own)
    origin = scan.viewpoint[:3]
    ratios = []
    for p in model.primitives:
        if p.type == "plane":
            pts = scan.points[ids == p.id]
            ratios.append(p.rms / float(np.median(pre.noise_at(pts, origin))))
    q = pre.quantization
    row = {
        "scan": name, "points": int(scan.input_points), "finite_points": int(len(scan)),
        "organized": scan.grid_shape is not None, "seconds": round(seconds, 2),
        "primitives": len(model.primitives),
        # fitted primitives (assembled boxes included) by type; the residual obstacles apart
        "by_type": dict(sorted(Counter(p.type for p in model.primitives if p.source != "residual").items())),
        "residual_obstacles": sum(p.source == "residual" for p in model.primitives),
        "unmodelled": round(float(np.mean(ids < 0)), 4),
        "duplicates": int(model.stats.get("duplicate_points", 0)),
        "units_warning": units_warning(scan),
        "noise_m": pre.noise, "noise_exponent": pre.noise_exponent, "noise_range_m": pre.noise_range,
        "quantization": None if q is None else {
            "depth": "range" if q.axis is None else "axis", "coefficient": q.coefficient,
            "exponent": q.exponent, "levels": q.levels},
        "min_plane_rms_over_noise": round(min(ratios), 3) if ratios else None,
    }
    if "label" in scan.attributes:
        truth = scan.attributes["label"].astype(np.int64)
        share, ious = mosd_scores(truth, ids)
        # a box seen as two or three faces is one mOSD part: scored once more with every
        # assembled box holding its faces' points (stats["boxes"])
        boxes = {int(k): v for k, v in model.stats.get("boxes", {}).items()}
        _, box_ious = mosd_scores(truth, ids, boxes)
        row["mosd"] = {"table_share": round(share, 3), "part_ious": [round(v, 3) for v in ious],
                       "parts_at_iou_0_5": int(sum(v >= 0.5 for v in ious)), "parts": len(ious),
                       "part_ious_with_boxes": [round(v, 3) for v in box_ious],
                       "parts_at_iou_0_5_with_boxes": int(sum(v >= 0.5 for v in box_ious)),
                       # per part: what holds its points and what else those hold
                       "parts_detail": part_breakdown(truth, ids, boxes, {p.id: p.type for p in model.primitives})}
    return row


def parts_text(row: dict) -> str:
    """One line per labelled part of a row (``--parts``): label, points, unmodelled share,
    IoU by primitive [with boxes], and the primitives holding most of it as
    ``id:type:on-part/all``."""
    lines = []
    for d in row.get("mosd", {}).get("parts_detail", []):
        held = ", ".join(f"{h['id']}:{h['type']}:{h['on_part']}/{h['points']}" for h in d["holders"])
        lines.append(f"{row['scan']} part {d['label']}: {d['points']} points, {d['unmodelled']:.0%} unmodelled, "
                     f"IoU {d['iou']:.3f} [{d['iou_with_boxes']:.3f}]; held by {held or 'none'}")
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    lines = ["| scan | points (finite) | organized | fit s | primitives by type | unmodelled | duplicates "
             "| quantized depth | min plane rms / noise | mOSD: table on one plane, parts with IoU >= 0.5 "
             "(a box's faces as one) |",
             "| --- | ---: | --- | ---: | --- | ---: | ---: | --- | ---: | --- |"]
    for r in rows:
        types = ", ".join(f"{v} {k}" for k, v in r["by_type"].items()) or "-"
        types += f" (+{r['residual_obstacles']} residual)" if r.get("residual_obstacles") else ""
        q = r["quantization"]
        qs = "-" if q is None else (f"{q['depth']}, step {q['coefficient'] * 1000:.2g} mm"
                                    + (f" x d^{q['exponent']:.1f}" if q["exponent"] > 0.05 else ""))
        m = r.get("mosd")
        ms = "-" if m is None else (f"{m['table_share']:.1%}, {m['parts_at_iou_0_5']} / {m['parts']} "
                                    f"({m['parts_at_iou_0_5_with_boxes']} / {m['parts']})")
        ratio = "-" if r["min_plane_rms_over_noise"] is None else f"{r['min_plane_rms_over_noise']:.2f}"
        lines.append(f"| {r['scan']} | {r['points']:,} ({r['finite_points']:,}) | "
                     f"{'yes' if r['organized'] else 'no'} | {r['seconds']:.1f} | {types} | "
                     f"{r['unmodelled']:.1%} | {r['duplicates']:,} | {qs} | {ratio} | {ms} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scans", nargs="?", default=str(Path(__file__).resolve().parents[1] / ".." / "shared" / "scans"))
    ap.add_argument("-o", "--output", default="out/benchmarks/real_scans")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parts", action="store_true",
                    help="print per labelled part what holds its points (stderr)")
    ap.add_argument("--only", default=None, help="comma-separated scan names to run (e.g. test56_unorganized.pcd)")
    args = ap.parse_args(argv)
    set_quiet(True)
    root = Path(args.scans)
    files = sorted(root.glob("*.pcd")) + sorted(root.glob("mosd/*.pcd"))
    rows = []
    if args.only:
        files = [f for f in files if f.name in set(args.only.split(","))]
    for f in files:
        scan = load_scan(f)
        cases = [(f.name, scan)]
        if scan.grid_shape is not None and "label" in scan.attributes:
            cases.append((f.stem + "-nogrid", strip_grid(scan)))
        for name, s in cases:
            rows.append(run_one(name, s, args.seed))
            print(json.dumps(rows[-1]), flush=True)
            if args.parts and "mosd" in rows[-1]:
                print(parts_text(rows[-1]), file=sys.stderr, flush=True)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                       "load_average": os.getloadavg()}, "rows": rows}
    write_text(out / "real_scans.json", json.dumps(doc, indent=1))
    table = markdown(rows)
    write_text(out / "real_scans.md", table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
