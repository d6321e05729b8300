"""Complete coverage: no dense scan point outside the obstacle set (checked with the compiled
checker, an independent implementation of the solids), isolated outliers dropped only by the
documented test, thin structures kept, residual obstacles in the JSON and every consumer."""

import numpy as np
import pytest

from worldmodel.build import build_model_with_labels
from worldmodel.cover import (
    cover_points,
    isolated_outliers,
    residual_boxes,
    second_neighbour_distance,
)
from worldmodel.model import WorldModel
from worldmodel.pieces import model_pieces
from worldmodel.primitives import Plane, Sphere
from worldmodel.solids import pieces_distance


def _outside(model, points):
    """Compiled-checker distance of each point to the model's obstacle set (margins applied)."""
    from planning.collision import FastChecker

    return FastChecker(model).point_distance(points) > 1e-9


@pytest.mark.parametrize("scene", ["corner", "pipe_rack"])
def test_no_dense_scan_point_outside_the_obstacle_set(scene):
    from fixtures.scenes import load_scene

    sim = load_scene(scene, seed=0)
    model, _ = build_model_with_labels(sim.scan, seed=0)
    fits = [p for p in model.primitives if p.source == "fit"]
    cov = cover_points(sim.scan.points, fits, max(p.id for p in fits) + 1, sim.scan.viewpoint[:3])
    out = _outside(model, sim.scan.points)
    assert not np.any(out & ~cov.outliers)  # every point not dropped is inside
    assert model.stats["coverage"]["isolated_outliers"] == int(cov.outliers.sum()) > 0
    # the test drops only the scanner's gross outliers (truth), never a surface's point
    assert not np.any(cov.outliers & ~sim.outliers)
    assert len(model.primitives) > len(fits)  # the outliers it keeps and the unmodelled edges


@pytest.mark.slow
def test_the_real_mug_scan_is_covered():
    import fixtures
    from worldmodel.io import load_scan

    scan = load_scan(fixtures.MUG_SCAN)
    model, _ = build_model_with_labels(scan)
    out = _outside(model, scan.points)
    # the clutter beside the mug (thousands of points) is covered; nothing is isolated in
    # this dense stereo scan, so nothing may be left out
    assert model.stats["coverage"]["uncovered_points"] > 1000
    assert out.sum() == model.stats["coverage"]["isolated_outliers"] == 0


def _table_cable_and_outliers(rng):
    """A 1 m table (1 cm grid) 1 m below the sensor, a cable hanging above it, a table leg
    (a thin column of samples), and 6 isolated returns 15 cm above the table, 40 cm apart
    (the test's reach at their range is 15 x 1 cm x 0.85 = 13 cm)."""
    g = np.stack(np.meshgrid(np.arange(100), np.arange(100)), -1).reshape(-1, 2) * 0.01 - 0.5
    table = np.column_stack([g, np.full(len(g), -1.0)])
    t = np.arange(60) * 0.01
    cable = np.column_stack([t - 0.3, 0.1 * np.sin(5 * t), -0.7 - 0.05 * t])
    leg = np.column_stack([np.full(40, 0.55), np.full(40, 0.55), -1.0 - 0.01 * np.arange(40)])
    stray = np.array([[x, y, -0.85] for x in (-0.4, 0.0, 0.4) for y in (-0.4, 0.4)])
    return table, cable, leg, stray


def test_thin_structures_are_kept_and_isolated_returns_dropped(rng):
    table, cable, leg, stray = _table_cable_and_outliers(rng)
    pts = np.vstack([table, cable, leg, stray])
    plane = Plane(id=0, inliers=len(table), rms=0.0, margin=0.001, normal=[0, 0, 1.0], offset=-1.0,
                  polygon=[[-0.5, -0.5, -1], [0.49, -0.5, -1], [0.49, 0.49, -1], [-0.5, 0.49, -1]])
    cov = cover_points(pts, [plane], first_id=1, viewpoint=np.zeros(3))
    n_t, n_c, n_l = len(table), len(cable), len(leg)
    flagged = np.flatnonzero(cov.outliers)
    assert flagged.tolist() == list(range(n_t + n_c + n_l, len(pts)))  # exactly the strays
    model = WorldModel(primitives=[plane] + cov.obstacles)
    out = _outside(model, pts)
    assert not out[: n_t + n_c + n_l].any()  # table, cable and leg inside the obstacle set
    assert all(b.source == "residual" and b.type == "box" for b in cov.obstacles)
    # the residual boxes are compact: none reaches 10 cm from the cable or leg points
    probe = rng.uniform([-0.6, -0.6, -1.5], [0.7, 0.7, -0.6], (20000, 3))
    inside = pieces_distance(model_pieces(cov.obstacles), probe) <= 0
    near = np.min(np.linalg.norm(probe[inside][:, None] - np.vstack([cable, leg])[None], axis=2), axis=1)
    assert inside.any() and near.max() < 0.1


def test_outlier_test_scales_with_range():
    # the same table at 1 m and at 4 m (4x the spacing): no point of either is isolated
    g = np.stack(np.meshgrid(np.arange(40), np.arange(40)), -1).reshape(-1, 2) * 0.01
    near = np.column_stack([g, np.ones(len(g))])
    far = np.column_stack([g * 4 + 2, np.full(len(g), 4.0)])
    pts = np.vstack([near, far, [[0.2, 0.2, 0.7]]])
    flagged = isolated_outliers(pts, np.ones(len(pts), bool))
    assert flagged.nonzero()[0].tolist() == [len(pts) - 1]
    d2 = second_neighbour_distance(pts)
    assert d2[: len(near)].max() == pytest.approx(0.01) and d2[len(near):-1].max() == pytest.approx(0.04)


def test_residual_boxes_contain_their_points(rng):
    pts = np.vstack([rng.normal([0, 0, 1], 0.02, (300, 3)), rng.uniform([1, 0, 1], [1.3, 0.2, 1.01], (500, 3))])
    sp = second_neighbour_distance(pts)
    boxes = residual_boxes(pts, sp, first_id=5)
    assert [b.id for b in boxes] == list(range(5, 5 + len(boxes)))
    assert sum(b.inliers for b in boxes) == len(pts)
    d = pieces_distance(model_pieces(boxes, margin_metres=0.0), pts)
    assert d.max() <= 1e-12  # inside, before any margin


def test_residual_obstacles_round_trip_and_reach_every_consumer(tmp_path):
    from planning.collision import FastChecker, model_scene
    from planning.robots import make_robot

    fit = Sphere(id=0, inliers=100, rms=0.001, margin=0.003, center=[0, 0, 0], radius=0.2)
    pts = np.random.default_rng(0).uniform([1, 1, 1], [1.05, 1.05, 1.05], (50, 3))
    boxes = residual_boxes(pts, np.full(len(pts), 0.005), first_id=1)
    model = WorldModel(primitives=[fit] + boxes)
    model.save(tmp_path / "m.json")
    back = WorldModel.load(tmp_path / "m.json")
    assert [(p.type, p.source, p.margin) for p in back.primitives] == [(p.type, p.source, p.margin)
                                                                       for p in model.primitives]
    robot = make_robot("sphere:0.01")
    q = [1.025, 1.025, 1.025]
    for checker in (FastChecker(back), model_scene(back)):
        assert checker.collide(robot, q)
    for checker in (FastChecker(back, residual=False), model_scene(back, residual=False)):
        assert not checker.collide(robot, q)


def test_fast_coverage_test_agrees_with_brute_force(rng):
    """covered() (largest piece first, covered points skipped, plane-foot shortcut on
    polytopes) answers as the exact distance of every point to every piece does: a clipped
    cylinder's hull, a bounded plane's prism, a box, a sphere; and the polytope distance
    equals the exact distance to its triangles."""
    from worldmodel.primitives import Box, Cylinder
    from worldmodel.solids import covered, piece_distance, triangles_distance

    cyl = Cylinder(id=0, margin=0.004, center=[0, 0, 0.3], axis=[0, 0, 1], radius=0.15, height=0.4,
                   clip=np.array([[1.0, 0, 0, 0.05]]))
    square = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]])
    plane = Plane(id=1, margin=0.006, normal=[0, 0, 1], offset=0.0, polygon=square)
    box = Box(id=2, margin=0.003, center=[0.3, 0.3, 0.1], size=[0.1, 0.2, 0.05])
    ball = Sphere(id=3, margin=0.002, center=[-0.3, 0.2, 0.15], radius=0.08)
    pieces = model_pieces([cyl, plane, box, ball])
    assert any(p.kind == "polytope" for p in pieces)
    pts = rng.uniform([-0.6, -0.6, -0.1], [0.6, 0.6, 0.6], (5000, 3))
    brute = np.min([piece_distance(p, pts) - p.margin for p in pieces], axis=0)
    # points within 1 mm of the boundary make the comparison sharp at the margin
    pts = np.vstack([pts, pts[np.abs(brute) < 0.05][:1500] * (1 + 1e-3 * rng.standard_normal((1, 1)))])
    brute = np.min([piece_distance(p, pts) - p.margin for p in pieces], axis=0)
    fast = covered(pieces, pts)
    assert np.array_equal(fast, brute <= 0) and 100 < fast.sum() < len(pts) - 100
    hull = next(p for p in pieces if p.kind == "polytope")
    d = piece_distance(hull, pts)
    v, f = hull.params["vertices"], hull.params["faces"]
    out = d > 0
    assert np.allclose(d[out], triangles_distance(pts[out], v[f]), atol=1e-12)


def test_neighbour_distances_where_asked_equal_the_full_ones(rng):
    from worldmodel.cover import median_angular_spacing, neighbour_index

    pts = np.vstack([rng.uniform(0, 1, (3000, 3)), np.zeros((3, 3))])
    pts = np.vstack([pts, pts[:500]])  # repeated points: the second *distinct* neighbour
    full = second_neighbour_distance(pts)
    at = rng.choice(len(pts), 700, replace=False)
    assert np.array_equal(second_neighbour_distance(pts, tree=neighbour_index(pts), at=at), full[at])
    # brute force on a few points
    for i in at[:20]:
        d = np.unique(np.linalg.norm(np.unique(pts, axis=0) - pts[i], axis=1))
        assert full[i] == pytest.approx(d[d > 0][1])
    # the strided sample's median is the full median within 2 % (uniform cloud)
    ratio = full / np.maximum(np.linalg.norm(pts, axis=1), 1e-3)
    assert median_angular_spacing(pts, sample=1000) == pytest.approx(np.median(ratio), rel=0.05)


@pytest.mark.parametrize("regularize", [True, False])
def test_a_noise_free_surface_needs_no_residual_obstacle(regularize, tmp_path):
    # A noise-free tilted plane: its margin is a residual of round-off size, and points a
    # hair beyond it (round-off again) must still count as covered by the plane.
    from worldmodel.build import build_model
    from worldmodel.io import load_scan

    u, v = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 30))
    path = tmp_path / "tilt.npy"
    np.save(path, np.dstack([u, v, 0.2 + 0.1 * u]))
    model = build_model(load_scan(path), regularize=regularize)
    assert [p.type for p in model.primitives] == ["plane"]
    assert model.unmodeled_points == 0
