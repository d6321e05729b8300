"""Pipe-elbow fixtures: the ray-torus quartic against brute-force marching, the elbow scenes'
ground truth, and the torus fit on their labelled points."""

import math

import numpy as np
import pytest
from seeding import sweep

from fixtures.scanner import ray_torus_roots
from fixtures.scenes import load_scene, scene_spec
from worldmodel.fit import fit_segment
from worldmodel.primitives import Cylinder, Torus


def _torus_value(p, big, small):
    return np.hypot(np.hypot(p[..., 0], p[..., 1]) - big, p[..., 2]) - small


def test_ray_torus_roots_match_brute_force_marching():
    rng = np.random.default_rng(sweep(21))
    big, small = 1.0, 0.15
    o = rng.uniform(-2.5, 2.5, (300, 3))
    # half the rays aimed at points of the tube's neighbourhood, half at random
    aim = rng.uniform(0, 2 * np.pi, 300)
    target = np.column_stack([np.cos(aim), np.sin(aim), rng.uniform(-0.2, 0.2, 300)])
    d = np.where(np.arange(300)[:, None] % 2 == 0, target - o, rng.normal(size=(300, 3)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    roots = ray_torus_roots(o, d, big, small)
    hit = np.isfinite(roots)
    p = o[:, None, :] + roots[:, :, None] * d[:, None, :]
    assert np.max(np.abs(_torus_value(p[hit], big, small))) < 1e-12
    ts = np.linspace(0, 6, 30001)
    hits = 0
    for i in range(len(o)):
        g = _torus_value(o[i] + ts[:, None] * d[i], big, small)
        brute = ts[np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:]))]
        got = np.sort(roots[i][hit[i] & (roots[i] > 0) & (roots[i] < 6)])
        assert len(got) == len(brute)
        np.testing.assert_allclose(got, brute, atol=2e-4)  # the marching step
        hits += len(brute) > 0
    assert hits > 100  # many rays do cross the tube
    # far from the torus (1000 R), the shifted, scaled quartic still resolves the tube
    far = ray_torus_roots(np.array([[1000.0, 0.0, 0.0]]), np.array([[-1.0, 0.0, 0.0]]), big, small)
    np.testing.assert_allclose(np.sort(far[0]), [1000 - 1.15, 1000 - 0.85, 1000 + 0.85, 1000 + 1.15], atol=1e-9)


@pytest.mark.parametrize("name, elbows", [("elbow", 1), ("pipe_rack_elbows", 3)])
def test_elbow_scenes_ground_truth_joins_pipes_smoothly(name, elbows):
    spec = scene_spec(name)
    assert spec.info["elbows"] == elbows
    sim = load_scene(name, sweep(0), rays=20_000)
    tori = [s for s in sim.surfaces if isinstance(s, Torus)]
    cyls = [s for s in sim.surfaces if isinstance(s, Cylinder)]
    assert len(tori) == elbows
    for t in tori:
        a0, a1 = t.span
        assert a1 - a0 == pytest.approx(math.pi / 2)
        for ang in (a0, a1):
            end = t.center + t.frame() @ (t.major_radius * np.array([math.cos(ang), math.sin(ang), 0.0]))
            tangent = t.frame() @ np.array([-math.sin(ang), math.cos(ang), 0.0])
            # a pipe of the same radius ends there, along the elbow's tangent
            joined = [c for c in cyls if abs(c.radius - t.minor_radius) < 1e-12 and abs(abs(c.axis @ tangent) - 1) < 1e-12
                      and min(np.linalg.norm(c.center + s * c.axis * c.height / 2 - end) for s in (-1, 1)) < 1e-9]
            assert len(joined) == 1
        # the torus's noise-free hits lie on it
        on = sim.labels == t.id
        assert on.sum() > 20
        assert np.max(np.abs(t.solid_signed_distance(sim.true_points[on]))) < 1e-9


def test_labelled_elbow_points_fit_the_ground_truth_torus():
    # Worst over seeds 0-2 at noise 1 and 2.5 mm (full-resolution scan): major 0.18 %,
    # minor 0.30 %, axis 0.17 deg; thresholds 2 %, 2 % and 2 deg (the target) keep
    # a factor >= 6.
    for seed, noise in ((0, 0.001), (1, 0.0025)):
        sim = load_scene("elbow", sweep(seed), noise_sigma=noise)
        truth = next(s for s in sim.surfaces if isinstance(s, Torus))
        fit = fit_segment(sim.points[sim.labels == truth.id], kind="torus")
        assert abs(fit.major_radius / truth.major_radius - 1) < 0.02
        assert abs(fit.minor_radius / truth.minor_radius - 1) < 0.02
        assert math.degrees(math.acos(min(1.0, abs(float(fit.axis @ truth.axis))))) < 2.0


def test_automatic_segmentation_finds_the_elbow_as_one_torus():
    # benchmarks/elbows.py over seeds 0-2 at 1 and 2.5 mm noise: worst major 0.23 %, minor
    # 0.31 %, axis 0.29 deg, always two cylinders; the 2 % / 2 deg keep a factor >= 6.
    from worldmodel.build import build_model_with_labels

    sim = load_scene("elbow", sweep(1))
    model, ids = build_model_with_labels(sim.scan, seed=1)
    truth = next(s for s in sim.surfaces if isinstance(s, Torus))
    tori = [p for p in model.primitives if isinstance(p, Torus)]
    assert len(tori) == 1
    t = tori[0]
    assert abs(t.major_radius / truth.major_radius - 1) < 0.02
    assert abs(t.minor_radius / truth.minor_radius - 1) < 0.02
    assert math.degrees(math.acos(min(1.0, abs(float(t.axis @ truth.axis))))) < 2.0
    # its points are the bend's (most of the truth's, few of anything else)
    on = sim.labels[ids == t.id]
    assert np.mean(on == truth.id) > 0.95 and np.sum(on == truth.id) > 0.9 * truth.inliers
    # each straight pipe is still one cylinder, ending at the bend
    cyls = [p for p in model.primitives if isinstance(p, Cylinder)]
    assert len(cyls) == 2
    for c in (s for s in sim.surfaces if isinstance(s, Cylinder)):
        assert sum(abs(abs(f.axis @ c.axis) - 1) < 1e-3 and abs(f.radius - c.radius) < 0.05 * c.radius for f in cyls) == 1


def test_find_elbows_leaves_a_segmentation_without_pipe_pairs_alone():
    from worldmodel.elbows import find_elbows
    from worldmodel.segment import DetectedShape, Segmentation

    pts = np.random.default_rng(sweep(22)).normal(size=(100, 3))
    seg = Segmentation(labels=np.zeros(100, np.int64), kinds={0: "cylinder"},
                       shapes={0: DetectedShape("cylinder", np.array([0, 0, 0, 0, 0, 1.0, 1.0]), 100, 0.1)},
                       epsilon=0.01, min_points=30)
    assert find_elbows(pts, seg) is seg


@pytest.mark.slow
def test_the_rack_finds_every_elbow_at_the_higher_noise_even_where_a_riser_looked_like_a_cone():
    # pipe_rack_elbows at 2.5 mm, seed 0: the detector takes the 6 cm riser for a steep cone
    # (half-angle 14 deg, holding some of the bend); a robust cylinder explains it as well, so
    # it bounds its elbow. benchmarks/elbows.py seeds 0-2 at 1 and 2.5 mm: 9 / 9 elbows,
    # worst bend radius 1.1 %, tube 0.5 %, axis 0.01 deg (regularised), 0 spurious;
    # bounds the 2 % / 2 deg.
    from worldmodel.build import build_model_with_labels

    sim = load_scene("pipe_rack_elbows", sweep(0), noise_sigma=0.0025)
    model, ids = build_model_with_labels(sim.scan, seed=0, cover=False)
    tori = [p for p in model.primitives if isinstance(p, Torus)]
    for truth in (s for s in sim.surfaces if isinstance(s, Torus)):
        t = min(tori, key=lambda f: np.linalg.norm(f.center - truth.center))
        assert np.linalg.norm(t.center - truth.center) < truth.minor_radius
        assert abs(t.major_radius / truth.major_radius - 1) < 0.02
        assert abs(t.minor_radius / truth.minor_radius - 1) < 0.02
        assert math.degrees(math.acos(min(1.0, abs(float(t.axis @ truth.axis))))) < 2.0
    assert len(tori) == 3
    assert not any(p.type == "cone" for p in model.primitives)
