"""Plane fits and extents against analytic planes and polygons."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from worldmodel.errors import FitError, InputError
from worldmodel.fit import fit_plane
from worldmodel.primitives import orthonormal_frame


def planar(rng, uv, normal, offset, noise=0.0):
    f = orthonormal_frame(normal)
    pts = uv[:, :1] * f[:, 0] + uv[:, 1:] * f[:, 1] + offset * f[:, 2]
    return pts + rng.normal(size=pts.shape) * noise, f


def signed_area(poly, normal):
    return 0.5 * float(np.sum(np.cross(poly, np.roll(poly, -1, axis=0)) @ normal))


def test_tls_recovers_normal_and_offset(rng):
    normal = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    pts, _ = planar(rng, rng.uniform(-1, 1, (800, 2)), normal, -2.0, noise=0.005)
    p = fit_plane(pts)
    # Oriented toward the origin (the sensor): normal . 0 - offset >= 0.
    assert p.offset <= 0
    n = p.normal if p.normal @ normal > 0 else -p.normal
    assert np.degrees(np.arccos(min(1.0, abs(p.normal @ normal)))) < 0.5
    assert abs(abs(p.offset) - 2.0) < 0.003
    assert p.inliers == 800
    assert p.rms == pytest.approx(0.005, rel=0.15)
    assert p.max_residual >= p.rms
    assert n @ normal > 0


def test_paper_method_agrees_off_the_origin_and_fails_through_it(rng):
    normal = np.array([0.0, 0.0, 1.0])
    pts, _ = planar(rng, rng.uniform(-1, 1, (300, 2)), normal, 3.0, noise=0.001)
    a, b = fit_plane(pts, method="paper"), fit_plane(pts)
    assert abs(a.normal @ b.normal) > 1 - 1e-6
    assert abs(a.offset - b.offset) < 1e-3
    through, _ = planar(rng, rng.uniform(-1, 1, (300, 2)), normal, 0.0)
    with pytest.raises(FitError, match="through the origin"):
        fit_plane(through, method="paper")
    assert abs(fit_plane(through).normal @ normal) > 1 - 1e-12


def test_circle_extent_is_the_papers_polygon(rng):
    uv = rng.uniform([-2, -1], [2, 1], (3000, 2))
    pts, f = planar(rng, uv, np.array([0.3, 0.4, 0.866]), 1.0)
    p = fit_plane(pts, extent="circle", sectors=16, grow=None)
    poly = p.polygon
    assert 3 <= len(poly) <= 16
    # Vertices are data points, counter-clockwise about the normal.
    d = np.linalg.norm(pts[:, None, :] - poly[None], axis=2).min(axis=0)
    assert d.max() < 1e-9
    assert signed_area(poly, p.normal) > 0
    # A rectangle 4 x 2: the circle keeps its corners (area close to 8).
    assert 0.85 * 8 < signed_area(poly, p.normal) <= 8


def test_hull_and_concave_extents_of_an_l_shape(rng):
    uv = rng.uniform(0, 2, (6000, 2))
    uv = uv[~((uv[:, 0] > 1) & (uv[:, 1] > 1))]  # L: area 3
    pts, _ = planar(rng, uv, np.array([0.0, 1.0, 0.0]), 0.5)
    hull = fit_plane(pts, extent="hull")
    concave = fit_plane(pts, extent="concave")
    a_hull, a_conc = signed_area(hull.polygon, hull.normal), signed_area(concave.polygon, concave.normal)
    assert a_hull == pytest.approx(3.5, rel=0.03)  # the hull bridges the notch
    # Random samples leave about a point spacing bare along the 8 m outline.
    assert 2.75 < a_conc < 3.02
    # The notch's corner (1.5, 1.5) is outside the concave outline.
    from matplotlib.path import Path

    f = orthonormal_frame(concave.normal)
    notch = np.array([[1.5, 1.5]]) @ f[:, :2].T + 0.5 * concave.normal * np.sign(concave.normal @ [0, 1, 0])
    assert not Path(concave.polygon @ f[:, :2]).contains_points(notch @ f[:, :2])[0]


def test_degenerate_input():
    with pytest.raises(FitError, match="at least 3 points"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(FitError, match="collinear"):
        fit_plane(np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]))
    with pytest.raises(FitError, match="coincide"):
        fit_plane(np.ones((5, 3)))
    with pytest.raises(InputError, match="shape"):
        fit_plane(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="unknown plane method"):
        fit_plane(np.eye(3), method="svd")
    with pytest.raises(ValueError, match="unknown extent"):
        fit_plane(np.eye(3), extent="blob")


def test_rotated_plane_normal_error_below_one_degree(rng):
    for _ in range(5):
        r = Rotation.random(random_state=rng).as_matrix()
        normal = r[:, 2]
        pts, _ = planar(rng, rng.uniform(-1, 1, (500, 2)), normal, rng.uniform(-3, 3), noise=0.005 * 2.83)
        p = fit_plane(pts)
        assert np.degrees(np.arccos(min(1.0, abs(p.normal @ normal)))) < 1.0
