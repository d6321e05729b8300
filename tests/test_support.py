"""No phantom solids: flat cones and thin-strip cylinders become planes, a cylinder on a small
arc is trimmed to what its points support, and the build reports every support ratio."""

import math

import numpy as np
import pytest

from worldmodel.fit.support import MAX_SUPPORT_RATIO, solid_extents, support_ratio, supported_primitive
from worldmodel.pieces import model_pieces
from worldmodel.primitives import Cone, Cylinder, Plane, from_dict
from worldmodel.solids import pieces_distance

SENSOR = np.array([0.0, 0.0, 2.0])


def test_flat_cone_on_a_floor_strip_becomes_a_plane(rng):
    # points ON a cone of half-angle 80 deg (axis down, apex above the floor), a 10 x 20 cm
    # patch of it at 1 m from the axis: a floor strip to within 1 mm, as the detector sees it
    half = math.radians(80)
    apex = np.array([0.0, 0.0, 1.0 / math.tan(half)])
    rho = rng.uniform(0.95, 1.05, 2000)
    phi = rng.uniform(-0.1, 0.1, 2000)
    z = apex[2] - rho / math.tan(half)
    pts = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z]) + rng.normal(0, 0.001, (2000, 3))
    cone = Cone(id=3, inliers=2000, rms=0.001, apex=apex, axis=[0, 0, -1.0], half_angle=half,
                range=[0.9 * (apex[2] - z.max()), 1.1 * (apex[2] - z.min())])
    assert support_ratio(cone, pts) > 5  # a disc 2 m across on a 0.2 m strip
    out, ratio, action = supported_primitive(cone, pts, SENSOR)
    assert action == "plane" and isinstance(out, Plane) and out.id == 3
    assert ratio <= MAX_SUPPORT_RATIO
    assert abs(out.normal @ [0, 0, 1]) > math.cos(math.radians(12))  # the floor, tilted at most the cone's 10 deg


def test_thin_strip_cylinder_becomes_a_plane(rng):
    # a 3 cm strip of a box face (x = 0), 30 cm long, and a 15 cm cylinder fitted to it
    # tangent along the strip: its solid sticks 30 cm out through the wall behind
    n = 1500
    pts = np.column_stack([rng.normal(0, 0.0005, n), rng.uniform(-0.015, 0.015, n), rng.uniform(0, 0.3, n)])
    cyl = Cylinder(id=1, inliers=n, rms=0.0006, center=[0.15, 0, 0.15], axis=[0, 0, 1.0], radius=0.15, height=0.3)
    assert solid_extents(cyl, np.eye(3))[0] == pytest.approx(0.3)
    assert support_ratio(cyl, pts) > 5
    out, ratio, action = supported_primitive(cyl, pts, viewpoint=np.array([-2.0, 0, 0.15]))
    assert action == "plane" and isinstance(out, Plane)
    assert ratio <= MAX_SUPPORT_RATIO and abs(out.normal[0]) > 0.999


def test_cylinder_on_a_small_arc_is_trimmed_to_its_points(rng):
    # a 60 degree arc of a 15 cm pipe seen from -x: too curved for a plane (2 cm sag)
    n, r = 3000, 0.15
    a = rng.uniform(np.pi - np.pi / 6, np.pi + np.pi / 6, n)
    z = rng.uniform(0, 0.4, n)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), z]) + rng.normal(0, 0.0005, (n, 3))
    cyl = Cylinder(id=2, inliers=n, rms=0.0005, center=[0, 0, 0.2], axis=[0, 0, 1.0], radius=r, height=0.4)
    before = support_ratio(cyl, pts)
    out, ratio, action = supported_primitive(cyl, pts, viewpoint=np.array([-2.0, 0, 0.2]))
    assert before > 3 and action == "trimmed" and isinstance(out, Cylinder) and out.clip is not None
    assert out.radius == r and out.type == "cylinder"  # the fitted surface stays
    assert np.array_equal(from_dict(out.to_dict()).clip, out.clip)  # JSON round trip
    assert ratio <= MAX_SUPPORT_RATIO + 0.01  # the circumscribed polygon adds 0.2 % of r
    [piece] = model_pieces([out], margin_metres=0.0)
    assert piece.kind == "polytope"
    # the seen surface is still on the solid's boundary, within the noise
    assert np.quantile(np.abs(pieces_distance([piece], pts)), 0.99) < 0.003
    # the phantom is gone: the far side of the pipe (x = +r) is outside, the visible depth is
    # r (1 - cos 30 deg) = 2 cm, the trimmed solid reaches 2 x that behind the front
    assert pieces_distance([piece], np.array([[r * 0.9, 0, 0.2]]))[0] > 0.05
    assert pieces_distance([piece], np.array([[-r + 0.035, 0, 0.2]]))[0] < 0


def test_supported_primitives_keep_well_seen_solids(rng):
    # a pipe seen over 200 degrees: ratio below 2, kept as it is
    n, r = 3000, 0.1
    a = rng.uniform(np.pi / 2 - 0.1, 3 * np.pi / 2 + 0.1, n)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, 1, n)])
    cyl = Cylinder(id=0, inliers=n, rms=0.0005, center=[0, 0, 0.5], axis=[0, 0, 1.0], radius=r, height=1.0)
    out, ratio, action = supported_primitive(cyl, pts, viewpoint=np.array([-2.0, 0, 0.5]))
    assert out is cyl and action == "kept" and ratio < 2


@pytest.mark.parametrize("scene", ["corner", "pipe_rack"])
def test_build_reports_support_ratios_within_the_bound(scene):
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model_with_labels

    sim = load_scene(scene, seed=0)
    model, ids = build_model_with_labels(sim.scan, seed=0, cover=False)
    sup = model.stats["support"]
    assert set(sup["ratios"]) == {str(p.id) for p in model.primitives}
    boxes = model.stats.get("boxes", {})
    for p in model.primitives:  # recomputed independently of the stats
        mine = np.isin(ids, boxes[str(p.id)]) if str(p.id) in boxes else ids == p.id  # a box: its faces' points
        assert support_ratio(p, sim.scan.points[mine]) <= MAX_SUPPORT_RATIO + 0.01
    assert sup["max_ratio"] <= MAX_SUPPORT_RATIO + 0.01


def test_trimmed_solid_of_a_small_patch_stays_within_twice_its_points(rng):
    """A few-centimetre patch of a 15 cm pipe (the real scans' trimmed cylinders: 1-2 cm
    thin axes, where the 1 mm clip slack once pushed the ratio to 2.08): the trimmed solid
    is at most twice the points' extent along every axis."""
    for seed in range(5):
        g = np.random.default_rng(seed)
        n, r = 200, 0.15
        a = g.uniform(np.pi - 0.42, np.pi + 0.42, n)  # 13 mm deep seen from -x
        z = g.uniform(0, 0.04, n)
        pts = np.column_stack([r * np.cos(a), r * np.sin(a), z]) + g.normal(0, 0.0005, (n, 3))
        cyl = Cylinder(id=2, inliers=n, rms=0.0005, center=[0, 0, 0.2], axis=[0, 0, 1.0], radius=r, height=0.4)
        out, ratio, action = supported_primitive(cyl, pts, viewpoint=np.array([-2.0, 0, 0.0]))
        assert action == "trimmed" and ratio == support_ratio(out, pts)
        # worst over the 5 seeds: 1.958 (before the fix: 2.027 with seed 0)
        assert ratio <= MAX_SUPPORT_RATIO
