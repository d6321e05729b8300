"""Meshcat previews: the scene tree, its geometry and colours, the HTML page, the CLI and
the live server on 127.0.0.1.

The scene is read back from the HTML itself (the embedded meshcat commands are decoded
here with msgpack), so the tests check what a browser receives.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import psutil
import pytest
import umsgpack

from planning import preview as pv
from planning.preview.style import viridis
from worldmodel.cli import main
from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.primitives import Box, Cone, Convex, Cylinder, Ellipsoid, Plane, Sphere
from worldmodel.scan import Scan

NOISE = 0.0005


# ---- a synthetic scene with known truth -----------------------------------------------------

def synthetic_model() -> WorldModel:
    square = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    tetra_v = [[0, 0, 0.5], [0.2, 0, 0.5], [0, 0.2, 0.5], [0, 0, 0.7]]
    tetra_f = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    return WorldModel([
        Plane(id=0, normal=[0, 0, 1], offset=0.0, polygon=square, inliers=100, rms=0.001),
        Cylinder(id=3, center=[0.5, 0.5, 0.25], axis=[0, 0, 1], radius=0.1, height=0.5, inliers=50, rms=0.001),
        Sphere(id=5, center=[-0.5, 0.5, 0.4], radius=0.2, rms=0.001),
        Box(id=7, center=[0.5, -0.5, 0.15], size=[0.3, 0.2, 0.3], rms=0.001),
        Cone(id=8, apex=[-0.5, -0.5, 0.6], axis=[0, 0, -1], half_angle=0.4, range=[0.1, 0.5], rms=0.001),
        Ellipsoid(id=9, center=[0.0, 0.8, 0.3], radii=[0.15, 0.08, 0.1], rms=0.001),
        Convex(id=11, vertices=tetra_v, faces=tetra_f, rms=0.001),
    ])


def synthetic_scan(rng: np.random.Generator, n_plane=3000, n_cyl=1000, n_sphere=1000, n_clutter=300):
    """Points on the plane (away from the other primitives), the cylinder's side, the
    sphere's upper half, and clutter far above everything; with their true labels."""
    xy = rng.uniform(-0.95, 0.95, size=(n_plane * 3, 2))
    clear = np.all(np.abs(xy) < 0.25, axis=1)  # the middle of the plane is free of objects
    xy = xy[clear][:n_plane]
    plane = np.column_stack([xy, rng.normal(0, NOISE, len(xy))])
    a = rng.uniform(0, 2 * np.pi, n_cyl)
    cyl = np.column_stack([0.5 + 0.1 * np.cos(a), 0.5 + 0.1 * np.sin(a), rng.uniform(0.05, 0.45, n_cyl)])
    cyl[:, :2] += rng.normal(0, NOISE, (n_cyl, 2))
    d = rng.normal(size=(n_sphere, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sph = np.array([-0.5, 0.5, 0.4]) + d * (0.2 + rng.normal(0, NOISE, (n_sphere, 1)))
    clutter = np.column_stack([rng.uniform(-0.9, 0.9, (n_clutter, 2)), rng.uniform(1.5, 2.0, n_clutter)])
    points = np.vstack([plane, cyl, sph, clutter])
    labels = np.concatenate([np.full(len(plane), 0), np.full(n_cyl, 3), np.full(n_sphere, 5), np.full(n_clutter, -1)])
    return points, labels


def decode(html: str) -> list[dict]:
    """The meshcat commands embedded in a preview page, in replay order."""
    m = re.search(r"var worldmodelCommands = \[(.*?)\];", html, re.S)
    assert m, "no embedded command list"
    blobs = re.findall(r'"([A-Za-z0-9+/=]+)"', m.group(1))
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def objects(cmds: list[dict]) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}


def attribute(obj: dict, name: str) -> np.ndarray:
    """A geometry attribute as an (N, itemSize) array (colours of uint8 scaled to [0, 1])."""
    attr = obj["geometries"][0]["data"]["attributes"][name]
    ext = attr["array"]
    dtype = {0x12: np.uint8, 0x17: np.float32, 0x16: np.uint32}[ext.type]
    a = np.frombuffer(ext.data, dtype=dtype).reshape(-1, attr["itemSize"])
    return a / 255.0 if dtype == np.uint8 else a.astype(np.float64)


def hex_rgb(c: int) -> np.ndarray:
    return np.array([(c >> 16) & 255, (c >> 8) & 255, c & 255]) / 255.0


@pytest.fixture
def scene(rng):
    model = synthetic_model()
    points, labels = synthetic_scan(rng)
    return model, Scan(points), labels


# ---- the scene tree and the page ------------------------------------------------------------

def test_scene_tree_names_every_primitive_and_layer(scene):
    model, scan, _ = scene
    html = pv.preview_html(model, scan=scan, color="segment")
    objs = objects(decode(html))
    for prim in model.primitives:
        name = f"/worldmodel/model/{prim.type}_{prim.id}"
        assert name in objs, name
        assert objs[name]["object"]["type"] == "Mesh"
        assert objs[name]["materials"][0]["color"] == pv.TYPE_COLORS[prim.type]
        assert f"{prim.type}_{prim.id}" in html  # also named in the legend
    assert objs["/worldmodel/scan/modeled"]["object"]["type"] == "Points"
    assert objs["/worldmodel/scan/unmodeled"]["object"]["type"] == "Points"


def test_page_is_self_contained(scene):
    model, scan, _ = scene
    html = pv.preview_html(model, scan=scan)
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)\s*=", html, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html, re.I)
    assert not re.search(r"@import|url\(\s*['\"]?https?:", html, re.I)
    # The only absolute URLs are XML namespace names inside three.js, never fetched.
    urls = {u for u in re.findall(r"(?:https?|wss?)://[^\s\"'<>)]+", html) if "${" not in u}
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls
    assert "viewer.connect(" not in html  # a static page opens no websocket


def test_primitive_meshes_show_the_bounded_extent(scene):
    model, scan, _ = scene
    objs = objects(decode(pv.preview_html(model, scan=scan)))
    cyl = attribute(objs["/worldmodel/model/cylinder_3"], "position")
    # Caps at the fitted height, side at the radius (mesh vertices lie on the surface).
    assert cyl[:, 2].min() == pytest.approx(0.0, abs=1e-6) and cyl[:, 2].max() == pytest.approx(0.5, abs=1e-6)
    r = np.hypot(cyl[:, 0] - 0.5, cyl[:, 1] - 0.5)
    assert r.max() == pytest.approx(0.1, rel=1e-5)
    plane = attribute(objs["/worldmodel/model/plane_0"], "position")
    assert np.allclose(np.sort(plane[:, :2].min(axis=0)), -1) and np.allclose(plane[:, :2].max(axis=0), 1)
    assert np.allclose(plane[:, 2], 0)
    cone = attribute(objs["/worldmodel/model/cone_8"], "position")
    # Axis points down from the apex at z=0.6; the data covered 0.1..0.5 from it.
    assert cone[:, 2].max() == pytest.approx(0.5, abs=1e-6) and cone[:, 2].min() == pytest.approx(0.1, abs=1e-6)
    box = attribute(objs["/worldmodel/model/box_7"], "position")
    assert np.allclose(np.ptp(box, axis=0), [0.3, 0.2, 0.3], atol=1e-6)
    tetra = attribute(objs["/worldmodel/model/convex_11"], "position")
    assert np.allclose(tetra, model.primitive(11).vertices, atol=1e-6)


def test_points_are_a_seeded_subsample(scene):
    model, scan, _ = scene
    cloud = {tuple(p) for p in np.asarray(scan.points, np.float32)}

    def shown(seed):
        objs = objects(decode(pv.preview_html(model, scan=scan, max_points=700, seed=seed)))
        return np.vstack([attribute(objs[f"/worldmodel/scan/{k}"], "position") for k in ("modeled", "unmodeled")
                          if f"/worldmodel/scan/{k}" in objs])

    a, b, c = shown(1), shown(1), shown(2)
    assert len(a) == 700 and len({tuple(p) for p in a}) == 700
    assert all(tuple(p) in cloud for p in a.astype(np.float32))
    assert np.array_equal(np.sort(a, axis=0), np.sort(b, axis=0))
    assert not np.array_equal(np.sort(a, axis=0), np.sort(c, axis=0))


def test_nearest_primitive_labels_recover_the_truth(scene):
    model, scan, truth = scene
    labels, residual = pv.nearest_primitive_labels(scan.points, model.primitives)
    assert np.array_equal(labels, truth)
    on = truth >= 0
    assert np.all(residual[on] < 5 * NOISE)


def test_segment_colours_are_distinct_from_type_colours():
    colours = pv.segment_colors(20)
    assert len(set(colours)) == 20 and not set(colours) & set(pv.TYPE_COLORS.values())


def test_segment_colours_follow_the_segments(scene):
    model, scan, truth = scene
    objs = objects(decode(pv.preview_html(model, scan=scan, color="segment")))
    seg = {p.id: hex_rgb(c) for p, c in zip(model.primitives, pv.segment_colors(len(model.primitives)))}
    pos = attribute(objs["/worldmodel/scan/modeled"], "position")
    col = attribute(objs["/worldmodel/scan/modeled"], "color")
    index = {tuple(p): i for i, p in enumerate(np.asarray(scan.points, np.float32))}
    true = truth[[index[tuple(p)] for p in pos.astype(np.float32)]]
    assert np.all(true >= 0)
    for pid, rgb in seg.items():
        assert np.allclose(col[true == pid], rgb, atol=1 / 255)
    un = attribute(objs["/worldmodel/scan/unmodeled"], "color")
    assert len(un) == np.count_nonzero(truth < 0)
    assert np.allclose(un, hex_rgb(pv.UNMODELED_COLOR), atol=1 / 255)


def test_given_labels_override_the_nearest_primitive(scene, tmp_path):
    model, scan, truth = scene
    # Claim every point for the plane (file order, as --point-labels writes them).
    path = tmp_path / "labels.npy"
    np.save(path, np.zeros(scan.input_points, np.int64))
    objs = objects(decode(pv.preview_html(model, scan=scan, color="segment", labels=path)))
    assert "/worldmodel/scan/unmodeled" not in objs
    col = attribute(objs["/worldmodel/scan/modeled"], "color")
    assert len(col) == len(scan) and np.allclose(col, hex_rgb(pv.segment_colors(1)[0]), atol=1 / 255)


def test_label_errors(scene):
    model, scan, _ = scene
    with pytest.raises(InputError, match="labels for a scan of"):
        pv.preview_html(model, scan=scan, labels=np.zeros(5, int))
    with pytest.raises(InputError, match=r"primitive ids \[42\]"):
        pv.preview_html(model, scan=scan, labels=np.full(len(scan), 42))
    with pytest.raises(InputError, match="must be integers"):
        pv.preview_html(model, scan=scan, labels=np.full(len(scan), 0.5))


def test_residual_colours_grow_with_the_distance():
    model = WorldModel([Plane(id=0, normal=[0, 0, 1], offset=0.0, rms=0.001,
                              polygon=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])])
    heights = np.repeat([0.0, 0.001, 0.002, 0.003, 0.004], 50)
    xy = np.random.default_rng(3).uniform(-0.9, 0.9, (len(heights), 2))
    html = pv.preview_html(model, scan=Scan(np.column_stack([xy, heights])), color="residual")
    obj = objects(decode(html))["/worldmodel/scan/modeled"]
    pos, col = attribute(obj, "position"), attribute(obj, "color")
    # Read each colour back as its position along viridis: it must rank like the heights.
    ramp = viridis(np.linspace(0, 1, 256))
    where = np.argmin(((col[:, None, :] - ramp[None]) ** 2).sum(axis=2), axis=1)
    per_height = [where[np.isclose(pos[:, 2], h, atol=1e-5)] for h in np.unique(heights)]
    assert all(len(set(w)) == 1 for w in per_height)
    assert [w[0] for w in per_height] == sorted({w[0] for w in per_height})
    assert "point residual" in html


def test_rgb_colours_are_the_scan_colours(rng):
    points = rng.uniform(-1, 1, (400, 3))
    rgb = rng.integers(0, 256, (400, 3), dtype=np.uint8)
    html = pv.preview_html(WorldModel([]), scan=Scan(points, attributes={"rgb": rgb}))  # auto -> rgb
    obj = objects(decode(html))["/worldmodel/scan/unmodeled"]
    pos, col = attribute(obj, "position"), attribute(obj, "color")
    order = {tuple(p): i for i, p in enumerate(points.astype(np.float32))}
    idx = [order[tuple(p)] for p in pos.astype(np.float32)]
    assert np.array_equal(np.round(col * 255).astype(np.uint8), rgb[idx])
    with pytest.raises(InputError, match="no rgb colour"):
        pv.preview_html(WorldModel([]), scan=Scan(points), color="rgb")


def test_raw_mesh_layer_is_the_triangulated_scan_and_starts_hidden():
    from worldmodel.mesh import triangulate_scan

    h, w = 20, 30
    yy, xx = np.mgrid[0:h, 0:w]
    pts = np.column_stack([xx.ravel() * 0.01, yy.ravel() * 0.01, np.full(h * w, 1.0)])
    scan = Scan(pts, grid_shape=(h, w), viewpoint=[0.1, 0.1, 0, 1, 0, 0, 0])
    cmds = decode(pv.preview_html(WorldModel([]), scan=scan, raw_mesh=True))
    obj = objects(cmds)["/worldmodel/raw_mesh"]
    index = obj["geometries"][0]["data"]["index"]
    faces = np.frombuffer(index["array"].data, np.uint32).reshape(-1, 3)
    assert len(faces) == len(triangulate_scan(scan)[1]) == 2 * (h - 1) * (w - 1)
    hidden = [c for c in cmds if c["type"] == "set_property" and c["path"] == "/worldmodel/raw_mesh"]
    assert hidden and hidden[-1]["property"] == "visible" and hidden[-1]["value"] is False
    with pytest.raises(InputError, match="needs the scan"):
        pv.preview_html(WorldModel([]), raw_mesh=True)


def test_convex_hierarchy_levels_are_hidden_layers():
    from worldmodel.convex import ConvexHierarchy, convex_hull

    pts = np.random.default_rng(0).normal(size=(200, 3))
    hull = convex_hull(pts)
    model = WorldModel([Convex(id=2, vertices=hull.vertices, faces=hull.faces)])
    levels = ConvexHierarchy(hull).levels
    cmds = decode(pv.preview_html(model))
    objs = objects(cmds)
    for k, level in enumerate(levels):
        name = f"/worldmodel/lod/convex_2/level_{k}"
        assert np.allclose(attribute(objs[name], "position"), level.vertices, atol=1e-6)
        assert any(c["type"] == "set_property" and c["path"] == name and c["value"] is False for c in cmds)
    assert not any(p.startswith("/worldmodel/lod") for p in objects(decode(pv.preview_html(model, lod=False))))


def test_sensor_frame_scans_are_turned_upright():
    # An organized scan in a depth camera's optical frame (y down, z forward) looking at
    # a floor 1 m below it: the floor's normal (-y) becomes the viewer's +z.
    scan = Scan(np.array([[0, 1.0, 2], [1, 1, 2], [0, 1, 3], [1, 1, 3]]), grid_shape=(2, 2))
    t = pv.display_transform(scan)
    assert np.allclose(t[:3, :3] @ [0, -1, 0], [0, 0, 1])
    assert np.allclose(t[:3, :3] @ [0, 0, 1], [1, 0, 0])
    # Scans in a world frame (the sensor elsewhere than the origin) are shown as they are.
    world = Scan(scan.points, grid_shape=(2, 2), viewpoint=[3, 3, 1, 1, 0, 0, 0])
    assert np.allclose(pv.display_transform(world), np.eye(4))


# ---- paths and robots -----------------------------------------------------------------------

def path_json(robot: str, states) -> dict:
    return {"format": "worldmodel-path", "version": 1, "solved": True, "exact": True, "robot": robot,
            "planner": "RRTConnect", "seconds": 0.1, "validity_checks": 10, "states": states}


def animation_tracks(cmds: list[dict]) -> dict[str, dict]:
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    return {a["path"]: {t["name"]: t["keys"] for t in a["clip"]["tracks"]} for a in anims[0]["animations"]}


def test_sphere_robot_moves_along_the_path_line():
    states = [[-0.8, -0.8, 0.3], [0.0, -0.2, 0.9], [0.8, 0.8, 0.3]]
    cmds = decode(pv.preview_html(synthetic_model(), path=path_json("sphere:0.08", states)))
    objs = objects(cmds)
    line = attribute(objs["/worldmodel/path/line"], "position")
    assert np.allclose(line[0], states[0], atol=1e-6) and np.allclose(line[-1], states[-1], atol=1e-6)
    # The line passes through the middle waypoint and stays on the two straight segments.
    assert np.min(np.linalg.norm(line - states[1], axis=1)) < 1e-6
    robot = [p for p in objs if p.startswith("/worldmodel/robot/")]
    assert len(robot) == 1 and objs[robot[0]]["geometries"][0]["radius"] == pytest.approx(0.08)
    keys = animation_tracks(cmds)[robot[0]][".position"]
    pos = np.array([k["value"] for k in keys])
    assert len(pos) == len(line) >= pv.ANIMATION_FPS * pv.ANIMATION_SECONDS - 1
    assert np.allclose(pos, line, atol=1e-6)
    assert [k["time"] for k in keys] == list(range(len(keys)))


def test_box_robot_turns_with_its_se3_path():
    goal_q = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]  # 90 degrees about z
    states = [[-0.5, 0, 0.5, 1, 0, 0, 0], [0.5, 0, 0.5, *goal_q]]
    cmds = decode(pv.preview_html(synthetic_model(), path=path_json("box:0.3,0.1,0.05", states)))
    objs = objects(cmds)
    (name,) = [p for p in objs if p.startswith("/worldmodel/robot/")]
    assert objs[name]["geometries"][0]["type"] == "BoxGeometry"
    tracks = animation_tracks(cmds)[name]
    quat = np.array([k["value"] for k in tracks[".quaternion"]])  # three.js order x y z w
    assert np.allclose(np.abs(quat[0]), [0, 0, 0, 1], atol=1e-6)
    assert np.allclose(np.abs(quat[-1]), [0, 0, goal_q[3], goal_q[0]], atol=1e-6)
    # Halfway along, the body has turned by half the angle (slerp), 45 degrees.
    mid = quat[len(quat) // 2]
    assert 2 * np.degrees(np.arccos(min(1.0, abs(mid[3])))) == pytest.approx(45, abs=3)


def test_interpolated_states_keep_every_waypoint_in_order():
    from planning.robots import make_robot

    robot = make_robot("sphere:0.1")
    states = np.array([[0, 0, 0], [1, 0, 0], [1, 3, 0]], float)
    dense = pv.animation_states(robot, states, 41)
    assert len(dense) == 41
    for w in states:
        assert np.min(np.linalg.norm(dense - w, axis=1)) < 1e-12
    # Frames in proportion to segment length: 1 m then 3 m -> 10 then 30 steps.
    steps = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    assert np.allclose(steps, 0.1)


def _expected_frames(states: np.ndarray, lengths: np.ndarray, frames: int, between) -> np.ndarray:
    """Frames from the rule, computed here: segment i gets round(len_i / total * (frames - 1))
    steps (at least one) at t = k / n, then the goal."""
    counts = np.maximum(1, np.round(lengths / lengths.sum() * (frames - 1)).astype(int))
    out = [between(states[i], states[i + 1], k / n) for i, n in enumerate(counts) for k in range(n)]
    return np.array([*out, states[-1]])


def test_box_animation_frames_are_slerp_steps_in_the_se3_metric():
    from scipy.spatial.transform import Rotation, Slerp

    from planning.robots import make_robot

    robot = make_robot("box:0.3,0.1,0.05")
    half = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]   # 90 degrees about z
    # The last waypoint's quaternion is the negative of a 120-degree turn about x (its dot
    # product with the one before is negative): the interpolation must take the shorter arc.
    turn = [-np.cos(np.pi / 3), -np.sin(np.pi / 3), 0, 0]
    states = np.array([[-0.5, 0, 0.5, 1, 0, 0, 0], [0, 0.3, 0.7, *half], [0.5, 0, 0.5, *turn]])

    def wxyz_to_rot(state):
        w, x, y, z = state[3:]
        return Rotation.from_quat([x, y, z, w])

    # OMPL's SE3 metric, written out: |dp| + half the rotation angle between the two.
    lengths = np.array([np.linalg.norm(b[:3] - a[:3]) + (wxyz_to_rot(a).inv() * wxyz_to_rot(b)).magnitude() / 2
                        for a, b in zip(states[:-1], states[1:], strict=True)])

    def between(a, b, t):   # scipy's slerp, an implementation independent of ours
        rot = Slerp([0, 1], Rotation.concatenate([wxyz_to_rot(a), wxyz_to_rot(b)]))(t).as_quat()
        return np.concatenate([a[:3] + t * (b[:3] - a[:3]), [rot[3], *rot[:3]]])

    dense = pv.animation_states(robot, states, 61)
    want = _expected_frames(states, lengths, 61, between)
    assert dense.shape == want.shape
    assert np.allclose(dense[:, :3], want[:, :3], atol=1e-12)
    # Quaternions agree up to sign (q and -q are one rotation).
    dots = np.abs(np.sum(dense[:, 3:] * want[:, 3:], axis=1))
    assert np.allclose(dots, 1, atol=1e-9)


def test_arm_animation_frames_are_joint_space_steps():
    from planning.robots import make_robot

    arm = make_robot("panda")
    q0 = np.asarray(arm.ready_configuration, float)
    states = np.array([q0, q0 + 0.3, q0 - np.linspace(0, 0.4, arm.dof)])
    lengths = np.linalg.norm(np.diff(states, axis=0), axis=1)
    dense = pv.animation_states(arm, states, 50)
    want = _expected_frames(states, lengths, 50, lambda a, b, t: a + t * (b - a))
    assert dense.shape == want.shape == (50, arm.dof)
    assert np.allclose(dense, want, atol=1e-12)


def test_arm_path_traces_its_last_link():
    from planning.robots import make_robot

    arm = make_robot("panda")
    q0 = np.asarray(arm.ready_configuration, float)
    q1 = q0 + 0.3
    cmds = decode(pv.preview_html(WorldModel([]), path=path_json("panda", [q0.tolist(), q1.tolist()])))
    objs = objects(cmds)
    line = attribute(objs["/worldmodel/path/line"], "position")
    assert np.allclose(line[0], arm.link_transforms(q0)[-1][:3, 3], atol=1e-6)
    assert np.allclose(line[-1], arm.link_transforms(q1)[-1][:3, 3], atol=1e-6)
    assert len([p for p in objs if p.startswith("/worldmodel/robot/")]) == len(arm.shapes)


def test_path_errors(tmp_path):
    model = synthetic_model()
    with pytest.raises(InputError, match="format is 'worldmodel'"):
        pv.preview_html(model, path={"format": "worldmodel", "version": 1})
    with pytest.raises(InputError, match="unsupported path version"):
        pv.preview_html(model, path={**path_json("sphere:0.1", [[0, 0, 0]]), "version": 2})
    with pytest.raises(InputError, match="no states to show"):
        pv.preview_html(model, path=path_json("sphere:0.1", []))
    with pytest.raises(InputError, match="state 1 has 2 values"):
        pv.preview_html(model, path=path_json("sphere:0.1", [[0, 0, 0], [1, 1]]))
    p = tmp_path / "p.json"
    p.write_text(json.dumps(path_json("sphere:0.1", [[0, 0, 0, 0]])))
    with pytest.raises(InputError, match=r"p\.json: path state 0"):
        pv.preview_html(model, path=p)
    p.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        pv.preview_html(model, path=p)


# ---- the command line -----------------------------------------------------------------------

@pytest.fixture
def files(tmp_path, scene):
    model, scan, _ = scene
    model.save(tmp_path / "model.json")
    np.save(tmp_path / "scan.npy", np.asarray(scan.points))
    (tmp_path / "path.json").write_text(json.dumps(path_json("sphere:0.05", [[-0.8, -0.8, 0.3], [0.8, 0.8, 0.3]])))
    return tmp_path


def test_cli_writes_the_page_atomically(files, capsys):
    out = files / "out" / "scene.html"
    rc = main(["preview", str(files / "model.json"), "--scan", str(files / "scan.npy"),
               "--path", str(files / "path.json"), "--max-points", "1000", "-o", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and "1000 of" in printed
    html = out.read_text(encoding="utf-8")
    assert html.rstrip().endswith("</html>")
    objs = objects(decode(html))
    assert "/worldmodel/model/cylinder_3" in objs and "/worldmodel/path/line" in objs
    assert os.listdir(out.parent) == ["scene.html"]  # no temporary file left behind

    # A failing run leaves the previous page untouched and nothing half-written.
    (files / "path.json").write_text('{"format": "nope"}')
    rc = main(["preview", str(files / "model.json"), "--path", str(files / "path.json"), "-o", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "path.json" in err[0] and "not a path file" in err[0]
    assert out.read_text(encoding="utf-8") == html
    assert os.listdir(out.parent) == ["scene.html"]


def test_cli_needs_output_or_serve(files, capsys):
    assert main(["preview", str(files / "model.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "-o SCENE.html, --serve" in err[0]


def test_cli_never_overwrites_an_input(files, capsys):
    model_text = (files / "model.json").read_text()
    assert main(["preview", str(files / "model.json"), "-o", str(files / "model.json")]) == 2
    assert "overwrite the model input" in capsys.readouterr().err
    assert (files / "model.json").read_text() == model_text


@pytest.mark.parametrize("extra, message", [
    (["--scan", "missing.pcd"], "missing.pcd"),
    (["--scan", "scan.npy", "--color", "rgb"], "no rgb colour"),
    (["--scan", "scan.npy", "--labels", "scan.npy"], "labels"),
    (["--max-points", "0"], "max_points must be at least 1"),
])
def test_cli_bad_input_is_one_line_exit_2(files, capsys, monkeypatch, extra, message):
    monkeypatch.chdir(files)
    rc = main(["preview", "model.json", *extra, "-o", "out.html"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (files / "out.html").exists()


# ---- the live server ------------------------------------------------------------------------

def _refused(url: str) -> bool:
    try:
        urllib.request.urlopen(url, timeout=3)
    except urllib.error.URLError as e:
        return isinstance(e.reason, ConnectionRefusedError)
    return False


def test_live_server_binds_loopback_serves_and_stops():
    before = set(psutil.Process().children(recursive=True))
    server = pv.LiveServer()
    vis = None
    try:
        assert server.web_url.startswith("http://127.0.0.1:") and server.zmq_url.startswith("tcp://127.0.0.1:")
        page = urllib.request.urlopen(server.web_url, timeout=10).read().decode()
        assert "MeshCat.Viewer" in page and "main.min.js" in page
        bundle = urllib.request.urlopen(server.web_url + "main.min.js", timeout=10).read()
        assert len(bundle) > 100_000
        listening = [c.laddr for c in psutil.Process().net_connections("tcp") if c.status == psutil.CONN_LISTEN]
        ports = {server.port, int(server.zmq_url.rsplit(":", 1)[1])}
        mine = [a for a in listening if a.port in ports]
        assert len(mine) == 2 and all(a.ip == "127.0.0.1" for a in mine)
        vis = server.visualizer()
        summary = pv.build_scene(vis, synthetic_model())
        assert "/worldmodel/model/sphere_5" in summary.paths
        # The server now holds the scene: its own static page carries the command.
        snapshot = vis.static_html()
        blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', snapshot)
        paths = {umsgpack.unpackb(base64.b64decode(b))["path"] for b in blobs}
        assert "/worldmodel/model/sphere_5" in paths
        # no server subprocess: the bridge is a thread (other tests' session fixtures, a Dask
        # cluster, may own processes of their own: only new ones count)
        children = set(psutil.Process().children(recursive=True)) - before
        assert children == set()
    finally:
        if vis is not None:
            vis.close()  # its zmq socket, then the server
        server.stop()
    assert not server.running
    assert not any(t.name == "meshcat-bridge" for t in threading.enumerate())
    assert _refused(server.web_url)


def test_preview_serve_returns_a_live_visualizer(scene):
    model, scan, _ = scene
    vis = pv.preview_live(model, scan=scan)
    try:
        url = vis.url()
        assert url.startswith("http://127.0.0.1:")
        assert b"MeshCat" in urllib.request.urlopen(url, timeout=10).read()
    finally:
        vis.close()
    assert _refused(url)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_serve_stops_cleanly_on_signal(tmp_path, sig):
    WorldModel(synthetic_model().primitives[:2]).save(tmp_path / "model.json")
    proc = subprocess.Popen(
        [sys.executable, "-m", "worldmodel", "preview", str(tmp_path / "model.json"), "--serve"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # a runner started in the background ignores SIGINT, and children inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        url = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.search(r"meshcat viewer: (http://127\.0\.0\.1:\d+/static/)", line)
            if m:
                url = m.group(1)
                break
        if url is None:
            proc.kill()
            pytest.fail(f"no URL printed; stderr: {proc.communicate(timeout=10)[1]}")
        assert b"MeshCat" in urllib.request.urlopen(url, timeout=10).read()
        ps = psutil.Process(proc.pid)
        assert ps.children(recursive=True) == []
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert not psutil.pid_exists(proc.pid) or psutil.Process(proc.pid).status() == psutil.STATUS_ZOMBIE
    assert _refused(url)
