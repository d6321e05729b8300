"""Certified margins: the tolerance bound holds on held-back points of the same surface; the
build writes them; every consumer inflates by them by default and the overrides work."""

import numpy as np
import pytest
from scipy.stats import binom

from worldmodel.errors import InputError
from worldmodel.fit import fit_segment_with_inliers
from worldmodel.fit.margins import CONFIDENCE, SHARE, certified_margin, tolerance_rank
from worldmodel.pieces import model_pieces
from worldmodel.primitives import Box, Sphere


def _surface(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points of a plane patch or a half cylinder (r 0.2 m) with a heavy noise tail: 5 % of
    the points are 3x noisier, so a few rms do not bound the residuals."""
    if kind == "plane":
        uv = rng.uniform(-1, 1, (n, 2))
        pts, nrm = np.column_stack([uv, np.zeros(n)]), np.tile([0.0, 0.0, 1.0], (n, 1))
    else:
        t, z = rng.uniform(0, np.pi, n), rng.uniform(-0.5, 0.5, n)
        nrm = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
        pts = 0.2 * nrm + np.column_stack([np.zeros(n), np.zeros(n), z])
    noise = 0.001 * rng.standard_normal(n) * np.where(rng.random(n) < 0.05, 3.0, 1.0)
    return pts + nrm * noise[:, None]


@pytest.mark.parametrize("kind", ["plane", "cylinder"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_margin_bounds_held_back_points_of_the_same_surface(kind, seed):
    rng = np.random.default_rng(seed)
    pts = _surface(kind, 40_000, rng)
    fit_half, held = pts[:20_000], pts[20_000:]
    prim, _ = fit_segment_with_inliers(fit_half, kind=kind, seed=seed, robust_fit=False)
    m = certified_margin(prim.distance(fit_half))
    d = prim.distance(held)
    # the stated share (99.9 %) holds on points the margin never saw; worst over 30 seeds
    # (both kinds): 0.99885, so 0.998 leaves 0.00085 (17 of 20 000 points)
    assert np.mean(d <= m) >= 0.998
    # and the rms rule it replaces does not: 3 x rms covered at most 0.98935 over 30 seeds
    assert np.mean(d <= 3 * prim.rms) < 0.990


def test_tolerance_rank_is_the_smallest_certifying_order_statistic():
    for n in (50, 3000, 10_000, 123_457):
        r = tolerance_rank(n)
        if r <= n:
            assert binom.cdf(r - 1, n, SHARE) >= CONFIDENCE > binom.cdf(r - 2, n, SHARE)
        else:  # too few samples: no order statistic certifies 99.9 %
            assert binom.cdf(n - 1, n, SHARE) < CONFIDENCE
    assert tolerance_rank(2994) == 2995 and tolerance_rank(2995) == 2995  # 0.999^2995 < 0.05


def test_small_samples_take_the_largest_distance():
    d = np.array([0.001, -0.004, 0.002])
    assert certified_margin(d) == 0.004
    assert certified_margin(np.zeros(0)) == 0.0
    with pytest.raises(ValueError, match="share"):
        certified_margin(d, share=1.0)


def test_build_writes_margins_that_bound_the_inliers():
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model_with_labels

    sim = load_scene("corner", seed=0)
    model, ids = build_model_with_labels(sim.scan, labels=sim.labels)
    fits = [p for p in model.primitives if p.source == "fit"]
    assert fits
    boxes = model.stats.get("boxes", {})
    for p in fits:
        # a box from faces: the points of its faces
        mine = np.isin(ids, boxes[str(p.id)]) if str(p.id) in boxes else ids == p.id
        d = p.distance(sim.scan.points[mine])
        assert p.margin is not None and p.margin > p.rms
        # at least 99.9 % of its own inliers within the margin (exact below 2995 inliers)
        assert np.mean(d <= p.margin) >= (SHARE if len(d) >= 2995 else 1.0)


def test_pieces_default_to_the_primitives_own_margins():
    box = Box(id=0, rms=0.002, margin=0.01, center=[0, 0, 0], size=[1, 1, 1])
    res = Sphere(id=1, rms=0.0, margin=0.005, source="residual", center=[3, 0, 0], radius=0.1)
    old = Sphere(id=2, rms=0.001, center=[5, 0, 0], radius=0.1)  # a model written before margins
    assert [p.margin for p in model_pieces([box, res, old])] == [0.01, 0.005, 0.0]
    # k x rms overrides the fits; residual obstacles keep theirs (they have no fitted surface)
    assert [p.margin for p in model_pieces([box, res, old], margin=3)] == pytest.approx([0.006, 0.005, 0.003])
    assert [p.margin for p in model_pieces([box, res, old], margin_metres=0.02)] == [0.02, 0.02, 0.02]
    assert [p.primitive_id for p in model_pieces([box, res, old], margin=0, residual=False)] == [0, 2]
    with pytest.raises(InputError, match="either"):
        model_pieces([box], margin=1, margin_metres=0.1)


def test_checker_and_fcl_inflate_by_the_certified_margin():
    from planning.collision import FastChecker, model_scene
    from planning.robots import make_robot

    box = Box(id=0, rms=0.001, margin=0.03, center=[0, 0, 0], size=[1, 1, 1])
    robot = make_robot("sphere:0.01")
    inside_margin, beyond = [0.535, 0, 0], [0.545, 0, 0]  # sphere surface 2.5 / 3.5 cm from the face
    for checker in (FastChecker([box]), model_scene([box])):
        assert checker.collide(robot, inside_margin) and not checker.collide(robot, beyond)
    for checker in (FastChecker([box], margin=0), model_scene([box], margin=0)):
        assert not checker.collide(robot, inside_margin)
