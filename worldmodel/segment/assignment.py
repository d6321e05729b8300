"""Assignment: every point not detected joins the nearest primitive whose surface it lies
on and whose points it is connected to, or stays unmodeled (-1).
"""

from __future__ import annotations

import numpy as np

from ..scan import Scan
from .candidates import Context, Found, dist_normal
from .topology import Topology

__all__ = ["assign", "assign_full", "one_depth_level"]


def assign(shapes: list[Found], ctx: Context, reliable: np.ndarray, topo: Topology) -> np.ndarray:
    """Label every point with a primitive it lies on, or -1.

    Detected points keep their primitive. Any other point joins the nearest primitive
    whose surface it lies on: within epsilon, with a compatible normal where its normal is
    reliable (not on a crease or an edge), and connected to the primitive's detected
    points. Quadric segments (kind None) keep just their members."""
    n = len(ctx.points)
    labels = np.full(n, -1, np.int64)
    for s, f in enumerate(shapes):
        labels[f.members] = s
    free = np.nonzero(labels < 0)[0]
    best_d = np.full(len(free), np.inf)
    best_s = np.full(len(free), -1, np.int64)
    step = 1_000_000
    for s, f in enumerate(shapes):
        if f.kind is None:
            continue
        for a in range(0, len(free), step):
            idx = free[a:a + step]
            d, c = dist_normal(f.kind, f.params[None], ctx.points[idx], ctx.normals[idx])
            d, c = d[0], c[0]
            ok = (d < ctx.eps[idx]) & ((c > ctx.cos_a) | ~reliable[idx]) & (d < best_d[a:a + step])
            best_d[a:a + step][ok] = d[ok]
            best_s[a:a + step][ok] = s
    for s, f in enumerate(shapes):
        cand = free[best_s == s]
        if f.kind is None or len(cand) == 0:
            continue
        idx = np.concatenate([f.members, cand])
        comp = topo.components(idx)
        seeded = np.zeros(comp.max() + 1, bool)
        seeded[comp[:len(f.members)]] = True
        joined = cand[seeded[comp[len(f.members):]]]
        labels[joined] = s
    return labels


def one_depth_level(members: np.ndarray, points: np.ndarray, quant) -> bool:
    """Whether a shape's points lie on a single level of a quantized depth (their central
    90 % span less than half a level step): a depth layer, the quantization's artefact
    (a far floor seen as a staircase of flat steps facing the sensor), never a surface."""
    if len(members) < 3:
        return False
    pts = points[members]
    d = quant.depth(pts)
    lo, hi = np.percentile(d, [5, 95])
    return bool(hi - lo < 0.5 * float(np.median(quant.step_at(pts))))


def assign_full(scan: Scan, kept: np.ndarray, shapes: list[Found], ctx: Context) -> np.ndarray:
    """Labels for every point of a down-sampled scan: primitives by distance (no normals)
    and voxel connectivity to their detected points; quadric segments keep their points."""
    eps = np.full(len(scan), float(np.median(ctx.eps)))
    full = Context(points=scan.points, normals=np.zeros((len(scan), 3)), eps=eps, cos_a=ctx.cos_a,
                    tau=ctx.tau, r_min=ctx.r_min, r_max=ctx.r_max, p_miss=ctx.p_miss, kinds=ctx.kinds,
                    topo=ctx.topo, spacing=ctx.spacing, extent=ctx.extent)
    mapped = [Found(f.kind, f.params, kept[f.members]) for f in shapes]
    topo = Topology.voxels(scan.points, ctx.topo.cluster_eps)
    return assign(mapped, full, np.zeros(len(scan), bool), topo)
