"""No phantom solids: a primitive's solid must be supported by its points.

A fit can be right about a surface and wrong about the solid behind it: a cone of half-angle
80 degrees fitted to a strip of floor is a disc 2 m across, a cylinder of radius 15 cm fitted
to a 3 cm strip of a box face sticks out through the wall behind it. Collision checks block
such solids for nothing. This post-fit stage measures and bounds them.

The **support ratio** of a primitive is the largest, over the principal axes of its
inliers, of its solid's extent (margin not included) divided by the inliers' extent along
the same axis (at least :data:`EXTENT_FLOOR`, so that the thin axis of a plane's
inliers, a few noise widths, is not compared with the slab that stands for the plane).
A primitive with ratio at most :data:`MAX_SUPPORT_RATIO` (2) is kept. Otherwise, in order:

1. a near-flat cone (half-angle at least :data:`FLAT_CONE_DEGREES`), a cylinder, cone,
   sphere or ellipsoid whose inliers a plane explains about as well (the plane's largest
   residual within :data:`PLANE_TOLERANCE` x the curved fit's, or within its noise
   floor) becomes that plane, bounded by its points (a thin strip of a box face, a floor);
2. otherwise the solid is *trimmed*: its ``clip`` half-spaces bound it to the box of the
   inliers' principal extents grown to twice their size (on the side away from the
   sensor, along the line of sight): the part of a pipe the scanner saw, and as deep again
   behind it. The fitted surface (type, radius, axis) stays; collision pieces become the
   clipped solid's polytope (:func:`worldmodel.pieces.clipped_solid`);
3. a solid that trimming cannot make (degenerate inliers) is refused: the primitive is
   dropped and its points are left to the residual obstacles.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FitError, InputError
from ..primitives import Cone, Plane, Primitive, Quadric, Torus

__all__ = ["EXTENT_FLOOR", "FLAT_CONE_DEGREES", "MAX_SUPPORT_RATIO", "principal_frame", "solid_extents",
           "support_ratio", "supported_primitive"]

MAX_SUPPORT_RATIO = 2.0
#: Inlier extents below this (metres) count as this much: the slab a plane stands for.
EXTENT_FLOOR = 0.01
FLAT_CONE_DEGREES = 60.0
PLANE_TOLERANCE = 1.5


def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), axes (3, 3) as columns) of the points' principal directions."""
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    if len(p) < 3:
        return c, np.eye(3)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return c, vt.T


def _support(piece, u: np.ndarray) -> float:
    """max over the piece's solid of x . u (its support function)."""
    from ..pieces import piece_solid_vertices

    p, k = piece.params, piece.kind
    if k == "sphere":
        return float(p["center"] @ u + p["radius"])
    if k == "box":
        return float(p["center"] @ u + np.abs(p["rotation"].T @ u) @ p["half"])
    if k == "cylinder":
        a = p["rotation"][:, 2]
        au = float(a @ u)
        return float(p["center"] @ u + p["radius"] * math.sqrt(max(1 - au * au, 0.0)) + p["half_height"] * abs(au))
    if k == "ellipsoid":
        w = p["rotation"].T @ u
        return float(p["center"] @ u + math.sqrt(float(np.sum((p["radii"] * w) ** 2))))
    if k in ("prism", "polytope", "cone", "torus"):  # a torus sector: the hull it is checked as
        return float((piece_solid_vertices(piece) @ u).max())
    if k == "mesh":
        return float((p["vertices"] @ u).max())
    return math.inf  # a half-space


def solid_extents(prim: Primitive, axes: np.ndarray) -> np.ndarray:
    """(3,) extent (metres) of the primitive's solid (no margin) along each column of ``axes``."""
    from ..pieces import model_pieces

    pieces = model_pieces([prim], margin_metres=0.0)
    out = np.zeros(3)
    for j in range(3):
        u = axes[:, j]
        hi = max((_support(pc, u) for pc in pieces), default=0.0)
        lo = -max((_support(pc, -u) for pc in pieces), default=0.0)
        out[j] = hi - lo
    return out


def support_ratio(prim: Primitive, points: np.ndarray) -> float:
    """The support ratio (module doc) of a primitive and its inlier points.

    Examples
    --------
    >>> import numpy as np
    >>> from worldmodel.primitives import Sphere
    >>> rng = np.random.default_rng(0)
    >>> d = rng.normal(size=(500, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
    >>> round(support_ratio(Sphere(center=[0, 0, 0], radius=1.0), d), 2)   # all of it seen
    1.0
    >>> cap = d[d[:, 2] > 0.9]                                              # a small cap
    >>> support_ratio(Sphere(center=[0, 0, 0], radius=1.0), cap) > 2
    True
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return math.inf
    _, axes = principal_frame(pts)
    seen = np.maximum(np.ptp(pts @ axes, axis=0), EXTENT_FLOOR)
    return float(np.max(solid_extents(prim, axes) / seen))


def _as_plane(prim: Primitive, points: np.ndarray, viewpoint: np.ndarray | None) -> Plane | None:
    """The plane of the points when it explains them about as well as ``prim``."""
    from .plane import fit_plane

    try:
        plane = fit_plane(points, viewpoint=viewpoint, id=prim.id)
    except (FitError, InputError):
        return None
    d_plane = plane.distance(points)
    d_prim = prim.distance(points)
    # the tail, not the rms: a strip of a curved surface is flat within its noise when the
    # plane's worst residual is about the curved fit's
    floor = 3.0 * max(float(prim.rms), 1e-9)
    if float(d_plane.max()) <= max(PLANE_TOLERANCE * float(d_prim.max()), floor):
        return plane.with_fit(inliers=prim.inliers, rms=float(np.sqrt(np.mean(d_plane**2))),
                              max_residual=float(d_plane.max()), quadric_class=None)
    return None


def _trimmed(prim: Primitive, points: np.ndarray, viewpoint: np.ndarray | None = None) -> Primitive | None:
    """The primitive with its solid clipped to the box of twice the inliers' principal
    extents: along each axis the box grows by the inliers' extent, on the side away from the
    sensor (where the solid hides behind what was seen), or half on each side where that is
    unclear. None when the clipped solid would be empty or flat."""
    from ..pieces import clipped_solid

    c, axes = principal_frame(points)
    proj = (points - c) @ axes
    lo, hi = proj.min(axis=0), proj.max(axis=0)
    ext = np.maximum(hi - lo, EXTENT_FLOOR)
    away = np.zeros(3) if viewpoint is None else (c - np.asarray(viewpoint, dtype=np.float64)[:3]) @ axes
    dist = np.linalg.norm(away)
    # an axis within 60 degrees of the line of sight has a hidden side
    side = np.where(np.abs(away) > 0.5 * dist, np.sign(away), 0.0) if dist > 0 else np.zeros(3)
    # a little slack on the sensor's side too: no inlier lies exactly on a clip plane; it
    # comes off the hidden side's growth, so the box is still at most twice the extent
    slack = np.minimum(np.maximum(0.02 * ext, 1e-3), 0.1 * ext)
    lo = lo - np.where(side < 0, ext - slack, np.where(side > 0, slack, ext / 2))
    hi = hi + np.where(side > 0, ext - slack, np.where(side < 0, slack, ext / 2))
    clip = []
    for j in range(3):
        u = axes[:, j]
        clip.append(np.r_[u, c @ u + hi[j]])
        clip.append(np.r_[-u, -(c @ u + lo[j])])
    if prim.clip is not None:
        clip.extend(prim.clip)
    out = prim.with_fit(clip=np.array(clip))
    return out if clipped_solid(out) is not None else None


def supported_primitive(prim: Primitive, points: np.ndarray,
                        viewpoint: np.ndarray | None = None) -> tuple[Primitive | None, float, str]:
    """The primitive the points support (module doc).

    Parameters
    ----------
    prim : Primitive
        A fitted primitive.
    points : (N, 3) float64, metres
        Its inliers.
    viewpoint : (3,) float64, optional
        The sensor position (orients a replacing plane's normal).

    Returns
    -------
    primitive : Primitive or None
        ``prim`` itself, a plane, ``prim`` with ``clip`` set, or None (refused).
    ratio : float
        The support ratio of what is returned (inf when refused).
    action : str
        ``"kept"``, ``"plane"``, ``"trimmed"`` or ``"refused"``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if isinstance(prim, Plane) or prim.source != "fit" or len(pts) < 4:
        return prim, (support_ratio(prim, pts) if len(pts) else math.inf), "kept"
    ratio = support_ratio(prim, pts)
    flat_cone = isinstance(prim, Cone) and math.degrees(prim.half_angle) >= FLAT_CONE_DEGREES
    if ratio <= MAX_SUPPORT_RATIO and not flat_cone:
        return prim, ratio, "kept"
    plane = _as_plane(prim, pts, viewpoint)
    if plane is not None:
        return plane, support_ratio(plane, pts), "plane"
    if flat_cone and ratio <= MAX_SUPPORT_RATIO:
        return prim, ratio, "kept"  # a steep cone the points do bend along: its solid is seen
    if isinstance(prim, Quadric):
        return prim, ratio, "kept"  # a patch mesh: a surface, bounded by its own points
    if isinstance(prim, Torus):
        # a pipe elbow: its sector spans the swept angles its points cover, and the tube
        # behind the side the scanner saw (the ratio's 2 r over at most r) is the pipe's own
        return prim, ratio, "kept"
    trimmed = _trimmed(prim, pts, viewpoint)
    if trimmed is None:
        return None, math.inf, "refused"
    return trimmed, support_ratio(trimmed, pts), "trimmed"
