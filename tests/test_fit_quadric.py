"""Quadric fits from points: class accuracy on partial patches, shape parameters against
the ground truth the patches were sampled from, degenerate input."""

import math
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from seeding import sweep

from fixtures.quadrics import CLASSES as REAL_CLASSES
from fixtures.quadrics import sample
from worldmodel.errors import FitError
from worldmodel.fit import fit_quadric, fit_segment
from worldmodel.primitives import Cone, Cylinder, Plane, Quadric, Sphere
from worldmodel.quadric import classify_quadric, orthogonal_distance


@pytest.mark.parametrize("kind", REAL_CLASSES)
def test_class_from_points_at_02_percent_noise(kind):
    rng = np.random.default_rng(sweep(zlib.crc32(kind.encode())))
    for _ in range(2):
        pts, *_ = sample(kind, rng, 500, 0.002)
        fit = fit_quadric(pts)
        assert fit.quadric_class == kind, fit.candidates
        # The coefficients are in the original frame: the points lie on them.
        d = np.abs(orthogonal_distance(fit.coefficients, pts))
        size = np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))
        assert np.median(d) < 0.005 * size
        assert classify_quadric(fit.coefficients, tol=1e-6) == kind
        assert np.all(np.isfinite(fit.coefficients)) and math.isfinite(fit.rms)


def _angle(a, b):
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


def test_sphere_and_cylinder_parameters_at_05_percent_noise():
    rng = np.random.default_rng(sweep(11))
    for _ in range(2):
        pts, r, s, t = sample("sphere", rng, 500, 0.005)
        sph = fit_quadric(pts).primitive
        assert isinstance(sph, Sphere)
        assert abs(sph.radius - s) / s <= 0.01
        assert np.linalg.norm(sph.center - t) <= 0.02 * s
        pts, r, s, t = sample("cylinder", rng, 500, 0.005)
        cyl = fit_quadric(pts).primitive
        assert isinstance(cyl, Cylinder)
        assert abs(cyl.radius - s) / s <= 0.01
        assert _angle(cyl.axis, r[:, 2]) <= 1.0
        assert cyl.height == pytest.approx(3 * s, rel=0.03)
        assert cyl.quadric_class == "real_elliptic_cylinder"


def test_cone_and_plane_parameters_at_05_percent_noise():
    rng = np.random.default_rng(sweep(12))
    for _ in range(2):
        pts, r, s, t = sample("real_cone", rng, 500, 0.005)
        cone = fit_quadric(pts).primitive
        assert isinstance(cone, Cone)
        assert abs(math.degrees(cone.half_angle - 0.4)) <= 1.0
        assert _angle(cone.axis, r[:, 2]) <= 1.0
        assert float(cone.axis @ r[:, 2]) > 0  # into the nappe that holds the points
        assert np.linalg.norm(cone.apex - t) <= 0.03 * s
        assert cone.range[0] == pytest.approx(0.4 * s, rel=0.05)
        assert cone.range[1] == pytest.approx(1.4 * s, rel=0.05)
        pts, r, s, t = sample("coincident_planes", rng, 500, 0.005)
        plane = fit_quadric(pts).primitive
        assert isinstance(plane, Plane)
        assert _angle(plane.normal, r[:, 2]) <= 1.0


def test_paper_and_taubin_and_no_selection():
    rng = np.random.default_rng(sweep(5))
    pts, *_ = sample("real_ellipsoid", rng, 500, 0.0)
    for method in ("paper", "taubin"):
        fit = fit_quadric(pts, method=method, select=False)
        assert fit.method == method
        assert fit.quadric_class == "real_ellipsoid"
        assert fit.rms < 1e-6
    # The paper's d = -1 cannot represent a cone through the centroid's frame origin...
    # but Taubin's fit can: an exact cone is a cone.
    pts, *_ = sample("real_cone", rng, 500, 0.0)
    assert fit_quadric(pts, select=False, tol=1e-6).quadric_class == "real_cone"


def test_noisy_plane_is_a_plane_not_a_saddle():
    rng = np.random.default_rng(sweep(8))
    pts, *_ = sample("coincident_planes", rng, 1500, 0.003)
    prim = fit_segment(pts)
    assert isinstance(prim, Plane)
    assert prim.quadric_class == "coincident_planes"


def test_general_classes_come_back_as_bounded_quadrics():
    rng = np.random.default_rng(sweep(9))
    pts, *_ = sample("hyperbolic_paraboloid", rng, 500, 0.002)
    prim = fit_segment(pts, kind="auto")
    assert isinstance(prim, Quadric)
    assert prim.quadric_class == "hyperbolic_paraboloid"
    assert np.all(prim.bounds[0] <= pts.min(axis=0)) and np.all(prim.bounds[1] >= pts.max(axis=0))
    mesh = prim.to_mesh()
    assert len(mesh.faces) > 0
    assert np.abs(orthogonal_distance(prim.coefficients, mesh.vertices)).max() < 0.05 * np.ptp(pts, axis=0).max()
    sph, *_ = sample("sphere", rng, 500, 0.002)
    as_quadric = fit_segment(sph, kind="quadric")
    assert isinstance(as_quadric, Quadric) and as_quadric.quadric_class == "real_ellipsoid"


def test_degenerate_input_is_a_clear_error_or_a_plane():
    with pytest.raises(FitError, match="at least 9 points"):
        fit_quadric(np.random.default_rng(sweep(0)).normal(size=(8, 3)))
    with pytest.raises(FitError, match="collinear"):
        fit_quadric(np.outer(np.linspace(-1, 1, 50), [1.0, 2.0, -1.0]))
    with pytest.raises(FitError, match="coincide"):
        fit_quadric(np.ones((20, 3)))
    # Exactly coplanar points: the well-defined degenerate quadric (n . x - o)^2 = 0.
    rng = np.random.default_rng(sweep(1))
    uv = rng.uniform(-1, 1, (100, 2))
    pts = np.column_stack([uv, 0.5 * uv[:, 0] - uv[:, 1] + 2.0])
    fit = fit_quadric(pts)
    assert fit.quadric_class == "coincident_planes"
    assert isinstance(fit.primitive, Plane)
    assert np.all(np.isfinite(fit.coefficients)) and fit.rms < 1e-9
    # Points on a circle: many quadrics pass through them; the answer is their plane.
    a = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    circle = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    prim = fit_segment(circle)
    assert isinstance(prim, Plane) and abs(prim.normal[2]) > 1 - 1e-9
    with pytest.raises(FitError, match="at least"):
        fit_segment(np.zeros((2, 3)), kind="plane")


def test_ellipsoid_and_cone_distances_match_brute_force():
    from scipy.spatial import cKDTree

    from worldmodel.primitives import Ellipsoid

    rng = np.random.default_rng(sweep(21))
    radii = np.array([1.0, 1.5, 0.6])
    rot = Rotation.random(random_state=rng).as_matrix()
    ell = Ellipsoid(center=[0.2, -0.1, 0.3], rotation=rot, radii=radii)
    th, ph = np.meshgrid(np.linspace(0, np.pi, 300), np.linspace(0, 2 * np.pi, 600))
    surf = np.column_stack([np.sin(th.ravel()) * np.cos(ph.ravel()), np.sin(th.ravel()) * np.sin(ph.ravel()),
                            np.cos(th.ravel())]) * radii @ rot.T + ell.center
    local = np.vstack([rng.normal(size=(100, 3)) * radii, [[0, 0, 0], [0.3, 0.2, 0.0], [0.5, 0, 0]]])
    pts = local @ rot.T + ell.center
    brute = cKDTree(surf).query(pts)[0]
    d = ell.distance(pts)
    assert np.all(d <= brute + 1e-9) and np.all(brute - d < 1e-2)
    assert d[100] == pytest.approx(0.6)  # the centre: the smallest semi-axis
    cone = Cone(apex=[0, 0, 0], axis=[0, 0, 1], half_angle=0.5, range=[0, 3])
    h, a = np.meshgrid(np.linspace(0, 6, 600), np.linspace(0, 2 * np.pi, 300))
    rr = h.ravel() * math.tan(0.5)
    csurf = np.column_stack([rr * np.cos(a.ravel()), rr * np.sin(a.ravel()), h.ravel()])
    q = rng.uniform(-2, 2, (200, 3))
    cb = cKDTree(csurf).query(q)[0]
    cd = cone.distance(q)
    assert np.all(cd <= cb + 1e-9) and np.all(cb - cd < 1e-2)
