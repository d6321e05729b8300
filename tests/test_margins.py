"""Certified margins: the tolerance bound holds on held-back points of the same surface; the
build writes them; every consumer inflates by them by default and the overrides work."""

import numpy as np
import pytest
from scipy.stats import binom

from worldmodel.errors import InputError
from worldmodel.fit import fit_segment_with_inliers
from worldmodel.fit.margins import CONFIDENCE, SHARE, beyond_solid, certified_margin, off_surface, solid_margin, tolerance_rank
from worldmodel.pieces import model_pieces
from worldmodel.primitives import PLANE_DEPTH, Box, Sphere


def _surface(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points of a plane patch or a half cylinder (r 0.2 m) with a heavy noise tail: 5 % of
    the points are 3x noisier, so a few rms do not bound the residuals."""
    if kind == "plane":
        uv = rng.uniform(-1, 1, (n, 2))
        pts, nrm = np.column_stack([uv, np.zeros(n)]), np.tile([0.0, 0.0, 1.0], (n, 1))
    else:
        t, z = rng.uniform(0, np.pi, n), rng.uniform(-0.5, 0.5, n)
        nrm = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
        pts = 0.2 * nrm + np.column_stack([np.zeros(n), np.zeros(n), z])
    noise = 0.001 * rng.standard_normal(n) * np.where(rng.random(n) < 0.05, 3.0, 1.0)
    return pts + nrm * noise[:, None]


@pytest.mark.parametrize("kind", ["plane", "cylinder"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_margin_bounds_held_back_points_of_the_same_surface(kind, seed):
    rng = np.random.default_rng(seed)
    pts = _surface(kind, 40_000, rng)
    fit_half, held = pts[:20_000], pts[20_000:]
    prim, _ = fit_segment_with_inliers(fit_half, kind=kind, seed=seed, robust_fit=False)
    m = certified_margin(prim.distance(fit_half))
    d = prim.distance(held)
    # the stated share (99.9 %) holds on points the margin never saw; worst over 30 seeds
    # (both kinds): 0.99885, so 0.998 leaves 0.00085 (17 of 20 000 points)
    assert np.mean(d <= m) >= 0.998
    # and the rms rule it replaces does not: 3 x rms covered at most 0.98935 over 30 seeds
    assert np.mean(d <= 3 * prim.rms) < 0.990


def test_tolerance_rank_is_the_smallest_certifying_order_statistic():
    for n in (50, 3000, 10_000, 123_457):
        r = tolerance_rank(n)
        if r <= n:
            assert binom.cdf(r - 1, n, SHARE) >= CONFIDENCE > binom.cdf(r - 2, n, SHARE)
        else:  # too few samples: no order statistic certifies 99.9 %
            assert binom.cdf(n - 1, n, SHARE) < CONFIDENCE
    assert tolerance_rank(2994) == 2995 and tolerance_rank(2995) == 2995  # 0.999^2995 < 0.05


def test_small_samples_take_the_largest_distance():
    d = np.array([0.001, -0.004, 0.002])
    assert certified_margin(d) == 0.004
    assert certified_margin(np.zeros(0)) == 0.0
    with pytest.raises(ValueError, match="share"):
        certified_margin(d, share=1.0)


def test_build_writes_margins_that_bound_the_inliers():
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model_with_labels

    sim = load_scene("corner", seed=0)
    model, ids = build_model_with_labels(sim.scan, labels=sim.labels)
    fits = [p for p in model.primitives if p.source == "fit"]
    assert fits
    boxes = model.stats.get("boxes", {})
    for p in fits:
        # a box from faces: the points of its faces
        mine = np.isin(ids, boxes[str(p.id)]) if str(p.id) in boxes else ids == p.id
        pts = sim.scan.points[mine]
        d = beyond_solid(p, pts)
        assert p.margin is not None and p.margin > 0
        # at least 99.9 % of its own inliers within the margin of its solid (exact below
        # 2995 inliers), and the one-sided margin never exceeds the two-sided one
        assert np.mean(d <= p.margin) >= (SHARE if len(d) >= 2995 else 1.0)
        assert p.margin <= max(certified_margin(p.distance(pts)), 1e-5)


def test_pieces_default_to_the_primitives_own_margins():
    box = Box(id=0, rms=0.002, margin=0.01, center=[0, 0, 0], size=[1, 1, 1])
    res = Sphere(id=1, rms=0.0, margin=0.005, source="residual", center=[3, 0, 0], radius=0.1)
    old = Sphere(id=2, rms=0.001, center=[5, 0, 0], radius=0.1)  # a model written before margins
    assert [p.margin for p in model_pieces([box, res, old])] == [0.01, 0.005, 0.0]
    # k x rms overrides the fits; residual obstacles keep theirs (they have no fitted surface)
    assert [p.margin for p in model_pieces([box, res, old], margin=3)] == pytest.approx([0.006, 0.005, 0.003])
    assert [p.margin for p in model_pieces([box, res, old], margin_metres=0.02)] == [0.02, 0.02, 0.02]
    assert [p.primitive_id for p in model_pieces([box, res, old], margin=0, residual=False)] == [0, 2]
    with pytest.raises(InputError, match="either"):
        model_pieces([box], margin=1, margin_metres=0.1)


def test_checker_and_fcl_inflate_by_the_certified_margin():
    from planning.collision import FastChecker, model_scene
    from planning.robots import make_robot

    box = Box(id=0, rms=0.001, margin=0.03, center=[0, 0, 0], size=[1, 1, 1])
    robot = make_robot("sphere:0.01")
    inside_margin, beyond = [0.535, 0, 0], [0.545, 0, 0]  # sphere surface 2.5 / 3.5 cm from the face
    for checker in (FastChecker([box]), model_scene([box])):
        assert checker.collide(robot, inside_margin) and not checker.collide(robot, beyond)
    for checker in (FastChecker([box], margin=0), model_scene([box], margin=0)):
        assert not checker.collide(robot, inside_margin)


@pytest.mark.parametrize("kind", ["plane", "cylinder"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_sided_margin_holds_on_held_back_points_and_is_tighter(kind, seed):
    """The solid's margin (residuals beyond the solid only) puts 99.9 % of points the margin
    never saw into the inflated solid, and is below the surface's two-sided margin."""
    rng = np.random.default_rng(seed)
    pts = _surface(kind, 40_000, rng)
    fit_half, held = pts[:20_000], pts[20_000:]
    prim, _ = fit_segment_with_inliers(fit_half, kind=kind, seed=seed, robust_fit=False)
    if kind == "plane" and prim.normal[2] < 0:  # the sensor above: the free side is +z
        prim = type(prim)(id=0, normal=-prim.normal, offset=-prim.offset)
    m = solid_margin(prim, fit_half)
    # worst over 30 seeds (both kinds): 0.99875 of the held-back points, so 0.998 leaves
    # 0.00075 (15 of 20 000 points)
    assert np.mean(beyond_solid(prim, held) <= m) >= 0.998
    # one-sided: the 99.9 % quantile of one tail, not of |residual| (on Gaussian noise 3.09
    # against 3.29 sigma); this tail is heavy, and over 30 seeds the ratio to the two-sided
    # margin was at most 0.981 (plane) and 0.983 (cylinder): 0.99 leaves 0.007
    assert m < 0.99 * certified_margin(prim.distance(fit_half))
    # the same by hand: the slab 1 cm deep behind the plane, the cylinder's solid, inflated
    if kind == "plane":
        s = held @ prim.normal - prim.offset
        inside = (s <= m) & (s >= -PLANE_DEPTH - m)
    else:
        rel = held - prim.center
        inside = np.linalg.norm(rel - np.outer(rel @ prim.axis, prim.axis), axis=1) <= prim.radius + m
    assert np.mean(inside) >= 0.998


def test_plane_behind_margin_counts_only_beyond_the_prism():
    from worldmodel.primitives import Plane

    plane = Plane(id=0, normal=[0, 0, 1], offset=0.0)
    z = np.array([0.003, -0.002, -PLANE_DEPTH + 1e-4, -PLANE_DEPTH - 0.006])
    d = beyond_solid(plane, np.column_stack([np.zeros(4), np.zeros(4), z]))
    assert d == pytest.approx([0.003, 0.0, 0.0, 0.006])  # the prism is PLANE_DEPTH deep behind
    assert beyond_solid(plane, np.array([[0, 0, -0.016]]), plane_thickness=0.01) == pytest.approx([0.006])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_off_surface_points_of_a_mixed_plane_segment(seed):
    """A table segment that also holds a box's top (5 cm above) and a few mixed pixels:
    those points leave the plane (its margin bounds the table's noise, not 5 cm) and
    nothing of the table does; a plain noisy plane keeps every point."""
    from worldmodel.primitives import Plane

    rng = np.random.default_rng(seed)
    n = 20_000
    pts = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.normal(0, 0.002, n)])
    plane = Plane(id=0, normal=[0, 0, 1], offset=0.0)
    assert not off_surface(plane, pts).any()  # 6 sigma: 2e-9 of a Gaussian's points (none in 30 seeds)
    mixed = pts.copy()
    mixed[:600, 2] = 0.05 + rng.normal(0, 0.002, 600)
    mixed[600:700, 2] = rng.uniform(0.02, 0.04, 100)
    off = off_surface(plane, mixed)
    assert off[:700].all() and not off[700:].any()
    # the table's margin (worst 7.1 mm over 30 seeds, 3.09 sigma = 6.2 mm) against 5 cm
    assert solid_margin(plane, mixed[~off]) < 0.01 < solid_margin(plane, mixed)
    # more than MAX_OFF_SURFACE_SHARE off: not a surface with a tail, left as it is
    mixed[:4000, 2] = 0.05
    assert not off_surface(plane, mixed).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_build_hands_a_mixed_segments_off_surface_points_to_the_residual_obstacles(seed):
    """A table plane (1 m, 1 cm grid, 2 mm noise, 1 m below the sensor) whose inliers also
    hold a 20 x 20 cm box top 5 cm above it (a mixed segment, as a detector hands it over):
    the build's stage takes the box top off the plane, the plane's margin bounds the table's
    noise (not 5 cm), and after the coverage stage every point is in the obstacle set."""
    from planning.collision import FastChecker
    from worldmodel.build import with_margins, without_off_surface
    from worldmodel.cover import cover_points
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Plane

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(100), np.arange(100)), -1).reshape(-1, 2) * 0.01 - 0.5
    table = np.column_stack([g, -1.0 + rng.normal(0, 0.002, len(g))])
    t = np.stack(np.meshgrid(np.arange(20), np.arange(20)), -1).reshape(-1, 2) * 0.01
    top = np.column_stack([t + 0.1, -0.95 + rng.normal(0, 0.002, len(t))])
    pts = np.vstack([table, top])
    corners = [[-0.5, -0.5, -1], [0.49, -0.5, -1], [0.49, 0.49, -1], [-0.5, 0.49, -1]]
    plane = Plane(id=0, inliers=len(pts), rms=float(np.sqrt(np.mean((pts[:, 2] + 1) ** 2))),
                  normal=[0, 0, 1.0], offset=-1.0, polygon=corners)
    prims, ids, n = without_off_surface([plane], pts, np.zeros(len(pts), np.int64))
    assert n == len(top) and (ids[len(table):] == -1).all() and (ids[: len(table)] == 0).all()
    assert prims[0].inliers == len(table) and prims[0].rms < 0.0025
    [plane] = with_margins(prims, pts, ids)
    # one-sided 3.09 sigma = 6.2 mm (worst over 30 seeds 7.3 mm: 1 cm leaves 2.7); with the box top > 5 cm
    assert plane.margin < 0.01 < solid_margin(plane, pts)
    cov = cover_points(pts, [plane], first_id=1, viewpoint=np.zeros(3))
    model = WorldModel(primitives=[plane] + cov.obstacles)
    assert not (FastChecker(model).point_distance(pts) > 1e-9).any()
