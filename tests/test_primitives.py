"""Primitive geometry against independent truth: analytic surfaces sampled densely."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from seeding import sweep

from worldmodel.convex import convex_hull
from worldmodel.errors import InputError
from worldmodel.primitives import (
    Box,
    Cone,
    Convex,
    Cylinder,
    Ellipsoid,
    Plane,
    Quadric,
    Sphere,
    from_dict,
    orthonormal_frame,
)


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def _brute_distance(surface_points, queries):
    from scipy.spatial import cKDTree

    d, _ = cKDTree(surface_points).query(queries)
    return d


def test_sphere_and_cylinder_distance_against_sampled_surface(rng):
    s = Sphere(center=[0.3, -0.2, 1.0], radius=0.5)
    u = rng.normal(size=(200_000, 3))
    surf = s.center + 0.5 * u / np.linalg.norm(u, axis=1, keepdims=True)
    q = s.center + rng.uniform(-1.5, 1.5, size=(200, 3))
    np.testing.assert_allclose(s.distance(q), _brute_distance(surf, q), atol=5e-3)

    c = Cylinder(center=[0, 0, 0], axis=[1, 1, 0], radius=0.2, height=10.0)
    frame = orthonormal_frame(c.axis)
    t = rng.uniform(0, 2 * np.pi, 300_000)
    h = rng.uniform(-5, 5, 300_000)
    surf = (np.column_stack([0.2 * np.cos(t), 0.2 * np.sin(t), h]) @ frame.T)
    q = rng.uniform(-0.6, 0.6, size=(200, 3))
    np.testing.assert_allclose(c.distance(q), _brute_distance(surf, q), atol=5e-3)


def test_ellipsoid_distance_is_exact_off_axes(rng):
    e = Ellipsoid(center=[1, 2, 3], rotation=_random_rotation(rng), radii=[0.5, 1.0, 1.5])
    # Dense surface sample through the parametrisation; queries away from the principal
    # planes, where the closest-point root is unique.
    th = rng.uniform(0, np.pi, 400_000)
    ph = rng.uniform(0, 2 * np.pi, 400_000)
    local = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]) * e.radii
    surf = local @ e.rotation.T + e.center
    ql = rng.uniform(-2.5, 2.5, size=(100, 3))
    ql = ql[np.all(np.abs(ql) > 0.2, axis=1)]
    q = ql @ e.rotation.T + e.center
    np.testing.assert_allclose(e.distance(q), _brute_distance(surf, q), atol=1e-2)


def test_box_signed_distance_matches_definition():
    b = Box(center=[0, 0, 0], rotation=np.eye(3), size=[2, 4, 6])
    q = np.array([[0, 0, 0], [2, 0, 0], [2, 3, 0], [0.5, 0.5, 0.5]])
    np.testing.assert_allclose(b.signed_distance(q), [-1, 1, math.hypot(1, 1), -0.5])


def test_cone_distance_against_sampled_surface(rng):
    c = Cone(apex=[0, 0, 0], axis=[0, 0, 1], half_angle=0.4, range=[0.0, 3.0])
    h = rng.uniform(0, 3, 400_000)
    t = rng.uniform(0, 2 * np.pi, 400_000)
    r = h * math.tan(0.4)
    surf = np.column_stack([r * np.cos(t), r * np.sin(t), h])
    q = rng.uniform(-0.8, 0.8, size=(200, 3)) + [0, 0, 1.5]
    np.testing.assert_allclose(c.distance(q), _brute_distance(surf, q), atol=1e-2)


def test_quadric_sampson_distance_of_a_sphere_near_its_surface(rng):
    # x^2 + y^2 + z^2 - 1 = 0: near the surface |f|/|grad f| ~ |r - 1|.
    q = Quadric(coefficients=[1, 1, 1, 0, 0, 0, 0, 0, 0, -1], bounds=[[-1, -1, -1], [1, 1, 1]])
    u = rng.normal(size=(100, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = u * 1.001
    np.testing.assert_allclose(q.distance(p), 0.001, rtol=2e-3)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_json_round_trip_is_lossless(seed):
    rng = np.random.default_rng(sweep(seed))
    prims = [
        Plane(id=0, normal=rng.normal(size=3), offset=rng.normal(), polygon=rng.normal(size=(5, 3)), inliers=5, rms=0.1),
        Box(id=1, center=rng.normal(size=3), rotation=_random_rotation(rng), size=rng.uniform(0.1, 1, 3)),
        Cylinder(id=2, center=rng.normal(size=3), axis=rng.normal(size=3), radius=0.3, height=2.0,
                 quadric_class="real_elliptic_cylinder"),
        Sphere(id=3, center=rng.normal(size=3), radius=0.7, max_residual=0.01),
        Ellipsoid(id=4, center=rng.normal(size=3), rotation=_random_rotation(rng), radii=[1, 2, 3]),
        Cone(id=5, apex=rng.normal(size=3), axis=rng.normal(size=3), half_angle=0.3, range=[0.1, 1.0]),
        Convex(id=6, vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], faces=[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
               margin=float(rng.uniform(0, 0.01)), source="residual"),
        Quadric(id=7, coefficients=rng.normal(size=10), bounds=[[-1, -1, -1], [1, 1, 1]]),
    ]
    for p in prims:
        d = json.loads(json.dumps(p.to_dict()))
        q = from_dict(d)
        assert type(q) is type(p)
        assert q.to_dict() == p.to_dict()
        assert (q.margin, q.source) == (p.margin, p.source)
    assert "margin" not in prims[0].to_dict() and "source" not in prims[0].to_dict()  # additive: absent by default


@pytest.mark.parametrize("bad, match", [
    ({"type": "helix", "id": 0, "inliers": 1, "rms": 0}, "unknown primitive type 'helix'"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0]}, "missing field 'radius'"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0], "radius": 1}, r"'center' must have shape \(3\)"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0], "radius": -1}, "'radius' must be positive"),
    ({"type": "plane", "id": 0, "inliers": 1, "rms": 0, "normal": [0, 0, 0], "offset": 0, "polygon": []}, "non-zero vector"),
    ({"type": "box", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0], "rotation": [[1, 1, 0], [0, 1, 0], [0, 0, 1]], "size": [1, 1, 1]}, "rotation matrix"),
    ({"type": "cone", "id": 0, "inliers": 1, "rms": 0, "apex": [0, 0, 0], "axis": [0, 0, 1], "half_angle": 2.0, "range": [0, 1]}, "below pi/2"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0], "radius": 1, "quadric_class": "torus"}, "unknown quadric_class"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0], "radius": 1, "margin": -0.1}, "'margin' must be non-negative"),
    ({"type": "sphere", "id": 0, "inliers": 1, "rms": 0, "center": [0, 0, 0], "radius": 1, "source": "guess"}, "'source' must be one of fit, residual"),
    ("sphere", "must be a JSON object"),
])
def test_from_dict_names_the_problem(bad, match):
    with pytest.raises(InputError, match=match):
        from_dict(bad)


def test_meshes_bound_their_primitives(rng):
    # Display meshes lie on the primitive's surface (vertices at zero distance).
    prims = [
        Cylinder(center=[0, 0, 0], axis=[0, 1, 1], radius=0.3, height=1.0),
        Sphere(center=[1, 0, 0], radius=0.5),
        Ellipsoid(center=[0, 1, 0], rotation=_random_rotation(rng), radii=[0.2, 0.4, 0.6]),
        Cone(apex=[0, 0, 0], axis=[1, 0, 0], half_angle=0.5, range=[0.2, 1.0]),
    ]
    for p in prims:
        m = p.to_mesh()
        side = m.vertices
        if isinstance(p, Cylinder):  # cap centres sit on the axis, not on the lateral surface
            side = side[np.linalg.norm(np.cross(side - p.center, p.axis), axis=1) > 1e-9]
        assert np.max(p.distance(side)) < 1e-6
        assert len(m.faces) > 0


@pytest.mark.parametrize("sections", [8, 32])
def test_display_triangle_counts_are_the_meshes_face_counts(rng, sections):
    # The model's statistics count display triangles without building meshes: the count
    # of every type must be what to_mesh builds.
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0.5, 0.4, 0], [0, 1, 0]], float)  # concave
    hull = convex_hull(rng.normal(size=(40, 3)))
    prims = [
        Plane(normal=[0, 0, 1], offset=0.0, polygon=square),
        Plane(normal=[0, 0, 1], offset=0.0, polygon=np.zeros((0, 3))),
        Box(center=[0, 0, 0], rotation=_random_rotation(rng), size=[1, 2, 3]),
        Cylinder(center=[0, 0, 0], axis=[0, 1, 1], radius=0.3, height=1.0),
        Sphere(center=[1, 0, 0], radius=0.5),
        Ellipsoid(center=[0, 1, 0], rotation=_random_rotation(rng), radii=[0.2, 0.4, 0.6]),
        Cone(apex=[0, 0, 0], axis=[1, 0, 0], half_angle=0.5, range=[0.2, 1.0]),
        Convex(vertices=hull.vertices, faces=hull.faces),
        Quadric(coefficients=[1, 1, 1, 0, 0, 0, 0, 0, 0, -1], bounds=[[-2, -2, -2], [2, 2, 2]]),
    ]
    for p in prims:
        assert p.display_triangles(sections) == len(p.to_mesh(sections).faces), p.type
