"""Preprocessing: scale estimates, outlier flags, down-sampling, normals, noise model."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from seeding import sweep

from worldmodel.preprocess import (
    estimate_normals,
    find_duplicates,
    point_spacing,
    preprocess,
    radius_outliers,
    scan_extent,
    smallest_eigenvectors,
    statistical_outliers,
    voxel_downsample,
)
from worldmodel.scan import Scan


def _grid_plane(step=0.01, n=60, noise=0.0, rng=None):
    g = np.arange(n) * step
    x, y = np.meshgrid(g, g)
    z = np.zeros_like(x) if rng is None else rng.normal(size=x.shape) * noise
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()])


def _depth_image(h=120, w=160, fov=math.pi / 3, depth=2.0, noise=0.0, rng=None):
    """An organized scan of a wall z = depth (sensor at the origin looking along +z) with
    a box face 0.5 m in front of it: a depth jump around the box."""
    u = (np.arange(w) - (w - 1) / 2) / ((w - 1) / 2) * math.tan(fov / 2)
    v = (np.arange(h) - (h - 1) / 2) / ((w - 1) / 2) * math.tan(fov / 2)
    uu, vv = np.meshgrid(u, v)
    z = np.full(uu.shape, depth)
    box = (np.abs(uu) < 0.15) & (np.abs(vv) < 0.15)
    z[box] = depth - 0.5
    if rng is not None:
        z = z + rng.normal(size=z.shape) * noise
    pts = np.stack([uu * z, vv * z, z], axis=2).reshape(-1, 3)
    return Scan(points=pts, grid_shape=(h, w), viewpoint=[0, 0, 0, 1, 0, 0, 0]), box.ravel()


def test_point_spacing_and_extent_of_a_regular_grid():
    pts = _grid_plane(step=0.01, n=50)
    assert point_spacing(pts) == pytest.approx(0.01, rel=1e-9)
    assert scan_extent(pts) == pytest.approx(0.49 * 0.99 * math.sqrt(2), rel=0.02)
    assert point_spacing(pts[:1]) == 0.0


def test_statistical_outliers_find_far_points(rng):
    pts = _grid_plane(step=0.01, n=60, noise=0.001, rng=rng)
    far = rng.uniform(-1, 1, (40, 3)) + np.array([0.3, 0.3, 0.5])
    flags = statistical_outliers(np.vstack([pts, far]))
    assert flags[len(pts):].mean() >= 0.95
    assert flags[:len(pts)].mean() <= 0.01


def test_statistical_outliers_reject_bad_arguments():
    pts = _grid_plane(n=10)
    with pytest.raises(ValueError, match="k must be at least 1"):
        statistical_outliers(pts, k=0)
    with pytest.raises(ValueError, match="std_ratio must be positive"):
        statistical_outliers(pts, std_ratio=0)


def test_radius_outliers_flag_isolated_points():
    pts = _grid_plane(step=0.01, n=30)
    lonely = np.array([[5.0, 5.0, 5.0], [-3.0, 0.0, 1.0]])
    flags = radius_outliers(np.vstack([pts, lonely]), radius=0.03, min_neighbors=2)
    assert flags[-2:].all() and not flags[:-2].any()
    with pytest.raises(ValueError, match="radius must be positive"):
        radius_outliers(pts, radius=-1.0)


def test_voxel_downsample_keeps_one_point_per_voxel_nearest_its_centroid(rng):
    pts = rng.uniform(0, 1, (3000, 3))
    voxel = 0.2
    kept = voxel_downsample(pts, voxel)
    keys = np.floor((pts - pts.min(axis=0)) / voxel).astype(int)
    uniq = {tuple(k) for k in keys}
    assert len(kept) == len(uniq)
    assert len({tuple(k) for k in keys[kept]}) == len(kept)
    # brute force: the representative of one voxel is the point nearest its centroid
    k0 = tuple(keys[kept[0]])
    members = np.nonzero((keys == k0).all(axis=1))[0]
    cent = pts[members].mean(axis=0)
    assert kept[0] == members[np.argmin(np.linalg.norm(pts[members] - cent, axis=1))]
    with pytest.raises(ValueError, match="voxel must be positive"):
        voxel_downsample(pts, 0.0)


def test_knn_normals_of_a_sphere_are_radial_and_face_the_viewpoint(rng):
    v = rng.normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v = v[v[:, 2] > 0]  # the cap a sensor above sees
    pts = 0.5 * v + rng.normal(size=v.shape) * 0.0005
    normals, curvature, sigma = estimate_normals(pts, k=16, viewpoint=np.array([0, 0, 3.0]))
    cosang = np.abs(np.einsum("ij,ij->i", normals, v))
    assert np.median(np.degrees(np.arccos(np.clip(cosang, -1, 1)))) < 3.0
    facing = np.einsum("ij,ij->i", normals, np.array([0, 0, 3.0]) - pts) > 0
    assert facing.all()
    assert np.all((curvature >= 0) & (curvature <= 1 / 3 + 1e-9))
    with pytest.raises(ValueError, match="k must be at least 3"):
        estimate_normals(pts, k=2)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_closed_form_eigenvector_matches_numpy(seed):
    rng = np.random.default_rng(sweep(seed))
    a = rng.normal(size=(50, 3, 3))
    c = a @ a.transpose(0, 2, 1)
    c[:5] *= rng.uniform(1e-6, 1e3, (5, 1, 1))
    cov = np.stack([c[:, 0, 0], c[:, 0, 1], c[:, 0, 2], c[:, 1, 1], c[:, 1, 2], c[:, 2, 2]], axis=1)
    vec, l0, _ = smallest_eigenvectors(cov)
    w, v = np.linalg.eigh(c)
    assert np.allclose(l0, w[:, 0], atol=1e-9 * np.abs(w).max(axis=1).max())
    assert np.allclose(np.abs(np.einsum("ij,ij->i", vec, v[:, :, 0])), 1.0, atol=1e-6)


def test_organized_normals_do_not_mix_the_two_sides_of_a_depth_jump(rng):
    scan, box = _depth_image(noise=0.0005, rng=rng)
    pre = preprocess(scan, window=3)
    assert pre.window == 3
    ang = np.degrees(np.arccos(np.clip(np.abs(pre.normals[:, 2]), 0, 1)))
    ok = pre.normal_valid
    # both the wall and the box face are fronto-parallel: every normal along z, the
    # pixels at the jump included
    assert ok.mean() > 0.97
    assert np.percentile(ang[ok], 99) < 5.0
    facing = np.einsum("ij,ij->i", pre.normals[ok], -scan.points[ok]) > 0
    assert facing.all()


def test_preprocess_estimates_range_noise_and_flags_outliers_of_a_simulated_scan():
    from fixtures.scenes import load_scene

    sim = load_scene("corner", seed=3)
    pre = preprocess(sim.scan)
    # the scanner's noise is along the ray: the estimate is close to it
    assert 0.6 * sim.noise_sigma < pre.noise < 1.4 * sim.noise_sigma
    assert pre.outliers[sim.outliers].mean() > 0.9
    assert pre.outliers[sim.labels >= 0].mean() < 0.05
    # normals on the three room planes agree with the truth
    for k in range(3):
        on = (sim.labels == k) & pre.normal_valid
        cosang = np.abs(pre.normals[on] @ sim.surfaces[k].normal)
        assert np.median(np.degrees(np.arccos(np.clip(cosang, 0, 1)))) < 3.0
    assert pre.spacing > 0 and pre.extent > 3.0
    # the default window is about 1 % of the extent across
    assert pre.window == int(np.clip(round(0.01 * pre.extent / (2 * pre.spacing)), 2, 8))


def test_preprocess_of_an_unorganized_cloud_with_voxel_downsampling(rng):
    pts = _grid_plane(step=0.005, n=80, noise=0.0005, rng=rng)
    scan = Scan(points=pts, viewpoint=[0.2, 0.2, 1.0, 1, 0, 0, 0])
    pre = preprocess(scan, voxel=0.01)
    assert pre.kept is not None and len(pre.kept) == len(pre.normals) < len(pts)
    assert np.all(pre.normals[pre.normal_valid][:, 2] > 0.99)
    assert pre.noise_exponent == 0.0 and pre.pitch is None


def test_preprocess_rejects_a_bad_window():
    scan, _ = _depth_image(h=20, w=20)
    with pytest.raises(ValueError, match="window must be at least 1"):
        preprocess(scan, window=0)


def test_find_duplicates_merges_exact_and_near_copies_only(rng):
    # a jittered 1 cm grid (nearest neighbours 0.6-1.4 cm apart) with a third of its
    # points repeated exactly, a tenth once more 1 um away, shuffled
    base = _grid_plane(step=0.01, n=60) + rng.uniform(-0.002, 0.002, (3600, 3))
    exact = rng.choice(len(base), 1200, replace=False)
    near = rng.choice(len(base), 360, replace=False)
    shift = rng.normal(size=(360, 3))
    shift *= 1e-6 / np.linalg.norm(shift, axis=1, keepdims=True)
    pts = np.vstack([base, base[exact], base[near] + shift])
    origin = np.concatenate([np.arange(len(base)), exact, near])
    perm = rng.permutation(len(pts))
    pts, origin = pts[perm], origin[perm]
    dup = find_duplicates(pts)
    assert dup.count == 1200 + 360 and dup.exact == 1200
    # every point's representative is a copy of the same original point
    assert np.array_equal(origin[dup.kept][dup.representative], origin)
    assert len(np.unique(origin[dup.kept])) == len(base)
    # the representative is the first of its group in point order
    assert np.all(dup.kept[dup.representative] <= np.arange(len(pts)))
    only_exact = find_duplicates(pts, near=False)
    assert only_exact.count == only_exact.exact == 1200


def test_find_duplicates_of_a_clean_cloud_and_bad_arguments(rng):
    pts = _grid_plane(step=0.01, n=30) + rng.uniform(-0.002, 0.002, (900, 3))
    dup = find_duplicates(pts)
    assert dup.count == 0 and np.array_equal(dup.kept, np.arange(900))
    assert find_duplicates(np.zeros((0, 3))).count == 0
    with pytest.raises(ValueError, match="fraction must be in"):
        find_duplicates(pts, fraction=0)
    with pytest.raises(ValueError, match="k must be at least 2"):
        find_duplicates(pts, k=1)
