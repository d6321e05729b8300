"""The demo's problem picker: free ends, a blocked straight line (checked by FCL)."""

import numpy as np
from seeding import sweep

from planning.collision import FastChecker, model_scene
from planning.demo import pick_problem
from planning.robots import make_robot
from worldmodel.primitives import Box


def test_pick_problem_gives_free_ends_and_a_blocked_line():
    wall = [Box(id=0, center=[0.5, 0.5, 0.5], size=[0.1, 0.8, 1.0])]
    robot = make_robot("sphere:0.05").with_bounds([0, 0, 0], [1, 1, 1])
    start, goal = pick_problem(robot, FastChecker(wall), np.random.default_rng(sweep(0)))
    fcl = model_scene(wall)
    assert not fcl.collide(robot, start) and not fcl.collide(robot, goal)
    assert fcl.collide_batch(robot, np.linspace(start, goal, 200)).any()
