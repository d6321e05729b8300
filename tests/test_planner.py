"""OMPL planning: known solvable and unsolvable problems, paths that stay safe on the ground
truth and on the raw scan, and the Panda in the corner scene on every representation."""

import math

import numpy as np
import pytest

from planning.collision import FastChecker, model_scene, octree_scene, raw_mesh_scene
from planning.planner import PLANNERS, default_resolution, plan
from planning.robots import PANDA_READY, make_robot
from planning.validate import check_path
from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.primitives import Box


def _wall_with_gap():
    """A room 2 x 2 x 1 split by a wall at x = 1 with one gap near y = 1.7."""
    return [
        Box(id=0, center=[1.0, 0.7, 0.5], size=[0.1, 1.4, 1.0]),   # y 0 .. 1.4
        Box(id=1, center=[1.0, 1.95, 0.5], size=[0.1, 0.1, 1.0]),  # y 1.9 .. 2.0; gap 1.4 .. 1.9
    ]


def _sphere(r=0.1):
    return make_robot(f"sphere:{r}").with_bounds([0, 0, 0.2], [2, 2, 0.8])


def test_planner_names():
    assert "RRTConnect" in PLANNERS and "RRTstar" in PLANNERS and "PRM" in PLANNERS
    assert all(hasattr(cls, "solve") for cls in PLANNERS.values())
    with pytest.raises(InputError, match="unknown planner"):
        plan(_sphere(), FastChecker(_wall_with_gap()), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], planner="Dijkstra")


@pytest.mark.parametrize("kind", ["fast", "fcl"])
def test_solvable_only_around_the_wall(kind):
    prims = _wall_with_gap()
    checker = FastChecker(prims) if kind == "fast" else model_scene(prims)
    robot = _sphere()
    start, goal = [0.5, 0.5, 0.5], [1.5, 0.5, 0.5]
    assert not checker.motion_valid(robot, start, goal, 0.01)[0]  # the straight line is blocked
    result = plan(robot, checker, start, goal, time_limit=2.0, seed=1)
    assert result.solved and result.exact and result.status == "Exact solution"
    assert result.states[0] == pytest.approx(start) and result.states[-1] == pytest.approx(goal)
    # it goes through the gap: some waypoint beyond the wall's end at y = 1.4
    assert max(s[1] for s in result.states) > 1.4
    assert result.validity_checks > 0 and result.path_length > 2.0
    check = check_path(robot, model_scene(prims), result.states, step=0.001)
    assert check.valid and check.min_distance > 0


def test_goal_inside_an_obstacle_is_unsolved():
    robot = _sphere()
    result = plan(robot, FastChecker(_wall_with_gap()), [0.5, 0.5, 0.5], [1.0, 0.5, 0.5], time_limit=0.5)
    assert not result.solved and not result.exact and result.states == []
    assert "goal" in result.status.lower()


def test_closed_wall_is_unsolved():
    wall = [Box(id=0, center=[1.0, 1.0, 0.5], size=[0.1, 2.2, 1.2])]
    result = plan(_sphere(), FastChecker(wall), [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], time_limit=0.3)
    assert not result.exact
    for s in result.states:  # an approximate path stays on the start side
        assert s[0] < 1.0


def test_bad_inputs():
    checker = FastChecker(_wall_with_gap())
    with pytest.raises(InputError, match="needs 3 values"):
        plan(_sphere(), checker, [0.5, 0.5], [1.5, 0.5, 0.5])
    with pytest.raises(InputError, match="outside the robot's bounds"):
        plan(_sphere(), checker, [0.5, 0.5, 5.0], [1.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="finite bounds"):
        plan(make_robot("sphere:0.1"), checker, [0.5, 0.5, 0.5], [1.5, 0.5, 0.5])
    with pytest.raises(InputError, match="time limit"):
        plan(_sphere(), checker, [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], time_limit=0)


def test_default_resolution_bounds_the_cut():
    robot = _sphere(0.1)
    d = default_resolution(robot, intrusion=1e-3)
    r = robot.characteristic_length
    assert r - math.sqrt(r * r - d * d / 4) == pytest.approx(1e-3)
    assert default_resolution(robot, clearance=0.002) == pytest.approx(0.002)


def test_rigid_box_in_se3():
    robot = make_robot("box:0.2,0.1,0.1").with_bounds([0, 0, 0.2], [2, 2, 0.8])
    result = plan(robot, FastChecker(_wall_with_gap()), [0.5, 0.5, 0.5, 1, 0, 0, 0], [1.5, 0.5, 0.5, 0, 0, 0, 1],
                  time_limit=3.0, seed=2)
    assert result.exact and len(result.states[0]) == 7
    assert check_path(robot, model_scene(_wall_with_gap()), result.states, step=0.002, distances=False).valid


@pytest.fixture(scope="module")
def corner():
    from fixtures.scenes import load_scene
    from worldmodel.mesh import triangulate_scan

    sim = load_scene("corner", seed=0)
    v, f = triangulate_scan(sim.scan)
    # The scene's ground-truth surfaces (a box as its 6 faces, the drum as its side and
    # caps) with the rms of the scan points on them: the world model a perfect segmenter
    # would fit, different in kind from the solid objects it is checked against.
    model = WorldModel(primitives=list(sim.surfaces))
    return sim, model, raw_mesh_scene(v, f)


def test_model_paths_are_safe_on_ground_truth_and_raw_scan(corner):
    sim, model, raw = corner
    truth = model_scene(sim.objects)
    robot = make_robot("sphere:0.15").with_bounds([0.1, 0.1, 0.1], [3.9, 3.9, 1.5])
    checker = FastChecker(model, margin=3.0)
    problems = [([0.5, 2.8, 0.3], [2.8, 0.4, 0.3]), ([0.4, 0.4, 0.3], [3.0, 3.0, 0.4]), ([1.3, 3.5, 0.2], [3.5, 1.3, 0.2])]
    for i, (start, goal) in enumerate(problems):
        result = plan(robot, checker, start, goal, time_limit=1.0, seed=i)
        assert result.exact, (start, goal, result.status)
        on_truth = check_path(robot, truth, result.states, step=0.001, distances=False)
        on_raw = check_path(robot, raw, result.states, step=0.001, distances=False)
        assert on_truth.valid, on_truth
        assert on_raw.valid, on_raw
        assert on_raw.checked > 1000


@pytest.mark.slow
def test_panda_in_the_corner_on_every_representation(corner):
    sim, model, raw = corner
    robot = make_robot("panda", base=sim.info["robot_base"])
    start = np.array(PANDA_READY)
    goal = start + np.array([1.2, 0.3, 0.0, 0.3, 0.0, -0.2, 0.0])
    reps = {"model": FastChecker(model), "model_fcl": model_scene(model), "raw_mesh": raw,
            "octree": octree_scene(sim.scan.points, 0.02)}
    for name, checker in reps.items():
        result = plan(robot, checker, start, goal, time_limit=5.0, seed=3)
        assert result.exact, (name, result.status)
        assert result.states[-1] == pytest.approx(goal.tolist())
