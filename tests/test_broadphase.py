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
    points_sdf,
    program_view,
    spheres_min_linked,
)
from planning.robots import make_robot
from worldmodel.primitives import Box, Plane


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
    """Property: a bounded plane's prism answers the per-edge polygon formulas on random
    convex polygons (3-12 vertices) at points inside and outside, halfway through a slab
    thick enough that the slab's faces never decide (the prism's distance is then the
    polygon's)."""
    checked = {"in": 0, "out": 0}
    for _ in range(200):
        k = int(rng.integers(3, 13))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        poly = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.1, 2.0)
        plane = Plane(id=0, normal=[0, 0, 1.0], offset=0.0, polygon=np.column_stack([poly, np.zeros(k)]))
        g = FastChecker([plane], plane_thickness=20.0, margin_metres=0.0)._geometry
        pts = rng.uniform(-3, 3, size=(20, 2))
        got = points_sdf(np.column_stack([pts, np.full(len(pts), -10.0)]), g[0], g[1], g[2], g[3])
        for p, d in zip(pts, got):
            want = _polygon_truth(poly, p)
            assert d == pytest.approx(want, abs=1e-12, rel=1e-12)
            checked["in" if want <= 0 else "out"] += 1
    # both sides occur (observed 244-302 of the 4000 points inside over seeds 0-5)
    assert checked["in"] > 100 and checked["out"] > 100


@pytest.mark.parametrize("spec", ["sphere:0.1", "panda"])
def test_compiled_shortcuts_pass_the_dense_check_segment_by_segment(rng, spec):
    """Property: on random problems whose start lies within 6 cm of obstacles (a model of
    every kind and 60 small boxes), at fine and coarse resolutions (coarse ones make kept
    pieces graze the model between checked states, the case the final check and the
    re-run exist for), every segment of the compiled simplifier's path passes the dense
    motion check at that resolution, start state included; the ends are kept, the path is
    no longer, and the same seed gives the same path."""
    from planning.planner import plan

    robot = make_robot("panda", base=[0.0, 0.0, 0.05]) if spec == "panda" else \
        make_robot(spec).with_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])
    fast = FastChecker(_model(rng))
    valid = fast.validity_checker(robot)
    solved = 0
    while solved < 4:
        a, b = robot.random_configurations(rng, 2)
        if not (valid(a) and valid(b)) or fast.min_distance(robot, a) > 0.06 or fast.motion_valid(robot, a, b, 0.01)[0]:
            continue
        r = plan(robot, fast, a, b, time_limit=5.0, seed=int(rng.integers(1 << 20)), simplify=False)
        if not r.exact or len(r.states) < 3:
            continue
        solved += 1
        states = np.array(r.states)
        # at 5 and 20 cm a kept piece of the ball's path fails its own check (the re-run) in
        # 1-3 of the 12 shortenings per seed (seeds 0-5): without the final check this test
        # fails on every seed
        for res in (r.resolution, 0.05, 0.2):
            seed = int(rng.integers(1 << 30))
            out, motions, evaluated = fast.shortcut(robot, states, res, seed=seed, attempts=60, max_failures=12,
                                                    certified=False)
            np.testing.assert_array_equal(out, fast.shortcut(robot, states, res, seed=seed, attempts=60,
                                                             max_failures=12, certified=False)[0])
            np.testing.assert_array_equal(out[[0, -1]], states[[0, -1]])
            assert np.sum(np.linalg.norm(np.diff(out, axis=0), axis=1)) <= \
                np.sum(np.linalg.norm(np.diff(states, axis=0), axis=1)) + 1e-12
            for p, q in zip(out[:-1], out[1:]):
                assert valid(p) and fast.motion_valid(robot, p, q, res)[0], (spec, res)
