"""As-built regularisation against ground truth: exact relations after snapping, rms guard."""

import math

import numpy as np
import pytest
from seeding import sweep

from fixtures.scenes import load_scene
from worldmodel.build import build_model
from worldmodel.fit.regularize import regularize
from worldmodel.primitives import Plane


def _plane_points(rng, normal, offset, n=400, noise=0.002):
    from worldmodel.primitives import orthonormal_frame

    f = orthonormal_frame(normal)
    uv = rng.uniform(-1, 1, (n, 2))
    return (uv @ f[:, :2].T) + np.outer(offset + rng.normal(0, noise, n), normal)


def _tilted(normal, deg, about):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(math.radians(deg) * np.asarray(about, float)).apply(normal)


def _ls_plane(k, pts):
    """The least-squares plane of the points (as the fitting core gives it)."""
    c = pts.mean(axis=0)
    n = np.linalg.svd(pts - c)[2][-1]
    r = (pts - c) @ n
    return Plane(id=k, normal=n, offset=float(c @ n), inliers=len(pts), rms=float(np.sqrt(np.mean(r * r))))


def _angle(a, b):
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


def _room_with_a_strip_and_a_ramp(rng):
    """A floor, a large wall, a narrow noisy wall strip (3 cm tall: its normal is uncertain
    by about 2.5 degrees across) and a ramp truly tilted 2.5 degrees from the floor, scanned
    with little noise (its normal is certain)."""
    def sample(n, u, v, w, noise):
        return np.column_stack([rng.uniform(*u, n), rng.uniform(*v, n), rng.uniform(*w, n)]), rng.normal(0, noise, n)

    floor, e = sample(600, (-1, 1), (-1, 1), (0, 0), 0.002)
    floor[:, 2] += e
    wall, e = sample(400, (-1, 1), (0, 0), (0, 1), 0.002)  # y = 0
    wall[:, 1] += e
    strip, e = sample(60, (0, 0), (-1, 1), (0, 0.03), 0.003)  # x = 0
    strip[:, 0] += e
    ramp_n = _tilted([0, 0, 1.0], 2.5, [1, 0, 0])
    ramp = _plane_points(rng, ramp_n, 3.0, noise=1e-4)
    truth = [np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), ramp_n]
    return [floor, wall, strip, ramp], truth


def test_a_noisy_strip_joins_the_frame_by_its_own_uncertainty_and_a_true_tilt_is_kept():
    # seeds 0-9 (WORLDMODEL_TEST_SEED_OFFSET sweep): the strip's fit is 0.65-4.1 degrees off
    # (its standard error 2.2-3.1 deg, tolerance 6.5-9.2 deg; the former fixed 1-degree
    # tolerance left 7 of the 10 out); after, every plane is at most 0.023 deg from the truth (the
    # frame comes from the floor and the large wall, 0.01-0.03 deg certain; bound 0.1); rms
    # growth at most 3.0 % (guard 10 %)
    rng = np.random.default_rng(sweep(31))
    pts, truth = _room_with_a_strip_and_a_ramp(rng)
    prims = [_ls_plane(k, p) for k, p in enumerate(pts)]
    ids = np.repeat(np.arange(4), [len(p) for p in pts])
    out, snaps = regularize(prims, np.vstack(pts), ids)
    by_id = {s.id: s for s in snaps}
    n = np.array([p.normal for p in out[:3]])
    np.testing.assert_allclose(np.abs(n @ n.T), np.eye(3), atol=1e-12)  # an exact frame
    for k in range(3):
        assert by_id[k].kept and by_id[k].relation.startswith("frame-")
        assert _angle(out[k].normal, truth[k]) < 0.1
        assert by_id[k].rms_after <= 1.1 * by_id[k].rms_before
    # the strip's reported uncertainty is its own (degrees across its 3 cm), the floor's tiny
    assert 1.0 < by_id[2].sigma_deg < 5.0 and by_id[0].sigma_deg < 0.05
    assert by_id[2].tolerance_deg > 3 * by_id[2].sigma_deg * 0.9
    # the ramp is certain and 2.5 degrees off the floor: never moved onto it (it is truly
    # orthogonal to the strip, and may join that relation: it then moves <= 0.02 deg)
    assert abs(_angle(out[3].normal, out[0].normal) - 2.5) < 0.05
    assert _angle(out[3].normal, prims[3].normal) < 0.05
    assert by_id[3].relation.split("+")[0] in ("none", "orthogonal")


def test_direction_covariance_predicts_the_spread_of_fitted_directions():
    # Monte Carlo over 200 noisy strips (plane) and 100 noisy 200-degree pipe arcs (cylinder,
    # fitted by the fitting core): the mean squared error over predicted variance of the
    # direction, per tangent component, is 1 for a calibrated covariance (the angular error
    # of the previous estimate, rms / (sqrt(n) x the longest spread), gave 10-30 x the
    # variance on the rack's post faces). The cylinder's 300 points also get the patch
    # jackknife, taken where larger, so it errs on the safe side. Seeds 0-9 (sweep): plane
    # 1.00-1.20, cylinder 0.71-1.09; bounds 0.55-1.5.
    from worldmodel.fit.regularize import direction_covariance
    from worldmodel.fit.select import fit_segment
    from worldmodel.primitives import Cylinder

    rng = np.random.default_rng(sweep(7))
    z = []
    for _ in range(200):
        p = np.column_stack([rng.uniform(-1, 1, 80), rng.uniform(-0.02, 0.02, 80), rng.normal(0, 0.003, 80)])
        f = _ls_plane(0, p)
        c = direction_covariance(f, p)
        d = f.normal if f.normal[2] > 0 else -f.normal
        z.append([(d[j]) ** 2 / c[j, j] for j in (0, 1)])
    zp = np.mean(z)
    z = []
    for _ in range(100):
        t = rng.uniform(-math.radians(100), math.radians(100), 300)
        h = rng.uniform(-0.3, 0.3, 300)
        r = 0.1 + rng.normal(0, 0.002, 300)
        p = np.column_stack([r * np.cos(t), r * np.sin(t), h])
        f = fit_segment(p, kind="cylinder", seed=0)
        assert isinstance(f, Cylinder)
        c = direction_covariance(f, p)
        d = f.axis if f.axis[2] > 0 else -f.axis
        z.append([(d[j]) ** 2 / c[j, j] for j in (0, 1)])
    zc = np.mean(z)
    assert 0.55 < zp < 1.5 and 0.55 < zc < 1.5, (zp, zc)


def test_corner_scene_pairs_become_exact_and_rms_barely_grows():
    # benchmarks/regularize.py seeds 0-2: plane/axis pairs of the truth 0.025-0.039 deg off
    # before, < 1e-6 deg after; rms growth <= 0.4 % (the guard allows 10 %).
    sim = load_scene("corner", sweep(0))
    truth = {s.id: s for s in sim.surfaces}
    before = build_model(sim.scan, sim.labels, regularize=False)
    after = build_model(sim.scan, sim.labels)
    assert "regularization" not in before.stats
    reg = after.stats["regularization"]
    rb = {p.id: p for p in before.primitives}
    worst_before = worst_after = 0.0
    dirs = [p for p in after.primitives if p.type in ("plane", "cylinder") and truth[p.id].type == p.type]
    for i, a in enumerate(dirs):
        for b in dirs[i + 1:]:
            da = [q.normal if q.type == "plane" else q.axis for q in (a, b)]
            db = [q.normal if q.type == "plane" else q.axis for q in (rb[a.id], rb[b.id])]
            dt = [q.normal if q.type == "plane" else q.axis for q in (truth[a.id], truth[b.id])]
            ct = abs(float(dt[0] @ dt[1]))
            if 1e-12 < ct < 1 - 1e-12:
                continue
            ta = math.degrees(math.acos(min(ct, 1.0)))
            worst_after = max(worst_after, abs(math.degrees(math.acos(min(1.0, abs(float(da[0] @ da[1]))))) - ta))
            worst_before = max(worst_before, abs(math.degrees(math.acos(min(1.0, abs(float(db[0] @ db[1]))))) - ta))
    assert worst_before > 0.01  # independent fits are off
    assert worst_after < 0.001
    for p in (p for p in after.primitives if p.id in rb and p.source == "fit"):  # boxes, residuals: new ids
        assert p.rms <= 1.10 * rb[p.id].rms
        if str(p.id) in reg:
            assert reg[str(p.id)]["kept"] and reg[str(p.id)]["relation"] != "none"


def _elbow_with_pipes(rng, noise=0.002):
    """A 90-degree elbow (bend radius 0.3, tube 0.1, axis y, centre 0) between a pipe along x
    and one along z, each 1 m long, all round the tube."""
    big, small = 0.3, 0.1
    phi = rng.uniform(0, math.pi / 2, 300)  # about the elbow's axis, from +x toward +z
    th = rng.uniform(0, 2 * math.pi, 300)  # about the tube
    rad = np.column_stack([np.cos(phi), np.zeros(300), np.sin(phi)])
    tube = big * rad + small * (np.cos(th)[:, None] * rad + np.sin(th)[:, None] * np.array([0, 1.0, 0]))
    tube += rng.normal(0, noise, tube.shape)

    def pipe(axis, through, n=2000):
        from worldmodel.primitives import orthonormal_frame

        f = orthonormal_frame(np.asarray(axis, float))
        t = rng.uniform(0, 2 * math.pi, n)
        s = rng.uniform(-1.0, 0.0, n)
        p = np.asarray(through) + np.outer(s, f[:, 2]) + small * (np.outer(np.cos(t), f[:, 0]) + np.outer(np.sin(t), f[:, 1]))
        return p + rng.normal(0, noise, p.shape)

    return tube, pipe([1.0, 0, 0], [0, 0, big]), pipe([0, 0, 1.0], [big, 0, 0])


def test_an_elbow_moves_onto_its_pipes_plane_and_tangent_to_both():
    # seeds 0-9 (sweep): the torus's own fit is 0.5-3.5 mm off the true centre and up to
    # 1.05 % off the bend radius; on its two pipes (2000 points each) 0.10-1.46 mm, at most
    # 0.60 of its own error, and within 0.36 %, its rms 0.1-1.7 % above its own (guard
    # 10 %). Bounds: centre 2 mm and 0.8 x its own error; bend radius 0.5 %.
    from worldmodel.fit.select import fit_segment
    from worldmodel.primitives import Torus

    rng = np.random.default_rng(sweep(5))
    tube, pa, pb = _elbow_with_pipes(rng)
    prims = [replace_id(fit_segment(tube, kind="torus", seed=0), 0), replace_id(fit_segment(pa, kind="cylinder"), 1),
             replace_id(fit_segment(pb, kind="cylinder"), 2)]
    assert isinstance(prims[0], Torus)
    ids = np.repeat([0, 1, 2], [len(tube), len(pa), len(pb)])
    out, snaps = regularize(prims, np.vstack([tube, pa, pb]), ids)
    by_id = {s.id: s for s in snaps}
    assert by_id[0].relation.endswith("elbow") and by_id[0].kept
    before, after = np.linalg.norm(prims[0].center), np.linalg.norm(out[0].center)
    assert after < 2e-3 and after <= 0.8 * before, (before, after)
    assert abs(out[0].major_radius / 0.3 - 1) < 0.005
    assert out[0].rms <= 1.1 * prims[0].rms
    # tangent: the centre at the bend radius from both pipes' axes, in their plane
    for c in out[1:]:
        v = out[0].center - c.center
        np.testing.assert_allclose(np.linalg.norm(v - (v @ c.axis) * c.axis), out[0].major_radius, atol=1e-3)
        assert abs(float((c.center - out[0].center) @ out[0].axis)) < 1e-3


def replace_id(p, k):
    from dataclasses import replace

    return replace(p, id=k)


def _axis_line_gap(a, b):
    """Distance of cylinder b's axis point from a's axis line, and the angle of the axes."""
    d = b.center - a.center
    return float(np.linalg.norm(d - (d @ a.axis) * a.axis)), _angle(a.axis, b.axis)


def _off_truth(c, axis_point, half_length):
    """Largest distance of the cylinder's axis line from the true axis (along x) over the
    true pipe's length."""
    x = np.array([1.0, 0, 0])
    ends = [c.center + (s * half_length - c.center @ x) / (c.axis @ x) * c.axis for s in (-1, 1)]
    return max(float(np.linalg.norm((p - axis_point) - ((p - axis_point) @ x) * x)) for p in ends)


def test_two_runs_of_an_occluded_pipe_share_one_exact_axis_line():
    # fixtures/occluded.py: one pipe (r 8 cm) behind a post, 2.5 mm noise, its two runs
    # labelled apart. Scanner seeds 0-9: fitted apart the axis lines are 0.37-1.59 mm and
    # 0.007-0.051 deg apart; coaxial they are one line (< 1e-15 m, < 2e-6 deg) and the worse
    # run's axis is 0.20-0.81 mm from the truth, at most 0.76 x the worse run's own fit
    # (0.60-2.12 mm; bound 0.9 x); rms growth at most 2.1 % (guard 10 %).
    from fixtures.occluded import PIPE_AXIS_POINT, PIPE_RADIUS, occluded_pipe, split_pipe_labels
    from worldmodel.build import build_model_with_labels
    from worldmodel.primitives import Cylinder

    sim = occluded_pipe(seed=sweep(0))
    model, ids = build_model_with_labels(sim.scan, split_pipe_labels(sim), regularize=False, cover=False, boxes=False)
    fits = [p for p in model.primitives if p.source == "fit"]
    out, snaps = regularize(fits, sim.scan.points, ids)
    before = [p for p in fits if isinstance(p, Cylinder)]
    after = [p for p in out if isinstance(p, Cylinder)]
    assert len(before) == len(after) == 2
    gap_before = _axis_line_gap(*before)
    assert gap_before[0] > 1e-4 and gap_before[1] > 1e-3  # independent fits are off each other
    gap_after = _axis_line_gap(*after)
    assert gap_after[0] < 1e-9 and gap_after[1] < 1e-5
    assert after[0].radius == after[1].radius
    by_id = {s.id: s for s in snaps}
    for a, b in zip(after, before):
        s = by_id[a.id]
        assert s.kept and s.relation.endswith("+coaxial") and s.coaxial == tuple(c.id for c in after if c is not a)
        assert a.rms <= 1.1 * b.rms
    worst_before = max(_off_truth(c, PIPE_AXIS_POINT, 1.5) for c in before)
    worst_after = max(_off_truth(c, PIPE_AXIS_POINT, 1.5) for c in after)
    assert worst_after <= 0.9 * worst_before, (worst_before, worst_after)
    assert abs(after[0].radius / PIPE_RADIUS - 1) < 0.01


def test_parallel_pipes_a_third_of_a_radius_apart_stay_two_lines():
    # two noise-free-ish parallel runs of radius 0.1 whose axes are 3.5 cm apart (beyond the
    # largest coaxial tolerance, a quarter radius) and a third of one radius 0.12 on the first
    # one's line: none of them joins another as coaxial; they stay parallel (one direction)
    from worldmodel.primitives import Cylinder, orthonormal_frame

    rng = np.random.default_rng(sweep(3))

    def run(y, x0, radius, n=600):
        t = rng.uniform(0, 2 * math.pi, n)
        x = rng.uniform(x0, x0 + 1.0, n)
        p = np.column_stack([x, y + radius * np.cos(t), radius * np.sin(t)])
        return p + rng.normal(0, 5e-4, p.shape)

    pts = [run(0.0, -1.2, 0.1), run(0.035, 0.2, 0.1), run(0.0, 1.6, 0.12)]
    prims = []
    for k, (p, (y, r)) in enumerate(zip(pts, [(0.0, 0.1), (0.035, 0.1), (0.0, 0.12)])):
        f = orthonormal_frame(np.array([1.0, 0, 0]))
        res = np.linalg.norm((p - [0, y, 0]) @ f[:, :2], axis=1) - r
        prims.append(Cylinder(id=k, center=[p[:, 0].mean(), y, 0.0], axis=[1.0, 0, 0], radius=r, height=1.0,
                              inliers=len(p), rms=float(np.sqrt(np.mean(res**2))), max_residual=float(np.abs(res).max())))
    out, snaps = regularize(prims, np.vstack(pts), np.repeat([0, 1, 2], 600))
    assert not any("coaxial" in s.relation for s in snaps)
    assert abs(_axis_line_gap(out[0], out[1])[0] - 0.035) < 1e-3


def test_corner_outlines_close_onto_the_true_edges_where_the_scan_supports_them():
    # the corner scene (labels): floor, two walls and the box's faces meet along 8 edges
    # (14 sides ending at a line; the floor continues under the box's faces). Scanner seeds
    # 0-9: before, the worst side's outline is 0.34-0.44 m off its edge (the floor's outline
    # cuts across between the drum's and the box's shadows), after every side is on the
    # fitted line (< 1e-9 m) and the vertices put there are at most 0.4 mm from the true
    # line (bound 1.5 mm); no vertex ends further outside the true floor and walls than the
    # fits' own outlines did (+ 1 mm), and the shadows stay open (the floor's outline still
    # leaves out the box's shadow along the wall y = 0: 1.02-1.15 m of it; bound 0.5 m).
    from worldmodel.build import build_model_with_labels

    sim = load_scene("corner", sweep(2))
    model, ids = build_model_with_labels(sim.scan, sim.labels, regularize=False, cover=False, boxes=False)
    fits = [p for p in model.primitives if p.source == "fit"]
    out, snaps = regularize(fits, sim.scan.points, ids)
    truth = {s.id: s for s in sim.surfaces}
    by_id = {p.id: p for p in out}
    sides = [(s.id, o, b, a) for s in snaps for o, b, a in s.edges]
    pairs = {tuple(sorted((k, o))) for k, o, _, _ in sides}
    assert {(0, 1), (0, 2), (1, 2)} <= pairs and len(sides) >= 10
    assert max(abs(b) for _, _, b, _ in sides) > 0.1
    for k, o, _, a in sides:
        assert a is not None and abs(a) < 1e-9, (k, o, a)
        n1, n2 = truth[k].normal, truth[o].normal
        d = np.cross(n1, n2)
        d /= np.linalg.norm(d)
        x0 = np.linalg.solve(np.array([n1, n2, d]), [truth[k].offset, truth[o].offset, 0.0])
        p, q = by_id[k], by_id[o]
        v = p.polygon[np.abs(p.polygon @ q.normal - q.offset) < 1e-9] - x0
        assert len(v) >= 2
        assert np.linalg.norm(v - np.outer(v @ d, d), axis=1).max() < 1.5e-3

    def outside(poly, k):  # distance outside the true rectangle [0, 4] x [0, 4] (walls: height 2.6)
        lo, hi = np.zeros(3), np.array([4.0, 4.0, 2.6])
        axes = {0: [0, 1], 1: [1, 2], 2: [0, 2]}[k]
        return float(np.max(np.maximum(lo[axes] - poly[:, axes], poly[:, axes] - hi[axes]).clip(0)))

    before = {p.id: p for p in fits}
    for k in (0, 1, 2):
        assert outside(by_id[k].polygon, k) <= outside(before[k].polygon, k) + 1e-3
    # the box's shadow on the floor along the wall y = 0 (x from about 1 to 1.9 m) stays open
    floor, wall = by_id[0].polygon, by_id[2]
    on_wall = floor[np.abs(floor @ wall.normal - wall.offset) < 1e-9, 0]
    assert len(on_wall) >= 4
    runs = np.sort(on_wall)
    assert np.max(np.diff(runs)) > 0.5


def test_a_box_of_snapped_faces_is_held_to_the_rms_guard():
    # a box's two seen faces (1 m x 0.5 m front, 0.6 m x 0.5 m side, 1.5 mm noise). Faces
    # snapped to the true frame (offsets refitted) give a box within the guard of the box of
    # their own fits (seeds 0-9: 0.994-1.001 x its rms; bound 1.1 x), which is kept; one face
    # turned 3 degrees by a snap its partner did not follow gives a box of 8.2-8.6 x the rms
    # (bound 2 x): it is replaced by the box of the faces' own fits (its rotation 0.008-0.038
    # deg from the truth; bound 0.5 deg).
    from scipy.spatial.transform import Rotation

    from worldmodel.fit.boxes import box_from_faces
    from worldmodel.fit.plane import fit_plane
    from worldmodel.fit.regularize import guard_boxes

    rng = np.random.default_rng(sweep(11))
    g = np.column_stack([rng.uniform(0, 1, 800), rng.uniform(0, 0.5, 800)])
    front = np.column_stack([g[:, 0], rng.normal(0, 0.0015, 800), g[:, 1]])  # y = 0, seen from -y
    h = np.column_stack([rng.uniform(0, 0.6, 500), rng.uniform(0, 0.5, 500)])
    side = np.column_stack([rng.normal(0, 0.0015, 500), h[:, 0], h[:, 1]])  # x = 0, seen from -x
    eye = np.array([-2.0, -3.0, 1.0])
    own = [fit_plane(front, viewpoint=eye, id=0), fit_plane(side, viewpoint=eye, id=1)]
    pts = {0: front, 1: side}

    def snapped(face, pts_, normal):
        n = normal if normal @ face.normal >= 0 else -normal
        return face.with_fit(normal=n, offset=float(np.mean(pts_ @ n)))

    base = box_from_faces(own, [front, side], id=5)
    exact = [snapped(own[0], front, np.array([0, -1.0, 0])), snapped(own[1], side, np.array([-1.0, 0, 0]))]
    good = box_from_faces(exact, [front, side], id=5)
    turned = Rotation.from_rotvec(np.radians(3.0) * np.array([0, 0, 1.0])).apply([0, -1.0, 0])
    bad = box_from_faces([snapped(own[0], front, turned), own[1]], [front, side], id=5)
    assert good.rms <= 1.1 * base.rms and bad.rms > 2.0 * base.rms
    kept, replaced = guard_boxes([good, bad], [[0, 1], [0, 1]], own, pts.__getitem__, eye)
    assert kept is good
    assert replaced.id == 5 and replaced.rms == base.rms and replaced.margin is not None
    y = replaced.rotation.T @ np.array([0, 1.0, 0])
    assert math.degrees(math.acos(min(1.0, float(np.max(np.abs(y)))))) < 0.5


def _patch(rng, n, half, noise, normal=(0, 0, 1.0)):
    from worldmodel.primitives import orthonormal_frame

    normal = np.asarray(normal, float)
    f = orthonormal_frame(normal)
    uv = rng.uniform(-half, half, (n, 2))
    return uv @ f[:, :2].T + np.outer(rng.normal(0, noise, n), normal)


def test_the_noise_guard_accepts_a_small_faces_true_normal_that_the_rms_guard_refuses():
    # 300 patches of 9 and of 30 points (3 cm square, 2 mm noise): the least-squares fit
    # overfits its noise, so the true normal (offset refitted) grows the rms beyond the 10 %
    # guard on 55-62 % (9 points; bound 30 %) and 7-11 % (30 points) of them; the chi-square
    # test against the noise accepts the true normal on 97.7-100 % (its 99 % quantile; bound
    # 95 %) and refuses a normal 40 degrees off on 30 points, and the offset 5 mm off, on
    # 100 % (bound 95 %). Ranges over seeds 0-9 (sweep).
    from worldmodel.fit.regularize import noise_consistent

    rng = np.random.default_rng(sweep(17))
    sigma = 0.002
    z = np.array([0, 0, 1.0])
    tilted = _tilted(z, 40.0, [1.0, 0, 0])
    refused_by_rms, accepted, wrong_refused, shifted_refused = {9: 0, 30: 0}, {9: 0, 30: 0}, 0, 0
    trials = 300
    for n in (9, 30):
        for _ in range(trials):
            p = _patch(rng, n, 0.015, sigma)
            fit = _ls_plane(0, p)
            true = Plane(id=0, normal=z, offset=float(np.mean(p @ z)))
            r = p @ z - true.offset
            refused_by_rms[n] += float(np.sqrt(np.mean(r * r))) > 1.1 * fit.rms
            accepted[n] += noise_consistent(true, p, sigma)
            if n == 30:
                wrong_refused += not noise_consistent(Plane(id=0, normal=tilted, offset=float(np.mean(p @ tilted))), p, sigma)
                shifted_refused += not noise_consistent(Plane(id=0, normal=z, offset=true.offset + 0.005), p, sigma)
    assert refused_by_rms[9] > 0.3 * trials  # the rms guard refuses the truth this often
    assert accepted[9] >= 0.95 * trials and accepted[30] >= 0.95 * trials, accepted
    assert wrong_refused >= 0.95 * trials and shifted_refused >= 0.95 * trials, (wrong_refused, shifted_refused)


def test_the_noise_guard_snaps_a_tiny_post_face_exactly_and_keeps_a_true_tilt():
    # the room of the strip test with a 16-point post face (5 cm x 4 cm, 2 mm noise) truly
    # orthogonal to the floor and parallel to the large wall. guard="noise", seeds 0-9
    # (sweep): the post face joins the frame exactly in 9 (the rms guard refuses it in 2 of
    # those, its rms growing 17-25 % at the frame's normal), its rms after 0.55-1.06 sigma
    # (bound 2.5 sigma); in the tenth its own fit is already beyond the noise (1.42 sigma over
    # 16 points, past the chi-square's 99 % quantile) and the guard refuses it, as it must.
    # The ramp (2.5 degrees off) keeps its tilt (2.495-2.512 deg; bound 0.05 off).
    from worldmodel.fit.regularize import _NoiseModel, noise_consistent

    rng = np.random.default_rng(sweep(23))
    pts, truth = _room_with_a_strip_and_a_ramp(rng)
    post = _patch(rng, 16, 0.025, 0.002, np.array([0, 1.0, 0])) * [1, 1, 0.8] + [0.5, -0.4, 0.5]
    pts = pts + [post]
    prims = [_ls_plane(k, p) for k, p in enumerate(pts)]
    ids = np.repeat(np.arange(len(pts)), [len(p) for p in pts])
    out, snaps = regularize(prims, np.vstack(pts), ids, guard="noise")
    by_id = {s.id: s for s in snaps}
    if by_id[4].kept:
        assert by_id[4].relation != "none"
        for k in (0, 1):
            assert abs(abs(float(out[4].normal @ out[k].normal)) - (1.0 if k == 1 else 0.0)) < 1e-12
        assert out[4].rms < 2.5 * 0.002
    else:  # refused only where the noise model cannot explain even the face's own fit
        sigma = _NoiseModel.estimate(list(zip(prims, pts)), None).sigma
        assert not noise_consistent(prims[4], post, sigma)
    assert abs(_angle(out[3].normal, out[0].normal) - 2.5) < 0.05


def _leaning_box_scene(rng):
    """A floor and a wall (the frame), a box leaning 4 degrees on a wedge (its two visible
    faces truly orthogonal to each other, each 2.8 degrees off orthogonal to the floor: beyond
    the frame's 1-degree tolerance), and, 4 m away, a larger plane truly orthogonal to the
    box's first face (45 degrees to the floor) that touches neither face."""
    from scipy.spatial.transform import Rotation

    def patch(n, center, u, v, hu, hv, normal, noise):
        return (center + np.outer(rng.uniform(-hu, hu, n), u) + np.outer(rng.uniform(-hv, hv, n), v)
                + np.outer(rng.normal(0, noise, n), normal))

    x, y, z = np.eye(3)
    rot = (Rotation.from_rotvec(math.radians(20) * z)
           * Rotation.from_rotvec(math.radians(4.0) * np.array([1, -1, 0]) / math.sqrt(2))).as_matrix()
    bx, by, bz = rot.T
    c = np.array([0.2, 0.1, 0.15])
    nd = (by + bz) / np.linalg.norm(by + bz)
    pts = [patch(3000, np.zeros(3), x, y, 1.5, 1.5, z, 0.002),  # floor
           patch(300, c - 0.1 * bx, by, bz, 0.1, 0.1, bx, 0.001),  # the box's faces
           patch(300, c - 0.1 * by, bx, bz, 0.1, 0.1, by, 0.001),
           patch(900, np.array([-3.0, 3.0, 1.0]), bx, np.cross(nd, bx), 0.3, 0.3, nd, 0.001),  # far
           patch(1500, np.array([0, 1.5, 0.75]), x, z, 1.5, 0.75, y, 0.002)]  # wall
    return pts, [z, bx, by, nd, y]


def test_a_box_leaning_off_square_has_its_faces_made_exactly_orthogonal_to_each_other():
    # seeds 0-9 (and sweeps 1-4): the box's faces are 0.013-0.13 deg off orthogonal to each
    # other before, < 1e-15 after ("local-pair"); neither turns towards the floor (they are
    # 2.8 deg off its frame). Each face's error from the truth after is at most 0.006 deg
    # above the worse of the two before (the information-weighted split; bound 0.02), its rms
    # grows <= 0.2 % (bound 1 %). The far plane, orthogonal to the first face within 0.14 deg
    # but touching neither face, is no partner: it stays as fitted.
    rng = np.random.default_rng(sweep(31))
    pts, truth = _leaning_box_scene(rng)
    prims = [_ls_plane(k, p) for k, p in enumerate(pts)]
    ids = np.repeat(np.arange(len(pts)), [len(p) for p in pts])
    out, snaps = regularize(prims, np.vstack(pts), ids)
    by_id = {s.id: s for s in snaps}
    assert by_id[1].relation == by_id[2].relation == "local-pair"
    assert by_id[1].tolerance_deg >= 1.0
    assert abs(float(out[1].normal @ out[2].normal)) < 1e-12
    before = max(_angle(prims[k].normal, truth[k]) for k in (1, 2))
    assert max(_angle(out[k].normal, truth[k]) for k in (1, 2)) <= before + 0.02
    for k in (1, 2):
        assert abs(_angle(out[k].normal, truth[0]) - 90) > 2.0  # still leaning
        assert out[k].rms <= 1.01 * prims[k].rms
    assert by_id[3].relation == "none" and _angle(out[3].normal, prims[3].normal) < 1e-5


def test_the_noise_floor_makes_a_small_faces_tolerance_cover_its_true_normal():
    # 400 patches of 9 points (10 cm square, 2 mm noise): the fit's own residuals underrate
    # its noise (6 degrees of freedom, and overfitted), so its true normal lies within 3 of
    # its own standard deviations on only 92-94 % of them (seeds 0-4; bound 96 %); with the
    # scan's noise variance as the floor (guard="noise" passes it) on 99-100 % (bound 98 %),
    # and the floor never shrinks the covariance.
    from worldmodel.fit.regularize import direction_covariance

    rng = np.random.default_rng(sweep(37))
    sigma, z, trials = 0.002, np.array([0, 0, 1.0]), 400
    covered = {None: 0, sigma**2: 0}
    for _ in range(trials):
        p = _patch(rng, 9, 0.05, sigma)
        fit = _ls_plane(0, p)
        n = fit.normal if fit.normal @ z > 0 else -fit.normal
        u = (z - n) - ((z - n) @ n) * n
        u = u / np.linalg.norm(u)
        sd = {}
        for var in covered:
            c = direction_covariance(fit, p, noise_var=var, max_angle=90)
            sd[var] = math.sqrt(float(u @ c @ u))
            covered[var] += math.acos(min(1.0, float(n @ z))) <= 3 * sd[var]
        assert sd[sigma**2] >= sd[None] * (1 - 1e-12)
    assert covered[None] <= 0.96 * trials and covered[sigma**2] >= 0.98 * trials, covered


@pytest.mark.slow
def test_the_noise_guard_from_build_model_makes_the_rack_with_elbows_exact():
    # build_model(..., regularize_guard="noise") (worldmodel fit --regularize-guard noise) on
    # pipe_rack_elbows, labels, scanner seed 0 (benchmarks/regularize.py --guard noise, seeds
    # 0-2): every plane/axis pair the truth makes parallel or orthogonal is within 2e-6 deg
    # after (1.2-3.5 deg before; criterion 0.05 deg), where the default rms guard leaves
    # 1.38 deg on seed 0. A primitive of >= 100 points grows its rms by <= 3.5 % (bound 10 %);
    # a smaller one by <= 7.1 % over the larger of its own rms and the noise's expected rms
    # (bound 15 %).
    from worldmodel.build import build_model_with_labels
    from worldmodel.fit.regularize import _NoiseModel, expected_rms

    sim = load_scene("pipe_rack_elbows", 0)
    truth = {s.id: s for s in sim.surfaces}
    after, ids = build_model_with_labels(sim.scan, sim.labels, cover=False, boxes=False, regularize_guard="noise")
    snaps = after.stats["regularization"]
    dirs = {p.id: p.normal if isinstance(p, Plane) else p.axis for p in after.primitives
            if p.type in ("plane", "cylinder") and p.id in truth and truth[p.id].type == p.type}
    tdir = {k: truth[k].normal if truth[k].type == "plane" else truth[k].axis for k in dirs}
    worst, pairs = 0.0, 0
    keys = sorted(dirs)
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            ct = abs(float(tdir[a] @ tdir[b]))
            if ct > 1 - 1e-12 or ct < 1e-12:
                pairs += 1
                worst = max(worst, abs(_angle(dirs[a], dirs[b]) - (0.0 if ct > 0.5 else 90.0)))
    assert pairs > 100 and worst < 1e-4, (pairs, worst)
    own = {}
    for p in after.primitives:
        q = sim.scan.points[ids == p.id]
        own[p.id] = q[p.distance(q) <= p.max_residual * (1 + 1e-9) + 1e-12] if p.max_residual else q
    vp = sim.scan.viewpoint[:3]
    planes = [(p, own[p.id]) for p in after.primitives if p.type == "plane"]
    sigma = _NoiseModel.estimate(planes, vp).sigma
    for p in after.primitives:
        s = snaps.get(str(p.id))
        if s is None or not s["rms_before"]:
            continue
        if len(own[p.id]) >= 100:
            assert p.rms <= 1.10 * s["rms_before"], p.id
        else:
            assert p.rms <= 1.15 * max(s["rms_before"], expected_rms(p, own[p.id], sigma, vp)), p.id


def test_worldmodel_fit_takes_the_regularize_guard(tmp_path):
    # the CLI reaches the guard: a floor and a wall fitted under --regularize-guard noise come
    # out exactly orthogonal (as under the default guard: both are large), and a guard that
    # does not exist is a usage error (exit 2)
    import json

    from worldmodel.cli import main

    u, v = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 40))
    rng = np.random.default_rng(sweep(41))
    floor = np.dstack([u, v, 0.002 * rng.standard_normal(u.shape)]).reshape(-1, 3)
    wall = np.dstack([0.002 * rng.standard_normal(u.shape) - 0.01, u, v + 0.01]).reshape(-1, 3)
    np.save(tmp_path / "room.npy", np.vstack([floor, wall]) + [2.0, 2.0, 0.5])
    labels = np.repeat([0, 1], len(floor))
    np.save(tmp_path / "labels.npy", labels)
    out = tmp_path / "room.json"
    assert main(["--quiet", "fit", str(tmp_path / "room.npy"), "-o", str(out), "--labels",
                 str(tmp_path / "labels.npy"), "--no-raw-mesh", "--regularize-guard", "noise"]) == 0
    model = json.loads(out.read_text())
    planes = [p for p in model["primitives"] if p["type"] == "plane"]
    assert len(planes) == 2 and abs(float(np.dot(planes[0]["normal"], planes[1]["normal"]))) < 1e-12
    with pytest.raises(SystemExit) as e:
        main(["--quiet", "fit", str(tmp_path / "room.npy"), "-o", str(out), "--regularize-guard", "loose"])
    assert e.value.code == 2
