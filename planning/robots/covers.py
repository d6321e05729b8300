"""Conservative sphere and capsule covers of single shapes, in their link frames.

The compiled checker tests a robot through one of two covers of its shapes (spheres or
capsules); each cover contains the shape it stands for, so a cover that clears an obstacle
proves the shape does.
"""

from __future__ import annotations

import math

import numpy as np

from .shapes import EPS, Shape, point_segment_distances, winding_numbers

# How far, relative to a round shape's radius, its sphere cover may bulge beyond it: spheres
# of radius <= (1 + COVER_EXCESS) * r. 0.1 gives 5 spheres on the Panda's longest capsule.
COVER_EXCESS = 0.1
# At most this many cover spheres along one axis of a box (keeps thin plates affordable).
MAX_CELLS_PER_AXIS = 32
# Voxels along the longest extent of a mesh robot's bounding box, for its covers.
MESH_VOXELS = 16
# Relative slack up to which a cover element just outside another one is absorbed by it.
ABSORB_SLACK = 5e-3
# Largest group (one link's cover elements) searched for elements inside others.
PRUNE_MAX = 512


# ---- covers of single shapes (shape frame) ----------------------------------------------------

def _cylinder_spheres(radius: float, length: float, excess: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres on the axis covering a cylinder (or a capsule) along z, centred.

    Centres sit at both ends and at equal steps ``2h`` between; every point of the
    cylinder is then within ``h`` axially of a centre, so radius ``sqrt(r^2 + h^2)`` covers
    it. Capsule caps are covered by the end spheres (their radius is at least ``r``).
    """
    h_max = radius * math.sqrt((1 + excess) ** 2 - 1)
    n = max(1, math.ceil(length / (2 * h_max))) if length > 0 else 0
    h = length / (2 * n) if n else 0.0
    z = np.linspace(-length / 2, length / 2, n + 1)
    centres = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    return centres, np.full(len(z), math.hypot(radius, h))


def _box_spheres(size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumscribed spheres of a grid of near-cubic cells of edge about half the box's
    thinnest edge: each sphere reaches at most ~0.18 of that edge beyond any face (flatter
    cells would bulge less through the big faces but far more through the small ones)."""
    h = max(float(np.min(size)) / 2, EPS)
    counts = np.minimum(np.maximum(1, np.ceil(size / h - 1e-9)).astype(int), MAX_CELLS_PER_AXIS)
    cell = size / counts
    axes = [(-size[i] / 2 + cell[i] * (np.arange(counts[i]) + 0.5)) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, np.full(len(centres), 0.5 * float(np.linalg.norm(cell)))


def _box_capsules(size: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules along the box's longest axis over a grid of near-square cells of its
    cross-section (edge about half the smaller cross-section edge); each runs the full
    length, since its caps must reach the end corners, so they bulge by their radius there."""
    k = int(np.argmax(size))
    u, v = [i for i in range(3) if i != k]
    h = max(min(size[u], size[v]) / 2, EPS)
    nu = min(MAX_CELLS_PER_AXIS, max(1, math.ceil(size[u] / h - 1e-9)))
    nv = min(MAX_CELLS_PER_AXIS, max(1, math.ceil(size[v] / h - 1e-9)))
    cu, cv = size[u] / nu, size[v] / nv
    gu = -size[u] / 2 + cu * (np.arange(nu) + 0.5)
    gv = -size[v] / 2 + cv * (np.arange(nv) + 0.5)
    uu, vv = [g.ravel() for g in np.meshgrid(gu, gv, indexing="ij")]
    a = np.zeros((len(uu), 3))
    a[:, u], a[:, v], a[:, k] = uu, vv, -size[k] / 2
    b = a.copy()
    b[:, k] = size[k] / 2
    return a, b, np.full(len(uu), 0.5 * math.hypot(cu, cv))


def _triangle_box_overlap(tri: np.ndarray, centre: np.ndarray, half: float) -> np.ndarray:
    """Separating-axis test of triangles against axis-aligned cubes (Akenine-Moller), row by
    row: tri (N, 3, 3), centre (N, 3), half-edge ``half``; (N,) bool, touching counts."""
    v = tri - centre[:, None]
    h = half * (1 + 1e-9) + 1e-12
    hit = np.all((v.min(axis=1) <= h) & (v.max(axis=1) >= -h), axis=1)
    e = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)  # (N, 3, 3)
    n = np.cross(e[:, 0], e[:, 1])
    hit &= np.abs(np.einsum("ij,ij->i", n, v[:, 0])) <= h * np.abs(n).sum(axis=1)
    for i in range(3):
        for j in range(3):
            a = np.cross(np.eye(3)[i], e[:, j])  # (N, 3)
            proj = np.einsum("nkj,nj->nk", v, a)
            r = h * np.abs(a).sum(axis=1)
            hit &= (proj.min(axis=1) <= r) & (proj.max(axis=1) >= -r)
    return hit


def _mesh_voxels(vertices: np.ndarray, faces: np.ndarray, voxels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Voxels that together contain a mesh (its solid if watertight, else its surface).

    Kept: every voxel a triangle touches (exact triangle-box test) and, for a watertight
    mesh, every voxel whose centre is inside (winding number). That covers the solid: a
    voxel holding a solid point has its centre inside or is crossed by the surface.

    Returns
    -------
    cells : (M, 3) int64
        Voxel indices.
    interior : (M,) bool
        Voxels with the centre inside that no triangle touches.
    origin : (3,) float64
        Corner of voxel (0, 0, 0), mesh frame.
    pitch : float
        Voxel edge, metres.
    """
    import trimesh

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    pitch = max(float(np.max(hi - lo)) / voxels, 1e-6)
    n = np.maximum(1, np.ceil((hi - lo) / pitch - 1e-9).astype(np.int64))
    tri = vertices[faces]
    t_lo = np.clip(np.floor((tri.min(axis=1) - lo) / pitch).astype(np.int64), 0, n - 1)
    t_hi = np.clip(np.floor((tri.max(axis=1) - lo) / pitch).astype(np.int64), 0, n - 1)
    span = t_hi - t_lo + 1
    count = span.prod(axis=1)
    owner = np.repeat(np.arange(len(tri)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    sp = span[owner]
    offset = np.column_stack([local // (sp[:, 1] * sp[:, 2]), (local // sp[:, 2]) % sp[:, 1], local % sp[:, 2]])
    cand = t_lo[owner] + offset
    hit = _triangle_box_overlap(tri[owner], lo + (cand + 0.5) * pitch, pitch / 2)
    surface = np.unique(cand[hit], axis=0)
    inner = np.zeros((0, 3), dtype=np.int64)
    if trimesh.Trimesh(vertices, faces, process=False).is_watertight:
        grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), axis=-1).reshape(-1, 3)
        occupied = np.zeros(tuple(n), dtype=bool)
        occupied[tuple(surface.T)] = True
        grid = grid[~occupied.ravel()]  # only voxels off the surface need the inside test
        inner = grid[np.abs(winding_numbers(vertices, faces, lo + (grid + 0.5) * pitch)) > 0.5]
    cells = np.concatenate([surface, inner])
    interior = np.concatenate([np.zeros(len(surface), dtype=bool), np.ones(len(inner), dtype=bool)])
    return cells, interior, lo, pitch


def _merge_interior(cells: np.ndarray, interior: np.ndarray, origin: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres over voxels: full aligned 8x8x8, 4x4x4 and 2x2x2 blocks of interior voxels
    become one sphere each (circumscribing the block), every other voxel its own sphere."""
    centres, radii = [], []
    rest = cells[interior]
    for size in (8, 4, 2):
        if len(rest) == 0:
            break
        block = rest // size
        uniq, inv, counts = np.unique(block, axis=0, return_inverse=True, return_counts=True)
        full = counts == size**3
        centres.append(origin + (uniq[full] * size + size / 2) * pitch)
        radii.append(np.full(int(full.sum()), math.sqrt(3) / 2 * size * pitch))
        rest = rest[~full[inv.ravel()]]
    unit = np.concatenate([cells[~interior], rest])
    centres.append(origin + (unit + 0.5) * pitch)
    radii.append(np.full(len(unit), math.sqrt(3) / 2 * pitch))
    return np.concatenate(centres), np.concatenate(radii)


def _mesh_capsules(cells: np.ndarray, origin: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of consecutive voxels along x as capsules (the segment through the centres of a
    run, with the voxel's circumradius, contains every voxel of the run)."""
    order = np.lexsort((cells[:, 0], cells[:, 2], cells[:, 1]))
    idx = cells[order]
    new_run = np.ones(len(idx), dtype=bool)
    new_run[1:] = np.any(idx[1:, 1:] != idx[:-1, 1:], axis=1) | (idx[1:, 0] != idx[:-1, 0] + 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], len(idx)) - 1
    c = origin + (idx + 0.5) * pitch
    return c[starts], c[ends], np.full(len(starts), pitch * math.sqrt(3) / 2)


def shape_covers(shape: Shape, excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS
                 ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Conservative sphere and capsule covers of one shape, in its link frame.

    Spheres: a sphere shape is itself; cylinders and capsules get spheres along the axis
    (radius at most ``(1 + excess) r``); boxes a grid of near-cubic cell spheres; meshes voxel spheres
    (``voxels`` along the longest extent), full blocks of interior voxels merged.
    Capsules: a sphere is one capsule with ``a == b``; a cylinder of radius r and length l
    the capsule with the same axis segment and radius (it contains the cylinder); boxes
    parallel capsules along the longest edge; meshes runs of voxels.

    Parameters
    ----------
    shape : Shape
    excess : float
        Allowed relative bulge of the sphere cover.
    voxels : int
        Mesh voxel resolution.

    Returns
    -------
    spheres : (centres (K, 3), radii (K,))
        Link frame, metres.
    capsules : (a (K', 3), b (K', 3), radii (K',))
        Link frame, metres.
    """
    if shape.kind == "sphere":
        c, r = np.zeros((1, 3)), np.array([shape.radius])
        a, b, rc = c, c, r
    elif shape.kind in ("cylinder", "capsule"):
        c, r = _cylinder_spheres(shape.radius, shape.length, excess)
        half = np.array([[0.0, 0.0, shape.length / 2]])
        a, b, rc = -half, half, np.array([shape.radius])
    elif shape.kind == "box":
        c, r = _box_spheres(shape.size)
        a, b, rc = _box_capsules(shape.size)
    else:
        cells, interior, origin, pitch = _mesh_voxels(shape.vertices, shape.faces, voxels)
        c, r = _merge_interior(cells, interior, origin, pitch)
        a, b, rc = _mesh_capsules(cells, origin, pitch)
    rot, t = shape.local[:3, :3], shape.local[:3, 3]
    return (c @ rot.T + t, r), (a @ rot.T + t, b @ rot.T + t, rc)


def prune_contained(a: np.ndarray, b: np.ndarray, r: np.ndarray, group: np.ndarray,
                     slack: float = ABSORB_SLACK) -> tuple[np.ndarray, np.ndarray]:
    """Drop capsules lying in another capsule of the same group (link).

    A capsule is the convex hull of its two end balls and capsules are convex, so capsule i
    lies in capsule j exactly when both end balls do. URDFs round their angles (the Panda's
    ``rpy="1.57 ..."``), leaving end spheres a few micrometres outside their cylinder's
    capsule; a capsule sticking out by at most ``slack * r_j`` is still absorbed, and capsule
    j grows by that much so the cover stays conservative. Of identical capsules the first
    is kept. Groups larger than ``PRUNE_MAX`` (voxel covers of meshes, whose equal voxel
    spheres never contain one another) are left as they are.

    Returns
    -------
    keep : (K',) int64
        Indices of the capsules kept.
    radii : (K,) float64
        Radii, grown where capsules were absorbed.
    """
    r = r.copy()
    keep = np.ones(len(r), dtype=bool)
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        if not 2 <= len(idx) <= PRUNE_MAX:
            continue
        ai, bi, ri = a[idx], b[idx], r[idx]
        # out[i, j]: how far capsule i reaches beyond capsule j.
        da = point_segment_distances(ai[:, None], ai[None], bi[None])
        db = point_segment_distances(bi[:, None], ai[None], bi[None])
        out = np.maximum(da, db) + ri[:, None] - ri[None]
        inside = out <= slack * ri[None]
        np.fill_diagonal(inside, False)
        # Larger capsules absorb first, so chains of near-containment end in one capsule.
        for i in np.argsort(ri, kind="stable"):
            for j in np.flatnonzero(inside[i]):
                if keep[idx[j]] and not (inside[j, i] and j > i):
                    keep[idx[i]] = False
                    r[idx[j]] = max(r[idx[j]], r[idx[j]] + out[i, j])
                    break
    return np.flatnonzero(keep), r

