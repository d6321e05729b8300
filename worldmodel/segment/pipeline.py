"""Automatic segmentation: region growing and an Efficient-RANSAC primitive detector.

The pipeline (Schnabel, Wahl & Klein, *Efficient RANSAC for Point-Cloud Shape Detection*,
2007, adapted to organized scans):

1. :func:`worldmodel.preprocess.preprocess`: outlier flags, oriented normals, curvature,
   spacing and a noise model; each point's inlier distance epsilon is three times the
   noise at its range, rescaled once by the residuals of the first plane found
   (correlated noise such as stereo's is rougher at a surface's scale than in a window).
2. **Region growing** on normals: connected components of the neighbour graph (the sensor
   grid, or k nearest neighbours) whose edges join points with similar normals and no
   depth jump between them. Regions smaller than the minimum support cannot hold a
   primitive and are skipped, which removes most clutter before any sampling.
3. **Primitive detection** in every region, largest first: candidates for planes,
   spheres, cylinders and cones from minimal samples with normals (3, 2, 2 and 3 points),
   the further samples drawn near the first (grid windows or octree-like cells of a few
   sizes: localized sampling); scores estimated on a random subset; the best candidates'
   largest connected component of inliers (grid connectivity with small holes bridged, or
   voxels of the cluster epsilon) refitted by geometric least squares while it grows;
   extracted once a larger shape would have been sampled with probability 1 - ``p_miss``
   (the paper's stopping rule, with earlier samples discounted as points are removed). A
   component that does not cover its surroundings is a band where a rough surface crosses
   the shape (vermiculite) and is dropped; a plane (or, for a cone, a cylinder) that
   explains about as many points about as closely, or all but a rough band beside it,
   replaces a curved shape (parsimony). Before sampling, an elongated region on an
   organized scan is tried as one **thin pipe**: a pipe a few grid cells across has
   normals smeared by their window, so a cylinder fitted to the whole region (axis from
   its principal direction) is judged by distance alone, and kept when it explains
   nearly all of it better than a plane and its limbs stand out of the scene (a crease
   between two surfaces does not).
4. A smooth region that several primitives share out (or one explains poorly, or none
   explains at all) but one general quadric explains, every primitive's points included,
   becomes one segment of kind ``None``: the fitting core decides.
5. **Merging** of fragments of one surface (coplanar patches split by an occluder, pieces
   of one pipe, a band of a large cylinder found as a sphere) when one refitted primitive
   explains their union; then of neighbouring curved pieces that one general quadric
   explains (the two nappes of an elliptic cone, apart at the apex where normals fail)
   into one segment of kind ``None``. Planes stay planes: two planes are the two-plane
   quadric classes with fewer parameters. Before that, smooth regions too small to be
   searched (a post's face cut into short pieces by the pipes in front of it, a pipe's
   end beyond a post) join a primitive they lie on, or, if planar, group with coplanar
   pieces into a plane of their own once together they reach the minimum support.
6. **Assignment** of every other point to the nearest primitive whose surface it lies on
   (within epsilon, compatible normal where the normal is reliable, connected to the
   primitive's points) or to unmodeled (-1), and a last refit of every primitive.

Every threshold defaults to a multiple of the scan's own spacing or noise estimate.
Vectorised numpy throughout: candidates are scored as a few matrix products (in single
precision on centred coordinates), components come from ``scipy.ndimage.label``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

# Imported with the module (only segmentation imports it), so that the stage times of a
# first segmentation measure its work, not scipy's first-use imports.
import scipy.ndimage
import scipy.spatial  # noqa: F401

from ..fit.geometric import refit_shape, signed_residual
from ..preprocess import (
    Preprocessed,
    find_duplicates,
    preprocess,
    scan_line_gap,
    voxel_downsample,
)
from ..primitives import Primitive
from ..scan import Scan
from .assignment import assign, assign_full, one_depth_level
from .candidates import KINDS, Context, Found, plausible
from .detection import RegionDetector
from .merges import absorb_fragments, merge_quadrics, merge_shapes, prefer_quadric
from .regions import default_max_curvature, region_grow, relabel_by_size
from .topology import Topology

__all__ = ["KINDS", "DetectedShape", "SegmentParams", "Segmentation", "detected_primitive", "segment_scan"]


@dataclass(frozen=True, kw_only=True)
class SegmentParams:
    """The thresholds and switches of :func:`segment_scan` (its defaults are the defaults).

    Every threshold defaults to a multiple of the scan's own spacing or noise estimate.

    Attributes
    ----------
    epsilon : float, metres, optional
        Distance threshold of an inlier, the same everywhere. Default: three times the
        preprocessing noise estimate at each point's range (at least a tenth of the
        local spacing), rescaled once by the residual spread of the first plane found
        (x1 to x3: correlated sensor noise such as stereo's).
    normal_angle : float, radians
        Largest angle between a point's normal and the surface normal of an inlier.
    min_points : int, optional
        Minimum support of a primitive. Default ``max(30, N / 500)``.
    kinds : tuple of str
        The primitive kinds to detect, from ``('plane', 'sphere', 'cylinder', 'cone')``.
    p_miss : float
        Stop when a shape of ``min_points`` would have been sampled with probability at
        least ``1 - p_miss``.
    region_angle : float, radians
        Region growing: largest normal difference between neighbours.
    gap : int
        Organized scans: grid cells of a hole bridged by the connectivity test.
    cluster_epsilon : float, metres, optional
        Unorganized scans: voxel edge of the connectivity test (default 3 spacings).
    min_coverage : float
        A primitive's points must make up this share of the region's points around them
        (two cells or one voxel): rough surfaces (vermiculite) cross a shape in bands.
    voxel : float, metres, optional
        Unorganized scans: detect on a voxel down-sampled copy, then assign every point.
    quadric_regions : bool
        Report a smooth region that one general quadric explains better than the
        primitives found in it as one segment of kind None.
    merge_duplicates : bool
        Merge exact duplicates (and, on unorganized scans, points closer than 2 % of the
        local spacing, :func:`~worldmodel.preprocess.find_duplicates`) before anything is
        estimated; they get their representative's label. Counted in ``duplicates``.
    elbows : bool
        Find each bend between two cylinders of one radius as one torus segment (kind
        ``"torus"``, :func:`worldmodel.elbows.find_elbows`).

    Raises
    ------
    ValueError
        On a value outside its range.

    Examples
    --------
    >>> SegmentParams().kinds
    ('plane', 'sphere', 'cylinder', 'cone')
    >>> SegmentParams(kinds=("plane",), min_points=50).min_points
    50
    """

    epsilon: float | None = None
    normal_angle: float = math.radians(25.0)
    min_points: int | None = None
    kinds: tuple[str, ...] = KINDS
    p_miss: float = 0.01
    region_angle: float = math.radians(12.0)
    gap: int = 2
    cluster_epsilon: float | None = None
    min_coverage: float = 0.6
    voxel: float | None = None
    quadric_regions: bool = True
    merge_duplicates: bool = True
    elbows: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "kinds", tuple(self.kinds))
        unknown = [k for k in self.kinds if k not in KINDS]
        if unknown or not self.kinds:
            raise ValueError(f"kinds must be a non-empty subset of {KINDS}, got {self.kinds!r}")
        if not 0 < self.p_miss < 1:
            raise ValueError(f"p_miss must be in (0, 1), got {self.p_miss}")
        if not 0 < self.normal_angle < math.pi / 2:
            raise ValueError(f"normal_angle must be in (0, pi/2) radians, got {self.normal_angle}")
        if self.epsilon is not None and not self.epsilon > 0:
            raise ValueError(f"epsilon must be positive, got {self.epsilon}")
        if self.min_points is not None and self.min_points < 3:
            raise ValueError(f"min_points must be at least 3, got {self.min_points}")
        if self.gap < 0:
            raise ValueError(f"gap must be >= 0, got {self.gap}")


@dataclass(frozen=True, eq=False)
class DetectedShape:
    """A primitive found by the detector (before the fitting core refines it).

    ``params`` by ``kind``: plane ``(nx, ny, nz, d)`` with ``n . x = d``; sphere
    ``(cx, cy, cz, r)``; cylinder ``(px, py, pz, ax, ay, az, r)`` (a point on the axis and
    the unit axis); cone ``(apex xyz, axis xyz, half_angle)`` (axis from the apex into the
    cone). Metres and radians, scan frame.
    """

    kind: str
    params: np.ndarray
    inliers: int
    rms: float


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The result of :func:`segment_scan`.

    Attributes
    ----------
    labels : (N,) int64
        Per finite point of the scan: segment id >= 0, or -1 unmodeled / outlier.
    kinds : dict of int to str or None
        Segment id -> ``'plane' | 'sphere' | 'cylinder' | 'cone'``, or None (fit auto).
    shapes : dict of int to DetectedShape
        The detector's primitive per segment (segments of kind None have none).
    normals : (N, 3) float64, unit, facing the viewpoint (zeros where unknown)
    outliers : (N,) bool, flagged by preprocessing
    epsilon : float, metres: the distance threshold used
    min_points : int: the minimum support used
    seconds : dict of str to float: time per stage
    duplicates : int: points merged into an exact or near duplicate before estimation
        (they share their representative's label, normal and outlier flag)
    """

    labels: np.ndarray
    kinds: dict[int, str | None]
    shapes: dict[int, DetectedShape] = field(default_factory=dict)
    normals: np.ndarray | None = None
    outliers: np.ndarray | None = None
    epsilon: float = 0.0
    min_points: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    duplicates: int = 0

    @property
    def segments(self) -> int:
        """The number of segments."""
        return len(self.kinds)


def segment_scan(scan: Scan, seed: int = 0, params: SegmentParams | None = None, *,
                 preprocessed: Preprocessed | None = None) -> Segmentation:
    """Segment a scan into primitive surfaces automatically.

    Parameters
    ----------
    scan : Scan
        Finite points; organized scans use their grid, others a k-d tree.
    seed : int
        Seeds every random choice (the result is deterministic for a seed).
    params : SegmentParams, optional
        Thresholds and switches (default ``SegmentParams()``).
    preprocessed : Preprocessed, optional
        Reuse a :func:`~worldmodel.preprocess.preprocess` result of this scan (then
        duplicates are not merged: the arrays describe every point).

    Returns
    -------
    Segmentation

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.scan import Scan
    >>> g = np.stack(np.meshgrid(np.arange(40.0), np.arange(40.0)), -1).reshape(-1, 2) * 0.01
    >>> pts = np.column_stack([g, np.zeros(len(g))]) + [0, 0, 1]
    >>> seg = segment_scan(Scan(points=np.concatenate([pts, pts])), seed=0)
    >>> seg.kinds, seg.duplicates, bool(np.all(seg.labels == 0))
    ({0: 'plane'}, 1600, True)
    """
    from ..blasthreads import blas_threads

    with blas_threads(1):  # tall, thin products: spinning BLAS threads only cost CPU
        return _segment_scan_deduplicated(scan, seed, params, preprocessed)


def _segment_scan_deduplicated(scan: Scan, seed: int, params: SegmentParams | None,
                               preprocessed: Preprocessed | None) -> Segmentation:
    """:func:`segment_scan` (duplicates merged first unless ``preprocessed`` is given)."""
    params = SegmentParams() if params is None else params
    if params.merge_duplicates and preprocessed is None and len(scan):
        t0 = time.perf_counter()
        dup = find_duplicates(scan.points, near=not scan.is_organized)
        t_dup = time.perf_counter() - t0
        if dup.count:
            seg = _segment_scan(scan.subset(dup.kept), seed, params)
            rep = dup.representative
            shapes = {k: dataclasses.replace(v, inliers=int(np.count_nonzero(seg.labels[rep] == k)))
                      for k, v in seg.shapes.items()}
            return dataclasses.replace(
                seg, labels=seg.labels[rep], shapes=shapes, normals=seg.normals[rep],
                outliers=seg.outliers[rep], duplicates=dup.count,
                seconds={"duplicates": t_dup, **seg.seconds,
                         "total": seg.seconds.get("total", 0.0) + t_dup})
    return _segment_scan(scan, seed, params, preprocessed)


def _segment_scan(scan: Scan, seed: int, params: SegmentParams,
                  preprocessed: Preprocessed | None = None) -> Segmentation:
    """:func:`segment_scan` on a scan without duplicates."""
    epsilon, min_points, voxel = params.epsilon, params.min_points, params.voxel
    t_all = time.perf_counter()
    rng = np.random.default_rng(seed)
    n = len(scan)
    times: dict[str, float] = {}
    if n == 0:
        return Segmentation(np.zeros(0, np.int64), {}, {}, np.zeros((0, 3)), np.zeros(0, bool),
                            0.0, 0, {"total": 0.0})

    kept = None
    work = scan
    if voxel is None and not scan.is_organized and epsilon is None:
        # a cloud sampled in scan lines is segmented on a copy thinned to about the gap
        # between lines, where neighbourhoods reach across lines, and every point is
        # assigned afterwards: a pole's rings become one cylinder, not a stack of strips
        t0 = time.perf_counter()
        line_gap = scan_line_gap(scan.points, seed=seed)
        times["scan_lines"] = time.perf_counter() - t0
        if line_gap is not None:
            voxel = 0.7 * line_gap
    if voxel is not None and not scan.is_organized:
        kept = voxel_downsample(scan.points, voxel)
        work = scan.subset(kept)
    m = len(work)
    t0 = time.perf_counter()
    pre = preprocess(work, seed=seed) if preprocessed is None else preprocessed
    if len(pre.normals) != m:
        raise ValueError(f"preprocessed arrays describe {len(pre.normals)} points, the scan {m}")
    times["preprocess"] = time.perf_counter() - t0

    origin = np.asarray(scan.viewpoint[:3], float)
    spacing = pre.spacing if pre.spacing > 0 else max(pre.extent, 1e-3) / max(math.sqrt(m), 1.0)
    if epsilon is not None:
        eps = np.full(m, float(epsilon))
    else:
        eps = np.maximum(3.0 * pre.noise_at(work.points, origin),
                         0.1 * np.asarray(pre.spacing_at(work.points, origin)) * np.ones(m))
    tau = int(min_points) if min_points is not None else max(30, n // 500)
    c_eps = 3.0 * spacing if params.cluster_epsilon is None else float(params.cluster_epsilon)

    t0 = time.perf_counter()
    topo = Topology(work, c_eps, params.gap, pre.neighbourhood)
    # all smooth regions, by decreasing size: those of the minimum support are searched for
    # primitives, the smaller ones may still be fragments of a plane cut up by occluders
    regions_all = region_grow(work, pre, angle=params.region_angle, min_points=1, topology=topo)
    sizes = np.bincount(regions_all[regions_all >= 0]) if np.any(regions_all >= 0) else np.zeros(0, np.int64)
    n_big = int(np.count_nonzero(sizes >= tau))
    regions = np.where(regions_all < n_big, regions_all, -1)
    times["regions"] = time.perf_counter() - t0

    eps_med = float(np.median(eps))
    ctx = Context(points=work.points, normals=pre.normals, eps=eps, cos_a=math.cos(params.normal_angle),
                  tau=tau, r_min=max(2 * spacing, eps_med), r_max=max(pre.extent, 10 * eps_med),
                  p_miss=params.p_miss, kinds=params.kinds, topo=topo, spacing=spacing, extent=pre.extent,
                  min_coverage=float(params.min_coverage), origin=origin)

    t0 = time.perf_counter()
    found: list[Found] = []
    n_regions = int(regions.max()) + 1 if np.any(regions >= 0) else 0
    if n_regions:
        from ..progress import progress

        ei, ej = topo.edges()
        order = np.argsort(regions, kind="stable")
        bounds = np.searchsorted(regions[order], np.arange(-1, n_regions + 1))
        ri = regions[ei]
        same = (ri >= 0) & (ri == regions[ej])
        ei, ej, ri = ei[same], ej[same], ri[same]
        del same
        e_order = np.argsort(ri, kind="stable")
        e_i, e_j = ei[e_order], ej[e_order]
        e_bounds = np.searchsorted(ri[e_order], np.arange(n_regions + 1))
        del ei, ej, ri, e_order  # a large scan's edges are most of the memory here
        local = np.empty(m, np.int64)
        calibrate = epsilon is None
        for r in progress(range(n_regions), total=n_regions, desc="segment"):
            ridx = order[bounds[r + 1]:bounds[r + 2]]
            local[ridx] = np.arange(len(ridx))
            li = local[e_i[e_bounds[r]:e_bounds[r + 1]]]
            lj = local[e_j[e_bounds[r]:e_bounds[r + 1]]]
            det = RegionDetector(ctx, ridx, li, lj, np.random.default_rng(rng.integers(2 ** 63)))
            shapes = det.run(calibrate=calibrate)
            calibrate = calibrate and not det.calibrated
            quad = prefer_quadric(det, shapes) if params.quadric_regions else None
            found.extend([quad] if quad is not None else shapes)
    times["detect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    found = absorb_fragments(found, regions_all, n_big, ctx)
    shapes = merge_shapes(found, ctx, rng)
    if params.quadric_regions:
        shapes = merge_quadrics(shapes, ctx, rng)
    if pre.quantization is not None:
        shapes = [f for f in shapes if not one_depth_level(f.members, work.points, pre.quantization)]
    times["merge"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    reliable = pre.normal_valid & (pre.curvature <= default_max_curvature(pre))
    if kept is None:
        labels = assign(shapes, ctx, reliable, topo)
    else:
        labels = assign_full(scan, kept, shapes, ctx)
    times["assign"] = time.perf_counter() - t0

    # a last geometric refit of every primitive on (a sample of) all its points
    t0 = time.perf_counter()
    # each shape's points in ascending order (what ``labels == k`` selects), by one sort
    by_label = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[by_label], np.arange(len(shapes) + 1))
    for k, f in enumerate(shapes):
        if f.kind is None:
            continue
        idx = by_label[starts[k]:starts[k + 1]]
        if len(idx) >= 8:
            fit = idx if len(idx) <= 5000 else rng.choice(idx, 5000, replace=False)
            new = refit_shape(f.kind, f.params, work.points[fit] if kept is None else scan.points[fit])
            if plausible(f.kind, new, ctx):
                f.params = new
    times["refit"] = time.perf_counter() - t0

    # segment ids by decreasing size; empty segments vanish
    final = relabel_by_size(labels, 1)
    kinds_map: dict[int, str | None] = {}
    shape_map: dict[int, DetectedShape] = {}
    pts = scan.points
    for old, f in enumerate(shapes):
        sel = by_label[starts[old]:starts[old + 1]]
        if len(sel) == 0:
            continue
        new = int(final[sel[0]])
        kinds_map[new] = f.kind
        if f.kind is not None:
            res = signed_residual(f.kind, f.params, pts[sel])
            shape_map[new] = DetectedShape(f.kind, f.params.copy(), len(sel),
                                           float(np.sqrt(np.mean(res ** 2))))
    times["total"] = time.perf_counter() - t_all
    normals, outliers = pre.normals, pre.outliers
    if kept is not None:
        normals = np.zeros((n, 3))
        normals[kept] = pre.normals
        outliers = np.zeros(n, bool)
        outliers[kept] = pre.outliers
    seg = Segmentation(labels=final, kinds=dict(sorted(kinds_map.items())),
                       shapes=dict(sorted(shape_map.items())), normals=normals, outliers=outliers,
                       epsilon=float(np.median(ctx.eps)), min_points=tau, seconds=times)
    if params.elbows:  # pipe elbows between two cylinders: one torus each (worldmodel.elbows)
        from ..elbows import find_elbows

        t0 = time.perf_counter()
        seg = find_elbows(scan.points, seg, rng)
        seg.seconds["elbows"] = time.perf_counter() - t0
    return seg


def detected_primitive(shape: DetectedShape, points: np.ndarray, id: int = 0,
                       viewpoint: np.ndarray | None = None) -> Primitive:
    """The bounded primitive of a detected shape and its points.

    The detector's geometric least-squares parameters; extents as the fitting core bounds
    its primitives (a plane's polygon by the paper's sector algorithm, a cylinder's axis
    segment and a cone's range from projecting the points on the axis); orthogonal
    residuals of the points.

    Parameters
    ----------
    shape : DetectedShape
    points : (M, 3) float64, metres: the segment's points
    id : int
    viewpoint : (3,) float64, optional: plane normals are turned toward it

    Returns
    -------
    Primitive
    """
    from ..fit import shapes as fit_shapes
    from ..fit.plane import orient_normal, plane_primitive
    from ..primitives import Cone, Cylinder, Sphere

    pts = np.asarray(points, dtype=np.float64)
    p = shape.params
    if shape.kind == "plane":
        n, o = orient_normal(p[:3], float(p[3]), np.zeros(3) if viewpoint is None else np.asarray(viewpoint)[:3])
        return plane_primitive(pts, n, o, id=id)
    r = signed_residual(shape.kind, p, pts)
    kw = {"id": id, "inliers": len(pts), "rms": float(np.sqrt(np.mean(r * r))),
          "max_residual": float(np.abs(r).max())}
    if shape.kind == "sphere":
        return Sphere(center=p[:3], radius=float(p[3]), quadric_class="real_ellipsoid", **kw)
    if shape.kind == "cylinder":
        mid, height = fit_shapes.cylinder_extent(pts, p[:3], p[3:6])
        return Cylinder(center=mid, axis=p[3:6], radius=float(p[6]), height=height,
                        quadric_class="real_elliptic_cylinder", **kw)
    if shape.kind == "cone":
        axis, rng = fit_shapes.cone_extent(pts, p[:3], p[3:6])
        return Cone(apex=p[:3], axis=axis, half_angle=float(p[6]), range=rng, quadric_class="real_cone", **kw)
    if shape.kind == "torus":
        from ..fit.torus import torus_angle_range
        from ..primitives import Torus

        ref, span = torus_angle_range(pts, p[:3], p[3:6])
        return Torus(center=p[:3], axis=p[3:6], major_radius=float(p[6]), minor_radius=float(p[7]), ref=ref,
                     angle_range=span, **kw)
    raise ValueError(f"unknown shape kind {shape.kind!r}")
