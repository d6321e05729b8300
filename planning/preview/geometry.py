"""meshcat objects of the things a preview draws: primitives' display meshes, point
clouds with compact colours, triangle meshes and robot shapes.

meshcat (and trimesh) are imported inside the functions: importing this module stays light.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from worldmodel.primitives import Primitive

if TYPE_CHECKING:
    import trimesh
    from meshcat import geometry as mcg

    from planning.robots import Shape


def primitive_mesh(prim: Primitive) -> tuple[trimesh.Trimesh | None, str]:
    """The primitive's display mesh and ``""``, or ``(None, why)`` when it cannot be made."""
    try:
        mesh = prim.to_mesh()
    except (ModuleNotFoundError, ImportError, NotImplementedError) as e:
        return None, f"no display mesh ({e.__class__.__name__}: {e})"
    if len(mesh.faces) == 0:
        return None, "empty display mesh"
    return mesh, ""


def mesh_bounds(vertices: np.ndarray) -> np.ndarray:
    """(2, 3) float64: the min and max corners of ``vertices`` (N, 3)."""
    v = np.asarray(vertices)
    return np.array([v.min(axis=0), v.max(axis=0)])


def points_object(points: np.ndarray, colors01: np.ndarray, size: float) -> mcg.Points:
    """A meshcat Points object with uint8 (normalised) vertex colours, half the bytes of float32.

    Parameters
    ----------
    points : (N, 3) float64, metres
    colors01 : (N, 3) float64 rgb in [0, 1]
    size : float
        Point size, metres.
    """
    import umsgpack
    from meshcat import geometry as g

    class _Geometry(g.PointsGeometry):
        def lower(self, object_data):
            rgb = np.ascontiguousarray(np.clip(np.round(self.color * 255), 0, 255).astype(np.uint8))
            return {
                "uuid": self.uuid,
                "type": "BufferGeometry",
                "data": {"attributes": {
                    "position": g.pack_numpy_array(self.position),
                    "color": {"itemSize": 3, "type": "Uint8Array",
                              "array": umsgpack.Ext(0x12, rgb.tobytes("F")), "normalized": True},
                }},
            }

    geom = _Geometry(np.asarray(points, np.float32).T, np.asarray(colors01, float).T)
    return g.Points(geom, g.PointsMaterial(size=float(size)))


def point_size(points: np.ndarray) -> float:
    """A display size (m) of about 1.5 point spacings for points spread over a surface,
    within 0.02 % and 2 % of the cloud's diagonal.

    Examples
    --------
    >>> xy = np.stack(np.meshgrid(np.arange(100.0), np.arange(100.0)), -1).reshape(-1, 2) * 0.01
    >>> round(point_size(np.column_stack([xy, np.zeros(len(xy))])), 4)   # a 1 cm grid: 1.5 spacings
    0.0148
    """
    if len(points) < 2:
        return 0.01
    ext = np.ptp(points, axis=0)
    diag = float(np.linalg.norm(ext)) or 1.0
    # Points of a range scan cover surfaces: spacing ~ sqrt(area / n), area ~ the two
    # largest extents' product.
    a, b = np.sort(ext)[-2:]
    spacing = math.sqrt(max(a * b, (diag * 1e-3) ** 2) / len(points))
    return float(np.clip(1.5 * spacing, diag * 2e-4, diag * 2e-2))


def mesh_object(vertices: np.ndarray, faces: np.ndarray, color: int, opacity: float = 1.0,
                wireframe: bool = False) -> mcg.Mesh:
    """A meshcat triangle mesh, lit (Lambert) or as a wireframe, of one colour (0xRRGGBB)."""
    from meshcat import geometry as g

    geom = g.TriangularMeshGeometry(np.asarray(vertices, np.float32), np.asarray(faces, np.uint32))
    if wireframe:
        mat = g.MeshBasicMaterial(color=color, wireframe=True, opacity=opacity)
    else:
        mat = g.MeshLambertMaterial(color=color, opacity=opacity)
    return g.Mesh(geom, mat)


def rotation_x(angle: float) -> np.ndarray:
    """(4, 4) float64: a rotation by ``angle`` radians about x."""
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[1:3, 1:3] = [[c, -s], [s, c]]
    return t


def robot_geometry(shape: Shape) -> mcg.Geometry:
    """The meshcat geometry of one robot shape in its own frame (cylinders along local z)."""
    import trimesh
    from meshcat import geometry as g

    kind = shape.kind
    if kind == "sphere":
        return g.Sphere(float(shape.radius))
    if kind == "box":
        return g.Box([float(s) for s in np.asarray(shape.size).reshape(3)])
    if kind == "cylinder":
        class _ZCylinder(g.Cylinder):
            # three.js cylinders lie along y; the robot's along z.
            def intrinsic_transform(self):
                return rotation_x(math.pi / 2)

        return _ZCylinder(float(shape.length), float(shape.radius))
    if kind == "capsule":
        m = trimesh.creation.capsule(height=float(shape.length), radius=float(shape.radius), count=[16, 16])
        return g.TriangularMeshGeometry(np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32))
    if kind == "mesh":
        return g.TriangularMeshGeometry(np.asarray(shape.vertices, np.float32), np.asarray(shape.faces, np.uint32))
    # Shape() accepts only the kinds above: another one is a bug, not the user's input.
    raise ValueError(f"robot shape kind {kind!r} cannot be shown")
