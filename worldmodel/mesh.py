"""The raw triangulated scan: the baseline every benchmark compares the world model with.

It must be faithful, never decimated: every finite point of the scan is a vertex, and
triangles connect neighbouring samples of the same surface but never bridge a depth
discontinuity (the gap between a foreground object and what lies behind it).

The discontinuity rule
----------------------
A triangle is dropped when one of its edges is longer than ``max_edge_factor`` times the
*local point spacing* ``s`` (default factor :data:`DEFAULT_MAX_EDGE_FACTOR` = 5).

- **Organized scans** (range images): every grid cell whose four corners are finite gets
  two triangles, split along its shorter 3-D diagonal. The spacing is measured per grid
  direction, because a surface seen at a grazing angle is stretched along one of them:
  ``s_h`` (``s_v``) for a cell is the median length of the horizontal (vertical)
  grid-neighbour edges between finite points in the 3 x 3 block of cells centred on it
  (up to 12 each). Thin objects, silhouettes and mixed pixels put many long edges into
  such a block and would inflate the median, so ``s`` is capped, per edge, at
  :data:`RAY_ARC_CAP` (4) *ray arcs*: the distance between the edge's two rays at the
  nearer end's range (the spacing the sensor's angular step gives a surface facing it;
  the rays start at the VIEWPOINT). With the default factor no edge longer than 20 ray
  arcs survives, which is a surface seen more than 87 degrees off its normal, or a jump.
  The rule is applied per *triangle*: its horizontal edge is compared with
  ``factor * min(s_h, 4 arc)``, its vertical edge with ``factor * min(s_v, 4 arc)`` and
  its diagonal with ``factor * min(hypot(s_h, s_v), 4 arc)``. A cell on a silhouette thus
  keeps the triangle whose three corners lie on the same surface.
- **Veils** (both kinds of scan): a triangle is also dropped when one of its edges points
  within :data:`VEIL_ANGLE_DEG` (10) degrees of the viewing ray at its nearer end. Such an
  edge runs nearly along the line of sight: it spans a depth jump between a foreground
  silhouette and what lies behind it (or a run of mixed pixels), or a surface seen more than
  80 degrees off its normal, where the samples say little about the surface between them.
  The length rule alone keeps such "veil" triangles where the local spacing is itself
  stretched (up to 20 ray arcs); a veil is no surface the sensor saw, and a benchmark that
  takes it for an obstacle charges the world model for missing a phantom. This is PCL's
  ``OrganizedFastMesh`` shadow test (its default tolerance is 12.5 degrees). On the
  simulated bench scenes (seed 0, ``benchmarks/veils.py``) it drops 226 (corner), 69 (pipe
  rack) and 172 (quadric zoo) triangles whose centroid is more than 4 noise sigmas off every
  true surface, and 24, 68 and 49 within that distance (of 92 k, 71 k and 39 k triangles),
  and 244 of the corner's 245 triangles with an edge longer than 12 cm.
- **Unorganized scans**: 2.5-D Delaunay triangulation of the points' directions seen
  from the sensor (azimuth and elevation about the viewpoint, measured from the mean
  viewing direction). ``s`` for a triangle is the median, over its three corners, of each
  corner's median distance to its 8 nearest neighbours in 3-D; every edge is compared
  with ``factor * s``. This also removes the long slivers Delaunay adds along the
  outline of the projected points.
- **Scans that carry faces** (PLY meshes) keep their faces as they are.

Generated triangles are wound consistently, facing the sensor.

Why a median of neighbour distances: it adapts to range (spacing grows with distance),
to range noise and to grazing surfaces (all edges in one direction long), while the few
edges that cross a silhouette are outliers among the 12.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .errors import InputError
from .scan import Scan
from .tolerances import spread

DEFAULT_MAX_EDGE_FACTOR = 5.0
#: A triangle with an edge within this angle of its nearer end's viewing ray is a veil.
VEIL_ANGLE_DEG = 10.0
#: On range images the local spacing is capped at this many ray arcs (see the module doc).
RAY_ARC_CAP = 4.0
_KNN = 8
_MESH_SUFFIXES = (".ply", ".stl", ".obj")


def _veil_cos(veil_angle: float | None) -> float:
    """The cosine an edge's angle to the ray must exceed to make its triangle a veil
    (2.0, which none exceeds, for 0 degrees: no veil test)."""
    a = VEIL_ANGLE_DEG if veil_angle is None else float(veil_angle)
    if not 0 <= a < 90:  # also rejects NaN
        raise InputError(f"veil_angle must be in [0, 90) degrees (0 disables the veil test), got {veil_angle}")
    return math.cos(math.radians(a)) if a > 0 else 2.0


def _factor(max_edge_factor: float | None) -> float:
    f = DEFAULT_MAX_EDGE_FACTOR if max_edge_factor is None else float(max_edge_factor)
    if not f > 0:  # also rejects NaN
        raise InputError(f"max_edge_factor must be a positive number (inf disables the rule), got {max_edge_factor}")
    return f


def _nanmedian_rows(values: np.ndarray) -> np.ndarray:
    """Median of the finite entries of each row of (M, K) values (every row has one)."""
    v = np.where(np.isfinite(values), values, np.inf)
    v.sort(axis=1)
    k = np.isfinite(v).sum(axis=1)
    lo = np.take_along_axis(v, ((k - 1) // 2)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(v, (k // 2)[:, None], axis=1)[:, 0]
    return 0.5 * (lo + hi)


def _length(d: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", d, d))


def _ray_arc(up: np.ndarray, rp: np.ndarray, uq: np.ndarray, rq: np.ndarray) -> np.ndarray:
    """Distance between two rays (unit directions ``u``, ranges ``r``) at the nearer range.

    ``min(rp, rq) * angle(up, uq)``: the spacing the sensor's angular step gives a surface
    facing it; NaN where either is NaN. ``2 asin(chord / 2)`` is the angle between unit
    vectors, accurate for tiny angles.
    """
    chord = _length(up - uq)
    return np.minimum(rp, rq) * 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))


def _along_ray(up: np.ndarray, rp: np.ndarray, uq: np.ndarray, rq: np.ndarray, edge: np.ndarray,
               length: np.ndarray, veil_cos: float) -> np.ndarray:
    """Whether edges (vectors ``edge`` of length ``length`` between points with unit rays
    ``u`` and ranges ``r``) point closer to the nearer end's ray than the angle whose
    cosine is ``veil_cos``; False where anything is NaN or the edge has no length."""
    near = np.where((rp <= rq)[..., None], up, uq)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.einsum("...i,...i->...", near, edge)) / length
    return cos > veil_cos


def _organized_cells(scan: Scan, factor: float, veil_cos: float):
    """The valid cells of a range image and which of their two triangles survive
    (:func:`_grid_cells` on the whole grid)."""
    h, w = scan.grid_shape
    return _grid_cells(h, w, scan.grid_index, scan.points, scan.sensor_origin, factor, veil_cos)


def _organized_triangle_count(scan: Scan, factor: float, veil_cos: float, band: int = 256) -> int:
    """How many triangles survive, counted in bands of ``band`` cell rows: a cell's rule
    reads the edges of the 3 x 3 cells around it, so a band with one row of points above
    and two below gives its cells exactly the whole grid's answer, in a fraction of the
    memory."""
    h, w = scan.grid_shape
    rows = scan.grid_index // w
    origin = scan.sensor_origin
    total = 0
    for r0 in range(0, max(h - 1, 0), band):
        r1 = min(r0 + band, h - 1)
        s0, s1 = max(r0 - 1, 0), min(r1 + 2, h)
        sel = (rows >= s0) & (rows < s1)
        corners, _, keep = _grid_cells(s1 - s0, w, scan.grid_index[sel] - s0 * w, scan.points[sel], origin, factor,
                                     veil_cos)
        if len(corners):
            top = rows[sel][corners[:, 0]]  # grid row of each cell's top-left corner
            mine = (top >= r0) & (top < r1)
            total += int(keep[mine].sum())
    return total


def _grid_cells(h: int, w: int, grid_index: np.ndarray, points: np.ndarray, origin: np.ndarray,
                factor: float, veil_cos: float):
    """The valid cells of a range image (``h`` x ``w``, ``points`` at the flat cells
    ``grid_index``) and which of their two triangles survive.

    Returns
    -------
    corners : (M, 4) int64
        Point indices of the corners a (top-left), b (top-right), c (bottom-left),
        d (bottom-right) of every cell whose four corners are finite.
    split_ad : (M,) bool
        True where the cell is split along a-d (the shorter diagonal), else along b-c.
    keep : (M, 2) bool
        Whether the first / second triangle of the cell passes the discontinuity rule.
    """
    n = len(points)
    empty = (np.zeros((0, 4), np.int64), np.zeros(0, bool), np.zeros((0, 2), bool))
    if h < 2 or w < 2:
        return empty
    index = np.full(h * w, -1, dtype=np.int64)
    index[grid_index] = np.arange(n)
    index = index.reshape(h, w)
    valid = (index[:-1, :-1] >= 0) & (index[:-1, 1:] >= 0) & (index[1:, :-1] >= 0) & (index[1:, 1:] >= 0)
    rows, cols = np.nonzero(valid)
    if len(rows) == 0:
        return empty
    p = points
    grid = np.full((h, w, 3), np.nan)
    grid.reshape(-1, 3)[grid_index] = p
    ray = p - origin
    ranges = _length(ray)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = ray / ranges[:, None]  # a point at the sensor itself gets NaN: no edge to it survives
    unit_grid = np.full((h, w, 3), np.nan)
    unit_grid.reshape(-1, 3)[grid_index] = unit
    range_grid = np.full((h, w), np.nan)
    range_grid.reshape(-1)[grid_index] = ranges
    # Grid-neighbour edge lengths, NaN where an end is missing, padded by one NaN on every
    # side so the 3 x 3 block of cells around any cell can be read without bounds checks.
    horiz = np.full((h + 2, w + 1), np.nan)
    horiz[1:-1, 1:-1] = _length(grid[:, 1:] - grid[:, :-1])
    vert = np.full((h + 1, w + 2), np.nan)
    vert[1:-1, 1:-1] = _length(grid[1:] - grid[:-1])
    # Cell (r, c) has horizontal edges (r, c) and (r+1, c), vertical edges (r, c) and
    # (r, c+1); its block spans horizontal rows r-1..r+2, cols c-1..c+1 and vertical rows
    # r-1..r+1, cols c-1..c+2 (in padded coordinates: +1).
    spacing_h = _nanmedian_rows(np.stack([horiz[rows + dr, cols + dc] for dr in range(4) for dc in range(3)], axis=1))
    spacing_v = _nanmedian_rows(np.stack([vert[rows + dr, cols + dc] for dr in range(3) for dc in range(4)], axis=1))
    top, bottom = horiz[rows + 1, cols + 1], horiz[rows + 2, cols + 1]
    left, right = vert[rows + 1, cols + 1], vert[rows + 1, cols + 2]
    a, b = index[rows, cols], index[rows, cols + 1]
    c, d = index[rows + 1, cols], index[rows + 1, cols + 1]
    diag_ad = _length(p[a] - p[d])
    diag_bc = _length(p[b] - p[c])
    split_ad = diag_ad < diag_bc
    diag_p, diag_q = np.where(split_ad, a, b), np.where(split_ad, d, c)
    # The cap: RAY_ARC_CAP ray arcs of each edge (padded like horiz / vert).
    arc_h = np.full_like(horiz, np.nan)
    arc_h[1:-1, 1:-1] = _ray_arc(unit_grid[:, :-1], range_grid[:, :-1], unit_grid[:, 1:], range_grid[:, 1:])
    arc_v = np.full_like(vert, np.nan)
    arc_v[1:-1, 1:-1] = _ray_arc(unit_grid[:-1], range_grid[:-1], unit_grid[1:], range_grid[1:])
    cap = RAY_ARC_CAP
    limit_top = factor * np.minimum(spacing_h, cap * arc_h[rows + 1, cols + 1])
    limit_bottom = factor * np.minimum(spacing_h, cap * arc_h[rows + 2, cols + 1])
    limit_left = factor * np.minimum(spacing_v, cap * arc_v[rows + 1, cols + 1])
    limit_right = factor * np.minimum(spacing_v, cap * arc_v[rows + 1, cols + 2])
    arc_diag = _ray_arc(unit[diag_p], ranges[diag_p], unit[diag_q], ranges[diag_q])
    limit_diag = factor * np.minimum(np.hypot(spacing_h, spacing_v), cap * arc_diag)
    diag_ok = np.where(split_ad, diag_ad, diag_bc) <= limit_diag
    top_ok, bottom_ok = top <= limit_top, bottom <= limit_bottom
    left_ok, right_ok = left <= limit_left, right <= limit_right
    if not math.isinf(factor):
        # The veil test (module doc), on the same edges in the same padded layout.
        veil_h = np.zeros_like(horiz, dtype=bool)
        veil_h[1:-1, 1:-1] = _along_ray(unit_grid[:, :-1], range_grid[:, :-1], unit_grid[:, 1:], range_grid[:, 1:],
                                        grid[:, 1:] - grid[:, :-1], horiz[1:-1, 1:-1], veil_cos)
        veil_v = np.zeros_like(vert, dtype=bool)
        veil_v[1:-1, 1:-1] = _along_ray(unit_grid[:-1], range_grid[:-1], unit_grid[1:], range_grid[1:],
                                        grid[1:] - grid[:-1], vert[1:-1, 1:-1], veil_cos)
        top_ok &= ~veil_h[rows + 1, cols + 1]
        bottom_ok &= ~veil_h[rows + 2, cols + 1]
        left_ok &= ~veil_v[rows + 1, cols + 1]
        right_ok &= ~veil_v[rows + 1, cols + 2]
        diag_ok &= ~_along_ray(unit[diag_p], ranges[diag_p], unit[diag_q], ranges[diag_q],
                               p[diag_q] - p[diag_p], np.where(split_ad, diag_ad, diag_bc), veil_cos)
    # a-d split: (a, c, d) uses left + bottom, (a, d, b) uses top + right;
    # b-c split: (a, c, b) uses left + top, (b, c, d) uses right + bottom.
    first = np.where(split_ad, left_ok & bottom_ok, left_ok & top_ok)
    second = np.where(split_ad, top_ok & right_ok, right_ok & bottom_ok)
    keep = np.column_stack([first & diag_ok, second & diag_ok])
    return np.column_stack([a, b, c, d]), split_ad, keep


def _organized_faces(scan: Scan, factor: float, veil_cos: float) -> np.ndarray:
    corners, split_ad, keep = _organized_cells(scan, factor, veil_cos)
    a, b, c, d = corners.T
    # The same winding in every cell; _face_sensor then turns the whole mesh to the sensor.
    first = np.where(split_ad[:, None], np.column_stack([a, c, d]), np.column_stack([a, c, b]))
    second = np.where(split_ad[:, None], np.column_stack([a, d, b]), np.column_stack([b, c, d]))
    faces = np.stack([first, second], axis=1)[keep]
    return _face_sensor(scan, faces.reshape(-1, 3).astype(np.int64))


def _face_sensor(scan: Scan, faces: np.ndarray) -> np.ndarray:
    """Flip a consistently wound mesh, as a whole, if most of it faces away from the sensor.

    Flipping triangles one by one would break the winding on noisy grazing surfaces, so
    the vote is global.
    """
    if len(faces) == 0:
        return faces
    p = scan.points
    normals = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    towards = np.einsum("ij,ij->i", normals, p[faces[:, 0]] - scan.sensor_origin) < 0
    return faces if 2 * int(towards.sum()) >= len(faces) else faces[:, [0, 2, 1]]


def _projection(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth/elevation (K, 2) of the points seen from the sensor, and which points (K,) they are."""
    d = scan.points - scan.sensor_origin
    r = np.linalg.norm(d, axis=1)
    scale = float(r.max()) if len(r) else 0.0
    use = np.flatnonzero(r > 1e-9 * max(scale, 1.0))
    if len(use) == 0:
        return np.zeros((0, 2)), use
    unit = d[use] / r[use, None]
    forward = unit.mean(axis=0)
    if np.linalg.norm(forward) < 0.1:
        # Points all around the sensor: fall back to the sensor's own optical (z) axis.
        qw, qx, qy, qz = scan.viewpoint[3:]
        forward = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
    forward = forward / np.linalg.norm(forward)
    helper = np.eye(3)[np.argmin(np.abs(forward))]
    right = np.cross(helper, forward)
    right /= np.linalg.norm(right)
    up = np.cross(forward, right)
    x, y, z = unit @ right, unit @ up, unit @ forward
    return np.column_stack([np.arctan2(x, z), np.arctan2(y, np.hypot(x, z))]), use


def _delaunay(scan: Scan) -> np.ndarray:
    """Triangles (T, 3) of the 2.5-D Delaunay triangulation in the sensor's projection."""
    from scipy.spatial import Delaunay, QhullError

    uv, use = _projection(scan)
    if len(use) < 3:
        return np.zeros((0, 3), np.int64)
    centred = scan.points[use] - scan.points[use].mean(axis=0)
    std, tol = spread(scan.points[use])
    if std[1] <= tol:
        return np.zeros((0, 3), np.int64)  # collinear (or coincident): no surface to mesh
    try:
        tri = Delaunay(uv)
    except QhullError:
        # All directions on one great circle (e.g. a plane through the sensor): triangulate
        # in the points' own best-fit plane instead.
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        try:
            tri = Delaunay(centred @ vt[:2].T)
        except QhullError:
            return np.zeros((0, 3), np.int64)
    simplices = tri.simplices
    q = tri.points[simplices]
    # Qhull leaves the winding of its simplices arbitrary; make it the same in the plane
    # of projection, hence consistent over the whole 3-D mesh.
    cross = ((q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1])
             - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0]))
    simplices = np.where((cross < 0)[:, None], simplices[:, [0, 2, 1]], simplices)
    return use[simplices].astype(np.int64)


def _unorganized_faces(scan: Scan, factor: float, veil_cos: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    faces = _face_sensor(scan, _delaunay(scan))
    if len(faces) == 0 or math.isinf(factor):
        return faces
    p = scan.points
    k = min(_KNN, len(p) - 1)
    dist, _ = cKDTree(p).query(p, k=k + 1)
    point_spacing = np.median(dist[:, 1:], axis=1)
    spacing = np.median(point_spacing[faces], axis=1)
    e0 = np.linalg.norm(p[faces[:, 1]] - p[faces[:, 0]], axis=1)
    e1 = np.linalg.norm(p[faces[:, 2]] - p[faces[:, 1]], axis=1)
    e2 = np.linalg.norm(p[faces[:, 0]] - p[faces[:, 2]], axis=1)
    keep = np.maximum(np.maximum(e0, e1), e2) <= factor * spacing
    ray = p - scan.sensor_origin
    ranges = _length(ray)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = ray / ranges[:, None]
    for (i, j), e in zip(((0, 1), (1, 2), (2, 0)), (e0, e1, e2)):
        a, b = faces[:, i], faces[:, j]
        keep &= ~_along_ray(unit[a], ranges[a], unit[b], ranges[b], p[b] - p[a], e, veil_cos)
    return faces[keep]


def triangulate_scan(scan: Scan, max_edge_factor: float | None = None,
                     veil_angle: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The raw triangulated scan: every finite point a vertex, no decimation.

    Parameters
    ----------
    scan : Scan
    max_edge_factor : float, optional
        Drop triangles with an edge longer than this many local point spacings (see the
        module docstring for the rule); default :data:`DEFAULT_MAX_EDGE_FACTOR` (5);
        ``math.inf`` keeps every triangle (veils too).
    veil_angle : float, optional
        Drop triangles with an edge within this many degrees of its nearer end's viewing
        ray (the veil test, module docstring); default :data:`VEIL_ANGLE_DEG` (10); 0
        disables it.

    Returns
    -------
    vertices : (V, 3) float64, metres, scan frame
        ``scan.points`` (V = len(scan)).
    faces : (F, 3) int64
        Triangles as indices into ``vertices``. Organized scans: range-image triangles,
        two per grid cell with four finite corners, minus those bridging depth
        discontinuities. Unorganized scans: 2.5-D Delaunay in the sensor's spherical
        projection with the same rule. Scans with faces (PLY): those faces.

    Raises
    ------
    InputError
        ``max_edge_factor`` not a positive number, ``veil_angle`` outside [0, 90).
    """
    factor, veil_cos = _factor(max_edge_factor), _veil_cos(veil_angle)
    vertices = np.array(scan.points, dtype=np.float64)
    if scan.faces is not None and len(scan.faces):
        return vertices, np.array(scan.faces, dtype=np.int64)
    if scan.is_organized:
        return vertices, _organized_faces(scan, factor, veil_cos)
    return vertices, _unorganized_faces(scan, factor, veil_cos)


def raw_triangle_count(scan: Scan, max_edge_factor: float | None = None, veil_angle: float | None = None) -> int:
    """How many triangles :func:`triangulate_scan` makes, without building them where possible.

    Parameters
    ----------
    scan : Scan
    max_edge_factor, veil_angle : float, optional
        As for :func:`triangulate_scan`.

    Returns
    -------
    int
    """
    factor, veil_cos = _factor(max_edge_factor), _veil_cos(veil_angle)
    if scan.faces is not None and len(scan.faces):
        return len(scan.faces)
    if scan.is_organized:
        return _organized_triangle_count(scan, factor, veil_cos)
    return len(_unorganized_faces(scan, factor, veil_cos))


def check_mesh_path(path: str | os.PathLike, *inputs: str | os.PathLike) -> None:
    """Fail early, before any work, on an output mesh path that cannot be written.

    Raises
    ------
    InputError
        Unknown suffix, or ``path`` is one of the ``inputs`` (inputs are never overwritten).
    """
    suffix = Path(path).suffix.lower()
    if suffix not in _MESH_SUFFIXES:
        raise InputError(f"unknown mesh format {suffix or '(no suffix)'!r} (known: {', '.join(_MESH_SUFFIXES)})", path)
    out = Path(path).resolve()
    for p in inputs:
        if Path(p).resolve() == out:
            raise InputError("the output would overwrite the input scan", path)


def save_mesh(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a triangle mesh atomically: binary PLY, or STL / OBJ (via trimesh) by suffix.

    Parameters
    ----------
    path : str or os.PathLike
        ``.ply`` (binary little endian, float64 vertices, written directly), ``.stl``
        (binary) or ``.obj``.
    vertices : (V, 3) float, metres
    faces : (F, 3) int
        Indices into ``vertices``.

    Raises
    ------
    InputError
        Unknown suffix (nothing is written), or arrays of the wrong shape.
    """
    check_mesh_path(path)
    suffix = Path(path).suffix.lower()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {v.shape}", path)
    if f.size == 0:
        f = f.reshape(0, 3)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"faces must have shape (F, 3), got {f.shape}", path)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"faces index vertices outside 0..{len(v) - 1}", path)
    if suffix == ".ply":
        from .io.ply import write_ply

        write_ply(path, v, f)
        return
    import trimesh

    from .atomic import atomic_path

    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=suffix[1:])
