"""Quadric fits from points: class accuracy on partial patches, shape parameters against
the ground truth the patches were sampled from, degenerate input."""

import math
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from worldmodel.errors import FitError
from worldmodel.fit import fit_quadric, fit_segment
from worldmodel.primitives import Cone, Cylinder, Plane, Quadric, Sphere
from worldmodel.quadric import classify_quadric, orthogonal_distance
from seeding import sweep


def patch(kind: str, rng: np.random.Generator, n: int = 500) -> np.ndarray:
    """Points on a partial patch of each real class, in its canonical frame."""
    u, v = rng.uniform(size=n), rng.uniform(size=n)
    if kind == "real_ellipsoid":  # a cap (60 % of the polar angle)
        th, ph = 0.6 * np.pi * u, 2 * np.pi * v
        return np.column_stack([np.sin(th) * np.cos(ph), 0.7 * np.sin(th) * np.sin(ph), 0.5 * np.cos(th)])
    if kind == "sphere":  # a cap
        th, ph = 0.4 * np.pi * u, 2 * np.pi * v
        return np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    if kind == "hyperboloid_one_sheet":  # half of it
        a, t = np.pi * u, 2 * v - 1
        return np.column_stack([np.cosh(t) * np.cos(a), np.cosh(t) * np.sin(a), np.sinh(t)])
    if kind == "hyperboloid_two_sheets":  # one sheet
        a, t = 2 * np.pi * u, 1.3 * v
        return np.column_stack([np.sinh(t) * np.cos(a), 0.8 * np.sinh(t) * np.sin(a), np.cosh(t)])
    if kind == "real_cone":  # three quarters of a nappe, away from the apex
        a, h = 1.5 * np.pi * u, 0.4 + v
        return np.column_stack([h * math.tan(0.4) * np.cos(a), h * math.tan(0.4) * np.sin(a), h])
    if kind == "elliptic_paraboloid":
        r, a = np.sqrt(u), 2 * np.pi * v
        x, y = r * np.cos(a), r * np.sin(a)
        return np.column_stack([x, y, x * x + 2 * y * y])
    if kind == "hyperbolic_paraboloid":
        x, y = 2 * u - 1, 2 * v - 1
        return np.column_stack([x, y, x * x - y * y])
    if kind == "real_elliptic_cylinder":  # half of it
        a = np.pi * u
        return np.column_stack([np.cos(a), 0.6 * np.sin(a), 3 * (v - 0.5)])
    if kind == "cylinder":
        a = np.pi * u
        return np.column_stack([np.cos(a), np.sin(a), 3 * (v - 0.5)])
    if kind == "hyperbolic_cylinder":  # one branch
        t = 3 * (u - 0.5)
        return np.column_stack([np.cosh(t), 0.8 * np.sinh(t), 3 * (v - 0.5)])
    if kind == "real_intersecting_planes":  # a V
        s, t = np.where(u < 0.5, 1.0, -1.0), 3 * np.abs(u - 0.5)
        return np.column_stack([t, 0.8 * s * t, 3 * (v - 0.5)])
    if kind == "parabolic_cylinder":
        x = 3 * (u - 0.5)
        return np.column_stack([x, x * x / 2, 3 * (v - 0.5)])
    if kind == "real_parallel_planes":
        s = np.where(u < 0.5, 0.5, -0.5)
        return np.column_stack([3 * (2 * (u % 0.5) - 0.5), 3 * (v - 0.5), s])
    if kind == "coincident_planes":
        return np.column_stack([3 * (u - 0.5), 3 * (v - 0.5), np.zeros(n)])
    raise ValueError(kind)


def placed(local: np.ndarray, rng: np.random.Generator, noise: float):
    """Add noise (a fraction of the patch's size) and a random rigid motion and scale."""
    size = float(np.linalg.norm(local.max(axis=0) - local.min(axis=0)))
    local = local + rng.normal(size=local.shape) * noise * size
    r = Rotation.random(random_state=rng).as_matrix()
    s = rng.uniform(0.2, 3.0)
    t = rng.uniform(-2, 2, 3)
    return local @ r.T * s + t, r, s, t


REAL_CLASSES = [
    "real_ellipsoid", "hyperboloid_one_sheet", "hyperboloid_two_sheets", "real_cone", "elliptic_paraboloid",
    "hyperbolic_paraboloid", "real_elliptic_cylinder", "hyperbolic_cylinder", "real_intersecting_planes",
    "parabolic_cylinder", "real_parallel_planes", "coincident_planes",
]


@pytest.mark.parametrize("kind", REAL_CLASSES)
def test_class_from_points_at_02_percent_noise(kind):
    rng = np.random.default_rng(sweep(zlib.crc32(kind.encode())))
    for _ in range(2):
        pts, *_ = placed(patch(kind, rng), rng, 0.002)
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
        pts, r, s, t = placed(patch("sphere", rng), rng, 0.005)
        sph = fit_quadric(pts).primitive
        assert isinstance(sph, Sphere)
        assert abs(sph.radius - s) / s <= 0.01
        assert np.linalg.norm(sph.center - t) <= 0.02 * s
        pts, r, s, t = placed(patch("cylinder", rng), rng, 0.005)
        cyl = fit_quadric(pts).primitive
        assert isinstance(cyl, Cylinder)
        assert abs(cyl.radius - s) / s <= 0.01
        assert _angle(cyl.axis, r[:, 2]) <= 1.0
        assert cyl.height == pytest.approx(3 * s, rel=0.03)
        assert cyl.quadric_class == "real_elliptic_cylinder"


def test_cone_and_plane_parameters_at_05_percent_noise():
    rng = np.random.default_rng(sweep(12))
    for _ in range(2):
        pts, r, s, t = placed(patch("real_cone", rng), rng, 0.005)
        cone = fit_quadric(pts).primitive
        assert isinstance(cone, Cone)
        assert abs(math.degrees(cone.half_angle - 0.4)) <= 1.0
        assert _angle(cone.axis, r[:, 2]) <= 1.0
        assert float(cone.axis @ r[:, 2]) > 0  # into the nappe that holds the points
        assert np.linalg.norm(cone.apex - t) <= 0.03 * s
        assert cone.range[0] == pytest.approx(0.4 * s, rel=0.05)
        assert cone.range[1] == pytest.approx(1.4 * s, rel=0.05)
        pts, r, s, t = placed(patch("coincident_planes", rng), rng, 0.005)
        plane = fit_quadric(pts).primitive
        assert isinstance(plane, Plane)
        assert _angle(plane.normal, r[:, 2]) <= 1.0


def test_paper_and_taubin_and_no_selection():
    rng = np.random.default_rng(sweep(5))
    pts, *_ = placed(patch("real_ellipsoid", rng), rng, 0.0)
    for method in ("paper", "taubin"):
        fit = fit_quadric(pts, method=method, select=False)
        assert fit.method == method
        assert fit.quadric_class == "real_ellipsoid"
        assert fit.rms < 1e-6
    # The paper's d = -1 cannot represent a cone through the centroid's frame origin...
    # but Taubin's fit can: an exact cone is a cone.
    pts, *_ = placed(patch("real_cone", rng), rng, 0.0)
    assert fit_quadric(pts, select=False, tol=1e-6).quadric_class == "real_cone"


def test_noisy_plane_is_a_plane_not_a_saddle():
    rng = np.random.default_rng(sweep(8))
    pts, *_ = placed(patch("coincident_planes", rng, 1500), rng, 0.003)
    prim = fit_segment(pts)
    assert isinstance(prim, Plane)
    assert prim.quadric_class == "coincident_planes"


def test_general_classes_come_back_as_bounded_quadrics():
    rng = np.random.default_rng(sweep(9))
    pts, *_ = placed(patch("hyperbolic_paraboloid", rng), rng, 0.002)
    prim = fit_segment(pts, kind="auto")
    assert isinstance(prim, Quadric)
    assert prim.quadric_class == "hyperbolic_paraboloid"
    assert np.all(prim.bounds[0] <= pts.min(axis=0)) and np.all(prim.bounds[1] >= pts.max(axis=0))
    mesh = prim.to_mesh()
    assert len(mesh.faces) > 0
    assert np.abs(orthogonal_distance(prim.coefficients, mesh.vertices)).max() < 0.05 * np.ptp(pts, axis=0).max()
    sph, *_ = placed(patch("sphere", rng), rng, 0.002)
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
