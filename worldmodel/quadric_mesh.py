"""Display mesh of a general quadric patch: marching tetrahedra on a grid over its bounds."""

from __future__ import annotations

import numpy as np

from .quadric import check_coefficients, quadric_value

# Six tetrahedra sharing the cube diagonal 0-6 (corner k at bit offsets x=1, y=2, z=4).
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
_TETS = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
_EDGES = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]


def _edge(a: int, b: int) -> int:
    return _EDGES.index((min(a, b), max(a, b)))


def _cases() -> tuple[np.ndarray, np.ndarray]:
    """Per sign pattern of the 4 vertices (bit i = vertex i inside): up to two triangles as
    edge indices, oriented so the normal points to the positive side."""
    tris = np.full((16, 2, 3), -1, dtype=np.int64)
    count = np.zeros(16, dtype=np.int64)
    for case in range(16):
        inside = [i for i in range(4) if case >> i & 1]
        outside = [i for i in range(4) if not case >> i & 1]
        if len(inside) in (0, 4):
            continue
        if len(inside) in (1, 3):
            lone = inside[0] if len(inside) == 1 else outside[0]
            rest = [i for i in range(4) if i != lone]
            tris[case, 0] = [_edge(lone, r) for r in rest]
            count[case] = 1
        else:
            a, b = inside
            c, d = outside
            tris[case, 0] = [_edge(a, c), _edge(a, d), _edge(b, d)]
            tris[case, 1] = [_edge(a, c), _edge(b, d), _edge(b, c)]
            count[case] = 2
    return tris, count


_CASE_TRIS, _CASE_COUNT = _cases()


def quadric_patch_mesh(coefficients: np.ndarray, bounds: np.ndarray, sections: int = 32):
    """The surface ``f(x) = 0`` of a quadric inside an axis-aligned box, as a triangle mesh.

    Parameters
    ----------
    coefficients : (10,) float64
        ``(a, b, c, f, g, h, u, v, w, d)``.
    bounds : (2, 3) float64, metres
        ``[min xyz, max xyz]`` of the patch.
    sections : int
        Display resolution; the grid has ``max(4, sections // 2)`` cells per axis (the
        mesh has O(sections^2) triangles).

    Returns
    -------
    trimesh.Trimesh
        Vertices interpolated on the grid edges where ``f`` changes sign, triangles with
        normals toward ``f > 0``; empty when the surface misses the box.
    """
    import trimesh

    q = check_coefficients(coefficients)
    b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    n = max(4, int(sections) // 2)
    axes = [np.linspace(b[0, i], b[1, i], n + 1) if b[1, i] > b[0, i] else np.array([b[0, i], b[0, i] + 1e-9])
            for i in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    grid = np.stack([gx, gy, gz], axis=-1)
    shape = np.array(grid.shape[:3])
    vals = quadric_value(q, grid.reshape(-1, 3)).reshape(grid.shape[:3])
    scale = np.abs(vals).max()
    vals = np.where(vals == 0, 1e-12 * (scale if scale > 0 else 1.0), vals)
    cells = np.stack(np.meshgrid(*[np.arange(s - 1) for s in shape], indexing="ij"), -1).reshape(-1, 3)
    corner = cells[:, None, :] + _CORNERS[None, :, :]  # (C, 8, 3)
    flat = np.ravel_multi_index(corner.reshape(-1, 3).T, shape).reshape(-1, 8)
    tet = flat[:, _TETS].reshape(-1, 4)  # (6C, 4) grid-point indices
    v = vals.ravel()[tet]
    case = ((v < 0) * (1 << np.arange(4))).sum(axis=1)
    active = _CASE_COUNT[case] > 0
    tet, v, case = tet[active], v[active], case[active]
    if len(tet) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), process=False)
    pts = grid.reshape(-1, 3)
    e = np.array(_EDGES)
    ia, ib = tet[:, e[:, 0]], tet[:, e[:, 1]]  # (T, 6)
    va, vb = v[:, e[:, 0]], v[:, e[:, 1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(va / (va - vb), 0.0, 1.0)
    t = np.where(np.isfinite(t), t, 0.5)
    edge_pts = pts[ia] + t[..., None] * (pts[ib] - pts[ia])  # (T, 6, 3)
    faces = []
    for k in range(2):
        sel = _CASE_COUNT[case] > k
        tri = _CASE_TRIS[case[sel], k]  # (S, 3) edge indices
        rows = np.flatnonzero(sel)
        faces.append(edge_pts[rows[:, None], tri])
    tris = np.concatenate(faces)  # (F, 3, 3)
    # Orient every triangle so its normal follows grad f (toward f > 0).
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    centre = tris.mean(axis=1)
    a_, b_, c_, f_, g_, h_, u_, v_, w_, _ = q
    grad = np.column_stack([a_ * centre[:, 0] + h_ * centre[:, 1] + g_ * centre[:, 2] + u_,
                            h_ * centre[:, 0] + b_ * centre[:, 1] + f_ * centre[:, 2] + v_,
                            g_ * centre[:, 0] + f_ * centre[:, 1] + c_ * centre[:, 2] + w_])
    flip = np.einsum("ij,ij->i", normal, grad) < 0
    tris[flip] = tris[flip][:, ::-1]
    keep = np.linalg.norm(normal, axis=1) > 0
    tris = tris[keep]
    verts = tris.reshape(-1, 3)
    mesh = trimesh.Trimesh(verts, np.arange(len(verts)).reshape(-1, 3), process=False)
    mesh.merge_vertices()
    return mesh
