"""Robust orientation predicates for double-precision points.

Every predicate first evaluates its determinant in floating point and compares it with
Shewchuk's forward error bound (``errboundA`` of *Adaptive Precision Floating-Point
Arithmetic and Fast Robust Geometric Predicates*, 1997), a dynamic bound scaled by the
permanent of the same products. Only when the sign is not certified does it fall back to
exact arithmetic: every double is a dyadic rational ``M * 2**e``, so the determinant of the
exact binary values is evaluated with Python integers after shifting all coordinates to a
common exponent. The answers are therefore the signs of the exact determinants of the
given doubles, for any input, including duplicates and exactly coplanar points.

Sign conventions (the ones the hull and hierarchy code rely on):

- ``orient3d(a, b, c, d) > 0`` iff ``d`` lies on the side of the plane through ``a, b, c``
  that the normal ``(b - a) x (c - a)`` points to; ``0`` iff the four points are coplanar.
  For an outward face ``(a, b, c)`` (counter-clockwise seen from outside) a point outside
  has a positive sign.
- ``orient2d(a, b, c) > 0`` iff ``a, b, c`` turn counter-clockwise in the (x, y) plane.
"""

from __future__ import annotations

import math

import numpy as np

_EPS = 2.0 ** -53
#: Shewchuk's stage-A bounds: |computed - exact| <= bound * permanent.
ORIENT3D_ERRBOUND = (7.0 + 56.0 * _EPS) * _EPS
ORIENT2D_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
# Below this permanent the products may have underflowed and the bound no longer holds.
_TINY = 2.0 ** -900


def _as_integers(values: list[float]) -> list[int]:
    """Exact integers ``X_i`` with ``values[i] == X_i * 2**E`` for one common ``E``."""
    parts = []
    for x in values:
        m, e = math.frexp(x)
        parts.append((int(m * 9007199254740992.0), e - 53))  # m * 2**53 is an exact integer
    low = min(e for m, e in parts if m != 0) if any(m != 0 for m, _ in parts) else 0
    return [m << (e - low) if m else 0 for m, e in parts]


def _sign(v: int) -> int:
    return (v > 0) - (v < 0)


def exact_orient3d(a, b, c, d) -> int:
    """Sign of ``det[b - a, c - a, d - a]`` in exact integer arithmetic."""
    ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz = _as_integers(
        [float(v) for v in (*a, *b, *c, *d)])
    bx -= ax; by -= ay; bz -= az
    cx -= ax; cy -= ay; cz -= az
    dx -= ax; dy -= ay; dz -= az
    return _sign(bx * (cy * dz - cz * dy) - by * (cx * dz - cz * dx) + bz * (cx * dy - cy * dx))


def exact_orient2d(a, b, c) -> int:
    """Sign of ``(b - a) x (c - a)`` (z component) in exact integer arithmetic."""
    ax, ay, bx, by, cx, cy = _as_integers([float(v) for v in (a[0], a[1], b[0], b[1], c[0], c[1])])
    return _sign((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))


def orient3d(a, b, c, d) -> int:
    """Exact sign (-1, 0, 1) of the orientation of four 3-D points (see module docstring).

    Parameters
    ----------
    a, b, c, d : (3,) float64 sequences
    """
    # plain Python floats: faster than numpy scalars, and overflow quietly gives inf
    a, b, c, d = (p.tolist() if isinstance(p, np.ndarray) else p for p in (a, b, c, d))
    adx = a[0] - d[0]; bdx = b[0] - d[0]; cdx = c[0] - d[0]
    ady = a[1] - d[1]; bdy = b[1] - d[1]; cdy = c[1] - d[1]
    adz = a[2] - d[2]; bdz = b[2] - d[2]; cdz = c[2] - d[2]
    bdxcdy = bdx * cdy; cdxbdy = cdx * bdy
    cdxady = cdx * ady; adxcdy = adx * cdy
    adxbdy = adx * bdy; bdxady = bdx * ady
    det = adz * (bdxcdy - cdxbdy) + bdz * (cdxady - adxcdy) + cdz * (adxbdy - bdxady)
    perm = ((abs(bdxcdy) + abs(cdxbdy)) * abs(adz) + (abs(cdxady) + abs(adxcdy)) * abs(bdz)
            + (abs(adxbdy) + abs(bdxady)) * abs(cdz))
    bound = ORIENT3D_ERRBOUND * perm
    # Shewchuk's determinant is det[a-d, b-d, c-d] = -det[b-a, c-a, d-a].
    if perm > _TINY:
        if det > bound:
            return -1
        if -det > bound:
            return 1
    elif perm == 0.0 and _zero_terms3(adx, ady, adz, bdx, bdy, bdz, cdx, cdy, cdz):
        return 0
    return exact_orient3d(a, b, c, d)


def _zero_terms3(adx, ady, adz, bdx, bdy, bdz, cdx, cdy, cdz):
    """Whether every term of the determinant has an exactly zero factor. A difference of
    two doubles is zero only if they are equal, so this certifies an exact zero (a zero
    product alone might be underflow). Works on floats and on numpy arrays."""
    return (((adz == 0) | (((bdx == 0) | (cdy == 0)) & ((cdx == 0) | (bdy == 0))))
            & ((bdz == 0) | (((cdx == 0) | (ady == 0)) & ((adx == 0) | (cdy == 0))))
            & ((cdz == 0) | (((adx == 0) | (bdy == 0)) & ((bdx == 0) | (ady == 0)))))


def orient2d(a, b, c) -> int:
    """Exact sign of the counter-clockwise turn ``a -> b -> c`` in the (x, y) plane."""
    a, b, c = (p.tolist() if isinstance(p, np.ndarray) else p for p in (a, b, c))
    # Shewchuk's orient2d(b, c, a): differences from a, so a repeated a vanishes exactly
    acx = b[0] - a[0]; bcy = c[1] - a[1]; acy = b[1] - a[1]; bcx = c[0] - a[0]
    detleft = acx * bcy
    detright = acy * bcx
    det = detleft - detright
    perm = abs(detleft) + abs(detright)
    if perm > _TINY:
        bound = ORIENT2D_ERRBOUND * perm
        if det > bound:
            return 1
        if -det > bound:
            return -1
    elif (acx == 0 or bcy == 0) and (acy == 0 or bcx == 0):
        return 0  # both products have an exactly zero factor (see _zero_terms3)
    return exact_orient2d(a, b, c)


def orient3d_batch(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Vectorised :func:`orient3d` over broadcastable arrays of points.

    Parameters
    ----------
    a, b, c, d : (..., 3) float64

    Returns
    -------
    (...) int8 array of exact signs. The floating-point filter decides almost every entry;
    the uncertain ones are recomputed exactly one by one.
    """
    a, b, c, d = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (a, b, c, d)))
    shape = a.shape[:-1]
    a, b, c, d = (x.reshape(-1, 3) for x in (a, b, c, d))
    ad, bd, cd = a - d, b - d, c - d
    with np.errstate(over="ignore", invalid="ignore"):  # inf/nan fall through to the exact path
        det, perm = _orient3d_float(ad, bd, cd)
    bound = ORIENT3D_ERRBOUND * perm
    out = np.zeros(len(det), dtype=np.int8)
    out[det > bound] = -1
    out[-det > bound] = 1
    unsure = ~((det > bound) | (-det > bound)) | (perm <= _TINY)
    out[unsure] = 0
    zero = unsure & (perm == 0)
    if np.any(zero):  # exact zeros, common on grids and quantised scans
        z = np.flatnonzero(zero)
        unsure[z[_zero_terms3(ad[z, 0], ad[z, 1], ad[z, 2], bd[z, 0], bd[z, 1], bd[z, 2],
                              cd[z, 0], cd[z, 1], cd[z, 2])]] = False
    for i in np.flatnonzero(unsure):
        out[i] = exact_orient3d(a[i], b[i], c[i], d[i])
    return out.reshape(shape)


def _orient3d_float(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    bdxcdy = bd[:, 0] * cd[:, 1]; cdxbdy = cd[:, 0] * bd[:, 1]
    cdxady = cd[:, 0] * ad[:, 1]; adxcdy = ad[:, 0] * cd[:, 1]
    adxbdy = ad[:, 0] * bd[:, 1]; bdxady = bd[:, 0] * ad[:, 1]
    det = ad[:, 2] * (bdxcdy - cdxbdy) + bd[:, 2] * (cdxady - adxcdy) + cd[:, 2] * (adxbdy - bdxady)
    perm = ((np.abs(bdxcdy) + np.abs(cdxbdy)) * np.abs(ad[:, 2])
            + (np.abs(cdxady) + np.abs(adxcdy)) * np.abs(bd[:, 2])
            + (np.abs(adxbdy) + np.abs(bdxady)) * np.abs(cd[:, 2]))
    return det, perm


def collinear(a, b, c) -> bool:
    """Exactly whether three 3-D points lie on one line (the cross product is zero)."""
    for i, j in ((0, 1), (1, 2), (2, 0)):
        if orient2d((a[i], a[j]), (b[i], b[j]), (c[i], c[j])) != 0:
            return False
    return True


def lexsort_unique(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct points in lexicographic (x, y, z) order.

    Parameters
    ----------
    points : (N, 3) float64, finite

    Returns
    -------
    order : (U,) int64
        Index into ``points`` of the first occurrence of each distinct point, sorted
        lexicographically by coordinates.
    inverse : (N,) int64
        For every input point, the position of its distinct point in ``order``.
    """
    p = np.asarray(points, dtype=np.float64) + 0.0  # -0.0 and 0.0 are the same point
    idx = np.lexsort((np.arange(len(p)), p[:, 2], p[:, 1], p[:, 0]))
    s = p[idx]
    new = np.ones(len(s), dtype=bool)
    new[1:] = np.any(s[1:] != s[:-1], axis=1)
    order = idx[new]
    group = np.cumsum(new) - 1
    inverse = np.empty(len(p), dtype=np.int64)
    inverse[idx] = group
    return order.astype(np.int64), inverse


def orient2d_batch(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Vectorised :func:`orient2d` over broadcastable (..., 2) arrays; exact int8 signs."""
    a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (a, b, c)))
    shape = a.shape[:-1]
    a, b, c = (x.reshape(-1, 2) for x in (a, b, c))
    # differences from a (Shewchuk's orient2d(b, c, a)), so b == a gives exact zeros
    acx, bcy, acy, bcx = b[:, 0] - a[:, 0], c[:, 1] - a[:, 1], b[:, 1] - a[:, 1], c[:, 0] - a[:, 0]
    with np.errstate(over="ignore", invalid="ignore"):
        detleft = acx * bcy
        detright = acy * bcx
        det = detleft - detright
        perm = np.abs(detleft) + np.abs(detright)
    bound = ORIENT2D_ERRBOUND * perm
    out = np.zeros(len(det), dtype=np.int8)
    out[det > bound] = 1
    out[-det > bound] = -1
    unsure = ~((det > bound) | (-det > bound)) | (perm <= _TINY)
    out[unsure] = 0
    unsure &= ~((perm == 0) & ((acx == 0) | (bcy == 0)) & ((acy == 0) | (bcx == 0)))
    for i in np.flatnonzero(unsure):
        out[i] = exact_orient2d(a[i], b[i], c[i])
    return out.reshape(shape)


def collinear_batch(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exactly whether each triple of 3-D points is collinear (zero cross product).

    Parameters
    ----------
    a, b, c : (..., 3) float64, broadcastable

    Returns
    -------
    (...) bool
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    out = True
    for ij in ([0, 1], [1, 2], [2, 0]):
        out = out & (orient2d_batch(a[..., ij], b[..., ij], c[..., ij]) == 0)
    return out
