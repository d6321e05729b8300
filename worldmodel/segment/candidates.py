"""Candidate shapes: minimal-sample solutions with normals, distances and normal
agreement of points to many candidates at once, plausibility, and the records the later
stages share (:class:`Found`, :class:`Context`).

Shapes are parameter vectors (:mod:`worldmodel.fit.geometric`); everything here is
vectorised over candidates x points (a few matrix products on centred coordinates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..fit.geometric import axis_frame, circle_kasa
from ..fit.plane import plane_eigen

if TYPE_CHECKING:
    from .topology import Topology

__all__ = ["KINDS", "NPARAMS", "SAMPLE_SIZE", "SIMPLER", "Context", "Found", "cylinder_from_normals", "dist_normal",
           "is_thin", "plausible", "root_mean_square", "shift_params", "simple_init", "solve_minimal", "unit_rows"]

#: The primitive kinds the detector knows.
KINDS = ("plane", "sphere", "cylinder", "cone")
SAMPLE_SIZE = {"plane": 3, "sphere": 2, "cylinder": 2, "cone": 3}
SIMPLER = {"sphere": ("plane",), "cylinder": ("plane",), "cone": ("cylinder", "plane")}

# ---- geometry of candidates (vectorised over candidates x points) -----------------------

def unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``v`` scaled to unit length (zero rows stay zero), and their lengths."""
    n = np.linalg.norm(v, axis=-1)
    return v / np.where(n > 0, n, 1.0)[..., None], n


def shift_params(kind: str, params: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Parameters (C, P) of the same shapes in coordinates with ``origin`` at zero."""
    out = np.array(params, dtype=np.float64, copy=True)
    if kind == "plane":
        out[:, 3] -= out[:, :3] @ origin
    else:
        out[:, :3] -= origin
    return out


def dist_normal(kind: str, params: np.ndarray, pts: np.ndarray, nrm: np.ndarray | None,
                 centre: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Distances (C, M) of points to C shapes (C, P), and |cos| between the point normals
    and the surface normals there (None when ``nrm`` is None).

    ``pts`` and ``nrm`` are (M, 3) (every shape against every point) or (C, M, 3) (shape c
    against its own points). Everything is written with dot products of the points with
    a few vectors per shape, so the all-pairs case is a handful of matrix products; the
    points are centred first so that squared norms do not cancel."""
    pr = np.asarray(params)
    if pts.ndim == 2:
        o = pts.mean(axis=0) if (centre and len(pts)) else np.zeros(3, pts.dtype)
        if centre:
            pts = pts - o

        # einsum rather than ``@``: with three columns a threaded BLAS call costs more
        # than it computes
        pts_t = np.ascontiguousarray(pts.T)
        nrm_t = None if nrm is None else np.ascontiguousarray(nrm.T)

        def pd(vec):
            return np.einsum("ci,im->cm", vec, pts_t)

        def nd(vec):
            return np.einsum("ci,im->cm", vec, nrm_t)

        pp = np.einsum("mi,mi->m", pts, pts)[None, :]
        pn = None if nrm is None else np.einsum("mi,mi->m", pts, nrm)[None, :]
    else:
        o = np.zeros(3, pts.dtype)

        def pd(vec):
            return np.einsum("cmi,ci->cm", pts, vec)

        def nd(vec):
            return np.einsum("cmi,ci->cm", nrm, vec)

        pp = np.einsum("cmi,cmi->cm", pts, pts)
        pn = None if nrm is None else np.einsum("cmi,cmi->cm", pts, nrm)
    if kind == "plane":
        n = pr[:, :3]
        d = np.abs(pd(n) - (pr[:, 3] - n @ o)[:, None])
        return d, (None if nrm is None else np.abs(nd(n)))
    c = pr[:, :3] - o
    cc = np.einsum("ci,ci->c", c, c)[:, None]
    vv = np.maximum(pp - 2.0 * pd(c) + cc, 0.0)
    vn = None if nrm is None else pn - nd(c)
    if kind == "sphere":
        r = np.sqrt(vv)
        d = np.abs(r - pr[:, 3:4])
        return d, (None if nrm is None else np.abs(vn) / np.maximum(r, 1e-30))
    a = pr[:, 3:6]
    h = pd(a) - np.einsum("ci,ci->c", c, a)[:, None]
    rho = np.sqrt(np.maximum(vv - h * h, 0.0))
    an = None if nrm is None else nd(a)
    if kind == "cylinder":
        d = np.abs(rho - pr[:, 6:7])
        return d, (None if nrm is None else np.abs(vn - h * an) / np.maximum(rho, 1e-30))
    if kind == "cone":
        s, co = np.sin(pr[:, 6:7]), np.cos(pr[:, 6:7])
        along = h * co + rho * s
        d = np.where(along >= 0, np.abs(rho * co - h * s), np.sqrt(vv))
        if nrm is None:
            return d, None
        # the surface normal there: radial unit * cos - axis * sin
        proj_r = (vn - h * an) / np.maximum(rho, 1e-30)
        return d, np.abs(proj_r * co - an * s)
    raise ValueError(f"unknown shape kind {kind!r}")


def solve_minimal(kind: str, p: np.ndarray, n: np.ndarray, eps: float, cos_a: float,
                   r_min: float, r_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Shapes from minimal samples with normals.

    Parameters
    ----------
    p, n : (C, k, 3) sample points and unit normals

    Returns
    -------
    params : (C, P) float64, valid : (C,) bool (consistent with its own samples)
    """
    c = len(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        if kind == "plane":
            nn, ln = unit_rows(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
            spread = np.maximum(np.linalg.norm(p[:, 1] - p[:, 0], axis=1),
                                np.linalg.norm(p[:, 2] - p[:, 0], axis=1))
            valid = ln > 1e-3 * spread ** 2
            params = np.column_stack([nn, np.einsum("ci,ci->c", nn, p[:, 0])])
        elif kind in ("sphere", "cylinder"):
            n0, n1 = n[:, 0], n[:, 1]
            p0, p1 = p[:, 0], p[:, 1]
            if kind == "cylinder":
                a, la = unit_rows(np.cross(n0, n1))
                valid = la > math.sin(math.radians(3.0))
                # Project onto the plane normal to the axis; the two normal lines meet there.
                p0 = p0 - np.einsum("ci,ci->c", p0, a)[:, None] * a
                p1 = p1 - np.einsum("ci,ci->c", p1, a)[:, None] * a
                n0, _ = unit_rows(n0 - np.einsum("ci,ci->c", n0, a)[:, None] * a)
                n1, _ = unit_rows(n1 - np.einsum("ci,ci->c", n1, a)[:, None] * a)
            w = p0 - p1
            b = np.einsum("ci,ci->c", n0, n1)
            d = np.einsum("ci,ci->c", n0, w)
            e = np.einsum("ci,ci->c", n1, w)
            den = 1.0 - b * b
            ok = den > 1e-6
            den = np.where(ok, den, 1.0)
            s = (b * e - d) / den
            t = (e - b * d) / den
            centre = 0.5 * (p0 + s[:, None] * n0 + p1 + t[:, None] * n1)
            r = 0.5 * (np.linalg.norm(p0 - centre, axis=1) + np.linalg.norm(p1 - centre, axis=1))
            if kind == "sphere":
                valid = ok
                params = np.column_stack([centre, r])
            else:
                valid &= ok
                params = np.column_stack([centre, a, r])
            valid &= (r > r_min) & (r < r_max)
        elif kind == "cone":
            b = np.einsum("cki,cki->ck", n, p)
            det = np.linalg.det(n)
            ok = np.abs(det) > 1e-3
            m = np.where(ok[:, None, None], n, np.eye(3))
            apex = np.linalg.solve(m, np.where(ok[:, None], b, 0.0)[..., None])[..., 0]
            u, _ = unit_rows(p - apex[:, None, :])
            ax, la = unit_rows(np.cross(u[:, 1] - u[:, 0], u[:, 2] - u[:, 0]))
            flip = np.einsum("cki,ci->c", u, ax) < 0
            ax[flip] *= -1
            ang = np.arccos(np.clip(np.einsum("cki,ci->ck", u, ax), -1, 1)).mean(axis=1)
            valid = ok & (la > 1e-6) & (ang > math.radians(4.0)) & (ang < math.radians(80.0))
            dist_apex = np.linalg.norm(p - apex[:, None, :], axis=2).max(axis=1)
            valid &= dist_apex < r_max
            params = np.column_stack([apex, ax, ang])
        else:
            raise ValueError(f"unknown shape kind {kind!r}")
    params = np.where(np.isfinite(params), params, 0.0)
    valid &= np.all(np.isfinite(params), axis=1)
    if np.any(valid):
        # Every sample must lie on its own shape with a compatible normal.
        idx = np.nonzero(valid)[0]
        for j in range(p.shape[1]):
            dd, cc = _self_check(kind, params[idx], p[idx, j], n[idx, j])
            valid[idx] &= (dd < eps) & (cc > cos_a)
    return params[:c], valid


def _self_check(kind: str, params: np.ndarray, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and |cos| of one point (C, 3) per candidate (C, P) to that candidate."""
    d, c = dist_normal(kind, params, p[:, None, :], n[:, None, :])
    return d[:, 0], c[:, 0]


NPARAMS = {"plane": 4, "sphere": 4, "cylinder": 7, "cone": 7}


def is_thin(kind: str, params: np.ndarray, ctx: Context) -> bool:
    """A cylinder of at most 10 spacings' radius: a few grid cells across, where the
    normals are too smeared to test inliers by (distance alone decides)."""
    return kind == "cylinder" and params[6] <= 10.0 * ctx.spacing


def plausible(kind: str, params: np.ndarray, ctx: Context) -> bool:
    """Finite parameters, and a radius or half-angle in the range the scan can hold."""
    if not np.all(np.isfinite(params)):
        return False
    if kind == "sphere":
        return ctx.r_min < params[-1] < ctx.r_max
    if kind == "cylinder":
        # fitted to a whole thin piece, a pipe may be as thin as about one spacing
        # (minimal samples need the radius r_min for their normals to tell)
        return 0.5 * ctx.r_min < params[-1] < ctx.r_max
    if kind == "cone":
        return math.radians(2.0) < params[6] < math.radians(85.0)
    return True


def cylinder_from_normals(pts: np.ndarray, nrm: np.ndarray) -> np.ndarray | None:
    """A cylinder through points with normals: the axis is the direction the normals are
    most perpendicular to (smallest eigenvector of their scatter), the circle a linear
    (Kasa) fit in the plane across it."""
    if len(pts) < 10:
        return None
    axis = np.linalg.eigh(np.einsum("mi,mj->ij", nrm, nrm))[1][:, 0]
    u, v = axis_frame(axis)
    c0 = pts.mean(axis=0)
    x, y = (pts - c0) @ u, (pts - c0) @ v
    circle = circle_kasa(x, y)
    if circle is None:
        return None
    a, b, r = circle
    return np.concatenate([c0 + a * u + b * v, axis, [r]])


def simple_init(simple: str, kind: str, params: np.ndarray, pts: np.ndarray) -> np.ndarray | None:
    """A start for the ``simple`` kind that may replace a shape of ``kind`` on ``pts``: the
    points' plane, or a cone's cylinder of its axis and median radius; None otherwise."""
    if simple == "plane":
        n, c = plane_eigen(pts)
        return np.concatenate([n, [n @ c]])
    if simple == "cylinder" and kind == "cone":
        a = params[3:6]
        v = pts - params[:3]
        h = np.einsum("mi,i->m", v, a)
        rho = np.linalg.norm(v - np.outer(h, a), axis=1)
        return np.concatenate([params[:3], a, [float(np.median(rho))]])
    return None


@dataclass
class Found:
    """A shape found in the scan and its points (mutable: the last refit replaces ``params``)."""

    kind: str | None  # None: a smooth region that one general quadric explains
    params: np.ndarray
    members: np.ndarray  # global point indices


@dataclass
class Context:
    """What every stage after region growing shares: the points, their normals and inlier
    distances, and the thresholds (minimum support ``tau``, radius range, ...)."""

    points: np.ndarray
    normals: np.ndarray
    eps: np.ndarray  # (N,) inlier distance per point, metres
    cos_a: float
    tau: int
    r_min: float
    r_max: float
    p_miss: float
    kinds: tuple[str, ...]
    topo: Topology
    spacing: float
    extent: float
    min_coverage: float = 0.6
    origin: np.ndarray | None = None  # the sensor's position
    subset: int = 2000
    batch: int = 200
    exact_per_round: int = 3


def root_mean_square(r: np.ndarray) -> float:
    """Root mean square of residuals (0 for none)."""
    return float(np.sqrt(np.mean(r * r))) if len(r) else 0.0
