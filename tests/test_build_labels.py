"""build_model / `worldmodel fit --labels`: each labelled segment becomes a primitive with
the label as its id; the per-point labels come back in file order."""

import json

import numpy as np
import pytest
from seeding import sweep

from worldmodel import Scan
from worldmodel.build import build_model, build_model_with_labels
from worldmodel.cli import main
from worldmodel.primitives import Cylinder, Plane, Sphere


def scene(rng):
    """A floor, a cylinder and a sphere, 1 mm noise, 30 clutter points, per-point labels."""
    uv = rng.uniform(-1, 1, (600, 2))
    floor = np.column_stack([uv, np.zeros(len(uv))])
    a, z = rng.uniform(0, np.pi, 400), rng.uniform(0, 0.8, 400)
    cyl = np.column_stack([0.5 + 0.2 * np.cos(a), 0.2 * np.sin(a), z])
    th, ph = rng.uniform(0, 0.45 * np.pi, 300), rng.uniform(0, 2 * np.pi, 300)
    sph = np.column_stack([-0.5 + 0.15 * np.sin(th) * np.cos(ph), 0.15 * np.sin(th) * np.sin(ph),
                           0.4 + 0.15 * np.cos(th)])
    clutter = rng.uniform(-1, 1, (30, 3)) + [0, 0, 1.5]
    pts = np.vstack([floor, cyl, sph, clutter])
    pts = pts + rng.normal(size=pts.shape) * 0.001
    labels = np.r_[np.full(600, 7), np.full(400, 2), np.full(300, 5), np.full(30, -1)]
    return pts, labels


def test_build_model_fits_each_label(rng):
    pts, labels = scene(rng)
    labels = labels.copy()
    labels[:4] = 9  # a 4-point segment cannot be fitted
    model, ids = build_model_with_labels(Scan(points=pts), labels, seed=0)
    by_id = {p.id: p for p in model.primitives if p.source == "fit"}  # residual obstacles follow
    assert set(by_id) == {2, 5, 7}
    assert isinstance(by_id[7], Plane) and abs(by_id[7].normal[2]) > 0.9999
    assert isinstance(by_id[2], Cylinder) and by_id[2].radius == pytest.approx(0.2, rel=0.01)
    assert isinstance(by_id[5], Sphere) and by_id[5].radius == pytest.approx(0.15, rel=0.01)
    assert by_id[2].height == pytest.approx(0.8, rel=0.02)
    # The 30 unlabelled points, the tiny segment and the few rejected segment outliers
    # are unmodeled.
    assert np.all(ids[:4] == -1)
    assert "9" in model.stats["unfitted_segments"]
    assert 34 <= model.unmodeled_points <= 34 + 0.01 * len(pts)
    assert model.unmodeled_points == len(pts) - sum(p.inliers for p in by_id.values())
    # the fits' data reduction (the residual boxes over the 30 scattered clutter points add 15
    # numbers each)
    fit_params = sum(p.parameters for p in by_id.values())
    assert len(pts) * 3 / fit_params > 50
    assert build_model(Scan(points=pts[4:]), labels[4:]).primitives[0].id in (2, 5, 7)


def test_fit_command_with_labels_and_point_labels(tmp_path, rng, capsys):
    pts, labels = scene(rng)
    pts = pts.copy()
    pts[[10, 1200]] = np.nan  # non-finite points stay in the file order as -2
    np.save(tmp_path / "scan.npy", pts)
    np.save(tmp_path / "labels.npy", labels)
    out, pl = tmp_path / "model.json", tmp_path / "ids.npy"
    code = main(["--quiet", "fit", str(tmp_path / "scan.npy"), "--labels", str(tmp_path / "labels.npy"),
                 "-o", str(out), "--point-labels", str(pl), "--no-raw-mesh"])
    assert code == 0
    text = capsys.readouterr().out
    assert "cylinder" in text and "sphere" in text and "plane" in text
    doc = json.loads(out.read_text())
    fits = [p for p in doc["primitives"] if p.get("source", "fit") == "fit"]
    assert doc["format"] == "worldmodel" and len(fits) == 3
    # the 30 clutter points (one cloud over 2 m) are covered by residual obstacles
    residual = [p for p in doc["primitives"] if p.get("source") == "residual"]
    cov = doc["stats"]["coverage"]
    assert len(residual) == cov["residual_obstacles"] and sum(p["inliers"] for p in residual) == cov["residual_points"]
    assert all(p["margin"] > 0 for p in doc["primitives"])
    ids = np.load(pl)
    assert ids.dtype == np.int64 and ids.shape == (len(pts),)
    assert ids[10] == -2 and ids[1200] == -2
    finite = np.isfinite(pts).all(axis=1)
    # Labelled points keep their label unless rejected as outliers (rare at 1 mm noise).
    agree = (ids[finite] == labels[finite]) | (ids[finite] == -1)
    assert agree.all()
    assert np.mean(ids[finite] == labels[finite]) > 0.98
    assert set(np.unique(ids)) <= {-2, -1, 2, 5, 7}


def test_fit_segment_command(tmp_path, capsys):
    rng = np.random.default_rng(sweep(2))
    a = rng.uniform(0, 2 * np.pi, 400)
    z = rng.uniform(0, 1, 400)
    np.save(tmp_path / "cyl.npy", np.column_stack([0.3 * np.cos(a), 0.3 * np.sin(a), z]))
    assert main(["fit-segment", str(tmp_path / "cyl.npy")]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["type"] == "cylinder" and d["radius"] == pytest.approx(0.3, rel=1e-3)
    np.save(tmp_path / "line.npy", np.outer(np.linspace(0, 1, 50), [1.0, 1.0, 1.0]))
    assert main(["fit-segment", str(tmp_path / "line.npy"), "--kind", "quadric"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "collinear" in err[0]
