"""Polygon triangulation and convex decomposition against an independent point-in-polygon test."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path
from seeding import sweep

from worldmodel.polygon import convex_polygon_pieces, fill_notches, polygon_area2, triangulate_polygon
from worldmodel.primitives import Plane

L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)


def _star(seed: int, k: int) -> np.ndarray:
    # Angles jittered within equal slots keep every gap below pi, so the polygon is
    # star-shaped about the origin and simple.
    rng = np.random.default_rng(sweep(seed))
    ang = (np.arange(k) + rng.uniform(0, 0.8, k)) * 2 * np.pi / k
    r = rng.uniform(0.3, 1.0, k)
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


def _check_triangulation(poly: np.ndarray) -> None:
    tris = triangulate_polygon(poly)
    assert len(tris) == len(poly) - 2
    a = poly[tris[:, 0]]
    b = poly[tris[:, 1]]
    c = poly[tris[:, 2]]
    areas = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    assert np.all(areas > 0)
    np.testing.assert_allclose(areas.sum(), abs(polygon_area2(poly)) / 2, rtol=1e-9)
    # Every triangle lies inside the polygon (its centroid, by matplotlib's own test).
    assert Path(poly).contains_points((a + b + c) / 3).all()


def test_l_shape_triangles_stay_out_of_the_notch():
    _check_triangulation(L_SHAPE)
    _check_triangulation(L_SHAPE[::-1].copy())


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(4, 40))
def test_random_star_polygons(seed, k):
    _check_triangulation(_star(seed, k))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(4, 30))
def test_convex_pieces_tile_the_polygon(seed, k):
    poly = _star(seed, k)
    pieces = convex_polygon_pieces(poly)
    total = sum(polygon_area2(p) for p in pieces) / 2
    np.testing.assert_allclose(total, abs(polygon_area2(poly)) / 2, rtol=1e-9)
    for p in pieces:
        e = np.roll(p, -1, axis=0) - p
        assert np.all(e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1) >= -1e-9)


def test_degenerate_polygons_give_nothing():
    assert len(triangulate_polygon(np.array([[0, 0], [1, 1], [2, 2]], float))) == 0
    assert convex_polygon_pieces(np.array([[0, 0], [1, 0]], float)) == []


def test_plane_mesh_of_a_concave_extent_has_its_area():
    poly3 = np.column_stack([L_SHAPE, np.full(6, 0.5)])
    m = Plane(normal=[0, 0, 1], offset=0.5, polygon=poly3).to_mesh()
    assert abs(m.area - 3.0) < 1e-12
    np.testing.assert_allclose(m.face_normals, np.tile([0, 0, 1.0], (len(m.faces), 1)), atol=1e-12)


def _ragged(seed: int, k: int, jitter: float) -> np.ndarray:
    """A star polygon whose outline is ragged at the scale ``jitter`` (like a scanned plane's)."""
    rng = np.random.default_rng(sweep(seed))
    ang = (np.arange(k) + rng.uniform(0, 0.8, k)) * 2 * np.pi / k
    r = 1.0 + 0.3 * np.sin(3 * ang) + rng.uniform(-jitter, jitter, k)
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


def _outline_distance(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("qkd,kd->qk", q[:, None] - a[None], ab) / np.einsum("kd,kd->k", ab, ab), 0, 1)
    return np.linalg.norm(q[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)


def _reflex(poly: np.ndarray) -> int:
    e = np.roll(poly, -1, axis=0) - poly
    return int(np.sum(e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1) < -1e-12))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(8, 80), st.floats(0.0, 0.1), st.floats(0.0, 0.08))
def test_filled_notches_contain_the_polygon_and_stay_within_depth(seed, k, jitter, depth):
    poly = _ragged(seed, k, jitter)
    filled = fill_notches(poly, depth)
    assert len(filled) >= 3
    assert _reflex(filled) <= _reflex(poly[::-1] if polygon_area2(poly) < 0 else poly)
    # the filled polygon is simple: its convex pieces tile its area (an independent check of
    # simplicity would need a segment-intersection test; ear clipping of a self-intersecting
    # polygon does not tile it)
    pieces = convex_polygon_pieces(filled)
    np.testing.assert_allclose(sum(polygon_area2(p) for p in pieces) / 2, polygon_area2(filled) / 2, rtol=1e-9)
    g = np.linspace(-1.5, 1.5, 121)
    q = np.column_stack([c.ravel() for c in np.meshgrid(g, g)])
    inside_old, inside_new = Path(poly).contains_points(q), Path(filled).contains_points(q)
    near_old = _outline_distance(q, poly) <= 1e-9
    assert np.all(inside_new[inside_old & ~near_old] | (_outline_distance(q[inside_old & ~near_old], filled) < 1e-9))
    added = inside_new & ~inside_old
    if added.any():
        assert _outline_distance(q[added], poly).max() <= depth + 1e-9


def test_notches_within_the_depth_are_filled_and_deeper_ones_kept():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0.6, 1], [0.5, 0.99], [0.4, 1], [0, 1],
                   [0, 0.7], [0.2, 0.6], [0, 0.5]], float)  # a 1 cm notch on top, a 20 cm one on the left
    filled = fill_notches(sq, 0.02)
    assert len(filled) == 7 and not np.any(np.all(np.isclose(filled, [0.5, 0.99]), axis=1))
    assert np.any(np.all(np.isclose(filled, [0.2, 0.6]), axis=1))
    assert len(fill_notches(sq, 0.25)) == 4
    np.testing.assert_array_equal(fill_notches(sq, 0.0), sq)
