"""End to end without labels: ``build_model`` and ``worldmodel fit`` segment automatically."""

import json
import math

import numpy as np
import pytest

import fixtures
from worldmodel.build import build_model_with_labels
from worldmodel.cli import main
from worldmodel.io import save_points
from worldmodel.model import WorldModel

from test_segment import adjusted_rand_index


@pytest.fixture(scope="module")
def corner():
    from fixtures.scenes import load_scene

    return load_scene("corner", seed=1)


def test_build_model_without_labels_models_the_corner(corner):
    sim = corner
    model, ids = build_model_with_labels(sim.scan, None, seed=0)
    assert model.extra_stats["segmentation"] == "automatic"
    types = sorted(p.type for p in model.primitives)
    assert types.count("cylinder") == 1 and types.count("plane") >= 7
    by_id = {p.id: p for p in model.primitives}
    # every point on a ground-truth primitive: within 1 cm of the primitive it is assigned to
    on = sim.labels >= 0
    d = np.full(len(ids), np.inf)
    for pid, prim in by_id.items():
        sel = ids == pid
        d[sel] = prim.distance(sim.points[sel])
    assert np.mean(d[on] < 0.01) >= 0.95
    assert model.unmodeled_points == int(np.sum(ids < 0))
    drum = next(p for p in model.primitives if p.type == "cylinder")
    truth = sim.surfaces[3]
    assert abs(drum.radius - truth.radius) < 0.05 * truth.radius
    assert abs(drum.axis @ truth.axis) > math.cos(math.radians(3))
    assert abs(drum.height - 0.9) < 0.1


def test_fit_command_point_labels_agree_with_ground_truth(corner, tmp_path):
    sim = corner
    h, w = sim.scan.grid_shape
    full = np.full((h * w, 3), np.nan)
    full[sim.scan.source_index] = sim.points
    scan_path = tmp_path / "corner.pcd"
    save_points(scan_path, full, grid_shape=(h, w), viewpoint=sim.scan.viewpoint)
    out, labels_path = tmp_path / "corner.json", tmp_path / "labels.npy"
    assert main(["--quiet", "fit", str(scan_path), "-o", str(out), "--point-labels", str(labels_path)]) == 0
    model = WorldModel.load(out)
    labels = np.load(labels_path)
    assert labels.shape == (h * w,)
    assert np.all(labels[np.setdiff1d(np.arange(h * w), sim.scan.source_index)] == -2)
    ids = {p.id for p in model.primitives}
    assert set(np.unique(labels[labels >= 0]).tolist()) <= ids
    finite = labels[sim.scan.source_index]
    assert adjusted_rand_index(finite, sim.labels) > 0.9
    for k in (0, 1, 2, 3):  # the big surfaces: one primitive each, IoU > 0.9
        on = sim.labels == k
        pid = np.bincount(finite[on][finite[on] >= 0]).argmax()
        iou = np.sum(on & (finite == pid)) / np.sum(on | (finite == pid))
        assert iou > 0.9


def test_fit_command_on_the_mug_scan_finds_the_table_and_the_mug(tmp_path):
    out, labels_path = tmp_path / "mug.json", tmp_path / "mug.npy"
    assert main(["--quiet", "fit", str(fixtures.MUG_SCAN), "-o", str(out),
                 "--point-labels", str(labels_path)]) == 0
    data = json.loads(out.read_text())
    prims = data["primitives"]
    table = max((p for p in prims if p["type"] == "plane"), key=lambda p: p["inliers"])
    assert table["inliers"] > 80_000
    normal = np.array(table["normal"])
    # the mug: a cylinder standing on the table, of a mug's radius
    mugs = [p for p in prims if p["type"] == "cylinder" and 0.035 <= p["radius"] <= 0.05
            and abs(np.dot(p["axis"], normal)) > math.cos(math.radians(10)) and p["inliers"] > 2000]
    assert mugs, [(p["type"], p.get("radius"), p["inliers"]) for p in prims]
    labels = np.load(labels_path)
    assert labels.shape == (307_200,)
    assert np.count_nonzero(labels == -2) == 307_200 - data["source"]["finite_points"]
    assert np.count_nonzero(labels == table["id"]) == table["inliers"]
    assert data["unmodeled_points"] == np.count_nonzero(labels == -1)
