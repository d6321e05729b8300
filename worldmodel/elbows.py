"""Pipe elbows in an automatic segmentation: a bend between two pipes of one radius, found
as one torus.

The detector of :mod:`worldmodel.segment` knows planes, spheres, cylinders and cones; an
elbow between two pipes comes out of it as short cylinder fragments, a general-quadric
segment or unmodelled points, and the two pipes' cylinders eat into the bend. This stage
runs after segmentation (:func:`find_elbows`):

1. **Pairs of pipes** that can bound one elbow: two cylinders of the same radius (within
   15 %) whose axes are not parallel and nearly meet (within half a radius), each pipe
   ending near the corner where the axes meet.
2. **Candidate points** around the corner (not on planes), and the **torus** of the bend:
   initialised from the two pipes' axes (:func:`worldmodel.fit.torus.torus_from_cylinders`:
   its axis is normal to the axes' plane, its centre on their bisector), then the robust
   geometric fit of :func:`worldmodel.fit.torus.fit_torus`.
3. **Checks**: the tube radius matches the pipes', the torus is tangent to both pipe axes
   (its centre at the bend radius from each), and enough points lie on it closely.
   A cone segment a cylinder explains as well (a short riser the detector took for a
   steep cone) is a pipe candidate too; it becomes that cylinder only if it bounds an elbow.
4. **Relabelling**: the points within the inlier distance of the torus and inside its
   wedge (between the two tangent points) become one segment of kind ``"torus"``;
   fragments that were mostly bend vanish into it; both pipes are refitted on the points
   they keep.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .errors import FitError

__all__ = ["find_elbows", "torus_shape_params"]

# Same pipe: tube radii within this fraction; axes that nearly meet: within this many radii.
_RADIUS_TOL = 0.15
_MEET_TOL = 0.5
# An elbow bends by more than this (two pipes nearly in line are one pipe, not an elbow).
_MIN_BEND = math.radians(20.0)
# The pipes' free ends reach within this many radii of the corner (elbows of a bend radius
# up to about 4 pipe diameters).
_MAX_REACH = 10.0


def torus_shape_params(center: np.ndarray, axis: np.ndarray, major: float, minor: float) -> np.ndarray:
    """The detector's parameter vector of a torus: ``(cx, cy, cz, ax, ay, az, R, r)``."""
    return np.concatenate([center, axis, [major, minor]]).astype(np.float64)


def _axis_corner(p1, a1, p2, a2) -> tuple[np.ndarray, float]:
    """Mid-point of the closest points of two lines and their distance."""
    w = p1 - p2
    b = float(a1 @ a2)
    den = 1 - b * b
    t1 = (b * (a2 @ w) - (a1 @ w)) / den
    t2 = ((a2 @ w) - b * (a1 @ w)) / den
    q1, q2 = p1 + t1 * a1, p2 + t2 * a2
    return 0.5 * (q1 + q2), float(np.linalg.norm(q1 - q2))


def _pairs(seg, points: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    cyl = {k: s.params for k, s in seg.shapes.items() if s.kind == "cylinder"}
    keys = sorted(cyl, key=lambda k: -seg.shapes[k].inliers)
    out = []
    for i, ki in enumerate(keys):
        for kj in keys[i + 1:]:
            pa, pb = cyl[ki], cyl[kj]
            ra, rb = pa[6], pb[6]
            if abs(ra - rb) > _RADIUS_TOL * max(ra, rb):
                continue
            aa, ab = pa[3:6], pb[3:6]
            if math.acos(min(1.0, abs(float(aa @ ab)))) < _MIN_BEND:
                continue
            corner, gap = _axis_corner(pa[:3], aa, pb[:3], ab)
            r = 0.5 * (ra + rb)
            if gap > _MEET_TOL * r:
                continue
            ok = True
            for k, p in ((ki, pa), (kj, pb)):
                h = (points[seg.labels == k] - corner) @ p[3:6]
                # the corner lies beyond one end of the pipe, not far from it
                lo, hi = float(h.min()), float(h.max())
                reach = max(lo, -hi)
                if reach < -r or reach > _MAX_REACH * r:
                    ok = False
            if ok:
                out.append((ki, kj, corner))
    return out


def _try_elbow(seg, points: np.ndarray, ki: int, kj: int, corner: np.ndarray, eps: float, min_points: int):
    from .fit.torus import fit_torus, torus_from_cylinders, torus_residual

    if min(np.count_nonzero(seg.labels == k) for k in (ki, kj)) < 8:  # a fragment taken by an earlier bend
        return None
    pa, pb = (_mid_axis(seg.shapes[k].params, points[seg.labels == k]) for k in (ki, kj))
    r = 0.5 * (pa[6] + pb[6])
    planes = [k for k, s in seg.shapes.items() if s.kind == "plane"]
    near = np.linalg.norm(points - corner, axis=1) <= _MAX_REACH * r
    cand = near & ~np.isin(seg.labels, planes)
    if cand.sum() < min_points:
        return None
    idx = np.flatnonzero(cand)
    pts = points[idx]
    try:
        # the bend is scored on the points neither pipe explains (its middle): a torus of a
        # too large bend radius runs along the pipes, and their points would vote for it
        from .fit.geometric import signed_residual as _signed_residual

        free = (np.abs(_signed_residual("cylinder", pa, pts)) > eps) & (np.abs(_signed_residual("cylinder", pb, pts)) > eps)
        if free.sum() < min_points:
            return None
        init = torus_from_cylinders(pts[free], pa[:3], pa[3:6], pb[:3], pb[3:6], radius=r,
                                    threshold=max(3 * eps, 0.1 * r))
        # the bend: points inside the initial torus's wedge, near its surface
        res0 = np.abs(torus_residual(pts, init.center, init.axis, init.major_radius, init.minor_radius))
        wedge0 = _wedge(pts, init.center, init.axis, (pa, pb))
        sel = wedge0 & (res0 <= max(3 * eps, 0.25 * r))
        if sel.sum() < min_points:
            return None
        prim, _ = fit_torus(pts[sel], init=init)
    except FitError:
        return None
    big, small = prim.major_radius, prim.minor_radius
    if abs(small - r) > _RADIUS_TOL * r or not big > small:
        return None
    # tangent to both pipes: the centre at the bend radius from each pipe's axis
    for p in (pa, pb):
        v = prim.center - p[:3]
        off = float(np.linalg.norm(v - (v @ p[3:6]) * p[3:6]))
        if abs(off - big) > max(0.1 * big, 3 * eps):
            return None
    res = np.abs(torus_residual(pts, prim.center, prim.axis, big, small))
    inl = (res <= eps) & _wedge(pts, prim.center, prim.axis, (pa, pb))
    if inl.sum() < min_points:
        return None
    rms = float(np.sqrt(np.mean(res[inl] ** 2)))
    if rms > eps:
        return None
    return idx[inl], torus_shape_params(prim.center, prim.axis, big, small), rms


def _mid_axis(params: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Cylinder params with the axis point moved to the middle of the pipe's points (the
    corner's side of a pipe is then where its points are not)."""
    out = params.copy()
    a = params[3:6]
    out[:3] = params[:3] + float((pts.mean(axis=0) - params[:3]) @ a) * a
    return out


def _wedge(pts: np.ndarray, center: np.ndarray, axis: np.ndarray, pipes) -> np.ndarray:
    """Points whose angle about the torus axis lies between the two pipes' tangent points
    (the feet of the centre on the pipe axes), the shorter way round."""
    from .primitives import orthonormal_frame

    f = orthonormal_frame(axis)
    ang = []
    for p in pipes:
        foot = p[:3] + ((center - p[:3]) @ p[3:6]) * p[3:6]
        q = (foot - center) @ f
        ang.append(math.atan2(q[1], q[0]))
    a0, a1 = ang
    span = (a1 - a0) % (2 * math.pi)
    if span > math.pi:
        a0, span = a1, 2 * math.pi - span
    loc = (pts - center) @ f
    theta = np.arctan2(loc[:, 1], loc[:, 0])
    return np.mod(theta - a0, 2 * math.pi) <= span


def _cones_as_pipes(points: np.ndarray, seg) -> dict:
    """Per cone segment that a cylinder explains about as well (the robust cylinder fit keeps
    80 % of its points, at an rms within 10 % of the cone's or within the detector's
    epsilon/2): that cylinder as a detected shape."""
    from .fit.select import fit_segment
    from .primitives import Cylinder
    from .segment import DetectedShape

    out = {}
    for k, s in seg.shapes.items():
        if s.kind != "cone":
            continue
        pts = points[seg.labels == k]
        if len(pts) < 20:
            continue
        try:
            cyl = fit_segment(pts, kind="cylinder", seed=0)
        except FitError:
            continue
        if not isinstance(cyl, Cylinder) or cyl.inliers < 0.8 * len(pts):
            continue
        if cyl.rms <= max(1.1 * s.rms, 0.5 * float(seg.epsilon)):  # over its own (robust) inliers
            params = np.concatenate([cyl.center, cyl.axis, [cyl.radius]]).astype(np.float64)
            out[k] = DetectedShape("cylinder", params, s.inliers, float(cyl.rms))
    return out


def find_elbows(points: np.ndarray, seg, rng: np.random.Generator | None = None):
    """The segmentation with each elbow between two pipes of one radius as one torus
    segment (kind ``"torus"``; its shape's params from :func:`torus_shape_params`).

    Parameters
    ----------
    points : (N, 3) float64
        The scan's finite points (the segmentation's labels index them).
    seg : worldmodel.segment.Segmentation
    rng : numpy.random.Generator, optional
        Seeds the subsample the pipes are refitted on.

    Returns
    -------
    Segmentation
        ``seg`` itself when no elbow is found.

    Examples
    --------
    >>> from fixtures.scenes import load_scene
    >>> from worldmodel.segment import segment_scan
    >>> sim = load_scene("elbow")
    >>> seg = segment_scan(sim.scan)  # find_elbows runs inside
    >>> sorted(set(seg.kinds.values()) - {None})
    ['cylinder', 'plane', 'torus']
    """
    from .fit.geometric import refit_shape as _refit
    from .segment import DetectedShape

    if not seg.shapes:
        return seg
    rng = np.random.default_rng(0) if rng is None else rng
    eps = float(seg.epsilon)
    tau = max(int(seg.min_points), 12)
    labels = seg.labels.copy()
    kinds = dict(seg.kinds)
    shapes = dict(seg.shapes)
    used: set[int] = set()
    # a short pipe the detector took for a cone (a steep, tilted cone on a few hundred
    # noisy points of a riser) is a pipe candidate when a cylinder explains its points as
    # well; it stays a cone unless it bounds an elbow
    cones = _cones_as_pipes(points, seg)
    for k, shape in cones.items():
        shapes[k] = shape
        kinds[k] = "cylinder"
    cur = replace(seg, labels=labels, kinds=kinds, shapes=shapes)
    for ki, kj, corner in _pairs(cur, points):
        if ki in used or kj in used:
            continue
        got = _try_elbow(cur, points, ki, kj, corner, eps, tau)
        if got is None:
            continue
        members, params, rms = got
        new = max(kinds) + 1 if kinds else 0
        before = labels[members]
        labels[members] = new
        # fragments that were mostly bend vanish into it
        for k in np.unique(before[before >= 0]):
            k = int(k)
            if k in (ki, kj) or kinds.get(k) == "plane":
                continue
            left = np.count_nonzero(labels == k)
            moved = np.count_nonzero(before == k)
            if left < moved or left < tau:
                labels[labels == k] = -1
        kinds[new] = "torus"
        shapes[new] = DetectedShape("torus", params, int(len(members)), rms)
        for k in (ki, kj):
            idx = np.flatnonzero(labels == k)
            if len(idx) >= 8:
                fit = idx if len(idx) <= 5000 else rng.choice(idx, 5000, replace=False)
                p = _refit("cylinder", shapes[k].params, points[fit])
                shapes[k] = DetectedShape("cylinder", p, int(len(idx)), shapes[k].rms)
        used.update((ki, kj))
    for k in cones:
        if k not in used:
            shapes[k], kinds[k] = seg.shapes[k], seg.kinds[k]
    if not used:
        return seg
    for k in [k for k in kinds if not np.any(labels == k)]:
        kinds.pop(k)
        shapes.pop(k, None)
    return replace(seg, labels=labels, kinds=dict(sorted(kinds.items())), shapes=dict(sorted(shapes.items())))
