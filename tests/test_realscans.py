"""Real scans as they come (issue 15): duplicated points, unorganized clouds, other units,
quantized depth. Each large scan is segmented once per module (module-scoped fixtures)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fixtures
from worldmodel import WorldModel
from worldmodel.build import build_model
from worldmodel.cli import main
from worldmodel.io import load_scan

ROOM_SCAN = fixtures.DATA / "room_scan2.pcd"


def _same_primitive(a, b, tol: float) -> bool:
    """Same type and, for planes, normals within 0.5 degrees and offsets within ``tol``;
    for curved shapes, centres / apexes within ``tol``."""
    if a.type != b.type:
        return False
    if a.type == "plane":
        return float(a.normal @ b.normal) > np.cos(np.radians(0.5)) and abs(a.offset - b.offset) < tol
    ca = getattr(a, "center", getattr(a, "apex", None))
    cb = getattr(b, "center", getattr(b, "apex", None))
    return ca is None or float(np.linalg.norm(np.asarray(ca) - np.asarray(cb))) < tol


def test_duplicated_room_scan_gives_the_model_of_its_deduplicated_copy(tmp_path, capfd):
    scan = load_scan(ROOM_SCAN)
    model_path, labels_path = tmp_path / "room.json", tmp_path / "labels.npy"
    assert main(["--quiet", "fit", str(ROOM_SCAN), "-o", str(model_path), "--point-labels", str(labels_path),
                 "--no-raw-mesh"]) == 0
    err = capfd.readouterr().err
    warnings = [line for line in err.splitlines() if "duplicate points" in line]
    model = WorldModel.load(model_path)
    dup = model.stats["duplicate_points"]
    # 56 433 points repeat another exactly (np.unique below); a few hundred more lie
    # within 2 % of the local spacing of another
    _, first = np.unique(scan.points, axis=0, return_index=True)
    assert len(scan) - len(first) == 56433
    assert 56433 <= dup <= 56433 + 1000
    assert len(warnings) == 1 and str(dup) in warnings[0] and "room_scan2.pcd" in warnings[0]

    # the de-duplicated copy (first occurrences, file order kept) gives the same model
    clean = build_model(scan.subset(np.sort(first)), seed=0)
    assert len(model.primitives) >= 15  # the failure this guards against: 0 primitives
    assert len(model.primitives) == len(clean.primitives)
    unmatched = [p for p in model.primitives
                 if not any(_same_primitive(p, q, 0.01) for q in clean.primitives)]
    assert not unmatched

    # one label per input point in file order; a copy has its representative's label
    labels = np.load(labels_path)
    assert labels.shape == (scan.input_points,)
    per_point = labels[scan.source_index]
    groups = {}
    for row, lab in zip(map(tuple, scan.points), per_point):
        groups.setdefault(row, set()).add(int(lab))
    assert all(len(v) == 1 for v in groups.values())
    assert np.count_nonzero(per_point >= 0) == sum(p.inliers for p in model.primitives)
    assert json.loads(model_path.read_text())["stats"]["duplicate_points"] == dup
