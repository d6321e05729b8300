"""Collision shapes of robot links, small transform helpers and mesh loading.

Frames and units: metres and radians; a transform ``T`` is a (4, 4) float64 homogeneous
matrix mapping child coordinates to parent coordinates (``p_parent = T @ p_child``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worldmodel.errors import InputError

SHAPE_KINDS: tuple[str, ...] = ("sphere", "cylinder", "box", "capsule", "mesh")

EPS = 1e-12


@dataclass(frozen=True, eq=False)
class Shape:
    """One collision shape in the frame of its link.

    Parameters
    ----------
    kind : str
        "sphere", "cylinder", "box", "capsule" or "mesh".
    link : int
        Index into the robot's ``link_names``.
    local : (4, 4) float64
        Shape frame in the link frame. Cylinders and capsules lie along the local z axis,
        centred at the local origin; boxes are centred at it.
    radius : float
        Sphere, cylinder and capsule radius, metres.
    length : float
        Cylinder: full length. Capsule: distance between the cap centres. Metres.
    size : (3,) float64, optional
        Box full edge lengths, metres.
    vertices : (V, 3) float64, optional
        Mesh vertices in the shape frame, metres.
    faces : (F, 3) int64, optional
        Mesh triangles (vertex indices).
    """

    kind: str
    link: int
    local: np.ndarray
    radius: float = 0.0
    length: float = 0.0
    size: np.ndarray | None = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise ValueError(f"shape kind must be one of {', '.join(SHAPE_KINDS)}, got {self.kind!r}")
        for name in ("local", "size", "vertices", "faces"):
            value = getattr(self, name)
            if value is not None:
                a = np.array(value, dtype=np.int64 if name == "faces" else np.float64)
                a.setflags(write=False)
                object.__setattr__(self, name, a)
        want = {"local": (4, 4), "size": (3,)}
        for name, shape in want.items():
            value = getattr(self, name)
            if value is not None and value.shape != shape:
                raise ValueError(f"shape {name} must have shape {shape}, got {value.shape}")
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "length", float(self.length))

    @property
    def bounding_radius(self) -> float:
        """Largest distance of a point of the shape from the shape-frame origin, metres."""
        if self.kind == "sphere":
            return self.radius
        if self.kind == "cylinder":
            return math.hypot(self.radius, self.length / 2)
        if self.kind == "capsule":
            return self.radius + self.length / 2
        if self.kind == "box":
            return 0.5 * float(np.linalg.norm(self.size))
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))

    def link_reach(self) -> float:
        """Largest distance of a point of the shape from its link's origin, metres."""
        if self.kind == "mesh":
            v = self.vertices @ self.local[:3, :3].T + self.local[:3, 3]
            return float(np.max(np.linalg.norm(v, axis=1)))
        return float(np.linalg.norm(self.local[:3, 3])) + self.bounding_radius

    @property
    def thickness(self) -> float:
        """Half the shape's smallest extent (its radius for round shapes), metres."""
        if self.kind in ("sphere", "cylinder", "capsule"):
            return self.radius
        if self.kind == "box":
            return float(np.min(self.size)) / 2
        return float(np.min(np.ptp(self.vertices, axis=0))) / 2


def shape_distance(shape: Shape, points: np.ndarray) -> np.ndarray:
    """Distance of link-frame points to an analytic solid shape (0 inside); (N,) metres."""
    p = (points - shape.local[:3, 3]) @ shape.local[:3, :3]
    if shape.kind == "sphere":
        return np.maximum(np.linalg.norm(p, axis=1) - shape.radius, 0.0)
    if shape.kind == "cylinder":
        dr = np.maximum(np.hypot(p[:, 0], p[:, 1]) - shape.radius, 0.0)
        return np.hypot(dr, np.maximum(np.abs(p[:, 2]) - shape.length / 2, 0.0))
    if shape.kind == "capsule":
        z = np.clip(p[:, 2], -shape.length / 2, shape.length / 2)
        return np.maximum(np.hypot(np.hypot(p[:, 0], p[:, 1]), p[:, 2] - z) - shape.radius, 0.0)
    return np.linalg.norm(np.maximum(np.abs(p) - shape.size / 2, 0.0), axis=1)


# ---- small transform helpers ----------------------------------------------------------------

def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``; (3, 3) float64."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def pose_matrix(xyz: Sequence[float], rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Homogeneous transform of a translation and URDF roll-pitch-yaw angles; (4, 4) float64."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(*rpy)
    t[:3, 3] = xyz
    return t


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
    """Winding numbers of a closed triangle mesh about points (1 inside, 0 outside).

    The sum of the triangles' signed solid angles over 4 pi (Van Oosterom and Strackee's
    formula), so it needs no spatial index and is exact for watertight meshes.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int
    points : (N, 3) float64

    Returns
    -------
    (N,) float64
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    p = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(p))
    step = max(1, chunk // max(len(tri), 1))
    for k in range(0, len(p), step):
        d = tri[None] - p[k:k + step, None, None]  # (n, F, 3, 3)
        n = np.linalg.norm(d, axis=-1)
        a, b, c = d[:, :, 0], d[:, :, 1], d[:, :, 2]
        na, nb, nc = n[:, :, 0], n[:, :, 1], n[:, :, 2]
        num = np.einsum("...i,...i->...", a, np.cross(b, c))
        den = (na * nb * nc + np.einsum("...i,...i->...", a, b) * nc
               + np.einsum("...i,...i->...", b, c) * na + np.einsum("...i,...i->...", c, a) * nb)
        out[k:k + step] = np.arctan2(num, den).sum(axis=1) / (2 * np.pi)
    return out


def point_segment_distances(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` to segments ``[a, b]``, broadcast over rows; (...,) float64."""
    d = b - a
    dd = np.einsum("...i,...i->...", d, d)
    t = np.clip(np.einsum("...i,...i->...", p - a, d) / np.where(dd > EPS, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + d * t[..., None]), axis=-1)



def load_mesh(path: str | os.PathLike, scale: Sequence[float] = (1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a mesh file (any format trimesh reads).

    Raises InputError if the file is missing, unreadable or has no triangles.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("mesh file not found", p)
    import trimesh

    try:
        mesh = trimesh.load(p, force="mesh")
    except Exception as e:  # noqa: BLE001 - trimesh raises many types for unreadable files
        raise InputError(f"cannot read mesh: {e}", p) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("mesh has no triangles", p)
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    return vertices, np.asarray(mesh.faces, dtype=np.int64)



def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous array that refuses writes (a robot's arrays are shared)."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a
