"""The compiled RRT-Connect (plan(..., engine="compiled")): solves what OMPL's solves, its
paths pass dense re-checks at 1 mm (FCL on the same primitives, and the robot's own
self-collision), it reports unsolvable problems, and it is reproducible under the seed."""

from __future__ import annotations

import numpy as np
import pytest

import planning.rrtc as rrtc
from planning.collision import FastChecker, model_scene
from planning.collision.motion import motion_parameters
from planning.planner import plan, restart_ompl_stream
from planning.robots import PANDA_READY, make_robot
from planning.validate import check_path
from worldmodel.errors import InputError
from worldmodel.primitives import Box, Sphere


def _wall_with_gap():
    """A room 2 x 2 x 1 split by a wall at x = 1 with one gap near y = 1.7."""
    return [Box(id=0, center=[1.0, 0.7, 0.5], size=[0.1, 1.4, 1.0]),
            Box(id=1, center=[1.0, 1.95, 0.5], size=[0.1, 0.1, 1.0])]


def _sphere(r=0.1):
    return make_robot(f"sphere:{r}").with_bounds([0, 0, 0.2], [2, 2, 0.8])


def _dense_states(robot, states, step):
    out = [np.asarray(states[0], dtype=np.float64)]
    for a, b in zip(states[:-1], states[1:]):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        out.extend(a + t * (b - a) for t in motion_parameters(robot, a, b, step))
    return np.array(out)


def test_sphere_through_the_gap():
    prims = _wall_with_gap()
    robot, checker = _sphere(), FastChecker(prims)
    start, goal = [0.5, 0.5, 0.5], [1.5, 0.5, 0.5]
    assert not checker.motion_valid(robot, start, goal, 0.01)[0]
    for seed in range(3):
        r = plan(robot, checker, start, goal, time_limit=2.0, seed=seed, engine="compiled")
        assert r.exact and r.status == "Exact solution" and r.extra["engine"] == "compiled"
        assert r.states[0] == pytest.approx(start) and r.states[-1] == pytest.approx(goal)
        assert max(s[1] for s in r.states) > 1.4  # through the gap
        assert r.path_length == pytest.approx(float(np.sum(np.linalg.norm(np.diff(r.states, axis=0), axis=1))))
        check = check_path(robot, model_scene(prims), r.states, step=0.001)  # FCL, not the compiled checker
        assert check.valid and check.min_distance > 0
        assert r.validity_checks > 0 and r.motion_checks > 0


def test_reproducible_under_the_seed():
    robot, checker = _sphere(), FastChecker(_wall_with_gap())
    runs = []
    for _ in range(2):
        restart_ompl_stream(0, 3)
        runs.append(plan(robot, checker, [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], seed=0, engine="compiled").states)
    if restart_ompl_stream(0, 3):  # this process's OMPL stream was seeded with 0
        assert runs[0] == runs[1]
    restart_ompl_stream(0, 4)
    other = plan(robot, checker, [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], seed=0, engine="compiled").states
    assert other != runs[1]  # another run, another stream


def test_unsolvable_and_invalid_problems():
    closed = [Box(id=0, center=[1.0, 1.0, 0.5], size=[0.1, 2.2, 1.2])]
    r = plan(_sphere(), FastChecker(closed), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], time_limit=0.2, engine="compiled")
    assert not r.solved and not r.exact and r.states == [] and r.status == "Timeout"
    assert r.plan_seconds >= 0.2
    r = plan(_sphere(), FastChecker(_wall_with_gap()), [0.5, 0.5, 0.5], [1.0, 0.5, 0.5], engine="compiled")
    assert not r.solved and "goal" in r.status.lower()


def test_trees_grow_past_their_first_capacity(monkeypatch):
    monkeypatch.setattr(rrtc, "INITIAL_NODES", 2)
    robot, checker = _sphere(0.05), FastChecker(_wall_with_gap())
    r = plan(robot, checker, [0.3, 0.3, 0.5], [1.7, 0.3, 0.5], time_limit=2.0, seed=0, engine="compiled",
             simplify=False)
    assert r.exact and r.extra["nodes"] > 4
    assert check_path(robot, model_scene(_wall_with_gap()), r.states, step=0.001, distances=False).valid


def test_panda_around_a_ball():
    """The Panda from the ready pose to a goal behind a ball: no environment or self-collision
    at 1 mm steps."""
    robot = make_robot("panda")
    ball = [Sphere(id=0, center=[0.45, 0.0, 0.45], radius=0.12)]
    checker = FastChecker(ball)
    start = np.array(PANDA_READY)
    goal = start + np.array([1.4, 0.4, 0.0, 0.4, 0.0, -0.3, 0.0])
    r = plan(robot, checker, start, goal, time_limit=5.0, seed=0, engine="compiled")
    assert r.exact
    assert check_path(robot, model_scene(ball), r.states, step=0.001, distances=False).valid
    dense = _dense_states(robot, r.states, 0.001)
    assert not np.any(robot.in_self_collision_batch(dense))
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    assert np.all(dense >= lo - 1e-12) and np.all(dense <= hi + 1e-12)


def test_bad_engine_requests():
    robot, prims = _sphere(), _wall_with_gap()
    with pytest.raises(InputError, match="unknown engine"):
        plan(robot, FastChecker(prims), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], engine="gpu")
    with pytest.raises(InputError, match="no compiled planner"):
        plan(robot, model_scene(prims), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], engine="compiled")
    with pytest.raises(InputError, match="RRTConnect only"):
        plan(robot, FastChecker(prims), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], engine="compiled", planner="PRM")
    box = make_robot("box:0.2,0.1,0.1").with_bounds([0, 0, 0.2], [2, 2, 0.8])
    with pytest.raises(InputError, match="no compiled planner"):
        plan(box, FastChecker(prims), [0.5, 0.5, 0.5, 1, 0, 0, 0], [1.5, 0.5, 0.5, 1, 0, 0, 0], engine="compiled")
