"""Convex hulls: all three methods against Qhull, exact predicates against Fractions,
polyhedron measures, degenerate input, the convex primitive and ``worldmodel hull``."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from seeding import sweep

from worldmodel.cli import main
from worldmodel.convex import METHODS, ConvexPolyhedron, convex_hull, to_primitive
from worldmodel.convex.predicates import orient2d, orient3d, orient3d_batch
from worldmodel.errors import FitError, InputError
from worldmodel.primitives import Convex, from_dict


def qhull_vertex_set(points: np.ndarray) -> set[tuple[float, ...]]:
    h = ConvexHull(points)
    return {tuple(p) for p in points[h.vertices]}


def lattice_sphere(r: int) -> np.ndarray:
    g = np.arange(-r, r + 1)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    on = x ** 2 + y ** 2 + z ** 2 == r * r
    return np.column_stack([x[on], y[on], z[on]]).astype(float)


def make_points(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "gauss":
        return rng.normal(size=(n, 3)) * rng.uniform(0.1, 10, size=3)
    if kind == "duplicates":
        p = rng.normal(size=(max(n // 2, 4), 3))
        return np.vstack([p, p[rng.integers(0, len(p), size=n)]])
    if kind == "cube_grid":  # many points on faces and edges of a cube, and inside
        p = rng.integers(0, 4, size=(n, 3)).astype(float)
        return np.vstack([p, [[0, 0, 0], [3, 3, 3]]])
    if kind == "box_faces":  # points exactly on the faces of a box: coplanar sets
        p = rng.integers(0, 6, size=(n, 3)).astype(float)
        axis = rng.integers(0, 3, size=n)
        p[np.arange(n), axis] = rng.choice([0.0, 5.0], size=n)
        return p
    if kind == "lattice_sphere":  # cospherical and often coplanar
        p = lattice_sphere(int(rng.integers(2, 8)))
        return p[rng.permutation(len(p))] * 0.5
    raise AssertionError(kind)


def assert_same_hull(points: np.ndarray) -> list[ConvexPolyhedron]:
    """All methods give Qhull's vertex set, or, where Qhull finds the set flat (the inputs
    here are exact, so Qhull is right), all raise a clear FitError."""
    try:
        ref = qhull_vertex_set(points)
    except Exception:
        for m in METHODS:
            with pytest.raises(FitError, match="distinct points|collinear|coplanar"):
                convex_hull(points, method=m)
        return []
    polys = [convex_hull(points, method=m) for m in METHODS]
    for m, poly in zip(METHODS, polys):
        assert {tuple(v) for v in poly.vertices} == ref, m
        assert poly.euler_check(), m
        assert poly.is_convex(), m
        # the vertices are input points, each at its first occurrence, sorted by it
        assert np.array_equal(points[poly.point_indices], poly.vertices)
        assert np.all(np.diff(poly.point_indices) > 0)
        # every input point is inside or on the hull (exact signs)
        f = poly.faces
        s = orient3d_batch(poly.vertices[f[:, 0]][None], poly.vertices[f[:, 1]][None],
                           poly.vertices[f[:, 2]][None], points[:, None, :])
        assert np.all(s <= 0), m
    for poly in polys[1:]:
        assert np.array_equal(poly.vertices, polys[0].vertices)
        assert np.isclose(poly.volume, polys[0].volume, rtol=1e-9)
        assert np.isclose(poly.area, polys[0].area, rtol=1e-9)
    return polys


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(4, 90),
       kind=st.sampled_from(["gauss", "duplicates", "cube_grid", "box_faces", "lattice_sphere"]))
def test_all_methods_give_qhulls_vertex_set(seed, n, kind):
    points = make_points(kind, n, np.random.default_rng(sweep(seed)))
    before = points.copy()
    polys = assert_same_hull(points)
    assert np.array_equal(points, before)  # the input is not modified
    if not polys:
        return
    h = ConvexHull(points)
    assert np.isclose(polys[0].volume, h.volume, rtol=1e-9)
    assert np.isclose(polys[0].area, h.area, rtol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(*[st.integers(-2, 2)] * 3), min_size=4, max_size=40))
def test_small_integer_sets_exact_or_a_clear_error(rows):
    """Tiny integer sets are full of coplanar and collinear subsets and whole flat sets."""
    assert_same_hull(np.array(rows, dtype=float))


def test_cospherical_lattice_and_cube_grid():
    polys = assert_same_hull(lattice_sphere(9))
    assert polys[0].n_vertices == len(lattice_sphere(9))  # every lattice point is extreme
    g = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cube = assert_same_hull(g)[0]
    assert cube.n_vertices == 8 and cube.n_faces == 12  # no face or edge points kept


def test_near_degenerate_input_is_verified_exactly(rng):
    """One-ulp perturbations of a grid: Qhull merges within roundoff; the exact repair and
    the exact algorithms agree on the exact extreme points."""
    g = np.stack(np.meshgrid(*[np.linspace(0, 1, 6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    for _ in range(3):
        p = g.copy()
        k = rng.integers(0, len(p), size=40)
        p[k] = np.nextafter(p[k], p[k] + rng.choice([-1.0, 1.0], size=(40, 3)))
        polys = [convex_hull(p, method=m) for m in METHODS]
        for poly in polys:
            assert poly.is_convex()
            assert np.array_equal(poly.vertices, polys[0].vertices)


# ---- predicates ------------------------------------------------------------------------

def fraction_orient3d(a, b, c, d) -> int:
    a, b, c, d = ([Fraction(float(x)) for x in p] for p in (a, b, c, d))
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    w = [d[i] - a[i] for i in range(3)]
    det = (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0])
           + u[2] * (v[0] * w[1] - v[1] * w[0]))
    return (det > 0) - (det < 0)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), scale=st.sampled_from([1e-150, 1e-3, 1.0, 1e5, 1e150]),
       ulps=st.integers(-3, 3))
def test_orient3d_is_exact_on_near_coplanar_points(seed, scale, ulps):
    rng = np.random.default_rng(sweep(seed))
    a, b, c = rng.normal(size=(3, 3)) * scale
    s, t = rng.normal(size=2)
    d = a + s * (b - a) + t * (c - a)  # coplanar up to rounding
    for _ in range(abs(ulps)):
        d = np.nextafter(d, np.inf if ulps > 0 else -np.inf)
    want = fraction_orient3d(a, b, c, d)
    assert orient3d(a, b, c, d) == want
    assert orient3d_batch(a, b, c, d) == want
    # orientation is alternating in its arguments
    assert orient3d(b, a, c, d) == -want


def test_orient3d_exact_zero_and_sign_conventions():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    assert orient3d(a, b, c, [0.0, 0, 1]) == 1  # above the normal (b - a) x (c - a)
    assert orient3d(a, b, c, [0.3, 0.7, 0]) == 0
    # 0.1 + 0.2 != 0.3 in binary: exactly coplanar points given by rounded decimals
    p = np.array([[0.1, 0.2, 0.3], [0.2, 0.4, 0.6], [0.3, 0.6, 0.9000000000000001], [1.0, 0.5, 0.25]])
    assert orient3d(*p) == fraction_orient3d(*p)
    assert orient2d([0.0, 0], [1.0, 0], [0.5, 1e-300]) == 1
    assert orient2d([0.1, 0.1], [0.2, 0.2], [0.30000000000000004, 0.30000000000000004]) == 0


# ---- polyhedron -----------------------------------------------------------------------

def test_cube_measures_and_cyclic_neighbours():
    corners = np.array([[x, y, z] for x in (0.0, 2) for y in (0.0, 3) for z in (0.0, 4)])
    cube = convex_hull(corners)
    assert (cube.n_vertices, cube.n_faces, len(cube.edges)) == (8, 12, 18)
    assert cube.euler_characteristic == 2 and cube.euler_check()
    assert np.isclose(cube.volume, 24.0) and np.isclose(cube.area, 2 * (6 + 8 + 12))
    normals, offsets = cube.face_planes()
    assert np.all(normals @ cube.vertices.mean(axis=0) < offsets)  # outward
    faces = {tuple(np.roll(f, -k)) for f in cube.faces.tolist() for k in range(3)}
    for v in range(cube.n_vertices):
        ring = cube.neighbors(v)
        assert len(ring) == cube.degrees[v]
        # consecutive neighbours w_j, w_j+1 bound the face (v, w_j, w_j+1): counter-clockwise
        for j in range(len(ring)):
            assert (v, int(ring[j]), int(ring[(j + 1) % len(ring)])) in faces


def test_open_surface_fails_the_euler_check():
    cube = convex_hull(np.array([[x, y, z] for x in (0.0, 1) for y in (0.0, 1) for z in (0.0, 1)]))
    open_box = ConvexPolyhedron(cube.vertices, cube.faces[:-1])
    assert not open_box.is_closed_manifold and not open_box.euler_check() and not open_box.is_convex()


def test_to_primitive_round_trips_through_json(rng):
    poly = convex_hull(rng.normal(size=(50, 3)))
    prim = to_primitive(poly, id=3, inliers=50, rms=0.01)
    assert isinstance(prim, Convex) and prim.id == 3 and prim.inliers == 50
    d = prim.to_dict()
    assert d["type"] == "convex" and len(d["faces"]) == poly.n_faces
    back = from_dict(d)
    assert np.array_equal(back.vertices, poly.vertices) and np.array_equal(back.faces, poly.faces)


# ---- bad input ------------------------------------------------------------------------

def test_too_few_distinct_points():
    p = np.tile([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], (5, 1))
    with pytest.raises(FitError, match="at least 4 distinct points, got 3"):
        convex_hull(p)


def test_collinear_points():
    with pytest.raises(FitError, match="collinear"):
        convex_hull(np.outer(np.arange(10.0), [1.0, 2, 3]))


def test_coplanar_points(rng):
    p = rng.integers(-50, 50, size=(30, 3)).astype(float)
    p[:, 2] = 0.5 * p[:, 0] - p[:, 1]  # exact in binary: truly coplanar
    with pytest.raises(FitError, match="coplanar"):
        convex_hull(p, method="gift_wrapping")


def test_non_finite_points():
    p = np.eye(4, 3)
    p[2, 1] = np.nan
    with pytest.raises(InputError, match="finite"):
        convex_hull(p)


def test_wrong_shape():
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        convex_hull(np.zeros((5, 2)))


def test_unknown_method(rng):
    with pytest.raises(InputError, match="unknown hull method 'quickhull'"):
        convex_hull(rng.normal(size=(10, 3)), method="quickhull")


# ---- command line ---------------------------------------------------------------------

def test_cli_hull_prints_statistics_and_answers(tmp_path, capsys, rng):
    d = rng.normal(size=(400, 3))
    path = tmp_path / "sphere.npy"
    np.save(path, d / np.linalg.norm(d, axis=1, keepdims=True))
    assert main(["hull", str(path), "--method", "incremental", "--extreme", "0,0,1",
                 "--contains", "0,0,0.5"]) == 0
    out = capsys.readouterr().out
    assert "hull: 400 vertices, 796 faces, 1194 edges, V - E + F = 2 (ok)" in out
    assert "extreme vertex along (0, 0, 1)" in out and "inside" in out and "levels" in out
    assert main(["hull", str(path), "--json", "--contains", "0,0,2"]) == 0
    import json

    rep = json.loads(capsys.readouterr().out)
    assert rep["contains"]["inside"] is False and abs(rep["contains"]["distance"] - 1.0) < 0.05


def test_cli_hull_flat_input_is_a_one_line_error(tmp_path, capsys):
    path = tmp_path / "flat.xyz"
    path.write_text("0 0 0\n1 0 0\n0 1 0\n1 1 0\n")
    assert main(["hull", str(path)]) == 2
    err = capsys.readouterr().err
    assert "flat.xyz" in err and "coplanar" in err and len(err.strip().splitlines()) == 1
