"""The geometric torus fit (pipe elbows) against the ground truth of sampled elbows."""

import math

import numpy as np
import pytest
from seeding import sweep

from worldmodel.errors import FitError
from worldmodel.fit import fit_segment
from worldmodel.fit.torus import TorusParams, fit_torus, torus_from_cylinders, torus_residual


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _elbow(rng, n=600, big=0.45, small=0.08, noise=0.0, outliers=0.0, span=math.pi / 2):
    """Points of a bend as a scanner sees it (220 degrees of the tube), random pose."""
    u = rng.uniform(0, span, n)
    v = rng.uniform(-1, 1, n) * math.radians(110)
    rad = big + small * np.cos(v)
    local = np.column_stack([rad * np.cos(u), rad * np.sin(u), small * np.sin(v)])
    local += rng.normal(size=local.shape) * noise
    k = int(round(n * outliers / (1 - outliers)))
    if k:
        lo, hi = local.min(axis=0), local.max(axis=0)
        local = np.vstack([local, rng.uniform(lo - 0.1, hi + 0.1, (k, 3))])
    rot, t = _rotation(rng), rng.uniform(-2, 2, 3)
    return local @ rot.T + t, rot, t


def _axis_deg(a, b):
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


def test_noiseless_elbow_is_recovered_exactly():
    rng = np.random.default_rng(sweep(11))
    pts, rot, t = _elbow(rng)
    prim, inl = fit_torus(pts)
    assert inl.all()
    assert prim.major_radius == pytest.approx(0.45, abs=1e-7)
    assert prim.minor_radius == pytest.approx(0.08, abs=1e-7)
    assert _axis_deg(prim.axis, rot[:, 2]) < 1e-5
    np.testing.assert_allclose(prim.center, t, atol=1e-7)
    assert prim.rms < 1e-8
    # the covered angular range is the 90-degree bend (samples reach within ~0.5 deg of its ends)
    assert prim.angle_range[0] == 0.0 and abs(prim.angle_range[1] - math.pi / 2) < 0.02
    assert np.all(np.abs(prim.solid_signed_distance(pts)) < 1e-6)  # the data lie on the bounded solid


@pytest.mark.parametrize("noise, outliers", [(0.001, 0.0), (0.003, 0.0), (0.001, 0.2)])
def test_noisy_elbows_within_tolerance_across_seeds(noise, outliers):
    # Worst over seeds 0..5 x sweep offsets 0..3: major 0.83 %, minor 0.65 %, axis 0.68 deg
    # (at 3 mm noise on an 80 mm tube; 0.28 %, 0.22 %, 0.22 deg at 1 mm, with or without 20 %
    # outliers); the thresholds keep a factor >= 2 over that worst case.
    for seed in range(6):
        rng = np.random.default_rng(sweep(100 + seed))
        pts, rot, _ = _elbow(rng, noise=noise, outliers=outliers)
        prim = fit_segment(pts, kind="torus", robust_fit=True)
        assert abs(prim.major_radius / 0.45 - 1) < 0.017
        assert abs(prim.minor_radius / 0.08 - 1) < 0.013
        assert _axis_deg(prim.axis, rot[:, 2]) < 1.4
        if outliers:
            assert prim.inliers < len(pts) * 0.9  # the outliers were rejected
            assert prim.rms < 2 * noise


def test_two_pipe_initialisation_agrees_with_the_normals():
    rng = np.random.default_rng(sweep(12))
    pts, rot, t = _elbow(rng, noise=0.001)
    # the two pipes of a 90-degree bend about the local z: tangent at u = 0 and u = pi / 2
    p1, a1 = t + rot @ [0.45, 0, 0], rot @ [0, 1.0, 0]
    p2, a2 = t + rot @ [0, 0.45, 0], rot @ [1.0, 0, 0]
    init = torus_from_cylinders(pts, p1, a1, p2, a2)
    assert abs(init.major_radius / 0.45 - 1) < 0.05 and _axis_deg(init.axis, rot[:, 2]) < 1e-9
    a, _ = fit_torus(pts, init=init)
    b, _ = fit_torus(pts)
    assert abs(a.major_radius - b.major_radius) < 1e-6 and abs(a.minor_radius - b.minor_radius) < 1e-6
    with pytest.raises(FitError, match="parallel"):
        torus_from_cylinders(pts, p1, a1, p2, a1)


def test_degenerate_input_raises_fit_error():
    rng = np.random.default_rng(sweep(13))
    flat = np.column_stack([rng.uniform(size=(100, 2)), np.zeros(100)])
    with pytest.raises(FitError, match="coplanar"):
        fit_torus(flat)
    with pytest.raises(FitError, match="at least"):
        fit_torus(rng.normal(size=(5, 3)))
    assert torus_residual(np.array([[1.0, 0, 0]]), np.zeros(3), np.array([0, 0, 1.0]), 1.0, 0.2)[0] == -0.2
    assert isinstance(TorusParams(np.zeros(3), np.array([0, 0, 1.0]), 1.0, 0.1), TorusParams)
