"""As-built regularity after fitting: plane normals and cylinder/torus axes snapped to the
relations the world has (parallel, orthogonal, coplanar), then refitted.

Independently fitted walls, floors and pipes come out a fraction of a degree off each
other, which shows as slivers and gaps where they meet. :func:`regularize` (CGAL's
Shape_regularization does the plane half of this; here axes join the same frame):

1. **Directions** (plane normals, cylinder and torus axes, up to sign) are clustered,
   largest primitive first: a direction joins a cluster whose weighted mean is parallel to
   it within the pair's tolerance (``max(min_angle, 3 sigma)``, at most ``max_angle``, with
   ``sigma`` the fits' own angular standard errors: rms / (sqrt(n) x the inliers' spread)).
2. **Frame**: the heaviest plane cluster (the floor, in a room) is the first axis; clusters
   orthogonal to it within tolerance are made exactly orthogonal; the heaviest of those is
   the second axis, and a cluster orthogonal to both becomes the third (their cross product);
   the remaining orthogonal clusters pair up the same way (a box turned on the floor).
3. **Snap and refit**: every member takes its cluster's direction; a plane refits its offset
   (the mean of its inliers along the normal), planes of one direction whose offsets agree
   within 3 rms share one (coplanar); a cylinder refits its axis position and radius with
   the axis held (circle fit in the normal plane); a torus keeps its centre and radii.
4. **Guard**: a primitive whose rms would grow by more than ``max_rms_growth`` (default 10 %)
   keeps its own fit.

Each primitive's relation and how far it moved are reported (:class:`Snap`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..primitives import Cylinder, Plane, Primitive, Torus

__all__ = ["Snap", "regularize"]

#: Largest angle (degrees) a direction is moved to join a relation.
MAX_ANGLE = 3.0
#: Smallest tolerance (degrees): as-built surfaces are regular to about this, beyond the noise.
MIN_ANGLE = 1.0
#: A snap may grow a primitive's rms by at most this fraction.
MAX_RMS_GROWTH = 0.10


@dataclass(frozen=True)
class Snap:
    """What regularisation did to one primitive.

    Attributes
    ----------
    id : int
    relation : str
        ``"frame-1"``/``"frame-2"``/``"frame-3"`` (an axis of the common frame), ``"orthogonal"``
        (orthogonal to the first axis), ``"orthogonal-pair"`` (orthogonal to the first axis and
        to an ``"orthogonal"`` one), ``"parallel"`` (a direction shared with others),
        ``"coplanar"`` may be appended for planes sharing one offset; ``"none"``.
    moved_deg : float
        Angle the direction turned.
    moved_m : float
        Largest displacement of the primitive's points' foot (plane offset change, cylinder
        axis shift).
    rms_before, rms_after : float, metres
    kept : bool
        False where the guard rejected the snap (the primitive is unchanged).
    """

    id: int
    relation: str
    moved_deg: float
    moved_m: float
    rms_before: float
    rms_after: float
    kept: bool


def _direction(p: Primitive) -> np.ndarray | None:
    if isinstance(p, Plane):
        return p.normal
    if isinstance(p, (Cylinder, Torus)):
        return p.axis
    return None


def _sigma(p: Primitive, pts: np.ndarray) -> float:
    """Angular standard error (radians) of a fitted direction."""
    n = max(len(pts), 1)
    if len(pts) < 3:
        return math.radians(MAX_ANGLE)
    c = pts - pts.mean(axis=0)
    lam = np.linalg.eigvalsh(c.T @ c / n)
    spread = math.sqrt(max(lam[-1], 1e-24))  # along the longest extent
    return float(max(p.rms, 1e-9) / (math.sqrt(n) * spread))


def _circle_fit(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Kasa circle fit then Gauss-Newton on the geometric distance (2-D points)."""
    a = np.column_stack([2 * q, np.ones(len(q))])
    sol, *_ = np.linalg.lstsq(a, np.sum(q * q, axis=1), rcond=None)
    c = sol[:2]
    r = math.sqrt(max(sol[2] + c @ c, 1e-24))
    for _ in range(10):
        d = q - c
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        res = rho - r
        jac = np.column_stack([-d / rho[:, None], -np.ones(len(q))])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c, r = c + step[:2], r + step[2]
        if np.linalg.norm(step) < 1e-12 * max(r, 1e-12):
            break
    return c, abs(float(r))


def _refit(p: Primitive, d: np.ndarray, pts: np.ndarray) -> tuple[Primitive, float]:
    """The primitive with direction ``d`` (sign kept), refitted; and its largest move (m)."""
    from .shapes import cylinder_extent

    old = _direction(p)
    d = d if d @ old >= 0 else -d
    if isinstance(p, Plane):
        off = float(np.mean(pts @ d)) if len(pts) else float(p.offset)
        poly = p.polygon - np.outer(p.polygon @ d - off, d) if len(p.polygon) else p.polygon
        r = pts @ d - off
        moved = float(np.max(np.abs((pts @ old - p.offset) - r))) if len(pts) else 0.0
        return replace(p, normal=d, offset=off, polygon=poly, rms=float(np.sqrt(np.mean(r * r))),
                       max_residual=float(np.abs(r).max())), moved
    if isinstance(p, Cylinder):
        from ..primitives import orthonormal_frame

        f = orthonormal_frame(d)
        q = (pts - p.center) @ f[:, :2]
        c2, rad = _circle_fit(q)
        point = p.center + f[:, :2] @ c2
        mid, height = cylinder_extent(pts, point, d)
        dd = pts - mid
        r = np.linalg.norm(dd - np.outer(dd @ d, d), axis=1) - rad
        return replace(p, axis=d, center=mid, radius=rad, height=height, rms=float(np.sqrt(np.mean(r * r))),
                       max_residual=float(np.abs(r).max())), float(np.linalg.norm(c2))
    if isinstance(p, Torus):
        ref = None
        if p.ref is not None:
            ref = p.ref - (p.ref @ d) * d
            ref = ref / np.linalg.norm(ref)
        t = replace(p, axis=d, ref=ref)
        r = t.signed_distance(pts)
        return replace(t, rms=float(np.sqrt(np.mean(r * r))), max_residual=float(np.abs(r).max())), 0.0
    return p, 0.0


def regularize(primitives: list[Primitive], points: np.ndarray, ids: np.ndarray, *,
               max_angle: float = MAX_ANGLE, min_angle: float = MIN_ANGLE,
               max_rms_growth: float = MAX_RMS_GROWTH) -> tuple[list[Primitive], list[Snap]]:
    """Snap plane normals and cylinder/torus axes to a common frame and refit.

    Parameters
    ----------
    primitives : list of Primitive
    points : (N, 3) float64
        The scan's finite points.
    ids : (N,) int64
        Per point, the id of the primitive it is an inlier of (-1 none).
    max_angle, min_angle : float, degrees
        Tolerance bounds of a relation (see the module notes).
    max_rms_growth : float
        Largest accepted relative growth of a primitive's rms.

    Returns
    -------
    (primitives, snaps)
        The regularised primitives (same order and ids) and one :class:`Snap` per primitive
        with a direction.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> a = np.column_stack([rng.uniform(0, 1, (200, 2)), 0.01 * np.sin(np.arange(200))])  # ~z = 0
    >>> b = np.column_stack([0.01 * np.cos(np.arange(200)), rng.uniform(0, 1, (200, 2))])  # ~x = 0
    >>> tilt = np.array([0.01, 0.0, 1.0]) / np.linalg.norm([0.01, 0.0, 1.0])
    >>> prims = [Plane(id=0, normal=tilt, offset=0.0, inliers=200, rms=0.007),
    ...          Plane(id=1, normal=[1.0, 0, 0], offset=0.0, inliers=200, rms=0.007)]
    >>> out, snaps = regularize(prims, np.vstack([a, b]), np.repeat([0, 1], 200))
    >>> round(abs(float(out[0].normal @ out[1].normal)), 12)
    0.0
    """
    ids = np.asarray(ids)
    items = []
    for k, p in enumerate(primitives):
        d = _direction(p)
        if d is None or p.source != "fit":
            continue
        pts = points[ids == p.id]
        if len(pts) < 3:
            continue
        items.append((k, d, max(p.inliers, 1), _sigma(p, pts), pts))
    if not items:
        return list(primitives), []
    lo, hi = math.radians(min_angle), math.radians(max_angle)

    def tol(s1: float, s2: float) -> float:
        return min(hi, max(lo, 3.0 * math.hypot(s1, s2)))

    # 1. clusters of parallel directions, heaviest first
    order = sorted(range(len(items)), key=lambda i: -items[i][2])
    clusters: list[dict] = []
    for i in order:
        _, d, w, s, _ = items[i]
        for c in clusters:
            m = c["sum"] / np.linalg.norm(c["sum"])
            if abs(float(m @ d)) >= math.cos(tol(s, c["sigma"])):
                c["sum"] += w * (d if d @ m >= 0 else -d)
                c["members"].append(i)
                c["weight"] += w
                c["planes"] += isinstance(primitives[items[i][0]], Plane)
                break
        else:
            clusters.append({"sum": w * d.astype(float), "members": [i], "weight": w, "sigma": s,
                             "planes": int(isinstance(primitives[items[i][0]], Plane))})
    for c in clusters:
        c["dir"] = c["sum"] / np.linalg.norm(c["sum"])
        c["relation"] = "parallel" if len(c["members"]) > 1 else "none"
    # 2. the frame: the heaviest plane cluster, what is orthogonal to it, the third axis
    plane_clusters = [c for c in clusters if c["planes"]]
    if plane_clusters:
        first = max(plane_clusters, key=lambda c: c["weight"])
        first["relation"] = "frame-1"
        a = first["dir"]
        ortho = [c for c in clusters if c is not first and abs(float(c["dir"] @ a)) <= math.sin(tol(c["sigma"], first["sigma"]))]
        for c in ortho:
            v = c["dir"] - (c["dir"] @ a) * a
            c["dir"] = v / np.linalg.norm(v)
            c["relation"] = "orthogonal"
        # within the orthogonal clusters, heaviest first: each unpaired one is an axis, and
        # a cluster orthogonal to it (within tolerance) becomes exactly first x it
        assigned: list[int] = []
        for rank, c in enumerate(sorted(ortho, key=lambda c: -c["weight"])):
            if id(c) in assigned:
                continue
            assigned.append(id(c))
            first_pair = rank == 0
            c["relation"] = "frame-2" if first_pair else "orthogonal"
            third = np.cross(a, c["dir"])
            for e in ortho:
                if id(e) not in assigned and abs(float(e["dir"] @ third)) >= math.cos(tol(e["sigma"], c["sigma"])):
                    e["dir"] = third if e["dir"] @ third >= 0 else -third
                    e["relation"] = "frame-3" if first_pair else "orthogonal-pair"
                    assigned.append(id(e))
    # 3. snap, refit, guard
    out = list(primitives)
    snaps: dict[int, Snap] = {}
    for c in clusters:
        for i in c["members"]:
            k, d, _, _, pts = items[i]
            p = primitives[k]
            new, moved = _refit(p, c["dir"], pts)
            turned = math.degrees(math.acos(min(1.0, abs(float(c["dir"] @ d)))))
            ok = new.rms <= (1 + max_rms_growth) * p.rms + 1e-12
            out[k] = new if ok else p
            snaps[k] = Snap(p.id, c["relation"], turned, moved, p.rms, new.rms if ok else p.rms, bool(ok))
        # coplanar planes: one offset where they agree within 3 rms
        planes = [i for i in c["members"] if isinstance(out[items[i][0]], Plane) and snaps[items[i][0]].kept]
        done: set[int] = set()
        for i in planes:
            if i in done:
                continue
            ki = items[i][0]
            base = out[ki]
            group = [j for j in planes if j not in done
                     and abs(out[items[j][0]].offset * (out[items[j][0]].normal @ base.normal) - base.offset)
                     <= 3 * max(base.rms, out[items[j][0]].rms)]
            if len(group) < 2:
                continue
            n = out[ki].normal
            allpts = np.vstack([items[j][4] for j in group])
            off = float(np.mean(allpts @ n))
            trial = {}
            for j in group:
                kj = items[j][0]
                pj = out[kj]
                sign = 1.0 if pj.normal @ n >= 0 else -1.0
                r = items[j][4] @ pj.normal - sign * off
                rms = float(np.sqrt(np.mean(r * r)))
                if rms > (1 + max_rms_growth) * primitives[kj].rms + 1e-12:
                    trial = {}
                    break
                poly = pj.polygon - np.outer(pj.polygon @ pj.normal - sign * off, pj.normal) if len(pj.polygon) else pj.polygon
                trial[kj] = replace(pj, offset=sign * off, polygon=poly, rms=rms, max_residual=float(np.abs(r).max()))
            for kj, pj in trial.items():
                out[kj] = pj
                s = snaps[kj]
                snaps[kj] = replace(s, relation=s.relation + "+coplanar", rms_after=pj.rms,
                                    moved_m=max(s.moved_m, abs(pj.offset - primitives[kj].offset)))
            done.update(group)
    return out, [snaps[k] for k in sorted(snaps)]


def snap_stats(snaps: list[Snap]) -> dict:
    """The additive ``stats["regularization"]`` field: per primitive id its relation, move
    and rms before/after."""
    return {str(s.id): {k: (round(v, 9) if isinstance(v, float) else v) for k, v in asdict(s).items() if k != "id"}
            for s in snaps}
