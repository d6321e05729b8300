"""Dense path re-checking, interpolation, the path JSON and the ``worldmodel plan`` command."""

import json
import math

import numpy as np
import pytest

from planning.collision import (
    FastChecker,
    bisection_order,
    model_scene,
    motion_parameters,
)
from planning.pathio import read_path
from planning.robots import make_robot
from planning.validate import check_path, dense_states
from worldmodel.cli import main
from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.primitives import Box, Sphere


def test_dense_states_bound_the_robot_motion():
    robot = make_robot("panda")
    a = np.zeros(7)
    b = np.array([0.5, -0.3, 0.2, -1.0, 0.1, 1.0, 0.4])
    ts = motion_parameters(robot, a, b, 0.002)
    states = robot.interpolate(a, b, ts)
    assert np.allclose(states[-1], b)
    steps = [robot.max_displacement(p, q) for p, q in zip(states[:-1], states[1:])]
    assert max(steps) <= 0.002 + 1e-12
    # the real motion of the hand between two states stays within the bound
    hand = robot.link_transforms_batch(states)[:, -3, :3, 3]
    assert np.max(np.linalg.norm(np.diff(hand, axis=0), axis=1)) <= 0.002


def test_se3_interpolation_is_slerp():
    robot = make_robot("box:0.2,0.1,0.1")
    q1 = [0, 0, 0, 1, 0, 0, 0]
    q2 = [1, 0, 0, math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]  # 90 deg about z
    mid = robot.interpolate(q1, q2, np.array([0.5]))[0]
    assert mid[:3] == pytest.approx([0.5, 0, 0])
    assert mid[3:] == pytest.approx([math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)])
    assert mid == pytest.approx(robot.interpolate(np.array(q1, float), np.array(q2, float), 0.5))


def test_dense_check_finds_a_clip_that_sparse_checks_miss():
    # the ball sweeps past the box's vertical edge at x = y = 0.5, cutting it by 0.5 mm;
    # both waypoints are free
    box = [Box(center=[0, 0, 0], size=[1.0, 1.0, 1.0])]
    robot = make_robot("sphere:0.05")
    edge = np.array([0.5, 0.5, 0.0])
    closest = edge + (0.05 - 0.0005) * np.array([1, 1, 0]) / math.sqrt(2)
    along = np.array([1, -1, 0]) / math.sqrt(2)
    path = [(closest - 0.3 * along).tolist(), (closest + 0.3 * along).tolist(), [1.0, -1.0, 0.0]]
    sparse = check_path(robot, model_scene(box), path, step=0.7)
    assert sparse.valid and sparse.checked == 4  # the waypoints, and one midpoint of the last segment
    for checker in (model_scene(box), FastChecker(box)):
        dense = check_path(robot, checker, path, step=0.001)
        assert not dense.valid and dense.first_invalid == 0 and dense.min_distance == 0.0
        assert np.linalg.norm(np.array(dense.first_invalid_state) - closest) < 0.01
    ok = check_path(robot, FastChecker(box), [[-0.6, 0.7, 0], [0.6, 0.7, 0]], step=0.001)
    assert ok.valid and ok.checked == 1201 and ok.min_distance == pytest.approx(0.15)
    with pytest.raises(ValueError, match="has 2 values"):
        check_path(robot, FastChecker(box), [[0, 0]])


def test_dense_states_segments():
    robot = make_robot("sphere:0.1")
    states, seg = dense_states(robot, [[0, 0, 0], [0.01, 0, 0], [0.01, 0.02, 0]], 0.005)
    assert len(states) == 1 + 2 + 4 and seg.tolist() == [0, 0, 0, 1, 1, 1, 1]
    assert bisection_order(1).tolist() == [0]


@pytest.fixture
def model_file(tmp_path):
    prims = [Sphere(id=0, center=[1.0, 1.0, 0.5], radius=0.3, rms=0.002),
             Box(id=1, center=[1.0, 1.0, -0.05], size=[2.0, 2.0, 0.1], rms=0.001)]
    path = tmp_path / "model.json"
    WorldModel(primitives=prims).save(path)
    return path


def test_plan_command_writes_the_path(model_file, tmp_path, capsys):
    out = tmp_path / "path.json"
    code = main(["plan", str(model_file), "--robot", "sphere:0.1", "--start", "0.3,0.3,0.5",
                 "--goal", "1.7,1.7,0.5", "-o", str(out), "--time", "1", "--margin", "2", "--seed", "4"])
    assert code == 0
    d = read_path(out)
    assert d["format"] == "worldmodel-path" and d["version"] == 1 and d["solved"] and d["exact"]
    assert d["robot"] == "sphere:0.1" and d["planner"] == "RRTConnect" and d["validity_checks"] > 0
    assert d["states"][0] == pytest.approx([0.3, 0.3, 0.5]) and d["margin"] == 2.0
    assert d["valid_against_raw"] is None
    text = capsys.readouterr().out
    assert "solved: exact" in text and "validity checks" in text and "raw-scan validation: not run" in text
    robot = make_robot("sphere:0.1")
    prims = WorldModel.load(model_file).primitives
    assert check_path(robot, model_scene(prims), d["states"], step=0.001).valid


def test_plan_command_records_the_base_pose(model_file, tmp_path):
    # Planned in the base frame: the sphere's scene position is base + q. Shifting the base
    # by +0.5 m in x and the configurations by -0.5 m gives the same scene-frame problem.
    out = tmp_path / "path.json"
    code = main(["plan", str(model_file), "--robot", "sphere:0.1", "--start=-0.2,0.3,0.5",
                 "--goal", "1.2,1.7,0.5", "--base", "0.5,0,0", "-o", str(out), "--time", "1", "--seed", "4"])
    assert code == 0
    d = read_path(out)
    assert d["base"] == [0.5, 0.0, 0.0] and d["solved"]
    robot = make_robot("sphere:0.1", base=d["base"])
    prims = WorldModel.load(model_file).primitives
    assert check_path(robot, model_scene(prims), d["states"], step=0.001).valid
    centres, _ = robot.spheres(np.asarray(d["states"][0]))
    np.testing.assert_allclose(centres[0], [0.3, 0.3, 0.5])


def test_plan_command_errors(model_file, tmp_path, capsys):
    out = tmp_path / "path.json"
    base = ["plan", str(model_file), "--robot", "sphere:0.1", "-o", str(out)]
    assert main(base + ["--start", "0.3,0.3", "--goal", "1.7,1.7,0.5"]) == 2
    assert "needs 3 values" in capsys.readouterr().err
    assert main(base + ["--start", "0.3,0.3,0.5", "--goal", "1.7,1.7,0.5", "--against", "raw"]) == 2
    assert "needs --scan" in capsys.readouterr().err
    assert main(base + ["--start", "0.3,0.3,0.5", "--goal", "1.7,1.7,0.5", "--planner", "nope"]) == 2
    assert "unknown planner" in capsys.readouterr().err
    assert not out.exists()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "worldmodel-path", "version": 1}))
    with pytest.raises(InputError, match="missing field 'solved'"):
        read_path(bad)


@pytest.mark.parametrize("against", ["model", "raw", "octree"])
def test_plan_command_validates_on_the_raw_scan(model_file, tmp_path, capsys, against):
    # an organized scan of the floor box's top face (z = 0)
    g = np.linspace(0.0, 2.0, 41)
    grid = np.stack([*np.meshgrid(g, g, indexing="ij"), np.zeros((41, 41))], axis=-1)
    scan = tmp_path / "floor.npy"
    np.save(scan, grid)
    out = tmp_path / f"{against}.json"
    code = main(["plan", str(model_file), "--robot", "sphere:0.1", "--start", "0.3,0.3,0.5",
                 "--goal", "1.7,1.7,0.5", "-o", str(out), "--time", "1", "--scan", str(scan),
                 "--against", against, "--bounds", "0,0,0,2,2,1.2"])
    assert code == 0
    d = read_path(out)
    assert d["exact"] and d["valid_against_raw"] is True and d["raw_check"]["checked"] > 1000
    assert d["against"] == against
    assert "raw-scan validation: collision-free" in capsys.readouterr().out
