"""End to end without labels: ``build_model`` and ``worldmodel fit`` segment automatically."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import fixtures
from fixtures.metrics import adjusted_rand_index
from worldmodel.build import build_model_with_labels
from worldmodel.cli import main
from worldmodel.io import save_points
from worldmodel.model import WorldModel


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

    # every field the build writes is documented in the README's "File formats" section
    # (the interfaces allow additive fields; undocumented ones are of no use to a reader)
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    formats = readme[readme.index("## File formats"):readme.index("### Exports")]
    doc = model.to_dict()
    base = {"input_points", "raw_triangles", "model_triangles", "parameters", "seconds", "primitives",
            "triangle_reduction", "point_to_parameter_reduction"}
    undocumented = [k for k in doc["stats"] if k not in base and f"`{k}`" not in formats]
    fields = {k for q in doc["primitives"] for k in q} - {"id", "type", "inliers", "rms", "max_residual",
                                                          "quadric_class"}
    geometry = {"normal", "offset", "polygon", "center", "rotation", "size", "axis", "radius", "height"}
    undocumented += [k for k in fields - geometry if f"`{k}`" not in formats]
    assert not undocumented, undocumented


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


def _model_distances(sim, model, ids):
    d = np.full(len(ids), np.inf)
    for p in model.primitives:
        sel = ids == p.id
        d[sel] = p.distance(sim.points[sel])
    return d


@pytest.mark.parametrize("scene", ["pipe_rack", "quadric_zoo"])
def test_models_of_the_simulated_scenes_meet_the_issue_criteria(scene):
    """The issue's criteria on the world model itself (after the fitting core): every
    ground-truth surface's points mostly on one primitive of its type or quadric class,
    at most two primitives that are no surface's, >= 95 % of the surface points within
    1 cm of their primitive, every gross outlier unmodeled."""
    from fixtures.scenes import load_scene

    sim = load_scene(scene, seed=0)
    model, ids = build_model_with_labels(sim.scan, None, seed=0)
    by_id = {p.id: p for p in model.primitives}
    d = _model_distances(sim, model, ids)
    on = sim.labels >= 0
    assert np.mean(d[on] < 0.01) >= 0.95
    assert np.all(ids[sim.outliers] < 0)
    kinds = sim.info.get("kinds")
    best = set()
    for k, surf in enumerate(sim.surfaces):
        mine = sim.labels == k
        if mine.sum() < 300:
            continue
        pid = np.bincount(ids[mine][ids[mine] >= 0]).argmax()
        best.add(int(pid))
        prim = by_id[int(pid)]
        assert np.mean(ids[mine] == pid) > 0.75, (k, surf.type)
        if kinds is not None and "planes" in kinds[k]:
            # a pair of planes is modelled as its two planes
            assert prim.type == "plane", (kinds[k], prim.type)
        elif surf.type == "quadric":
            assert prim.quadric_class == surf.quadric_class, (kinds[k], prim.type, prim.quadric_class)
        else:
            assert prim.type == surf.type, (k, surf.type, prim.type)
        if surf.type in ("cylinder", "sphere"):
            assert abs(prim.radius - surf.radius) < 0.05 * surf.radius, (k, prim.radius, surf.radius)
        if surf.type == "cylinder":
            assert abs(prim.axis @ surf.axis) > math.cos(math.radians(3))
    # anything else is the second plane of a two-plane class
    extra = [p for p in model.primitives if p.id not in best and p.source == "fit"]  # residual obstacles are no fit
    assert len(extra) <= 2, [(p.type, p.inliers) for p in extra]
