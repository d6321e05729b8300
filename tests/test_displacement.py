"""The arm's displacement bound (ArmRobot.max_displacement) against dense sampling.

The motion checks put n = ceil(bound / resolution) equal steps of the interpolation
parameter on a motion and promise that no robot point moves more than ``resolution``
between two checked states; that holds when the bound is at least every point's top speed
(per unit of the parameter) along the motion. These tests measure that speed (and the
points' path lengths) on points of every cover ball (centres and surface points), by finite
differences at 4 000 steps per motion, and hold the bound to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from seeding import sweep

from planning.collision.motion import motion_parameters
from planning.robots import ArmRobot, make_robot
from planning.robots.specs import PANDA_URDF

STEPS = 4000


def _ball_points(robot, rng: np.random.Generator, per_ball: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Points fixed in the links: each cover ball's centre and ``per_ball`` points on its
    surface; (links (P,), local (P, 3))."""
    links, local = [], []
    for li, c, r in zip(robot.sphere_links, robot.sphere_centres_local, robot.sphere_radii):
        d = rng.normal(size=(per_ball, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        links.extend([li] * (per_ball + 1))
        local.append(np.vstack([c, c + r * d]))
    return np.array(links), np.vstack(local)


def _point_motion(robot, q1, q2, links, local, steps: int = STEPS) -> tuple[float, float, np.ndarray]:
    """Top speed (per unit of t) and longest path of the points along q1 -> q2, and each
    point's path per equal step of t (steps, P), all from ``steps`` chords."""
    t = np.linspace(0.0, 1.0, steps + 1)
    tf = robot.link_transforms_batch(q1 + t[:, None] * (q2 - q1))[:, links]
    p = np.einsum("tpij,pj->tpi", tf[..., :3, :3], local) + tf[..., :3, 3]
    chord = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    return float(chord.max() * steps), float(chord.sum(axis=0).max()), chord


def _random_motions(robot, rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Motions as a planner makes them: uniform starts, random directions, lengths up to
    RRT-Connect's range (a fifth of the space's diagonal), some from the joint limits."""
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    reach = 0.2 * float(np.linalg.norm(hi - lo))
    out = []
    for k in range(n):
        a = rng.uniform(lo, hi)
        if k % 4 == 3:
            a = np.where(rng.random(len(a)) < 0.5, lo, hi)  # a corner of the joint box
        d = rng.normal(size=len(a))
        d *= reach * rng.uniform(0.01, 1.0) / np.linalg.norm(d)
        b = np.clip(a + d, lo, hi)
        if np.linalg.norm(b - a) < 1e-3 * reach:  # clipped to nothing at a joint limit
            b = np.clip(a - d, lo, hi)
        out.append((a, b))
    return out


@pytest.fixture(scope="module")
def panda():
    return make_robot("panda")


def test_bound_holds_and_is_tight_on_random_panda_motions(panda):
    rng = np.random.default_rng(sweep(17))
    links, local = _ball_points(panda, rng, per_ball=4)
    speed_ratio, length_ratio = [], []
    for q1, q2 in _random_motions(panda, rng, 16):
        bound = panda.max_displacement(q1, q2)
        top, longest, _ = _point_motion(panda, q1, q2, links, local)
        # the chords underestimate arcs by a relative ~1e-8 at this step; the bound must hold
        assert top <= bound * (1 + 1e-9)
        assert longest <= bound * (1 + 1e-9)
        speed_ratio.append(bound / top)
        length_ratio.append(bound / longest)
    # Tightness (what the issue is about: fewer dense states). Seeds swept 0-10: the median
    # bound over the top speed was at most 1.20, the worst single motion 1.47 and the median
    # over the longest path 1.29; the old lever bound alone is about 3x. The thresholds 1.35,
    # 1.8 and 1.6 leave margins of 12 %, 22 % and 24 %.
    assert np.median(speed_ratio) < 1.35
    assert max(speed_ratio) < 1.8
    assert np.median(length_ratio) < 1.6


def test_equal_steps_move_no_point_more_than_the_resolution(panda):
    """motion_parameters' equal steps: every point's path between two consecutive checked
    states (measured at 4 000 chords) stays within the resolution."""
    rng = np.random.default_rng(sweep(18))
    links, local = _ball_points(panda, rng, per_ball=3)
    for resolution in (0.0077, 0.03):
        for q1, q2 in _random_motions(panda, rng, 8):
            ts = motion_parameters(panda, q1, q2, resolution)
            n = len(ts)
            steps = n * max(1, STEPS // n)
            _, _, chord = _point_motion(panda, q1, q2, links, local, steps)
            per_state = chord.reshape(n, steps // n, -1).sum(axis=1)
            assert per_state.max() <= resolution * (1 + 1e-9)


def test_prismatic_and_mimic_joints():
    """The Panda with its fingers free: a prismatic joint and its mimic follower in the chain
    (the bound's prismatic terms)."""
    arm = ArmRobot(PANDA_URDF, samples=200)
    assert arm.dof == 8
    rng = np.random.default_rng(sweep(19))
    links, local = _ball_points(arm, rng, per_ball=3)
    for q1, q2 in _random_motions(arm, rng, 8):
        bound = arm.max_displacement(q1, q2)
        top, _, _ = _point_motion(arm, q1, q2, links, local)
        assert top <= bound * (1 + 1e-9)
    # fingers alone: the finger balls move at the joint rate (the mimic finger as fast)
    q1 = np.r_[np.zeros(7), 0.0]
    q2 = np.r_[np.zeros(7), 0.04]
    top, _, _ = _point_motion(arm, q1, q2, links, local)
    assert top == pytest.approx(0.04, rel=1e-6)
    assert 0.04 * (1 - 1e-9) <= arm.max_displacement(q1, q2) <= 0.04 * 1.05


def test_short_and_zero_motions(panda):
    q = np.asarray(panda.ready_configuration)
    assert panda.max_displacement(q, q) == 0.0
    rng = np.random.default_rng(sweep(20))
    links, local = _ball_points(panda, rng, per_ball=2)
    for _ in range(4):
        d = rng.normal(size=7) * 1e-3
        top, _, _ = _point_motion(panda, q, q + d, links, local, 200)
        bound = panda.max_displacement(q, q + d)
        assert top <= bound * (1 + 1e-9)
        # short motions: the bound is the balls' top speed at the ends plus a second-order
        # term; the measured top sees two surface points per ball, not the fastest one, so
        # it falls short by up to the radius term (worst 1.24x, seeds 0-10; threshold 1.4)
        assert bound < top * 1.4 + 1e-12
    assert math.isfinite(panda.max_displacement(np.asarray(panda.lower), np.asarray(panda.upper)))
