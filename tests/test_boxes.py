"""Solids from faces: 2 or 3 visible faces of a box (and not a room's corner, nor a box's
side and the floor) become one box matching the true one; a box the sensor saw through is
refused."""

import numpy as np
import pytest

from worldmodel.fit.boxes import SEE_THROUGH_RAYS, assemble_boxes, box_from_faces, holds_faces, seen_through
from worldmodel.fit.margins import certified_margin
from worldmodel.fit.plane import fit_plane
from worldmodel.primitives import Box

CENTRE = np.array([1.0, 0.5, 0.3])
SIZE = np.array([0.6, 0.4, 0.6])  # the box stands on the floor z = 0


def _face(rng, axis, sign, step=0.01):
    """Samples (1 cm grid, 1 mm noise) of the box face with outward normal sign * e_axis."""
    others = [k for k in range(3) if k != axis]
    a = np.arange(-SIZE[others[0]] / 2, SIZE[others[0]] / 2 + 1e-9, step)
    b = np.arange(-SIZE[others[1]] / 2, SIZE[others[1]] / 2 + 1e-9, step)
    g = np.stack(np.meshgrid(a, b), -1).reshape(-1, 2)
    p = np.zeros((len(g), 3))
    p[:, others[0]], p[:, others[1]] = g[:, 0], g[:, 1]
    p[:, axis] = sign * SIZE[axis] / 2
    return CENTRE + p + rng.normal(0, 0.001, p.shape)


def _floor(rng, sensor):
    """The floor around the box, without the part the box hides from the sensor."""
    g = np.stack(np.meshgrid(np.arange(-0.5, 2.5, 0.03), np.arange(-1.0, 2.0, 0.03)), -1).reshape(-1, 2)
    p = np.column_stack([g, np.zeros(len(g))])
    t = np.linspace(0, 1, 300)[:, None, None]
    ray = sensor + t * (p - sensor)  # (400, N, 3) samples of each line of sight
    hidden = np.any(np.all(np.abs(ray - CENTRE) <= SIZE / 2 + 0.005, axis=2), axis=0)
    return p[~hidden] + rng.normal(0, 0.001, (int((~hidden).sum()), 3))


def _fitted(faces, sensor):
    planes = []
    for k, pts in enumerate(faces):
        p = fit_plane(pts, viewpoint=sensor, id=k)
        planes.append(p.with_fit(inliers=len(pts), margin=certified_margin(p.distance(pts))))
    return planes


@pytest.mark.parametrize("visible", [2, 3])
def test_visible_faces_become_the_box(rng, visible):
    # sensor in front (-x), to the side (-y) and, for the top face, above the box
    sensor = np.array([-1.5, -1.5, 1.5 if visible == 3 else 0.3])
    faces = [_face(rng, 0, -1), _face(rng, 1, -1)] + ([_face(rng, 2, 1)] if visible == 3 else [])
    floor = _floor(rng, sensor)
    pts = faces + [floor]
    planes = _fitted(pts, sensor)
    scan = np.vstack(pts)
    boxes, used = assemble_boxes(planes, lambda i: pts[i], scan, sensor, first_id=10)
    assert len(boxes) == 1 and sorted(used[0]) == list(range(visible))  # the floor is no face of it
    box = boxes[0]
    assert box.id == 10 and box.margin is not None
    local_size = np.abs(box.rotation.T) @ box.size  # sizes along x, y, z
    if visible == 3:
        assert np.allclose(local_size, SIZE, atol=0.01) and np.allclose(box.center, CENTRE, atol=0.005)
    else:
        # two faces (front and side) fix all three extents too: the front's width is the
        # side's depth and the other way round, both give the height
        assert np.allclose(local_size, SIZE, atol=0.01) and np.allclose(box.center, CENTRE, atol=0.005)
    # it holds the unseen back corner, which the two or three slabs leave open
    back = CENTRE + SIZE / 2 * np.array([0.8, 0.8, -0.8])
    assert box.signed_distance(back[None])[0] < 0


def test_a_room_corner_is_no_box(rng):
    # floor and two walls seen from inside: orthogonal, meeting along edges, but concave
    g = np.stack(np.meshgrid(np.arange(0, 2, 0.02), np.arange(0, 2, 0.02)), -1).reshape(-1, 2)
    floor = np.column_stack([g, np.zeros(len(g))])
    wall_x = np.column_stack([np.zeros(len(g)), g])
    wall_y = np.column_stack([g[:, 0], np.zeros(len(g)), g[:, 1]])
    pts = [p + rng.normal(0, 0.001, p.shape) for p in (floor, wall_x, wall_y)]
    sensor = np.array([1.5, 1.5, 1.2])
    boxes, _ = assemble_boxes(_fitted(pts, sensor), lambda i: pts[i], np.vstack(pts), sensor, first_id=3)
    assert boxes == []


def test_a_box_the_sensor_saw_through_is_refused(rng):
    sensor = np.array([-1.5, -1.5, 1.5])
    pts = [_face(rng, 0, -1), _face(rng, 1, -1), _face(rng, 2, 1)]
    # a wall far behind, seen THROUGH where the box would be (a doorway's frame seen as 3 faces)
    target = CENTRE + (CENTRE - sensor) * 1.5
    wall = target + rng.normal(0, 0.02, (200, 3))
    scan = np.vstack(pts + [wall])
    box = Box(center=CENTRE, size=SIZE)
    assert seen_through(box, wall, sensor, 0.03) > 100
    assert seen_through(box, np.vstack(pts), sensor, 0.03) == 0  # its own faces are not
    boxes, _ = assemble_boxes(_fitted(pts, sensor), lambda i: pts[i], scan, sensor, first_id=3)
    assert boxes == []


def test_the_corner_scene_box_is_assembled():
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model_with_labels

    sim = load_scene("corner", seed=0)
    model, _ = build_model_with_labels(sim.scan, labels=sim.labels, cover=False)
    [truth] = [o for o in sim.objects if o.type == "box"]
    boxes = [p for p in model.primitives if p.type == "box"]
    assert len(boxes) == 1 and len(model.stats["boxes"][str(boxes[0].id)]) == 3
    got = boxes[0]
    assert np.allclose(got.center, truth.center, atol=0.02)
    assert np.allclose(np.sort(np.abs(got.rotation.T @ truth.rotation) @ truth.size), np.sort(got.size), atol=0.03)


def test_points_in_the_boundary_band_do_not_refuse_a_box(rng):
    # test56 (mOSD): a box's span, set by its faces' extreme points, reaches a few mm into
    # the neighbouring box it stands against; rays through the shrunk interior then end on
    # the neighbour's edge points inside that band, and the box was refused. Points within
    # the box (outside the shrunk interior) are not beyond it; points behind it still are.
    sensor = np.array([-1.5, -1.5, 1.5])
    pts = [_face(rng, 0, -1), _face(rng, 1, -1), _face(rng, 2, 1)]
    # the neighbour's edge, 2-6 mm inside the box's unseen back face (+y), below its top
    x = rng.uniform(CENTRE[0] - 0.25, CENTRE[0] + 0.25, 40)
    seam = np.column_stack([x, CENTRE[1] + SIZE[1] / 2 - rng.uniform(0.002, 0.006, 40),
                            rng.uniform(0.35, 0.5, 40)])
    box = Box(center=CENTRE, size=SIZE)
    assert seen_through(box, seam, sensor, 0.03) == 0
    # the same points 5 cm behind the box are seen through it (enough to refuse it)
    assert seen_through(box, seam + [0.0, 0.05, 0.0], sensor, 0.03) >= SEE_THROUGH_RAYS
    scan = np.vstack(pts + [seam])
    boxes, used = assemble_boxes(_fitted(pts, sensor), lambda i: pts[i], scan, sensor, first_id=3)
    assert len(boxes) == 1 and sorted(used[0]) == [0, 1, 2]


def _tilted_faces(rng, centre, tilt_deg):
    """The front (-x) and side (-y) faces of the box SIZE at ``centre``, the side turned by
    ``tilt_deg`` about z (a fit's few degrees off orthogonal), 1 cm grid, 1 mm noise."""
    front = _face(rng, 0, -1) - CENTRE + centre
    side = _face(rng, 1, -1) - CENTRE
    t = np.radians(tilt_deg)
    rz = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
    return [front, side @ rz.T + centre]


@pytest.mark.parametrize("distance", [1.0, 4.0])
def test_a_box_far_from_the_origin_lies_on_its_faces(rng, distance):
    # The box's boundary along a face's axis was the plane's offset over the cosine between
    # the axis and the normal: off by the distance from the origin times the angle (7 cm
    # for faces 2 degrees off orthogonal 4 m away; mOSD's boxes 1 m away: 7-28 mm rms).
    centre = np.array([distance, distance, 0.3])
    sensor = centre + np.array([-1.5, -1.5, 0.0])
    pts = _tilted_faces(rng, centre, 2.0)
    boxes, _ = assemble_boxes(_fitted(pts, sensor), lambda i: pts[i], np.vstack(pts), sensor, first_id=0)
    assert len(boxes) == 1
    d = boxes[0].distance(np.vstack(pts))
    # squaring the normals tilts each face by 1 degree: 0.3 m * sin(1 deg) = 5 mm at the far
    # edge: rms 2.81-2.86 mm over seed offsets 0-7 at 1 m and at 4 m (before the fix 17 mm
    # at 1 m, no box at 4 m), so 4 mm leaves 1.1 mm
    assert np.sqrt(np.mean(d ** 2)) < 0.004
    assert np.allclose(boxes[0].center, centre, atol=0.01)


@pytest.mark.parametrize("rough_wall", [False, True])
def test_faces_the_box_does_not_hold_make_no_box(rng, rough_wall):
    # kinect_room_capture0001: a cabinet's front rises 25 cm above the plane of the top
    # beside it, so no box has both as faces. A rough wall elsewhere in the model (a margin
    # of 30 cm) loosened the convex-corner test for every pair, and the box made of them held
    # the front's points up to 28 cm off its surface (rms 33 mm against 6 mm on the plane).
    sensor = np.array([-1.5, 0.5, 1.8])
    g = np.stack(np.meshgrid(np.arange(0.25, 1.2, 0.01), np.arange(0.0, 1.0, 0.01)), -1).reshape(-1, 2)
    top = np.column_stack([g, np.full(len(g), 0.75)])
    h = np.stack(np.meshgrid(np.arange(0.0, 1.0, 0.01), np.arange(0.35, 1.0, 0.01)), -1).reshape(-1, 2)
    front = np.column_stack([np.full(len(h), 0.25), h[:, 0], h[:, 1]])
    pts = [p + rng.normal(0, 0.001, p.shape) for p in (top, front)]
    planes = _fitted(pts, sensor)
    if rough_wall:
        k = np.stack(np.meshgrid(np.arange(0.0, 2.0, 0.02), np.arange(0.0, 2.0, 0.02)), -1).reshape(-1, 2)
        wall = np.column_stack([np.full(len(k), 3.0), k]) + rng.normal(0, 0.1, (len(k), 3))
        pts.append(wall)
        planes.append(fit_plane(wall, viewpoint=sensor, id=2).with_fit(inliers=len(wall), margin=0.3))
    boxes, _ = assemble_boxes(planes, lambda i: pts[i], np.vstack(pts), sensor, first_id=3)
    assert boxes == []
    # and the box of the two, built anyway, does not hold the front
    oriented = [p if (sensor - q.mean(axis=0)) @ p.normal >= 0 else p.with_fit(normal=-p.normal, offset=-p.offset)
                for p, q in zip(planes[:2], pts[:2])]
    assert not holds_faces(box_from_faces(oriented, pts[:2]), oriented, pts[:2], 0.01)


def test_a_box_deepened_by_mixed_pixels_is_trimmed_not_refused(rng):
    # learn30 (mOSD): points trailing past a box's silhouette deepen the box by 6 mm; rays
    # past its true back edge then cross the deepened box's interior to the table behind,
    # and the box was refused. Tried once more without the outermost 0.5 % of its faces'
    # points, it is held, not seen through, and of the true size.
    sensor = np.array([-1.5, -1.5, 1.5])
    pts = [_face(rng, 0, -1, 0.005), _face(rng, 1, -1, 0.005), _face(rng, 2, 1, 0.005)]
    # the trail: 3 cm of the front face (x = 0.7) beyond its far edge y = 0.7, 10 cm high
    g = np.stack(np.meshgrid(np.arange(0.705, 0.731, 0.005), np.arange(0.2, 0.301, 0.005)), -1).reshape(-1, 2)
    trail = np.column_stack([np.full(len(g), CENTRE[0] - SIZE[0] / 2), g])
    pts[0] = np.vstack([pts[0], trail + rng.normal(0, 0.001, trail.shape)])
    # a wall far behind, seen past the true back edge (rays through x = 0.715, y = 0.705)
    target = np.column_stack([np.full(20, 0.715), np.full(20, 0.705), np.linspace(0.05, 0.55, 20)])
    wall = sensor + 1.5 * (target - sensor)
    scan = np.vstack(pts + [wall])
    full = box_from_faces(_fitted(pts, sensor), pts)
    assert seen_through(full, wall, sensor, 0.015) >= SEE_THROUGH_RAYS  # the deepened box
    boxes, _ = assemble_boxes(_fitted(pts, sensor), lambda i: pts[i], scan, sensor, first_id=0)
    assert len(boxes) == 1
    local_size = np.abs(boxes[0].rotation.T) @ boxes[0].size
    assert np.allclose(local_size, SIZE, atol=0.01)
