"""Merges: a smooth region that one general quadric explains becomes one segment of kind
None; fragments of one surface become one primitive; pieces too small to be searched
join the primitive they lie on (or group into a plane); adjacent curved pieces that one
quadric explains become one segment.
"""

from __future__ import annotations

import math

import numpy as np

from ..fit.algebraic import sampson_quadric
from ..fit.geometric import refit_shape
from ..sets import isin_sorted, unique_sorted
from .candidates import NPARAMS, Context, Found, dist_normal, is_thin, plausible
from .detection import RegionDetector
from .topology import Topology

__all__ = ["absorb_fragments", "merge_quadrics", "merge_shapes", "prefer_quadric"]


def prefer_quadric(det: RegionDetector, shapes: list[Found]) -> Found | None:
    """A smooth region that several primitives share out (or one explains poorly) but one
    general quadric explains: report it as one segment of kind None (parsimony: 9
    parameters against the primitives' sum). Two planes stay two planes (8 parameters)."""
    n = len(det.ridx)
    covered = sum(len(f.members) for f in shapes)
    params = sum(NPARAMS[f.kind] for f in shapes)
    if len(shapes) >= 2:
        # fragments of one surface are one primitive, not a reason for a quadric
        shapes = merge_shapes(shapes, det.ctx, det.rng)
        params = sum(NPARAMS[f.kind] for f in shapes)
    several = len(shapes) >= 2 and params > 9
    poor = len(shapes) == 1 and shapes[0].kind != "plane" and covered < 0.8 * n
    # A smooth region no primitive explains (an elliptic paraboloid) is one quadric if
    # nearly all of it lies on one, normals included: clutter that a quadric's extra
    # freedom happens to follow does not pass that at three times the noise.
    bare = covered < 0.5 * n
    if not (several or poor or bare) or n < 20 or (bare and n < 2 * det.ctx.tau):
        return None
    _, dist = sampson_quadric(det.p, rng=det.rng, normals=det.n if bare else None, cos_a=det.ctx.cos_a)
    inl = dist < det.eps
    if np.mean(inl) < (0.95 if bare else 0.9):
        return None
    # and every primitive's points: a floor that is most of the region does not make a
    # quadric of the floor and the foot of a wall standing on it
    for f in shapes:
        if np.mean(inl[np.searchsorted(det.ridx, f.members)]) < 0.9:
            return None
    if poor:
        # compare like with like: the primitive's points by distance alone, as the quadric's
        d, _ = dist_normal(shapes[0].kind, shapes[0].params[None], det.p, None)
        if np.count_nonzero(d[0] < det.eps) >= 0.9 * np.count_nonzero(inl):
            return None
    return Found(None, np.zeros(0), det.ridx[inl])


def _compatible(a: Found, b: Found, eps: float) -> bool:
    """Same-kind shapes close enough in parameters to be one surface."""
    pa, pb = a.params, b.params
    tol_angle = math.cos(math.radians(5.0))
    if a.kind == "plane":
        return abs(pa[:3] @ pb[:3]) > tol_angle
    if a.kind == "sphere":
        return (np.linalg.norm(pa[:3] - pb[:3]) < 4 * eps + 0.1 * pa[3]
                and abs(pa[3] - pb[3]) < 2 * eps + 0.1 * pa[3])
    if a.kind == "cylinder":
        if abs(pa[3:6] @ pb[3:6]) < tol_angle:
            return False
        v = pb[:3] - pa[:3]
        off = np.linalg.norm(v - (v @ pa[3:6]) * pa[3:6])
        return off < 4 * eps + 0.1 * pa[6] and abs(pa[6] - pb[6]) < 2 * eps + 0.1 * pa[6]
    if a.kind == "cone":
        return (abs(pa[3:6] @ pb[3:6]) > tol_angle and abs(pa[6] - pb[6]) < math.radians(5.0)
                and np.linalg.norm(pa[:3] - pb[:3]) < 10 * eps + 0.1 * np.linalg.norm(pa[:3]))
    return False


def _lies_on(piece: Found, host: Found, ctx: Context) -> bool:
    """Do most of ``piece``'s points (a sample of 500) lie on ``host``'s surface?"""
    idx = piece.members[::max(1, len(piece.members) // 500)]
    d, c = dist_normal(host.kind, host.params[None], ctx.points[idx], ctx.normals[idx])
    return bool(np.mean((d[0] < ctx.eps[idx]) & (c[0] > ctx.cos_a)) >= 0.8)


def _greedy_merge(shapes: list[Found], join) -> list[Found]:
    """Merge pairs, largest shapes first, while ``join(a, b)`` returns their merged shape
    (or None): after each merge the search starts again, the merged shape in a's place."""
    shapes = sorted(shapes, key=lambda f: -len(f.members))
    merged = True
    while merged:
        merged = False
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                new = join(shapes[i], shapes[j])
                if new is not None:
                    shapes[i] = new
                    del shapes[j]
                    merged = True
                    break
            if merged:
                break
    return shapes


class _Sight:
    """Lines of sight from the sensor: the unit direction and range of every point (which
    point does the ray through a place meet?)."""

    def __init__(self, points: np.ndarray, origin: np.ndarray) -> None:
        v = points - origin
        self.origin = origin
        self.range = np.linalg.norm(v, axis=1)
        self.dirs = v / np.maximum(self.range, 1e-12)[:, None]

    def first_hits(self, places: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray]:
        """Per place: the range of the point whose ray comes nearest to the place's (inf
        where none comes within ``pitch`` radians), and the place's own range."""
        v = places - self.origin
        r = np.linalg.norm(v, axis=1)
        u = v / np.maximum(r, 1e-12)[:, None]
        # only the points inside the cone around the places' rays can be hit: one product
        # with every direction, then the nearest among those few
        c = u.mean(axis=0)
        c /= max(float(np.linalg.norm(c)), 1e-12)
        cos_cone = math.cos(min(math.pi, math.acos(float(np.clip((u @ c).min(), -1.0, 1.0))) + pitch))
        cand = np.flatnonzero(self.dirs @ c >= cos_cone)
        out = np.full(len(places), np.inf)
        if len(cand) == 0:
            return out, r
        if len(cand) > 4000:
            from scipy.spatial import cKDTree

            dist, k = cKDTree(self.dirs[cand]).query(u, distance_upper_bound=pitch)
        else:
            d2 = ((u[:, None, :] - self.dirs[cand][None, :, :]) ** 2).sum(axis=2)
            k = np.argmin(d2, axis=1)
            dist = np.sqrt(d2[np.arange(len(u)), k])
        ok = dist <= pitch
        out[ok] = self.range[cand[k[ok]]]
        return out, r


def _cells_meet(a: np.ndarray, b: np.ndarray, cell: float) -> bool:
    """Do the point sets ``a`` and ``b`` occupy neighbouring (26-connected) cubes of edge
    ``cell``? True for points closer than ``cell``, never for points further apart than
    ``2 sqrt(3) cell``: a voxel test, without a k-d tree over tens of thousands of points."""
    lo = np.minimum(a.min(axis=0), b.min(axis=0)) - 2 * cell
    ka = np.floor((a - lo) / cell).astype(np.int64)
    kb = np.floor((b - lo) / cell).astype(np.int64)
    dims = np.maximum(ka.max(axis=0), kb.max(axis=0)) + 3

    def key(k):
        return (k[:, 0] * dims[1] + k[:, 1]) * dims[2] + k[:, 2]

    occupied = unique_sorted(key(ka))
    offsets = key(np.array(list(np.ndindex(3, 3, 3))) - 1)  # keys are linear in the voxel
    shell = unique_sorted((occupied[:, None] + offsets[None, :]).ravel())
    return bool(np.any(isin_sorted(unique_sorted(key(kb)), shell)))


def _seen_apart(a: Found, b: Found, ctx: Context, sight: list[_Sight]) -> bool:
    """Are the coplanar patches ``a`` and ``b`` apart, with the gap between them seen empty?

    Patches that come within two cluster epsilons of each other are not apart. Otherwise
    the gap is looked at along the sensor's rays at 16 places on each of the five shortest
    links between the patches: a ray that passes the place and meets the scan beyond it
    saw free space there; one that meets something in front of it (an occluder) or at it,
    or nothing (no return), says nothing against one surface. The patches are apart when at
    least half of the places are free on every link: the tops of two boxes of one height
    with the floor seen between them, not a table that an object in front cuts in two.
    """
    gap = 2.0 * ctx.topo.cluster_eps
    pa, pb = ctx.points[a.members], ctx.points[b.members]
    if _cells_meet(pa, pb, gap):
        return False
    if ctx.origin is None:
        return False  # no sensor position to look from: merged as the refit allows
    from scipy.spatial import cKDTree

    small, large = (pa, pb) if len(pa) <= len(pb) else (pb, pa)
    probe = small[::max(1, len(small) // 256)]
    large = large[::max(1, len(large) // 20000)]
    # each probe's nearest point of the larger patch (a tree on the few probes)
    d, k = cKDTree(probe).query(large)
    best = np.full(len(probe), np.inf)
    np.minimum.at(best, k, d)
    links = np.argsort(best)[:5]
    links = links[np.isfinite(best[links])]
    if len(links) == 0:
        return False
    partner = np.empty((len(links), 3))
    for n, i in enumerate(links):
        mine = np.flatnonzero(k == i)
        partner[n] = large[mine[np.argmin(d[mine])]]
    if not sight:
        sight.append(_Sight(ctx.points, np.asarray(ctx.origin, np.float64)))
    s = sight[0]
    t = np.linspace(0.1, 0.9, 16)
    places = (probe[links][:, None, :] + t[None, :, None] * (partner - probe[links])[:, None, :]).reshape(-1, 3)
    # the angular pitch of the scan where the links are: the spacing over the range
    r_mid = float(np.median(np.linalg.norm(places - s.origin, axis=1)))
    pitch = 2.0 * ctx.spacing / max(r_mid, 1e-9)
    tol = max(3.0 * float(np.median(ctx.eps[a.members[:100]])), 2.0 * ctx.spacing)
    hit, r = s.first_hits(places, pitch)
    free = (hit > r + tol) & np.isfinite(hit)
    return bool(np.all(free.reshape(len(links), len(t)).sum(axis=1) >= len(t) // 2))


def merge_shapes(found: list[Found], ctx: Context, rng: np.random.Generator) -> list[Found]:
    """Greedily merge primitives whose union one refitted primitive explains (coplanar
    patches split by an occluder, pieces of one pipe). Same-kind pairs need compatible
    parameters; a smaller piece of another kind must already lie on the larger one.
    Coplanar patches apart with free space seen between them stay apart
    (:func:`_seen_apart`: the tops of two boxes of one height)."""

    # The greedy merge restarts its pair search after every merge: the deterministic test
    # of a pair of unchanged shapes is remembered (the shapes are kept alive with their
    # answer, so an id is never reused for another shape while it is remembered).
    lies: dict[tuple[int, int], tuple[Found, Found, bool]] = {}

    def lies_on(piece: Found, host: Found) -> bool:
        hit = lies.get((id(piece), id(host)))
        if hit is None or hit[0] is not piece or hit[1] is not host:
            hit = (piece, host, _lies_on(piece, host, ctx))
            lies[(id(piece), id(host))] = hit
        return hit[2]

    sight: list[_Sight] = []  # built on the first pair of planes that needs it

    def join(a: Found, b: Found) -> Found | None:
        if a.kind is None or b.kind is None:
            return None
        if a.kind == b.kind:
            eps = float(np.median(ctx.eps[np.concatenate([a.members[:100], b.members[:100]])]))
            if not _compatible(a, b, eps):
                return None
        else:
            # a piece detected as another kind (a band of a large cylinder found
            # as a sphere) joins a primitive that already runs through it
            if not lies_on(b, a):
                if not lies_on(a, b):
                    return None
                a, b = b, a
        union = np.concatenate([a.members, b.members])
        fit = union if len(union) <= 4000 else rng.choice(union, 4000, replace=False)
        params = refit_shape(a.kind, a.params, ctx.points[fit])
        if not plausible(a.kind, params, ctx):
            return None
        d, c = dist_normal(a.kind, params[None], ctx.points[union], ctx.normals[union])
        ok = (d[0] < ctx.eps[union]) & ((c[0] > ctx.cos_a) | is_thin(a.kind, params, ctx))
        # each part must stay on the merged surface, not just the larger one
        na = np.count_nonzero(ok[:len(a.members)]) / len(a.members)
        nb = np.count_nonzero(ok[len(a.members):]) / len(b.members)
        if na < 0.9 or nb < 0.9:
            return None
        if a.kind == "plane" and b.kind == "plane" and _seen_apart(a, b, ctx, sight):
            return None
        return Found(a.kind, params, union[ok])

    return _greedy_merge(found, join)


def absorb_fragments(found: list[Found], regions: np.ndarray, first: int, ctx: Context,
               limit: int = 256) -> list[Found]:
    """Pieces of the smooth regions too small to be searched (ids from ``first`` on),
    such as a post's face or a pipe's end cut off by what stands in front of them: each
    joins a primitive found in the scan that it lies on, or, if planar, groups with
    coplanar pieces into a new plane once together they reach the minimum support. Pieces
    below an eighth of the support, or on no primitive and not planar (90 % within
    epsilon), stay out. Distances decide, with the normals of most points compatible: on
    a face a few cells wide the window smears them.

    Returns ``found`` with the pieces added to their primitives, plus the new planes."""
    m_min = max(10, ctx.tau // 8)
    sel = np.nonzero(regions >= first)[0]
    if len(sel) == 0:
        return found
    order = np.argsort(regions[sel], kind="stable")
    sel = sel[order]
    bounds = np.searchsorted(regions[sel], np.arange(first, int(regions.max()) + 2))
    hosts: dict[str, list[int]] = {}
    for i, f in enumerate(found):
        if f.kind is not None:
            hosts.setdefault(f.kind, []).append(i)
    added: dict[int, list[np.ndarray]] = {}
    groups: list[tuple[np.ndarray, list[np.ndarray]]] = []  # plane, pieces
    for r in range(min(len(bounds) - 1, limit)):
        idx = sel[bounds[r]:bounds[r + 1]]
        if len(idx) < m_min:
            break  # regions come by decreasing size
        pts, nrm, eps = ctx.points[idx], ctx.normals[idx], ctx.eps[idx]
        best, host = 0.0, None
        for kind, members in hosts.items():
            d, c = dist_normal(kind, np.stack([found[i].params for i in members]), pts, nrm)
            share = np.where(np.mean(c > ctx.cos_a, axis=1) >= 0.5, np.mean(d < eps, axis=1), 0.0)
            if share.max() > best:
                best, host = float(share.max()), members[int(np.argmax(share))]
        if best >= 0.9:
            added.setdefault(host, []).append(idx)
            continue
        plane = refit_shape("plane", np.array([0.0, 0.0, 1.0, 0.0]), pts)
        d, _ = dist_normal("plane", plane[None], pts, None)
        if np.mean(d[0] < eps) < 0.9:
            continue
        if groups:
            d, c = dist_normal("plane", np.stack([gp for gp, _ in groups]), pts, nrm)
            fits = np.nonzero((np.mean(d < eps, axis=1) >= 0.9) & (np.mean(c > ctx.cos_a, axis=1) >= 0.5))[0]
            if len(fits):
                g = int(fits[0])
                gp, members = groups[g]
                members.append(idx)
                groups[g] = (refit_shape("plane", gp, ctx.points[np.concatenate(members)]), members)
                continue
        groups.append((plane, [idx]))
    out = list(found)
    for i, pieces in added.items():
        out[i] = Found(found[i].kind, found[i].params, np.concatenate([found[i].members, *pieces]))
    for gp, members in groups:
        union = np.concatenate(members)
        if len(members) >= 2 and len(union) >= ctx.tau:
            out.append(Found("plane", gp, union))
    return out


def _grid_boxes_meet(topo: Topology, a: np.ndarray, b: np.ndarray) -> bool:
    """Could the points ``a`` and ``b`` be within two grid cells (their bounding boxes)?"""
    ra, ca, rb, cb = topo.row[a], topo.col[a], topo.row[b], topo.col[b]
    return bool(ra.min() - 2 <= rb.max() and rb.min() - 2 <= ra.max()
                and ca.min() - 2 <= cb.max() and cb.min() - 2 <= ca.max())


def _close(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Do the point sets ``a`` and ``b`` come within ``gap`` of each other?"""
    if np.any(a.min(axis=0) - gap > b.max(axis=0)) or np.any(b.min(axis=0) - gap > a.max(axis=0)):
        return False
    from scipy.spatial import cKDTree

    small, large = (a, b) if len(a) <= len(b) else (b, a)
    d, _ = cKDTree(small).query(large, distance_upper_bound=gap)
    return bool(np.isfinite(d).any())


def merge_quadrics(shapes: list[Found], ctx: Context, rng: np.random.Generator) -> list[Found]:
    """Adjacent curved segments that one general quadric explains become one segment of
    kind None (parsimony: its 9 parameters against their sum): the two nappes of an
    elliptic cone found as two circular cones, a band of a hyperboloid found as a
    cylinder beside the rest of it. Planes stay out: a quadric through a plane and its
    neighbour is the two-plane class, which two planes describe with fewer parameters."""
    # pieces of one quadric may be apart by the band where normals fail (a cone's apex),
    # or neighbours in the image only (the far side of a hyperboloid seen past its rim)
    gap = 2.0 * ctx.topo.cluster_eps

    def join(a: Found, b: Found) -> Found | None:
        if a.kind == "plane" or b.kind == "plane":
            return None
        if a.kind is not None and b.kind is not None and NPARAMS[a.kind] + NPARAMS[b.kind] <= 9:
            return None
        if (not _close(ctx.points[a.members], ctx.points[b.members], gap)
                and not (ctx.topo.organized and _grid_boxes_meet(ctx.topo, a.members, b.members)
                         and ctx.topo.near(a.members, b.members) > 0)):
            return None
        union = np.concatenate([a.members, b.members])
        _, dist = sampson_quadric(ctx.points[union], rng=rng, normals=ctx.normals[union], cos_a=ctx.cos_a)
        ok = dist < ctx.eps[union]
        na = len(a.members)
        if np.mean(ok[:na]) >= 0.9 and np.mean(ok[na:]) >= 0.9:
            return Found(None, np.zeros(0), union[ok])
        return None

    return _greedy_merge(shapes, join)
