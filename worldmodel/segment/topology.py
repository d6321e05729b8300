"""Neighbourhoods: which points are neighbours (the sensor grid on organized scans, k
nearest neighbours and voxels of the cluster epsilon otherwise), connected components on
them, and localized sampling for the detector's minimal samples.
"""

from __future__ import annotations

import math

import numpy as np

from ..preprocess import NEIGHBOURS, Neighbourhood, grid_image
from ..scan import Scan
from ..sets import isin_sorted, unique_sorted

__all__ = ["FORWARD4", "Topology"]


# Grid neighbours for the graph: the 8-neighbourhood, each pair once.
FORWARD4 = ((0, 1), (1, -1), (1, 0), (1, 1))
_FORWARD13 = tuple((i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                   if (i, j, k) > (0, 0, 0))


class Topology:
    """Which points are neighbours: grid cells on organized scans, k nearest neighbours
    and voxels of the cluster epsilon otherwise."""

    def __init__(self, scan: Scan, cluster_eps: float, gap: int,
                 neighbourhood: Neighbourhood | None = None) -> None:
        """The neighbourhood of ``scan``: preprocessing's (``neighbourhood``, when it has the
        scan's) or else computed here: the grid image, or the k nearest neighbours."""
        self.points = scan.points
        self.organized = scan.is_organized
        self.gap = int(gap)
        self.cluster_eps = float(cluster_eps)
        if self.organized:
            h, w = scan.grid_shape
            self.h, self.w = h, w
            self.row = scan.grid_index // w
            self.col = scan.grid_index % w
            grid = None if neighbourhood is None else neighbourhood.grid
            self.index = grid if grid is not None and grid.shape == (h, w) else grid_image(scan)[2]
        else:
            knn = None if neighbourhood is None else neighbourhood.knn
            k = min(NEIGHBOURS + 1, len(scan))
            if knn is not None and knn.shape == (len(scan), k - 1):
                self.nbr = knn
            else:
                from scipy.spatial import cKDTree

                _, nbr = cKDTree(scan.points).query(scan.points, k=k, workers=-1)
                self.nbr = np.asarray(nbr, np.int64).reshape(len(scan), k)[:, 1:]

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour pairs (i, j), each once: 8-connected grid cells, or k nearest neighbours."""
        if self.organized:
            h, w = self.h, self.w
            ii, jj = [], []
            for di, dj in FORWARD4:
                a = self.index[0:h - di, max(0, -dj):w - max(0, dj)]
                b = self.index[di:h, max(0, dj):w - max(0, -dj)]
                ok = (a >= 0) & (b >= 0)
                ii.append(a[ok])
                jj.append(b[ok])
            return np.concatenate(ii), np.concatenate(jj)
        n, k = self.nbr.shape
        i = np.repeat(np.arange(n), k)
        j = self.nbr.ravel()
        keep = i < j
        return i[keep], j[keep]

    def graph_components(self, nodes: np.ndarray, ei: np.ndarray, ej: np.ndarray) -> np.ndarray:
        """Connected components (len(nodes),) of the graph on the points ``nodes`` with the
        edges (ei, ej) (point indices, from :meth:`edges`, both ends among ``nodes``).

        On grids the graph is drawn on an image of three times the resolution (a node at
        (3 r, 3 c), a kept edge as the two cells between its ends) and labelled by
        ``scipy.ndimage.label`` with 8-connectivity; only the two crossing diagonals of
        one 2 x 2 block, both kept, touch without sharing an end. Otherwise a sparse
        graph's components."""
        if len(nodes) == 0:
            return np.zeros(0, np.int64)
        if self.organized:
            from scipy import ndimage

            r, c = self.row[nodes], self.col[nodes]
            r0, c0 = r.min(), c.min()
            img = np.zeros((3 * (r.max() - r0) + 1, 3 * (c.max() - c0) + 1), bool)
            img[3 * (r - r0), 3 * (c - c0)] = True
            ra, ca = 3 * (self.row[ei] - r0), 3 * (self.col[ei] - c0)
            dr, dc = self.row[ej] - self.row[ei], self.col[ej] - self.col[ei]
            img[ra + dr, ca + dc] = True
            img[ra + 2 * dr, ca + 2 * dc] = True
            lab, _ = ndimage.label(img, structure=np.ones((3, 3), bool))
            return lab[3 * (r - r0), 3 * (c - c0)].astype(np.int64)
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = len(self.points)
        graph = coo_matrix((np.ones(len(ei), np.int8), (ei, ej)), shape=(n, n))
        _, comp = connected_components(graph, directed=False)
        return comp[nodes].astype(np.int64)

    def components(self, idx: np.ndarray) -> np.ndarray:
        """Connected-component labels (len(idx),) of the points ``idx``: 8-connected grid
        cells with gaps of up to ``gap`` cells bridged, or 26-connected voxels of edge
        ``cluster_eps``."""
        if len(idx) == 0:
            return np.zeros(0, np.int64)
        if self.organized:
            from scipy import ndimage

            r, c = self.row[idx], self.col[idx]
            g = self.gap
            r0, c0 = r.min() - g, c.min() - g
            mask = np.zeros((r.max() - r0 + g + 1, c.max() - c0 + g + 1), bool)
            mask[r - r0, c - c0] = True
            if g > 0:
                mask = ndimage.binary_dilation(mask, structure=np.ones((2 * g + 1, 2 * g + 1), bool))
            lab, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
            return lab[r - r0, c - c0].astype(np.int64)
        return _voxel_components(self.points[idx], self.cluster_eps)

    @classmethod
    def voxels(cls, points: np.ndarray, cluster_eps: float) -> Topology:
        """Connectivity by voxels only (no neighbour graph), for assigning every point of a
        down-sampled scan."""
        topo = cls.__new__(cls)
        topo.points, topo.organized, topo.gap, topo.cluster_eps = points, False, 0, float(cluster_eps)
        return topo

    def near(self, members: np.ndarray, others: np.ndarray) -> int:
        """How many of the points ``others`` (including ``members``) lie within two grid
        cells, or in the 27 voxels of edge ``cluster_eps`` around, of some member."""
        if len(members) == 0:
            return 0
        if self.organized:
            from scipy import ndimage

            r, c = self.row[members], self.col[members]
            r0, c0 = r.min() - 2, c.min() - 2
            mask = np.zeros((r.max() - r0 + 3, c.max() - c0 + 3), bool)
            mask[r - r0, c - c0] = True
            mask = ndimage.binary_dilation(mask, iterations=2)
            ro, co = self.row[others] - r0, self.col[others] - c0
            inside = (ro >= 0) & (ro < mask.shape[0]) & (co >= 0) & (co < mask.shape[1])
            return int(np.count_nonzero(mask[ro[inside], co[inside]]))
        lo = self.points[members].min(axis=0) - 2 * self.cluster_eps
        km = np.floor((self.points[members] - lo) / self.cluster_eps).astype(np.int64)
        ko = np.floor((self.points[others] - lo) / self.cluster_eps).astype(np.int64)
        dims = km.max(axis=0) + 3
        inside = np.all((ko >= 0) & (ko < dims), axis=1)
        ko = ko[inside]

        def key(k):
            return (k[:, 0] * dims[1] + k[:, 1]) * dims[2] + k[:, 2]

        # the members' distinct voxels first (a surface puts several points in each), then
        # their 27 neighbours: the same shell from a fraction of the keys
        occupied = unique_sorted(key(km))
        offsets = key(np.array(list(np.ndindex(3, 3, 3))) - 1)  # keys are linear in the voxel
        shell = unique_sorted(occupied[:, None] + offsets[None, :])
        return int(np.count_nonzero(isin_sorted(key(ko), shell)))

    def silhouette(self, members: np.ndarray, origin: np.ndarray, jump: float) -> float:
        """Organized scans: the share of the grid cells within two cells around the points
        ``members`` (inside the image, not members) that hold no point or a point whose
        range differs from the nearest member's by more than ``jump``: about 1 around an
        object standing out of the scene (a pipe's limbs), about 0 around a strip of a
        continuous surface (a crease)."""
        from scipy import ndimage

        r, c = self.row[members], self.col[members]
        r0, c0 = max(r.min() - 2, 0), max(c.min() - 2, 0)
        r1, c1 = min(r.max() + 3, self.h), min(c.max() + 3, self.w)
        mask = np.zeros((r1 - r0, c1 - c0), bool)
        mask[r - r0, c - c0] = True
        ring = ndimage.binary_dilation(mask, iterations=2) & ~mask
        if not np.any(ring):
            return 0.0
        _, (nr, nc) = ndimage.distance_transform_edt(~mask, return_indices=True)
        rr, cc = np.nonzero(ring)
        other = self.index[rr + r0, cc + c0]
        near = self.index[nr[rr, cc] + r0, nc[rr, cc] + c0]
        rng_near = np.linalg.norm(self.points[near] - origin, axis=1)
        rng_other = np.linalg.norm(self.points[np.maximum(other, 0)] - origin, axis=1)
        apart = (other < 0) | (np.abs(rng_other - rng_near) > jump)
        return float(np.mean(apart))

    def sampler(self, idx: np.ndarray, extent: float, spacing: float) -> _GridSampler | _CellSampler:
        """Localized sampling among the points ``idx`` (grid windows, or octree-like cells)."""
        if self.organized:
            return _GridSampler(self.row[idx], self.col[idx])
        return _CellSampler(self.points[idx], extent, spacing)


#: Largest voxel box labelled as a dense image (8 M cells: 8 MB of occupancy, 32 MB of labels).
_DENSE_CELLS = 1 << 23


def _voxel_components(pts: np.ndarray, cell: float) -> np.ndarray:
    """Components of points joined through 26-connected occupied voxels of edge ``cell``.

    Numbered by their first voxel in raster order. Where the voxels' box is not much
    larger than the points (up to 32 cells a point), it is labelled as a dense 3-D image
    (``scipy.ndimage.label``, 26-connected): 1.3-6x faster than the sparse graph of the
    occupied voxels, which a larger, sparser box falls back to; both number alike."""
    key3 = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64) + 1
    dims = key3.max(axis=0) + 2
    cells = int(np.prod(dims))
    if cells <= min(_DENSE_CELLS, 32 * len(pts)):
        from scipy import ndimage

        occupied = np.zeros(tuple(int(d) for d in dims), bool)
        occupied[key3[:, 0], key3[:, 1], key3[:, 2]] = True
        lab, _ = ndimage.label(occupied, structure=np.ones((3, 3, 3), bool))
        return lab[key3[:, 0], key3[:, 1], key3[:, 2]].astype(np.int64) - 1
    return _sparse_voxel_components(key3, dims)


def _sparse_voxel_components(key3: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """:func:`_voxel_components` through the sparse graph of the occupied voxels."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    key = (key3[:, 0] * dims[1] + key3[:, 1]) * dims[2] + key3[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel()
    # Keys are linear in the voxel and the box has a free cell on every side, so a
    # neighbour's key is the key plus a constant (no wrap-around), and the shifted keys
    # stay sorted: each lookup is a search with sorted queries.
    a_list, b_list = [], []
    last = len(uniq) - 1
    for dx, dy, dz in _FORWARD13:
        shifted = uniq + ((dx * dims[1] + dy) * dims[2] + dz)
        pos = np.searchsorted(uniq, shifted)
        np.minimum(pos, last, out=pos)
        hit = np.flatnonzero(uniq[pos] == shifted)
        a_list.append(hit)
        b_list.append(pos[hit])
    a = np.concatenate(a_list)
    b = np.concatenate(b_list)
    m = len(uniq)
    graph = csr_matrix((np.ones(len(a), np.int8), (a, b)), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    return comp[inv].astype(np.int64)


class _GridSampler:
    """Localized sampling on the sensor grid: further samples from square windows of
    radius 2, 4, 8, ... cells around the first (the grid's octree levels)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray) -> None:
        self.r0, self.c0 = rows.min(), cols.min()
        hh, ww = rows.max() - self.r0 + 1, cols.max() - self.c0 + 1
        self.img = np.full((hh, ww), -1, np.int64)
        self.rows = rows - self.r0
        self.cols = cols - self.c0
        self.img[self.rows, self.cols] = np.arange(len(rows))
        size = max(hh, ww)
        self.radii = np.array([2 ** (lev + 1) for lev in range(max(1, int(math.log2(max(size, 4)))))])
        self.levels = len(self.radii)

    def draw(self, seeds: np.ndarray, level: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        rad = self.radii[level]
        r = self.rows[seeds] + np.rint((rng.random(len(seeds)) * 2 - 1) * rad).astype(np.int64)
        c = self.cols[seeds] + np.rint((rng.random(len(seeds)) * 2 - 1) * rad).astype(np.int64)
        ok = (r >= 0) & (r < self.img.shape[0]) & (c >= 0) & (c < self.img.shape[1])
        out = np.full(len(seeds), -1, np.int64)
        out[ok] = self.img[r[ok], c[ok]]
        return out


class _CellSampler:
    """Localized sampling in unorganized clouds: further samples from the seed's cell of an
    octree-like grid hierarchy (cell edges extent / 2, / 4, ... down to a few spacings)."""

    def __init__(self, pts: np.ndarray, extent: float, spacing: float) -> None:
        lo = pts.min(axis=0)
        size = max(float(np.max(pts.max(axis=0) - lo)), spacing, 1e-12)
        cells = []
        edge = size / 2
        while edge >= 4 * spacing or not cells:
            cells.append(edge)
            edge /= 2
            if len(cells) >= 12:
                break
        self.levels = len(cells)
        n = len(pts)
        self.order = np.empty((self.levels, n), np.int64)
        self.start = np.empty((self.levels, n), np.int64)
        self.stop = np.empty((self.levels, n), np.int64)
        for lev, e in enumerate(cells):
            k3 = np.floor((pts - lo) / e).astype(np.int64)
            dims = k3.max(axis=0) + 1
            key = (k3[:, 0] * dims[1] + k3[:, 1]) * dims[2] + k3[:, 2]
            order = np.argsort(key, kind="stable")
            sk = key[order]
            self.order[lev] = order
            self.start[lev] = np.searchsorted(sk, key, "left")
            self.stop[lev] = np.searchsorted(sk, key, "right")

    def draw(self, seeds: np.ndarray, level: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        st = self.start[level, seeds]
        span = self.stop[level, seeds] - st
        pick = st + np.minimum((rng.random(len(seeds)) * span).astype(np.int64), span - 1)
        return self.order[level, pick]
