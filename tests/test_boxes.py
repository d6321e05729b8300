"""Solids from faces: 2 or 3 visible faces of a box (and not a room's corner, nor a box's
side and the floor) become one box matching the true one; a box the sensor saw through is
refused."""

import numpy as np
import pytest

from worldmodel.fit.boxes import SEE_THROUGH_RAYS, assemble_boxes, seen_through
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
