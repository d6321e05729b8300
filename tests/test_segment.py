"""Automatic segmentation against the ground truth of simulated scenes and analytic clouds."""

import math

import numpy as np
import pytest

from fixtures.metrics import adjusted_rand_index
from worldmodel.fit.geometric import local_step, refit_shape, residual_jacobian, signed_residual
from worldmodel.preprocess import preprocess
from worldmodel.scan import Scan
from worldmodel.segment import (
    KINDS,
    DetectedShape,
    Segmentation,
    SegmentParams,
    detected_primitive,
    region_grow,
    segment_scan,
)

# ---- helpers: compare a segmentation with ground truth ----------------------------------

def _angle_deg(u, v) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(u, v))))))


def match_surfaces(sim, seg: Segmentation, min_points: int):
    """For every ground-truth surface with at least ``min_points`` points: the segment
    holding most of them, its IoU and its detected shape."""
    out = {}
    for k, _surf in enumerate(sim.surfaces):
        on = sim.labels == k
        if on.sum() < min_points:
            continue
        ids, counts = np.unique(seg.labels[on], return_counts=True)
        keep = ids >= 0
        if not np.any(keep):
            out[k] = (None, 0.0, None)
            continue
        s = int(ids[keep][np.argmax(counts[keep])])
        iou = np.sum(on & (seg.labels == s)) / np.sum(on | (seg.labels == s))
        out[k] = (s, float(iou), seg.shapes.get(s))
    return out


def check_shape(surf, shape: DetectedShape) -> None:
    """The issue's tolerances: planes 2 deg and 1 cm, cylinders and spheres 5 % radius and
    3 deg axis, cones 3 deg axis and 2 deg half-angle."""
    assert shape is not None and shape.kind == surf.type, (surf.type, shape)
    p = shape.params
    if surf.type == "plane":
        assert _angle_deg(p[:3], surf.normal) < 2.0
        assert abs(surf.polygon.mean(axis=0) @ p[:3] - p[3]) < 0.01
    elif surf.type == "cylinder":
        assert abs(p[6] - surf.radius) < 0.05 * surf.radius
        assert _angle_deg(p[3:6], surf.axis) < 3.0
        v = surf.center - p[:3]
        assert np.linalg.norm(v - (v @ p[3:6]) * p[3:6]) < 0.05 * surf.radius + 0.005
    elif surf.type == "sphere":
        assert abs(p[3] - surf.radius) < 0.05 * surf.radius
        assert np.linalg.norm(p[:3] - surf.center) < 0.05 * surf.radius
    elif surf.type == "cone":
        assert _angle_deg(p[3:6], surf.axis) < 3.0
        assert abs(p[6] - surf.half_angle) < math.radians(2.0)


def spurious(sim, seg: Segmentation) -> list[int]:
    """Segments that are no ground-truth surface's best segment: mostly off every surface
    (rough remainder, outliers) or a second piece of a surface."""
    out = []
    for s in seg.kinds:
        sel = seg.labels == s
        ids, counts = np.unique(sim.labels[sel], return_counts=True)
        k = int(ids[np.argmax(counts)])
        if k < 0:
            out.append(s)
            continue
        on = sim.labels == k
        segs, c2 = np.unique(seg.labels[on], return_counts=True)
        keep = segs >= 0
        if int(segs[keep][np.argmax(c2[keep])]) != s:
            out.append(s)
    return out


def within(sim, seg: Segmentation, tol: float = 0.01) -> float:
    """Share of the points on ground-truth primitives that are in a detected primitive and
    within ``tol`` of it."""
    d = np.full(len(seg.labels), np.inf)
    for s, shape in seg.shapes.items():
        sel = seg.labels == s
        d[sel] = np.abs(signed_residual(shape.kind, shape.params, sim.points[sel]))
    on = sim.labels >= 0
    return float(np.mean(d[on] < tol))


def within_quadrics(sim, seg: Segmentation, tol: float = 0.01) -> float:
    """As :func:`within`, with segments of kind None measured by a general quadric fitted
    to them (Sampson distance): what the fitting core has to work with."""
    from worldmodel.fit import fit_quadric

    d = np.full(len(seg.labels), np.inf)
    for s, kind in seg.kinds.items():
        sel = seg.labels == s
        if kind is not None:
            shape = seg.shapes[s]
            d[sel] = np.abs(signed_residual(shape.kind, shape.params, sim.points[sel]))
        else:
            d[sel] = fit_quadric(sim.points[sel], select=False).to_primitive(general=True).distance(sim.points[sel])
    on = sim.labels >= 0
    return float(np.mean(d[on] < tol))


def check_contract(seg: Segmentation, n: int) -> None:
    assert seg.labels.shape == (n,) and seg.labels.dtype == np.int64
    assert seg.labels.min() >= -1
    assert set(np.unique(seg.labels[seg.labels >= 0]).tolist()) == set(seg.kinds)
    assert all(k in KINDS or k is None for k in seg.kinds.values())
    assert all(seg.kinds[s] == shape.kind for s, shape in seg.shapes.items())


# ---- simulated scenes -------------------------------------------------------------------

@pytest.fixture(scope="module")
def corner():
    from fixtures.scenes import load_scene

    sim = load_scene("corner")
    return sim, segment_scan(sim.scan, seed=0)


def test_corner_every_surface_found_with_its_type_and_accuracy(corner):
    sim, seg = corner
    check_contract(seg, len(sim.points))
    matched = match_surfaces(sim, seg, min_points=150)
    # floor, two walls, the drum's side and top, the box's two visible sides and top
    assert len(matched) == 8
    for k, (s, iou, shape) in matched.items():
        assert s is not None, f"surface {k} missing"
        assert iou > 0.9, (k, iou)
        check_shape(sim.surfaces[k], shape)
    segments = {s for s, _, _ in matched.values()}
    assert len(segments) == len(matched)  # one segment per surface
    assert len(spurious(sim, seg)) <= 2
    assert within(sim, seg) >= 0.95
    assert np.mean(seg.labels[sim.outliers] < 0) >= 0.9
    assert adjusted_rand_index(seg.labels, sim.labels) > 0.95


def test_corner_is_deterministic_for_a_seed_and_stable_across_seeds(corner):
    sim, seg = corner
    again = segment_scan(sim.scan, seed=0)
    assert np.array_equal(again.labels, seg.labels)
    other = segment_scan(sim.scan, seed=7)
    assert adjusted_rand_index(other.labels, seg.labels) > 0.95


def test_bowl_vermiculite_stays_unmodeled_and_the_primitives_are_found():
    from fixtures.scenes import load_scene

    sim = load_scene("bowl")
    seg = segment_scan(sim.scan, seed=0)
    check_contract(seg, len(sim.points))
    matched = match_surfaces(sim, seg, min_points=500)
    # floor, the bowl's wall, the lying cylinder, the two plates' tops
    assert len(matched) == 5
    for k, (s, iou, shape) in matched.items():
        assert s is not None and iou > 0.8, (k, iou)
        check_shape(sim.surfaces[k], shape)
    assert len(spurious(sim, seg)) <= 2
    rough = (sim.labels < 0) & ~sim.outliers
    assert np.mean(seg.labels[rough] < 0) > 0.9  # the vermiculite is reported, not forced
    assert within(sim, seg) >= 0.95


def test_pipe_rack_pipes_are_cylinders_and_pieces_of_one_pipe_are_one_segment():
    from fixtures.scenes import load_scene

    sim = load_scene("pipe_rack")
    seg = segment_scan(sim.scan, seed=0)
    check_contract(seg, len(sim.points))
    matched = match_surfaces(sim, seg, min_points=800)
    pipes = [k for k in matched if sim.surfaces[k].type == "cylinder"]
    # all six, the 3 cm pipe too: 3-4 grid cells across, too thin for its normals
    assert len(pipes) == 6
    assert min(sim.surfaces[k].radius for k in pipes) == pytest.approx(0.03)
    for k, (s, iou, shape) in matched.items():
        # coplanar faces of two posts may share one plane; pipes are one segment each
        assert s is not None and np.mean(seg.labels[sim.labels == k] == s) > 0.9, k
        assert sim.surfaces[k].type != "cylinder" or iou > 0.9, (k, iou)
        check_shape(sim.surfaces[k], shape)
    # the beams of the rack split the pipes in the image: still one segment each, the
    # short ends beyond the left posts (each below the minimum support) included
    for k in pipes:
        on = sim.labels == k
        mine = on & (seg.labels == matched[k][0])
        assert np.mean(seg.labels[on] == matched[k][0]) > 0.98
        x, xs = sim.points[on][:, 0], sim.points[mine][:, 0]
        assert xs.min() < x.min() + 0.05 and xs.max() > x.max() - 0.05
    assert len(spurious(sim, seg)) <= 2
    assert within(sim, seg) >= 0.95


def test_pipe_rack_post_faces_cut_up_by_the_pipes_are_still_planes():
    # The left rear post's front face (y = 0.51) and inner face (x = -1.16): the pipes in
    # front cut them into pieces each below the minimum support; together they are planes.
    from fixtures.scenes import load_scene

    sim = load_scene("pipe_rack")
    seg = segment_scan(sim.scan, seed=0)
    front, inner = sim.surfaces[10], sim.surfaces[7]
    assert front.type == inner.type == "plane"
    assert abs(front.normal[1]) > 0.99 and abs(inner.normal[0]) > 0.99
    for k in (7, 10):
        on = sim.labels == k
        s = int(np.bincount(seg.labels[on][seg.labels[on] >= 0]).argmax())
        assert seg.kinds[s] == "plane"
        assert np.mean(seg.labels[on] == s) > 0.6
        check_shape(sim.surfaces[k], seg.shapes[s])


def test_quadric_zoo_primitives_found_and_other_quadrics_left_whole_to_the_fitting_core():
    from fixtures.scenes import load_scene

    sim = load_scene("quadric_zoo")
    seg = segment_scan(sim.scan, seed=0)
    check_contract(seg, len(sim.points))
    matched = match_surfaces(sim, seg, min_points=300)
    assert len(matched) == 15 and all(s is not None for s, _, _ in matched.values())
    kinds = sim.info["kinds"]
    for k, (s, iou, shape) in matched.items():
        surf = sim.surfaces[k]
        if surf.type in ("sphere", "cylinder", "cone", "plane"):
            assert iou > 0.9, (k, surf.type, iou)
            check_shape(surf, shape)
        elif "planes" not in kinds[k]:
            # one segment for the fitting core (the two-plane classes are two planes)
            assert iou > 0.75, (kinds[k], iou)
            assert seg.kinds[s] in (None, "sphere", "cylinder"), (kinds[k], seg.kinds[s])
    none = {kinds[k] for k, (s, _, _) in matched.items() if seg.kinds[s] is None}
    # no primitive of the detector explains these: each is one whole quadric segment
    assert {"elliptic_paraboloid", "hyperbolic_paraboloid", "elliptic_cone"} <= none
    # the elliptic cone's two nappes (apart at the apex, where normals fail) are one segment
    cone = kinds.index("elliptic_cone")
    assert np.mean(seg.labels[sim.labels == cone] == matched[cone][0]) > 0.8
    # the second plane of each two-plane class is the only other segment
    extra = spurious(sim, seg)
    assert len(extra) <= 2
    for s in extra:
        assert seg.kinds[s] == "plane"
        assert "planes" in kinds[int(np.bincount(sim.labels[seg.labels == s][sim.labels[seg.labels == s] >= 0]).argmax())]
    assert within_quadrics(sim, seg) >= 0.95


@pytest.mark.parametrize("scene", ["corner", "bowl", "pipe_rack", "quadric_zoo"])
@pytest.mark.parametrize("scan_seed", [3, 4])
def test_every_scene_meets_the_issue_criteria_for_other_scans(scene, scan_seed):
    """The issue's criteria on fresh noise, dropouts and outliers (other scan seeds than
    the tests above): every primitive surface found with its type and tolerances, at
    most two spurious segments, >= 95 % of the surface points within 1 cm, gross
    outliers unmodeled."""
    from fixtures.scenes import load_scene

    sim = load_scene(scene, seed=scan_seed)
    seg = segment_scan(sim.scan, seed=0)
    for k, (s, _iou, shape) in match_surfaces(sim, seg, min_points=300).items():
        surf = sim.surfaces[k]
        if surf.type in ("plane", "sphere", "cylinder", "cone"):
            assert s is not None and np.mean(seg.labels[sim.labels == k] == s) > 0.8, (k, surf.type)
            check_shape(surf, shape)
    assert len(spurious(sim, seg)) <= 2
    assert (within_quadrics if scene == "quadric_zoo" else within)(sim, seg) >= 0.95
    assert np.all(seg.labels[sim.outliers] < 0)


# ---- analytic clouds (no grid) ----------------------------------------------------------

def _four_shapes(rng, noise=0.002, n=4000):
    parts, labels = [], []
    xy = rng.uniform(-1, 1, (n, 2))
    parts.append(np.column_stack([xy, np.zeros(n)]))
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v[:, 2] = np.abs(v[:, 2])
    parts.append(np.array([0.4, 0.4, 0.5]) + 0.3 * v)
    t, a = rng.uniform(-0.5, 0.5, n), rng.uniform(0, 2 * np.pi, n)
    parts.append(np.column_stack([t, -0.5 + 0.2 * np.cos(a), 0.5 + 0.2 * np.sin(a)]))
    h, a = np.sqrt(rng.uniform(0.04, 0.64, n)), rng.uniform(0, 2 * np.pi, n)
    r = h * math.tan(math.radians(25))
    parts.append(np.column_stack([-0.5 + r * np.cos(a), 0.5 + r * np.sin(a), 1.2 - h]))
    for i in range(4):
        labels.append(np.full(n, i))
    pts = np.concatenate(parts) + rng.normal(size=(4 * n, 3)) * noise
    far = rng.uniform(-1, 1.3, (150, 3))
    return np.vstack([pts, far]), np.concatenate(labels + [np.full(150, -1)])


def test_unorganized_cloud_plane_sphere_cylinder_cone(rng):
    pts, truth = _four_shapes(rng)
    scan = Scan(points=pts, viewpoint=[0, 0, 5, 1, 0, 0, 0])
    seg = segment_scan(scan, seed=1)
    check_contract(seg, len(pts))
    expect = {0: ("plane", np.array([0, 0, 1.0, 0])), 1: ("sphere", np.array([0.4, 0.4, 0.5, 0.3])),
              2: ("cylinder", 0.2), 3: ("cone", math.radians(25))}
    for k, (kind, ref) in expect.items():
        ids, counts = np.unique(seg.labels[truth == k], return_counts=True)
        s = int(ids[np.argmax(counts)])
        assert s >= 0 and counts.max() > 0.9 * np.sum(truth == k)
        shape = seg.shapes[s]
        assert shape.kind == kind
        if kind == "plane":
            assert _angle_deg(shape.params[:3], ref[:3]) < 1.0 and abs(shape.params[3]) < 0.005
        elif kind == "sphere":
            assert np.allclose(shape.params, ref, atol=0.01)
        elif kind == "cylinder":
            assert abs(shape.params[6] - ref) < 0.01 and _angle_deg(shape.params[3:6], [1, 0, 0]) < 2
        else:
            assert abs(shape.params[6] - ref) < math.radians(2) and _angle_deg(shape.params[3:6], [0, 0, 1]) < 2
            assert np.linalg.norm(shape.params[:3] - [-0.5, 0.5, 1.2]) < 0.03
    assert np.mean(seg.labels[truth < 0] < 0) > 0.8


def test_voxel_downsampling_labels_every_point(rng):
    pts, truth = _four_shapes(rng, n=3000)
    scan = Scan(points=pts, viewpoint=[0, 0, 5, 1, 0, 0, 0])
    seg = segment_scan(scan, seed=0, params=SegmentParams(voxel=0.03))
    check_contract(seg, len(pts))
    for k in range(4):
        ids, counts = np.unique(seg.labels[truth == k], return_counts=True)
        assert ids[np.argmax(counts)] >= 0 and counts.max() > 0.85 * np.sum(truth == k)


def test_region_growing_splits_at_a_crease(rng):
    # two planes at 90 degrees (an L profile), sampled densely and without a grid
    n = 3000
    a = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0, 1, n), np.zeros(n)])
    b = np.column_stack([rng.uniform(0, 1, n), np.zeros(n), rng.uniform(0.02, 1, n)])
    scan = Scan(points=np.vstack([a, b]), viewpoint=[0.5, 2, 2, 1, 0, 0, 0])
    regions = region_grow(scan, preprocess(scan), min_points=100)
    ra, rb = regions[:n], regions[n:]
    top_a = np.bincount(ra[ra >= 0]).argmax()
    top_b = np.bincount(rb[rb >= 0]).argmax()
    assert top_a != top_b
    assert np.mean(ra == top_a) > 0.8 and np.mean(rb == top_b) > 0.8


def test_detected_primitive_bounds_the_shape():
    pts = np.column_stack([np.cos(np.linspace(0, 3, 200)) * 0.3, np.sin(np.linspace(0, 3, 200)) * 0.3,
                           np.linspace(-0.2, 0.4, 200)])
    shape = DetectedShape("cylinder", np.array([0, 0, 0, 0, 0, 1.0, 0.3]), 200, 0.0)
    prim = detected_primitive(shape, pts, id=4)
    assert prim.type == "cylinder" and prim.id == 4 and prim.inliers == 200
    assert prim.height == pytest.approx(0.6) and prim.center[2] == pytest.approx(0.1)
    assert prim.rms < 1e-12


def test_empty_scan_and_bad_options():
    empty = segment_scan(Scan(points=np.zeros((0, 3))))
    assert empty.labels.shape == (0,) and empty.kinds == {}
    # out-of-range parameters are the caller's mistake, caught when the parameters are made
    for bad, match in [(dict(kinds=("torus",)), "kinds must be a non-empty subset"),
                       (dict(p_miss=1.5), "p_miss must be in"), (dict(normal_angle=2.0), "normal_angle must be in"),
                       (dict(epsilon=-0.01), "epsilon must be positive"),
                       (dict(min_points=2), "min_points must be at least 3"), (dict(gap=-1), "gap must be >= 0")]:
        with pytest.raises(ValueError, match=match):
            SegmentParams(**bad)


@pytest.mark.parametrize("kind, params", [
    ("sphere", [0.1, 0.2, 0.3, 1.2]),
    ("cylinder", [0.1, 0.2, 0.3, 0.6, 0.0, 0.8, 0.7]),
    ("cone", [0.1, -0.2, 0.3, 0.0, 0.6, 0.8, 0.4]),
])
def test_refit_jacobian_matches_finite_differences_and_recovers_the_shape(rng, kind, params):
    params = np.array(params, float)
    pts = rng.normal(size=(60, 3))
    r, jac = residual_jacobian(kind, params, pts)
    assert np.allclose(r, signed_residual(kind, params, pts))
    for k in range(jac.shape[1]):
        d = np.zeros(jac.shape[1])
        d[k] = 1e-7
        num = (signed_residual(kind, local_step(kind, params, d), pts)
               - signed_residual(kind, local_step(kind, params, -d), pts)) / 2e-7
        assert np.allclose(jac[:, k], num, atol=1e-6), (kind, k)
    # points on the true shape, a perturbed start: the refit lands on the truth
    if kind == "sphere":
        dirs = rng.normal(size=(400, 3))
        surf = params[:3] + params[3] * dirs / np.linalg.norm(dirs, axis=1)[:, None]
    else:
        a = params[3:6] = params[3:6] / np.linalg.norm(params[3:6])
        u = np.cross(a, [1.0, 0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(a, u)
        t = rng.uniform(0, 2 * np.pi, 400)
        h = rng.uniform(0.3, 1.5, 400)
        rad = np.full(400, params[6]) if kind == "cylinder" else h * np.tan(params[6])
        surf = params[:3] + np.outer(h, a) + rad[:, None] * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))
    start = local_step(kind, params, 0.05 * np.ones(jac.shape[1]))
    fit = refit_shape(kind, start, surf, iters=30)
    assert np.max(np.abs(signed_residual(kind, fit, surf))) < 1e-6


# ---- coplanar patches: one surface cut by an occluder, or two surfaces apart ------------

def _floor_scene(seed: int, objects: str):
    from fixtures.scanner import look_at, rectangle, simulate_scan
    from worldmodel.primitives import Box, Plane

    floor = Plane(normal=[0, 0, 1.0], offset=0.0,
                  polygon=rectangle(np.array([2.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 1.5, 1.5))
    if objects == "two boxes":  # two boxes of one height, 30 cm apart: floor seen between their tops
        objs = [floor, Box(center=[2.0, -0.35, 0.2], size=[0.4, 0.4, 0.4]),
                Box(center=[2.0, 0.35, 0.2], size=[0.4, 0.4, 0.4])]
    else:  # a beam across the view hides a band of the floor: a near and a far piece
        objs = [floor, Box(center=[1.4, 0.0, 0.8], size=[0.15, 4.0, 0.15])]
    pose = look_at([0.0, 0.0, 1.6], [2.0, 0.0, 0.0])
    return simulate_scan(objs, pose, (120, 160), (math.radians(70), math.radians(55)), noise_sigma=0.002,
                         seed=seed)


def _segment_of(sim, seg, k: int) -> tuple[int, float]:
    ids, counts = np.unique(seg.labels[sim.labels == k], return_counts=True)
    return int(ids[np.argmax(counts)]), float(counts.max() / np.sum(sim.labels == k))


@pytest.mark.parametrize("grid", [True, False], ids=["organized", "unorganized"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coplanar_patches_merge_across_an_occluder_not_across_seen_free_space(seed, grid):
    for objects in ("two boxes", "beam"):
        sim = _floor_scene(seed, objects)
        scan = sim.scan if grid else Scan(points=sim.scan.points, viewpoint=sim.scan.viewpoint)
        seg = segment_scan(scan, seed=seed)
        tops = [k for k, s in enumerate(sim.surfaces) if s.normal[2] > 0.9 and k > 0 and np.sum(sim.labels == k) > 100]
        if objects == "two boxes":
            # the tops were one plane before (merged however far apart): now one segment
            # each, holding >= 97 % of it (worst over seeds 0-2 and both topologies: 97.1 %)
            assert len(tops) == 2
            (s1, share1), (s2, share2) = (_segment_of(sim, seg, k) for k in tops)
            assert s1 >= 0 and s2 >= 0 and s1 != s2 and min(share1, share2) > 0.95
        else:
            # the floor really is two pieces 70 cm apart in the scan ...
            x = np.sort(sim.scan.points[sim.labels == 0, 0])
            assert np.max(np.diff(x)) > 0.7
            # ... and one plane holds >= 96.6 % of it (worst over seeds and topologies)
            s, share = _segment_of(sim, seg, 0)
            assert s >= 0 and share > 0.95 and seg.shapes[s].kind == "plane"


@pytest.mark.parametrize("seed", range(3))
def test_cells_meet_against_brute_force_distances(seed):
    from worldmodel.segment.merges import _cells_meet

    rng = np.random.default_rng(seed)
    for _ in range(40):
        a = rng.random((int(rng.integers(1, 60)), 3))
        b = rng.random((int(rng.integers(1, 60)), 3)) + rng.random(3) * rng.choice([0.2, 1.0, 3.0])
        cell = float(rng.uniform(0.02, 0.3))
        gap = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
        meet = _cells_meet(a, b, cell)
        if gap < cell:
            assert meet
        elif gap > 2 * math.sqrt(3) * cell:
            assert not meet
