"""The raw-scan re-check through the triangle grid (planning.collision.rawscan) answers as the dense
FCL check on the whole raw scan: the same verdict, first colliding segment and state, states
checked and minimum distance, on paths that touch and that clear the scan, for a sphere, a
rigid box in SE(3) and the mounted Panda (whose base links the scene must ignore alike)."""

import math

import numpy as np
import pytest

from planning.collision import RawScanChecker, raw_mesh_scene
from planning.collision.rawscan import shape_boxes
from planning.robots import PANDA_READY, make_robot
from planning.validate import DISTANCE_REACH, check_path, min_over_path


@pytest.fixture(scope="module")
def corner():
    from fixtures.scenes import load_scene
    from worldmodel.mesh import triangulate_scan

    sim = load_scene("corner", seed=0, rays=30_000)
    v, f = triangulate_scan(sim.scan)
    return sim, v, f, raw_mesh_scene(v, f), RawScanChecker(v, f)


def _same(full, fast):
    assert fast.valid == full.valid
    assert fast.first_invalid == full.first_invalid
    assert fast.first_invalid_state == full.first_invalid_state
    assert fast.checked == full.checked
    if full.min_distance is not None and full.min_distance <= DISTANCE_REACH:
        assert fast.min_distance == pytest.approx(full.min_distance, abs=1e-9)
    else:
        assert fast.min_distance is None


def _random_paths(rng, lo, hi, n, waypoints=3):
    return [rng.uniform(lo, hi, size=(waypoints, len(lo))).tolist() for _ in range(n)]


def test_sphere_paths_agree_with_the_whole_scan(corner):
    _, v, _, full, fast = corner
    robot = make_robot("sphere:0.05")
    rng = np.random.default_rng(7)
    lo, hi = v.min(axis=0), v.max(axis=0)
    paths = _random_paths(rng, lo, hi, 12)
    # paths just above the floor (z = 0): clear by 1-4 cm, inside the distance reach
    for _ in range(6):
        p = rng.uniform(lo + 0.5, hi - 0.5, size=(3, 3))
        p[:, 2] = 0.05 + rng.uniform(0.01, 0.04)
        paths.append(p.tolist())
    verdicts = []
    for path in paths:
        a = check_path(robot, full, path, step=0.002)
        b = check_path(robot, fast, path, step=0.002)
        _same(a, b)
        verdicts.append((a.valid, a.min_distance is not None and a.min_distance <= DISTANCE_REACH))
    assert any(not ok for ok, _ in verdicts) and any(ok and near for ok, near in verdicts)


def test_box_body_paths_agree_without_distances(corner):
    _, v, _, full, fast = corner
    robot = make_robot("box:0.3,0.1,0.05")
    rng = np.random.default_rng(8)
    lo, hi = v.min(axis=0), v.max(axis=0)
    touched = cleared = 0
    for _ in range(10):
        pos = rng.uniform(lo, hi, size=(2, 3))
        quat = rng.normal(size=(2, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        path = np.hstack([pos, quat]).tolist()
        a = check_path(robot, full, path, step=0.005, distances=False)
        b = check_path(robot, fast, path, step=0.005, distances=False)
        _same(a, b)
        touched += not a.valid
        cleared += a.valid
    assert touched and cleared


def test_mounted_panda_agrees_and_ignores_the_same_links(corner):
    sim, _, _, full, fast = corner
    robot = make_robot("panda", base=sim.info["robot_base"])
    start = np.array(PANDA_READY)
    local = fast.localized(robot, start[None])
    assert local.ignored_links(robot) == full.ignored_links(robot)
    assert local.triangles < full.triangles / 2  # the check needs a part of the scan only
    goals = robot.random_configurations(np.random.default_rng(9), 6)
    verdicts = []
    for goal in goals:
        path = [start.tolist(), goal.tolist()]
        a = check_path(robot, full, path, step=0.02, distances=False)
        b = check_path(robot, fast, path, step=0.02, distances=False)
        _same(a, b)
        verdicts.append(a.valid)
    assert any(verdicts) and not all(verdicts)


def test_shape_boxes_contain_the_shapes():
    robot = make_robot("panda")
    qs = robot.random_configurations(np.random.default_rng(0), 5)
    lo, hi = shape_boxes(robot, qs)
    transforms = robot.shape_transforms_batch(qs)
    for s, shape in enumerate(robot.shapes):
        if shape.kind != "mesh":
            continue
        for b in range(len(qs)):
            w = shape.vertices @ transforms[b, s, :3, :3].T + transforms[b, s, :3, 3]
            assert np.all(w >= lo[b, s] - 1e-12) and np.all(w <= hi[b, s] + 1e-12)


def test_min_over_path_equals_the_full_minimum():
    rng = np.random.default_rng(3)
    step = 0.001
    for trial in range(200):
        n = int(rng.integers(1, 400))
        # a 1-Lipschitz sequence (steps of at most `step`), sometimes clamped at 0 (contact)
        d = np.cumsum(rng.uniform(-step, step, size=n)) + rng.uniform(0, 0.05)
        d = np.maximum(d, 0.0) if trial % 3 == 0 else d
        calls = []
        got = min_over_path(lambda i: calls.append(i) or d[i], n, step)  # noqa: B023 (called here)
        assert got == pytest.approx(float(d.min()), abs=1e-15)
    assert math.isinf(min_over_path(lambda i: 0.0, 0, step))
