"""The Dobkin-Kirkpatrick hierarchy: structure (Lemma 1, convex levels, hierarchy
pointers) and queries against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from seeding import sweep

from worldmodel.convex import ConvexHierarchy, convex_hull
from worldmodel.convex.predicates import orient3d_batch
from worldmodel.errors import InputError


def lattice_sphere(r: int) -> np.ndarray:
    g = np.arange(-r, r + 1)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    on = x ** 2 + y ** 2 + z ** 2 == r * r
    return np.column_stack([x[on], y[on], z[on]]).astype(float)


def ellipsoid(n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(sweep(seed)).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * [1.0, 2.0, 3.0]


def prism(k: int) -> np.ndarray:
    """Two regular k-gons: big flat faces, vertices of high and low degree."""
    t = 2 * np.pi * np.arange(k) / k
    ring = np.column_stack([np.cos(t), np.sin(t)])
    return np.vstack([np.column_stack([ring, np.zeros(k)]), np.column_stack([ring, np.ones(k)])])


SHAPES = {
    "ellipsoid": lambda: ellipsoid(1500, 1),
    "gauss": lambda: np.random.default_rng(sweep(2)).normal(size=(3000, 3)),
    "lattice": lambda: lattice_sphere(9) * 0.1,
    "prism": lambda: prism(40),
}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def hierarchy(request) -> ConvexHierarchy:
    return ConvexHierarchy(convex_hull(SHAPES[request.param]()))


@pytest.fixture(scope="module")
def big() -> ConvexHierarchy:
    return ConvexHierarchy(convex_hull(ellipsoid(20000, 3)))


# ---- brute force ----------------------------------------------------------------------

def brute_distance(q: np.ndarray, v: np.ndarray, f: np.ndarray) -> float:
    """Distance from q to the solid polyhedron: 0 inside, else the nearest triangle."""
    a, b, c = (v[f[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    s = np.einsum("ij,ij->i", q - a, n)
    if s.max() <= 0:
        return 0.0
    p = q - s[:, None] * n  # projection on each face plane
    inside = np.ones(len(f), bool)
    for u, w in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(w - u, p - u), n) >= 0
    best = np.abs(s[inside]).min() if inside.any() else np.inf
    for u, w in ((a, b), (b, c), (c, a)):
        e = w - u
        t = np.clip(np.einsum("ij,ij->i", q - u, e) / np.einsum("ij,ij->i", e, e), 0, 1)
        best = min(best, np.linalg.norm(u + t[:, None] * e - q, axis=1).min())
    return float(best)


# ---- structure ------------------------------------------------------------------------

def test_every_level_is_convex_and_inside_the_previous(hierarchy):
    levels = hierarchy.levels
    assert len(levels) >= 2
    for i, level in enumerate(levels):
        assert level.euler_check() and level.is_convex()
        ids = hierarchy.level_vertex_ids[i]
        assert np.array_equal(level.vertices, levels[0].vertices[ids])
        if i:  # vertices of P(i) are vertices of P(i-1): the convex P(i) is inside it and P0
            assert np.all(np.isin(ids, hierarchy.level_vertex_ids[i - 1]))
            assert level.volume <= levels[i - 1].volume * (1 + 1e-12)
    # and the coarsest level is inside P0 by P0's exact face signs
    f, top = levels[0].faces, levels[-1].vertices
    s = orient3d_batch(levels[0].vertices[f[:, 0]][None], levels[0].vertices[f[:, 1]][None],
                       levels[0].vertices[f[:, 2]][None], top[:, None, :])
    assert np.all(s <= 0)
    assert levels[-1].n_vertices <= hierarchy.min_vertices or len(hierarchy.removed[-1]) > 0


def test_removed_sets_satisfy_lemma_1(hierarchy):
    n0 = hierarchy.levels[0].n_vertices
    for i, removed in enumerate(hierarchy.removed):
        level = hierarchy.levels[i]
        ids = hierarchy.level_vertex_ids[i]
        local = np.searchsorted(ids, removed)
        assert np.array_equal(ids[local], removed)
        chosen = np.zeros(level.n_vertices, bool)
        chosen[local] = True
        assert np.all(level.degrees[local] <= 8)
        assert not np.any(chosen[level.edges[:, 0]] & chosen[level.edges[:, 1]])  # independent
        assert len(removed) >= level.n_vertices / 18
        # maximal among low-degree vertices: each other one has a removed neighbour
        for v in np.flatnonzero(~chosen & (level.degrees <= 8)):
            assert chosen[level.neighbors(v)].any()
    assert hierarchy.depth <= math.ceil(math.log(n0 / 4) / math.log(18 / 17)) + 1
    sizes = [p.n_vertices for p in hierarchy.levels]
    assert all(b < a for a, b in zip(sizes, sizes[1:]))


def test_hierarchy_pointers(hierarchy):
    """A face with no pointer is a face of the finer level; a face pointing to v has only
    neighbours of v as vertices (it fills v's hole)."""
    for i in range(1, len(hierarchy.levels)):
        fine, coarse = hierarchy.levels[i - 1], hierarchy.levels[i]
        fine_ids, ids = hierarchy.level_vertex_ids[i - 1], hierarchy.level_vertex_ids[i]
        fine_faces = {tuple(np.roll(f, -k)) for f in fine_ids[fine.faces].tolist() for k in range(3)}
        src = hierarchy.face_sources[i]
        for f, s in zip(ids[coarse.faces].tolist(), src):
            if s < 0:
                assert tuple(f) in fine_faces
            else:
                ring = set(fine_ids[fine.neighbors(s)].tolist())
                assert set(f) <= ring and fine_ids[s] in hierarchy.removed[i - 1]
        assert np.any(src >= 0)  # every level removes at least one vertex


def test_bipyramid_keeps_a_solid_level():
    """Removing both apexes of a bipyramid would leave a flat polygon: one must stay."""
    t = 2 * np.pi * np.arange(6) / 6
    pts = np.vstack([[0, 0, 1.0], [0, 0, -1.0], np.column_stack([np.cos(t), np.sin(t), np.zeros(6)])])
    h = ConvexHierarchy(convex_hull(pts), min_vertices=4)
    assert h.levels[1].n_vertices == 7 and h.levels[1].is_convex()


def test_stats(hierarchy):
    s = hierarchy.stats()
    assert s["levels"] == len(hierarchy.levels) and s["level_vertices"][0] == hierarchy.levels[0].n_vertices
    assert s["removed"] == [len(r) for r in hierarchy.removed]
    assert s["total_vertices"] < 20 * s["level_vertices"][0]  # O(n) storage


def test_a_cube_is_its_own_coarsest_level():
    h = ConvexHierarchy(convex_hull(np.array([[x, y, z] for x in (0.0, 1) for y in (0.0, 1) for z in (0.0, 1)])))
    assert len(h.levels) == 1
    assert h.contains([0.5, 0.5, 1.0])[0] and not h.contains([0.5, 0.5, 1.01])[0]
    assert h.distance([0.5, 0.5, 3.0])[0] == pytest.approx(2.0)
    assert h.levels[0].vertices[h.extreme_vertex([1.0, 1, 1])[0]].tolist() == [1.0, 1.0, 1.0]


def test_not_a_polyhedron():
    with pytest.raises(TypeError, match="needs a ConvexPolyhedron"):
        ConvexHierarchy(np.zeros((4, 3)))


def test_zero_direction(hierarchy):
    with pytest.raises(InputError, match="non-zero"):
        hierarchy.extreme_vertex([0, 0, 0])


def test_non_finite_point(hierarchy):
    with pytest.raises(InputError, match="finite"):
        hierarchy.contains([0, np.nan, 0])


# ---- queries --------------------------------------------------------------------------

directions = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda d: np.linalg.norm(d) > 1e-3)


@settings(max_examples=60, deadline=None)
@given(d=directions)
def test_extreme_vertex_matches_brute_force(hierarchy, d):
    v = hierarchy.levels[0].vertices
    i, visited = hierarchy.extreme_vertex(d)
    assert v[i] @ d >= np.max(v @ d) - 1e-12 * hierarchy.levels[0].scale
    assert 0 < visited <= len(v) + hierarchy.levels[-1].n_vertices


def test_extreme_vertex_on_ties(hierarchy):
    """Face and edge normals have many maximisers; any of them is right."""
    p0 = hierarchy.levels[0]
    normals, _ = p0.face_planes()
    for d in list(np.eye(3)) + list(-np.eye(3)) + list(normals[::max(1, len(normals) // 40)]):
        i, _ = hierarchy.extreme_vertex(d)
        assert p0.vertices[i] @ d >= np.max(p0.vertices @ d) - 1e-12 * p0.scale


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_first_contact_of_a_rotating_plane(hierarchy, seed):
    rng = np.random.default_rng(sweep(seed))
    p0 = hierarchy.levels[0]
    c = p0.vertices.mean(axis=0)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    o = c + rng.uniform(1.5, 10) * p0.scale * u  # the line is far outside, ...
    d = np.cross(u, rng.normal(size=3))  # ... perpendicular to u, so P0 is behind the plane
    i, theta, visited = hierarchy.first_contact(o, d, u)
    d /= np.linalg.norm(d)
    m = np.cross(d, u)
    r = p0.vertices - o
    angles = np.arctan2(-(r @ u), r @ m)  # where the plane meets each vertex
    assert 0 < theta < np.pi and abs(theta - angles.min()) <= 1e-12
    assert abs(angles[i] - angles.min()) <= 1e-12 and visited > 0


def test_first_contact_needs_the_polyhedron_behind(hierarchy):
    c = hierarchy.levels[0].vertices.mean(axis=0)
    with pytest.raises(InputError, match="strictly behind"):
        hierarchy.first_contact(c, [0, 0, 1.0], [1.0, 0, 0])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_contains_and_distance_match_brute_force(hierarchy, seed):
    rng = np.random.default_rng(sweep(seed))
    p0 = hierarchy.levels[0]
    lo, hi = p0.vertices.min(axis=0), p0.vertices.max(axis=0)
    q = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo))
    normals, offsets = p0.face_planes()
    signed = np.max(normals @ q - offsets)
    inside, visited = hierarchy.contains(q)
    if abs(signed) > 1e-7 * p0.scale:
        assert inside == (signed < 0)
    dist, x, dvisited = hierarchy.distance(q)
    assert dist == pytest.approx(brute_distance(q, p0.vertices, p0.faces), abs=1e-9 * p0.scale)
    assert np.linalg.norm(x - q) == pytest.approx(dist, abs=1e-9 * p0.scale)
    assert visited > 0 and dvisited > 0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), where=st.sampled_from(["face", "edge", "vertex"]))
def test_points_on_the_boundary_are_inside(hierarchy, seed, where):
    rng = np.random.default_rng(sweep(seed))
    p0 = hierarchy.levels[0]
    f = p0.faces[rng.integers(p0.n_faces)]
    w = {"face": rng.dirichlet([1, 1, 1]), "edge": np.r_[rng.dirichlet([1, 1]), 0.0],
         "vertex": np.array([1.0, 0, 0])}[where]
    q = w @ p0.vertices[f]
    assert hierarchy.contains(q)[0]
    assert hierarchy.distance(q)[0] <= 1e-9 * p0.scale
    if where == "face":  # just off the face, outward and inward
        n = np.cross(*(p0.vertices[f[1:]] - p0.vertices[f[0]]))
        n /= np.linalg.norm(n)
        eps = 1e-6 * p0.scale
        assert not hierarchy.contains(q + eps * n)[0]
        assert hierarchy.distance(q + eps * n)[0] == pytest.approx(eps, rel=1e-3)
        if w.min() > 1e-3:  # clear of the face's edges, so inside stays inside
            assert hierarchy.contains(q - eps * n)[0]


def test_visits_are_logarithmic_not_linear(big, rng):
    n = big.levels[0].n_vertices
    ext = [big.extreme_vertex(d)[1] for d in rng.normal(size=(300, 3))]
    con = [big.contains(q)[1] for q in rng.uniform(-3.3, 3.3, size=(300, 3))]
    assert n == 20000 and big.depth <= 45
    assert np.mean(ext) < 12 * math.log2(n) and max(ext) < n / 50
    assert np.mean(con) < 20 * math.log2(n) and max(con) < n / 20
    v = big.levels[0].vertices
    for d in rng.normal(size=(50, 3)):
        assert v[big.extreme_vertex(d)[0]] @ d >= np.max(v @ d) - 1e-12
