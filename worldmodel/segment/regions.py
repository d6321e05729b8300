"""Region growing: smooth regions as connected components of the neighbour graph whose
edges join points with similar normals and no depth jump between them.
"""

from __future__ import annotations

import math

import numpy as np

from ..preprocess import Preprocessed, preprocess
from ..scan import Scan
from .topology import FORWARD4, Topology

__all__ = ["default_max_curvature", "region_grow", "relabel_by_size"]


def region_grow(scan: Scan, pre: Preprocessed | None = None, *, angle: float = math.radians(12.0),
                max_curvature: float | None = None, min_points: int = 1,
                topology: Topology | None = None) -> np.ndarray:
    """Smooth regions: connected components of the neighbour graph on normals and curvature.

    Two neighbours (grid cells, or k nearest neighbours) join when both have a normal
    (and curvature at most ``max_curvature``, if given), their normals differ by less than
    ``angle`` and no depth jump lies between them (six local spacings, the jump gate of
    preprocessing). Outliers belong to no region.

    Parameters
    ----------
    scan : Scan
    pre : Preprocessed, optional
        From :func:`worldmodel.preprocess.preprocess` (computed if not given).
    angle : float, radians
    max_curvature : float, optional
        Largest surface variation of a growing point; default none (small cylinders are
        curved at the scale of a normal's window, creases are cut by ``angle``).
    min_points : int
        Regions smaller than this are dropped (label -1).

    Returns
    -------
    (N,) int64 region id per point (0 = largest region), -1 for none
    """
    pre = preprocess(scan) if pre is None else pre
    topo = Topology(scan, 3 * pre.spacing, 1, pre.neighbourhood) if topology is None else topology
    n = len(scan)
    ok = pre.normal_valid.copy()
    if max_curvature is not None:
        ok &= pre.curvature <= float(max_curvature)
    local = pre.spacing_at(scan.points, scan.viewpoint[:3]) * np.ones(n)
    if topo.organized:
        i, j = _grid_smooth_edges(topo, scan.points, pre.normals, ok, local, math.cos(angle))
    else:
        i, j = topo.edges()
        keep = ok[i] & ok[j]
        i, j = i[keep], j[keep]
        keep = np.einsum("ij,ij->i", pre.normals[i], pre.normals[j]) >= math.cos(angle)
        i, j = i[keep], j[keep]
        diff = scan.points[i] - scan.points[j]
        keep = np.einsum("ij,ij->i", diff, diff) <= (6.0 * local[i]) ** 2
        i, j = i[keep], j[keep]
    nodes = np.nonzero(ok)[0]
    comp = np.full(n, -1, np.int64)
    comp[nodes] = topo.graph_components(nodes, i, j)
    return relabel_by_size(comp, min_points)


def _grid_smooth_edges(topo: Topology, points: np.ndarray, normals: np.ndarray, ok: np.ndarray,
                       local: np.ndarray, cos_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Region growing's edges on a grid: 8-neighbour pairs (each once) of usable points
    whose normals differ by less than the angle and that are within six local spacings,
    tested on shifted images (slices, not gathers of every edge's ends)."""
    h, w = topo.h, topo.w
    index = np.where(topo.index >= 0, topo.index, 0)
    valid = (topo.index >= 0) & ok[index]
    nimg, pimg, limg = normals[index], points[index], (6.0 * local[index]) ** 2
    ii, jj = [], []
    for di, dj in FORWARD4:
        sa = (slice(0, h - di), slice(max(0, -dj), w - max(0, dj)))
        sb = (slice(di, h), slice(max(0, dj), w - max(0, -dj)))
        keep = valid[sa] & valid[sb]
        keep &= np.einsum("hwk,hwk->hw", nimg[sa], nimg[sb]) >= cos_angle
        d = pimg[sa] - pimg[sb]
        keep &= np.einsum("hwk,hwk->hw", d, d) <= limg[sa]
        ii.append(index[sa][keep])
        jj.append(index[sb][keep])
    return np.concatenate(ii), np.concatenate(jj)


def default_max_curvature(pre: Preprocessed) -> float:
    """Five times the median surface variation: above it a normal is not reliable (a crease)."""
    c = pre.curvature[pre.normal_valid]
    return float(5.0 * np.median(c)) if len(c) else 1.0


def relabel_by_size(labels: np.ndarray, min_points: int) -> np.ndarray:
    """Ids 0, 1, ... by decreasing size; groups smaller than ``min_points`` become -1."""
    out = np.full(len(labels), -1, np.int64)
    ok = labels >= 0
    if not np.any(ok):
        return out
    lab = labels[ok]
    # labels are small non-negative ids here: counting them beats np.unique's sort
    counts = np.bincount(lab)
    uniq = np.flatnonzero(counts)
    counts = counts[uniq]
    order = np.lexsort((uniq, -counts))
    rank = np.full(int(uniq[-1]) + 1, -1, np.int64)
    rank[uniq[order]] = np.arange(len(uniq))
    rank[uniq[counts < min_points]] = -1
    out[ok] = rank[lab]
    return out
