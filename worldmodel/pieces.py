"""The convex pieces of every primitive: the solids that collision checks, exports and previews share.

A world model is decomposed once, by :func:`model_pieces`, into convex *pieces* (and, for
general quadric patches, triangle meshes). The FCL scene (:mod:`planning.collision.scene`), the compiled
checker (:mod:`planning.collision.fast`) and the exporters all build from these pieces, so every
consumer answers for the same solids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .errors import InputError
from .polygon import convex_polygon_pieces, fill_notches
from .primitives import (
    PLANE_DEPTH,
    Box,
    Cone,
    Convex,
    Cylinder,
    Ellipsoid,
    Plane,
    Primitive,
    Quadric,
    Sphere,
    Torus,
    orthonormal_frame,
)

__all__ = ["CONE_SECTIONS", "TORUS_SECTIONS", "TORUS_SECTOR", "Piece", "cached_model_pieces", "clipped_solid",
           "hull_mesh", "icosahedron_vertices", "model_pieces", "piece_solid_vertices", "pieces_from_arrays",
           "pieces_to_arrays", "plane_frame", "primitive_margin", "torus_pieces", "vertex_normals"]

# Sides of the polygon that stands for a cone's circular rims in FCL (circumscribed, so the
# FCL solid contains the true frustum; the excess is r * (1/cos(pi/N) - 1) = 0.12 % of r).
CONE_SECTIONS = 64
# Sides of the polygons that stand for curved solids cut by a primitive's ``clip`` (circumscribed).
TRIM_SECTIONS = 48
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
        The inflation the piece must be given (its primitive's certified margin, or the
        override of :func:`model_pieces`): the fast checker
        subtracts it from the exact distance (a rounded Minkowski sum); FCL, which has no
        rounded shapes, grows sizes and radii (a superset of that sum, see
        :func:`fcl_geometry`).
    params : dict
        The fields listed under ``kind``, as float64 arrays or floats.
    source : str
        Its primitive's ``source``: ``"fit"`` or ``"residual"`` (an obstacle covering
        points no fitted surface explains; previews colour them apart).
    """

    kind: str
    primitive_id: int
    margin: float
    params: dict[str, Any] = field(default_factory=dict)
    source: str = "fit"


def plane_frame(plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), rotation (3, 3)) of a plane: third column = normal, origin on the plane."""
    r = orthonormal_frame(plane.normal)
    return plane.normal * plane.offset, r


def model_pieces(model_or_primitives: Any, margin: float | None = None, plane_thickness: float = PLANE_DEPTH,
                 quadric_sections: int | None = None, *, margin_metres: float | None = None,
                 residual: bool = True) -> list[Piece]:
    """Decompose a world model into :class:`Piece` solids.

    Every consumer (FCL scenes, the compiled checker, exporters, previews) calls this with
    the same margin choice, so they all answer for the same solids. The choices:

    - default (``margin=None``, ``margin_metres=None``): each primitive's own certified
      ``margin`` (metres, written by the build; see :mod:`worldmodel.fit.margins`), 0 where
      the model states none (models written before margins existed);
    - ``margin=k``: each fitted primitive inflated by ``k x its rms`` (the older rule; ``0``
      gives the bare fitted surfaces); residual obstacles (``source == "residual"``) keep
      their own margin, since they have no fitted surface whose rms could scale;
    - ``margin_metres=x``: every primitive inflated by ``x`` metres.

    Parameters
    ----------
    model_or_primitives : WorldModel or sequence of Primitive
    margin : float, optional
        Inflation in units of each primitive's rms (see above).
    plane_thickness : float, metres
        A bounded plane becomes the prism of its extent polygon this thick, on the back
        side of its normal (the side the scanner did not see).
    quadric_sections : int, optional
        Grid resolution of the patch mesh of a general quadric (its ``to_mesh`` default).
    margin_metres : float, optional
        One inflation for every primitive, metres (excludes ``margin``).
    residual : bool
        Include the residual obstacles (False: the fitted surfaces only, the "bare" model).

    Returns
    -------
    list of Piece

    Examples
    --------
    >>> from worldmodel.primitives import Sphere
    >>> s = Sphere(id=0, rms=0.001, margin=0.004, center=[0, 0, 0], radius=1.0)
    >>> [p.margin for p in model_pieces([s])], [p.margin for p in model_pieces([s], margin=3)]
    ([0.004], [0.003])
    """
    prims = getattr(model_or_primitives, "primitives", model_or_primitives)
    if margin is not None and margin_metres is not None:
        raise InputError("give either margin (rms units) or margin_metres, not both")
    if margin is not None and not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"margin must be a non-negative number of rms, got {margin}")
    if margin_metres is not None and not (math.isfinite(margin_metres) and margin_metres >= 0):
        raise InputError(f"margin_metres must be a non-negative number of metres, got {margin_metres}")
    if not (math.isfinite(plane_thickness) and plane_thickness > 0):
        raise InputError(f"plane_thickness must be positive, got {plane_thickness}")
    out: list[Piece] = []
    for prim in prims:
        if prim.source == "residual" and not residual:
            continue
        pieces = _primitive_pieces(prim, primitive_margin(prim, margin, margin_metres), plane_thickness,
                                   quadric_sections)
        if prim.source != "fit":
            pieces = [replace(pc, source=prim.source) for pc in pieces]
        out.extend(pieces)
    return out


def primitive_margin(prim: Primitive, margin: float | None = None, margin_metres: float | None = None) -> float:
    """The inflation (metres) :func:`model_pieces` gives ``prim`` for a margin choice."""
    if margin_metres is not None:
        return float(margin_metres)
    if margin is None or prim.source == "residual":
        return float(prim.margin or 0.0)
    return float(margin) * float(prim.rms)


def _primitive_pieces(prim: Primitive, m: float, thickness: float, sections: int | None) -> list[Piece]:
    pid = prim.id
    if prim.clip is not None and isinstance(prim, (Cylinder, Cone, Sphere, Ellipsoid)):
        solid = clipped_solid(prim)
        if solid is not None:  # the part of the solid its points support
            return [Piece("polytope", pid, m, {"vertices": solid[0], "faces": solid[1]})]
    if isinstance(prim, Plane):
        origin, rot = plane_frame(prim)
        if len(prim.polygon) < 3:
            # no extent: the plane is unbounded; its solid is the half-space behind it
            return [Piece("halfspace", pid, m, {"normal": prim.normal.copy(), "offset": prim.offset})]
        local = (prim.polygon - origin) @ rot[:, :2]
        # Notches no deeper than the margin lie inside the inflated prism already: filling
        # them splits a scan's ragged outline into far fewer convex prisms (cheaper checks).
        return [Piece("prism", pid, m, {"origin": origin, "rotation": rot, "polygon": poly,
                                         "thickness": float(thickness)})
                for poly in convex_polygon_pieces(fill_notches(local, m))]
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
    raise TypeError(f"primitive {pid}: unsupported type {type(prim).__name__}")


def _solid_halfspaces(prim: Primitive) -> np.ndarray | None:
    """(K, 4) half-spaces ``a . x + b <= 0`` of a circumscribed polytope of the solid."""
    if isinstance(prim, Cylinder):
        n = TRIM_SECTIONS
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ring = np.column_stack([np.cos(ang), np.sin(ang)]) * prim.radius / math.cos(math.pi / n)
        frame = orthonormal_frame(prim.axis)
        v = np.vstack([prim.center + ring @ frame[:, :2].T + s * prim.height / 2 * prim.axis for s in (-1, 1)])
    elif isinstance(prim, Cone):
        [piece] = _primitive_pieces(replace(prim, clip=None), 0.0, 0.01, None)
        v = piece_solid_vertices(piece, sections=TRIM_SECTIONS)
    elif isinstance(prim, Sphere):
        v = prim.center + _dense_sphere(prim.radius)
    elif isinstance(prim, Ellipsoid):
        v = prim.center + (_dense_sphere(1.0) * prim.radii) @ prim.rotation.T
    else:
        return None
    hv, hf = hull_mesh(v)
    a, b, c = hv[hf[:, 0]], hv[hf[:, 1]], hv[hf[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.column_stack([n, -np.einsum("ij,ij->i", n, a)])


def _dense_sphere(radius: float) -> np.ndarray:
    """Vertices of a polytope that contains the sphere (a Fibonacci sphere, scaled out by
    its worst gap)."""
    n = 400
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = math.pi * (1 + 5**0.5) * i
    v = np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])
    # the facets of a hull of n even points sag at most about 2 / n of the radius
    return v * radius * (1 + 4.0 / n)


def _solid_ball(prim: Primitive) -> tuple[np.ndarray, float]:
    """A centre inside the primitive's unclipped solid and a radius about it that holds the
    whole solid (a cone's mid-axis point and its far rim's distance)."""
    if isinstance(prim, Cone):
        near, far = (float(v) for v in prim.range)
        centre = prim.apex + prim.axis * (0.5 * (near + far))
        return centre, float(np.hypot(0.5 * (far - near), far * math.tan(prim.half_angle)))
    if isinstance(prim, Cylinder):
        return np.asarray(prim.center, dtype=np.float64), float(np.hypot(prim.radius, 0.5 * prim.height))
    if isinstance(prim, Ellipsoid):
        return np.asarray(prim.center, dtype=np.float64), float(np.max(prim.radii))
    return np.asarray(prim.center, dtype=np.float64), float(prim.radius)


#: Candidate interior points per axis of the lattice :func:`_interior_point` searches.
_LATTICE = 13


def _interior_point(halfspaces: np.ndarray, centre: np.ndarray, reach: float) -> np.ndarray | None:
    """A point strictly inside ``A x + b <= 0`` (rows ``[A, b]``), well away from every plane.

    Of a lattice of points over the cube ``centre +- reach`` (which holds the solid), the one
    farthest inside every half-space: an approximate Chebyshev centre, which is all
    ``HalfspaceIntersection`` needs. When no lattice point is inside (a sliver), the exact
    Chebyshev centre by linear programming decides; scipy.optimize is imported only then (it
    costs 0.4 s to import, more than all of a model's clipped solids together).
    """
    norm = np.linalg.norm(halfspaces[:, :3], axis=1)
    a, b = halfspaces[:, :3] / norm[:, None], halfspaces[:, 3] / norm
    t = np.linspace(-1.0, 1.0, _LATTICE) * reach * 1.05
    grid = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3) + centre
    depth = -np.max(grid @ a.T + b, axis=1)
    best = int(np.argmax(depth))
    if depth[best] > 1e-6 * reach:
        return grid[best]
    from scipy.optimize import linprog

    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.column_stack([a, np.ones(len(a))]), b_ub=-b,
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if not res.success or res.x[3] <= 1e-9:
        return None
    return res.x[:3]


def _clipped_solid_uncached(prim: Primitive) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, outward faces) of a curved primitive's solid cut by its ``clip`` half-spaces.

    The solid is first replaced by a circumscribed polytope (:data:`TRIM_SECTIONS`-gon rims
    for cylinders and cones, a 400-point Fibonacci hull scaled out for spheres and
    ellipsoids), so the result contains the true clipped solid. None when the intersection
    is empty or flat, or the type has no closed solid.
    """
    from scipy.spatial import HalfspaceIntersection, QhullError

    hs = _solid_halfspaces(prim)
    if hs is None or prim.clip is None:
        return None
    box = np.column_stack([prim.clip[:, :3], -prim.clip[:, 3]])
    allhs = np.vstack([hs, box])
    inside = _interior_point(allhs, *_solid_ball(prim))
    if inside is None:
        return None
    try:
        verts = HalfspaceIntersection(allhs, inside).intersections
        verts = verts[np.all(np.isfinite(verts), axis=1)]
        # a vertex where more than three planes meet comes out once per triple, a few ulps
        # apart: one copy each, or the hull gets sliver faces and its mesh leaks on export
        tol = 1e-9 * max(float(np.abs(verts).max(initial=0.0)), 1.0)
        _, first = np.unique(np.round(verts / tol), axis=0, return_index=True)
        verts = verts[np.sort(first)]
        if len(verts) < 4:
            return None
        v, f = hull_mesh(verts)
    except (QhullError, ValueError):
        return None
    return (v, f) if len(v) >= 4 and len(f) >= 4 else None


#: The fit asks for one primitive's clipped solid up to three times (support's trim test,
#: its support ratio, the coverage test), 5-40 ms each (Qhull's half-space intersection
#: and hull of up to 800 planes): the last few geometries' solids are kept.
_CLIPPED_CACHE_SIZE = 64
_clipped_cache: dict = {}

#: Fields that do not enter a solid: what the fit says about it, not its geometry.
_NOT_GEOMETRY = frozenset({"id", "inliers", "rms", "max_residual", "quadric_class", "margin", "source"})


def _geometry_key(prim: Primitive) -> tuple:
    """Every geometry field of ``prim`` by its exact bits (arrays by dtype, shape and bytes)."""
    key: list = [type(prim).__name__]
    for f in fields(prim):
        if f.name in _NOT_GEOMETRY:
            continue
        v = getattr(prim, f.name)
        if isinstance(v, np.ndarray):
            key.append((f.name, v.dtype.str, v.shape, v.tobytes()))
        elif isinstance(v, float):
            key.append((f.name, "f", float(v).hex()))
        else:
            key.append((f.name, repr(v)))
    return tuple(key)


def clipped_solid(prim: Primitive) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, outward faces) of a curved primitive's solid cut by its ``clip``
    half-spaces (:func:`_clipped_solid_uncached`), remembered for the last
    :data:`_CLIPPED_CACHE_SIZE` geometries; every call gets its own copies of the arrays.
    None when the intersection is empty or flat, or the type has no closed solid."""
    key = _geometry_key(prim)
    if key in _clipped_cache:
        out = _clipped_cache.pop(key)
    else:
        out = _clipped_solid_uncached(prim)
        if len(_clipped_cache) >= _CLIPPED_CACHE_SIZE:
            _clipped_cache.pop(next(iter(_clipped_cache)))
    _clipped_cache[key] = out  # most recent last
    return None if out is None else (out[0].copy(), out[1].copy())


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


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals (V, 3) of a triangle mesh's vertices: the area-weighted sum of their faces'
    normals (zero where a vertex has no face). The offset sheets of a quadric patch's margin
    (FCL, exports) move along them.

    Examples
    --------
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    >>> vertex_normals(v, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 1.0]
    """
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, f[:, c], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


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


# ---- the on-disk cache of a model's pieces ------------------------------------------------

# The code whose source decides the pieces (worldmodel.cache.source_digest) and the libraries
# it calls (qhull through scipy.spatial, trimesh for quadric patches).
_PIECE_CODE = ("worldmodel.pieces", "worldmodel.primitives", "worldmodel.polygon", "worldmodel.quadric",
               "worldmodel.quadric_mesh", "worldmodel.solids", "worldmodel.errors")
_PIECE_LIBRARIES = ("numpy", "scipy", "trimesh")


def cached_model_pieces(model_or_primitives: Any, margin: float | None = None, plane_thickness: float = PLANE_DEPTH,
                        quadric_sections: int | None = None, *, margin_metres: float | None = None,
                        residual: bool = True) -> list[Piece]:
    """:func:`model_pieces`, through the on-disk cache (:mod:`worldmodel.cache`).

    The entry's key is a digest of every primitive's fields (type, arrays' bytes), the
    arguments, the source of the modules that build pieces and the versions of numpy, scipy
    and trimesh, so a hit is the list :func:`model_pieces` would build now, bit for bit: a
    plan on a model already seen skips the clipped solids' half-space intersections and
    convex hulls (and importing ``scipy.spatial`` for them). Without a cache
    (``WORLDMODEL_CACHE=off``) or for values it cannot store, this is :func:`model_pieces`.

    Examples
    --------
    >>> import os, tempfile
    >>> from worldmodel.primitives import Sphere
    >>> os.environ["WORLDMODEL_CACHE"] = tempfile.mkdtemp()
    >>> s = Sphere(id=0, rms=0.001, margin=0.004, center=[0, 0, 0], radius=1.0)
    >>> first, again = cached_model_pieces([s]), cached_model_pieces([s])  # built, then read
    >>> again[0].kind, again[0].params["radius"] == first[0].params["radius"]
    ('sphere', True)
    >>> del os.environ["WORLDMODEL_CACHE"]
    """
    from . import cache

    def build() -> list[Piece]:
        return model_pieces(model_or_primitives, margin, plane_thickness, quadric_sections,
                            margin_metres=margin_metres, residual=residual)

    if cache.cache_dir() is None:
        return build()
    prims = list(getattr(model_or_primitives, "primitives", model_or_primitives))
    try:
        key = cache.Digest().update(cache.source_digest(*_PIECE_CODE), cache.library_digest(*_PIECE_LIBRARIES),
                                    "model_pieces", margin, plane_thickness, quadric_sections, margin_metres,
                                    residual, prims).hexdigest()
    except TypeError:  # a field the digest cannot read: no cache
        return build()
    hit = cache.load("pieces", key)
    if hit is not None:
        try:
            return pieces_from_arrays(hit)
        except (ValueError, KeyError, TypeError, IndexError):
            pass  # unreadable entry: build, and overwrite it
    pieces = build()
    try:
        arrays = pieces_to_arrays(pieces)
    except TypeError:
        return pieces
    cache.store("pieces", key, arrays)
    return pieces


def _encode_value(v: Any, buffers: dict[str, list[np.ndarray]], sizes: dict[str, int]) -> list:
    if type(v) is float:
        return ["f", v]
    if type(v) is bool:
        return ["b", v]
    if type(v) is int:
        return ["i", v]
    if type(v) is str:
        return ["u", v]
    if isinstance(v, np.generic) and not isinstance(v, np.object_):
        return ["s", v.dtype.str, v.tobytes().hex()]
    if isinstance(v, np.ndarray) and not v.dtype.hasobject:
        code = v.dtype.str
        flat = np.ascontiguousarray(v).reshape(-1)
        offset = sizes.get(code, 0)
        buffers.setdefault(code, []).append(flat)
        sizes[code] = offset + flat.size
        return ["a", code, list(v.shape), offset]
    raise TypeError(f"piece parameter of type {type(v).__name__} is not cached")


def pieces_to_arrays(pieces: list[Piece]) -> dict[str, np.ndarray]:
    """Pieces as plain arrays (one buffer per dtype and a JSON index), exactly: floats
    keep their bits, arrays their dtype and shape, numpy scalars their type.

    Raises
    ------
    TypeError
        A parameter of a type the format does not hold.

    Examples
    --------
    >>> from worldmodel.primitives import Sphere
    >>> pcs = model_pieces([Sphere(id=3, rms=0.001, center=[0, 1, 2], radius=0.5)])
    >>> back = pieces_from_arrays(pieces_to_arrays(pcs))
    >>> back[0].primitive_id, back[0].params["center"].tolist(), back[0].params["radius"]
    (3, [0.0, 1.0, 2.0], 0.5)
    """
    import json

    buffers: dict[str, list[np.ndarray]] = {}
    sizes: dict[str, int] = {}
    index = []
    for pc in pieces:
        params = [[name, _encode_value(v, buffers, sizes)] for name, v in pc.params.items()]
        index.append([pc.kind, _encode_value(pc.primitive_id, buffers, sizes),
                      _encode_value(pc.margin, buffers, sizes), pc.source, params])
    out = {"index": np.frombuffer(json.dumps(index).encode(), dtype=np.uint8)}
    codes = sorted(buffers)
    for n, code in enumerate(codes):
        out[f"buffer{n}"] = np.concatenate(buffers[code]) if buffers[code] else np.zeros(0, dtype=code)
    out["dtypes"] = np.frombuffer(json.dumps(codes).encode(), dtype=np.uint8)
    return out


def pieces_from_arrays(arrays: dict[str, np.ndarray]) -> list[Piece]:
    """The pieces :func:`pieces_to_arrays` stored (every array a fresh copy)."""
    import json

    codes = json.loads(bytes(arrays["dtypes"]).decode())
    buffers = {code: arrays[f"buffer{n}"] for n, code in enumerate(codes)}
    for code, buf in buffers.items():
        if buf.dtype.str != code:
            raise ValueError(f"buffer of dtype {buf.dtype.str}, index says {code}")

    def decode(e: list) -> Any:
        tag = e[0]
        if tag in ("f", "b", "i", "u"):
            return {"f": float, "b": bool, "i": int, "u": str}[tag](e[1])
        if tag == "s":
            return np.frombuffer(bytes.fromhex(e[2]), dtype=np.dtype(e[1]))[0]
        if tag == "a":
            shape, offset = tuple(int(s) for s in e[2]), int(e[3])
            size = math.prod(shape)
            buf = buffers[e[1]]
            if offset + size > len(buf):
                raise ValueError("piece array beyond its buffer")
            return buf[offset:offset + size].reshape(shape).copy()
        raise ValueError(f"unknown tag {tag!r}")

    return [Piece(kind, decode(pid), decode(margin), {name: decode(v) for name, v in params}, source)
            for kind, pid, margin, source, params in json.loads(bytes(arrays["index"]).decode())]

