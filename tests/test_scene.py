"""FCL collision scenes: primitive-to-FCL conversion against analytic inside/outside tests,
the raw mesh and the octree against known distances, sizes, margins, errors."""

import math

import numpy as np
import pytest

from planning.collision import (
    model_scene,
    octomap_binary,
    octree_keys,
    octree_scene,
    raw_mesh_scene,
)
from planning.robots import make_robot
from worldmodel.errors import InputError
from worldmodel.pieces import model_pieces
from worldmodel.polygon import convex_polygon_pieces
from worldmodel.primitives import (
    PLANE_DEPTH,
    Box,
    Cone,
    Convex,
    Cylinder,
    Ellipsoid,
    Plane,
    Sphere,
    orthonormal_frame,
)

PROBE = 1e-3  # radius of the probe sphere robot, metres


def _probe():
    return make_robot(f"sphere:{PROBE}")


def _cone_inside(c: Cone, p: np.ndarray) -> np.ndarray:
    d = p - c.apex
    h = d @ c.axis
    rho = np.linalg.norm(d - np.outer(h, c.axis), axis=1)
    return (h >= c.range[0]) & (h <= c.range[1]) & (rho <= h * math.tan(c.half_angle))


def _cone_outside_by(c: Cone, p: np.ndarray, gap: float) -> np.ndarray:
    d = p - c.apex
    h = d @ c.axis
    rho = np.linalg.norm(d - np.outer(h, c.axis), axis=1)
    s, co = math.sin(c.half_angle), math.cos(c.half_angle)
    lateral = rho * co - h * s  # signed distance to the lateral surface line
    return (h < c.range[0] - gap) | (h > c.range[1] + gap) | (lateral > gap)


def _cases():
    rot = orthonormal_frame(np.array([1.0, 2.0, 0.5]))
    tetra = np.array([[0, 0, 0], [0.6, 0, 0], [0, 0.5, 0], [0.1, 0.1, 0.7]], float) + [0.2, -0.1, 0.3]
    faces = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    box = Box(center=[0.1, 0.2, 0.3], rotation=rot, size=[0.4, 0.3, 0.2])
    cyl = Cylinder(center=[0.0, 0.1, 0.2], axis=[0.3, -0.2, 1.0], radius=0.15, height=0.5)
    sph = Sphere(center=[0.2, 0.0, -0.1], radius=0.25)
    ell = Ellipsoid(center=[0.0, 0.0, 0.1], rotation=rot, radii=[0.4, 0.2, 0.1])
    cone = Cone(apex=[0.0, 0.0, 0.6], axis=[0.1, 0.0, -1.0], half_angle=0.45, range=[0.1, 0.5])
    conv = Convex(vertices=tetra, faces=faces)
    nrm = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    frame = orthonormal_frame(nrm)
    square = np.array([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]])
    plane = Plane(normal=nrm, offset=0.05, polygon=nrm * 0.05 + square @ frame[:, :2].T)
    t = PLANE_DEPTH

    def plane_sd(p):
        h = p @ nrm - 0.05
        uv = (p - nrm * 0.05) @ frame[:, :2]
        inside2 = np.all(np.abs(uv) <= 0.3, axis=1)
        return inside2, h

    return [
        ("box", box, lambda p: box.signed_distance(p)),
        ("cylinder", cyl, lambda p: _cyl_sd(cyl, p)),
        ("sphere", sph, lambda p: np.linalg.norm(p - sph.center, axis=1) - sph.radius),
        ("ellipsoid", ell, lambda p: _ell_sd(ell, p)),
        ("cone", cone, None),
        ("convex", conv, lambda p: _convex_sd(conv, p)),
        ("plane", plane, (plane_sd, t)),
    ]


def _cyl_sd(c, p):
    d = p - c.center
    h = d @ c.axis
    rho = np.linalg.norm(d - np.outer(h, c.axis), axis=1)
    q = np.column_stack([rho - c.radius, np.abs(h) - c.height / 2])
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def _ell_sd(e, p):
    local = (p - e.center) @ e.rotation
    inside = np.sum((local / e.radii) ** 2, axis=1) <= 1
    return np.where(inside, -1.0, 1.0) * e.distance(p)


def _convex_sd(c, p):
    import trimesh

    n, off = c.face_planes()
    worst = (p @ n.T - off).max(axis=1)
    tris = c.vertices[c.faces]
    pairs = np.repeat(p, len(tris), axis=0)
    closest = trimesh.triangles.closest_point(np.tile(tris, (len(p), 1, 1)), pairs)
    outside = np.linalg.norm(closest - pairs, axis=1).reshape(len(p), len(tris)).min(axis=1)
    return np.where(worst <= 0, worst, outside)


@pytest.mark.parametrize("name", ["box", "cylinder", "sphere", "ellipsoid", "cone", "convex", "plane"])
def test_primitive_conversion_matches_analytic_inside_outside(name, rng):
    _, prim, truth = next(c for c in _cases() if c[0] == name)
    scene = model_scene([prim])
    robot = _probe()
    pts = rng.uniform(-0.7, 0.7, size=(12000, 3))
    hits = scene.collide_batch(robot, pts)
    if name == "cone":
        inside = _cone_inside(prim, pts)
        # the FCL frustum is a circumscribed 64-gon: 0.12 % of the radius larger
        outside = _cone_outside_by(prim, pts, PROBE + 0.0013 * prim.range[1] * math.tan(prim.half_angle) + 1e-6)
    elif name == "plane":
        # sample near the thin slab, in the plane's frame
        frame = orthonormal_frame(prim.normal)
        local = np.column_stack([rng.uniform(-0.4, 0.4, (3000, 2)), rng.uniform(-0.03, 0.02, 3000)])
        pts = prim.normal * prim.offset + local @ frame.T
        hits = scene.collide_batch(robot, pts)
        plane_sd, t = truth
        in2, h = plane_sd(pts)
        inside = in2 & (h <= 0) & (h >= -t)
        uv = local[:, :2]
        outside = (h > PROBE + 1e-6) | (h < -t - PROBE - 1e-6) | np.any(np.abs(uv) > 0.3 + PROBE + 1e-6, axis=1)
    else:
        sd = truth(pts)
        inside = sd < 0
        outside = sd > PROBE + 1e-6
    # Enough samples inside to mean something: the smallest solid (the box, 0.9 % of the
    # sampled cube) gets 105 +- 9 of 12000 (lowest 75 over 200 seeds), so 20 sits 9 standard
    # deviations below.
    assert inside.sum() > 20 and outside.sum() > 1000
    assert np.all(hits[inside]), f"{name}: FCL misses points inside"
    assert not np.any(hits[outside]), f"{name}: FCL reports points outside"


def test_probe_near_surface_collides_within_its_radius():
    box = Box(center=[0, 0, 0], size=[1.0, 1.0, 1.0])
    scene = model_scene([box])
    robot = _probe()
    assert scene.collide(robot, [0.5 + 0.9 * PROBE, 0, 0])
    assert not scene.collide(robot, [0.5 + 1.1 * PROBE, 0, 0])
    assert scene.distance(robot, [0.8, 0, 0]) == pytest.approx(0.3 - PROBE, abs=1e-6)
    assert scene.distance(robot, [0.0, 0, 0]) == 0.0


def test_margin_inflates_by_k_rms():
    box = Box(center=[0, 0, 0], size=[1.0, 1.0, 1.0], rms=0.01)
    robot = _probe()
    q = [0.5 + PROBE + 0.015, 0, 0]  # 15 mm from the surface
    assert not model_scene([box]).collide(robot, q)
    assert not model_scene([box], margin=1.0).collide(robot, q)
    assert model_scene([box], margin=2.0).collide(robot, q)


def test_nonconvex_polygon_is_split_into_convex_pieces():
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    pieces = convex_polygon_pieces(ell)
    assert len(pieces) >= 2
    area = sum(0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])) for p in pieces)
    assert area == pytest.approx(3.0)
    poly3 = np.column_stack([ell, np.zeros(6)])
    plane = Plane(normal=[0, 0, 1], offset=0.0, polygon=poly3)
    scene = model_scene([plane])
    robot = _probe()
    assert scene.collide(robot, [0.5, 1.5, -PLANE_DEPTH / 2])
    assert not scene.collide(robot, [1.5, 1.5, -PLANE_DEPTH / 2])  # the notch of the L
    assert convex_polygon_pieces(np.array([[0, 0], [1, 1], [2, 2.0]])) == []


def test_raw_mesh_scene_is_a_surface():
    import trimesh

    m = trimesh.creation.box(extents=[1, 1, 1])
    scene = raw_mesh_scene(m.vertices, m.faces)
    robot = make_robot("sphere:0.05")
    assert scene.triangles == 12 and scene.memory_bytes > 0 and scene.build_seconds >= 0
    assert scene.collide(robot, [0.53, 0, 0])
    assert not scene.collide(robot, [0.56, 0, 0])
    assert scene.distance(robot, [0.8, 0, 0]) == pytest.approx(0.25, abs=1e-6)
    assert not scene.collide(robot, [0.0, 0, 0])  # inside, away from every triangle
    with pytest.raises(ValueError, match="faces"):
        raw_mesh_scene(m.vertices, m.faces + 100)


def test_octree_distances_match_voxels(rng):
    res = 0.05
    floor = np.column_stack([rng.uniform(-1, 1, 20000), rng.uniform(-1, 1, 20000), np.full(20000, 0.01)])
    scene = octree_scene(floor, res)
    assert scene.stats["leaves"] == 40 * 40
    robot = make_robot("sphere:0.05")
    # occupied voxels span z in [0, 0.05]
    assert scene.distance(robot, [0.013, 0.21, 0.2]) == pytest.approx(0.1, abs=1e-9)
    assert scene.distance(robot, [0.013, 0.21, -0.06]) == pytest.approx(0.01, abs=1e-9)
    assert scene.collide(robot, [0.3, 0.3, 0.09])
    assert not scene.collide(robot, [0.3, 0.3, 0.11])
    assert not scene.collide(robot, [1.5, 1.5, 0.0])  # beyond the scanned extent


def test_octomap_binary_layout():
    # one voxel: 16 levels of one inner node each, the last with an occupied leaf (child 0)
    data, inner = octomap_binary(octree_keys(np.array([[0.01, 0.01, 0.01]]), 0.1))
    assert inner == 16 and len(data) == 32
    child = 1 + 2 + 4  # key 32768 in each axis: bit 15 set at the root, clear below
    assert data[0] == 0 and data[1] == 0b11 << 2 * (child - 4)
    assert data[-2] == 0b10 and data[-1] == 0
    with pytest.raises(InputError, match="outside the octree"):
        octree_keys(np.array([[1e9, 0, 0]]), 0.01)


def test_model_scene_sizes_and_pieces():
    prims = [c[1] for c in _cases()]
    scene = model_scene(prims)
    assert scene.primitives == len(prims)
    assert scene.objects == len(model_pieces(prims)) == len(prims)
    assert scene.triangles > 0 and scene.memory_bytes > 0
    assert scene.size_stats()["name"] == "model"
    with pytest.raises(InputError, match="margin"):
        model_scene(prims, margin=-1)
    with pytest.raises(InputError, match="plane_thickness"):
        model_scene(prims, plane_thickness=0)


def test_validity_checker_includes_bounds():
    scene = model_scene([Sphere(center=[0, 0, 0], radius=0.2)])
    robot = make_robot("sphere:0.05").with_bounds([-1, -1, -1], [1, 1, 1])
    valid = scene.validity_checker(robot)
    assert valid([0.5, 0, 0])
    assert not valid([0.1, 0, 0])
    assert not valid([1.5, 0, 0])
    assert scene.validity_checker(robot, clearance=0.3)([0.5, 0, 0]) is False
    ok, n = scene.motion_valid(robot, [0.5, -0.5, 0], [0.5, 0.5, 0], 0.01)
    assert ok and n == 100
    assert not scene.motion_valid(robot, [-0.5, 0, 0], [0.5, 0, 0], 0.01)[0]


def test_unbounded_plane_beside_other_objects_is_its_half_space(rng):
    """A plane without extent is the half-space behind it, also next to other objects (FCL's
    own Halfspace crashed the broad phase there)."""
    plane = Plane(id=8, normal=[0, 1, 0], offset=-1.9, polygon=np.zeros((0, 3)))
    ball = Sphere(id=0, center=[0, 0, 1], radius=0.2)
    scene = model_scene([ball, plane])
    robot = make_robot("sphere:0.05")
    qs = rng.uniform([-3, -2.2, -1], [3, 0.5, 2], size=(2000, 3))
    truth = (qs[:, 1] - 0.05 <= -1.9) | (np.linalg.norm(qs - ball.center, axis=1) <= 0.25)
    margin = np.minimum(np.abs(qs[:, 1] + 1.85), np.abs(np.linalg.norm(qs - ball.center, axis=1) - 0.25))
    hits = scene.collide_batch(robot, qs)
    clear = margin > 1e-6
    assert truth.sum() > 100 and np.array_equal(hits[clear], truth[clear])
