"""Scan -> world model: fit every segment (given labels or automatic segmentation).

The Python entry point is :func:`build_model`; ``worldmodel fit`` runs it through
:func:`worldmodel.fitfile.fit_file`.
"""

from __future__ import annotations

import time

import numpy as np

from .errors import FitError, InputError
from .model import WorldModel
from .primitives import Primitive
from .progress import progress
from .scan import Scan

#: Segments smaller than this are not fitted (they count as unmodeled points).
MIN_SEGMENT_POINTS = 9


def fit_segments(scan: Scan, labels: np.ndarray, kinds: dict[int, str | None] | None = None,
                 seed: int = 0) -> tuple[list[Primitive], np.ndarray, dict[int, str]]:
    """Fit every segment ``label >= 0`` of a per-finite-point labelling.

    Returns
    -------
    primitives : list of Primitive
        Primitive id = segment label.
    point_ids : (N,) int64
        Per finite point: the id of the primitive it is an inlier of, -1 otherwise.
    failures : dict of int to str
        Segments that could not be fitted and why.
    """
    from .fit import fit_segment_with_inliers

    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape != (len(scan),):
        raise InputError(f"labels must have one entry per finite point ({len(scan)}), got {labels.shape}")
    point_ids = np.full(len(scan), -1, dtype=np.int64)
    prims: list[Primitive] = []
    failures: dict[int, str] = {}
    ids = np.unique(labels[labels >= 0])
    for lab in progress(ids, total=len(ids), desc="fit"):
        idx = np.flatnonzero(labels == lab)
        if len(idx) < MIN_SEGMENT_POINTS:
            failures[int(lab)] = f"{len(idx)} points"
            continue
        kind = (kinds or {}).get(int(lab)) or "auto"
        try:
            prim, inl = fit_segment_with_inliers(scan.points[idx], kind=kind, seed=seed + int(lab), id=int(lab))
        except (FitError, InputError) as e:  # a degenerate segment (InputError: a shape field)
            if kind == "auto":
                failures[int(lab)] = str(e)
                continue
            try:  # the hint was wrong: let model selection decide
                prim, inl = fit_segment_with_inliers(scan.points[idx], kind="auto", seed=seed + int(lab),
                                                     id=int(lab))
            except (FitError, InputError) as e2:
                failures[int(lab)] = str(e2)
                continue
        prims.append(prim)
        point_ids[idx[inl]] = int(lab)
    return prims, point_ids, failures


def _detected_primitives(scan: Scan, seg) -> tuple[list[Primitive], np.ndarray]:
    """Bounded primitives of an automatic segmentation's detected shapes, and the per-point
    ids of their points (-1 elsewhere)."""
    from .fit._common import check_spread
    from .segment import detected_primitive

    ids = np.full(len(scan), -1, dtype=np.int64)
    prims: list[Primitive] = []
    for k, shape in seg.shapes.items():
        idx = np.flatnonzero(seg.labels == k)
        if len(idx) < MIN_SEGMENT_POINTS:
            continue
        try:
            # A surface needs points spanning two dimensions, a curved one three (a
            # "cylinder" through collinear points has any radius at all).
            check_spread(scan.points[idx], shape.kind, need=2 if shape.kind == "plane" else 3)
            prims.append(detected_primitive(shape, scan.points[idx], id=int(k), viewpoint=scan.viewpoint[:3]))
        except (FitError, InputError):  # degenerate points or extent: let the fitting core try
            continue
        ids[idx] = int(k)
    return prims, ids


def _inlier_groups(ids: np.ndarray):
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]

    def of(pid: int) -> np.ndarray:
        lo, hi = np.searchsorted(sorted_ids, [pid, pid + 1])
        return order[lo:hi]

    return of


def with_support(prims: list[Primitive], points: np.ndarray, ids: np.ndarray,
                 viewpoint: np.ndarray | None = None) -> tuple[list[Primitive], np.ndarray, dict]:
    """Each primitive as its points support it (:mod:`worldmodel.fit.support`: flat cones and
    strips become planes, far-reaching solids are trimmed, degenerate ones refused).

    Returns
    -------
    prims : list of Primitive
    ids : (N,) int64
        The per-point ids with refused primitives' points set to -1.
    stats : dict
        ``{"max_ratio": float, "ratios": {id: float}, "changed": {id: action}}`` (the
        model's ``stats["support"]``).
    """
    from .fit.support import supported_primitive

    of = _inlier_groups(ids)
    out, ratios, changed = [], {}, {}
    ids = ids.copy()
    for p in prims:
        idx = of(p.id)
        q, ratio, action = supported_primitive(p, points[idx], viewpoint)
        if action != "kept":
            changed[str(p.id)] = f"{action} ({p.type})"
        if q is None:
            ids[idx] = -1
            continue
        out.append(q)
        ratios[str(p.id)] = round(float(ratio), 4)
    worst = max(ratios.values(), default=None)
    return out, ids, {"max_ratio": worst, "ratios": ratios, "changed": changed}


def with_margins(prims: list[Primitive], points: np.ndarray, ids: np.ndarray) -> list[Primitive]:
    """Each primitive with its certified ``margin`` (:func:`worldmodel.fit.margins.solid_margin`
    of its inliers' distances from its bare solid, at least the round-off tolerance
    of the points' magnitude, :data:`worldmodel.tolerances.DEGENERACY_RTOL`).

    Parameters
    ----------
    prims : list of Primitive
    points : (N, 3) float64, metres, scan frame
    ids : (N,) int64
        Per point: the id of the primitive it is an inlier of, -1 none.
    """
    from .fit.margins import solid_margin
    from .tolerances import DEGENERACY_RTOL

    # No margin below the round-off of the data's coordinates (micrometres at metres, far
    # below any scanner's noise): a noise-free fit's residuals are of round-off size, and
    # its own points must not fall a hair outside it.
    floor = DEGENERACY_RTOL * float(np.abs(points).max()) if len(points) else 0.0
    of = _inlier_groups(ids)
    out = []
    for p in prims:
        idx = of(p.id)
        out.append(p.with_fit(margin=max(solid_margin(p, points[idx]), floor)))
    return out


def build_model_with_labels(scan: Scan, labels: np.ndarray | None = None, seed: int = 0, *,
                            raw_triangles: int | None = None, cover: bool = True,
                            boxes: bool = True, regularize: bool = True,
                            regularize_guard: str = "rms") -> tuple[WorldModel, np.ndarray]:
    """:func:`build_model` that also returns the per-finite-point primitive ids (-1 none:
    residual obstacles do not label points). Runs with one OpenBLAS thread
    (:func:`worldmodel.blasthreads.blas_threads`: the same model, less CPU)."""
    from .blasthreads import blas_threads

    with blas_threads(1):
        return _build_model_with_labels(scan, labels, seed, raw_triangles=raw_triangles, cover=cover,
                                        boxes=boxes, regularize=regularize, regularize_guard=regularize_guard)


def _build_model_with_labels(scan: Scan, labels: np.ndarray | None, seed: int, *, raw_triangles: int | None,
                             cover: bool, boxes: bool, regularize: bool,
                             regularize_guard: str) -> tuple[WorldModel, np.ndarray]:
    t0 = time.perf_counter()
    spacing_job = None
    if cover and len(scan) >= 3:
        from concurrent.futures import ThreadPoolExecutor

        from .cover import spacing_index

        # the residual-obstacle cover's neighbour index depends on the points alone: it is
        # built on a second core while the segmentation runs (numpy and the k-d tree
        # release the GIL for most of it)
        pool = ThreadPoolExecutor(max_workers=1)
        spacing_job = pool.submit(spacing_index, scan.points, scan.viewpoint[:3])
        pool.shutdown(wait=False)
    kinds = None
    extra: dict = {}
    detected: list[Primitive] = []
    detected_ids = None
    if labels is None:
        from .segment import segment_scan

        seg = segment_scan(scan, seed=seed)
        labels, kinds = seg.labels, seg.kinds
        extra["segmentation"] = "automatic"
        extra["segmentation_seconds"] = {k: round(v, 4) for k, v in seg.seconds.items()}
        # repeated points, merged before estimation (they share their representative's id)
        extra["duplicate_points"] = int(seg.duplicates)
        # Detected primitives pass through: the detector already fitted them robustly and
        # refined them geometrically, so they are only bounded here. Segments of kind None
        # (smooth regions that one quadric explains) go to the fitting core.
        detected, detected_ids = _detected_primitives(scan, seg)
        labels = np.where(detected_ids >= 0, -1, labels)
    else:
        labels = np.asarray(labels, dtype=np.int64)
        if labels.shape == (scan.input_points,):
            labels = labels[scan.source_index]  # file order -> finite points
        elif labels.shape != (len(scan),):
            raise InputError(f"labels must have one entry per input point ({scan.input_points}), "
                             f"got {labels.shape}")
        extra["segmentation"] = "labels"
    prims, ids, failures = fit_segments(scan, labels, kinds, seed)
    if detected:
        prims = sorted(prims + detected, key=lambda p: p.id)
        ids = np.where(detected_ids >= 0, detected_ids, ids)
    prims, ids, support = with_support(prims, scan.points, ids, scan.viewpoint[:3])
    extra["support"] = support
    unsnapped = prims  # the fits before regularisation (the box guard's reference)
    if regularize:  # as-built regularity (worldmodel.fit.regularize), before the margins it moves
        from .fit.regularize import regularize as _regularize
        from .fit.regularize import snap_stats

        prims, snaps = _regularize(prims, scan.points, ids, guard=regularize_guard,
                                   viewpoint=scan.viewpoint[:3] if regularize_guard == "noise" else None)
        extra["regularization"] = snap_stats(snaps)
    prims, ids, extra["off_surface_points"] = without_off_surface(prims, scan.points, ids)
    prims = with_margins(prims, scan.points, ids)
    if boxes:
        from .fit.boxes import assemble_boxes
        from .fit.support import support_ratio

        of = _inlier_groups(ids)
        found, faces = assemble_boxes(prims, lambda pid: scan.points[of(pid)], scan.points, scan.viewpoint[:3],
                                      max((p.id for p in prims), default=-1) + 1)
        if regularize:  # a box of snapped faces is held to the snaps' rms guard
            from .fit.regularize import guard_boxes

            found = guard_boxes(found, faces, unsnapped, lambda pid: scan.points[of(pid)], scan.viewpoint[:3])
        for b, f in zip(found, faces):
            support["ratios"][str(b.id)] = round(support_ratio(b, np.vstack([scan.points[of(i)] for i in f])), 4)
        support["max_ratio"] = max(support["ratios"].values(), default=None)
        prims = prims + found
        extra["boxes"] = {str(b.id): f for b, f in zip(found, faces)}
    if failures:
        extra["unfitted_segments"] = {str(k): v for k, v in sorted(failures.items())}
    if cover:
        from .cover import cover_points

        first = max((p.id for p in prims), default=-1) + 1
        cov = cover_points(scan.points, prims, first, viewpoint=scan.viewpoint[:3],
                           precomputed=spacing_job.result() if spacing_job is not None else None)
        prims = prims + cov.obstacles
        extra["coverage"] = cov.stats()
    model = WorldModel(
        primitives=prims,
        source={"path": scan.path or "", "points": int(scan.input_points), "finite_points": int(len(scan))},
        unmodeled_points=int(np.sum(ids < 0)),  # points no fitted surface explains
        raw_triangles=int(raw_triangles or 0),
        seconds=time.perf_counter() - t0,
        extra_stats=extra,
    )
    return model, ids


def build_model(scan: Scan, labels: np.ndarray | None = None, seed: int = 0, *,
                raw_triangles: int | None = None, cover: bool = True, boxes: bool = True,
                regularize: bool = True, regularize_guard: str = "rms") -> WorldModel:
    """Build a world model from a scan.

    Parameters
    ----------
    scan : Scan
    labels : (N,) or (input_points,) int64, optional
        Segment label per finite point (or per input point in file order, as
        :func:`worldmodel.io.load_labels` returns); -1 = unlabelled. Each segment is fitted
        with :func:`worldmodel.fit.fit_segment` (``kind="auto"``) and its primitive's id is
        its label. Without labels the scan is segmented automatically
        (:func:`worldmodel.segment.segment_scan`) and each segment fitted with its kind hint.
    seed : int
        Seeds segmentation and the robust fits.
    raw_triangles : int, optional
        Triangles of the raw triangulated scan (for the reduction statistics).
    cover : bool
        Cover every point that no fitted solid holds (and that is not an isolated outlier)
        with residual obstacles (:mod:`worldmodel.cover`); False leaves only the fits.
    boxes : bool
        Add a ``box`` for every 2 or 3 mutually orthogonal faces that meet along edges
        (:mod:`worldmodel.fit.boxes`; ``stats["boxes"]`` names their faces).
    regularize : bool
        Snap near-parallel/orthogonal planes and cylinder/torus axes to one frame and refit
        (:func:`worldmodel.fit.regularize.regularize`; reported in ``stats["regularization"]``).
    regularize_guard : {"rms", "noise"}
        The snaps' guard (``guard`` of :func:`~worldmodel.fit.regularize.regularize`): a
        primitive's rms may grow by 10 % at most, or (``"noise"``) also more where its
        snapped residuals are what the scan's range noise gives.

    Returns
    -------
    WorldModel
        Every fitted primitive carries its certified ``margin``
        (:mod:`worldmodel.fit.margins`); residual obstacles follow the fits
        (``source="residual"``); ``stats["coverage"]`` counts them and the isolated
        outliers. Points of unlabelled or unfittable segments, and segment outliers, count
        as ``unmodeled_points`` (points no fitted surface explains).

    Examples
    --------
    An organized 30 x 40 scan of a tilted plane becomes one plane primitive:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from worldmodel.io import load_scan
    >>> u, v = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 30))
    >>> path = Path(tempfile.mkdtemp()) / "tilt.npy"
    >>> np.save(path, np.dstack([u, v, 0.2 + 0.1 * u]))
    >>> model = build_model(load_scan(path))
    >>> [p.type for p in model.primitives], model.unmodeled_points
    (['plane'], 0)
    >>> plane = model.primitives[0]
    >>> bool(abs(abs(plane.normal @ [-0.1, 0.0, 1.0]) / np.hypot(0.1, 1.0) - 1) < 1e-6)
    True
    """
    return build_model_with_labels(scan, labels, seed, raw_triangles=raw_triangles, cover=cover, boxes=boxes,
                                   regularize=regularize, regularize_guard=regularize_guard)[0]


def without_off_surface(prims: list[Primitive], points: np.ndarray,
                        ids: np.ndarray) -> tuple[list[Primitive], np.ndarray, int]:
    """The primitives and per-point ids without the inliers that lie off their plane's
    surface (:func:`worldmodel.fit.margins.off_surface`; their ids set to -1, the planes'
    ``inliers``, ``rms`` and ``max_residual`` those of the rest), so the certified margins
    bound the surface and the residual obstacles (:mod:`worldmodel.cover`) hold those
    points; and how many there were (the model's ``stats["off_surface_points"]``)."""
    from .fit.margins import off_surface

    of = _inlier_groups(ids)
    ids, n, out = ids.copy(), 0, []
    for p in prims:
        idx = of(p.id)
        off = off_surface(p, points[idx]) if len(idx) else np.zeros(0, bool)
        if off.any():
            ids[idx[off]], n = -1, n + int(off.sum())
            d = p.distance(points[idx[~off]])
            p = p.with_fit(inliers=int(len(d)), rms=float(np.sqrt(np.mean(d**2))), max_residual=float(d.max()))
        out.append(p)
    return out, ids, n
