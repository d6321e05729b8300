"""The convex pieces of every primitive: the solids that collision checks, exports and previews share.

A world model is decomposed once, by :func:`model_pieces`, into convex *pieces* (and, for
general quadric patches, triangle meshes). The FCL scene (:mod:`planning.scene`), the compiled
checker (:mod:`planning.checker`) and the exporters all build from these pieces, so every
consumer answers for the same solids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .polygon import convex_polygon_pieces
from .primitives import Box, Cone, Convex, Cylinder, Ellipsoid, Plane, Primitive, Quadric, Sphere, Torus, orthonormal_frame

__all__ = ["CONE_SECTIONS", "TORUS_SECTIONS", "TORUS_SECTOR", "Piece", "hull_mesh", "icosahedron_vertices", "model_pieces", "piece_solid_vertices", "plane_frame"]

# Sides of the polygon that stands for a cone's circular rims in FCL (circumscribed, so the
# FCL solid contains the true frustum; the excess is r * (1/cos(pi/N) - 1) = 0.12 % of r).
CONE_SECTIONS = 64
# A torus (pipe elbow) is not convex: it becomes sectors of at most TORUS_SECTOR radians, each
# the hull of its end sections (polygons of TORUS_SECTIONS sides circumscribing the tube
# circle, excess r * (1/cos(pi/N) - 1) = 0.5 % of r) and of their mid-sector copies pushed
# out to the tangents' intersection (1/cos(half the sector)), so each hull contains its
# sector of the swept tube.
TORUS_SECTIONS = 32
TORUS_SECTOR = math.pi / 12


@dataclass(frozen=True)
class Piece:
    """One solid of a model, in the form both FCL and the fast checker build from.

    Attributes
    ----------
    kind : str
        ``"sphere"`` (``center``, ``radius``), ``"box"`` (``center``, ``rotation``, ``half``),
        ``"cylinder"`` (``center``, ``rotation`` with the axis as third column, ``radius``,
        ``half_height``), ``"ellipsoid"`` (``center``, ``rotation``, ``radii``), ``"cone"``
        (``apex``, ``rotation`` with the axis as third column, ``half_angle``, ``near``,
        ``far``: the solid frustum), ``"torus"`` (``center``, ``rotation`` = torus frame with the
        axis as third column, ``major_radius``, ``minor_radius``, ``start``, ``end``: one
        sector, the points within ``minor_radius`` of the arc of tube centres from ``start``
        to ``end``, with ``vertices``, ``faces``: a convex polytope containing that sector
        bar its rounded ends, which are sphere pieces of their own), ``"prism"`` (``origin``, ``rotation`` = plane frame
        with the normal as third column, ``polygon`` (K, 2) convex CCW, ``thickness``: the
        solid ``polygon x [-thickness, 0]`` along the normal), ``"polytope"``
        (``vertices`` (V, 3), ``faces`` (F, 3) outward), ``"halfspace"`` (``normal``,
        ``offset``: ``normal . x <= offset``), ``"mesh"`` (``vertices``, ``faces``: a
        surface, not a solid, as FCL treats a BVH).
    primitive_id : int
        The id of the primitive it comes from.
    margin : float, metres
        The inflation the piece must be given (k x rms of its primitive): the fast checker
        subtracts it from the exact distance (a rounded Minkowski sum); FCL, which has no
        rounded shapes, grows sizes and radii (a superset of that sum, see
        :func:`fcl_geometry`).
    params : dict
        The fields listed under ``kind``, as float64 arrays or floats.
    """

    kind: str
    primitive_id: int
    margin: float
    params: dict[str, Any] = field(default_factory=dict)


def plane_frame(plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), rotation (3, 3)) of a plane: third column = normal, origin on the plane."""
    r = orthonormal_frame(plane.normal)
    return plane.normal * plane.offset, r


def model_pieces(model_or_primitives: Any, margin: float = 0.0, plane_thickness: float = 0.01,
                 quadric_sections: int | None = None) -> list[Piece]:
    """Decompose a world model into :class:`Piece` solids.

    Parameters
    ----------
    model_or_primitives : WorldModel or sequence of Primitive
    margin : float
        Inflate each primitive by ``margin x its rms`` (metres); 0 for the fitted surfaces.
    plane_thickness : float, metres
        A bounded plane becomes the prism of its extent polygon this thick, on the back
        side of its normal (the side the scanner did not see).
    quadric_sections : int, optional
        Grid resolution of the patch mesh of a general quadric (its ``to_mesh`` default).

    Returns
    -------
    list of Piece
    """
    prims = getattr(model_or_primitives, "primitives", model_or_primitives)
    if not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"margin must be a non-negative number of rms, got {margin}")
    if not (math.isfinite(plane_thickness) and plane_thickness > 0):
        raise InputError(f"plane_thickness must be positive, got {plane_thickness}")
    out: list[Piece] = []
    for prim in prims:
        m = float(margin) * float(prim.rms)
        out.extend(_primitive_pieces(prim, m, plane_thickness, quadric_sections))
    return out


def _primitive_pieces(prim: Primitive, m: float, thickness: float, sections: int | None) -> list[Piece]:
    pid = prim.id
    if isinstance(prim, Plane):
        origin, rot = plane_frame(prim)
        if len(prim.polygon) < 3:
            # no extent: the plane is unbounded; its solid is the half-space behind it
            return [Piece("halfspace", pid, m, {"normal": prim.normal.copy(), "offset": prim.offset})]
        local = (prim.polygon - origin) @ rot[:, :2]
        return [Piece("prism", pid, m, {"origin": origin, "rotation": rot, "polygon": poly,
                                         "thickness": float(thickness)})
                for poly in convex_polygon_pieces(local)]
    if isinstance(prim, Box):
        return [Piece("box", pid, m, {"center": prim.center.copy(), "rotation": prim.rotation.copy(),
                                       "half": prim.size / 2})]
    if isinstance(prim, Cylinder):
        return [Piece("cylinder", pid, m, {"center": prim.center.copy(), "rotation": orthonormal_frame(prim.axis),
                                            "radius": prim.radius, "half_height": prim.height / 2})]
    if isinstance(prim, Sphere):
        return [Piece("sphere", pid, m, {"center": prim.center.copy(), "radius": prim.radius})]
    if isinstance(prim, Ellipsoid):
        return [Piece("ellipsoid", pid, m, {"center": prim.center.copy(), "rotation": prim.rotation.copy(),
                                             "radii": prim.radii.copy()})]
    if isinstance(prim, Cone):
        return [Piece("cone", pid, m, {"apex": prim.apex.copy(), "rotation": orthonormal_frame(prim.axis),
                                        "half_angle": prim.half_angle, "near": float(prim.range[0]),
                                        "far": float(prim.range[1])})]
    if isinstance(prim, Torus):
        return torus_pieces(prim, m)
    if isinstance(prim, Convex):
        v, f = hull_mesh(prim.vertices)
        return [Piece("polytope", pid, m, {"vertices": v, "faces": f})]
    if isinstance(prim, Quadric):
        mesh = prim.to_mesh() if sections is None else prim.to_mesh(sections)
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        if len(f) == 0:
            return []
        return [Piece("mesh", pid, m, {"vertices": v, "faces": f})]
    raise InputError(f"primitive {pid}: unsupported type {type(prim).__name__}")


def torus_pieces(prim: Torus, m: float = 0.0) -> list[Piece]:
    """A torus's sectors (``"torus"`` pieces) and, when it does not close, the spheres of its
    rounded ends: their union is the primitive's solid (see :class:`~worldmodel.primitives.Torus`).
    """
    a0, a1 = prim.span
    rot = prim.frame()
    big, small = prim.major_radius, prim.minor_radius
    n = max(1, int(math.ceil((a1 - a0) / TORUS_SECTOR - 1e-9)))
    edges = np.linspace(a0, a1, n + 1)
    psi = np.linspace(0, 2 * np.pi, TORUS_SECTIONS, endpoint=False)
    ring_r = small / math.cos(math.pi / TORUS_SECTIONS)
    rho = big + ring_r * np.cos(psi)
    z = ring_r * np.sin(psi)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        rings = []
        for ang, scale in ((lo, 1.0), (hi, 1.0), (mid, 1.0 / math.cos(half))):
            rings.append(np.column_stack([scale * rho * math.cos(ang), scale * rho * math.sin(ang), z]))
        v, f = hull_mesh(np.vstack(rings) @ rot.T + prim.center)
        out.append(Piece("torus", prim.id, m, {"center": prim.center.copy(), "rotation": rot, "major_radius": big,
                                               "minor_radius": small, "start": float(lo), "end": float(hi),
                                               "vertices": v, "faces": f}))
    if a1 - a0 < 2 * math.pi - 1e-9:
        for ang in (a0, a1):
            c = prim.center + rot @ np.array([big * math.cos(ang), big * math.sin(ang), 0.0])
            out.append(Piece("sphere", prim.id, m, {"center": c, "radius": small}))
    return out


def hull_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull (vertices, outward triangles) of points; degenerate sets are joggled."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=np.float64)
    try:
        h = ConvexHull(pts)
    except QhullError:
        h = ConvexHull(pts, qhull_options="QJ")
    used = np.unique(h.simplices)
    remap = -np.ones(len(pts), np.int64)
    remap[used] = np.arange(len(used))
    v = pts[used]
    f = remap[h.simplices]
    # orient outward: the centroid is inside a convex hull
    c = v.mean(axis=0)
    a, b, d = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, d - a), a - c) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def piece_solid_vertices(piece: Piece, sections: int = CONE_SECTIONS) -> np.ndarray:
    """Vertices (V, 3) of a polyhedral piece (prism, polytope, cone frustum) in world frame.

    The cone's rims are circumscribed polygons, so the hull contains the true frustum.
    """
    p = piece.params
    if piece.kind == "prism":
        poly = p["polygon"]
        rot, origin = p["rotation"], p["origin"]
        top = origin + poly @ rot[:, :2].T
        bottom = top - p["thickness"] * rot[:, 2]
        return np.vstack([top, bottom])
    if piece.kind in ("polytope", "torus"):
        return p["vertices"]
    if piece.kind == "cone":
        tan = math.tan(p["half_angle"])
        ang = np.linspace(0, 2 * np.pi, sections, endpoint=False)
        ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(sections)]) / math.cos(math.pi / sections)
        rings = [ring * (h * tan) + np.array([0.0, 0.0, h]) for h in (p["near"], p["far"])]
        if p["near"] <= 0:
            rings[0] = np.zeros((1, 3))
        local = np.vstack(rings)
        return local @ p["rotation"].T + p["apex"]
    raise ValueError(f"piece kind {piece.kind!r} is not polyhedral")


def icosahedron_vertices(radius: float) -> np.ndarray:
    """Vertices of an icosahedron whose INSCRIBED sphere has ``radius``."""
    g = (1 + math.sqrt(5)) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    v /= np.linalg.norm(v[0])
    inradius = 0.7946544722917661  # of the unit-circumradius icosahedron
    return v * (radius / inradius)
