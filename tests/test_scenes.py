"""The simulated scenes: the seed paper's experiments rebuilt, the pipe rack and the quadric
zoo, checked against their own ground truth and the numbers the brief asks for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fixtures.scenes import SCENES, load_scene, scene_spec
from worldmodel.errors import InputError
from worldmodel.primitives import QUADRIC_CLASSES

SCANNABLE_REAL_CLASSES = {
    "real_ellipsoid", "hyperboloid_one_sheet", "hyperboloid_two_sheets", "real_cone", "elliptic_paraboloid",
    "hyperbolic_paraboloid", "real_elliptic_cylinder", "hyperbolic_cylinder", "real_intersecting_planes",
    "parabolic_cylinder", "real_parallel_planes", "coincident_planes",
}

# Sylvester's law of inertia: (positive, negative) eigenvalue counts of D (3x3) and of the
# 4x4 matrix E, up to an overall sign, survive any rigid motion and scaling.
INERTIA = {
    "real_ellipsoid": ((3, 0), (3, 1)),
    "hyperboloid_one_sheet": ((2, 1), (2, 2)),
    "hyperboloid_two_sheets": ((2, 1), (3, 1)),
    "real_cone": ((2, 1), (2, 1)),
    "elliptic_paraboloid": ((2, 0), (3, 1)),
    "hyperbolic_paraboloid": ((1, 1), (2, 2)),
    "real_elliptic_cylinder": ((2, 0), (2, 1)),
    "hyperbolic_cylinder": ((1, 1), (2, 1)),
    "real_intersecting_planes": ((1, 1), (1, 1)),
    "parabolic_cylinder": ((1, 0), (2, 1)),
    "real_parallel_planes": ((1, 0), (1, 1)),
}


def _inertia(m: np.ndarray) -> tuple[int, int]:
    ev = np.linalg.eigvalsh(m)
    tol = 1e-9 * np.abs(ev).max()
    pos, neg = int((ev > tol).sum()), int((ev < -tol).sum())
    return (pos, neg) if pos >= neg else (neg, pos)


def _matrices(q):
    a, b, c, f, g, h, u, v, w, d = q
    dm = np.array([[a, h, g], [h, b, f], [g, f, c]])
    e = np.zeros((4, 4))
    e[:3, :3] = dm
    e[:3, 3] = e[3, :3] = [u, v, w]
    e[3, 3] = d
    return dm, e


@pytest.fixture(scope="module")
def corner():
    return load_scene("corner")


@pytest.fixture(scope="module")
def zoo():
    return load_scene("quadric_zoo", noise_sigma=0.0, outlier_fraction=0.0, dropout=0.0)


def test_registry_lists_the_scenes():
    assert set(SCENES) == {"corner", "bowl", "pipe_rack", "quadric_zoo", "elbow", "pipe_rack_elbows"}


def test_corner_is_the_seed_papers_scene(corner):
    assert 40_000 <= len(corner.scan) <= 56_000
    types = [o.type for o in corner.objects]
    assert types.count("plane") == 3 and types.count("cylinder") == 1 and types.count("box") == 1
    cyl = next(o for o in corner.objects if o.type == "cylinder")
    assert 0.15 <= cyl.radius <= 0.3 and abs(cyl.axis[2]) == pytest.approx(1)
    extent = np.ptp(corner.points[~corner.outliers], axis=0)
    assert 3.0 <= extent[:2].max() <= 4.5
    # The noise and corruption the brief asks for.
    assert 0.002 <= corner.noise_sigma <= 0.003
    assert corner.outliers.mean() == pytest.approx(0.01, abs=0.003)
    hits = corner.scan.input_points  # every ray of the corner hits a wall or the floor
    assert len(load_scene("corner", dropout=0.0).scan) == hits
    assert 1 - len(corner.scan) / hits == pytest.approx(0.01, abs=4 * math.sqrt(0.01 * 0.99 / hits))
    # Every object is seen: walls, floor, the drum's side and top, three box faces.
    per_object = np.bincount(corner.surface_object[corner.labels[corner.labels >= 0]], minlength=5)
    assert per_object.min() > 1000
    assert (corner.points_per_surface > 100).sum() >= 3 + 2 + 3


def test_corner_points_lie_on_the_ground_truth_within_the_noise(corner):
    sigma = corner.noise_sigma
    for k, s in enumerate(corner.surfaces):
        m = corner.labels == k
        if m.any():
            assert s.distance(corner.points[m]).max() < 6 * sigma
            assert s.rms <= 1.2 * sigma


def test_corner_leaves_room_for_an_arm_between_the_obstacles(corner):
    base = np.array(corner.info["robot_base"])
    drum = next(o for o in corner.objects if o.type == "cylinder")
    box = next(o for o in corner.objects if o.type == "box")
    to_drum = np.linalg.norm((base - drum.center)[:2]) - drum.radius
    to_box = float(box.distance(base[None] + [0, 0, 0.3])[0])
    for gap in (to_drum, to_box):
        assert 0.25 <= gap <= 0.85  # inside a Panda's reach, not touching it
    gap_between = np.linalg.norm((drum.center - box.center)[:2]) - drum.radius - np.linalg.norm(box.size[:2]) / 2
    assert gap_between >= 0.6
    walls = [o for o in corner.objects if o.type == "plane" and abs(o.normal[2]) < 0.5]
    assert all(abs(w.signed_distance(base[None])[0]) > 0.9 for w in walls)


def test_bowl_has_rough_vermiculite_a_cylinder_and_two_plates():
    bowl = load_scene("bowl", rays=30_000)
    rough = (bowl.labels == -1) & ~bowl.outliers
    assert rough.mean() > 0.2
    (field,) = bowl.rough
    assert field.radius * 2 == pytest.approx(1.8288, abs=1e-4)
    # Rough: far from any plane through it (a primitive fit would lose accuracy).
    p = bowl.points[rough]
    resid = p[:, 2] - np.polyval(np.polyfit(np.hypot(p[:, 0], p[:, 1]), p[:, 2], 2), np.hypot(p[:, 0], p[:, 1]))
    assert resid.std() > 0.005
    types = [o.type for o in bowl.objects]
    assert types.count("box") == 2 and types.count("cylinder") == 2  # the bowl wall and the piece
    plates = [o for o in bowl.objects if o.type == "box"]
    assert all(o.size.min() <= 0.03 for o in plates)
    piece = max((o for o in bowl.objects if o.type == "cylinder"), key=lambda o: o.height / o.radius)
    assert piece.radius >= 0.15 and abs(piece.axis[2]) < 0.1
    per_object = np.bincount(bowl.surface_object[bowl.labels[bowl.labels >= 0]], minlength=len(bowl.objects))
    assert per_object.min() > 100
    # The plates rest on the vermiculite: touching it, not buried in it.
    for plate in plates:
        rot, c = plate.rotation, plate.center
        s, t = np.meshgrid(np.linspace(-0.5, 0.5, 21), np.linspace(-0.5, 0.5, 21))
        under = c + np.outer(s.ravel() * plate.size[0], rot[:, 0]) + np.outer(t.ravel() * plate.size[1], rot[:, 1]) \
            - rot[:, 2] * plate.size[2] / 2
        gap = under[:, 2] - field.height(under[:, 0], under[:, 1])
        assert -0.01 < gap.min() < 0.005


def test_pipe_rack_sees_every_pipe():
    rack = load_scene("pipe_rack", rays=40_000)
    pipes = [(k, o) for k, o in enumerate(rack.objects) if o.type == "cylinder"]
    radii = sorted(o.radius for _, o in pipes)
    assert len(pipes) >= 4 and radii[0] <= 0.03 + 1e-12 and radii[-1] >= 0.2 - 1e-12
    assert all(abs(o.axis[2]) < 1e-9 for _, o in pipes)  # horizontal
    lateral = {rack.surface_object[k]: n for k, n in enumerate(rack.points_per_surface)
               if rack.surfaces[k].type == "cylinder"}
    for k, o in pipes:
        assert lateral[k] > 300, f"pipe r={o.radius} got {lateral[k]} points"


def test_quadric_zoo_covers_every_scannable_real_class(zoo):
    classes = {s.quadric_class for s in zoo.surfaces}
    assert classes == SCANNABLE_REAL_CLASSES
    assert classes <= set(QUADRIC_CLASSES)
    assert {"sphere", "cylinder", "cone", "ellipsoid", "plane", "quadric"} == {s.type for s in zoo.surfaces}
    assert zoo.points_per_surface.min() > 300


def test_quadric_zoo_coefficients_have_the_inertia_of_their_class(zoo):
    for s in zoo.surfaces:
        if s.type != "quadric":
            continue
        dm, e = _matrices(s.coefficients)
        assert (_inertia(dm), _inertia(e)) == INERTIA[s.quadric_class], s.quadric_class


def test_quadric_zoo_patches_stay_in_their_bounds_and_are_well_separated(zoo):
    pts = zoo.points
    centres = []
    for k, s in enumerate(zoo.surfaces):
        p = pts[zoo.labels == k]
        assert s.distance(p).max() < 1e-9
        if s.type == "quadric":
            assert np.all(p >= s.bounds[0] - 1e-12) and np.all(p <= s.bounds[1] + 1e-12)
        centres.append(p.mean(axis=0))
    # Every patch's points are nearer to its own centre than to any other patch.
    for k in range(len(zoo.surfaces)):
        p = pts[zoo.labels == k]
        d = np.linalg.norm(p[:, None, :] - np.array(centres)[None], axis=2)
        assert np.all(d.argmin(axis=1) == k)


def test_quadric_zoo_two_sheeted_patches_show_one_sheet(zoo):
    for cls in ("hyperboloid_two_sheets", "hyperbolic_cylinder"):
        k = next(i for i, s in enumerate(zoo.surfaces) if s.quadric_class == cls)
        dm, e = _matrices(zoo.surfaces[k].coefficients)
        centre = np.linalg.lstsq(dm, -e[:3, 3], rcond=None)[0]
        const = centre @ dm @ centre + 2 * e[:3, 3] @ centre + e[3, 3]
        ev, vec = np.linalg.eigh(dm)
        big = np.abs(ev) > 1e-9 * np.abs(ev).max()
        axis = vec[:, np.flatnonzero(big & (np.sign(ev) != np.sign(const)))[0]]
        side = np.sign((zoo.points[zoo.labels == k] - centre) @ axis)
        assert np.all(side == side[0]), cls


@pytest.mark.parametrize("name", ["bowl", "pipe_rack", "quadric_zoo"])
def test_scenes_are_deterministic_and_seeded(name):
    a = load_scene(name, seed=3, rays=4000)
    b = load_scene(name, seed=3, rays=4000)
    c = load_scene(name, seed=4, rays=4000)
    np.testing.assert_array_equal(a.scan.points, b.scan.points)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert len(a.scan) != len(c.scan) or not np.array_equal(a.scan.points, c.scan.points)


def test_overrides_change_the_grid_and_the_corruption():
    small = load_scene("corner", rays=5000, noise_sigma=0.0, dropout=0.0, outlier_fraction=0.0)
    h, w = small.scan.grid_shape
    assert abs(h * w - 5000) < 200 and (h, w) != scene_spec("corner").shape
    assert small.noise_sigma == 0.0 and not small.outliers.any()
    assert small.scan.input_points == len(small.scan)  # every ray of the corner hits something
    explicit = load_scene("corner", shape=(30, 40))
    assert explicit.scan.grid_shape == (30, 40)


def test_unknown_scene_is_refused():
    with pytest.raises(InputError, match="unknown scene 'attic'"):
        load_scene("attic")


def test_unknown_override_is_refused():
    with pytest.raises(InputError, match="unknown override 'colour'"):
        load_scene("corner", colour="red")


def test_non_positive_ray_count_is_refused():
    with pytest.raises(InputError, match="rays must be a positive"):
        load_scene("corner", rays=0)


def test_scene_geometry_is_fixed_across_seeds():
    a, b = scene_spec("bowl"), scene_spec("bowl")
    np.testing.assert_array_equal(a.objects[-1].heights, b.objects[-1].heights)
    assert math.isclose(a.objects[2].center[2], b.objects[2].center[2])
