"""The raw triangulated scan: range-image triangulation against a brute-force reference,
the discontinuity rule on synthetic steps, Delaunay on unorganized height fields, and
mesh files that trimesh reads back."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from seeding import sweep

import fixtures
from worldmodel.errors import InputError
from worldmodel.io import load_scan
from worldmodel.mesh import DEFAULT_MAX_EDGE_FACTOR, RAY_ARC_CAP, VEIL_ANGLE_DEG, raw_triangle_count, save_mesh, triangulate_scan
from worldmodel.scan import Scan


def organized_scan(grid: np.ndarray, viewpoint=None) -> Scan:
    """(H, W, 3) grid with NaN holes -> organized Scan (as a PCD reader would build it)."""
    h, w, _ = grid.shape
    flat = grid.reshape(-1, 3)
    keep = np.flatnonzero(np.isfinite(flat).all(axis=1))
    return Scan(points=flat[keep], source_index=keep, input_points=h * w, grid_shape=(h, w),
                grid_index=keep, viewpoint=viewpoint)


def brute_force_faces(grid: np.ndarray, factor: float) -> set[tuple[int, int, int]]:
    """The documented rule, with plain loops over cells, edges and triangles (sensor at 0).

    Returns triangles as sorted triples of *grid cell* indices (row * W + col).
    """
    h, w, _ = grid.shape

    def ok(r, c):
        return 0 <= r < h and 0 <= c < w and all(math.isfinite(v) for v in grid[r, c])

    def length(p, q):
        return math.dist(grid[p[0], p[1]], grid[q[0], q[1]])

    def ray_arc(p, q):  # the sensor sits at the origin
        u, v = grid[p[0], p[1]], grid[q[0], q[1]]
        cross = math.dist(np.cross(u, v), (0, 0, 0))
        return min(math.dist(u, (0, 0, 0)), math.dist(v, (0, 0, 0))) * math.atan2(cross, float(np.dot(u, v)))

    out = set()
    for r in range(h - 1):
        for c in range(w - 1):
            a, b, cc, d = (r, c), (r, c + 1), (r + 1, c), (r + 1, c + 1)
            if not all(ok(*p) for p in (a, b, cc, d)):
                continue
            horiz, vert = set(), set()
            for rr in range(r - 1, r + 2):
                for c2 in range(c - 1, c + 2):
                    if not (0 <= rr < h - 1 and 0 <= c2 < w - 1):
                        continue
                    for p, q in (((rr, c2), (rr, c2 + 1)), ((rr + 1, c2), (rr + 1, c2 + 1))):
                        if ok(*p) and ok(*q):
                            horiz.add((p, q))
                    for p, q in (((rr, c2), (rr + 1, c2)), ((rr, c2 + 1), (rr + 1, c2 + 1))):
                        if ok(*p) and ok(*q):
                            vert.add((p, q))
            s_h = statistics.median(length(p, q) for p, q in horiz)
            s_v = statistics.median(length(p, q) for p, q in vert)

            def along_ray(p, q):  # the veil test: the edge within VEIL_ANGLE_DEG of the nearer end's ray
                u, v = np.asarray(grid[p[0], p[1]]), np.asarray(grid[q[0], q[1]])
                near = u if math.dist(u, (0, 0, 0)) <= math.dist(v, (0, 0, 0)) else v
                cos = abs(float(np.dot(near, v - u))) / (math.dist(near, (0, 0, 0)) * math.dist(u, v))
                return math.degrees(math.acos(min(cos, 1.0))) < VEIL_ANGLE_DEG

            def short(edge, s):
                return length(*edge) <= factor * min(s, RAY_ARC_CAP * ray_arc(*edge)) and not along_ray(*edge)
            # each triangle: (its horizontal edge, its vertical edge, its diagonal)
            if length(a, d) < length(b, cc):
                tris = [((cc, d), (a, cc), (a, d)), ((a, b), (b, d), (a, d))]
                corners = [(a, cc, d), (a, d, b)]
            else:
                tris = [((a, b), (a, cc), (b, cc)), ((cc, d), (b, d), (b, cc))]
                corners = [(a, cc, b), (b, cc, d)]
            for (eh, ev, diag), tri in zip(tris, corners):
                if short(eh, s_h) and short(ev, s_v) and short(diag, math.hypot(s_h, s_v)):
                    out.add(tuple(sorted(p[0] * w + p[1] for p in tri)))
    return out


def random_range_image(rng, h, w, holes=0.15, jumps=3):
    """A wavy surface 2 m away with rectangular patches pushed nearer (depth jumps) and NaN holes."""
    v, u = np.mgrid[0:h, 0:w].astype(float)
    z = 2.0 + 0.05 * np.sin(u / 3) + 0.03 * np.cos(v / 2) + rng.normal(scale=0.002, size=(h, w))
    for _ in range(jumps):
        r0, c0 = rng.integers(0, h), rng.integers(0, w)
        z[r0:r0 + rng.integers(1, h), c0:c0 + rng.integers(1, w)] -= rng.uniform(0.05, 0.8)
    f = 0.01  # angular step (rad) of a pinhole-like grid
    grid = np.stack([(u - w / 2) * f * z, (v - h / 2) * f * z, z], axis=2)
    grid[rng.random((h, w)) < holes] = np.nan
    return grid


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), h=st.integers(2, 12), w=st.integers(2, 12),
       factor=st.sampled_from([1.5, 3.0, DEFAULT_MAX_EDGE_FACTOR, 10.0]))
def test_range_image_matches_brute_force(seed, h, w, factor):
    rng = np.random.default_rng(sweep(seed))
    grid = random_range_image(rng, h, w, holes=rng.uniform(0, 0.4))
    scan = organized_scan(grid)
    vertices, faces = triangulate_scan(scan, max_edge_factor=factor)
    np.testing.assert_array_equal(vertices, scan.points)
    got = {tuple(sorted(int(scan.grid_index[i]) for i in f)) for f in faces}
    expected = brute_force_faces(grid, factor)
    assert len(faces) == len(expected) == raw_triangle_count(scan, max_edge_factor=factor)
    assert got == expected


def test_range_image_without_rule_has_two_triangles_per_full_cell(rng):
    grid = random_range_image(rng, 30, 40, holes=0.2)
    valid = np.isfinite(grid).all(axis=2)
    cells = valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, :-1] & valid[1:, 1:]
    _, faces = triangulate_scan(organized_scan(grid), max_edge_factor=math.inf)
    assert len(faces) == 2 * cells.sum()
    mesh = trimesh.Trimesh(organized_scan(grid).points, faces, process=False)
    assert mesh.is_winding_consistent


def test_step_discontinuity_drops_exactly_the_bridging_triangles():
    # A wall 3 m away; columns >= 20 are a box face 1 m nearer. Every cell straddling the
    # step has corners on both sides, so both of its triangles bridge it.
    h, w, f = 20, 40, 0.002
    v, u = np.mgrid[0:h, 0:w].astype(float)
    z = np.where(u >= 20, 2.0, 3.0)
    grid = np.stack([(u - w / 2) * f * z, (v - h / 2) * f * z, z], axis=2)
    scan = organized_scan(grid)
    vertices, faces = triangulate_scan(scan)
    straddling = h - 1
    assert len(faces) == 2 * ((h - 1) * (w - 1) - straddling)
    sides = np.isin(faces, np.flatnonzero(u.ravel() >= 20))
    assert np.all(sides.all(axis=1) | ~sides.any(axis=1))  # no triangle touches both surfaces
    edges = trimesh.Trimesh(vertices, faces, process=False).edges_unique_length
    assert edges.max() < 0.1
    assert len(triangulate_scan(scan, max_edge_factor=math.inf)[1]) == 2 * (h - 1) * (w - 1)


@pytest.mark.parametrize("mixed_pixels", [False, True])
def test_thin_bar_in_front_of_a_wall_is_not_bridged(mixed_pixels):
    # A bar two pixels tall, 1.5 m in front of a wall: nearly every vertical edge around it
    # crosses a silhouette (the neighbourhood median alone would be fooled); with mixed
    # pixels (returns halfway between bar and wall) above and below it, even more so.
    h, w, f = 25, 40, 0.004
    v, u = np.mgrid[0:h, 0:w].astype(float)
    z = np.full((h, w), 3.0)
    z[10:12] = 1.5
    if mixed_pixels:
        z[9] = z[12] = 2.25
    grid = np.stack([(u - w / 2) * f * z, (v - h / 2) * f * z, z], axis=2)
    scan = organized_scan(grid)
    _, faces = triangulate_scan(scan)
    depth = scan.points[:, 2][faces]
    assert np.all(depth.max(axis=1) - depth.min(axis=1) < 0.1)  # every triangle on one surface
    on_bar = (depth == 1.5).all(axis=1).sum()
    assert on_bar == 2 * (w - 1)
    wall = (depth == 3.0).all(axis=1).sum()
    wall_cell_rows = 8 + 11 if mixed_pixels else 9 + 12  # cell rows with both pixel rows on the wall
    assert wall == 2 * (w - 1) * wall_cell_rows
    assert len(faces) == on_bar + wall


def test_silhouette_corner_keeps_the_triangle_on_one_surface():
    # One background pixel in the corner of a foreground cell: the shorter diagonal
    # avoids it, so the cell keeps its foreground triangle.
    f = 0.002
    v, u = np.mgrid[0:6, 0:6].astype(float)
    z = np.full((6, 6), 1.0)
    z[3:, 3:] = 2.0  # background in the lower-right block
    grid = np.stack([(u - 3) * f * z, (v - 3) * f * z, z], axis=2)
    scan = organized_scan(grid)
    _, faces = triangulate_scan(scan)
    a, b, c, d = 2 * 6 + 2, 2 * 6 + 3, 3 * 6 + 2, 3 * 6 + 3  # the cell whose corner d is background
    got = {tuple(sorted(int(scan.grid_index[i]) for i in t)) for t in faces}
    assert tuple(sorted((a, b, c))) in got
    assert not any(d in t and (a in t or b in t or c in t) for t in got)


def grazing_plane(incidence_deg: float, h: int = 30, w: int = 30, f: float = 0.003) -> np.ndarray:
    """A range image of the plane n . x = 1 whose normal is ``incidence_deg`` off the central ray."""
    v, u = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(u - w / 2) * f, (v - h / 2) * f, np.ones_like(u)], axis=2)
    n = np.array([0.0, math.sin(math.radians(incidence_deg)), math.cos(math.radians(incidence_deg))])
    t = 1.0 / (rays @ n)
    assert np.all(t > 0)
    return rays * t[..., None]


def test_grazing_plane_is_kept_whole():
    # A plane seen at ~75 degrees incidence: every edge is long, but so is the local spacing,
    # and its vertical edges lie 15 degrees (+- the grid's 2.6-degree half field) off the rays.
    h, w = 30, 30
    assert 90 - 75 - 2.6 > VEIL_ANGLE_DEG
    _, faces = triangulate_scan(organized_scan(grazing_plane(75, h, w)))
    assert len(faces) == 2 * (h - 1) * (w - 1)


def test_veil_along_the_rays_is_dropped():
    # Seen 86 degrees off its normal, the plane's vertical edges lie 4 (+- 2.6) degrees off the
    # rays, inside the veil tolerance: every triangle has such an edge, so none survives, while
    # the length rule alone (math.inf disables both) would keep many.
    grid = grazing_plane(86)
    assert VEIL_ANGLE_DEG > 4 + 2.6
    assert len(triangulate_scan(organized_scan(grid))[1]) == 0
    assert len(triangulate_scan(organized_scan(grid), max_edge_factor=1e6)[1]) == 0
    assert len(triangulate_scan(organized_scan(grid), max_edge_factor=math.inf)[1]) == 2 * 29 * 29
    # the same plane as an unorganized cloud: the Delaunay triangles all have a steep edge too
    points = organized_scan(grid).points
    assert len(triangulate_scan(Scan(points=points))[1]) == 0
    # veil_angle=0 turns the test off alone: the length rule then keeps what it keeps above
    assert len(triangulate_scan(organized_scan(grid), max_edge_factor=1e6, veil_angle=0)[1]) == 2 * 29 * 29
    assert raw_triangle_count(organized_scan(grid), veil_angle=0) == len(
        triangulate_scan(organized_scan(grid), veil_angle=0)[1]) > 0


@pytest.mark.parametrize("angle", [-1.0, 90.0, float("nan")])
def test_bad_veil_angle(angle):
    with pytest.raises(InputError, match="veil_angle"):
        triangulate_scan(organized_scan(grazing_plane(60, 4, 4)), veil_angle=angle)


def test_mixed_pixel_veil_between_box_and_wall_is_dropped():
    # A box face 1 m in front of a wall, with a run of mixed pixels interpolating the depth
    # across four columns at its edge (a sensor's "veil"). Every mixed-pixel triangle has an
    # edge close to the rays; the box and the wall keep all of theirs.
    h, w, f = 20, 40, 0.002
    v, u = np.mgrid[0:h, 0:w].astype(float)
    z = np.where(u < 18, 2.0, 3.0)
    z[:, 18:22] = 2.0 + (u[:, 18:22] - 17) / 5.0  # 2.2 ... 2.8 m
    grid = np.stack([(u - w / 2) * f * z, (v - h / 2) * f * z, z], axis=2)
    scan = organized_scan(grid)
    _, faces = triangulate_scan(scan)
    depth = scan.points[:, 2][faces]
    assert np.all(depth.max(axis=1) - depth.min(axis=1) < 1e-9)  # every triangle on one surface
    assert len(faces) == 2 * (h - 1) * ((18 - 1) + (w - 22 - 1))


def test_height_field_delaunay_covers_the_surface(rng):
    # Random samples of z = 2 + 0.1 sin(2x) cos(3y) over [-0.5, 0.5]^2, seen from the origin.
    n = 4000
    xy = rng.uniform(-0.5, 0.5, size=(n, 2))
    z = 2 + 0.1 * np.sin(2 * xy[:, 0]) * np.cos(3 * xy[:, 1])
    scan = Scan(points=np.column_stack([xy, z]))
    vertices, faces = triangulate_scan(scan)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    # true area by fine quadrature of sqrt(1 + zx^2 + zy^2)
    g = np.linspace(-0.5, 0.5, 801)
    gx, gy = np.meshgrid(g, g)
    zx = 0.2 * np.cos(2 * gx) * np.cos(3 * gy)
    zy = -0.3 * np.sin(2 * gx) * np.sin(3 * gy)
    true_area = np.trapezoid(np.trapezoid(np.sqrt(1 + zx**2 + zy**2), g, axis=1), g)
    # random samples leave a thin uncovered rim along the square's edges
    assert 0.95 * true_area < mesh.area <= 1.001 * true_area
    assert mesh.is_winding_consistent
    edge_use = np.bincount(trimesh.grouping.unique_rows(np.sort(mesh.edges, axis=1))[1])
    assert edge_use.max() <= 2  # edge-manifold
    assert len(faces) == raw_triangle_count(scan)
    normals = mesh.face_normals
    assert np.all(np.einsum("ij,ij->i", normals, mesh.triangles_center) < 0)  # facing the sensor


def test_unorganized_depth_jump_not_bridged(rng):
    # Two overlapping-in-view planes, 1 m apart in depth: no triangle joins them.
    a = np.column_stack([rng.uniform(-0.2, 0.2, (1500, 2)), np.full(1500, 1.0)])
    b = np.column_stack([rng.uniform(0.0, 0.6, (1500, 2)) * 2, np.full(1500, 2.0)])
    b = b[np.abs(b[:, 0] / 2) > 0.2]  # the part of b not hidden behind a
    pts = np.vstack([a, b])
    scan = Scan(points=pts)
    _, faces = triangulate_scan(scan)
    near = np.arange(len(pts)) < len(a)
    mixed = near[faces].any(axis=1) & ~near[faces].all(axis=1)
    assert not mixed.any()
    assert len(faces) > 0.9 * 2 * len(pts)  # both planes still meshed (about 2 triangles per point)
    _, all_faces = triangulate_scan(scan, max_edge_factor=math.inf)
    assert (near[all_faces].any(axis=1) & ~near[all_faces].all(axis=1)).any()


def test_scan_with_faces_keeps_them(tmp_path):
    mesh = trimesh.creation.box()
    path = tmp_path / "box.ply"
    path.write_bytes(mesh.export(file_type="ply"))
    scan = load_scan(path)
    vertices, faces = triangulate_scan(scan)
    np.testing.assert_array_equal(faces, mesh.faces)
    assert raw_triangle_count(scan) == 12


@pytest.mark.parametrize("points", [
    np.array([[0, 0, 1.0]]), np.array([[0, 0, 1.0], [1, 0, 1]]),
    np.column_stack([np.linspace(0, 1, 10), np.linspace(0, 1, 10), np.full(10, 2.0)]),  # collinear
])
def test_degenerate_unorganized_inputs_give_no_faces(points):
    _, faces = triangulate_scan(Scan(points=points))
    assert faces.shape == (0, 3)


def test_plane_through_the_sensor_falls_back_to_its_own_plane(rng):
    # every direction on one great circle: the spherical projection is degenerate
    pts = np.column_stack([rng.uniform(-1, 1, 200), np.zeros(200), rng.uniform(1, 2, 200)])
    _, faces = triangulate_scan(Scan(points=pts), max_edge_factor=math.inf)
    assert len(faces) > 300
    assert trimesh.Trimesh(pts, faces, process=False).area == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("factor", [0, -1, float("nan")])
def test_bad_factor(factor):
    with pytest.raises(InputError, match="max_edge_factor must be a positive number"):
        triangulate_scan(Scan(points=np.eye(3)), max_edge_factor=factor)


def test_real_scans_triangulate():
    mug = load_scan(fixtures.MUG_SCAN)
    v, f = triangulate_scan(mug)
    assert len(v) == len(mug)
    h, w = mug.grid_shape
    full = np.zeros(h * w, bool)
    full[mug.grid_index] = True
    full = full.reshape(h, w)
    cells = (full[:-1, :-1] & full[:-1, 1:] & full[1:, :-1] & full[1:, 1:]).sum()
    assert 0.97 * 2 * cells < len(f) <= 2 * cells  # the rule drops only a few silhouette triangles
    assert raw_triangle_count(mug) == len(f)
    milk = load_scan(fixtures.MILK_SCAN)
    _, f = triangulate_scan(milk)
    assert 1.8 * len(milk) < len(f) < 2.1 * len(milk)


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj", ".PLY"])
def test_save_mesh_round_trip(tmp_path, rng, suffix):
    grid = random_range_image(rng, 15, 20)
    scan = organized_scan(grid)
    vertices, faces = triangulate_scan(scan)
    path = tmp_path / f"raw{suffix}"
    save_mesh(path, vertices, faces)
    loaded = trimesh.load(path, process=False, force="mesh")
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left
    if suffix == ".stl":  # STL stores float32 triangle soups
        np.testing.assert_allclose(loaded.triangles, vertices[faces], rtol=1e-6)
        return
    used = np.unique(faces)
    if suffix == ".obj":  # trimesh's OBJ export drops unreferenced vertices
        # (and prints 8 decimals)
        np.testing.assert_allclose(np.sort(loaded.vertices, axis=0), np.sort(vertices[used], axis=0), atol=1e-8)
        np.testing.assert_allclose(loaded.triangles, vertices[faces], atol=1e-8)
        return
    np.testing.assert_array_equal(loaded.vertices, vertices)  # float64, every vertex kept
    np.testing.assert_array_equal(loaded.faces, faces)


def test_save_mesh_unknown_suffix_writes_nothing(tmp_path):
    with pytest.raises(InputError, match=r"raw\.vtk: unknown mesh format '\.vtk'"):
        save_mesh(tmp_path / "raw.vtk", np.eye(3), [[0, 1, 2]])
    with pytest.raises(InputError, match=r"raw\.ply: faces index vertices outside 0\.\.2"):
        save_mesh(tmp_path / "raw.ply", np.eye(3), [[0, 1, 3]])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("band", [1, 2, 5, 10_000])
def test_banded_count_is_the_whole_grids(band):
    # Counting in bands of cell rows (for memory) gives exactly the triangles of the mesh,
    # whatever the band: each band reads the rows its cells' rule depends on.
    from fixtures.scenes import load_scene
    from worldmodel.mesh import _organized_triangle_count, _veil_cos

    scan = load_scene("bowl", seed=1).scan
    _, faces = triangulate_scan(scan)
    assert _organized_triangle_count(scan, DEFAULT_MAX_EDGE_FACTOR, _veil_cos(None), band=band) == len(faces)
