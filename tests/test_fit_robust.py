"""Robust fits: 10 % gross outliers must not change the class or the parameters much."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from seeding import sweep

from worldmodel.errors import FitError
from worldmodel.fit import fit_quadric, fit_segment, fit_segment_with_inliers
from worldmodel.fit.robust import msac, noise_level
from worldmodel.primitives import Cone, Cylinder, Plane, Sphere


def shape(kind, rng, n=450, noise=0.005):
    """(points with 10 % outliers, is_outlier mask, rotation, scale, translation)."""
    u, v = rng.uniform(size=n), rng.uniform(size=n)
    if kind == "sphere":
        th, ph = 0.4 * np.pi * u, 2 * np.pi * v
        local = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    elif kind == "cylinder":
        a = np.pi * u
        local = np.column_stack([np.cos(a), np.sin(a), 3 * (v - 0.5)])
    elif kind == "cone":
        a, h = 1.5 * np.pi * u, 0.4 + v
        local = np.column_stack([h * math.tan(0.4) * np.cos(a), h * math.tan(0.4) * np.sin(a), h])
    else:
        local = np.column_stack([3 * (u - 0.5), 3 * (v - 0.5), np.zeros(n)])
    size = float(np.linalg.norm(np.ptp(local, axis=0)))
    local = local + rng.normal(size=local.shape) * noise * size
    lo, hi = local.min(axis=0), local.max(axis=0)
    k = n // 9  # 10 % of all points
    ext = np.maximum(hi - lo, 0.3 * size)
    bad = rng.uniform(lo - 0.2 * ext, hi + 0.2 * ext, (k, 3))
    pts = np.vstack([local, bad])
    r = Rotation.random(random_state=rng).as_matrix()
    s, t = rng.uniform(0.3, 2.0), rng.uniform(-2, 2, 3)
    return pts @ r.T * s + t, np.r_[np.zeros(n, bool), np.ones(k, bool)], r, s, t


EXPECTED = {"sphere": Sphere, "cylinder": Cylinder, "cone": Cone, "plane": Plane}
# Share of the gross outliers a robust fit may keep: those that fall, by chance, within the
# inlier band of the surface. The outlier box is thin across a plane, so more of them do.
# Worst over 25 seeds (msac) and 12 x 2 (auto): sphere 0.14, cylinder 0.22, cone 0.14,
# plane 0.34; the bounds below are 1.3x those.
KEPT_OUTLIERS = {"sphere": 0.3, "cylinder": 0.3, "cone": 0.3, "plane": 0.45}


@pytest.mark.parametrize("kind", ["sphere", "cylinder", "cone", "plane"])
def test_auto_with_ten_percent_outliers(kind):
    rng = np.random.default_rng(sweep(sum(map(ord, kind))))
    for _ in range(2):
        pts, bad, r, s, t = shape(kind, rng)
        prim, inl = fit_segment_with_inliers(pts, kind="auto", seed=1)
        assert isinstance(prim, EXPECTED[kind])
        if kind in ("sphere", "cylinder"):
            assert abs(prim.radius - s) / s <= 0.02
        if kind == "cone":
            assert abs(math.degrees(prim.half_angle - 0.4)) <= 1.0
        # Most outliers rejected, nearly every surface point kept (worst 0.987 over 24 fits).
        assert inl[bad].mean() < KEPT_OUTLIERS[kind]
        assert inl[~bad].mean() > 0.95
        assert prim.inliers == inl.sum()


@pytest.mark.parametrize("kind", ["sphere", "cylinder", "cone", "plane"])
def test_msac_kinds_with_outliers(kind):
    rng = np.random.default_rng(sweep(100 + len(kind)))
    pts, bad, r, s, t = shape(kind, rng)
    prim, inl = fit_segment_with_inliers(pts, kind=kind, seed=3)
    assert isinstance(prim, EXPECTED[kind])
    # surface points kept: worst 0.949 over 25 seeds (the cone's narrow end)
    assert inl[bad].mean() < KEPT_OUTLIERS[kind] and inl[~bad].mean() > 0.9
    axis = r[:, 2]
    if kind == "sphere":
        assert abs(prim.radius - s) / s <= 0.02
    if kind == "cylinder":
        assert abs(prim.radius - s) / s <= 0.02
        assert math.degrees(math.acos(min(1, abs(prim.axis @ axis)))) < 1.5
    if kind == "plane":
        assert math.degrees(math.acos(min(1, abs(prim.normal @ axis)))) < 1.0
    # Deterministic for a seed.
    again = fit_segment(pts, kind=kind, seed=3)
    assert again.to_dict() == prim.to_dict()


def test_plain_least_squares_is_fooled_and_robust_is_not():
    # The seed paper's observation: outliers can change the selected quadric.
    rng = np.random.default_rng(sweep(4))
    pts, bad, r, s, t = shape("cylinder", rng)
    robust = fit_quadric(pts, robust=True)
    assert robust.quadric_class == "real_elliptic_cylinder"
    plain = fit_quadric(pts, robust=False)
    assert plain.rms > 5 * robust.rms


def test_noise_level_ignores_curvature_and_outliers():
    rng = np.random.default_rng(sweep(6))
    a, z = rng.uniform(0, np.pi, 3000), rng.uniform(-1, 1, 3000)
    pts = np.column_stack([0.3 * np.cos(a), 0.3 * np.sin(a), z])
    noisy = pts + rng.normal(size=pts.shape) * 0.002
    # Normal noise of an isotropic perturbation is its per-axis sigma.
    assert noise_level(noisy) == pytest.approx(0.002, rel=0.2)
    with_outliers = np.vstack([noisy, rng.uniform(-1, 1, (300, 3))])
    assert noise_level(with_outliers) == pytest.approx(0.002, rel=0.3)


def test_msac_needs_enough_points():
    with pytest.raises(FitError, match="at least"):
        fit_segment(np.random.default_rng(sweep(0)).normal(size=(3, 3)), kind="sphere")
    assert msac(np.zeros((2, 3)), np.zeros((2, 3)), "plane", 0.1) is None


def _gaussian_surface_with_outliers(kind, rng, n=2400, noise=0.003):
    """Gaussian noise (sigma = noise x size) on a surface plus 10 % uniform gross outliers
    farther than 6 sigma from it; returns (points, is_outlier)."""
    u, v = rng.uniform(size=n), rng.uniform(size=n)
    if kind == "cylinder":
        a = np.pi * u
        local, dist = np.column_stack([np.cos(a), np.sin(a), 3 * (v - 0.5)]), None
        dist = lambda p: np.abs(np.hypot(p[:, 0], p[:, 1]) - 1.0)  # noqa: E731
    else:
        local = np.column_stack([3 * (u - 0.5), 3 * (v - 0.5), np.zeros(n)])
        dist = lambda p: np.abs(p[:, 2])  # noqa: E731
    size = float(np.linalg.norm(np.ptp(local, axis=0)))
    sigma = noise * size
    local = local + rng.normal(size=local.shape) * sigma
    lo, hi = local.min(axis=0), local.max(axis=0)
    ext = np.maximum(hi - lo, 0.3 * size)
    bad = rng.uniform(lo - 0.2 * ext, hi + 0.2 * ext, (20 * n, 3))
    bad = bad[dist(bad) > 6 * sigma][: n // 9]
    pts = np.vstack([local, bad])
    r = Rotation.random(random_state=rng).as_matrix()
    return pts @ r.T * 0.7 + 0.3, np.r_[np.zeros(n, bool), np.ones(len(bad), bool)]


@pytest.mark.parametrize(("kind", "surface"),
                         [("auto", "cylinder"), ("auto", "plane"), ("cylinder", "cylinder"), ("plane", "plane")])
def test_robust_threshold_keeps_true_inliers(kind, surface):
    # The inlier threshold comes from a consistent scale of the untruncated residuals,
    # so it does not shrink pass after pass and cut into the Gaussian tail.
    rng = np.random.default_rng(sweep(len(kind) + 10 * len(surface)))
    pts, bad = _gaussian_surface_with_outliers(surface, rng)
    _, inl = fit_segment_with_inliers(pts, kind=kind, seed=2)
    assert inl[~bad].mean() >= 0.97
    assert 1 - inl[bad].mean() >= 0.90


def test_cylinder_without_robust_fit_on_a_shallow_arc():
    # A shallow noisy arc makes the best conic a hyperbola; the cylinder is still found.
    rng = np.random.default_rng(sweep(1))
    n = 800
    a, z = rng.uniform(0, 0.5, n), rng.uniform(-1, 1, n)
    pts = np.column_stack([np.cos(a), np.sin(a), z]) * 0.05 + rng.normal(size=(n, 3)) * 0.0015
    prim = fit_segment(pts, kind="cylinder", robust_fit=False)
    assert isinstance(prim, Cylinder)
    assert math.degrees(math.acos(min(1, abs(prim.axis[2])))) < 5.0
    assert prim.inliers == n
