"""As-built regularisation against ground truth: exact relations after snapping, rms guard."""

import math

import numpy as np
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


def test_near_orthogonal_planes_snap_to_an_exact_frame_and_a_true_tilt_is_kept():
    rng = np.random.default_rng(sweep(31))
    truth = [np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])]
    pts = [_plane_points(rng, n, 0.0) for n in truth]
    # a ramp truly tilted 2.5 degrees from the floor, noise-free: snapping it would grow its
    # rms far beyond 10 %, so the guard keeps it
    ramp_n = _tilted(truth[0], 2.5, [1, 0, 0])
    ramp = _plane_points(rng, ramp_n, 3.0, noise=1e-4)
    prims = []
    for k, (n, p) in enumerate(zip(truth + [ramp_n], pts + [ramp])):
        fitted = n if k == 3 else _tilted(n, 0.4 + 0.2 * k, [0.6, 0.8, 0])  # fits a little off
        off = float(np.mean(p @ fitted))
        r = p @ fitted - off
        prims.append(Plane(id=k, normal=fitted, offset=off, inliers=len(p), rms=float(np.sqrt(np.mean(r * r)))))
    ids = np.repeat(np.arange(4), [len(p) for p in pts + [ramp]])
    out, snaps = regularize(prims, np.vstack(pts + [ramp]), ids)
    n = np.array([p.normal for p in out[:3]])
    np.testing.assert_allclose(np.abs(n @ n.T), np.eye(3), atol=1e-12)  # an exact frame
    for p, t in zip(out[:3], truth):  # the compromise frame: within the fits' own tilts (0.4-0.8 deg)
        assert math.degrees(math.acos(min(1.0, abs(p.normal @ t)))) < 0.8
    by_id = {s.id: s for s in snaps}
    assert by_id[3].kept is False or by_id[3].relation == "none"
    np.testing.assert_allclose(out[3].normal, prims[3].normal)
    assert {by_id[k].relation.split("+")[0] for k in range(3)} == {"frame-1", "frame-2", "frame-3"}
    for k in range(3):
        assert by_id[k].rms_after <= 1.1 * by_id[k].rms_before
    # the heaviest plane cluster (here the floor alone) is the frame's first axis, unmoved;
    # the walls turn by about their misfit
    assert by_id[0].moved_deg < 1e-9 and all(0.1 < by_id[k].moved_deg < 1.5 for k in (1, 2))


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
