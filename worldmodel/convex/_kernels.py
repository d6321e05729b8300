"""Compiled loops of the convex package (numba, cached on disk).

Only the loops that run over every vertex or half-edge of a large polyhedron live here:
cyclic vertex neighbours, the greedy independent set and the re-triangulation of holes.
Orientation signs are computed with Shewchuk's floating-point filter; where the filter
cannot certify a sign the kernel reports it and the caller redoes that piece exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_EPS = 2.0 ** -53
_O3BOUND = (7.0 + 56.0 * _EPS) * _EPS
_TINY = 2.0 ** -900


@njit(cache=True)
def orient3d_filtered(p, a, b, c, d):
    """(sign, certain) of det[b - a, c - a, d - a] for rows a, b, c, d of ``p``."""
    adx = p[a, 0] - p[d, 0]; bdx = p[b, 0] - p[d, 0]; cdx = p[c, 0] - p[d, 0]
    ady = p[a, 1] - p[d, 1]; bdy = p[b, 1] - p[d, 1]; cdy = p[c, 1] - p[d, 1]
    adz = p[a, 2] - p[d, 2]; bdz = p[b, 2] - p[d, 2]; cdz = p[c, 2] - p[d, 2]
    bdxcdy = bdx * cdy; cdxbdy = cdx * bdy
    cdxady = cdx * ady; adxcdy = adx * cdy
    adxbdy = adx * bdy; bdxady = bdx * ady
    det = adz * (bdxcdy - cdxbdy) + bdz * (cdxady - adxcdy) + cdz * (adxbdy - bdxady)
    perm = ((abs(bdxcdy) + abs(cdxbdy)) * abs(adz) + (abs(cdxady) + abs(adxcdy)) * abs(bdz)
            + (abs(adxbdy) + abs(bdxady)) * abs(cdz))
    bound = _O3BOUND * perm
    if perm > _TINY:
        if det > bound:
            return -1, True
        if -det > bound:
            return 1, True
    return 0, False


@njit(cache=True)
def vertex_rings(faces, twin, nv):
    """Neighbours of every vertex in counter-clockwise order seen from outside.

    Returns ``(offsets (nv+1,), ring (3F,), first (3F,))`` where ``ring[offsets[v]:offsets[v+1]]``
    are the neighbours of ``v`` and ``first`` the matching outgoing half-edges; ``offsets``
    is ``None``-like (length 0) when some vertex's fan is not a single disk.
    """
    nf = faces.shape[0]
    deg = np.zeros(nv, np.int64)
    start = -np.ones(nv, np.int64)
    for h in range(3 * nf):
        v = faces[h // 3, h % 3]
        deg[v] += 1
        if start[v] < 0:
            start[v] = h
    offsets = np.zeros(nv + 1, np.int64)
    for v in range(nv):
        offsets[v + 1] = offsets[v] + deg[v]
    ring = np.empty(3 * nf, np.int64)
    hedge = np.empty(3 * nf, np.int64)
    for v in range(nv):
        h = start[v]
        k = offsets[v]
        if h < 0:
            continue
        while True:
            f = h // 3
            ring[k] = faces[f, (h % 3 + 1) % 3]
            hedge[k] = h
            k += 1
            prev = 3 * f + (h % 3 + 2) % 3
            h = twin[prev]
            if h < 0 or h == start[v] or k > offsets[v + 1]:
                break
        if h != start[v] or k != offsets[v + 1]:
            return np.zeros(0, np.int64), ring, hedge
    return offsets, ring, hedge


@njit(cache=True)
def greedy_independent_set(offsets, ring, max_degree):
    """The handout's greedy pass: take each unmarked vertex of degree <= ``max_degree`` in
    index order and mark its neighbours. Returns a boolean mask of the chosen vertices."""
    nv = offsets.shape[0] - 1
    marked = np.zeros(nv, np.bool_)
    chosen = np.zeros(nv, np.bool_)
    for v in range(nv):
        if marked[v] or offsets[v + 1] - offsets[v] > max_degree:
            continue
        chosen[v] = True
        marked[v] = True
        for k in range(offsets[v], offsets[v + 1]):
            marked[ring[k]] = True
    return chosen


@njit(cache=True)
def triangulate_holes(coords, offsets, ring, removed):
    """Re-triangulate the hole of each removed vertex by the near side of the convex hull
    of its link ring (dynamic programme over the ring polygon).

    A triangle ``(r_i, r_k, r_j)``, ``i < k < j`` in ring order, is allowed when every other
    ring vertex lies on or below its plane and the removed vertex on or above it, so each
    allowed triangle lies on the hull of the ring on the side that faces the removed vertex.

    Returns ``(tris (T, 3), counts (len(removed),), status (len(removed),))`` with status 0 done,
    1 a sign was uncertain in floating point, 2 no triangulation found (redo both exactly).
    """
    n = removed.shape[0]
    maxt = 0
    for t in range(n):
        v = removed[t]
        maxt += offsets[v + 1] - offsets[v] - 2
    tris = np.empty((maxt, 3), np.int64)
    counts = np.zeros(n, np.int64)
    status = np.zeros(n, np.int64)
    allowed = np.zeros((16, 16, 16), np.bool_)
    ok = np.zeros((16, 16), np.bool_)
    split = np.zeros((16, 16), np.int64)
    stack = np.zeros((32, 2), np.int64)
    pos = 0
    for t in range(n):
        v = removed[t]
        o = offsets[v]
        d = offsets[v + 1] - o
        bad = False
        for i in range(d):
            for k in range(i + 1, d):
                for j in range(k + 1, d):
                    a = ring[o + i]; b = ring[o + k]; c = ring[o + j]
                    good = True
                    s, sure = orient3d_filtered(coords, a, b, c, v)
                    if not sure:
                        bad = True
                    if s < 0:
                        good = False
                    for m in range(d):
                        if not good:
                            break
                        if m == i or m == k or m == j:
                            continue
                        s, sure = orient3d_filtered(coords, a, b, c, ring[o + m])
                        if not sure:
                            bad = True
                        if s > 0:
                            good = False
                    if good:
                        # non-degenerate: some ring vertex or v strictly off the plane
                        s, sure = orient3d_filtered(coords, a, b, c, v)
                        if s == 0:
                            good = False
                            for m in range(d):
                                if m != i and m != k and m != j:
                                    s2, sure2 = orient3d_filtered(coords, a, b, c, ring[o + m])
                                    if not sure2:
                                        bad = True
                                    if s2 != 0:
                                        good = True
                    allowed[i, k, j] = good
        if bad:
            status[t] = 1
            continue
        for i in range(d - 1):
            ok[i, i + 1] = True
        for span in range(2, d):
            for i in range(0, d - span):
                j = i + span
                ok[i, j] = False
                for k in range(i + 1, j):
                    if allowed[i, k, j] and ok[i, k] and ok[k, j]:
                        ok[i, j] = True
                        split[i, j] = k
                        break
        if not ok[0, d - 1]:
            status[t] = 2
            continue
        top = 0
        stack[0, 0] = 0
        stack[0, 1] = d - 1
        top = 1
        cnt = 0
        while top > 0:
            top -= 1
            i = stack[top, 0]
            j = stack[top, 1]
            if j - i < 2:
                continue
            k = split[i, j]
            tris[pos + cnt, 0] = ring[o + i]
            tris[pos + cnt, 1] = ring[o + k]
            tris[pos + cnt, 2] = ring[o + j]
            cnt += 1
            stack[top, 0] = i
            stack[top, 1] = k
            top += 1
            stack[top, 0] = k
            stack[top, 1] = j
            top += 1
        counts[t] = cnt
        pos += cnt
    return tris[:pos], counts, status


@njit(cache=True)
def half_edge_twins(faces, nv):
    """Twin of every half-edge, O(F): half-edges are bucketed by their smaller end vertex
    (a counting sort), and within a bucket matched on the other end with a stamped slot
    table, so memory access stays local even for 10^6-vertex meshes.

    Returns ``(twin (3F,), ok)``; ``ok`` is False when a directed edge occurs twice.
    """
    nh = 3 * faces.shape[0]
    low = np.empty(nh, np.int64)
    high = np.empty(nh, np.int64)
    start = np.zeros(nv + 1, np.int64)
    for h in range(nh):
        u = faces[h // 3, h % 3]
        v = faces[h // 3, (h % 3 + 1) % 3]
        low[h] = min(u, v)
        high[h] = max(u, v)
        start[low[h] + 1] += 1
    for k in range(nv):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    bucket = np.empty(nh, np.int64)
    for h in range(nh):
        bucket[fill[low[h]]] = h
        fill[low[h]] += 1
    twin = -np.ones(nh, np.int64)
    slot = np.empty(nv, np.int64)
    stamp = -np.ones(nv, np.int64)
    for k in range(nv):
        for t in range(start[k], start[k + 1]):
            h = bucket[t]
            o = high[h]
            if stamp[o] != k:
                stamp[o] = k
                slot[o] = h
                continue
            g = slot[o]
            if g < 0 or faces[g // 3, g % 3] == faces[h // 3, h % 3]:
                return twin, False  # a third half-edge, or the same direction twice
            twin[h] = g
            twin[g] = h
            slot[o] = -1
    return twin, True


@njit(cache=True)
def unique_pairs_csr(keys, values, nkeys, nvalues):
    """Group ``values`` by ``keys`` without duplicates (counting sort and a stamp per value).

    Returns ``(offsets (nkeys+1,), grouped values)``.
    """
    n = keys.shape[0]
    start = np.zeros(nkeys + 1, np.int64)
    for i in range(n):
        start[keys[i] + 1] += 1
    for k in range(nkeys):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[keys[i]]] = values[i]
        fill[keys[i]] += 1
    stamp = -np.ones(nvalues, np.int64)
    offsets = np.zeros(nkeys + 1, np.int64)
    out = np.empty(n, np.int64)
    m = 0
    for k in range(nkeys):
        for t in range(start[k], start[k + 1]):
            w = order[t]
            if stamp[w] != k:
                stamp[w] = k
                out[m] = w
                m += 1
        offsets[k + 1] = m
    return offsets, out[:m]
