"""The torus primitive (pipe elbows) against independent truth: dense samples of its surface
and of its solid, brute-force nearest points, the analytic volume, and FCL."""

import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from seeding import sweep

from worldmodel.errors import InputError
from worldmodel.pieces import model_pieces, piece_solid_vertices
from worldmodel.primitives import Torus, from_dict


def _elbow(rng, span=math.pi / 2):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ref = np.cross(axis, rng.normal(size=3))
    ref /= np.linalg.norm(ref)
    a0 = float(rng.uniform(-math.pi, math.pi))
    return Torus(id=3, center=rng.normal(size=3), axis=axis, major_radius=0.3, minor_radius=0.06, ref=ref,
                 angle_range=[a0, a0 + span], inliers=10, rms=0.001)


def _arc_distance(t, q, n=100_001):
    """Brute force: nearest of n arc samples (spacing <= 0.3 * 2 pi / 1e5 = 19 um: the
    overestimate is below spacing^2 / (8 d), well under 1 um at d >= 1 mm)."""
    arc = _arc(t, n)
    out = np.empty(len(q))
    for i in range(0, len(q), 50):
        out[i:i + 50] = np.sqrt(((q[i:i + 50, None, :] - arc[None]) ** 2).sum(-1)).min(axis=1)
    return out


def _arc(t, n=400_001):
    a0, a1 = t.span
    phi = np.linspace(a0, a1, n)
    local = t.major_radius * np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    return local @ t.frame().T + t.center


def test_surface_distance_against_dense_surface_samples():
    rng = np.random.default_rng(sweep(1))
    t = Torus(center=[0.2, -0.1, 1.0], axis=[1, 2, 2], major_radius=0.5, minor_radius=0.1)
    u, v = rng.uniform(0, 2 * np.pi, (2, 600_000))
    rad = 0.5 + 0.1 * np.cos(v)
    local = np.column_stack([rad * np.cos(u), rad * np.sin(u), 0.1 * np.sin(v)])
    surf = local @ t.frame().T + t.center
    q = t.center + rng.uniform(-0.8, 0.8, size=(300, 3))
    brute = cKDTree(surf).query(q)[0]
    # sample spacing ~ 2 pi 0.6 / 775 = 5 mm: the brute force overestimates by up to ~3 mm
    np.testing.assert_allclose(t.distance(q), brute, atol=4e-3)
    assert np.all(t.distance(q) <= brute + 1e-9)


def test_solid_distance_is_the_distance_to_the_arc_minus_the_tube_radius():
    rng = np.random.default_rng(sweep(2))
    for span in (math.pi / 2, 1.5 * math.pi, 2 * math.pi):
        t = _elbow(rng, span)
        q = t.center + rng.uniform(-0.6, 0.6, size=(300, 3))
        brute = _arc_distance(t, q) - t.minor_radius
        np.testing.assert_allclose(t.solid_signed_distance(q), brute, atol=1e-5)


def test_json_round_trip_validation_and_parameters():
    rng = np.random.default_rng(sweep(3))
    t = _elbow(rng)
    d = json.loads(json.dumps(t.to_dict()))
    assert d["type"] == "torus" and set(d) >= {"center", "axis", "major_radius", "minor_radius", "ref", "angle_range"}
    q = from_dict(d)
    assert isinstance(q, Torus) and q.to_dict() == t.to_dict()
    assert t.parameters == 3 + 3 + 1 + 1 + 3 + 2
    full = from_dict({"type": "torus", "id": 1, "inliers": 0, "rms": 0, "center": [0, 0, 0], "axis": [0, 0, 1],
                      "major_radius": 1, "minor_radius": 0.2})
    assert full.parameters == 8 and "ref" not in full.to_dict() and full.span == (0.0, 2 * math.pi)
    base = {"type": "torus", "id": 1, "inliers": 0, "rms": 0, "center": [0, 0, 0], "axis": [0, 0, 1],
            "major_radius": 1, "minor_radius": 0.2}
    for bad, match in [({"minor_radius": 1.5}, "must be below 'major_radius'"),
                       ({"ref": [0, 0, 1]}, "perpendicular"),
                       ({"angle_range": [1, 0]}, "start < end"),
                       ({"angle_range": [0, 7]}, "start < end"),
                       ({"axis": [0, 0, 0]}, "non-zero"),
                       ({"major_radius": -1}, "positive")]:
        with pytest.raises(InputError, match=match):
            from_dict({**base, **bad})
    with pytest.raises(InputError, match="missing field 'minor_radius'"):
        from_dict({k: v for k, v in base.items() if k != "minor_radius"})


@pytest.mark.parametrize("span", [math.pi / 2, 2 * math.pi])
def test_display_mesh_is_a_closed_tube_on_the_surface(span):
    rng = np.random.default_rng(sweep(4))
    t = _elbow(rng, span)
    m = t.to_mesh(48)
    assert m.is_watertight and m.is_volume
    assert len(m.faces) == t.display_triangles(48)
    on_tube = m.vertices[np.abs(t.solid_signed_distance(m.vertices) + t.minor_radius) > 1e-9]  # drop cap centres
    assert np.max(t.distance(on_tube)) < 1e-9
    exact = 2 * math.pi**2 * t.major_radius * t.minor_radius**2 * span / (2 * math.pi)  # Pappus
    # inscribed 48-gon sections: area ratio sin(2 pi / 48) 48 / (2 pi) = 0.9971
    assert 0.99 * exact < m.volume < exact


def test_pieces_contain_the_solid_and_are_tight():
    rng = np.random.default_rng(sweep(5))
    t = _elbow(rng)
    pieces = model_pieces([t])
    assert {p.kind for p in pieces} == {"torus", "sphere"} and all(p.primitive_id == 3 for p in pieces)
    # points of the solid: arc point + ball offset, radius up to r
    arc = _arc(t, 20_000)
    u = rng.normal(size=(20_000, 3))
    u *= (t.minor_radius * rng.uniform(0, 1, (20_000, 1)) ** (1 / 3)) / np.linalg.norm(u, axis=1, keepdims=True)
    pts = arc + u
    covered = np.zeros(len(pts), bool)
    for p in pieces:
        if p.kind == "sphere":
            covered |= np.linalg.norm(pts - p.params["center"], axis=1) <= p.params["radius"] + 1e-12
        else:
            from worldmodel.primitives import Convex
            n, off = Convex(vertices=p.params["vertices"], faces=p.params["faces"]).face_planes()
            covered |= np.all(pts @ n.T - off <= 1e-12, axis=1)
    assert covered.all()
    # tight: no hull vertex is further than the circumscription excess from the solid
    # (ring 1/cos(pi/32) and sector 1/cos(7.5 deg): (0.3 + 0.06) * (1/cos(7.5°) - 1) + 0.3 %)
    v = np.vstack([piece_solid_vertices(p) for p in pieces if p.kind == "torus"])
    assert np.max(t.solid_signed_distance(v)) < 0.004


def test_fast_checker_and_fcl_agree_with_brute_force():
    import fcl

    from planning.collision import FastChecker
    from planning.collision.fclgeometry import fcl_geometry

    rng = np.random.default_rng(sweep(6))
    t = _elbow(rng)
    checker = FastChecker([t])
    q = t.center + rng.uniform(-0.5, 0.5, size=(600, 3))
    brute = _arc_distance(t, q) - t.minor_radius
    np.testing.assert_allclose(checker.point_distance(q), brute, atol=1e-5)
    # FCL (sector hulls and end spheres) contains the solid: every point of it collides
    objects = [fcl.CollisionObject(*fcl_geometry(p)[:2]) for p in model_pieces([t])]
    arc = _arc(t, 200)
    inside = arc + 0.9 * t.minor_radius * rng.uniform(-1, 1, arc.shape) / math.sqrt(3)
    outside = q[brute > 0.01][:200]  # beyond the hulls' excess (< 4 mm, test above)
    ball = fcl.Sphere(1e-4)

    def hits(x):
        obj = fcl.CollisionObject(ball, fcl.Transform(x))
        return any(fcl.collide(o, obj, fcl.CollisionRequest(), fcl.CollisionResult()) for o in objects)

    assert all(hits(x) for x in inside)
    assert not any(hits(x) for x in outside)


def test_capsule_queries_answer_for_the_sector_hulls_a_superset():
    from planning.collision import FastChecker
    from planning.kernels import K_TORUS, segment_sdf_min

    rng = np.random.default_rng(sweep(7))
    t = _elbow(rng)
    checker = FastChecker([t])
    a = t.center + rng.uniform(-0.5, 0.5, size=(150, 3))
    b = a + rng.normal(scale=0.15, size=(150, 3))
    s = np.linspace(0, 1, 201)[:, None]
    for x, y in zip(a, b):
        exact = t.solid_signed_distance(x + s * (y - x)).min()  # dense samples of the segment
        got = min(segment_sdf_min(k, checker._data, o, x, y) - 0.0
                  for k, o in zip(checker._kinds, checker._starts))
        # conservative (hulls contain the solid; 1 mm of sampling slack) and tight (excess < 4 mm)
        assert got <= exact + 1e-3
        assert got >= exact - 0.004 - 1e-3
    assert np.any(checker._kinds == K_TORUS)
