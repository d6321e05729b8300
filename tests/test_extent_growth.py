"""Grown plane extents against ground truth: true rectangles and the corner scene's box."""

import numpy as np
import pytest
from matplotlib.path import Path
from scipy.spatial import cKDTree

from worldmodel.fit import fit_plane
from worldmodel.fit.extent import _is_simple, grow_polygon
from worldmodel.primitives import Box, Plane, orthonormal_frame

NORMAL = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])


def rectangle_scan(rng, spacing, size, jitter):
    """Points of [0, a] x [0, b] (plane frame of NORMAL, offset 1) on a randomly rotated and
    shifted grid of ``spacing``, jittered in-plane, 1 mm noise out of plane."""
    a, b = size
    ang = rng.uniform(0, np.pi / 2)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    g = np.arange(-0.75 * np.hypot(a, b), 0.75 * np.hypot(a, b), spacing)
    gu, gv = np.meshgrid(g, g)
    uv = (np.column_stack([gu.ravel(), gv.ravel()]) + rng.uniform(0, spacing, 2)) @ rot.T + [a / 2, b / 2]
    uv = uv + rng.normal(scale=jitter * spacing, size=uv.shape)
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] <= a) & (uv[:, 1] >= 0) & (uv[:, 1] <= b)]
    f = orthonormal_frame(NORMAL)
    return uv @ f[:, :2].T + f[:, 2] + rng.normal(scale=0.001, size=(len(uv), 1)) * f[:, 2]


def outline(poly, step):
    a, b = poly, np.roll(poly, -1, axis=0)
    return np.concatenate([a[i] + np.linspace(0, 1, max(2, int(np.ceil(np.linalg.norm(b[i] - a[i]) / step))),
                                              endpoint=False)[:, None] * (b[i] - a[i]) for i in range(len(a))])


def area(p):
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def against_truth(plane, size, spacing):
    """(area ratio, mean gap / spacing, Hausdorff / spacing) of the polygon vs the rectangle."""
    uv = plane.polygon @ orthonormal_frame(NORMAL)[:, :2]
    assert area(uv) > 0  # CCW about the normal (oriented like NORMAL by the viewpoint)
    a, b = size
    truth = np.array([[0, 0], [a, 0], [a, b], [0, b]], float)
    sp, sq = outline(uv, spacing / 20), outline(truth, spacing / 20)
    h = max(cKDTree(sq).query(sp)[0].max(), cKDTree(sp).query(sq)[0].max())
    return area(uv) / (a * b), (a * b - area(uv)) / (2 * (a + b)) / spacing, h / spacing


@pytest.mark.parametrize("spacing", [0.01, 0.03])
@pytest.mark.parametrize("extent", ["circle", "hull"])
def test_grown_extent_reaches_the_true_rectangle(rng, spacing, extent):
    """Thresholds from 30 seeds x 8 patches per case (the worst over all four cases, in
    spacings; ``benchmarks/seed_sweep.py tests/test_extent_growth.py`` re-runs it on other
    seeds): per-patch |mean boundary gap| <= 0.54, grown - plain
    gap >= 0.075 per patch, |mean gap| of 8 patches <= 0.111, median Hausdorff shrinks by
    >= 0.136 and stays <= 1.15."""
    gaps, gaps0, haus, haus0 = [], [], [], []
    for jitter in (0.0, 0.15):
        for _ in range(4):
            size = (rng.uniform(0.5, 1.0), rng.uniform(0.3, 0.6))
            pts = rectangle_scan(rng, spacing, size, jitter)
            grown = fit_plane(pts, extent=extent, viewpoint=NORMAL * 10)
            plain = fit_plane(pts, extent=extent, viewpoint=NORMAL * 10, grow=None)
            _, gap, h = against_truth(grown, size, spacing)
            _, gap0, h0 = against_truth(plain, size, spacing)
            assert _is_simple(grown.polygon @ orthonormal_frame(NORMAL)[:, :2])
            # Each grown outline lies within 0.75 spacing of the true edges on average
            # (worst 0.54: margin 1.4x), and each is better than the paper's (worst
            # improvement 0.075 spacing; asserted > 0.03).
            assert abs(gap) < 0.75
            assert gap0 - gap > 0.03
            gaps.append(gap), gaps0.append(gap0), haus.append(h), haus0.append(h0)
    # In expectation the grown outline sits on the true edge (worst |mean| of 8 patches
    # 0.111 spacing; asserted < 0.2) while the paper's falls short (by >= 0.3 more).
    assert abs(np.mean(gaps)) < 0.2
    assert np.mean(gaps0) > np.mean(gaps) + 0.03
    # The largest deviation, at the corners, shrinks (worst median improvement 0.136
    # spacing; asserted > 0.05) and stays about a spacing (worst median 1.15; asserted
    # < 1.5): the circle's sectors cut corners on large patches, which growth reduces but
    # cannot undo, and the hull's corners are restored only to the sampling's resolution.
    assert np.median(haus) < np.median(haus0) - 0.05
    assert np.median(haus) < 1.5


def test_circle_extent_without_growth_is_unchanged_and_bad_grow_is_an_error(rng):
    pts = rectangle_scan(rng, 0.02, (0.8, 0.5), 0.1)
    plain = fit_plane(pts, grow=None)
    proj = pts - np.outer(pts @ plain.normal - plain.offset, plain.normal)
    d = np.linalg.norm(proj[:, None, :] - plain.polygon[None], axis=2).min(axis=0)
    assert d.max() < 1e-9  # vertices are (projected) data points: the seed paper's polygon
    zero = fit_plane(pts, grow=0.0)
    assert np.array_equal(zero.polygon, plain.polygon)
    with pytest.raises(ValueError, match="grow must be"):
        fit_plane(pts, grow=-1.0)
    with pytest.raises(ValueError, match="grow must be"):
        fit_plane(pts, grow="lots")


def test_grow_polygon_offsets_a_square_exactly_and_stays_simple_on_stars(rng):
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    np.testing.assert_allclose(grow_polygon(square, 0.1), [[-0.1, -0.1], [1.1, -0.1], [1.1, 1.1], [-0.1, 1.1]])
    for _ in range(50):
        k = int(rng.integers(5, 40))
        theta = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(0.2, 1.0, k)
        star = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
        if not _is_simple(star):
            continue
        amount = rng.uniform(0.0, 0.2)
        g = grow_polygon(star, amount, corner=rng.uniform(0, 0.3))
        assert _is_simple(g) and area(g) >= area(star) - 1e-12
        # Every original vertex is inside or on the grown polygon.
        assert Path(g).contains_points(star, radius=1e-9).all() or (g.shape == star.shape and np.allclose(g, star))


def _outside(poly, normal, pts):
    """Signed distance (positive outside) of points from the polygon, in its plane."""
    f = orthonormal_frame(normal)
    uv, q = poly @ f[:, :2], pts @ f[:, :2]
    a, ab = uv, np.roll(uv, -1, axis=0) - uv
    t = np.clip(np.einsum("kij,ij->ki", q[:, None] - a[None], ab) / np.sum(ab * ab, axis=1), 0, 1)
    d = np.linalg.norm(q[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
    return np.where(Path(uv).contains_points(q), -d, d)


def test_corner_scene_box_top_and_side_meet_at_the_true_edge():
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model

    sim = load_scene("corner")
    box = next(o for o in sim.objects if isinstance(o, Box))
    planes = [p for p in build_model(sim.scan).primitives if isinstance(p, Plane)]
    rot, c, size = box.rotation, box.center, box.size

    def face(n, half):
        hits = [p for p in planes if abs(p.normal @ n) > np.cos(np.radians(5))
                and abs(abs(p.offset) - abs(n @ (c + n * half))) < 0.03
                and np.linalg.norm(p.polygon.mean(axis=0) - c) < 0.6]
        return hits[0] if hits else None

    top = face(rot[:, 2], size[2] / 2)
    assert top is not None
    pts = sim.scan.points
    tree = cKDTree(pts)
    checked = 0
    for ax in (0, 1):
        for sgn in (1.0, -1.0):
            n = sgn * rot[:, ax]
            side = face(n, size[ax] / 2)
            if side is None:
                continue
            mid = c + n * size[ax] / 2 + rot[:, 2] * size[2] / 2
            edge = mid + np.linspace(-0.8, 0.8, 60)[:, None] * rot[:, 1 - ax] * size[1 - ax] / 2
            near = pts[tree.query_ball_point(mid, 0.1)]
            spacing = float(np.median(cKDTree(near).query(near, k=2)[0][:, 1]))
            gap = (np.maximum(_outside(top.polygon, top.normal, edge), 0)
                   + np.maximum(_outside(side.polygon, side.normal, edge), 0))
            # Without growth the two faces leave 1.1-2.2 spacings bare along the edge (at
            # most), about one in the middle; grown, 0.3-1.0 at most (the side face seen at a
            # grazing angle is sampled more coarsely across the edge than its nearest-
            # neighbour spacing says), a quarter in the middle.
            assert np.median(gap) < 0.5 * spacing
            assert gap.max() < 1.25 * spacing
            checked += 1
    assert checked >= 1
