"""Robots: URDF parsing, forward kinematics against hand-computed poses, conservative covers,
self-collision against a brute-force check, displacement bounds, specs and their errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import fixtures
from planning.kernels import segment_distance
from planning.robots import ArmRobot, Shape, make_robot, winding_numbers
from worldmodel.errors import InputError

# Joint limits as written in planning/robots/data/panda/panda_collision.urdf.
PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
# Joint origins of the URDF (xyz; the rpy of joints 2..7 are +-90 deg about x).
D1, D3, A3, D5, A7, D8 = 0.333, 0.316, 0.0825, 0.384, 0.088, 0.107
HAND_TCP = 0.1034


@pytest.fixture(scope="module")
def panda():
    return make_robot("panda")


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def frame(robot, q, link):
    return robot.link_transforms(np.asarray(q, dtype=float))[robot.link_names.index(link)]


# ---- points inside shapes, written independently of the module -----------------------------

def sample_shape(shape: Shape, rng, n: int) -> np.ndarray:
    """Points in the solid shape (half of them on its boundary), shape frame."""
    if shape.kind == "sphere":
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rad = shape.radius * np.where(np.arange(n) % 2 == 0, 1.0, rng.uniform(0, 1, n) ** (1 / 3))
        return d * rad[:, None]
    if shape.kind == "cylinder":
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = shape.radius * np.where(np.arange(n) % 2 == 0, 1.0, np.sqrt(rng.uniform(0, 1, n)))
        z = rng.uniform(-shape.length / 2, shape.length / 2, n)
        z[::3] = np.sign(z[::3]) * shape.length / 2  # some on the end discs
        return np.column_stack([rad * np.cos(ang), rad * np.sin(ang), z])
    if shape.kind == "box":
        p = rng.uniform(-0.5, 0.5, size=(n, 3)) * shape.size
        face = rng.integers(0, 3, n)
        pick = np.arange(n) % 2 == 0
        p[pick, face[pick]] = np.sign(p[pick, face[pick]]) * shape.size[face[pick]] / 2
        return p
    if shape.kind == "mesh":
        mesh = trimesh.Trimesh(shape.vertices, shape.faces)
        surf = mesh.sample(n // 2, seed=int(rng.integers(1 << 30)))
        lo, hi = mesh.bounds
        cand = rng.uniform(lo, hi, size=(3 * n, 3))  # the ring fills ~2/3 of its box
        inside = cand[np.abs(winding_numbers(shape.vertices, shape.faces, cand)) > 0.5][: n - len(surf)]
        return np.vstack([surf, inside])
    raise AssertionError(shape.kind)


def world_points(robot, q, rng, n=60):
    """(points (M, 3) in the scene frame, link of each point (M,), shape of each point (M,))."""
    tf = robot.shape_transforms(np.asarray(q, dtype=float))
    pts, links, shapes = [], [], []
    for i, s in enumerate(robot.shapes):
        p = sample_shape(s, rng, n)
        pts.append(p @ tf[i, :3, :3].T + tf[i, :3, 3])
        links.append(np.full(len(p), s.link))
        shapes.append(np.full(len(p), i))
    return np.vstack(pts), np.concatenate(links), np.concatenate(shapes)


def inside_shape(shape: Shape, transform, points) -> np.ndarray:
    p = (points - transform[:3, 3]) @ transform[:3, :3]
    if shape.kind == "sphere":
        return np.linalg.norm(p, axis=1) <= shape.radius
    if shape.kind == "cylinder":
        return (np.hypot(p[:, 0], p[:, 1]) <= shape.radius) & (np.abs(p[:, 2]) <= shape.length / 2)
    raise AssertionError(shape.kind)


def dist_to_segments(p, a, b):
    """(M, K) distances of points to segments (closest point by clamped projection)."""
    d = b - a
    dd = np.maximum(np.sum(d * d, axis=1), 1e-300)
    t = np.clip(np.einsum("mkj,kj->mk", p[:, None] - a[None], d) / dd, 0, 1)
    return np.linalg.norm(p[:, None] - (a[None] + t[..., None] * d[None]), axis=-1)


# ---- parsing --------------------------------------------------------------------------------

def test_panda_parsed(panda):
    assert isinstance(panda, ArmRobot)
    assert panda.dof == 7 and panda.space == "realvector"
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(panda.lower, PANDA_LOWER)
    np.testing.assert_array_equal(panda.upper, PANDA_UPPER)
    assert len(panda.link_names) == 13 and panda.link_names[0] == "panda_link0"
    assert len(panda.shapes) == 39  # the README's count
    assert {s.kind for s in panda.shapes} == {"sphere", "cylinder"}
    # link1's cylinder: origin z -0.1915, length 0.283, radius 0.09.
    s = next(s for s in panda.shapes if panda.link_names[s.link] == "panda_link1" and s.kind == "cylinder")
    assert (s.radius, s.length) == (0.09, 0.283)
    np.testing.assert_allclose(s.local[:3, 3], [0, 0, -0.1915])
    assert panda.characteristic_length == pytest.approx(0.015)  # the finger screw mounts
    np.testing.assert_allclose(panda.ready_configuration, [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    assert panda.moving_links.tolist() == [False] + [True] * 12  # only the base link stays put


def test_urdf_spec_keeps_the_finger_joint_and_its_mimic():
    arm = make_robot(f"urdf:{fixtures.PANDA_URDF}")
    assert arm.dof == 8 and arm.joint_names[-1] == "panda_finger_joint1"
    assert arm.lower[-1] == 0.0 and arm.upper[-1] == 0.04
    q = np.r_[np.zeros(7), 0.03]
    hand = frame(arm, q, "panda_hand")
    inv = np.linalg.inv(hand)
    left = inv @ frame(arm, q, "panda_leftfinger")
    right = inv @ frame(arm, q, "panda_rightfinger")
    # finger joints: origin z 0.0584 in the hand frame, axes +y and (mimic) -y.
    np.testing.assert_allclose(left[:3, 3], [0, 0.03, 0.0584], atol=1e-12)
    np.testing.assert_allclose(right[:3, 3], [0, -0.03, 0.0584], atol=1e-12)
    # With the fingers held at 0.04 the panda spec puts them there.
    held = make_robot("panda")
    np.testing.assert_allclose((np.linalg.inv(frame(held, np.zeros(7), "panda_hand"))
                                @ frame(held, np.zeros(7), "panda_leftfinger"))[:3, 3], [0, 0.04, 0.0584], atol=1e-12)


# ---- forward kinematics ---------------------------------------------------------------------

def test_fk_zero_configuration_by_hand(panda):
    # All joints at 0: link2's -y axis points up, so joint 3 sits D1 + D3 above the base;
    # joint 4 is A3 forward; joint 5 brings the forearm back by A3 and up by D5; joint 7
    # is A7 forward with its z axis pointing down (Rx(pi)), the flange D8 below it.
    q = np.zeros(7)
    np.testing.assert_allclose(frame(panda, q, "panda_link3")[:3, 3], [0, 0, D1 + D3], atol=1e-12)
    np.testing.assert_allclose(frame(panda, q, "panda_link4")[:3, 3], [A3, 0, D1 + D3], atol=1e-12)
    np.testing.assert_allclose(frame(panda, q, "panda_link5")[:3, 3], [0, 0, D1 + D3 + D5], atol=1e-12)
    np.testing.assert_allclose(frame(panda, q, "panda_link7")[:3, 3], [A7, 0, D1 + D3 + D5], atol=1e-12)
    flange = frame(panda, q, "panda_link8")
    np.testing.assert_allclose(flange[:3, 3], [0.088, 0, 0.926], atol=1e-12)
    np.testing.assert_allclose(flange[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    hand = frame(panda, q, "panda_hand")
    np.testing.assert_allclose(hand[:3, :3], rot_x(math.pi) @ rot_z(-math.pi / 4), atol=1e-12)
    np.testing.assert_allclose(frame(panda, q, "panda_hand_tcp")[:3, 3], [0.088, 0, 0.926 - HAND_TCP], atol=1e-12)


def test_fk_single_joint_at_90_degrees(panda):
    # Joint 1 at +90 deg turns the whole arm about the base z axis.
    q = np.zeros(7)
    q[0] = math.pi / 2
    np.testing.assert_allclose(frame(panda, q, "panda_link8")[:3, 3], [0, 0.088, 0.926], atol=1e-12)
    # Joint 4 at -90 deg: link4's frame is Rx(90) Rz(-90) = [[0,1,0],[0,0,-1],[-1,0,0]], so
    # joint 5's offset (-A3, D5, 0) becomes (D5, 0, A3): the forearm points forward.
    q = np.zeros(7)
    q[3] = -math.pi / 2
    r4 = np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    np.testing.assert_allclose(frame(panda, q, "panda_link4")[:3, :3], r4, atol=1e-12)
    np.testing.assert_allclose(frame(panda, q, "panda_link5")[:3, 3], [A3 + D5, 0, D1 + D3 + A3], atol=1e-12)
    # link7 = link6 + r4 (A7, 0, 0) = (.., .., -A7); its z axis r4 Rx(90) z = -x, so the
    # flange is D8 behind it.
    np.testing.assert_allclose(frame(panda, q, "panda_link7")[:3, 3], [A3 + D5, 0, D1 + D3 + A3 - A7], atol=1e-12)
    flange = frame(panda, q, "panda_link8")
    np.testing.assert_allclose(flange[:3, 3], [A3 + D5 - D8, 0, D1 + D3 + A3 - A7], atol=1e-12)
    np.testing.assert_allclose(flange[:3, 3], [0.3595, 0, 0.6435], atol=1e-12)
    np.testing.assert_allclose(flange[:3, :3], [[0, 0, -1], [0, -1, 0], [-1, 0, 0]], atol=1e-12)


def test_base_pose_places_the_arm():
    arm = make_robot("panda", base=[1.0, 2.0, 3.0, 0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(frame(arm, np.zeros(7), "panda_link8")[:3, 3], [1.0, 2.088, 3.926], atol=1e-12)
    ball = make_robot("sphere:0.1", base=[1, 2, 3])
    c, r = ball.spheres([0.5, 0, 0])
    np.testing.assert_allclose(c, [[1.5, 2, 3]])
    np.testing.assert_allclose(r, [0.1])


@pytest.mark.parametrize("spec", ["panda", "box:0.3,0.2,0.1", "sphere:0.05"])
def test_batch_equals_single(spec, rng):
    robot = make_robot(spec, base=[0.1, -0.2, 0.3, 0.1, 0.2, 0.3])
    if robot.space == "se3" or not np.all(np.isfinite(robot.lower)):
        robot = robot.with_bounds([-1, -1, -1], [1, 1, 1])
    qs = robot.random_configurations(rng, 20)
    lt = robot.link_transforms_batch(qs)
    st = robot.shape_transforms_batch(qs)
    sc, sr = robot.spheres_batch(qs)
    ca, cb, cr = robot.capsules_batch(qs)
    for k, q in enumerate(qs):
        np.testing.assert_allclose(robot.link_transforms(q), lt[k], atol=1e-14)
        np.testing.assert_allclose(robot.shape_transforms(q), st[k], atol=1e-14)
        np.testing.assert_allclose(robot.spheres(q)[0], sc[k], atol=1e-14)
        a, b, _ = robot.capsules(q)
        np.testing.assert_allclose(a, ca[k], atol=1e-14)
        np.testing.assert_allclose(b, cb[k], atol=1e-14)
        # shape transforms are link @ local
        for i, s in enumerate(robot.shapes):
            np.testing.assert_allclose(st[k, i], lt[k, s.link] @ s.local, atol=1e-14)
    np.testing.assert_array_equal(robot.in_self_collision_batch(qs), [robot.in_self_collision(q) for q in qs])


def test_se3_quaternion_order_is_wxyz():
    box = make_robot("box:0.3,0.2,0.1")
    s = math.sqrt(0.5)
    t = box.link_transforms([1, 2, 3, s, 0, 0, s])[0]  # 90 deg about z
    np.testing.assert_allclose(t[:3, :3], rot_z(math.pi / 2), atol=1e-12)
    np.testing.assert_allclose(t[:3, 3], [1, 2, 3])


# ---- covers ---------------------------------------------------------------------------------

def _mesh_robot(tmp_path):
    mesh = trimesh.creation.annulus(r_min=0.04, r_max=0.1, height=0.03)
    path = tmp_path / "ring.stl"
    mesh.export(path)
    return make_robot(f"mesh:{path}").with_bounds([-1, -1, -1], [1, 1, 1])


@pytest.mark.parametrize("spec", ["panda", "box:0.3,0.2,0.05", "mesh"])
def test_covers_contain_every_shape(spec, rng, tmp_path):
    robot = _mesh_robot(tmp_path) if spec == "mesh" else make_robot(spec)
    if robot.space == "se3":
        robot = robot.with_bounds([-1, -1, -1], [1, 1, 1])
    for q in robot.random_configurations(rng, 3):
        pts, links, _ = world_points(robot, q, rng, n=400)
        c, r = robot.spheres(q)
        gap = np.min(np.linalg.norm(pts[:, None] - c[None], axis=-1) - r[None], axis=1)
        assert gap.max() <= 1e-9, f"a point lies {gap.max():.2e} m outside the sphere cover"
        a, b, rc = robot.capsules(q)
        gap = np.min(dist_to_segments(pts, a, b) - rc[None], axis=1)
        assert gap.max() <= 1e-9, f"a point lies {gap.max():.2e} m outside the capsule cover"


def test_panda_covers_are_tight(panda):
    # The link models are capsules (a cylinder and its two end spheres): the capsule cover
    # is one capsule per cylinder, the end spheres being dropped as contained.
    assert len(panda.capsule_radii) == sum(s.kind == "cylinder" for s in panda.shapes) == 13
    shape_r = np.array([panda.shapes[i].radius for i in panda.sphere_shapes])
    assert np.all(panda.sphere_radii <= 1.1 * shape_r + 1e-12)
    assert np.all(panda.sphere_radii >= shape_r)


def test_cover_excess_is_the_bulge_beyond_the_shapes(panda):
    # Sphere cover: radius sqrt(r^2 + h^2) <= 1.1 r, so it bulges by at most 0.1 r = 9 mm.
    assert 0.005 < panda.cover_excess["spheres"] <= 0.1 * 0.09 + 1e-9
    # Capsule cover: exact up to the URDF's rounded angles (rpy 1.57 for pi/2).
    assert panda.cover_excess["capsules"] < 5e-4
    assert make_robot("sphere:0.2").cover_excess["spheres"] == pytest.approx(0.0, abs=1e-12)
    # A cube of edge 0.2: 2x2x2 cells of 0.1 and spheres of radius sqrt(3) * 0.05 centred
    # 0.05 inside each face they border, so they reach sqrt(3) * 0.05 - 0.05 beyond it (less
    # towards the edges; they just touch the corners).
    box = make_robot("box:0.2,0.2,0.2")
    assert len(box.sphere_radii) == 8
    assert box.cover_excess["spheres"] == pytest.approx(math.sqrt(3) * 0.05 - 0.05, rel=0.02)


# ---- self-collision -------------------------------------------------------------------------

def test_segment_distance_against_sampling(rng):
    t = np.linspace(0, 1, 501)
    for k in range(30):
        a1, b1, a2, b2 = rng.normal(size=(4, 3))
        if k % 6 == 0:
            b1 = a1.copy()  # a point
        if k % 6 == 1:
            b2 = a2 + 0.5 * (b1 - a1)  # parallel
        p = a1 + (b1 - a1) * t[:, None]
        r = a2 + (b2 - a2) * t[:, None]
        brute = np.min(np.linalg.norm(p[:, None] - r[None], axis=-1))
        d = segment_distance(a1, b1, a2, b2)
        assert d <= brute + 1e-12
        # sampling at 1/500 of each length finds a pair within half a step of the closest
        assert d >= brute - (np.linalg.norm(b1 - a1) + np.linalg.norm(b2 - a2)) / 1000 - 1e-12


def test_self_collision_pairs_exclude_adjacent_and_default(panda):
    names = panda.link_names
    pairs = {(names[i], names[j]) for i, j in panda.self_collision_link_pairs}
    pairs |= {(b, a) for a, b in pairs}
    for i in range(1, 8):
        assert (f"panda_link{i - 1}", f"panda_link{i}") not in pairs  # joint-adjacent
    assert ("panda_link7", "panda_hand") not in pairs  # adjacent through geometry-less link8
    assert ("panda_leftfinger", "panda_rightfinger") not in pairs  # rigid once the fingers are held
    # link1's capsule overlaps link3's around the shoulder in every pose: "default".
    assert ("panda_link1", "panda_link3") not in pairs
    assert ("panda_link2", "panda_hand") in pairs and ("panda_link3", "panda_link5") in pairs
    shape_links = np.array([s.link for s in panda.shapes])
    sp = panda.self_collision_pairs
    assert np.all(sp[:, 0] < sp[:, 1])
    assert {(names[a], names[b]) for a, b in shape_links[sp]} <= pairs
    assert panda.self_collision_report["default"] == 1


def test_ready_is_free_and_folded_arm_collides(panda):
    assert not panda.in_self_collision(panda.ready_configuration)
    # Shoulder forward, elbow folded to -3 rad (forearm back along the upper arm) and the
    # wrist bent back by 0.5 rad: the hand ends up in the upper arm.
    folded = np.array([0, 0.5, 0, -3.0, 0, 0.5, 0])
    assert panda.in_self_collision(folded)
    assert panda.self_distances_batch(folded[None]).min() < -0.05


def brute_self_collision(robot, q, rng, n=60) -> bool:
    """Any sampled point of a link inside a shape of another link of a checked pair."""
    pts, links, _ = world_points(robot, q, rng, n)
    tf = robot.shape_transforms(q)
    for i, j in robot.self_collision_link_pairs:
        for src, dst in ((i, j), (j, i)):
            p = pts[links == src]
            for k, s in enumerate(robot.shapes):
                if s.link == dst and np.any(inside_shape(s, tf[k], p)):
                    return True
    return False


def test_self_collision_agrees_with_brute_force(panda, rng):
    qs = panda.random_configurations(rng, 80)
    qs[:20, 3] = -3.0  # folded elbows collide often
    d = panda.self_distances_batch(qs).min(axis=1)
    fast = panda.in_self_collision_batch(qs)
    np.testing.assert_array_equal(fast, d < 0)
    brute = np.array([brute_self_collision(panda, q, rng) for q in qs])
    # The capsule cover is conservative: every brute-force contact is seen.
    assert not np.any(brute & ~fast)
    # Deep overlaps of the cover are real contacts of the shapes (the Panda's cover is exact).
    # 60 samples per shape can miss a 1 cm overlap (a seed sweep found one such pose in 4 x 28
    # deep ones); where they do, 40x as many must find it.
    deep = d < -0.01
    assert deep.sum() >= 20
    missed = np.flatnonzero(deep & ~brute)
    assert len(missed) <= 3
    assert all(brute_self_collision(panda, qs[i], rng, n=2400) for i in missed)


# ---- displacement bound, metric, interpolation -------------------------------------------

@pytest.mark.parametrize("spec", ["panda", "box:0.4,0.2,0.1", "sphere:0.1"])
def test_max_displacement_bounds_point_paths(spec, rng):
    robot = make_robot(spec)
    if not np.all(np.isfinite(robot.lower)):
        robot = robot.with_bounds([-1, -1, -1], [1, 1, 1])
    qs = robot.random_configurations(rng, 24)
    ratios = []
    for k in range(12):
        q1, q2 = qs[2 * k], qs[2 * k + 1]
        if k % 2:  # short motions too
            q2 = robot.interpolate(q1, q2, 0.05)
        ts = np.linspace(0, 1, 121)
        local = [sample_shape(s, np.random.default_rng(k), 20) for s in robot.shapes]
        traj = []
        for t in ts:
            tf = robot.shape_transforms(robot.interpolate(q1, q2, t))
            traj.append(np.vstack([p @ tf[i, :3, :3].T + tf[i, :3, 3] for i, p in enumerate(local)]))
        traj = np.array(traj)
        actual = np.max(np.sum(np.linalg.norm(np.diff(traj, axis=0), axis=-1), axis=0))
        bound = robot.max_displacement(q1, q2)
        assert actual <= bound * (1 + 1e-9) + 1e-12
        ratios.append(bound / actual)
    if spec.startswith("sphere"):
        np.testing.assert_allclose(ratios, 1.0)
    else:
        assert np.median(ratios) < 4.0  # a useful bound, not just a safe one


def test_se3_interpolation_and_metric():
    box = make_robot("box:0.3,0.2,0.1")
    s = math.sqrt(0.5)
    q1 = np.array([0, 0, 0, 1, 0, 0, 0.0])
    q2 = np.array([1, 0, 0, s, 0, 0, s])  # 90 deg about z
    mid = box.interpolate(q1, q2, 0.5)
    np.testing.assert_allclose(mid, [0.5, 0, 0, math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)], atol=1e-12)
    np.testing.assert_allclose(box.interpolate(q1, q2, 1.0), q2, atol=1e-12)
    # OMPL SE3: |dp| + acos(|<q1,q2>|) = 1 + pi/4
    assert box.distance(q1, q2) == pytest.approx(1 + math.pi / 4)
    # -q is the same rotation: slerp takes the short way, the metric sees no rotation
    assert box.distance(q1, np.r_[0, 0, 0, -1, 0, 0, 0]) == pytest.approx(0.0, abs=1e-7)
    # corner of the box (0.15, 0.1, 0.05) travels a quarter circle
    corner = math.sqrt(0.15**2 + 0.1**2 + 0.05**2)
    assert box.max_displacement(q1, q2) == pytest.approx(1 + math.pi / 2 * corner)
    arm = make_robot("panda")
    a, b = np.zeros(7), np.ones(7)
    np.testing.assert_allclose(arm.interpolate(a, b, 0.25), np.full(7, 0.25))
    assert arm.distance(a, b) == pytest.approx(math.sqrt(7))


def test_with_bounds_returns_a_copy():
    ball = make_robot("sphere:0.05")
    bounded = ball.with_bounds([0, 0, 0], [4, 3, 2.5])
    assert np.all(np.isinf(ball.lower)) and bounded.upper.tolist() == [4, 3, 2.5]
    assert bounded.within_bounds([1, 1, 1]) and not bounded.within_bounds([5, 1, 1])
    with pytest.raises(InputError, match="bounds must have 3 values"):
        ball.with_bounds([0, 0], [1, 1])
    with pytest.raises(InputError, match="lower < upper"):
        ball.with_bounds([0, 0, 0], [1, -1, 1])
    with pytest.raises(ValueError, match="sampling needs finite bounds"):
        ball.random_configurations(np.random.default_rng(0), 3)


def test_check_configuration():
    box = make_robot("box:0.3,0.2,0.1")
    np.testing.assert_allclose(box.check_configuration([0, 0, 0, 2, 0, 0, 0]), [0, 0, 0, 1, 0, 0, 0])
    with pytest.raises(InputError, match="start: robot box:0.3,0.2,0.1 needs 7 values, got 3"):
        box.check_configuration([0, 0, 0], "start")
    with pytest.raises(InputError, match="quaternion"):
        box.check_configuration([0, 0, 0, 0, 0, 0, 0], "goal")
    with pytest.raises(InputError, match="finite"):
        box.check_configuration([0, 0, math.nan, 1, 0, 0, 0], "goal")


# ---- specs and their errors -----------------------------------------------------------------

@pytest.mark.parametrize(("spec", "match"), [
    ("", "expected sphere:R"),
    ("cube:1", "unknown robot kind 'cube'"),
    ("sphere:abc", r"robot spec 'sphere:abc': expected 1 positive number"),
    ("sphere:-0.1", "expected 1 positive number"),
    ("box:1,2", r"'box:1,2': expected 3 positive numbers"),
    ("mesh:", "expected mesh:PATH"),
    ("mesh:/nonexistent/robot.stl", "mesh file not found"),
    ("urdf:", "expected urdf:PATH"),
    ("urdf:/nonexistent/arm.urdf", "URDF file not found"),
    ("panda:0.5", r"finger opening must be in \[0, 0.04\]"),
])
def test_bad_specs(spec, match):
    with pytest.raises(InputError, match=match):
        make_robot(spec)


def test_bad_base():
    with pytest.raises(InputError, match="robot base must be x,y,z or x,y,z,roll,pitch,yaw"):
        make_robot("sphere:0.1", base=[1, 2])


def test_unreadable_mesh(tmp_path):
    path = tmp_path / "junk.stl"
    path.write_text("not a mesh")
    with pytest.raises(InputError, match="junk.stl"):
        make_robot(f"mesh:{path}")


URDF_HEAD = '<?xml version="1.0"?><robot name="t">'
LINKS = '<link name="a"><collision><geometry><sphere radius="0.1"/></geometry></collision></link><link name="b"/>'


@pytest.mark.parametrize(("body", "match"), [
    ("<robot", "not valid XML"),
    ('<?xml version="1.0"?><model/>', "root element must be <robot>"),
    (URDF_HEAD + LINKS + '<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>',
     "unsupported type 'floating'"),
    (URDF_HEAD + LINKS + '<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint></robot>',
     "needs a <limit>"),
    (URDF_HEAD + LINKS + '<joint name="j" type="revolute"><parent link="a"/><child link="c"/>'
     '<limit lower="0" upper="1"/></joint></robot>', "child link 'c' is not defined"),
    (URDF_HEAD + LINKS + '</robot>', "exactly one root link, found 2"),
    (URDF_HEAD + LINKS + '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<origin xyz="0 0"/><limit lower="0" upper="1"/></joint></robot>', "origin xyz must be 3 finite numbers"),
    (URDF_HEAD + '<link name="a"><collision><geometry><mesh filename="package://x/missing.stl"/></geometry>'
     '</collision></link><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<limit lower="0" upper="1"/></joint></robot>', "mesh file 'package://x/missing.stl' not found"),
    (URDF_HEAD + '<link name="a"><collision><geometry><sphere radius="-1"/></geometry></collision></link>'
     '<link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<limit lower="0" upper="1"/></joint></robot>', "sphere radius must be positive"),
])
def test_bad_urdf(tmp_path, body, match):
    path = tmp_path / "bad.urdf"
    path.write_text(body)
    with pytest.raises(InputError, match=match):
        ArmRobot(path, samples=0)


def test_urdf_with_box_and_mesh_links(tmp_path, rng):
    trimesh.creation.box(extents=[0.1, 0.1, 0.3]).export(tmp_path / "arm.stl")
    (tmp_path / "two.urdf").write_text(
        URDF_HEAD
        + '<link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>'
        + '<link name="arm"><collision><origin xyz="0 0 0.2"/><geometry><mesh filename="arm.stl"/></geometry>'
        + '</collision></link>'
        + '<joint name="j" type="continuous"><origin xyz="0 0 0.05"/><axis xyz="1 0 0"/>'
        + '<parent link="base"/><child link="arm"/></joint></robot>')
    arm = make_robot(f"urdf:{tmp_path / 'two.urdf'}")
    assert arm.dof == 1 and arm.lower.tolist() == [-math.pi] and arm.upper.tolist() == [math.pi]
    assert [s.kind for s in arm.shapes] == ["box", "mesh"]
    # Joint about x at 90 deg: the arm's mesh (0.2 above the joint) swings to -y.
    tf = arm.shape_transforms([math.pi / 2])
    np.testing.assert_allclose(tf[1, :3, 3], [0, -0.2, 0.05], atol=1e-12)
    for q in arm.random_configurations(rng, 2):
        pts, _, _ = world_points(arm, q, rng, n=300)
        c, r = arm.spheres(q)
        assert np.min(np.linalg.norm(pts[:, None] - c[None], axis=-1) - r[None], axis=1).max() <= 1e-9
