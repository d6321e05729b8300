"""Compiled query descents of the Dobkin-Kirkpatrick hierarchy (numba, cached on disk).

Level data are packed in flat arrays so a query is one compiled call:

- ``ids[ids_off[i] + v]``: index in P0 of local vertex ``v`` of level ``i``;
- ``up[ids_off[i] + v]``: local index in level ``i - 1`` of the same vertex;
- ``rn_off[ids_off[i] + i + v]`` .. ``+ 1``: range in ``rn_idx`` of the vertices of level
  ``i - 1`` that were removed and were neighbours of ``v`` (read off the hierarchy
  pointers of the half-edges leaving ``v``);
- ``ring_off`` / ``ring_idx`` and ``cap_off`` / ``cap_idx``, keyed like ``rn_off`` but on
  level ``i``'s local vertices: for a vertex removed from level ``i``, its neighbours in
  counter-clockwise order and the triangles (level ``i`` locals) that filled its hole.

Both descents rest on one lemma: if ``H`` is a plane that supports ``P_{i+1}`` at a point
``x``, at most one vertex of ``P_i`` lies strictly beyond ``H`` (two would be removed,
independent vertices, yet the vertex graph of ``P_i`` beyond a plane is connected), and it
is a removed neighbour of every vertex of the face, edge or vertex of ``P_{i+1}`` holding
``x`` (the faces of ``P_{i+1}`` at ``x`` it sees belong to its hole).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def extreme_descent(coords, ids, ids_off, up, rn_off, rn_idx, top, c, c0, e, e0):
    """Vertex of P0 maximising ``(c . p + c0) / (e . p + e0)`` (denominator positive on P0).

    A linear objective is ``e = 0, e0 = 1``; the rotating plane of :meth:`first_contact`
    is linear-fractional, and its super-level sets are half-spaces too, so the same lemma
    applies. Returns ``(index in P0, vertices visited)``.
    """
    best = 0
    bestval = -np.inf
    visited = 0
    for v in range(ids_off[top + 1] - ids_off[top]):
        p = ids[ids_off[top] + v]
        val = (c[0] * coords[p, 0] + c[1] * coords[p, 1] + c[2] * coords[p, 2] + c0) / (
            e[0] * coords[p, 0] + e[1] * coords[p, 1] + e[2] * coords[p, 2] + e0)
        visited += 1
        if val > bestval:
            bestval = val
            best = v
    for lev in range(top, 0, -1):
        g = ids_off[lev] + best
        cand = up[g]
        o = rn_off[g + lev]
        end = rn_off[g + lev + 1]
        for t in range(o, end):
            w = rn_idx[t]
            p = ids[ids_off[lev - 1] + w]
            val = (c[0] * coords[p, 0] + c[1] * coords[p, 1] + c[2] * coords[p, 2] + c0) / (
                e[0] * coords[p, 0] + e[1] * coords[p, 1] + e[2] * coords[p, 2] + e0)
            visited += 1
            if val > bestval:
                bestval = val
                cand = w
        best = cand
    return ids[ids_off[0] + best], visited


@njit(cache=True)
def _dot(u0, u1, u2, v0, v1, v2):
    return u0 * v0 + u1 * v1 + u2 * v2


@njit(cache=True)
def _closest_on_triangle(q, a, b, c, out):
    """Closest point of triangle abc to q (Ericson, Real-Time Collision Detection 5.1.5).
    Writes it to ``out``; returns the feature: 0 a, 1 b, 2 c, 3 ab, 4 bc, 5 ca, 6 face."""
    ab0 = b[0] - a[0]; ab1 = b[1] - a[1]; ab2 = b[2] - a[2]
    ac0 = c[0] - a[0]; ac1 = c[1] - a[1]; ac2 = c[2] - a[2]
    d1 = _dot(ab0, ab1, ab2, q[0] - a[0], q[1] - a[1], q[2] - a[2])
    d2 = _dot(ac0, ac1, ac2, q[0] - a[0], q[1] - a[1], q[2] - a[2])
    if d1 <= 0.0 and d2 <= 0.0:
        out[0] = a[0]; out[1] = a[1]; out[2] = a[2]
        return 0
    d3 = _dot(ab0, ab1, ab2, q[0] - b[0], q[1] - b[1], q[2] - b[2])
    d4 = _dot(ac0, ac1, ac2, q[0] - b[0], q[1] - b[1], q[2] - b[2])
    if d3 >= 0.0 and d4 <= d3:
        out[0] = b[0]; out[1] = b[1]; out[2] = b[2]
        return 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        out[0] = a[0] + t * ab0; out[1] = a[1] + t * ab1; out[2] = a[2] + t * ab2
        return 3
    d5 = _dot(ab0, ab1, ab2, q[0] - c[0], q[1] - c[1], q[2] - c[2])
    d6 = _dot(ac0, ac1, ac2, q[0] - c[0], q[1] - c[1], q[2] - c[2])
    if d6 >= 0.0 and d5 <= d6:
        out[0] = c[0]; out[1] = c[1]; out[2] = c[2]
        return 2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        out[0] = a[0] + t * ac0; out[1] = a[1] + t * ac1; out[2] = a[2] + t * ac2
        return 5
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out[0] = b[0] + t * (c[0] - b[0]); out[1] = b[1] + t * (c[1] - b[1])
        out[2] = b[2] + t * (c[2] - b[2])
        return 4
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    out[0] = a[0] + ab0 * v + ac0 * w
    out[1] = a[1] + ab1 * v + ac1 * w
    out[2] = a[2] + ab2 * v + ac2 * w
    return 6


@njit(cache=True)
def _dist2(q, x):
    return (q[0] - x[0]) ** 2 + (q[1] - x[1]) ** 2 + (q[2] - x[2]) ** 2


@njit(cache=True)
def _feature(code, i0, i1, i2, s):
    """Vertex ids of the feature ``code`` of triangle (i0, i1, i2) into ``s``; returns count."""
    if code == 0:
        s[0] = i0
        return 1
    if code == 1:
        s[0] = i1
        return 1
    if code == 2:
        s[0] = i2
        return 1
    if code == 3:
        s[0] = i0
        s[1] = i1
        return 2
    if code == 4:
        s[0] = i1
        s[1] = i2
        return 2
    if code == 5:
        s[0] = i2
        s[1] = i0
        return 2
    s[0] = i0
    s[1] = i1
    s[2] = i2
    return 3


@njit(cache=True)
def _above(q, a, b, c):
    n0 = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1])
    n1 = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2])
    n2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return n0 * (q[0] - a[0]) + n1 * (q[1] - a[1]) + n2 * (q[2] - a[2]) > 0.0


@njit(cache=True)
def distance_descent(q, coords, ids, ids_off, up, rn_off, rn_idx, ring_off, ring_idx,
                     cap_off, cap_idx, top_faces, top, tol):
    """Closest point of P0 to ``q`` by the handout's growing sphere, level by level.

    At each level the sphere about ``q`` touches ``P_{i+1}`` at its closest point ``x``; the
    plane through ``x`` normal to ``q - x`` supports ``P_{i+1}``. Only the removed vertex
    beyond it (a removed neighbour of the contact feature) can bring ``P_i`` closer, and only
    within its own pyramid (the union of the tetrahedra joining it to the triangles of its
    re-triangulated hole — the handout's "tetrahedron determined by f and v"): if ``q`` is
    inside that pyramid it is inside ``P_i``; otherwise the closest point moves to one of the pyramid's
    side faces (faces of ``P_i``) or stays. The descent stops early when ``q`` is inside a
    level or within ``tol`` of it (it is then inside, or within ``tol`` of, P0).

    Returns ``(inside, distance, closest point (3,), vertices visited)``; an inside point
    has distance 0 and is its own closest point.
    """
    x = np.empty(3)
    tmp = np.empty(3)
    s = np.zeros(3, np.int64)
    snew = np.zeros(3, np.int64)
    sc = np.zeros(3, np.int64)
    visited = ids_off[top + 1] - ids_off[top]
    base = ids_off[top]
    inside = True
    for f in range(top_faces.shape[0]):
        a = coords[ids[base + top_faces[f, 0]]]
        b = coords[ids[base + top_faces[f, 1]]]
        c = coords[ids[base + top_faces[f, 2]]]
        if _above(q, a, b, c):
            inside = False
            break
    if inside:
        return True, 0.0, q.copy(), visited
    best = np.inf
    m = 0
    for f in range(top_faces.shape[0]):
        i0 = top_faces[f, 0]; i1 = top_faces[f, 1]; i2 = top_faces[f, 2]
        code = _closest_on_triangle(q, coords[ids[base + i0]], coords[ids[base + i1]],
                                    coords[ids[base + i2]], tmp)
        d2 = _dist2(q, tmp)
        if d2 < best:
            best = d2
            x[:] = tmp
            m = _feature(code, i0, i1, i2, s)
    if math.sqrt(best) <= tol:
        return True, math.sqrt(best), x, visited
    for lev in range(top, 0, -1):
        u0 = q[0] - x[0]; u1 = q[1] - x[1]; u2 = q[2] - x[2]
        un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        h = u0 * x[0] + u1 * x[1] + u2 * x[2]
        # the contact feature in level lev-1 numbering; search the shortest candidate list
        pick = 0
        shortest = 1 << 62
        for j in range(m):
            g = ids_off[lev] + s[j]
            length = rn_off[g + lev + 1] - rn_off[g + lev]
            if length < shortest:
                shortest = length
                pick = j
            snew[j] = up[g]
        g = ids_off[lev] + s[pick]
        base = ids_off[lev - 1]
        kbase = ids_off[lev - 1] + lev - 1
        cone = np.inf
        mc = 0
        x_c0 = 0.0; x_c1 = 0.0; x_c2 = 0.0
        for t in range(rn_off[g + lev], rn_off[g + lev + 1]):
            w = rn_idx[t]
            pw = coords[ids[base + w]]
            visited += 1
            if u0 * pw[0] + u1 * pw[1] + u2 * pw[2] <= h - tol * un:
                continue
            r0 = ring_off[kbase + w]
            d = ring_off[kbase + w + 1] - r0
            visited += d
            inpyr = True
            for j in range(d):
                ra = coords[ids[base + ring_idx[r0 + j]]]
                rb = coords[ids[base + ring_idx[r0 + (j + 1) % d]]]
                if _above(q, pw, ra, rb):
                    inpyr = False
                    break
            if inpyr:
                # the pyramid is the union of the tetrahedra joining w to its cap triangles
                inpyr = False
                for k in range(cap_off[kbase + w], cap_off[kbase + w + 1]):
                    ca = coords[ids[base + cap_idx[k, 0]]]
                    cb = coords[ids[base + cap_idx[k, 1]]]
                    cc = coords[ids[base + cap_idx[k, 2]]]
                    if not (_above(q, ca, cc, cb) or _above(q, ca, cb, pw)
                            or _above(q, cb, cc, pw) or _above(q, cc, ca, pw)):
                        inpyr = True
                        break
            if inpyr:
                return True, 0.0, q.copy(), visited
            for j in range(d):
                ia = ring_idx[r0 + j]
                ib = ring_idx[r0 + (j + 1) % d]
                code = _closest_on_triangle(q, pw, coords[ids[base + ia]], coords[ids[base + ib]], tmp)
                d2 = _dist2(q, tmp)
                if d2 < cone:
                    cone = d2
                    sc[:] = 0
                    mc = _feature(code, w, ia, ib, sc)
                    x_c0 = tmp[0]; x_c1 = tmp[1]; x_c2 = tmp[2]
        # the closest point is unique, so a cone point as close as x is x itself: take it,
        # its feature is then one of this level's mesh
        if mc > 0 and cone <= best * (1.0 + 1e-12):
            best = min(best, cone)
            x[0] = x_c0; x[1] = x_c1; x[2] = x_c2
            m = mc
            s[:] = sc
        else:
            s[:] = snew
        if math.sqrt(best) <= tol:
            return True, math.sqrt(best), x, visited
    return False, math.sqrt(best), x, visited
