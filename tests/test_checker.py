"""The compiled fast path agrees with FCL and with analytic distances."""

import math

import numpy as np
import pytest

from fixtures.kinds import every_kind
from planning.collision import FastChecker, bisection_order, model_scene
from planning.robots import make_robot
from worldmodel.primitives import (
    Box,
    Cone,
    Cylinder,
    Ellipsoid,
    Plane,
    Sphere,
    orthonormal_frame,
)

# FCL's GJK distances (libccd) are accurate to a few tenths of a millimetre on these
# shapes, and its cone is a circumscribed 64-gon: answers may differ only this close to
# contact.
BAND = 1e-3


def _model():
    return every_kind()


@pytest.fixture(scope="module")
def checkers():
    prims = _model()
    return FastChecker(prims), model_scene(prims)


def test_fast_and_fcl_agree_on_random_sphere_robots(checkers, rng):
    fast, fcl_scene = checkers
    for radius in (0.02, 0.1):
        robot = make_robot(f"sphere:{radius}")
        qs = rng.uniform([-2, -2, -0.2], [2, 2, 1.5], size=(8000, 3))
        a = fast.collide_batch(robot, qs)
        b = fcl_scene.collide_batch(robot, qs)
        d = fast.min_distance_batch(robot, qs)
        # Enough of both outcomes to compare: about 380 colliding samples (a seed sweep saw
        # 190 of 4000 at its lowest, i.e. 380 of 8000), so 200 sits 9 standard deviations below.
        assert a.sum() > 200 and (~a).sum() > 2000
        disagree = a != b
        assert np.all(np.abs(d[disagree]) < BAND), d[disagree]
        assert disagree.mean() < 0.005


def test_fast_distances_match_fcl(checkers, rng):
    fast, fcl_scene = checkers
    robot = make_robot("sphere:0.05")
    qs = rng.uniform([-2, -2, -0.2], [2, 2, 1.5], size=(600, 3))
    d_fast = fast.min_distance_batch(robot, qs)
    d_fcl = np.array([fcl_scene.distance(robot, q) for q in qs])
    free = d_fcl > 0
    assert free.sum() > 400
    assert np.max(np.abs(d_fast[free] - d_fcl[free])) < BAND
    assert np.all(d_fast[~free] < BAND)


def test_point_distances_are_exact(rng):
    box = Box(center=[0.1, 0.2, 0.3], rotation=orthonormal_frame(np.array([1, 2, 3.0])), size=[0.4, 0.3, 0.2])
    sph = Sphere(center=[0, 0, 0], radius=0.3)
    ell = Ellipsoid(center=[0, 0, 0], rotation=orthonormal_frame(np.array([0, 1, 1.0])), radii=[0.5, 0.2, 0.1])
    pts = rng.uniform(-1, 1, size=(2000, 3))
    assert np.allclose(FastChecker([box]).point_distance(pts), box.signed_distance(pts), atol=1e-12)
    assert np.allclose(FastChecker([sph]).point_distance(pts), np.linalg.norm(pts, axis=1) - 0.3, atol=1e-12)
    d = FastChecker([ell]).point_distance(pts)
    inside = np.sum(((pts - ell.center) @ ell.rotation / ell.radii) ** 2, axis=1) < 1
    assert np.allclose(d[~inside], ell.distance(pts[~inside]), atol=1e-9)
    assert np.all(d[inside] < 0) and np.all(d[inside] >= -ell.distance(pts[inside]) - 1e-12)


def test_cone_and_plane_distances(rng):
    cone = Cone(apex=[0, 0, 0], axis=[0, 0, 1], half_angle=math.pi / 4, range=[0.5, 1.0])
    fast = FastChecker([cone])
    # on the axis below the frustum, beside it at mid height, above it
    assert fast.point_distance([[0, 0, 0.2]])[0] == pytest.approx(0.3)
    assert fast.point_distance([[1.0, 0, 0.75]])[0] == pytest.approx(0.25 / math.sqrt(2))
    assert fast.point_distance([[0, 0, 1.3]])[0] == pytest.approx(0.3)
    assert fast.point_distance([[0, 0, 0.75]])[0] == pytest.approx(-0.25)
    plane = Plane(normal=[0, 0, 1], offset=1.0, polygon=[[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
    fp = FastChecker([plane], plane_thickness=0.02)
    assert fp.point_distance([[0.5, 0.5, 1.3]])[0] == pytest.approx(0.3)
    assert fp.point_distance([[0.5, 0.5, 0.9]])[0] == pytest.approx(0.08)
    assert fp.point_distance([[1.3, 1.4, 1.0]])[0] == pytest.approx(0.5)
    assert fp.point_distance([[0.5, 0.5, 0.99]])[0] == pytest.approx(-0.01)


def test_margin_is_k_times_rms():
    box = Box(center=[0, 0, 0], size=[1, 1, 1], rms=0.01)
    assert FastChecker([box], margin=3).point_distance([[0.8, 0, 0]])[0] == pytest.approx(0.27)


def test_capsule_cover_matches_sphere_cover_on_a_sphere_robot(checkers, rng):
    fast, _ = checkers
    caps = FastChecker(_model(), cover="capsules")
    robot = make_robot("sphere:0.07")
    qs = rng.uniform([-2, -2, -0.2], [2, 2, 1.5], size=(1000, 3))
    assert np.allclose(caps.min_distance_batch(robot, qs), fast.min_distance_batch(robot, qs), atol=1e-9)
    with pytest.raises(ValueError, match="cover"):
        FastChecker(_model(), cover="boxes")


@pytest.mark.parametrize("cover", ["spheres", "capsules"])
def test_panda_cover_is_conservative_against_fcl(cover, rng):
    prims = [Box(center=[0.5, 0.0, 0.4], size=[0.3, 0.6, 0.8]), Cylinder(center=[-0.3, 0.5, 0.5], axis=[0, 0, 1],
             radius=0.1, height=1.0), Plane(normal=[0, 0, 1], offset=0.0,
             polygon=[[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]])]
    fast = FastChecker(prims, cover=cover)
    scene = model_scene(prims)
    robot = make_robot("panda")
    qs = robot.random_configurations(rng, 1500)
    a = fast.collide_batch(robot, qs)
    b = scene.collide_batch(robot, qs)
    assert b.sum() > 100 and (~b).sum() > 100
    # every FCL collision of the real link shapes is a collision of the cover
    assert np.all(a[b])
    # the cover bulges by at most 10 % of a link radius: few extra reports
    assert (a & ~b).mean() < 0.1
    assert fast.ignored_links(robot) == scene.ignored_links(robot)
    assert "panda_link0" in fast.ignored_links(robot)


def test_motion_valid_and_single_queries_agree(checkers):
    fast, scene = checkers
    robot = make_robot("sphere:0.05").with_bounds([-2, -2, -0.2], [2, 2, 1.5])
    assert fast.collide(robot, [0, -0.8, 0.5]) and not fast.collide(robot, [0, 0, 1.2])
    assert fast.distance(robot, [0, 0, 1.2]) == pytest.approx(min(1.15, fast.min_distance(robot, [0, 0, 1.2])))
    ok, n = fast.motion_valid(robot, [0, -1.4, 0.5], [0, -0.2, 0.5], 0.01)
    assert not ok
    ok, n = fast.motion_valid(robot, [0, -1.4, 1.2], [0, -0.2, 1.2], 0.01)
    assert ok and n == 120
    assert scene.motion_valid(robot, [0, -1.4, 1.2], [0, -0.2, 1.2], 0.01) == (True, 120)
    valid = fast.validity_checker(robot, clearance=0.2)
    assert not valid([0, -0.8, 0.85]) and valid([0, -0.8, 1.0])
    order = bisection_order(9)
    assert order[0] == 8 and sorted(order) == list(range(9))


def test_prepared_queries_match(checkers, rng):
    fast, scene = checkers
    robot = make_robot("sphere:0.1")
    qs = rng.uniform([-2, -2, -0.2], [2, 2, 1.5], size=(200, 3))
    pf, ps = fast.prepare(robot, qs), scene.prepare(robot, qs)
    a = np.array([fast.collide_prepared(robot, pf, i) for i in range(len(qs))])
    b = np.array([scene.collide_prepared(robot, ps, i) for i in range(len(qs))])
    assert np.array_equal(a, fast.collide_batch(robot, qs))
    assert np.array_equal(b, scene.collide_batch(robot, qs))


def test_empty_model():
    fast = FastChecker([])
    robot = make_robot("sphere:0.1")
    assert not fast.collide(robot, [0, 0, 0]) and fast.min_distance(robot, [0, 0, 0]) == math.inf
    assert not model_scene([]).collide(robot, [0, 0, 0])


def test_quadric_patch_is_its_mesh_surface_in_both(rng):
    from worldmodel.primitives import Quadric

    # the sphere x^2 + y^2 + z^2 = 0.25 as a general quadric patch
    quad = Quadric(coefficients=[1, 1, 1, 0, 0, 0, 0, 0, 0, -0.25], bounds=[[-0.6] * 3, [0.6] * 3])
    fast, scene = FastChecker([quad]), model_scene([quad])
    assert fast.triangles > 100 and scene.triangles == fast.triangles
    robot = make_robot("sphere:0.03")
    qs = rng.uniform(-0.9, 0.9, size=(1500, 3))
    a, b = fast.collide_batch(robot, qs), scene.collide_batch(robot, qs)
    d = fast.min_distance_batch(robot, qs)
    assert a.sum() > 30 and np.all(np.abs(d[a != b]) < BAND)
    # a surface: the mesh's distance tracks |r - 0.5| within the mesh's chordal error
    true = np.abs(np.linalg.norm(qs, axis=1) - 0.5) - 0.03
    assert np.max(np.abs(d - true)) < 0.02
