"""The simulated range scanner against independent truth: brute-force ray casting, the
primitives' own distance functions, and statistics of the corruption it was asked for."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath
from seeding import sweep

from fixtures.scanner import (
    CAP_SECTIONS,
    HeightField,
    OpenSurface,
    fractal_heights,
    look_at,
    polygon_plane,
    ray_directions,
    rectangle,
    simulate_scan,
)
from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.primitives import Box, Cone, Convex, Cylinder, Ellipsoid, Plane, Quadric, Sphere

SHAPE = (120, 160)
FOV = (1.4, 1.1)
POSE = look_at([3.0, -3.0, 2.5], [0.0, 0.0, 0.3])


def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _hyperboloid_patch() -> Quadric:
    # x^2/a^2 + y^2/a^2 - z^2/c^2 = 1 about (1.2, 0.9, 0.5), clipped to a box around it.
    c0 = np.array([1.2, 0.9, 0.5])
    a2, c2 = 0.12**2, 0.2**2
    u, v, w = -c0[0] / a2, -c0[1] / a2, c0[2] / c2
    d = c0[0] ** 2 / a2 + c0[1] ** 2 / a2 - c0[2] ** 2 / c2 - 1
    return Quadric(coefficients=[1 / a2, 1 / a2, -1 / c2, 0, 0, 0, u, v, w, d],
                   bounds=[c0 - [0.3, 0.3, 0.25], c0 + [0.3, 0.3, 0.25]], quadric_class="hyperboloid_one_sheet")


def _rough_patch() -> HeightField:
    cell = 0.01
    hs = 0.05 + fractal_heights((61, 81), cell, 0.01, wavelengths=(0.04, 0.5), seed=3)
    return HeightField(origin=[-1.9, 0.9], cell=cell, heights=hs)


def _rough_disk() -> HeightField:
    cell = 0.01
    hs = 0.4 + fractal_heights((41, 41), cell, 0.01, wavelengths=(0.04, 0.3), seed=4)
    return HeightField(origin=[1.0, -1.6], cell=cell, heights=hs, radius=0.2)


def all_kinds_scene() -> list:
    """One of every kind the scanner casts, including a non-convex polygon."""
    l_floor = Plane(normal=[0, 0, 1], offset=0.0,
                    polygon=[[-2, -2, 0], [2, -2, 0], [2, 0, 0], [0, 0, 0], [0, 2, 0], [-2, 2, 0]])
    ang = np.linspace(0, 2 * np.pi, 5, endpoint=False)
    rot = _rotation([1, 0.3, 0.2], 0.9)
    ring = np.outer(np.cos(ang), rot[:, 0]) + np.outer(np.sin(ang), rot[:, 1])
    pentagon = polygon_plane(np.array([0.3, -1.2, 0.9]) + 0.25 * ring)
    box = Box(center=[0.5, -0.3, 0.3], rotation=_rotation([0.2, 0.4, 1.0], 0.7), size=[0.5, 0.35, 0.6])
    cyl = Cylinder(center=[-0.6, 0.4, 0.5], axis=[0.3, -0.2, 1.0], radius=0.2, height=0.7)
    tube = OpenSurface(Cylinder(center=[-1.2, -1.2, 0.3], axis=[1, 1, 0.1], radius=0.1, height=0.8))
    sphere = Sphere(center=[1.3, -0.9, 0.25], radius=0.22)
    ell = Ellipsoid(center=[-0.2, -1.3, 0.35], rotation=_rotation([1, 2, 3], 1.1), radii=[0.3, 0.18, 0.1])
    cone = Cone(apex=[0.6, 0.8, 1.2], axis=[0.1, -0.2, -1.0], half_angle=0.45, range=[0.25, 0.8])
    return [l_floor, pentagon, box, cyl, tube, sphere, ell, cone, _hyperboloid_patch(), _rough_patch(), _rough_disk()]


@pytest.fixture(scope="module")
def clean():
    return simulate_scan(all_kinds_scene(), POSE, SHAPE, FOV, seed=0)


# ---------------------------------------------------------------------------------------
# Independent brute force: implicit function + numpy.roots + matplotlib point-in-polygon
# ---------------------------------------------------------------------------------------
def _implicit_and_inside(sim, k):
    """F(p) (zero on the unbounded surface, quadratic along a ray) and the bounds predicate."""
    s = sim.surfaces[k]
    owner = sim.objects[sim.surface_object[k]]
    if s.type == "plane":
        n, off = s.normal, s.offset
        if isinstance(owner, (Cylinder, Cone)):  # a cap: the exact disk the polygon circumscribes
            c = s.polygon.mean(axis=0)
            r = np.linalg.norm(s.polygon[0] - c) * math.cos(math.pi / CAP_SECTIONS)
            return (lambda p: p @ n - off), (lambda p: np.linalg.norm(p - c) <= r + 1e-9)
        frame = np.linalg.svd(s.polygon - s.polygon.mean(axis=0))[2]
        u, v = frame[0], frame[1]
        c = s.polygon.mean(axis=0)
        path = MplPath(np.column_stack([(s.polygon - c) @ u, (s.polygon - c) @ v]))
        return (lambda p: p @ n - off), (lambda p: path.contains_point(((p - c) @ u, (p - c) @ v)))
    if s.type == "cylinder":
        def f(p):
            d = p - s.center
            return d @ d - (d @ s.axis) ** 2 - s.radius**2
        return f, (lambda p: abs((p - s.center) @ s.axis) <= s.height / 2 + 1e-9)
    if s.type == "sphere":
        return (lambda p: (p - s.center) @ (p - s.center) - s.radius**2), (lambda p: True)
    if s.type == "ellipsoid":
        return (lambda p: np.sum((((p - s.center) @ s.rotation) / s.radii) ** 2) - 1), (lambda p: True)
    if s.type == "cone":
        def f(p):
            d = p - s.apex
            return (d @ s.axis) ** 2 - (d @ d) * math.cos(s.half_angle) ** 2
        return f, (lambda p: s.range[0] - 1e-9 <= (p - s.apex) @ s.axis <= s.range[1] + 1e-9)
    if s.type == "quadric":
        a, b, c, ff, g, h, u, v, w, d = s.coefficients

        def f(p):
            x, y, z = p
            return a * x * x + b * y * y + c * z * z + 2 * (ff * y * z + g * z * x + h * x * y + u * x + v * y + w * z) + d
        return f, (lambda p: bool(np.all(p >= s.bounds[0] - 1e-9) and np.all(p <= s.bounds[1] + 1e-9)))
    raise AssertionError(s.type)


def _brute_force_ray(sim, origin, d, funcs):
    best, label = np.inf, -2
    for k, (f, inside) in enumerate(funcs):
        f0, f1, f2 = f(origin), f(origin + d), f(origin + 2 * d)
        qa = (f0 - 2 * f1 + f2) / 2
        coeffs = [qa, f1 - f0 - qa, f0]
        if abs(qa) < 1e-12 * (abs(coeffs[1]) + abs(f0)):
            coeffs = coeffs[1:]
        for t in sorted(r.real for r in np.roots(coeffs) if abs(r.imag) < 1e-9 * max(1, abs(r))):
            if 1e-6 < t < best and inside(origin + t * d):
                best, label = t, k
                break
    for field in sim.rough:
        # Fine steps over the stretch of the ray above the field's rectangle and height range.
        lo = np.array([*field.origin, field.heights.min()])
        hi = np.array([*field.xy_max, field.heights.max()])
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - origin) / d, (hi - origin) / d
        t0 = max(np.nanmax(np.minimum(ta, tb)), 1e-3)
        t1 = np.nanmin(np.maximum(ta, tb))
        if t0 > t1:
            continue
        ts = np.arange(t0, t1 + 2.5e-4, 2.5e-4)
        p = origin + ts[:, None] * d
        g = p[:, 2] - field.height(p[:, 0], p[:, 1])
        cross = np.flatnonzero((g[:-1] > 0) & (g[1:] <= 0))
        if len(cross) and ts[cross[0]] < best:
            best, label = ts[cross[0]], -1
    return best, label


def test_nearest_hit_matches_brute_force(clean):
    rng = np.random.default_rng(sweep(7))
    dirs = ray_directions(SHAPE, FOV, POSE)
    origin = POSE[:3, 3]
    funcs = [_implicit_and_inside(clean, k) for k in range(len(clean.surfaces))]
    # Rays of every label the scanner saw, plus random ones (some missing everything).
    grid_label = clean.point_labels()
    picks = [rng.choice(np.flatnonzero(grid_label == lab), 3) for lab in np.unique(grid_label[grid_label >= -1])]
    rays = np.unique(np.concatenate(picks + [rng.choice(len(dirs), 150, replace=False)]))
    row_of = {int(g): i for i, g in enumerate(clean.scan.grid_index)}
    for ray in rays:
        t_bf, lab_bf = _brute_force_ray(clean, origin, dirs[ray], funcs)
        i = row_of.get(int(ray))
        if i is None:
            assert lab_bf == -2, f"ray {ray}: scanner missed, brute force hit {lab_bf} at {t_bf}"
            continue
        t_sc = np.linalg.norm(clean.true_points[i] - origin)
        assert clean.labels[i] == lab_bf, f"ray {ray}: scanner label {clean.labels[i]}, brute force {lab_bf}"
        tol = 5e-4 if lab_bf == -1 else 1e-9 * t_bf
        assert abs(t_sc - t_bf) <= tol


def test_every_kind_is_seen(clean):
    counts = clean.points_per_surface
    for k, obj in enumerate(clean.objects):
        assert counts[clean.surface_object == k].sum() > 20, f"object {k} ({obj.type}) got no points"
    assert np.count_nonzero(clean.labels == -1) > 100  # the two rough patches
    assert not clean.outliers.any()


def test_noise_free_points_lie_on_their_surfaces(clean):
    pts = clean.points
    scale = np.ptp(pts, axis=0).max()
    for k, s in enumerate(clean.surfaces):
        mine = clean.labels == k
        if mine.any():
            assert s.distance(pts[mine]).max() < 1e-9 * scale, f"surface {k} ({s.type})"
    rough = clean.labels == -1
    z = np.full(rough.sum(), np.nan)
    for f in clean.rough:
        h = f.height(pts[rough, 0], pts[rough, 1])
        z = np.where(np.isnan(z), h, z)
    assert np.abs(pts[rough, 2] - z).max() < 1e-9 * scale
    np.testing.assert_array_equal(clean.points, clean.true_points)


def test_hits_lie_inside_the_bounds_of_their_surfaces(clean):
    pts = clean.points
    for k, s in enumerate(clean.surfaces):
        p = pts[clean.labels == k]
        if not len(p):
            continue
        _, inside = _implicit_and_inside(clean, k)
        assert all(inside(q) for q in p), f"surface {k} ({s.type}) has hits outside its bounds"
    # The L-shaped floor: nothing lands in its notch.
    floor = pts[clean.labels == 0]
    assert not np.any((floor[:, 0] > 1e-9) & (floor[:, 1] > 1e-9))


def test_box_faces_are_counter_clockwise_about_outward_normals(clean):
    box_id = next(i for i, o in enumerate(clean.objects) if o.type == "box")
    box = clean.objects[box_id]
    faces = [s for k, s in enumerate(clean.surfaces) if clean.surface_object[k] == box_id]
    assert len(faces) == 6
    for f in faces:
        poly = f.polygon
        newell = np.cross(poly - poly.mean(0), np.roll(poly, -1, axis=0) - poly.mean(0)).sum(0)
        assert newell @ f.normal > 0
        assert (poly.mean(0) - box.center) @ f.normal > 0
        np.testing.assert_allclose(poly @ f.normal, f.offset, atol=1e-12)


def test_range_noise_has_the_requested_sigma():
    sigma = 0.004
    floor = polygon_plane(rectangle([0, 0, 0], [1, 0, 0], [0, 1, 0], 3, 3))
    cyl = Cylinder(center=[0, 0, 0.5], axis=[0, 0, 1], radius=0.4, height=1.0)
    sph = Sphere(center=[1.0, 1.2, 0.5], radius=0.4)
    sim = simulate_scan([floor, cyl, sph], POSE, SHAPE, FOV, noise_sigma=sigma, seed=1)
    # Along the ray: exactly the Gaussian that was added.
    d = (sim.points - sim.true_points) @ np.eye(3)
    along = np.einsum("ij,ij->i", d, ray_directions(SHAPE, FOV, POSE)[sim.scan.grid_index])
    assert abs(along.std() / sigma - 1) < 0.05 and abs(along.mean()) < 0.1 * sigma
    # Orthogonally, via the ground-truth primitives: range error = distance / |cos incidence|.
    dirs = ray_directions(SHAPE, FOV, POSE)[sim.scan.grid_index]
    for k, s in enumerate(sim.surfaces):
        m = sim.labels == k
        if m.sum() < 500:
            continue
        p = sim.points[m]
        if s.type == "plane":
            normal = np.broadcast_to(s.normal, p.shape)
            signed = s.signed_distance(p)
        elif s.type == "cylinder":
            r = p - s.center - np.outer((p - s.center) @ s.axis, s.axis)
            normal = r / np.linalg.norm(r, axis=1, keepdims=True)
            signed = np.linalg.norm(r, axis=1) - s.radius
        else:
            r = p - s.center
            normal = r / np.linalg.norm(r, axis=1, keepdims=True)
            signed = np.linalg.norm(r, axis=1) - s.radius
        np.testing.assert_allclose(np.abs(signed), s.distance(p), atol=1e-12)
        cos = np.abs(np.einsum("ij,ij->i", normal, dirs[m]))
        keep = cos > 0.2
        err = signed[keep] / cos[keep]
        assert abs(err.std() / sigma - 1) < 0.2, f"surface {k} ({s.type})"
        assert s.rms == pytest.approx(np.sqrt(np.mean(s.distance(p) ** 2)))


def test_dropout_and_outlier_fractions_match_the_request():
    scene = all_kinds_scene()
    base = simulate_scan(scene, POSE, (150, 200), FOV, seed=2)
    sim = simulate_scan(scene, POSE, (150, 200), FOV, noise_sigma=0.002, dropout=0.05,
                        outlier_fraction=0.04, seed=2)
    n_hit = len(base.scan)
    p = 1 - len(sim.scan) / n_hit
    assert abs(p - 0.05) < 4 * math.sqrt(0.05 * 0.95 / n_hit)
    q = sim.outliers.mean()
    assert abs(q - 0.04) < 4 * math.sqrt(0.04 * 0.96 / len(sim.scan))
    assert np.all(sim.labels[sim.outliers] == -1)
    # Gross: clear of every ground-truth surface and of the rough fields.
    out = sim.points[sim.outliers]
    for s in sim.surfaces:
        assert s.distance(out).min() >= sim.outlier_clearance - 1e-12
    for f in sim.rough:
        h = f.height(out[:, 0], out[:, 1])
        assert np.all(np.isnan(h) | (np.abs(out[:, 2] - h) >= sim.outlier_clearance / math.sqrt(1 + f.max_slope**2)))
    # Both kinds: mixed pixels behind the true hit and random ranges on either side of it.
    dirs = ray_directions((150, 200), FOV, POSE)[sim.scan.grid_index[sim.outliers]]
    shift = np.einsum("ij,ij->i", out - sim.true_points[sim.outliers], dirs)
    assert np.all(np.abs(shift) >= sim.outlier_clearance - 1e-9)
    assert (shift < 0).sum() > 20 and (shift > 0).sum() > 20
    # Outliers are the only points away from their ray's true hit (beyond noise).
    inl = ~sim.outliers
    assert np.abs(np.linalg.norm(sim.points[inl] - sim.true_points[inl], axis=1)).max() < 8 * 0.002


def test_mixed_pixels_lie_between_an_edge_and_its_background():
    scene = all_kinds_scene()
    shape = (100, 130)
    base = simulate_scan(scene, POSE, shape, FOV)
    sim = simulate_scan(scene, POSE, shape, FOV, outlier_fraction=0.01, mixed_pixel_share=1.0, seed=3)
    h, w = shape
    true_range = np.full(h * w, np.nan)
    true_range[base.scan.grid_index] = np.linalg.norm(base.true_points - POSE[:3, 3], axis=1)
    grid = true_range.reshape(h, w)
    rays = sim.scan.grid_index[sim.outliers]
    assert len(rays) > 30
    measured = np.linalg.norm(sim.points[sim.outliers] - POSE[:3, 3], axis=1)
    for ray, r in zip(rays, measured):
        i, j = divmod(int(ray), w)
        nb = [grid[a, b] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)) if 0 <= a < h and 0 <= b < w]
        assert true_range[ray] < r < np.nanmax(nb), f"ray {ray} is not a mixed pixel"


def test_an_empty_scene_gives_an_empty_scan():
    sim = simulate_scan([], POSE, (5, 6), FOV, noise_sigma=0.01, dropout=0.1, outlier_fraction=0.1)
    assert len(sim.scan) == 0 and sim.scan.input_points == 30 and sim.scan.grid_shape == (5, 6)
    assert sim.labels.shape == (0,) and sim.surfaces == [] and sim.objects == []


def test_misses_are_dropped_and_the_scan_is_organized(clean):
    scan = clean.scan
    h, w = SHAPE
    assert scan.grid_shape == SHAPE and scan.input_points == h * w
    np.testing.assert_array_equal(scan.grid_index, scan.source_index)
    assert np.all(np.diff(scan.grid_index) > 0)
    assert len(scan) < h * w  # the sky and the floor's notch miss everything
    rays = ray_directions(SHAPE, FOV, POSE)[scan.grid_index]
    rel = scan.points - POSE[:3, 3]
    np.testing.assert_allclose(rel / np.linalg.norm(rel, axis=1, keepdims=True), rays, atol=1e-12)
    assert len(clean.point_labels()) == h * w
    assert np.count_nonzero(clean.point_labels() == -2) == h * w - len(scan)


def test_viewpoint_is_the_sensor_pose(clean):
    vp = clean.scan.viewpoint
    np.testing.assert_allclose(vp[:3], POSE[:3, 3])
    w, x, y, z = vp[3:]
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(rot, POSE[:3, :3], atol=1e-12)


def test_sensor_convention_z_forward_x_right_y_down():
    pose = look_at([0, 0, 1], [0, 5, 1])  # looking along world +y, z up
    d = ray_directions((3, 3), (0.6, 0.4), pose).reshape(3, 3, 3)
    np.testing.assert_allclose(d[1, 1], [0, 1, 0], atol=1e-12)
    assert d[0, 1, 2] > 0 and d[2, 1, 2] < 0  # row 0 looks up
    assert d[1, 0, 0] < 0 and d[1, 2, 0] > 0  # column 0 looks left
    np.testing.assert_allclose(np.degrees(np.arctan2(d[1, 2, 0], d[1, 2, 1])), np.degrees(0.2), atol=1e-9)
    sim = simulate_scan([Sphere(center=[0, 5, 1], radius=0.3)], pose, (9, 9), (0.6, 0.6))
    assert 9 * 4 + 4 in sim.scan.grid_index
    assert 0 not in sim.scan.grid_index


def test_same_seed_same_scan_other_seed_other_scan():
    scene = all_kinds_scene()
    kw = dict(noise_sigma=0.003, dropout=0.02, outlier_fraction=0.02)
    a = simulate_scan(scene, POSE, (60, 80), FOV, seed=5, **kw)
    b = simulate_scan(scene, POSE, (60, 80), FOV, seed=5, **kw)
    c = simulate_scan(scene, POSE, (60, 80), FOV, seed=6, **kw)
    for name in ("labels", "outliers", "true_points"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.scan.points, b.scan.points)
    np.testing.assert_array_equal(a.scan.grid_index, b.scan.grid_index)
    assert not np.array_equal(a.scan.grid_index, c.scan.grid_index) or not np.array_equal(a.scan.points, c.scan.points)


def test_ground_truth_model_round_trips(tmp_path):
    # Quadric patches have no display mesh of their own here; the rest is every other kind.
    scene = [o for o in all_kinds_scene() if not isinstance(o, Quadric)]
    clean = simulate_scan(scene, POSE, (60, 80), FOV)
    model = clean.ground_truth_model()
    assert isinstance(model, WorldModel)
    assert [p.type for p in model.primitives] == [o.type for o in clean.objects]
    assert model.source["finite_points"] == len(clean.scan)
    assert model.unmodeled_points == np.count_nonzero(clean.labels < 0)
    model.save(tmp_path / "gt.json")
    back = WorldModel.load(tmp_path / "gt.json")
    assert [p.type for p in back.primitives] == [p.type for p in model.primitives]
    assert [s.id for s in clean.surfaces] == list(range(len(clean.surfaces)))
    assert sum(o.inliers for o in clean.objects) == np.count_nonzero(clean.labels >= 0)


@settings(max_examples=12, deadline=None)
@given(axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda a: np.linalg.norm(a) > 0.2),
       angle=st.floats(0, 3.1), radii=st.tuples(*[st.floats(0.05, 0.4)] * 3),
       half_angle=st.floats(0.15, 1.2))
def test_rotated_ellipsoids_and_cones_are_hit_exactly(axis, angle, radii, half_angle):
    rot = _rotation(axis, angle)
    ell = Ellipsoid(center=[0.3, 0.2, 0.5], rotation=rot, radii=radii)
    cone = Cone(apex=[-0.8, -0.5, 0.9], axis=rot[:, 0], half_angle=half_angle, range=[0.1, 0.5])
    sim = simulate_scan([ell, OpenSurface(cone)], POSE, (40, 50), (0.8, 0.7))
    for k, s in enumerate(sim.surfaces):
        p = sim.points[sim.labels == k]
        if len(p):
            assert s.distance(p).max() < 1e-9
    p = sim.points[sim.labels == 1]
    h = (p - cone.apex) @ cone.axis
    assert np.all((h >= 0.1 - 1e-12) & (h <= 0.5 + 1e-12))


# ---------------------------------------------------------------------------------------
# Bad input: one clear error per branch
# ---------------------------------------------------------------------------------------
def test_bad_pose_is_refused():
    with pytest.raises(InputError, match="rigid transform"):
        simulate_scan([], np.diag([2.0, 1, 1, 1]), (4, 4), FOV)


def test_bad_pose_shape_is_refused():
    with pytest.raises(InputError, match=r"\(4, 4\)"):
        simulate_scan([], np.eye(3), (4, 4), FOV)


def test_bad_fraction_is_refused():
    with pytest.raises(InputError, match="dropout must be a fraction"):
        simulate_scan([], POSE, (4, 4), FOV, dropout=1.5)


def test_negative_noise_is_refused():
    with pytest.raises(InputError, match="noise_sigma"):
        simulate_scan([], POSE, (4, 4), FOV, noise_sigma=-1)


def test_bad_grid_is_refused():
    with pytest.raises(InputError, match="shape must be positive"):
        simulate_scan([], POSE, (0, 4), FOV)


def test_bad_fov_is_refused():
    with pytest.raises(InputError, match="fov"):
        simulate_scan([], POSE, (4, 4), (4.0, 1.0))


def test_unbounded_plane_is_refused():
    with pytest.raises(InputError, match="polygon"):
        simulate_scan([Plane(normal=[0, 0, 1], offset=0)], POSE, (4, 4), FOV)


def test_unsupported_object_is_refused():
    cube = Convex(vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
                  faces=[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(InputError, match="cannot cast Convex"):
        simulate_scan([cube], POSE, (4, 4), FOV)


def test_open_surface_needs_a_cylinder_or_cone():
    with pytest.raises(InputError, match="OpenSurface wraps"):
        OpenSurface(Sphere(center=[0, 0, 0], radius=1))


def test_look_at_refuses_a_vertical_view_with_vertical_up():
    with pytest.raises(InputError, match="parallel to 'up'"):
        look_at([0, 0, 2], [0, 0, 0])
