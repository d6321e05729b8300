"""The compiled fast path for primitive world models: closed-form distances in numba.

FCL through python-fcl pays about 2 us of Python-binding overhead per query even against a
single primitive, so for a model of a few tens of primitives the binding, not geometry,
dominates. :class:`FastChecker` answers the same questions in one compiled call per
configuration (or per batch of configurations), from the robot's conservative cover:
``robot.spheres(q)`` (default) or ``robot.capsules(q)``.

The obstacles are the :class:`~planning.scene.Piece` solids of :func:`~planning.scene.model_pieces`,
the same ones FCL is built from. Signed distances from a point (negative inside):

- sphere, box, finite cylinder: exact;
- cone (the solid frustum ``near <= h <= far`` of the range): exact, as the 2-D distance in
  the (radius, height) half-plane to the trapezoid of the frustum;
- bounded plane (the prism ``polygon x [-thickness, 0]`` of each convex piece of its extent
  polygon): exact, the product of the 2-D polygon distance and the interval distance;
- convex polyhedron: exact (inside: nearest face plane; outside: nearest face triangle
  among the faces that see the point);
- ellipsoid: exact outside (Newton on the closest-point equation, monotone from t = 0);
  inside a lower bound of the depth, ``-(1 - k) * min(radii)`` at scaled radius ``k``
  (the sign, which is all a collision test needs, is exact);
- quadric patch: unsigned distance to the triangles of its patch mesh (a surface, as FCL
  treats the same mesh as a BVH);
- half-space (a plane without extent): exact.

A margin (k x rms) is subtracted from the distance: the rounded Minkowski sum, which FCL's
inflated shapes contain (see :func:`planning.scene.fcl_geometry`).

A capsule (segment ``a-b``, radius ``r``) is checked against each convex piece by
golden-section search for the minimum of the piece's signed distance along the segment:
the signed distance of a convex set is a convex function, so the search finds the global
minimum (to ``0.618^40`` of the segment length).

Compiled with ``cache=True`` (the first run in a fresh checkout compiles for a few
seconds) and ``fastmath=False`` (no reassociation: answers are reproducible and agree with
the FCL reference to rounding).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numba import njit

from worldmodel.errors import InputError

from .scene import Piece, has_self_collision, ignored_links, model_pieces, piece_solid_vertices, within_bounds
from .validate import bisection_order, interpolate_states, motion_parameters

K_SPHERE, K_BOX, K_CYLINDER, K_ELLIPSOID, K_CONE, K_PRISM, K_POLYTOPE, K_HALFSPACE, K_TRIANGLE = range(9)
_BIG = 1e300
_GOLDEN_ITERATIONS = 40
_NEWTON_ITERATIONS = 60
_COVERS = ("spheres", "capsules")


# ---- point distances (numba) -------------------------------------------------------------

@njit(cache=True, fastmath=False)
def _local(data, off, x):
    """Coordinates of x in the frame (origin data[off:off+3], rotation data[off+3:off+12])."""
    dx = x[0] - data[off]
    dy = x[1] - data[off + 1]
    dz = x[2] - data[off + 2]
    r = off + 3
    # rotation stored row-major; local = R^T (x - o)
    lx = data[r + 0] * dx + data[r + 3] * dy + data[r + 6] * dz
    ly = data[r + 1] * dx + data[r + 4] * dy + data[r + 7] * dz
    lz = data[r + 2] * dx + data[r + 5] * dy + data[r + 8] * dz
    return lx, ly, lz


@njit(cache=True, fastmath=False)
def _seg2(px, py, ax, ay, bx, by):
    ex = bx - ax
    ey = by - ay
    ll = ex * ex + ey * ey
    t = 0.0
    if ll > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey) / ll
        t = min(1.0, max(0.0, t))
    dx = px - (ax + t * ex)
    dy = py - (ay + t * ey)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, fastmath=False)
def _poly2_sdf(data, off, k, px, py):
    """Signed distance to a convex CCW polygon of k vertices at data[off:off+2k]."""
    worst = -_BIG
    for i in range(k):
        j = (i + 1) % k
        ax = data[off + 2 * i]
        ay = data[off + 2 * i + 1]
        bx = data[off + 2 * j]
        by = data[off + 2 * j + 1]
        ex = bx - ax
        ey = by - ay
        ln = math.sqrt(ex * ex + ey * ey)
        if ln == 0.0:
            continue
        s = ((px - ax) * ey - (py - ay) * ex) / ln
        if s > worst:
            worst = s
    if worst <= 0.0:
        return worst
    best = _BIG
    for i in range(k):
        j = (i + 1) % k
        d = _seg2(px, py, data[off + 2 * i], data[off + 2 * i + 1], data[off + 2 * j], data[off + 2 * j + 1])
        if d < best:
            best = d
    return best


@njit(cache=True, fastmath=False)
def _triangle_distance(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Distance from a point to a triangle (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        else:
            den = va + vb + vc
            if den == 0.0:  # degenerate triangle: nearest of its vertices
                qx, qy, qz = ax, ay, az
            else:
                v = vb / den
                w = vc / den
                qx = ax + abx * v + acx * w
                qy = ay + aby * v + acy * w
                qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, fastmath=False)
def _ellipsoid_sdf(y0, y1, y2, e0, e1, e2):
    y0 = abs(y0)
    y1 = abs(y1)
    y2 = abs(y2)
    k2 = (y0 / e0) ** 2 + (y1 / e1) ** 2 + (y2 / e2) ** 2
    if k2 <= 1.0:
        return -(1.0 - math.sqrt(k2)) * min(e0, min(e1, e2))
    # closest point x_i = e_i^2 y_i / (t + e_i^2), g(t) = sum (e_i y_i / (t + e_i^2))^2 - 1;
    # g is convex and decreasing for t > -min e^2, so Newton from t = 0 (g > 0) climbs
    # monotonically to the root without overshooting
    a0, a1, a2 = e0 * e0, e1 * e1, e2 * e2
    t = 0.0
    for _ in range(_NEWTON_ITERATIONS):
        r0 = e0 * y0 / (t + a0)
        r1 = e1 * y1 / (t + a1)
        r2 = e2 * y2 / (t + a2)
        g = r0 * r0 + r1 * r1 + r2 * r2 - 1.0
        dg = -2.0 * (r0 * r0 / (t + a0) + r1 * r1 / (t + a1) + r2 * r2 / (t + a2))
        if dg == 0.0:
            break
        step = g / dg
        t_new = t - step
        if not (t_new > t):
            break
        converged = t_new - t <= 1e-15 * (1.0 + t_new)
        t = t_new
        if converged:
            break
    x0 = a0 * y0 / (t + a0) - y0
    x1 = a1 * y1 / (t + a1) - y1
    x2 = a2 * y2 / (t + a2) - y2
    return math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


@njit(cache=True, fastmath=False)
def _sdf(kind, data, off, x):
    """Signed distance from point x (3,) to the piece stored at data[off:]."""
    if kind == K_SPHERE:
        dx = x[0] - data[off]
        dy = x[1] - data[off + 1]
        dz = x[2] - data[off + 2]
        return math.sqrt(dx * dx + dy * dy + dz * dz) - data[off + 3]
    if kind == K_BOX:
        lx, ly, lz = _local(data, off, x)
        qx = abs(lx) - data[off + 12]
        qy = abs(ly) - data[off + 13]
        qz = abs(lz) - data[off + 14]
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)
    if kind == K_CYLINDER:
        lx, ly, lz = _local(data, off, x)
        qr = math.sqrt(lx * lx + ly * ly) - data[off + 12]
        qh = abs(lz) - data[off + 13]
        orr = max(qr, 0.0)
        oh = max(qh, 0.0)
        return math.sqrt(orr * orr + oh * oh) + min(max(qr, qh), 0.0)
    if kind == K_ELLIPSOID:
        lx, ly, lz = _local(data, off, x)
        return _ellipsoid_sdf(lx, ly, lz, data[off + 12], data[off + 13], data[off + 14])
    if kind == K_CONE:
        lx, ly, lz = _local(data, off, x)
        rho = math.sqrt(lx * lx + ly * ly)
        # mirrored trapezoid (4 vertices) stored after the frame
        return _poly2_sdf(data, off + 12, 4, rho, lz)
    if kind == K_PRISM:
        lx, ly, lz = _local(data, off, x)
        thickness = data[off + 12]
        k = int(data[off + 13])
        a = _poly2_sdf(data, off + 14, k, lx, ly)
        b = max(lz, -thickness - lz)
        oa = max(a, 0.0)
        ob = max(b, 0.0)
        return math.sqrt(oa * oa + ob * ob) + min(max(a, b), 0.0)
    if kind == K_POLYTOPE:
        nf = int(data[off])
        nv = int(data[off + 1])
        planes = off + 2
        verts = planes + 4 * nf
        faces = verts + 3 * nv
        worst = -_BIG
        for f in range(nf):
            p = planes + 4 * f
            s = data[p] * x[0] + data[p + 1] * x[1] + data[p + 2] * x[2] - data[p + 3]
            if s > worst:
                worst = s
        if worst <= 0.0:
            return worst
        best = _BIG
        for f in range(nf):
            p = planes + 4 * f
            s = data[p] * x[0] + data[p + 1] * x[1] + data[p + 2] * x[2] - data[p + 3]
            if s <= 0.0 or s >= best:
                continue
            i = verts + 3 * int(data[faces + 3 * f])
            j = verts + 3 * int(data[faces + 3 * f + 1])
            m = verts + 3 * int(data[faces + 3 * f + 2])
            d = _triangle_distance(x[0], x[1], x[2], data[i], data[i + 1], data[i + 2],
                                   data[j], data[j + 1], data[j + 2], data[m], data[m + 1], data[m + 2])
            if d < best:
                best = d
        return best
    if kind == K_HALFSPACE:
        return data[off] * x[0] + data[off + 1] * x[1] + data[off + 2] * x[2] - data[off + 3]
    # K_TRIANGLE
    return _triangle_distance(x[0], x[1], x[2], data[off], data[off + 1], data[off + 2],
                              data[off + 3], data[off + 4], data[off + 5],
                              data[off + 6], data[off + 7], data[off + 8])


@njit(cache=True, fastmath=False)
def _aabb_point(x, lo, hi):
    d = 0.0
    for a in range(3):
        if x[a] < lo[a]:
            d += (lo[a] - x[a]) ** 2
        elif x[a] > hi[a]:
            d += (x[a] - hi[a]) ** 2
    return math.sqrt(d)


@njit(cache=True, fastmath=False)
def _aabb_segment(a, b, lo, hi):
    """A lower bound of the distance between segment a-b and a box: box vs the segment's box."""
    d = 0.0
    for k in range(3):
        smin = min(a[k], b[k])
        smax = max(a[k], b[k])
        if smax < lo[k]:
            d += (lo[k] - smax) ** 2
        elif smin > hi[k]:
            d += (smin - hi[k]) ** 2
    return math.sqrt(d)


@njit(cache=True, fastmath=False)
def _spheres_min(centres, radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend, cap, stop_below):
    """min over spheres and pieces of (signed distance - radius - margin), or ``cap`` if
    none is below it.

    Pieces whose box is at least ``best`` away are skipped; returns as soon as the minimum
    drops below ``stop_below`` (a collision or clearance test)."""
    best = cap
    for s in range(centres.shape[0]):
        c = centres[s]
        r = radii[s]
        for g in range(gstart.shape[0]):
            if _aabb_point(c, glo[g], ghi[g]) - r >= best:
                continue
            for p in range(gstart[g], gend[g]):
                if _aabb_point(c, lo[p], hi[p]) - r >= best:
                    continue
                v = _sdf(kinds[p], data, starts[p], c) - margins[p] - r
                if v < best:
                    best = v
                    if best < stop_below:
                        return best
    return best


@njit(cache=True, fastmath=False)
def _segment_sdf_min(kind, data, off, a, b):
    """min over t in [0, 1] of the piece's signed distance at a + t (b - a) (golden section,
    exact for convex pieces)."""
    x = np.empty(3)
    invphi = 0.6180339887498949
    lo_t = 0.0
    hi_t = 1.0
    t1 = hi_t - invphi * (hi_t - lo_t)
    t2 = lo_t + invphi * (hi_t - lo_t)
    for k in range(3):
        x[k] = a[k] + t1 * (b[k] - a[k])
    f1 = _sdf(kind, data, off, x)
    for k in range(3):
        x[k] = a[k] + t2 * (b[k] - a[k])
    f2 = _sdf(kind, data, off, x)
    for _ in range(_GOLDEN_ITERATIONS):
        if f1 <= f2:
            hi_t = t2
            t2 = t1
            f2 = f1
            t1 = hi_t - invphi * (hi_t - lo_t)
            for k in range(3):
                x[k] = a[k] + t1 * (b[k] - a[k])
            f1 = _sdf(kind, data, off, x)
        else:
            lo_t = t1
            t1 = t2
            f1 = f2
            t2 = lo_t + invphi * (hi_t - lo_t)
            for k in range(3):
                x[k] = a[k] + t2 * (b[k] - a[k])
            f2 = _sdf(kind, data, off, x)
    best = min(f1, f2)
    # the minimum may sit at an end point, which the open bracket only approaches
    fa = _sdf(kind, data, off, a)
    fb = _sdf(kind, data, off, b)
    return min(best, min(fa, fb))


@njit(cache=True, fastmath=False)
def _capsules_min(a, b, radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend, cap, stop_below):
    best = cap
    for s in range(a.shape[0]):
        r = radii[s]
        for g in range(gstart.shape[0]):
            if _aabb_segment(a[s], b[s], glo[g], ghi[g]) - r >= best:
                continue
            for p in range(gstart[g], gend[g]):
                if _aabb_segment(a[s], b[s], lo[p], hi[p]) - r >= best:
                    continue
                v = _segment_sdf_min(kinds[p], data, starts[p], a[s], b[s]) - margins[p] - r
                if v < best:
                    best = v
                    if best < stop_below:
                        return best
    return best


@njit(cache=True, fastmath=False)
def _spheres_batch(centres, radii, order, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                   cap, stop_below, first_only):
    """Per configuration (B, K, 3) / (B, K): the capped minimum; with ``first_only`` stop at
    the first configuration (in ``order``) below ``stop_below``."""
    out = np.full(centres.shape[0], cap)
    for i in order:
        out[i] = _spheres_min(centres[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi,
                              gstart, gend, cap, stop_below)
        if first_only and out[i] < stop_below:
            break
    return out


@njit(cache=True, fastmath=False)
def _capsules_batch(a, b, radii, order, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                    cap, stop_below, first_only):
    out = np.full(a.shape[0], cap)
    for i in order:
        out[i] = _capsules_min(a[i], b[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi,
                               gstart, gend, cap, stop_below)
        if first_only and out[i] < stop_below:
            break
    return out


@njit(cache=True, fastmath=False)
def _points_sdf(points, kinds, starts, margins, data):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        best = _BIG
        for p in range(kinds.shape[0]):
            v = _sdf(kinds[p], data, starts[p], points[i]) - margins[p]
            if v < best:
                best = v
        out[i] = best
    return out


# ---- packing the model -----------------------------------------------------------------

def _frame(origin: np.ndarray, rotation: np.ndarray) -> list[float]:
    return list(np.asarray(origin, float)) + list(np.asarray(rotation, float).ravel())


def _pack(pieces: list[Piece]):
    """Flatten pieces into (kinds, starts, margins, data, lo, hi, group start/end/lo/hi)."""
    kinds: list[int] = []
    starts: list[int] = []
    margins: list[float] = []
    data: list[float] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    groups: list[tuple[int, int]] = []

    def add(kind: int, values: list[float], box_lo: np.ndarray, box_hi: np.ndarray, m: float) -> None:
        kinds.append(kind)
        starts.append(len(data))
        margins.append(m)
        data.extend(float(v) for v in values)
        lo.append(np.asarray(box_lo, float) - m)
        hi.append(np.asarray(box_hi, float) + m)

    for piece in pieces:
        p, m = piece.params, piece.margin
        first = len(kinds)
        if piece.kind == "sphere":
            c, r = p["center"], p["radius"]
            add(K_SPHERE, list(c) + [r], c - r, c + r, m)
        elif piece.kind == "box":
            ext = np.abs(p["rotation"]) @ p["half"]
            add(K_BOX, _frame(p["center"], p["rotation"]) + list(p["half"]), p["center"] - ext,
                p["center"] + ext, m)
        elif piece.kind == "cylinder":
            axis = p["rotation"][:, 2]
            ext = p["radius"] * np.sqrt(np.maximum(1 - axis**2, 0)) + p["half_height"] * np.abs(axis)
            add(K_CYLINDER, _frame(p["center"], p["rotation"]) + [p["radius"], p["half_height"]],
                p["center"] - ext, p["center"] + ext, m)
        elif piece.kind == "ellipsoid":
            ext = np.sqrt((p["rotation"] ** 2) @ (p["radii"] ** 2))
            add(K_ELLIPSOID, _frame(p["center"], p["rotation"]) + list(p["radii"]), p["center"] - ext,
                p["center"] + ext, m)
        elif piece.kind == "cone":
            tan = math.tan(p["half_angle"])
            near, far = p["near"], p["far"]
            trap = [-near * tan, near, near * tan, near, far * tan, far, -far * tan, far]
            v = piece_solid_vertices(piece)
            add(K_CONE, _frame(p["apex"], p["rotation"]) + trap, v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "prism":
            poly = p["polygon"]
            v = piece_solid_vertices(piece)
            add(K_PRISM, _frame(p["origin"], p["rotation"]) + [p["thickness"], len(poly)] + list(poly.ravel()),
                v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "polytope":
            v, f = p["vertices"], p["faces"]
            a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
            n = np.cross(b - a, c - a)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            planes = np.column_stack([n, np.einsum("ij,ij->i", n, a)])
            add(K_POLYTOPE, [len(f), len(v)] + list(planes.ravel()) + list(v.ravel()) + list(f.ravel()),
                v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "halfspace":
            add(K_HALFSPACE, list(p["normal"]) + [p["offset"]], np.full(3, -_BIG), np.full(3, _BIG), m)
        elif piece.kind == "mesh":
            v, f = p["vertices"], p["faces"]
            tri = v[f]  # (F, 3, 3)
            tlo, thi = tri.min(axis=1), tri.max(axis=1)
            for t in range(len(f)):
                add(K_TRIANGLE, list(tri[t].ravel()), tlo[t], thi[t], m)
        else:
            raise ValueError(f"unknown piece kind {piece.kind!r}")
        if len(kinds) > first:
            groups.append((first, len(kinds)))
    lo_a = np.array(lo, dtype=np.float64).reshape(-1, 3)
    hi_a = np.array(hi, dtype=np.float64).reshape(-1, 3)
    gstart = np.array([g[0] for g in groups], dtype=np.int64)
    gend = np.array([g[1] for g in groups], dtype=np.int64)
    glo = np.array([lo_a[s:e].min(axis=0) for s, e in groups], dtype=np.float64).reshape(-1, 3)
    ghi = np.array([hi_a[s:e].max(axis=0) for s, e in groups], dtype=np.float64).reshape(-1, 3)
    return (np.array(kinds, dtype=np.int64), np.array(starts, dtype=np.int64),
            np.array(margins, dtype=np.float64), np.array(data, dtype=np.float64),
            lo_a, hi_a, glo, ghi, gstart, gend)


class FastChecker:
    """Compiled collision and distance queries of a robot against a primitive world model.

    Parameters
    ----------
    model : WorldModel or sequence of Primitive
    margin : float
        Inflate every primitive by ``margin x its rms`` (the rounded Minkowski sum).
    plane_thickness : float, metres
        Thickness of the prism of a bounded plane (behind its normal), as in FCL's scene.
    cover : {"spheres", "capsules"}
        Which conservative cover of the robot to test: ``robot.spheres`` or
        ``robot.capsules``.
    quadric_sections : int, optional
        Grid resolution of general quadric patch meshes.

    Attributes
    ----------
    name : str
        ``"model-fast"``.
    primitives, triangles, memory_bytes, build_seconds
        Size of the representation, as for :class:`~planning.scene.CollisionScene`.
    """

    def __init__(self, model: Any, margin: float = 0.0, plane_thickness: float = 0.01,
                 cover: str = "spheres", quadric_sections: int | None = None) -> None:
        if cover not in _COVERS:
            raise InputError(f"cover must be one of {', '.join(_COVERS)}, got {cover!r}")
        t0 = time.perf_counter()
        self.cover = cover
        self.margin = float(margin)
        self.pieces = model_pieces(model, margin, plane_thickness, quadric_sections)
        packed = _pack(self.pieces)
        (self._kinds, self._starts, self._margins, self._data, self._lo, self._hi,
         self._glo, self._ghi, self._gstart, self._gend) = packed
        self._geometry = (self._kinds, self._starts, self._margins, self._data, self._lo, self._hi,
                          self._glo, self._ghi, self._gstart, self._gend)
        self.name = "model-fast"
        prims = getattr(model, "primitives", model)
        self.primitives = len(prims)
        self.triangles = int(np.sum(self._kinds == K_TRIANGLE))
        self.memory_bytes = int(sum(a.nbytes for a in packed))
        self.build_seconds = time.perf_counter() - t0
        self.stats = {"pieces": len(self.pieces), "margin": self.margin, "cover": cover}
        self._masks: dict[tuple[int, str], tuple[Any, np.ndarray | None]] = {}

    def __repr__(self) -> str:
        return f"FastChecker(pieces={len(self.pieces)}, cover={self.cover!r}, margin={self.margin})"

    def size_stats(self) -> dict[str, Any]:
        d = {"name": self.name, "primitives": self.primitives, "triangles": self.triangles,
             "objects": len(self._kinds), "memory_bytes": self.memory_bytes, "build_seconds": self.build_seconds}
        d.update(self.stats)
        return d

    # ---- raw kernels -----------------------------------------------------------------
    def point_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (N,) from points (N, 3) to the (inflated) model; for tests."""
        pts = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
        if len(self._kinds) == 0:
            return np.full(len(pts), np.inf)
        return _points_sdf(pts, self._kinds, self._starts, self._margins, self._data)

    def _moving(self, robot: Any) -> np.ndarray | None:
        """Indices of the cover elements on moving links (None: all of them)."""
        key = (id(robot), self.cover)
        hit = self._masks.get(key)
        if hit is not None and hit[0] is robot:
            return hit[1]
        links = np.asarray(robot.sphere_links if self.cover == "spheres" else robot.capsule_links)
        skip = ignored_links(robot, lambda qs: self._link_hits(robot, links, qs))[links]
        index = None if not np.any(skip) else np.flatnonzero(~skip)
        self._masks[key] = (robot, index)
        return index

    def _link_hits(self, robot: Any, links: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """(B, L) bool: links whose cover elements touch the model (for ``ignored_links``)."""
        out = np.zeros((len(qs), len(robot.link_names)), dtype=bool)
        if len(self._kinds) == 0:
            return out
        if self.cover == "spheres":
            c, r = robot.spheres_batch(qs)
            c = np.ascontiguousarray(c, dtype=np.float64)
            r = np.ascontiguousarray(np.broadcast_to(r, c.shape[:2]), dtype=np.float64)
            for b in range(len(qs)):
                for k in range(c.shape[1]):
                    ck = np.ascontiguousarray(c[b, k:k + 1])
                    rk = np.ascontiguousarray(r[b, k:k + 1])
                    if _spheres_min(ck, rk, *self._geometry, 0.0, 0.0) < 0.0:
                        out[b, links[k]] = True
            return out
        a, bb, r = robot.capsules_batch(qs)
        a = np.ascontiguousarray(a, dtype=np.float64)
        bb = np.ascontiguousarray(bb, dtype=np.float64)
        r = np.ascontiguousarray(np.broadcast_to(r, a.shape[:2]), dtype=np.float64)
        for b in range(len(qs)):
            for k in range(a.shape[1]):
                ak = np.ascontiguousarray(a[b, k:k + 1])
                bk = np.ascontiguousarray(bb[b, k:k + 1])
                rk = np.ascontiguousarray(r[b, k:k + 1])
                if _capsules_min(ak, bk, rk, *self._geometry, 0.0, 0.0) < 0.0:
                    out[b, links[k]] = True
        return out

    def ignored_links(self, robot: Any) -> list[str]:
        """Names of the robot's links this checker does not test (see
        :func:`planning.scene.ignored_links`)."""
        idx = self._moving(robot)
        links = np.asarray(robot.sphere_links if self.cover == "spheres" else robot.capsule_links)
        kept = set(links.tolist() if idx is None else links[idx].tolist())
        return [n for k, n in enumerate(robot.link_names) if k not in kept]

    def _cover(self, robot: Any, q: np.ndarray) -> tuple[np.ndarray, ...]:
        idx = self._moving(robot)
        if self.cover == "spheres":
            c, r = robot.spheres(q)
            out = (c, r)
        else:
            out = robot.capsules(q)
        if idx is not None:
            out = tuple(np.asarray(x)[idx] for x in out)
        return tuple(np.ascontiguousarray(x, dtype=np.float64) for x in out)

    def _query(self, robot: Any, q: np.ndarray, cap: float, stop_below: float) -> float:
        if len(self._kinds) == 0:
            return math.inf
        cover = self._cover(robot, q)
        if self.cover == "spheres":
            return _spheres_min(cover[0], cover[1], *self._geometry, cap, stop_below)
        return _capsules_min(cover[0], cover[1], cover[2], *self._geometry, cap, stop_below)

    def _query_batch(self, robot: Any, qs: np.ndarray, cap: float, stop_below: float,
                     order: np.ndarray | None = None, first_only: bool = False) -> np.ndarray:
        if len(self._kinds) == 0:
            return np.full(len(qs), math.inf)
        if order is None:
            order = np.arange(len(qs), dtype=np.int64)
        cover = self.prepare(robot, qs)
        if self.cover == "spheres":
            return _spheres_batch(cover[0], cover[1], order, *self._geometry, cap, stop_below, first_only)
        return _capsules_batch(cover[0], cover[1], cover[2], order, *self._geometry, cap, stop_below, first_only)

    # ---- the CollisionScene interface ----------------------------------------------------
    def collide(self, robot: Any, q: Sequence[float]) -> bool:
        """Whether the robot's cover at ``q`` touches the model (no bounds/self test)."""
        return bool(self._query(robot, np.asarray(q, dtype=np.float64), 0.0, 0.0) < 0.0)

    def collide_batch(self, robot: Any, qs: np.ndarray) -> np.ndarray:
        """(B, dof) -> (B,) bool: one vectorised cover computation and one compiled call."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        return self._query_batch(robot, qs, 0.0, 0.0) < 0.0

    def prepare(self, robot: Any, qs: np.ndarray) -> tuple[np.ndarray, ...]:
        """The robot's cover at many configurations, for :meth:`collide_prepared`:
        ``(centres (B, K, 3), radii (B, K))`` or ``(a, b, radii)`` for capsules."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        idx = self._moving(robot)
        if self.cover == "spheres":
            c, r = robot.spheres_batch(qs)
            ends = [np.asarray(c)]
        else:
            a, b, r = robot.capsules_batch(qs)
            ends = [np.asarray(a), np.asarray(b)]
        r = np.broadcast_to(np.asarray(r, dtype=np.float64), ends[0].shape[:2])
        if idx is not None:
            ends = [e[:, idx] for e in ends]
            r = r[:, idx]
        return tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (*ends, r))

    def collide_prepared(self, robot: Any, prepared: tuple[np.ndarray, ...], i: int) -> bool:
        """:meth:`collide` for configuration ``i`` of :meth:`prepare`'s output: one
        compiled call (the robot's kinematics excluded)."""
        if len(self._kinds) == 0:
            return False
        if self.cover == "spheres":
            return bool(_spheres_min(prepared[0][i], prepared[1][i], *self._geometry, 0.0, 0.0) < 0.0)
        return bool(_capsules_min(prepared[0][i], prepared[1][i], prepared[2][i], *self._geometry, 0.0, 0.0) < 0.0)

    def min_distance(self, robot: Any, q: Sequence[float]) -> float:
        """Signed minimum distance (metres) between the robot's cover and the model:
        positive apart, negative overlapping (an underestimate of the depth inside an
        ellipsoid); ``inf`` for an empty model. A lower bound of the robot's true distance,
        exact for a sphere robot."""
        return float(self._query(robot, np.asarray(q, dtype=np.float64), math.inf, -math.inf))

    def min_distance_batch(self, robot: Any, qs: np.ndarray) -> np.ndarray:
        """:meth:`min_distance` for (B, dof) configurations -> (B,)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        return self._query_batch(robot, qs, math.inf, -math.inf)

    def distance(self, robot: Any, q: Sequence[float]) -> float:
        """As :meth:`CollisionScene.distance`: the minimum distance, 0.0 in contact."""
        return max(self.min_distance(robot, q), 0.0)

    def validity_checker(self, robot: Any, clearance: float = 0.0) -> Callable[[Sequence[float]], bool]:
        """A ``q -> bool`` state validity test: joint bounds, self-collision, and the model
        at least ``clearance`` metres away (touching counts as invalid)."""
        self_check = has_self_collision(robot)
        query = self._query
        c = float(clearance)

        def valid(q: Sequence[float]) -> bool:
            x = np.asarray(q, dtype=np.float64)
            if not within_bounds(robot, x):
                return False
            if self_check and robot.in_self_collision(x):
                return False
            return not query(robot, x, c, c) < c

        return valid

    def motion_valid(self, robot: Any, q1: Sequence[float], q2: Sequence[float], resolution: float,
                     clearance: float = 0.0) -> tuple[bool, int]:
        """Whether the motion ``q1 -> q2`` is valid at states no more than ``resolution``
        metres of robot motion apart: one batched cover computation and one compiled call
        over all states (bisection order, stopping at the first invalid one). ``q1`` is
        assumed valid (the planner checked it).

        Returns
        -------
        (valid, states)
            ``states``: how many states the motion has (the validity checks it stands for).
        """
        ts = motion_parameters(robot, q1, q2, resolution)
        states = interpolate_states(robot, q1, q2, ts)
        if not within_bounds(robot, states[-1]):
            return False, 1
        order = bisection_order(len(states))
        if len(self._kinds):
            c = float(clearance)
            out = self._query_batch(robot, states, c, c, order, True)
            if np.any(out < c):
                return False, len(states)
        if has_self_collision(robot):
            for i in order:
                if robot.in_self_collision(states[i]):
                    return False, len(states)
        return True, len(states)
