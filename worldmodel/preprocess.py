"""Preprocessing of a scan before segmentation: outliers, normals, curvature, scale.

Non-finite points are already gone (the loaders drop them). This module estimates what
the segmentation needs from the scan itself, so no threshold is tuned to one file:

- the median point spacing and the extent of the scan,
- statistical and radius outlier flags,
- optional voxel down-sampling,
- unit normals by PCA over a neighbourhood (the sensor grid on organized scans, the k
  nearest neighbours from scipy's cKDTree otherwise), oriented toward the viewpoint,
- the surface variation ``lambda0 / (lambda0 + lambda1 + lambda2)`` ("curvature"),
- a noise model: the standard deviation along the normal in flat places, on organized
  scans turned into range noise (divided by the cosine of incidence) and fitted as a
  power of the range (constant for a laser, about quadratic for stereo).

On organized scans the neighbourhood of a pixel is a square window of the grid whose sums
come from integral images; windows that straddle a depth jump fall back to a smaller window
gated in 3-D, so a discontinuity does not mix two surfaces. That is much cheaper than a k-d
tree and needs no search; everything is vectorised numpy (no loops to compile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .scan import Scan

__all__ = [
    "Preprocessed", "Neighbourhood", "preprocess", "point_spacing", "scan_extent", "statistical_outliers",
    "radius_outliers", "voxel_downsample", "estimate_normals", "grid_image", "smallest_eigenvectors",
    "Duplicates", "find_duplicates", "Quantization", "detect_quantization", "scan_line_gap",
]


# ---- vectorised kernels -----------------------------------------------------------------

def smallest_eigenvectors(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest eigenpair of many symmetric 3x3 matrices, in closed form.

    The eigenvalues come from the trigonometric solution of the characteristic cubic;
    the eigenvector of the smallest is the longest cross product of two rows of
    ``C - l0 I`` (``numpy.linalg.eigh`` on (N, 3, 3) is several times slower).

    Parameters
    ----------
    cov : (N, 6) float64
        ``xx, xy, xz, yy, yz, zz`` entries.

    Returns
    -------
    vectors : (N, 3) float64, unit
    l0 : (N,) float64, smallest eigenvalue (>= 0)
    trace : (N,) float64
    """
    cxx, cxy, cxz, cyy, cyz, czz = (cov[:, i] for i in range(6))
    tr = cxx + cyy + czz
    q = tr / 3.0
    a11, a22, a33 = cxx - q, cyy - q, czz - q
    p2 = a11 * a11 + a22 * a22 + a33 * a33 + 2.0 * (cxy * cxy + cxz * cxz + cyz * cyz)
    p = np.sqrt(p2 / 6.0)
    ps = np.where(p > 0, p, 1.0)
    b11, b22, b33, b12, b13, b23 = a11 / ps, a22 / ps, a33 / ps, cxy / ps, cxz / ps, cyz / ps
    detb = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13)
    phi = np.arccos(np.clip(detb / 2.0, -1.0, 1.0)) / 3.0
    l0 = np.maximum(q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0), 0.0)
    # Rows of C - l0 I and their three cross products, component by component.
    d0, d1, d2 = cxx - l0, cyy - l0, czz - l0
    ax, ay, az = cxy * cyz - cxz * d1, cxz * cxy - d0 * cyz, d0 * d1 - cxy * cxy       # r0 x r1
    bx, by, bz = cxy * d2 - cxz * cyz, cxz * cxz - d0 * d2, d0 * cyz - cxy * cxz       # r0 x r2
    cx, cy, cz = d1 * d2 - cyz * cyz, cyz * cxz - cxy * d2, cxy * cyz - d1 * cxz       # r1 x r2
    na = ax * ax + ay * ay + az * az
    nb = bx * bx + by * by + bz * bz
    nc = cx * cx + cy * cy + cz * cz
    use_a = (na >= nb) & (na >= nc)
    use_b = ~use_a & (nb >= nc)
    vx = np.where(use_a, ax, np.where(use_b, bx, cx))
    vy = np.where(use_a, ay, np.where(use_b, by, cy))
    vz = np.where(use_a, az, np.where(use_b, bz, cz))
    nv = np.sqrt(np.where(use_a, na, np.where(use_b, nb, nc)))
    bad = ~(nv > 0)
    nv[bad] = 1.0
    v = np.stack([vx / nv, vy / nv, vz / nv], axis=1)
    v[bad] = (0.0, 0.0, 1.0)
    return v, l0, tr


def _integral(a: np.ndarray, pad: int) -> np.ndarray:
    """Integral image of ``a`` (C, H, W) zero-padded by ``pad`` cells on every side:
    (C, H + 2 pad + 1, W + 2 pad + 1). Channel first, so the cumulative sums run over
    contiguous rows."""
    c, h, w = a.shape
    out = np.zeros((c, h + 2 * pad + 1, w + 2 * pad + 1))
    out[:, pad + 1:pad + 1 + h, pad + 1:pad + 1 + w] = a
    np.cumsum(out, axis=1, out=out)
    np.cumsum(out, axis=2, out=out)
    return out


def _window_sum(integral: np.ndarray, pad: int, half: int, rows: np.ndarray | None = None,
                cols: np.ndarray | None = None) -> np.ndarray:
    """Sums over the (2 half + 1)^2 window (half <= pad) of every pixel, (C, H, W), or of
    the pixels ``rows, cols`` only, (C, M), from an integral image of :func:`_integral`."""
    if rows is None:
        _, hp, wp = integral.shape
        h, w = hp - 1 - 2 * pad, wp - 1 - 2 * pad
        lo, k = pad - half, 2 * half + 1
        top, left = slice(lo, lo + h), slice(lo, lo + w)
        bottom, right = slice(lo + k, lo + k + h), slice(lo + k, lo + k + w)
        return (integral[:, bottom, right] - integral[:, top, right]
                - integral[:, bottom, left] + integral[:, top, left])
    r0, r1 = rows + pad - half, rows + pad + half + 1
    c0, c1 = cols + pad - half, cols + pad + half + 1
    return integral[:, r1, c1] - integral[:, r0, c1] - integral[:, r1, c0] + integral[:, r0, c0]


def _moments(d: np.ndarray, axis: int = -1) -> np.ndarray:
    """Offsets with x, y, z along ``axis`` -> the 9 moments x, y, z, xx, xy, xz, yy, yz, zz
    along the same axis."""
    x, y, z = np.moveaxis(d, axis, 0)
    return np.stack([x, y, z, x * x, x * y, x * z, y * y, y * z, z * z], axis=axis)


def _cov_from_sums(s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Window sums (M, 9) of offsets and counts (M,) -> covariance entries (M, 6)."""
    n = np.maximum(n, 1)[:, None]
    m = s[:, :3] / n
    second = s[:, 3:] / n
    mx, my, mz = m[:, 0], m[:, 1], m[:, 2]
    return second - np.stack([mx * mx, mx * my, mx * mz, my * my, my * mz, mz * mz], axis=1)


# Four forward offsets; the other four neighbours are their mirror images.
_FORWARD4 = [(0, 1), (1, -1), (1, 0), (1, 1)]


def _grid_neighbour_distances(img: np.ndarray) -> np.ndarray:
    """(8, H, W) distances to the 8 grid neighbours (inf where either cell is empty).

    ``img`` is (H, W, 3) with NaN in empty cells."""
    h, w = img.shape[:2]
    out = np.full((8, h, w), np.inf)
    for t, (di, dj) in enumerate(_FORWARD4):
        a = img[0:h - di, max(0, -dj):w - max(0, dj)]
        b = img[di:h, max(0, dj):w - max(0, -dj)]
        diff = b - a
        d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        d[~np.isfinite(d)] = np.inf
        out[t, 0:h - di, max(0, -dj):w - max(0, dj)] = d
        out[7 - t, di:h, max(0, dj):w - max(0, -dj)] = d
    return out


def _smallest_along_first(a: np.ndarray, k: int) -> np.ndarray:
    """``np.sort(a, axis=0)[:k]`` for ``a`` (M, H, W) without NaN: for k <= 2 by running
    minima over the M slices (the same values, 7x faster than the sort for the 8 grid
    neighbours), otherwise by the sort (along a strided axis: twice partition's speed)."""
    if k > 2 or len(a) < k:
        return np.sort(a, axis=0)[:k]
    m1 = a[0].copy()
    if k == 1:
        for x in a[1:]:
            np.minimum(m1, x, out=m1)
        return m1[None]
    m2 = np.full_like(m1, np.inf)
    for x in a[1:]:  # m2: the smallest value not taken by m1 so far (ties kept)
        np.minimum(m2, np.maximum(m1, x), out=m2)
        np.minimum(m1, x, out=m1)
    return np.stack([m1, m2])


def _neighbour_median(a: np.ndarray) -> np.ndarray:
    """(H, W) lower median of the finite values among the 8 grid neighbours (NaN if none)."""
    h, w = a.shape
    pad = np.full((h + 2, w + 2), np.nan)
    pad[1:-1, 1:-1] = a
    nb = np.stack([pad[1 + di:1 + di + h, 1 + dj:1 + dj + w] for di in (-1, 0, 1) for dj in (-1, 0, 1)
                   if di or dj])
    cnt = np.sum(np.isfinite(nb), axis=0)
    nb.sort(axis=0)  # NaN last
    med = np.take_along_axis(nb, np.maximum((cnt - 1) // 2, 0)[None], axis=0)[0]
    med[cnt == 0] = np.nan
    return med


def _mask_neighbours(dist: np.ndarray, drop: np.ndarray) -> np.ndarray:
    """Set to inf the grid-neighbour distances (8, H, W) that involve a ``drop`` cell."""
    h, w = drop.shape
    out = dist.copy()
    out[:, drop] = np.inf
    for t, (di, dj) in enumerate(_FORWARD4):
        # out[t, i, j] pairs (i, j) with (i + di, j + dj); out[7 - t] the mirror.
        out[t, 0:h - di, max(0, -dj):w - max(0, dj)][drop[di:h, max(0, dj):w - max(0, -dj)]] = np.inf
        out[7 - t, di:h, max(0, dj):w - max(0, -dj)][drop[0:h - di, max(0, -dj):w - max(0, dj)]] = np.inf
    return out


def _grid_normals(img: np.ndarray, good: np.ndarray, jump: np.ndarray, half: int, gate: np.ndarray,
                  origin: np.ndarray, min_count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA normals over a (2 half + 1)^2 grid window, gated in 3-D near depth jumps.

    Away from jumps the window sums come from integral images; pixels whose window holds
    a ``jump`` pixel (one with a grid neighbour farther than ``gate / half``) are
    recomputed from the neighbours within their ``gate`` only.

    Returns normals (N_good, 3), curvature (N_good,), sigma (N_good,) (inf where unknown),
    in the row-major order of ``good``.
    """
    h, w = good.shape
    # A jump between grid neighbours taints every window that contains both sides. Those
    # pixels fall back to a window of half-width ht <= 3 (its sums are cheap too) and,
    # where even that one holds a jump, to the neighbours within their gate only.
    jint = _integral(jump[None].astype(np.float64), half)
    tainted = (_window_sum(jint, half, half)[0] > 0.5) & good
    ht = min(half, 3)
    refine = ht < half and bool(np.any(tainted))
    ti, tj = np.nonzero(tainted) if refine else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    # Window sums of the count and the 9 moments, one channel's integral image at a time
    # (ten at once would be most of the memory of a large scan).
    centre = img[good].mean(axis=0) if np.any(good) else np.zeros(3)
    rel = np.where(good[..., None], img - centre, 0.0).transpose(2, 0, 1)
    gf = good.astype(np.float64)
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    sums = np.empty((10, h, w))
    small = np.empty((10, len(ti)))
    for c in range(10):
        if c == 0:
            chan = gf
        elif c <= 3:
            chan = rel[c - 1]
        else:
            a, b = pairs[c - 4]
            chan = rel[a] * rel[b]
        integral = _integral(chan[None], half)
        sums[c] = _window_sum(integral, half, half)[0]
        if refine:
            small[c] = _window_sum(integral, half, ht, ti, tj)[0]
        del integral
    flat = good.ravel()
    n_all = sums[0].ravel()[flat]
    cov = _cov_from_sums(sums[1:].reshape(9, -1)[:, flat].T, n_all)
    del sums
    pos = np.cumsum(flat) - 1
    if refine:
        where = pos[ti * w + tj]
        n_small = small[0]
        cov[where] = _cov_from_sums(small[1:].T, n_small)
        n_all[where] = n_small * ((2 * half + 1) / (2 * ht + 1)) ** 2
        tainted[ti, tj] &= _window_sum(jint, half, ht, ti, tj)[0] > 0.5
    ti, tj = np.nonzero(tainted)
    if len(ti):
        p0 = img[ti, tj]
        g2 = (gate[ti, tj] * ht / half) ** 2
        s_t = np.zeros((len(ti), 9))
        n_t = np.zeros(len(ti))
        for di in range(-ht, ht + 1):
            a = ti + di
            ok_a = (a >= 0) & (a < h)
            a = np.clip(a, 0, h - 1)
            for dj in range(-ht, ht + 1):
                b = tj + dj
                ok = ok_a & (b >= 0) & (b < w)
                b = np.clip(b, 0, w - 1)
                ok &= good[a, b]
                d = img[a, b] - p0
                ok &= np.einsum("ij,ij->i", d, d) <= g2
                d[~ok] = 0.0
                s_t += _moments(d)
                n_t += ok
        where = pos[ti * w + tj]
        cov[where] = _cov_from_sums(s_t, n_t)
        # compare the smaller window's count with the same share of its size
        n_all[where] = n_t * ((2 * half + 1) / (2 * ht + 1)) ** 2
    vec, l0, tr = smallest_eigenvectors(cov)
    flip = np.einsum("ij,ij->i", vec, origin - img[good]) < 0
    vec[flip] *= -1
    known = n_all >= min_count
    vec[~known] = 0.0
    curv = np.where(known, l0 / np.where(tr > 0, tr, 1.0), 1.0)
    sigma = np.where(known, np.sqrt(l0), np.inf)
    return vec, curv, sigma


def _knn_normals(points: np.ndarray, nbr: np.ndarray, origin: np.ndarray, rows: np.ndarray | None = None,
                 chunk: int = 20_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA normals from neighbour index lists (N, k) of the points ``rows`` (all by
    default), in chunks to bound memory."""
    if rows is not None:
        points_all, points = points, points[rows]
    else:
        points_all = points
    n = len(points)
    k = nbr.shape[1]
    normals = np.empty((n, 3))
    curv = np.empty(n)
    sigma = np.empty(n)
    rows, cols = [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        d = points_all[nbr[s:e]] - points[s:e, None, :]
        m = d.mean(axis=1)
        # one batched matrix product for the 3 x 3 second moments (matmul: about four
        # times the speed of the same einsum, itself twice that of nine products)
        cov = (np.matmul(d.transpose(0, 2, 1), d) / k - m[:, :, None] * m[:, None, :])[:, rows, cols]
        vec, l0, tr = smallest_eigenvectors(cov)
        flip = np.einsum("ij,ij->i", vec, origin - points[s:e]) < 0
        vec[flip] *= -1
        normals[s:e] = vec
        curv[s:e] = l0 / np.where(tr > 0, tr, 1.0)
        sigma[s:e] = np.sqrt(l0)
    return normals, curv, sigma


# ---- scale estimates --------------------------------------------------------------------

def _check_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


def scan_extent(points: np.ndarray) -> float:
    """Robust size of a point set: the diagonal of its 0.5-99.5 percentile box.

    Parameters
    ----------
    points : (N, 3) float64, metres

    Returns
    -------
    float, metres (0 for fewer than two points)
    """
    p = _check_points(points)
    if len(p) < 2:
        return 0.0
    lo, hi = np.percentile(p, [0.5, 99.5], axis=0)
    return float(np.linalg.norm(hi - lo))


def point_spacing(points: np.ndarray, sample: int = 20000, seed: int = 0, tree=None) -> float:
    """Median distance from a point to its nearest neighbour.

    Parameters
    ----------
    points : (N, 3) float64, metres
    sample : int
        At most this many query points, drawn with ``seed`` (the median is stable).
    tree : scipy.spatial.cKDTree, optional
        A tree over ``points`` if the caller has one.

    Returns
    -------
    float, metres (0 for fewer than two points)
    """
    from scipy.spatial import cKDTree

    p = _check_points(points)
    if len(p) < 2:
        return 0.0
    tree = cKDTree(p) if tree is None else tree
    rng = np.random.default_rng(seed)
    q = p if len(p) <= sample else p[rng.choice(len(p), sample, replace=False)]
    d, _ = tree.query(q, k=2, workers=-1)
    d = d[:, 1]
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 0.0


def grid_image(scan: Scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The organized scan as images.

    Returns
    -------
    img : (H, W, 3) float64, metres (NaN where the grid has no finite point)
    valid : (H, W) bool
    index : (H, W) int64, the point index of each cell, -1 where empty
    """
    if scan.grid_shape is None:
        raise ValueError("the scan is not organized (no grid)")
    h, w = scan.grid_shape
    img = np.full((h * w, 3), np.nan)
    img[scan.grid_index] = scan.points
    index = np.full(h * w, -1, np.int64)
    index[scan.grid_index] = np.arange(len(scan))
    return img.reshape(h, w, 3), (index >= 0).reshape(h, w), index.reshape(h, w)


def _grid_spacing(img: np.ndarray, valid: np.ndarray, origin: np.ndarray) -> tuple[float, float]:
    """Median distance between grid neighbours and the angular pitch (spacing / range).

    Every fourth row and column is enough for a median and keeps this cheap."""
    sub = img[::4]
    d_h = np.linalg.norm(sub[:, 1:] - sub[:, :-1], axis=2)
    r_h = np.linalg.norm(sub[:, 1:] - origin, axis=2)
    sub = img[:, ::4]
    d_v = np.linalg.norm(sub[1:] - sub[:-1], axis=2)
    r_v = np.linalg.norm(sub[1:] - origin, axis=2)
    d = np.concatenate([d_h.ravel(), d_v.ravel()])
    r = np.concatenate([r_h.ravel(), r_v.ravel()])
    keep = np.isfinite(d) & (d > 0) & (r > 0)
    if not np.any(keep):
        return 0.0, 0.0
    return float(np.median(d[keep])), float(np.median(d[keep] / r[keep]))


# ---- outliers ---------------------------------------------------------------------------

def _robust_threshold(values: np.ndarray, std_ratio: float) -> float:
    """median + std_ratio * sigma, sigma from the median absolute deviation (the outliers
    themselves do not inflate it) but at least a fifth of the median (a regular grid's
    statistic hardly varies, and its border must not look like outliers)."""
    v = values[np.isfinite(values)]
    if len(v) == 0:
        return np.inf
    med = float(np.median(v))
    sigma = 1.4826 * float(np.median(np.abs(v - med)))
    return med + std_ratio * max(sigma, 0.2 * med)


def statistical_outliers(points: np.ndarray, k: int = 8, std_ratio: float = 3.0, tree=None) -> np.ndarray:
    """Statistical outlier flags (PCL's filter with a robust threshold).

    A point is an outlier when its mean distance to its ``k`` nearest neighbours exceeds
    ``median + std_ratio * sigma`` of that statistic over the cloud, sigma from the median
    absolute deviation (so the outliers do not widen the threshold themselves).

    Parameters
    ----------
    points : (N, 3) float64, metres
    k : int
        Neighbours per point (>= 1).
    std_ratio : float
        Threshold in robust standard deviations (> 0).

    Returns
    -------
    (N,) bool, True for outliers
    """
    from scipy.spatial import cKDTree

    p = _check_points(points)
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    if not std_ratio > 0:
        raise ValueError(f"std_ratio must be positive, got {std_ratio}")
    if len(p) <= k:
        return np.zeros(len(p), bool)
    tree = cKDTree(p) if tree is None else tree
    d, _ = tree.query(p, k=k + 1, workers=-1)
    mean_d = d[:, 1:].mean(axis=1)
    return mean_d > _robust_threshold(mean_d, std_ratio)


def radius_outliers(points: np.ndarray, radius: float | None = None, min_neighbors: int = 2,
                    tree=None) -> np.ndarray:
    """Radius outlier flags: fewer than ``min_neighbors`` other points within ``radius``.

    Parameters
    ----------
    points : (N, 3) float64, metres
    radius : float, metres, optional
        Default: four times the median point spacing.
    min_neighbors : int

    Returns
    -------
    (N,) bool, True for outliers
    """
    from scipy.spatial import cKDTree

    p = _check_points(points)
    if len(p) == 0:
        return np.zeros(0, bool)
    tree = cKDTree(p) if tree is None else tree
    if radius is None:
        radius = 4.0 * point_spacing(p, tree=tree)
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    counts = tree.query_ball_point(p, r=radius, return_length=True, workers=-1) - 1
    return counts < min_neighbors


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One representative point per occupied voxel: the one nearest the voxel's centroid.

    Parameters
    ----------
    points : (N, 3) float64, metres
    voxel : float, metres, edge length (> 0)

    Returns
    -------
    (M,) int64 indices into ``points``, sorted (so attributes can follow with ``Scan.subset``)
    """
    p = _check_points(points)
    if not voxel > 0:
        raise ValueError(f"voxel must be positive, got {voxel}")
    if len(p) == 0:
        return np.zeros(0, np.int64)
    keys = np.floor((p - p.min(axis=0)) / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    cent = np.zeros((len(counts), 3))
    np.add.at(cent, inv, p)
    cent /= counts[:, None]
    d = np.linalg.norm(p - cent[inv], axis=1)
    order = np.lexsort((d, inv))
    first = np.ones(len(order), bool)
    first[1:] = inv[order][1:] != inv[order][:-1]
    return np.sort(order[first])


# ---- duplicates -------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Duplicates:
    """Which points of a cloud repeat another one (exactly, or within a small fraction of
    the local spacing).

    Attributes
    ----------
    kept : (M,) int64
        Sorted indices of the representatives (the first of each group in point order).
    representative : (N,) int64
        For every point, the position in ``kept`` of its representative, so per-kept-point
        values ``v`` become per-point values as ``v[representative]``.
    exact : int
        How many points repeat an earlier one exactly.
    """

    kept: np.ndarray
    representative: np.ndarray
    exact: int = 0

    @property
    def count(self) -> int:
        """Points merged into their representative (exact and near duplicates)."""
        return len(self.representative) - len(self.kept)


def _row_keys(p: np.ndarray) -> np.ndarray:
    """One 64-bit key per row of ``p`` (N, 3), equal for equal rows (a multiplicative mix
    of the coordinates' bits)."""
    bits = np.ascontiguousarray(p + 0.0).view(np.uint64)  # + 0.0: -0.0 and 0.0 are one coordinate
    return (bits[:, 0] * np.uint64(0x9E3779B97F4A7C15) ^ bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
            ^ bits[:, 2] * np.uint64(0x165667B19E3779F9))


def _exact_groups(p: np.ndarray) -> np.ndarray:
    """Per row of ``p``: the lowest index of the rows equal to it.

    The rows are sorted by one 64-bit mix of their coordinates' bits (a single-key sort,
    about three times faster than a lexicographic sort of the three columns, itself
    several times faster than ``np.unique(axis=0)``); equal rows have equal keys, and
    a stable sort keeps each run in index order. Should two different rows share a key,
    the lexicographic sort decides instead."""
    n = len(p)
    key = _row_keys(p)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    same_row = sk[1:] == sk[:-1]
    at = np.flatnonzero(same_row)  # only rows with equal keys can be equal
    if not np.all(p[order[at]] == p[order[at + 1]]):  # a collision: sort the rows
        order = np.lexsort((p[:, 2], p[:, 1], p[:, 0]))
        sp = p[order]
        same_row = np.all(sp[1:] == sp[:-1], axis=1)
    starts = np.ones(n, bool)
    starts[1:] = ~same_row
    run = np.cumsum(starts) - 1
    first_of_run = order[starts]  # both sorts are stable: a run's first is its lowest index
    group = np.empty(n, np.int64)
    group[order] = first_of_run[run]
    return group


def find_duplicates(points: np.ndarray, fraction: float = 0.02, k: int = 8, *,
                    near: bool = True) -> Duplicates:
    """Exact and near-duplicate points, grouped with a representative each.

    A repeated point adds no information but breaks every statistic of the neighbours
    (nearest-neighbour spacing 0, planes through three copies of one point, noise 0), so
    duplicates are merged before anything is estimated. Two points are near duplicates
    when they are closer than ``fraction`` times the local spacing of both (the median
    distance to their ``k`` nearest distinct neighbours); groups are the connected
    components of that relation.

    Parameters
    ----------
    points : (N, 3) float64, metres
    fraction : float
        Near-duplicate distance as a share of the local spacing (> 0 and < 1).
    k : int
        Neighbours for the local spacing (>= 2).
    near : bool
        Also look for near duplicates (a k-d tree query); otherwise exact ones only.

    Returns
    -------
    Duplicates

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[0., 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 1e-6, 0]])
    >>> d = find_duplicates(p, k=3)
    >>> d.kept.tolist(), d.representative.tolist(), d.count, d.exact
    ([0, 1, 3, 4], [0, 1, 0, 2, 3, 1], 2, 1)
    """
    p = _check_points(points)
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must be in (0, 1), got {fraction}")
    if k < 2:
        raise ValueError(f"k must be at least 2, got {k}")
    n = len(p)
    if n == 0:
        return Duplicates(np.zeros(0, np.int64), np.zeros(0, np.int64), 0)
    # exact copies first: a sort of the rows, whatever their multiplicity
    group = _exact_groups(p)  # per point: the first index of its exact group
    first = group == np.arange(n)
    uniq = np.flatnonzero(first)
    exact = n - len(uniq)
    if near and len(uniq) > k:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        q = p[uniq]
        d, nb = cKDTree(q).query(q, k=k + 1, workers=-1)
        local = np.median(d[:, 1:], axis=1)
        lim = fraction * np.minimum(local[:, None], local[nb[:, 1:]])
        hit = d[:, 1:] < lim
        if np.any(hit):
            a = np.repeat(np.arange(len(q)), k)[hit.ravel()]
            b = nb[:, 1:].ravel()[hit.ravel()]
            m = len(q)
            _, comp = connected_components(coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(m, m)),
                                           directed=False)
            # the representative of a component: its first point in point order
            _, at = np.unique(comp, return_index=True)  # ``uniq`` is ascending
            rep = uniq[at]
            to_rep = np.empty(n, np.int64)
            to_rep[uniq] = rep[comp]
            group = to_rep[group]
    # every group's representative is its own group (its lowest index): no set operation
    # (np.unique over every point is the slowest step here)
    kept = np.flatnonzero(group == np.arange(n))
    position = np.empty(n, np.int64)
    position[kept] = np.arange(len(kept))
    return Duplicates(kept, position[group], int(exact))


# ---- scan-line strips --------------------------------------------------------------------

def scan_line_gap(points: np.ndarray, k: int = 16, sample: int = 2000, seed: int = 0,
                  min_share: float = 0.3, min_ratio: float = 3.0) -> float | None:
    """The gap between scan lines of a cloud sampled in lines, or None.

    A line scanner (the rings of a rotating lidar, the rows of a push-broom scanner)
    samples points densely along each line and its lines far apart: the k nearest
    neighbours of a point then all lie on its own line, so normals, region growing and
    connectivity never cross to the next line, and a pole comes out as a stack of planar
    strips. Here, on a fixed sample of points, a neighbourhood is linear when its largest
    eigenvalue is ten times the middle one; where at least ``min_share`` of the sampled
    neighbourhoods are, the gap of a linear point is its distance to the nearest point
    farther than three in-line spacings from its line (among 256 neighbours), and the
    median gap is returned when it is at least ``min_ratio`` in-line spacings.

    Parameters
    ----------
    points : (N, 3) float64, metres
    k : int
        Neighbours of the linearity test.
    sample : int
        Points tested (seeded by ``seed``).
    min_share, min_ratio : float

    Returns
    -------
    float, metres, or None when the cloud is not sampled in lines

    Examples
    --------
    >>> import numpy as np
    >>> u, v = np.meshgrid(np.arange(400) * 0.002, np.arange(20) * 0.05)  # 20 lines
    >>> pts = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    >>> round(scan_line_gap(pts), 3)
    0.05
    >>> xy = np.random.default_rng(0).uniform(0, 1, (8000, 2))  # no lines
    >>> scan_line_gap(np.column_stack([xy, np.zeros(8000)])) is None
    True
    """
    from scipy.spatial import cKDTree

    p = _check_points(points)
    if len(p) < 4 * k:
        return None
    rng = np.random.default_rng(seed)
    q = np.arange(len(p)) if len(p) <= sample else rng.choice(len(p), sample, replace=False)
    tree = cKDTree(p)
    d, nb = tree.query(p[q], k=k, workers=-1)
    near = p[nb] - p[q][:, None, :]
    m = near.mean(axis=1)
    cov = np.einsum("nki,nkj->nij", near, near) / k - m[:, :, None] * m[:, None, :]
    w, vec = np.linalg.eigh(cov)
    linear = w[:, 2] > 10.0 * np.maximum(w[:, 1], 1e-30)
    if np.mean(linear) < min_share:
        return None
    s_in = float(np.median(d[linear, 1]))
    if not s_in > 0:
        return None
    t = vec[linear, :, 2][:500]  # the gap's median needs no more
    ql = q[linear][:500]
    d, nb = tree.query(p[ql], k=min(256, len(p)), workers=-1)
    r = p[nb] - p[ql][:, None, :]
    along = np.einsum("nki,ni->nk", r, t)
    off = np.linalg.norm(r - along[..., None] * t[:, None, :], axis=2)
    dist = np.where(off > 3.0 * s_in, d, np.inf).min(axis=1)
    dist = dist[np.isfinite(dist)]
    if len(dist) < 0.5 * len(ql):
        return None  # an isolated line (a wire) or lines farther apart than 256 points reach
    gap = float(np.median(dist))
    return gap if gap >= min_ratio * s_in else None


# ---- depth quantization -----------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Quantization:
    """A quantized depth: measured depths take discrete levels ``step(d)`` apart.

    Attributes
    ----------
    axis : (3,) float64 unit, or None
        Depth is the coordinate along this axis from ``origin`` (a depth camera's optical
        axis), or the range from ``origin`` when None (a laser's range bins).
    origin : (3,) float64, metres
    coefficient, exponent : float
        ``step(d) = coefficient * d ** exponent`` metres (exponent 2: disparity-quantized
        depth, as a Kinect's; 0: a constant step).
    levels : int
        Distinct depth levels in (a sample of) the scan.
    """

    axis: np.ndarray | None
    origin: np.ndarray
    coefficient: float
    exponent: float
    levels: int

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(M,) the quantized coordinate of ``points`` (M, 3), metres."""
        rel = np.asarray(points, float) - self.origin
        return rel @ self.axis if self.axis is not None else np.linalg.norm(rel, axis=1)

    def step_at(self, points: np.ndarray) -> np.ndarray:
        """(M,) distance between depth levels at ``points``, metres."""
        d = np.maximum(np.abs(self.depth(points)), 1e-9)
        return self.coefficient * d ** self.exponent


def detect_quantization(points: np.ndarray, origin: np.ndarray, axes: np.ndarray | None = None,
                        max_share: float = 0.2, sample: int = 20_000) -> Quantization | None:
    """Detect quantized depth: few distinct depth values with regular steps.

    The depth is tried as the range from ``origin`` and as the coordinate along each of
    ``axes`` (default the coordinate axes; callers add the sensor's optical axis). Depths
    are compared at a millionth of their median (float32 files keep quantized levels
    exact to about that). A depth with fewer distinct values than ``max_share`` of (a
    fixed sample of ``sample``) points is quantized; the one with the fewest wins. The step between neighbouring
    levels is fitted as ``coefficient * depth ** exponent`` (log-log over ten depth bins,
    the exponent clamped to [0, 2]; the coefficient the lower quartile of the steps over
    ``depth ** exponent``, so levels no point happened to take do not widen it).

    Parameters
    ----------
    points : (N, 3) float64, metres
    origin : (3,) float64, metres: the sensor's position
    axes : (K, 3) float64, optional: candidate depth axes (unit)
    max_share : float
    sample : int

    Returns
    -------
    Quantization or None

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.uniform(-1, 1, (5000, 2))
    >>> z = 1 / (0.003 * np.rint(1 / (0.003 * rng.uniform(1.0, 3.0, 5000))))  # Kinect-like
    >>> q = detect_quantization(np.column_stack([xy * z[:, None], z]), np.zeros(3))
    >>> q.axis.tolist(), round(q.exponent, 1), round(q.coefficient, 4)
    ([0.0, 0.0, 1.0], 2.0, 0.003)
    """
    p = _check_points(points)
    if len(p) < 1000:
        return None
    if len(p) > sample:  # levels are counted on a fixed sample: a float cloud has no repeats
        p = p[np.random.default_rng(0).choice(len(p), sample, replace=False)]
    n = len(p)
    o = np.asarray(origin, float)[:3]
    cand = [None] + [np.asarray(a, float) / np.linalg.norm(a) for a in (np.eye(3) if axes is None else axes)]
    best = None
    for axis in cand:
        d = (p - o) @ axis if axis is not None else np.linalg.norm(p - o, axis=1)
        if axis is not None and np.median(d) < 0:
            axis, d = -axis, -d
        scale = float(np.median(np.abs(d)))
        if not scale > 0:
            continue
        levels, counts = np.unique(np.rint(d / (1e-6 * scale)), return_counts=True)
        if len(levels) > max_share * n or len(levels) < 3:
            continue
        if best is None or len(levels) < best[0]:
            best = (len(levels), axis, levels[counts >= 2] * 1e-6 * scale)
    if best is None:
        return None
    count, axis, u = best
    u = u[u > 0]
    if len(u) < 3:
        return None
    steps, mid = np.diff(u), 0.5 * (u[1:] + u[:-1])
    alpha = 0.0
    if len(steps) >= 20 and mid[-1] >= 1.25 * mid[0]:
        edges = np.quantile(mid, np.linspace(0, 1, 11))
        which = np.clip(np.searchsorted(edges, mid, side="right") - 1, 0, 9)
        lm = [math.log(float(np.median(mid[which == b]))) for b in range(10) if np.count_nonzero(which == b) >= 2]
        ls = [math.log(float(np.median(steps[which == b]))) for b in range(10) if np.count_nonzero(which == b) >= 2]
        if len(lm) >= 3:
            alpha = float(np.clip(np.polyfit(lm, ls, 1)[0], 0.0, 2.0))
    coef = float(np.quantile(steps / mid ** alpha, 0.25))
    return Quantization(axis=axis, origin=o, coefficient=coef, exponent=alpha, levels=int(count))


# ---- normals ----------------------------------------------------------------------------

def estimate_normals(points: np.ndarray, k: int = 16, viewpoint: np.ndarray | None = None,
                     tree=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals by PCA over the ``k`` nearest neighbours (cKDTree, all cores).

    Parameters
    ----------
    points : (N, 3) float64, metres
    k : int
        Neighbourhood size including the point itself (>= 3).
    viewpoint : (3,) float64, optional
        Normals are flipped to face it (default: the origin).

    Returns
    -------
    normals : (N, 3) float64, unit, facing the viewpoint
    curvature : (N,) float64, surface variation in [0, 1/3]
    sigma : (N,) float64, metres, standard deviation along the normal
    """
    from scipy.spatial import cKDTree

    p = _check_points(points)
    if k < 3:
        raise ValueError(f"k must be at least 3, got {k}")
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, float)[:3]
    if len(p) == 0:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    tree = cKDTree(p) if tree is None else tree
    kk = min(k, len(p))
    _, nbr = tree.query(p, k=kk, workers=-1)
    nbr = np.asarray(nbr, np.int64).reshape(len(p), kk)
    return _knn_normals(p, nbr, vp)


# ---- the whole step ---------------------------------------------------------------------

#: Neighbours per point that :class:`Neighbourhood` keeps for unorganized scans.
NEIGHBOURS = 8


@dataclass(frozen=True, eq=False)
class Neighbourhood:
    """Which points neighbour which, found once by :func:`preprocess` and carried on to
    segmentation (its region growing, connectivity and sampling), so that neither the grid
    image nor the k-d tree is built twice.

    Attributes
    ----------
    grid : (H, W) int64 or None
        Organized scans: the point index of each grid cell, -1 where empty
        (:func:`grid_image`'s ``index``).
    knn : (N, k) int64 or None
        Unorganized scans: the ``k = min(NEIGHBOURS, N - 1)`` nearest other points of each
        point, nearest first (cKDTree's order, the point itself dropped).
    """

    grid: np.ndarray | None = None
    knn: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Preprocessed:
    """What preprocessing learned about a scan (arrays aligned with ``scan.points``).

    Attributes
    ----------
    normals : (N, 3) float64, unit, facing the viewpoint (zeros where unknown)
    curvature : (N,) float64, surface variation lambda0 / trace (1 where unknown)
    sigma : (N,) float64, metres: standard deviation along the normal in the neighbourhood
    normal_valid : (N,) bool: enough neighbours for a normal
    outliers : (N,) bool: statistical or radius outliers
    spacing : float, metres: median distance between neighbouring points
    extent : float, metres: robust diagonal of the scan
    noise : float, metres: noise at the reference range ``noise_range``: the median of
        ``sigma`` over the flattest half of the valid points (on organized scans divided by
        the cosine of the incidence angle: range noise, along the ray)
    pitch : float or None, radians: angular grid pitch of an organized scan (spacing / range)
    noise_exponent : float: on organized scans noise grows as range ** noise_exponent
        (fitted on the flattest half of the points, in [0, 2]: 0 for a constant range noise,
        2 for stereo); 0 otherwise
    noise_range : float, metres: reference range of ``noise``
    window : int or None: half-width of the grid window used for the normals
    kept : (M,) int64 or None: indices of the points kept by voxel down-sampling
    seconds : dict of str to float: time per stage
    quantization : Quantization or None: the depth's level steps, when quantized
        (:func:`detect_quantization`); ``noise_at`` includes them
    neighbourhood : Neighbourhood or None: the grid image or the nearest neighbours the
        estimates used (of the kept points when down-sampled)
    """

    normals: np.ndarray
    curvature: np.ndarray
    sigma: np.ndarray
    normal_valid: np.ndarray
    outliers: np.ndarray
    spacing: float
    extent: float
    noise: float
    pitch: float | None = None
    noise_exponent: float = 0.0
    noise_range: float = 1.0
    window: int | None = None
    kept: np.ndarray | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    quantization: Quantization | None = None
    neighbourhood: Neighbourhood | None = None

    def noise_at(self, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """(M,) expected noise (metres, along the normal) at ``points`` (M, 3).

        On a quantized depth the noise is at least the standard deviation of rounding to
        the nearest level, ``step / sqrt(12)``, so a surface's points on neighbouring
        levels are within a few noise of it and a depth layer is not flatter than the
        noise. (It is a floor, not a sum: on sloped surfaces the measured noise already
        holds the rounding; a window on one level, where a surface faces the sensor at
        range, sees none of it.)"""
        pts = np.asarray(points, float)
        if self.noise_exponent == 0.0:
            out = np.full(len(pts), self.noise)
        else:
            r = np.linalg.norm(pts - origin, axis=1)
            out = self.noise * (np.maximum(r, 1e-9) / self.noise_range) ** self.noise_exponent
        if self.quantization is not None and len(pts):
            out = np.maximum(out, self.quantization.step_at(pts) / math.sqrt(12.0))
        return out

    def spacing_at(self, points: np.ndarray, origin: np.ndarray) -> np.ndarray | float:
        """Expected point spacing at ``points`` (grows with range on organized scans)."""
        if self.pitch is None:
            return self.spacing
        return np.maximum(self.pitch * np.linalg.norm(np.asarray(points) - origin, axis=-1), 1e-12)


#: Range models (spacing, noise) are fitted only where the 95th percentile of the range
#: is at least this multiple of the 5th: over a narrower spread the slope is noise.
_MIN_RANGE_SPREAD = 1.25

#: Largest neighbourhood of an unorganized cloud's normals (the cost grows with it).
_MAX_CLOUD_K = 49


def _cloud_neighbourhood(extent: float, spacing: float) -> tuple[int, int]:
    """Neighbours for the PCA normals of an unorganized cloud: as many points as an
    organized scan's window holds (about 1 % of the extent across, 5 x 5 to 17 x 17
    cells), at most 49. A smaller neighbourhood sees less of the noise than the grid's
    window (stereo and Kinect noise is correlated over a few pixels) and turns normals
    noisy enough to break region growing apart."""
    half = int(np.clip(round(0.01 * extent / (2 * max(spacing, 1e-12))), 2, 8))
    return int(min((2 * half + 1) ** 2, _MAX_CLOUD_K)), half


def _cloud_pitch(dist: np.ndarray, ranges: np.ndarray) -> float | None:
    """An unorganized cloud's angular pitch (spacing / range), or None when its spacing
    does not grow with the range (a merged or resampled cloud, a laser's scan lines).

    ``dist`` (N, k) holds sorted distances to the k nearest points (the point itself
    first). A range sensor's points are spaced in proportion to their range: the median
    nearest-neighbour distance is fitted as a power of the range over ten range bins; an
    exponent between 0.6 and 1.4 over a range spread of at least 1.25 x makes the cloud a
    range image without its grid, and the pitch is then the median nearest-neighbour
    distance over the range (as the grid's pitch is). Surfaces seen obliquely at range
    spread faster along one direction only; the nearest neighbour lies along the other."""
    if dist.shape[1] < 3 or len(dist) < 200:
        return None
    ok = (ranges > 0) & (dist[:, 1] > 0)
    if np.count_nonzero(ok) < 200:
        return None
    r, loc = ranges[ok], dist[ok, 1]
    lo, hi = np.quantile(r, [0.05, 0.95])
    if not hi >= _MIN_RANGE_SPREAD * lo:
        return None
    edges = np.quantile(r, np.linspace(0, 1, 11))
    which = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, 9)
    lr = [math.log(float(np.median(r[which == b]))) for b in range(10) if np.count_nonzero(which == b) >= 20]
    ls = [math.log(float(np.median(loc[which == b]))) for b in range(10) if np.count_nonzero(which == b) >= 20]
    if len(lr) < 3:
        return None
    slope = float(np.polyfit(lr, ls, 1)[0])
    if not 0.6 <= slope <= 1.4:
        return None
    return float(np.median(dist[ok, 1] / r))


def _noise_model(sigma: np.ndarray, curvature: np.ndarray, ok: np.ndarray,
                 ranges: np.ndarray | None) -> tuple[float, float, float]:
    """Noise along the normal as ``noise * (range / noise_range) ** exponent``.

    Taken over the flattest half of the points with a normal (curvature adds to ``sigma``
    elsewhere); the exponent is the slope of log median sigma against log range over ten
    range bins, clamped to [0, 2] (constant range noise to stereo's quadratic growth).
    """
    good = ok & np.isfinite(sigma)
    if not np.any(good):
        return 0.0, 0.0, 1.0
    c = curvature[good]
    flat = np.nonzero(good)[0][c <= np.median(c)]
    s = sigma[flat]
    if ranges is None or len(flat) < 200:
        return float(np.median(s)), 0.0, 1.0
    r = ranges[flat]
    r_ref = float(np.median(r))
    lo, hi = np.quantile(r, [0.05, 0.95])
    if not hi >= _MIN_RANGE_SPREAD * lo:
        return float(np.median(s)), 0.0, r_ref
    edges = np.quantile(r, np.linspace(0, 1, 11))
    which = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, 9)
    lr, ls = [], []
    for b in range(10):
        sel = s[which == b]
        if len(sel) >= 20 and np.median(sel) > 0:
            lr.append(math.log(float(np.median(r[which == b]))))
            ls.append(math.log(float(np.median(sel))))
    if len(lr) < 3 or np.ptp(lr) < 1e-6:
        return float(np.median(s)), 0.0, r_ref
    slope, icpt = np.polyfit(lr, ls, 1)
    alpha = float(np.clip(slope, 0.0, 2.0))
    # the level at the reference range, robust to the clamp
    level = float(np.median(s / (r / r_ref) ** alpha))
    return level, alpha, r_ref


def preprocess(scan: Scan, *, k: int | None = None, window: int | None = None, std_ratio: float = 4.0,
               outlier_k: int | None = None, radius_factor: float = 4.0, min_neighbors: int = 2,
               voxel: float | None = None, jump_factor: float = 6.0,
               seed: int = 0) -> Preprocessed:
    """Outlier flags, oriented normals, curvature and scale estimates of a scan.

    Parameters
    ----------
    scan : Scan
        Finite points; organized scans use their grid.
    k : int, optional
        Unorganized scans: neighbours for the PCA normals. Default: as many as the
        organized default window holds (25 to 49).
    window : int, optional
        Organized scans: half-width of the grid window for normals. Default: the window
        about 1 % of the scan's extent across (in median spacings), half-width 2 to 8.
    std_ratio : float
        Statistical outlier threshold in robust standard deviations.
    outlier_k : int, optional
        Neighbours for the statistical outlier statistic (default: the 2 nearest of the
        8 grid neighbours on organized scans, 8 nearest neighbours otherwise). On
        organized scans a statistical outlier must also be off the median range of its
        8 grid neighbours by more than the same robust threshold of that statistic.
    radius_factor : float
        Radius outlier test radius, in local point spacings.
    min_neighbors : int
        Radius outlier test: fewer neighbours than this within the radius is an outlier.
    voxel : float, metres, optional
        Unorganized scans: down-sample to one point per voxel first; the arrays then
        describe the kept points ``kept`` only.
    jump_factor : float
        Organized scans: grid neighbours farther apart than this many local spacings
        lie across a depth jump and are not mixed in one normal.
    seed : int
        For the sampled spacing estimate.

    Returns
    -------
    Preprocessed
    """
    import time

    times: dict[str, float] = {}
    t0 = time.perf_counter()
    origin = np.asarray(scan.viewpoint[:3], float)
    if scan.is_organized and voxel is None:
        img, valid, index = grid_image(scan)
        spacing, pitch = _grid_spacing(img, valid, origin)
        if window is None:
            # about 1 % of the scan's extent across, from 5 x 5 to 17 x 17 cells
            half = int(np.clip(round(0.01 * scan_extent(scan.points) / (2 * max(spacing, 1e-12))), 2, 8))
        else:
            half = int(window)
        if half < 1:
            raise ValueError(f"window must be at least 1, got {half}")
        rng_img = np.linalg.norm(np.where(valid[..., None], img, 0.0) - origin, axis=2)
        rng_img[~valid] = 0.0
        local = np.maximum(pitch * rng_img, 1e-12)
        dist = _grid_neighbour_distances(img)
        kk = min(2 if outlier_k is None else int(outlier_k), 8)
        if kk < 1:
            raise ValueError(f"outlier_k must be at least 1, got {kk}")
        # Distances grow with range on a depth image, so they are compared in local
        # spacings. A gross outlier is both far from its kk nearest grid neighbours and
        # off the median range of its 8 neighbours: a surface seen at a grazing angle
        # passes the first (its neighbours along the other grid direction stay close),
        # a pixel on a depth edge passes the second (most neighbours are on its side).
        near = _smallest_along_first(dist, kk)
        with np.errstate(invalid="ignore"):
            rel = near.mean(axis=0) / local
            dev = np.abs(rng_img - _neighbour_median(np.where(valid, rng_img, np.nan))) / local
        within = np.sum(dist <= radius_factor * local, axis=0)
        far = rel > _robust_threshold(rel[valid], std_ratio)
        off = dev > _robust_threshold(dev[valid], std_ratio)
        outl = valid & ((far & off) | (within < min_neighbors))
        del near, rel, dev, within, far, off  # a large scan's memory goes to the normals next
        times["outliers"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        good = valid & ~outl
        if np.any(outl):
            img = np.where(good[..., None], img, np.nan)
            dist = _mask_neighbours(dist, outl)
        # Neighbours within ``jump_factor`` spacings per pixel of offset belong to the
        # same surface (seen at up to ~80 degrees); farther ones lie across a jump.
        gate = jump_factor * half * local
        jump = np.any(np.isfinite(dist) & (dist > (gate / half)[None]), axis=0) & good
        del dist, rng_img
        min_count = max(5, (2 * half + 1) ** 2 // 4)
        n_g, c_g, s_g = _grid_normals(img, good, jump, half, gate, origin, min_count)
        flat = index[good]
        normals = np.zeros((len(scan), 3))
        normals[flat] = n_g
        curvature = np.ones(len(scan))
        curvature[flat] = c_g
        sigma = np.full(len(scan), np.inf)
        sigma[flat] = s_g
        outliers = np.zeros(len(scan), bool)
        outliers[index[valid]] = outl[valid]
        times["normals"] = time.perf_counter() - t1
        kept = None
        pts = scan.points
        neighbourhood = Neighbourhood(grid=index)
    else:
        from scipy.spatial import cKDTree

        pitch = None
        half = None
        kept = None
        pts = scan.points
        if voxel is not None:
            kept = voxel_downsample(pts, voxel)
            pts = pts[kept]
            times["voxel"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        tree = cKDTree(pts)
        spacing = point_spacing(pts, seed=seed, tree=tree)
        extent = scan_extent(pts)
        if k is None:
            kk, half = _cloud_neighbourhood(extent, spacing)
        else:
            kk, half = int(k), None
        if kk < 3:
            raise ValueError(f"k must be at least 3, got {kk}")
        ko = 8 if outlier_k is None else int(outlier_k)
        if ko < 1:
            raise ValueError(f"outlier_k must be at least 1, got {ko}")
        # one neighbour query serves the outlier statistics and the normals
        kq = min(max(kk, ko + 1, min_neighbors + 1), len(pts))
        d, nbr = tree.query(pts, k=kq, workers=-1)
        d = np.asarray(d, float).reshape(len(pts), kq)
        nbr = np.asarray(nbr, np.int64).reshape(len(pts), kq)
        # Segmentation's neighbour graph: its own query on the same tree, not the first
        # columns of this one: a k-d tree breaks ties between equally distant neighbours
        # (common on quantized clouds) differently for different k.
        kn = min(NEIGHBOURS + 1, len(pts))
        _, knn = tree.query(pts, k=kn, workers=-1)
        neighbourhood = Neighbourhood(knn=np.asarray(knn, np.int64).reshape(len(pts), kn)[:, 1:])
        outliers = np.zeros(len(pts), bool)
        if len(pts) > ko:  # statistical_outliers on the same neighbours
            mean_d = d[:, 1:ko + 1].mean(axis=1)
            outliers = mean_d > _robust_threshold(mean_d, std_ratio)
        if spacing > 0 and kq > min_neighbors:  # radius_outliers: the min_neighbors-th is too far
            outliers |= d[:, min_neighbors] > radius_factor * spacing
        times["outliers"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        normals = np.zeros((len(pts), 3))
        curvature = np.ones(len(pts))
        sigma = np.full(len(pts), np.inf)
        gi = np.nonzero(~outliers)[0]
        if len(gi) >= 3:
            nb = nbr[gi, :min(kk, kq)]
            # an outlier among the neighbours is replaced by the point itself
            nb = np.where(outliers[nb], gi[:, None], nb)
            n, c, sg = _knn_normals(pts, nb, origin, rows=gi, chunk=max(1000, 1_000_000 // nb.shape[1]))
            normals[gi], curvature[gi], sigma[gi] = n, c, sg
            pitch = _cloud_pitch(d[gi], np.linalg.norm(pts[gi] - origin, axis=1))
        del d, nbr
        times["normals"] = time.perf_counter() - t1
    normal_valid = np.isfinite(sigma) & ~outliers
    # The noise's range dependence is fitted against the distance to the viewpoint (the
    # origin where the file gives none), with or without a grid.
    ray = pts - origin
    ranges = np.linalg.norm(ray, axis=1)
    # A range sensor's noise is along the ray; a window sees it along the normal, shrunk
    # by the cosine of the incidence (points beyond 70 degrees are not used). Without a
    # grid the viewpoint (or the origin) is taken as the sensor's position too: a floor
    # seen at a grazing angle must not make the noise look ten times smaller.
    cos = np.abs(np.einsum("ij,ij->i", normals, ray)) / np.maximum(ranges, 1e-12)
    along = np.where(cos > 0.34, sigma / np.maximum(cos, 0.34), np.inf)
    noise, alpha, r_ref = _noise_model(along, curvature, normal_valid, ranges)
    t1 = time.perf_counter()
    # the optical axis (the viewpoint's +z) and the frame's axes are the candidate depths
    qw, qx, qy, qz = (float(v) for v in scan.viewpoint[3:])
    optical = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
    cand = np.vstack([optical, np.eye(3)]) if np.linalg.norm(optical) > 0.5 else np.eye(3)
    quant = detect_quantization(pts, origin, cand)
    times["quantization"] = time.perf_counter() - t1
    return Preprocessed(
        normals=normals, curvature=curvature, sigma=sigma, normal_valid=normal_valid,
        outliers=outliers, spacing=float(spacing), extent=scan_extent(pts), noise=noise,
        pitch=pitch, noise_exponent=alpha, noise_range=r_ref, window=half, kept=kept, seconds=times,
        quantization=quant, neighbourhood=neighbourhood,
    )
