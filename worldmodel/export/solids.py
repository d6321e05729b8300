"""The solids every exporter writes: the model's collision pieces, inflated as FCL inflates them.

:func:`export_solids` turns the :class:`~worldmodel.pieces.Piece` list of
:func:`~worldmodel.pieces.model_pieces` into :class:`Solid` records with a pose and sizes,
applying each piece's margin exactly as the FCL scene does (``planning.collision.fclgeometry.fcl_geometry``):
sphere radius + m; box half sizes + m; cylinder radius + m and half height + m; ellipsoid
semi-axes + m; polyhedra (plane prisms, convex hulls, cone frusta, torus sectors) as the hull of their
vertices each grown by the icosahedron that circumscribes the m-ball; half-space offset + m.
So an exported world blocks what the planner avoids.

Two piece kinds have no exact counterpart in most formats, and are turned into solids here:

- ``"halfspace"`` (a plane without extent) stays a half-space for formats that have one;
  :func:`halfspace_box` gives the box of side ``2 x half`` behind the plane that the others write.
- ``"mesh"`` (a general quadric patch, a surface) becomes a ``"patch"`` solid: the slab
  between the patch's two offset sheets at +-h along the vertex normals, h = the margin (FCL
  holds those two sheets) or, with no margin, half the plane thickness (the thickness a
  plane's prism gets). :func:`patch_slab_mesh` is its closed surface, :func:`patch_convex_pieces`
  its convex parts (one per triangle) for the formats that collide meshes as convex hulls.

Smooth shapes that a format lacks become meshes from :func:`solid_mesh`, always
*circumscribed* (the polytope contains the true shape), as FCL's cone is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..pieces import Piece, hull_mesh, icosahedron_vertices, model_pieces, piece_solid_vertices, vertex_normals
from ..primitives import PLANE_DEPTH

__all__ = ["PRIMITIVE_COLORS", "RESIDUAL_COLOR", "Solid", "export_solids", "fmt", "halfspace_box",
           "patch_convex_pieces", "patch_slab_mesh", "quat_wxyz_from_matrix", "rpy_from_matrix", "scene_bounds",
           "solid_mesh"]

# Display colours (linear RGBA in [0, 1]) by primitive type; residual obstacles are grey.
PRIMITIVE_COLORS: dict[str, tuple[float, float, float, float]] = {
    "plane": (0.62, 0.66, 0.72, 1.0),
    "box": (0.85, 0.55, 0.25, 1.0),
    "cylinder": (0.25, 0.55, 0.85, 1.0),
    "sphere": (0.85, 0.30, 0.30, 1.0),
    "ellipsoid": (0.65, 0.35, 0.80, 1.0),
    "cone": (0.95, 0.80, 0.25, 1.0),
    "convex": (0.35, 0.75, 0.45, 1.0),
    "quadric": (0.30, 0.75, 0.75, 1.0),
    "torus": (0.20, 0.45, 0.75, 1.0),
}
RESIDUAL_COLOR = (0.45, 0.45, 0.45, 1.0)
# Tessellation of smooth shapes that a format has no native form for.
SPHERE_SUBDIVISIONS = 3
CYLINDER_SECTIONS = 96
# A half-space is written, where a format has none, as a cube this many times the model's
# size (and at least HALFSPACE_MIN_HALF m half-side) behind its plane.
HALFSPACE_SCALE = 10.0
HALFSPACE_MIN_HALF = 50.0


@dataclass(frozen=True)
class Solid:
    """One exported solid: a collision piece with its margin applied.

    Attributes
    ----------
    name : str
        ``"{type}_{id}_{k}"``: primitive type and id, and the piece's index in the primitive.
    primitive_id : int
    primitive_type : str
        ``"plane"``, ``"cylinder"``, ... (the primitive's JSON type).
    source : str
        ``"fit"`` or ``"residual"``.
    kind : str
        ``"sphere"`` (``radius``), ``"box"`` (``half`` (3,)), ``"cylinder"`` (``radius``,
        ``half_height``, along local z), ``"ellipsoid"`` (``radii`` (3,)), ``"convex"``
        (``vertices`` (V, 3) in the solid's frame, ``faces`` (F, 3) outward), ``"halfspace"``
        (``normal``, ``offset``: ``normal . x <= offset``, world frame), ``"patch"``
        (``vertices``, ``faces``: the surface in the solid's frame, ``half_thickness``, ``margin``).
    rotation : (3, 3) float64
        World-from-solid rotation (columns = the solid's axes; a proper rotation).
    translation : (3,) float64, metres
        World position of the solid's origin (its centre; the centroid of a convex hull).
    color : (4,) float
        RGBA in [0, 1].
    params : dict
        The sizes listed under ``kind``.
    """

    name: str
    primitive_id: int
    primitive_type: str
    source: str
    kind: str
    rotation: np.ndarray
    translation: np.ndarray
    color: tuple[float, float, float, float]
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def primitive_name(self) -> str:
        """``"{type}_{id}"``: the name of the primitive's body, link or node."""
        return f"{self.primitive_type}_{self.primitive_id}"

    @property
    def transform(self) -> np.ndarray:
        """(4, 4) world-from-solid homogeneous transform."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.translation
        return t


def export_solids(model: Any, margin: float | None = None, plane_thickness: float = PLANE_DEPTH) -> list[Solid]:
    """The solids of a world model, as every exporter writes them.

    Parameters
    ----------
    model : WorldModel or sequence of Primitive
    margin : float, optional
        Passed to :func:`~worldmodel.pieces.model_pieces` as its ``margin``; None keeps
        that function's default (the margins the planner uses by default).
    plane_thickness : float, metres
        Thickness of a bounded plane's prism, behind its normal.

    Returns
    -------
    list of Solid
        In model order; empty when the model has no primitives.

    Raises
    ------
    InputError
        A model with no primitives (nothing to export), or bad margin / thickness.

    Examples
    --------
    >>> from worldmodel.primitives import Sphere
    >>> s = export_solids([Sphere(id=0, center=[0, 0, 1], radius=0.5)])
    >>> s[0].name, s[0].kind, s[0].params["radius"]
    ('sphere_0_0', 'sphere', 0.5)
    """
    prims = list(getattr(model, "primitives", model))
    if not prims:
        raise InputError("the model has no primitives: nothing to export")
    kwargs: dict[str, Any] = {"plane_thickness": plane_thickness}
    if margin is not None:
        kwargs["margin"] = margin
    pieces = model_pieces(prims, **kwargs)
    by_id = {p.id: p for p in prims}
    counts: dict[int, int] = {}
    out = []
    for piece in pieces:
        prim = by_id[piece.primitive_id]
        k = counts.get(piece.primitive_id, 0)
        counts[piece.primitive_id] = k + 1
        source = getattr(prim, "source", "fit") or "fit"
        color = RESIDUAL_COLOR if source == "residual" else PRIMITIVE_COLORS.get(prim.type, RESIDUAL_COLOR)
        out.append(_solid(piece, f"{prim.type}_{prim.id}_{k}", prim.type, source, color, plane_thickness))
    if not out:
        raise InputError("the model's primitives have no solid pieces: nothing to export")
    return out


def _solid(piece: Piece, name: str, ptype: str, source: str, color, plane_thickness: float) -> Solid:
    p, m, k = piece.params, float(piece.margin), piece.kind
    eye, zero = np.eye(3), np.zeros(3)

    def make(kind: str, rot: np.ndarray, t: np.ndarray, **params: Any) -> Solid:
        return Solid(name, piece.primitive_id, ptype, source, kind, np.array(rot, dtype=np.float64),
                     np.array(t, dtype=np.float64), tuple(color), params)

    if k == "sphere":
        return make("sphere", eye, p["center"], radius=float(p["radius"]) + m)
    if k == "box":
        return make("box", p["rotation"], p["center"], half=np.asarray(p["half"], dtype=np.float64) + m)
    if k == "cylinder":
        return make("cylinder", p["rotation"], p["center"], radius=float(p["radius"]) + m,
                    half_height=float(p["half_height"]) + m)
    if k == "ellipsoid":
        return make("ellipsoid", p["rotation"], p["center"], radii=np.asarray(p["radii"], dtype=np.float64) + m)
    if k == "halfspace":
        return make("halfspace", eye, zero, normal=np.asarray(p["normal"], dtype=np.float64),
                    offset=float(p["offset"]) + m)
    if k in ("prism", "polytope", "cone", "torus"):  # a torus piece: the hull of its sector
        v = piece_solid_vertices(piece)
        if m > 0:
            v = (v[:, None, :] + icosahedron_vertices(m)[None, :, :]).reshape(-1, 3)
        hv, hf = hull_mesh(v)
        c = hv.mean(axis=0)
        return make("convex", eye, c, vertices=hv - c, faces=hf)
    if k == "mesh":
        v = np.asarray(p["vertices"], dtype=np.float64)
        c = v.mean(axis=0)
        h = m if m > 0 else plane_thickness / 2
        return make("patch", eye, c, vertices=v - c, faces=np.asarray(p["faces"], dtype=np.int64), half_thickness=h,
                    margin=m)
    raise ValueError(f"piece {name}: unknown kind {k!r}")


# ---- meshes for the formats that lack a shape ---------------------------------------------

def _unit_sphere_polytope(subdivisions: int = SPHERE_SUBDIVISIONS) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere scaled so that it contains the unit ball (vertices, outward faces)."""
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(ico.vertices, dtype=np.float64)
    f = np.asarray(ico.faces, dtype=np.int64)
    # smallest distance from the centre to a face plane: scale by its inverse
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    inradius = float(np.min(np.einsum("ij,ij->i", n, v[f[:, 0]])))
    return v / inradius, f


def _cylinder_polytope(radius: float, half_height: float, sections: int = CYLINDER_SECTIONS):
    ang = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    r = radius / math.cos(math.pi / sections)  # circumscribed
    ring = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    v = np.vstack([np.column_stack([ring, np.full(sections, -half_height)]),
                   np.column_stack([ring, np.full(sections, half_height)])])
    return hull_mesh(v)


def _box_mesh(half: np.ndarray):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * half
    return hull_mesh(corners)


def halfspace_box(solid: Solid, scene_center: np.ndarray, scene_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cube a half-space becomes in a format without one.

    Returns (rotation (3, 3), centre (3,), half sizes (3,)): a cube of half-side
    ``max(HALFSPACE_MIN_HALF, HALFSPACE_SCALE x scene_size)`` whose top face lies in the
    plane, centred under the point of the plane nearest ``scene_center``.
    """
    from ..primitives import orthonormal_frame

    n = solid.params["normal"] / np.linalg.norm(solid.params["normal"])
    half = max(HALFSPACE_MIN_HALF, HALFSPACE_SCALE * float(scene_size))
    c = np.asarray(scene_center, dtype=np.float64)
    on_plane = c - (n @ c - solid.params["offset"]) * n
    return orthonormal_frame(n), on_plane - half * n, np.full(3, half)


def scene_bounds(solids: list[Solid]) -> tuple[np.ndarray, float]:
    """(centre (3,), diagonal length) of the bounded solids (for sizing half-space boxes)."""
    pts = []
    for s in solids:
        if s.kind == "halfspace":
            continue
        if s.kind in ("convex", "patch"):
            pts.append(s.params["vertices"] @ s.rotation.T + s.translation)
        else:
            ext = {"sphere": lambda p: np.full(3, p["radius"]), "box": lambda p: p["half"],
                   "cylinder": lambda p: np.full(3, max(p["radius"], p["half_height"])),
                   "ellipsoid": lambda p: np.full(3, np.max(p["radii"]))}[s.kind](s.params)
            r = float(np.linalg.norm(ext))
            pts.append(s.translation + np.array([[-r, -r, -r], [r, r, r]]))
    if not pts:
        return np.zeros(3), 1.0
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return (lo + hi) / 2, float(np.linalg.norm(hi - lo))


def solid_mesh(solid: Solid, scene: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A closed triangle mesh of a solid, in the solid's own frame (vertices, outward faces).

    Smooth shapes are circumscribed polytopes (an icosphere, a prism on a regular polygon),
    so the mesh contains the true solid. A half-space needs ``scene`` (centre, size) and is
    returned in WORLD coordinates (its frame is the identity). A patch gives its closed slab.
    """
    k, p = solid.kind, solid.params
    if k == "sphere":
        v, f = _unit_sphere_polytope()
        return v * p["radius"], f
    if k == "ellipsoid":
        v, f = _unit_sphere_polytope()
        return v * p["radii"], f
    if k == "box":
        return _box_mesh(p["half"])
    if k == "cylinder":
        return _cylinder_polytope(p["radius"], p["half_height"])
    if k == "convex":
        return p["vertices"], p["faces"]
    if k == "patch":
        return patch_slab_mesh(solid)
    if k == "halfspace":
        if scene is None:
            raise ValueError("a half-space mesh needs the scene's centre and size")
        rot, c, half = halfspace_box(solid, *scene)
        v, f = _box_mesh(half)
        return v @ rot.T + c, f
    raise ValueError(f"unknown solid kind {k!r}")


def patch_slab_mesh(solid: Solid) -> tuple[np.ndarray, np.ndarray]:
    """The closed surface of a patch's slab: both offset sheets and the side walls along its rim.

    The patch's coincident vertices are merged and its degenerate triangles dropped first
    (marching tetrahedra leaves both), so the rim is the true boundary.
    """
    import trimesh

    h = solid.params["half_thickness"]
    mesh = trimesh.Trimesh(solid.params["vertices"], solid.params["faces"], process=False)
    mesh.merge_vertices(digits_vertex=9)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    n = vertex_normals(v, f)
    nv = len(v)
    verts = np.vstack([v + h * n, v - h * n])
    faces = [f, f[:, ::-1] + nv]
    # rim: the edges used by one face only, in that face's orientation
    e = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    rim = e[cnt[inv.ravel()] == 1]
    if len(rim):
        a, b = rim[:, 0], rim[:, 1]
        faces.append(np.column_stack([b, a, a + nv]))
        faces.append(np.column_stack([b, a + nv, b + nv]))
    return verts, np.vstack(faces)


def patch_convex_pieces(solid: Solid) -> list[np.ndarray]:
    """Convex parts of a patch's slab: one six-vertex prism per triangle (in the solid's frame).

    Slivers (a height under 1e-6 of the patch's size, as marching tetrahedra leaves) are
    skipped: they cover no area, and their prisms would be flat.
    """
    v, f, h = solid.params["vertices"], solid.params["faces"], solid.params["half_thickness"]
    n = vertex_normals(v, f)
    tri = v[f]                       # (F, 3, 3)
    off = h * n[f]                   # (F, 3, 3)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    size = float(np.linalg.norm(np.ptp(v, axis=0))) if len(v) else 0.0
    keep = area2 > 1e-6 * size * np.maximum(longest, 1e-300)
    return list(np.concatenate([tri + off, tri - off], axis=1)[keep])


# ---- rotations ---------------------------------------------------------------------------

def rpy_from_matrix(r: np.ndarray) -> np.ndarray:
    """Fixed-axis roll, pitch, yaw (URDF/SDF convention: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(r, dtype=np.float64)).as_euler("xyz")


def quat_wxyz_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(r, dtype=np.float64)).as_quat()
    q = np.array([w, x, y, z])
    return -q if w < 0 else q


def fmt(x: Any) -> str:
    """Numbers as text that round-trips float64 exactly (``repr``), space separated."""
    a = np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel()
    return " ".join(repr(float(v)) for v in a)
