"""The compiled checker's pruning (the whole-robot box before the link spheres, squared box
tests, the one-pass polygon distance outside, the capsule pairs' midpoint balls) answers as
brute force: every piece's exact distance from every sphere, every capsule pair's segment
distance, every polygon edge."""

import numpy as np
import pytest

from fixtures.kinds import every_kind
from planning.collision import FastChecker
from planning.kernels import (
    S_CV_A,
    S_CV_LINKS,
    S_CV_R,
    S_LK_LINKS,
    S_LK_LOCAL,
    S_LK_ORDER,
    S_LK_R,
    S_LK_START,
    _poly2_sdf,
    points_sdf,
    program_view,
    spheres_min_linked,
)
from planning.robots import make_robot
from worldmodel.primitives import Box


def _model(rng):
    """every_kind's primitives and 60 small residual-like boxes scattered through the arm's
    reach (groups of 8 in the broad phase, as a scan's residual obstacles)."""
    boxes = [Box(id=100 + i, center=rng.uniform([-0.7, -0.7, 0.05], [0.7, 0.7, 1.0]), size=rng.uniform(0.02, 0.08, 3),
                 source="residual") for i in range(60)]
    return every_kind() + boxes


def _ints(ib, slot):
    o, *dims = (int(v) for v in ib[5 * slot:5 * slot + 5])
    return ib[o:o + int(np.prod(dims))]


def _near(robot, fast, rng, n, near=0.05):
    """``n`` configurations whose cover is clear of the model by less than ``near`` and
    ``n`` touching it."""
    clear, touching = [], []
    while len(clear) < n or len(touching) < n:
        for q in robot.random_configurations(rng, 200):
            d = fast.min_distance(robot, q)
            if 0 <= d < near:
                clear.append(q)
            elif d < 0:
                touching.append(q)
    return np.array(clear[:n] + touching[:n])


def test_linked_sphere_minimum_is_the_brute_force_minimum(rng):
    """Property: on Panda configurations clear of a model of every kind and 60 small boxes
    by less than 5 cm, the link-culled minimum (uncapped) is exactly the minimum over every
    sphere and every piece of (exact signed distance - margin - radius) (points_sdf: no box
    test, no culling); on configurations touching it, it is negative (the box tests bound
    distances outside the pieces, not depths inside them: a depth is not exact, on main as
    here); and a capped contact or clearance test says "below" exactly when the brute-force
    minimum is below the cap."""
    robot = make_robot("panda", base=[0.0, 0.0, 0.05])
    fast = FastChecker(_model(rng))
    fb, ib = fast.program(robot)
    links = _ints(ib, S_CV_LINKS)
    local = program_view(fb, ib, S_CV_A, 2).copy()
    radii = program_view(fb, ib, S_CV_R, 1).copy()
    lk_links = _ints(ib, S_LK_LINKS)
    lk_local = program_view(fb, ib, S_LK_LOCAL, 2).copy()
    lk_r = program_view(fb, ib, S_LK_R, 1).copy()
    start, order = _ints(ib, S_LK_START).copy(), _ints(ib, S_LK_ORDER).copy()
    g = fast._geometry
    qs = _near(robot, fast, rng, 150)
    transforms = robot.link_transforms_batch(qs)
    for t in transforms:
        c = np.einsum("kij,kj->ki", t[links, :3, :3], local) + t[links, :3, 3]
        lc = np.einsum("kij,kj->ki", t[lk_links, :3, :3], lk_local) + t[lk_links, :3, 3]
        truth = float(np.min(points_sdf(c, g[0], g[1], g[2], g[3]) - radii))
        got = spheres_min_linked(c, radii, lc, lk_r, start, order, *g, np.inf, -np.inf)
        if truth >= 0:
            assert got == pytest.approx(truth, abs=1e-12)
        else:
            assert got < 0
        for cap in (0.0, 0.02):
            hit = spheres_min_linked(c, radii, lc, lk_r, start, order, *g, cap, cap) < cap
            assert hit == (truth < cap)


def test_self_collision_is_the_brute_force_answer(rng):
    """Property: with an empty model the fused state check is exactly "in bounds and no
    capsule pair overlaps" computed over every checked pair by segment distance
    (robot.in_self_collision), on 4000 random Panda configurations (about half in self
    collision)."""
    robot = make_robot("panda")
    fast = FastChecker([])
    valid = fast.validity_checker(robot)
    qs = robot.random_configurations(rng, 4000)
    hits = 0
    for q in qs:
        truth = robot.in_self_collision(q)
        assert valid(q) == (not truth)
        hits += truth
    # both verdicts occur (observed 1875-1943 of 4000 over seeds 0-5: margins of 1400 both ways)
    assert 400 < hits < 3600


def _polygon_truth(poly, p):
    """Signed distance to a convex CCW polygon, brute force: inside the largest signed
    edge-line distance, outside the smallest distance to an edge segment (numpy, every edge
    at once)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a
    ln = np.linalg.norm(e, axis=1)
    s = ((p[0] - a[:, 0]) * e[:, 1] - (p[1] - a[:, 1]) * e[:, 0]) / ln
    if np.all(s <= 0):
        return float(np.max(s))
    t = np.clip(np.einsum("ij,ij->i", p - a, e) / ln**2, 0.0, 1.0)
    return float(np.min(np.linalg.norm(p - (a + t[:, None] * e), axis=1)))


def test_polygon_distance_inside_and_outside(rng):
    """Property: the one-pass polygon distance equals the per-edge formulas on random convex
    polygons (3-12 vertices, one with a repeated vertex) at points inside, on and outside."""
    checked = {"in": 0, "out": 0}
    for trial in range(200):
        k = int(rng.integers(3, 13))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        poly = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.1, 2.0)
        if trial % 10 == 0:
            poly = np.insert(poly, 1, poly[1], axis=0)  # a zero-length edge
        flat = np.ascontiguousarray(poly.ravel())
        keep = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1) > 0
        for p in rng.uniform(-3, 3, size=(20, 2)):
            got = _poly2_sdf(flat, 0, len(poly), p[0], p[1])
            want = _polygon_truth(poly[keep], p)
            assert got == pytest.approx(want, abs=1e-12, rel=1e-12)
            checked["in" if want <= 0 else "out"] += 1
    # both sides occur (observed 244-302 of the 4000 points inside over seeds 0-5)
    assert checked["in"] > 100 and checked["out"] > 100
