"""Solids from faces: two or three mutually orthogonal planar faces that meet along edges
become one ``box`` (the seed paper's world is boxes, cylinders and planes).

A scanner sees at most three faces of a box. Fitted as planes, they are three thin slabs
with nothing between them, and paths cross the box's unseen back. Here faces pair up when

- their normals are orthogonal within :data:`ORTHOGONAL_DEGREES`;
- their points come within :data:`EDGE_GAP_SPACINGS` point spacings of each other (they
  meet along an edge);
- each lies *behind* the other (a convex corner, seen from outside: the points of one face
  are on the back side of the other's plane, the side away from the sensor). A room's
  corner or a box standing on the floor is concave that way and never pairs.

Three faces that pair with each other, or else two, give the box's axes (their normals,
made exactly orthogonal) and its extent: the box spans its faces' points, each face on the
box's boundary, and must hold each face about as well as the face's plane does
(:func:`holds_faces`). Along a face's normal the box reaches back as far as the other faces'
points do; that is also as far as the sensor can vouch for, so the box never extends past
what was seen. It is then checked against the sensor's lines of sight: when rays to scan
points beyond the box pass through its interior (the scanner saw through it), the box is
tried once more without the outermost :data:`SPAN_TRIM` of its faces' points at each end of
each axis (a depth camera's mixed pixels trail back from a silhouette toward the background
and deepen the box), and refused if seen through again: the faces stay as they are. The faces are kept as fitted surfaces (their
points keep their labels); the box is added beside them.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from ..primitives import Box, Plane, Primitive

__all__ = ["ORTHOGONAL_DEGREES", "assemble_boxes", "box_from_faces", "holds_faces", "seen_through"]

ORTHOGONAL_DEGREES = 5.0
EDGE_GAP_SPACINGS = 5.0
#: Share of a face's points allowed in front of the other face's plane (noise, mixed pixels).
FRONT_SHARE = 0.02
#: Rays through the box's interior (shrunk by this many spacings) that refuse it.
SEE_THROUGH_RAYS = 5
SHRINK_SPACINGS = 3.0
#: Share of the faces' points left out of a seen-through box's span at each end of each
#: axis, for its second try (learn30: 6 mm of mixed pixels behind a 5 cm box).
SPAN_TRIM = 0.005
#: A face's rms distance to its box may be this many times its rms to its own plane (plus a
#: spacing): on the mOSD boxes 0.96-2.2x, on a room's desk (overhanging top, front) 5.6x.
HOLD_RMS_FACTOR = 2.0


def _spacing(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 0.0
    d, _ = cKDTree(points).query(points[: min(len(points), 2000)], k=2)
    return float(np.median(d[:, 1]))


def _behind(a: Plane, pts_b: np.ndarray, tol: float) -> bool:
    """The points of face b lie on the back side of plane a (within ``tol``), and reach
    behind it by more than ``tol``."""
    s = pts_b @ a.normal - a.offset
    return float(np.mean(s > tol)) <= FRONT_SHARE and float(np.quantile(s, 0.05)) < -tol


def _pairs(planes: list[Plane], pts: list[np.ndarray], spacing: float) -> set[tuple[int, int]]:
    """The pairs of orthogonal faces that meet (some points within the edge gap of each
    other) with each one's points behind the other. The cheap tests go first: boxes
    farther apart than the gap cannot meet, the back-side tests are a product each, and a
    face's k-d tree is built only when a pair needs it (the same pairs as testing every
    pair with a tree per face, 3-10x faster)."""
    from scipy.spatial import cKDTree

    sin_tol = math.sin(math.radians(ORTHOGONAL_DEGREES))
    trees: dict[int, object] = {}
    gap = EDGE_GAP_SPACINGS * spacing
    lo = [p.min(axis=0) if len(p) else None for p in pts]
    hi = [p.max(axis=0) if len(p) else None for p in pts]
    ok = set()
    for i, j in combinations(range(len(planes)), 2):
        if abs(float(planes[i].normal @ planes[j].normal)) > sin_tol:
            continue
        if lo[i] is None or lo[j] is None:
            continue  # no points: none within the gap
        if np.any(lo[i] - hi[j] > gap) or np.any(lo[j] - hi[i] > gap):
            continue  # apart by more than the gap along an axis: no two points within it
        # the pair's own margins: a room's rough wall (a margin of decimetres) must not
        # loosen the test for every other pair
        tol = 2.0 * spacing + max(planes[i].margin or 0.0, planes[j].margin or 0.0, 0.0)
        if not (_behind(planes[i], pts[j], tol) and _behind(planes[j], pts[i], tol)):
            continue
        if j not in trees:
            trees[j] = cKDTree(pts[j], balanced_tree=False, compact_nodes=False)
        d, _ = trees[j].query(pts[i], k=1, distance_upper_bound=gap)
        if np.any(np.isfinite(d)):
            ok.add((i, j))
    return ok


def box_from_faces(faces: list[Plane], points: list[np.ndarray], id: int = 0, trim: float = 0.0) -> Box:
    """The box whose faces are ``faces`` (2 or 3 mutually orthogonal planes, normals toward
    the sensor) and which spans their points (but the outermost share ``trim`` of them at
    each end of each axis).

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.fit.plane import fit_plane
    >>> g = np.stack(np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 0.5, 10)), -1).reshape(-1, 2)
    >>> front = np.column_stack([g[:, 0], np.zeros(len(g)), g[:, 1]])        # y = 0, seen from -y
    >>> side = np.column_stack([np.zeros(len(g)), g[:, 0] * 0.6, g[:, 1]])   # x = 0, seen from -x
    >>> f1 = fit_plane(front, viewpoint=np.array([0.5, -3, 0.2]))
    >>> f2 = fit_plane(side, viewpoint=np.array([-3, 0.3, 0.2]))
    >>> b = box_from_faces([f1, f2], [front, side])
    >>> np.round(np.sort(b.size), 3).tolist()
    [0.5, 0.6, 1.0]
    """
    normals = [f.normal for f in faces]
    if len(normals) == 2:
        normals.append(np.cross(normals[0], normals[1]))
    m = np.column_stack(normals)
    u, _, vt = np.linalg.svd(m)
    rot = u @ vt  # the nearest rotation (or reflection) to the face normals
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1
    allp = np.vstack(points)
    proj = allp @ rot
    # a trimmed span leaves out stragglers (the certified margin still covers every point)
    lo, hi = np.quantile(proj, trim, axis=0), np.quantile(proj, 1.0 - trim, axis=0)
    # each visible face is the box's boundary along its normal: where its plane lies at its
    # points, not the noisy extreme point. The box axis is the nearest rotation's, a degree
    # or two off the face's normal, so the level is the face's points projected onto their
    # plane, then onto the axis: ``offset / cos`` would be off by the distance from the
    # origin times the angle (centimetres for a box a metre away).
    for k, (f, q) in enumerate(zip(faces, points)):
        c = float(rot[:, k] @ f.normal)
        if abs(c) <= 0.99:
            continue
        on = q - np.outer(q @ f.normal - f.offset, f.normal)
        level = float(np.median(on @ rot[:, k]))
        if c > 0:
            hi[k] = level
        else:
            lo[k] = level
    size = np.maximum(hi - lo, 1e-3)
    centre = rot @ ((lo + hi) / 2)
    d = Box(center=centre, rotation=rot, size=size).distance(allp)
    return Box(id=id, inliers=int(len(allp)), rms=float(np.sqrt(np.mean(d**2))), max_residual=float(d.max()),
               center=centre, rotation=rot, size=size)


def _slab_exit(half: np.ndarray, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit parameters of the segments ``o + t d`` through the box ``|x| <= half``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    tmin = np.max(np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2)), axis=1)
    tmax = np.min(np.where(np.isnan(t1), np.inf, np.maximum(t1, t2)), axis=1)
    return tmin, tmax


def holds_faces(box: Box, faces: list[Plane], points: list[np.ndarray], spacing: float) -> bool:
    """Does the box explain each face's points about as well as the face's plane does?

    Squaring two or three nearly orthogonal normals tilts each face by a few degrees at
    most, which adds little to its residuals; a face whose points lie deep inside the box
    or beyond it (a desk's top overhanging a narrower front, two faces of different
    objects) has a box rms many times its plane's. Allowed: :data:`HOLD_RMS_FACTOR` times
    the plane's rms, plus one point spacing.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.fit.plane import fit_plane
    >>> g = np.stack(np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 0.5, 10)), -1).reshape(-1, 2)
    >>> front = np.column_stack([g[:, 0], np.zeros(len(g)), g[:, 1]])        # y = 0, seen from -y
    >>> side = np.column_stack([np.zeros(len(g)), g[:, 0] * 0.6, g[:, 1]])   # x = 0, seen from -x
    >>> f1 = fit_plane(front, viewpoint=np.array([0.5, -3, 0.2]))
    >>> f2 = fit_plane(side, viewpoint=np.array([-3, 0.3, 0.2]))
    >>> box = box_from_faces([f1, f2], [front, side])
    >>> holds_faces(box, [f1, f2], [front, side], 0.05)
    True
    >>> deep = side + [0.4, 0.0, 0.0]   # a "side" 40 cm inside the front's span
    >>> f3 = fit_plane(deep, viewpoint=np.array([-3, 0.3, 0.2]))
    >>> holds_faces(box_from_faces([f1, f3], [front, deep]), [f1, f3], [front, deep], 0.05)
    False
    """
    for f, q in zip(faces, points):
        own = float(np.sqrt(np.mean((q @ f.normal - f.offset) ** 2)))
        on_box = float(np.sqrt(np.mean(box.distance(q) ** 2)))
        if on_box > HOLD_RMS_FACTOR * own + spacing:
            return False
    return True


def seen_through(box: Box, scan_points: np.ndarray, sensor: np.ndarray, shrink: float) -> int:
    """How many scan points lie beyond the box on a ray from the sensor that crosses its
    interior (the box shrunk by ``shrink`` metres on every side).

    A point inside the box's boundary band (within the full box, outside the shrunk one)
    is not beyond it: the edge of a neighbouring object that the box's span, set by its
    faces' extreme points, reaches by a few millimetres says nothing about its interior.

    Examples
    --------
    >>> import numpy as np
    >>> box = Box(center=np.zeros(3), rotation=np.eye(3), size=np.ones(3))
    >>> pts = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.45], [2.0, 0.0, 0.0]])
    >>> seen_through(box, pts, np.array([0.0, 0.0, -3.0]), 0.1)  # only the point behind it
    1
    """
    half = box.size / 2 - shrink
    if np.any(half <= 0):
        return 0
    o = (np.asarray(sensor, dtype=np.float64) - box.center) @ box.rotation
    p = (np.asarray(scan_points, dtype=np.float64) - box.center) @ box.rotation
    d = p - o
    tmin, tmax = _slab_exit(half, o, d)
    # the segment sensor -> point enters the interior and leaves it before the point
    through = (tmin < tmax) & (tmax > 0) & (tmin < 1.0) & (tmax < 1.0)
    if np.any(through):
        # ... and leaves the full box before the point: the point lies beyond the box
        _, t_out = _slab_exit(box.size / 2, o, d[through])
        through[np.flatnonzero(through)[t_out >= 1.0]] = False
    return int(np.count_nonzero(through))


def assemble_boxes(prims: list[Primitive], points_of, scan_points: np.ndarray, sensor: np.ndarray | None,
                   first_id: int) -> tuple[list[Box], list[list[int]]]:
    """Boxes from the model's planar faces (module doc).

    Parameters
    ----------
    prims : list of Primitive
        The fitted primitives (margins set).
    points_of : callable
        ``points_of(primitive_id) -> (M, 3)`` its inlier points.
    scan_points : (N, 3) float64
        All scan points (for the line-of-sight check).
    sensor : (3,) float64 or None
    first_id : int
        Id of the first box.

    Returns
    -------
    boxes : list of Box
    faces : list of list of int
        The face ids of each box.
    """
    planes = [p for p in prims if isinstance(p, Plane) and len(p.polygon) >= 3 and p.inliers >= 20]
    if len(planes) < 2:
        return [], []
    pts = [points_of(p.id) for p in planes]
    eye = np.zeros(3) if sensor is None else np.asarray(sensor, dtype=np.float64)[:3]
    # normals toward the sensor (outward for a box seen from outside), whatever the fit chose
    planes = [p if (eye - q.mean(axis=0)) @ p.normal >= 0 else p.with_fit(normal=-p.normal, offset=-p.offset)
              for p, q in zip(planes, pts)]
    spacing = float(np.median([_spacing(p) for p in pts]))
    ok = _pairs(planes, pts, spacing)
    used: set[int] = set()
    groups: list[tuple[int, ...]] = []
    for tri in combinations(range(len(planes)), 3):
        if all(pair in ok for pair in combinations(tri, 2)):
            groups.append(tri)
    groups.sort(key=lambda g: -sum(len(pts[i]) for i in g))
    pairs = sorted(ok, key=lambda g: -sum(len(pts[i]) for i in g))
    boxes, faces = [], []
    for g in groups + pairs:
        if used & set(g):
            continue
        fg, pg = [planes[i] for i in g], [pts[i] for i in g]
        box = None
        # the full span first; one the sensor saw through once more without the outermost
        # SPAN_TRIM of the faces' points (mixed pixels at the silhouette deepened it)
        for trim in (0.0, SPAN_TRIM):
            b = box_from_faces(fg, pg, id=first_id + len(boxes), trim=trim)
            if not holds_faces(b, fg, pg, spacing):
                break
            if sensor is None or seen_through(b, scan_points, sensor, SHRINK_SPACINGS * spacing) < SEE_THROUGH_RAYS:
                box = b
                break
        if box is None:
            continue
        from .margins import solid_margin

        allp = np.vstack([pts[i] for i in g])
        boxes.append(box.with_fit(margin=solid_margin(box, allp)))  # faces' points inside need none
        faces.append([planes[i].id for i in g])
        used |= set(g)
    return boxes, faces
