"""The fused validity kernels answer exactly as the unfused chain of robot methods and
queries they replace, for every robot type, on thousands of random configurations and
motions that include bounds violations, self-collisions, contacts and free states."""

import numpy as np
import pytest

from planning.collision import (
    FastChecker,
    bisection_order,
    model_scene,
    motion_parameters,
)
from planning.collision.fast import pack_pieces
from planning.kernels import capsules_min, spheres_min
from planning.planner import state_reader, state_space, write_state
from planning.robots import SphereRobot, make_robot
from worldmodel.primitives import (
    Box,
    Cone,
    Convex,
    Cylinder,
    Ellipsoid,
    Plane,
    Sphere,
    orthonormal_frame,
)

# Sampling reaches this far beyond a robot's bounds, so that some states violate them.
OUTSIDE = 0.25


def _model():
    return [
        Plane(id=0, normal=[0, 0, 1.0], offset=0.0, polygon=[[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]),
        Box(id=1, center=[0.5, 0.2, 0.3], rotation=orthonormal_frame(np.array([1.0, 1.0, 0.3])), size=[0.3, 0.4, 0.5]),
        Cylinder(id=2, center=[-0.5, 0.5, 0.4], axis=[0.2, 0.1, 1], radius=0.15, height=0.6),
        Sphere(id=3, center=[0, -0.6, 0.5], radius=0.2),
        Ellipsoid(id=4, center=[-0.6, -0.5, 0.5], rotation=orthonormal_frame(np.array([1.0, 0, 1])),
                  radii=[0.3, 0.15, 0.1]),
        Cone(id=5, apex=[0.6, -0.6, 1.0], axis=[0, 0, -1], half_angle=0.4, range=[0.1, 0.8]),
        Convex(id=6, vertices=[[0.3, 0.6, 0.5], [0.6, 0.6, 0.5], [0.3, 0.9, 0.5], [0.4, 0.7, 0.9]],
               faces=[[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]),
    ]


@pytest.fixture(scope="module")
def checkers():
    prims = _model()
    return {"fast": FastChecker(prims), "capsules": FastChecker(prims, cover="capsules"), "fcl": model_scene(prims)}


def _robot(spec):
    robot = make_robot(spec)
    if spec == "panda":
        return robot
    return robot.with_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])


def _samples(robot, rng, n):
    """Configurations uniform in the bounds grown by OUTSIDE (random unit quaternions)."""
    lo, hi = np.asarray(robot.lower) - OUTSIDE, np.asarray(robot.upper) + OUTSIDE
    p = rng.uniform(lo, hi, size=(n, len(lo)))
    if robot.space != "se3":
        return p
    quat = rng.normal(size=(n, 4))
    return np.hstack([p, quat / np.linalg.norm(quat, axis=1, keepdims=True)])


def _in_bounds(robot, qs):
    p = qs[:, :len(robot.lower)]
    return np.all((p >= robot.lower) & (p <= robot.upper), axis=1)


@pytest.mark.parametrize("spec, n", [("sphere:0.1", 4000), ("box:0.3,0.2,0.1", 3000), ("panda", 3000)])
def test_fast_state_validity_is_exactly_the_unfused_answer(checkers, rng, spec, n):
    robot = _robot(spec)
    qs = _samples(robot, rng, n)
    inside = _in_bounds(robot, qs)
    for clearance in (0.0, 0.05):
        fused = checkers["fast"].validity_checker(robot, clearance)
        unfused = checkers["fast"]._validity_unfused(robot, clearance)
        a = np.array([fused(q) for q in qs])
        b = np.array([unfused(q) for q in qs])
        np.testing.assert_array_equal(a, b)
        # the sample holds every case: out of bounds, in contact, free
        assert (~inside).sum() > 0.05 * n and (inside & ~a).sum() > 0.05 * n and a.sum() > 0.05 * n
    if spec == "panda":
        selfhit = robot.in_self_collision_batch(qs) & inside
        assert selfhit.sum() > 0.02 * n and not np.any(a[selfhit])


@pytest.mark.parametrize("spec", ["sphere:0.1", "box:0.3,0.2,0.1", "panda"])
def test_fast_motion_validity_is_exactly_the_unfused_answer(checkers, rng, spec):
    robot = _robot(spec)
    fast = checkers["fast"]
    valid = fast.validity_checker(robot)
    starts = [q for q in _samples(robot, rng, 400) if valid(q)][:60]
    goals = _samples(robot, rng, len(starts))
    fused = [fast.motion_valid(robot, a, b, 0.02) for a, b in zip(starts, goals)]
    unfused = [fast._motion_valid_unfused(robot, a, b, 0.02) for a, b in zip(starts, goals)]
    assert fused == unfused
    oks = [ok for ok, _ in fused]
    assert 0 < sum(oks) < len(oks)
    # a motion ending out of bounds is rejected after one state
    assert any(not ok and n == 1 for ok, n in fused)
    assert fast.motion_valid(robot, starts[0], starts[0], 0.02) == (True, 1)


def test_capsule_cover_fused_is_exactly_unfused(checkers, rng):
    robot = _robot("panda")
    caps = checkers["capsules"]
    qs = _samples(robot, rng, 1000)
    fused, unfused = caps.validity_checker(robot), caps._validity_unfused(robot)
    a = np.array([fused(q) for q in qs])
    np.testing.assert_array_equal(a, [unfused(q) for q in qs])
    assert 0 < a.sum() < len(a)
    pairs = list(zip(qs[a][:20], qs[~a][:20]))
    assert ([caps.motion_valid(robot, p, q, 0.02) for p, q in pairs]
            == [caps._motion_valid_unfused(robot, p, q, 0.02) for p, q in pairs])


@pytest.mark.parametrize("spec, n", [("sphere:0.1", 1500), ("box:0.3,0.2,0.1", 1000), ("panda", 600)])
def test_fcl_fused_robot_half_is_exactly_the_unfused_answer(checkers, rng, spec, n):
    robot = _robot(spec)
    scene = checkers["fcl"]
    qs = _samples(robot, rng, n)
    a = np.array([scene.validity_checker(robot)(q) for q in qs])
    b = np.array([scene._validity_unfused(robot)(q) for q in qs])
    np.testing.assert_array_equal(a, b)
    assert 0 < a.sum() < len(a)
    starts = qs[a][:25]
    goals = _samples(robot, rng, len(starts))
    assert ([scene.motion_valid(robot, p, q, 0.05) for p, q in zip(starts, goals)]
            == [scene._motion_valid_unfused(robot, p, q, 0.05) for p, q in zip(starts, goals)])


def test_clearance_through_fcl_distance(checkers):
    robot = _robot("sphere:0.1")
    scene = checkers["fcl"]
    # 0.1 m ball, sphere primitive of radius 0.2 at (0, -0.6, 0.5): surfaces 0.1 m apart at z = 0.9
    q = np.array([0.0, -0.6, 0.9])
    assert scene.validity_checker(robot, 0.05)(q) and not scene.validity_checker(robot, 0.15)(q)
    assert scene._validity_unfused(robot, 0.05)(q) and not scene._validity_unfused(robot, 0.15)(q)


def test_inputs_are_converted_or_rejected(checkers):
    robot = _robot("sphere:0.1")
    for name in ("fast", "fcl"):
        valid = checkers[name].validity_checker(robot)
        assert valid([0.0, 0.0, 1.1]) is True and valid((0, -0.6, 0.5)) is False
        assert valid(np.array([0, 0, 1.1], dtype=np.float32)) is True
        with pytest.raises(ValueError, match="needs 3 values"):
            valid([0.0, 0.0])
        with pytest.raises(ValueError, match="needs 3 values"):
            checkers[name].motion_valid(robot, [0, 0, 1.1], [0, 0, 1.1, 0], 0.01)
    with pytest.raises(ValueError, match="resolution"):
        checkers["fast"].motion_valid(robot, [0, 0, 1.1], [0, 0.1, 1.1], 0.0)


class _ShiftedBall(SphereRobot):
    """A robot type the fused kernels do not know: its ball sits 0.5 m above q."""

    def link_transforms_batch(self, qs):
        out = super().link_transforms_batch(qs)
        out[:, 0, 2, 3] += 0.5
        return out


def test_unknown_robot_types_use_the_robots_methods(checkers):
    robot = _ShiftedBall(0.1).with_bounds([-1, -1, -1], [1, 1, 1])
    q = np.array([0.0, -0.6, 0.0])  # the ball at z = 0.5, inside the sphere primitive
    for name in ("fast", "fcl"):
        assert checkers[name].validity_checker(robot)(q) is False
        assert checkers[name].validity_checker(robot)([0.0, -0.6, 0.6]) is True
        assert checkers[name].motion_valid(robot, [0.0, -0.6, 0.6], q, 0.01)[0] is False


def _bisection_reference(n):
    # OMPL's discrete motion validator's order, level by level
    order, seen, intervals = [n - 1], {n - 1}, [(0, n - 1)]
    while intervals:
        nxt = []
        for a, b in intervals:
            if b - a >= 2:
                mid = (a + b) // 2
                if mid not in seen:
                    order.append(mid)
                    seen.add(mid)
                nxt += [(a, mid), (mid, b)]
        intervals = nxt
    return order + [i for i in range(n) if i not in seen]


def test_compiled_bisection_order():
    assert len(bisection_order(0)) == 0
    for n in range(1, 300):
        assert bisection_order(n).tolist() == _bisection_reference(n)


@pytest.mark.parametrize("spec", ["sphere:0.1", "box:0.3,0.2,0.1", "panda"])
def test_planner_reads_ompl_states_in_the_robots_layout(spec, rng):
    robot = _robot(spec)
    space = state_space(robot)
    read = state_reader(robot, space)
    state = space.allocState()
    for q in robot.random_configurations(rng, 5):
        write_state(robot, state, q)
        np.testing.assert_array_equal(read(state), q)


@pytest.mark.parametrize("name, spec, n", [("fast", "sphere:0.1", 4000), ("fast", "panda", 2000),
                                           ("capsules", "panda", 1500)])
def test_packed_model_queries_are_exactly_the_ten_array_kernels(checkers, rng, name, spec, n):
    # the queries take the model as two packed buffers; the reference is the kernel the
    # fused check calls, on the ten arrays of a fresh pack_pieces of the same pieces
    checker, robot = checkers[name], _robot(spec)
    geometry = pack_pieces(checker.pieces)
    qs = _samples(robot, rng, n)
    prep = checker.prepare(robot, qs)

    def reference(cover, i, cap, stop):
        if name == "fast":
            return spheres_min(cover[0][i], cover[1][i], *geometry, cap, stop)
        return capsules_min(cover[0][i], cover[1][i], cover[2][i], *geometry, cap, stop)

    d = np.array([reference(prep, i, np.inf, -np.inf) for i in range(n)])
    hit = np.array([reference(prep, i, 0.0, 0.0) < 0.0 for i in range(n)])
    np.testing.assert_array_equal(checker.min_distance_batch(robot, qs), d)
    np.testing.assert_array_equal([checker.collide_prepared(robot, prep, i) for i in range(n)], hit)
    np.testing.assert_array_equal(checker.collide_batch(robot, qs), hit)
    assert 0.05 * n < hit.sum() < 0.95 * n
    # single queries pose the robot through robot.spheres / robot.capsules
    some = qs[:300]
    single = [reference(checker._cover(robot, q), 0, np.inf, -np.inf) for q in some]
    np.testing.assert_array_equal([checker.min_distance(robot, q) for q in some], single)
    np.testing.assert_array_equal([checker.collide(robot, q) for q in some], np.array(single) < 0.0)


def _box_first_hit(states, order, center, half, radius):
    """Brute force: (valid, checked) of a ball moving through an axis-aligned box."""
    q = np.abs(states - center) - half
    sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    hit = sdf[order] < radius
    if hit.any():
        return False, int(np.argmax(hit)) + 1
    return True, len(states)


def test_motion_checks_count_the_states_evaluated_as_fcl_does(rng):
    center, half, radius = np.array([0.1, -0.1, 0.5]), np.array([0.2, 0.3, 0.25]), 0.05
    box = Box(id=0, center=center, rotation=np.eye(3), size=2 * half)
    fast, scene = FastChecker([box]), model_scene([box])
    robot = make_robot(f"sphere:{radius}").with_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0])
    qs = rng.uniform(robot.lower, robot.upper, size=(600, 3))
    res, seen = 0.02, []
    for a, b in zip(qs[:300], qs[300:]):
        states = robot.interpolate(a, b, motion_parameters(robot, a, b, res))
        gap = np.linalg.norm(np.maximum(np.abs(np.vstack([a, states]) - center) - half, 0), axis=1) - radius
        if np.any(np.abs(gap) < 1e-6) or gap[0] <= 0:  # q1 must be valid; no grazing states
            continue
        truth = _box_first_hit(states, bisection_order(len(states)), center, half, radius)
        assert fast.motion_valid(robot, a, b, res) == truth
        assert fast._motion_valid_unfused(robot, a, b, res) == truth
        assert scene.motion_valid(robot, a, b, res) == truth
        seen.append((truth, len(states)))
    assert len(seen) > 200 and any(ok for (ok, _), _ in seen)
    # motions that collide midway: more than the end and the midpoint checked, fewer than all
    assert sum(1 for (ok, k), m in seen if not ok and 2 < k < m) > 15
