"""FCL geometry: the pieces of a world model, meshes and the robot's shapes as
``fcl.CollisionGeometry``, with the memory estimates the benchmark reports."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from worldmodel.pieces import (
    Piece,
    hull_mesh,
    icosahedron_vertices,
    piece_solid_vertices,
    vertex_normals,
)
from worldmodel.primitives import orthonormal_frame

from .protocol import ShapeLike

if TYPE_CHECKING:
    import fcl

#: Half the side of the box that stands for a half-space (a plane without extent) in FCL, m.
HALFSPACE_HALF = 1000.0
# Rough sizes of FCL's data structures (bytes), for the ``memory_bytes`` estimate.
BV_NODE_OBBRSS = 264      # BVNode<OBBRSS>: OBB (15 doubles) + RSS (16 doubles) + 2 ints
AABB_TREE_NODE = 96       # DynamicAABBTree node: AABB (6 doubles) + parent/children/data


def fcl_transform(rotation: np.ndarray | None, translation: np.ndarray) -> fcl.Transform:
    """An ``fcl.Transform`` of a (3, 3) rotation (None: identity) and a (3,) translation, metres."""
    import fcl

    r = np.eye(3) if rotation is None else np.ascontiguousarray(rotation, dtype=np.float64)
    return fcl.Transform(r, np.ascontiguousarray(translation, dtype=np.float64))


def fcl_convex(vertices: np.ndarray) -> tuple[fcl.Convex, np.ndarray, np.ndarray]:
    """The convex hull of points (V, 3) as an ``fcl.Convex``, with its vertices and triangles."""
    import fcl

    v, f = hull_mesh(vertices)
    flat = np.column_stack([np.full(len(f), 3), f]).ravel()
    return fcl.Convex(np.ascontiguousarray(v), len(f), flat), v, f


def fcl_bvh(vertices: np.ndarray, faces: np.ndarray) -> fcl.BVHModel:
    """A triangle mesh, vertices (V, 3) metres and faces (F, 3), as an ``fcl.BVHModel`` (OBBRSS)."""
    import fcl

    bvh = fcl.BVHModel()
    bvh.beginModel(len(vertices), len(faces))
    bvh.addSubModel(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def mesh_bytes(n_vertices: int, n_faces: int) -> int:
    """Estimated memory of an FCL BVH mesh, bytes."""
    return 24 * n_vertices + 12 * n_faces + BV_NODE_OBBRSS * max(2 * n_faces - 1, 0)


def fcl_geometry(piece: Piece) -> tuple[fcl.CollisionGeometry, fcl.Transform, int, int]:
    """The FCL collision geometry of a piece.

    Inflation by ``piece.margin`` m (FCL has no rounded shapes, so each becomes a superset
    of the rounded Minkowski sum): sphere radius + m (exact); box half sizes + m;
    cylinder radius + m and half height + m; ellipsoid semi-axes + m (contains the offset
    surface); polyhedra (plane prisms, convex, cone frusta, torus sectors) as the hull of their vertices
    each expanded by an icosahedron circumscribing the m-ball (excess <= 0.26 m);
    half-space offset + m (as a box of side 2 x :data:`HALFSPACE_HALF` behind the plane); a
    quadric patch mesh is thickened into two offset sheets
    +-m along the vertex normals.

    Returns
    -------
    (geometry, transform, triangles, bytes)
        ``fcl.CollisionGeometry``, its ``fcl.Transform``, the triangles it holds, and an
        estimate of the memory FCL uses for it.
    """
    import fcl

    p, m, k = piece.params, piece.margin, piece.kind
    if k == "sphere":
        return fcl.Sphere(p["radius"] + m), fcl_transform(None, p["center"]), 0, 32
    if k == "box":
        s = 2 * (p["half"] + m)
        return fcl.Box(*s), fcl_transform(p["rotation"], p["center"]), 0, 48
    if k == "cylinder":
        return (fcl.Cylinder(p["radius"] + m, 2 * (p["half_height"] + m)),
                fcl_transform(p["rotation"], p["center"]), 0, 40)
    if k == "ellipsoid":
        r = p["radii"] + m
        return fcl.Ellipsoid(*r), fcl_transform(p["rotation"], p["center"]), 0, 48
    if k == "halfspace":
        # FCL's Halfspace has an infinite bounding box, which crashes its broad phase next to any
        # other object: the half-space becomes the box of side 2 x HALFSPACE_HALF behind its plane.
        n = np.asarray(p["normal"], dtype=np.float64)
        frame = orthonormal_frame(n)
        centre = n * (float(p["offset"]) + m - HALFSPACE_HALF)
        return fcl.Box(*([2 * HALFSPACE_HALF] * 3)), fcl_transform(frame, centre), 0, 48
    if k in ("prism", "polytope", "cone", "torus"):
        v = piece_solid_vertices(piece)
        if m > 0:
            v = (v[:, None, :] + icosahedron_vertices(m)[None, :, :]).reshape(-1, 3)
        geom, hv, hf = fcl_convex(v)
        return geom, fcl_transform(None, np.zeros(3)), len(hf), 24 * len(hv) + 16 * len(hf)
    if k == "mesh":
        v, f = p["vertices"], p["faces"]
        if m > 0:
            n = vertex_normals(v, f)
            v = np.vstack([v + m * n, v - m * n])
            f = np.vstack([f, f + len(p["vertices"])])
        return fcl_bvh(v, f), fcl_transform(None, np.zeros(3)), len(f), mesh_bytes(len(v), len(f))
    raise ValueError(f"unknown piece kind {k!r}")



def robot_fcl_geometry(shape: ShapeLike) -> fcl.CollisionGeometry:
    """The FCL geometry of a robot shape, in the shape's own frame (FCL's conventions:
    cylinders and capsules along z, centred; box full edges)."""
    import fcl

    k = shape.kind
    if k == "sphere":
        return fcl.Sphere(float(shape.radius))
    if k == "cylinder":
        return fcl.Cylinder(float(shape.radius), float(shape.length))
    if k == "capsule":
        return fcl.Capsule(float(shape.radius), float(shape.length))
    if k == "box":
        return fcl.Box(*np.asarray(shape.size, dtype=np.float64))
    if k == "mesh":
        return fcl_bvh(np.asarray(shape.vertices, dtype=np.float64), np.asarray(shape.faces, dtype=np.int64))
    raise ValueError(f"robot shape kind {k!r} is not supported")

