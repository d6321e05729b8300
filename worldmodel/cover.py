"""Complete coverage: every scan point that is not an isolated outlier lies in the obstacle set.

After the fits (and their certified margins) some points are still outside every solid:
clutter and small objects no primitive explains, segments too small or too irregular to fit,
mixed pixels, the parts of a surface beyond its fitted extent. This stage

1. finds them (:func:`worldmodel.solids.covered` against the fitted primitives' pieces,
   each inflated by its margin);
2. drops the *isolated outliers* among them by a documented test
   (:func:`isolated_outliers`), whose count the model's stats report;
3. covers the rest with *residual obstacles* (:func:`residual_boxes`): the points are split
   recursively into compact, filled cells, each cell becomes one oriented ``box`` around its
   points (``"source": "residual"``, ``margin`` = the points' second-neighbour distance, at
   most :data:`REACH_SPACINGS` typical spacings, so the raw mesh's triangles between
   neighbouring samples are inside too).

Boxes, rather than convex hulls, because the compiled checker's box distance is the
cheapest closed form it has (a few flops; a hull costs a plane test per face), and a cell
that is thin in one direction (a patch of clutter seen from one side) is tight as a thin
box. A cell is accepted when it is at most :data:`MAX_EXTENT_SPACINGS` point spacings long,
at most :data:`MAX_THICKNESS_SPACINGS` thick and filled (one point per
:data:`FILL_SPACINGS` squared spacings of its area), or at most :data:`MIN_EXTENT_SPACINGS`
long whatever its shape, so no box reaches more than a few spacings into space its points
do not fill. Spacings are those of a surface seen face-on at the cell's range
(:func:`typical_spacing`), so sparse points get small boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .primitives import Box, Primitive

__all__ = ["ISOLATION_FACTOR", "CoverResult", "cover_points", "isolated_outliers", "median_angular_spacing",
           "neighbour_index", "residual_boxes",
           "second_neighbour_distance", "spacing_index", "typical_spacing"]

#: A point is isolated when its second-nearest neighbour is farther than this many times the
#: scan's median angular spacing at the point's range. Points of real surfaces in the
#: simulated scenes reach 9.4 (a rack post seen edge-on, 3 seeds of each scene); 15 leaves
#: a factor 1.6 and still drops 40-70 % of the gross outliers (the rest are covered).
ISOLATION_FACTOR = 15.0
#: Residual cells: accepted when at most MAX_EXTENT long and MAX_THICKNESS thick, or at most
#: MIN_EXTENT long (all in point spacings at the cell's range).
MAX_EXTENT_SPACINGS = 40.0
MAX_THICKNESS_SPACINGS = 4.0
MIN_EXTENT_SPACINGS = 4.0
#: A residual box's margin: its points' second-neighbour distance, at most this many typical
#: spacings (the raw mesh's triangles span neighbouring samples; sparse points' are long).
REACH_SPACINGS = 2.0
#: A residual cell holds at least one point per (FILL_SPACINGS spacings)^2 of its area.
FILL_SPACINGS = 3.0


@dataclass(frozen=True)
class CoverResult:
    """What :func:`cover_points` did.

    Attributes
    ----------
    obstacles : list of Box
        The residual obstacles (``source="residual"``), ids from ``first_id`` on.
    uncovered : (N,) bool
        Points outside every fitted solid (before the residual obstacles).
    outliers : (N,) bool
        The isolated outliers among them (left out of the obstacle set).
    seconds : float
    """

    obstacles: list[Box]
    uncovered: np.ndarray
    outliers: np.ndarray
    seconds: float

    def stats(self) -> dict:
        """The model's ``stats["coverage"]`` block."""
        return {
            "uncovered_points": int(self.uncovered.sum()),
            "isolated_outliers": int(self.outliers.sum()),
            "residual_obstacles": len(self.obstacles),
            "residual_points": int(self.uncovered.sum() - self.outliers.sum()),
            "outlier_test": (f"second-nearest neighbour farther than {ISOLATION_FACTOR:g} x the scan's median "
                             "angular spacing at the point's range"),
            "seconds": round(self.seconds, 4),
        }


def _ranges(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    r = np.linalg.norm(points - origin, axis=1)
    scale = float(np.median(r)) if len(r) else 1.0
    return np.maximum(r, 1e-3 * max(scale, 1e-12))


def _distinct(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct rows, index of each point's row): np.unique(axis=0) by one lexsort, or,
    when no two rows are equal (a sort of one 64-bit key per row shows it, a quarter of a
    lexsort's time), the rows as they are with the identity index. Only the set of rows
    matters to the callers (a k-d tree over them), not their order."""
    if len(points) == 0:
        return points.reshape(0, 3), np.zeros(0, dtype=np.int64)
    from .preprocess import _row_keys

    key = np.sort(_row_keys(points))  # equal rows have equal keys (-0.0 and 0.0 too)
    if not np.any(key[1:] == key[:-1]):
        return points, np.arange(len(points), dtype=np.int64)
    order = np.lexsort(points.T[::-1])
    s = points[order]
    new = np.empty(len(s), dtype=bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(s), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return s[new], inverse


def second_neighbour_distance(points: np.ndarray, tree=None, at: np.ndarray | None = None) -> np.ndarray:
    """Distance from each point to its second-nearest *distinct* other point, metres.

    Parameters
    ----------
    points : (N, 3) float64, metres
    tree : tuple, optional
        :func:`neighbour_index` of ``points``, when already built.
    at : (M,) int, optional
        Only these points' distances (the others are not computed).

    Returns
    -------
    (N,) float64, or (M,) with ``at``; ``inf`` when there are fewer than 3 distinct points.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [3, 0, 0]], float)
    >>> second_neighbour_distance(pts).tolist()
    [3.0, 3.0, 2.0, 3.0]
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if isinstance(tree, tuple):  # (distinct rows, inverse, their k-d tree) from a previous call
        uniq, inverse, kd = tree
    else:
        uniq, inverse = _distinct(pts)
        kd = _tree(uniq) if len(uniq) >= 3 else None
    rows = inverse if at is None else inverse[np.asarray(at, dtype=np.int64)]
    if kd is None:
        return np.full(len(rows), np.inf)
    want, back = np.unique(rows, return_inverse=True)
    d, _ = kd.query(uniq[want], k=3)
    return d[back.ravel(), 2]


def neighbour_index(points: np.ndarray) -> tuple:
    """What :func:`second_neighbour_distance` builds (distinct rows, inverse, k-d tree), to
    pass as its ``tree`` when asking the same points twice."""
    uniq, inverse = _distinct(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return uniq, inverse, (_tree(uniq) if len(uniq) >= 3 else None)


def _tree(points: np.ndarray):
    """A k-d tree for exact nearest-neighbour distances. Split at the sliding midpoint and
    with its nodes' boxes left as the splits make them (no median splits, no shrinking of
    boxes): 1.5x faster to build and to query on a scan of 200 k points, and the
    distances, which the tree's shape does not enter, the same."""
    from scipy.spatial import cKDTree

    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def median_angular_spacing(points: np.ndarray, viewpoint: np.ndarray | None = None, sample: int = 20_000,
                           tree: tuple | None = None) -> float:
    """The scan's median of (second-neighbour distance / range from the sensor), over an
    evenly strided sample of ``sample`` points (a median needs no more)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.inf
    at = np.arange(0, len(pts), max(1, len(pts) // sample))
    d2 = second_neighbour_distance(pts, tree=tree, at=at)
    origin = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)[:3]
    ratio = d2 / _ranges(pts, origin)[at]
    finite = np.isfinite(ratio)
    return float(np.median(ratio[finite])) if finite.any() else np.inf


def typical_spacing(points: np.ndarray, viewpoint: np.ndarray | None, d2: np.ndarray | None,
                    angular: float | None = None) -> np.ndarray:
    """(N,) the scan's median angular spacing (second-neighbour distance / range) times each
    point's range from the sensor: the spacing of a surface seen face-on at that range.
    ``angular`` gives that median when already known (:func:`median_angular_spacing`);
    otherwise it is taken over ``d2``."""
    origin = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)[:3]
    r = _ranges(points, origin)
    if angular is None:
        finite = np.isfinite(d2)
        angular = float(np.median(d2[finite] / r[finite])) if finite.any() else np.inf
    return angular * r


def isolated_outliers(points: np.ndarray, candidates: np.ndarray, viewpoint: np.ndarray | None = None,
                      d2: np.ndarray | None = None) -> np.ndarray:
    """Which of the candidate points are isolated gross outliers.

    The test: a range scanner samples surfaces at a fixed angular step, so the distance
    from a surface point to its second-nearest distinct neighbour, divided by its range
    from the sensor, is about the same everywhere (larger where a surface is seen
    obliquely). A point whose second-neighbour distance exceeds ``ISOLATION_FACTOR`` times
    the scan's median of that ratio, times its own range, has fewer than two points within
    that distance: it is no part of a sampled surface, nor of a thin structure (a cable
    and a table leg are lines of points, each with two neighbours about one step away).

    Parameters
    ----------
    points : (N, 3) float64, metres
    candidates : (N,) bool
        The points to test (the uncovered ones).
    viewpoint : (3,) float64, optional
        The sensor position (the scan's frame origin when not given).
    d2 : (N,) float64, optional
        :func:`second_neighbour_distance` of ``points``, when already computed.

    Returns
    -------
    (N,) bool

    Examples
    --------
    >>> import numpy as np
    >>> g = np.stack(np.meshgrid(np.arange(30), np.arange(30)), -1).reshape(-1, 2) * 0.01
    >>> cable = np.column_stack([np.full(40, 0.5), np.zeros(40), 1 - 0.01 * np.arange(40)])
    >>> pts = np.vstack([np.column_stack([g, np.ones(len(g))]), cable, [[0.15, 0.15, 0.5]]])
    >>> isolated_outliers(pts, np.ones(len(pts), bool)).nonzero()[0].tolist()
    [940]
    """
    pts = np.asarray(points, dtype=np.float64)
    cand = np.asarray(candidates, dtype=bool)
    if cand.shape != (len(pts),):
        raise ValueError(f"candidates must have one entry per point ({len(pts)}), got {cand.shape}")
    out = np.zeros(len(pts), dtype=bool)
    if not cand.any() or len(pts) < 3:
        return out
    if d2 is None:
        d2 = second_neighbour_distance(pts)
    if not np.isfinite(d2).any():
        return out
    out[cand] = d2[cand] > ISOLATION_FACTOR * typical_spacing(pts, viewpoint, d2)[cand]
    return out


def _cells_and_frames(points: np.ndarray, spacing: np.ndarray) -> list[tuple]:
    """Split point indices recursively (midpoint of the longest principal extent) until each
    cell meets the acceptance rule of the module doc and is filled: a cell longer than
    :data:`MIN_EXTENT_SPACINGS` must hold at least one point per ``(FILL_SPACINGS s)^2`` of
    its two largest extents, so a sparse streak of points (mixed pixels along a ray) ends up
    as small boxes around its points, not as one box along it. Per cell: its indices, median
    spacing, centroid, principal axes (rows; None below 3 points) and projection on them, as
    the split test computed them (the boxes are built from the same numbers, not a second
    SVD per cell)."""
    stack = [np.arange(len(points))]
    cells = []
    while stack:
        idx = stack.pop()
        p = points[idx]
        s = float(np.median(spacing[idx]))
        c = p.mean(axis=0)
        vt = None
        if len(idx) >= 3:
            _, _, vt = np.linalg.svd(p - c, full_matrices=False)
            proj = (p - c) @ vt.T
        else:
            proj = p - c
        ext = np.ptp(proj, axis=0)
        order = np.sort(ext)[::-1]
        longest = float(order[0])
        filled = len(idx) >= (max(order[0], s) * max(order[1], s)) / (FILL_SPACINGS * s) ** 2
        if longest <= MIN_EXTENT_SPACINGS * s or (filled and longest <= MAX_EXTENT_SPACINGS * s
                                                   and float(order[2]) <= MAX_THICKNESS_SPACINGS * s):
            cells.append((idx, s, c, vt, proj))
            continue
        axis = int(np.argmax(ext))
        mid = 0.5 * (proj[:, axis].min() + proj[:, axis].max())
        left = proj[:, axis] <= mid
        if left.all() or not left.any():  # coincident along the axis: cannot split further
            cells.append((idx, s, c, vt, proj))
            continue
        stack.extend([idx[~left], idx[left]])
    return cells


def residual_boxes(points: np.ndarray, spacing: np.ndarray, first_id: int = 0,
                   reach: np.ndarray | None = None) -> list[Box]:
    """Oriented boxes covering points, one per compact cell (module doc).

    Parameters
    ----------
    points : (N, 3) float64, metres
    spacing : (N,) float64, metres
        Each point's typical sample spacing (second-neighbour distance); sets the cell sizes,
        the boxes' minimum thickness and their margins.
    first_id : int
        Id of the first box; the others follow.
    reach : (N,) float64, metres, optional
        How far from each point the raw mesh's triangles can reach (its second-neighbour
        distance); a box's margin is the median over its cell (default: ``spacing``).

    Returns
    -------
    list of Box
        Each contains its cell's points; ``inliers`` = their count, ``rms`` 0, ``margin`` =
        the cell's median ``reach``, ``source="residual"``.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.random.default_rng(0).uniform(0, 0.01, (50, 3))
    >>> [(b.id, b.type, b.source, b.inliers) for b in residual_boxes(pts, np.full(50, 0.003), first_id=7)]
    [(7, 'box', 'residual', 50)]
    """
    pts = np.asarray(points, dtype=np.float64)
    sp = np.asarray(spacing, dtype=np.float64)
    if len(pts) == 0:
        return []
    finite = np.isfinite(sp) & (sp > 0)
    fill = float(np.median(sp[finite])) if finite.any() else 1e-3
    sp = np.where(finite, sp, fill)
    rc = sp if reach is None else np.where(np.isfinite(reach), np.asarray(reach, dtype=np.float64), sp)
    boxes = []
    for idx, s, c, vt, proj in _cells_and_frames(pts, sp):
        if vt is not None:
            rot = vt.T
            if np.linalg.det(rot) < 0:
                rot[:, 2] *= -1
                proj = proj * np.array([1.0, 1.0, -1.0])  # the same numbers as (p - c) @ rot
        else:
            rot = np.eye(3)
            proj = (pts[idx] - c) @ rot
        lo, hi = proj.min(axis=0), proj.max(axis=0)
        centre = c + rot @ ((lo + hi) / 2)
        size = np.maximum(hi - lo, 0.5 * s)  # a flat or single-point cell still has a volume
        boxes.append(Box(id=first_id + len(boxes), inliers=len(idx), rms=0.0, margin=float(np.median(rc[idx])),
                         source="residual",
                         center=centre, rotation=rot, size=size))
    return boxes


def spacing_index(points: np.ndarray, viewpoint: np.ndarray | None = None) -> tuple:
    """What :func:`cover_points` needs of the points alone: their :func:`neighbour_index`
    and :func:`median_angular_spacing` (about a third of its time on a 200 k-point scan).

    Examples
    --------
    >>> import numpy as np
    >>> g = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 0.01
    >>> pts = np.column_stack([g, np.ones(len(g))])
    >>> index, angular = spacing_index(pts)
    >>> round(angular, 6)  # the second neighbour 1 cm away, 1 m or a little more from the origin
    0.009974
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    index = neighbour_index(pts)
    return index, median_angular_spacing(pts, viewpoint, tree=index)


def cover_points(points: np.ndarray, fitted: list[Primitive], first_id: int,
                 viewpoint: np.ndarray | None = None, *, precomputed: tuple | None = None) -> CoverResult:
    """Residual obstacles for the points no fitted primitive's solid (with its margin) holds.

    Parameters
    ----------
    points : (N, 3) float64, metres, scan frame
    fitted : list of Primitive
        The fitted primitives, margins set.
    first_id : int
        Id of the first residual obstacle (above every fitted primitive's id).
    viewpoint : (3,) float64, optional
        The sensor position.
    precomputed : tuple, optional
        :func:`spacing_index` of these points and viewpoint, when already computed (it
        depends on the points alone: a caller can compute it beside other work).

    Returns
    -------
    CoverResult
    """
    import time

    from .pieces import model_pieces
    from .solids import covered

    t0 = time.perf_counter()
    pts = np.asarray(points, dtype=np.float64)
    inside = covered(model_pieces(fitted), pts) if fitted else np.zeros(len(pts), bool)
    uncovered = ~inside
    if not uncovered.any():
        return CoverResult([], uncovered, np.zeros(len(pts), bool), time.perf_counter() - t0)
    # neighbour distances only where they are needed: at the uncovered points, and on a
    # sample for the scan's median angular spacing
    at = np.flatnonzero(uncovered)
    index, angular = precomputed if precomputed is not None else spacing_index(pts, viewpoint)
    d2 = second_neighbour_distance(pts, tree=index, at=at)
    spacing = typical_spacing(pts[at], viewpoint, None, angular=angular)
    outliers = np.zeros(len(pts), dtype=bool)
    if np.isfinite(d2).any():
        outliers[at] = d2 > ISOLATION_FACTOR * spacing
    keep = ~outliers[at]
    # cell sizes and margins from the spacing a surface at that range is sampled at, not
    # the (larger) spacing of sparse points themselves
    typical = np.minimum(d2, spacing)
    reach = np.minimum(d2, REACH_SPACINGS * typical)
    obstacles = residual_boxes(pts[at[keep]], typical[keep], first_id=first_id, reach=reach[keep])
    return CoverResult(obstacles, uncovered, outliers, time.perf_counter() - t0)
