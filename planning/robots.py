"""Robots for planning: a sphere in R^3, a rigid body in SE(3), a serial arm from URDF.

Every robot exposes the same surface: forward kinematics (batched over configurations; the
arithmetic runs in small numba kernels, in :mod:`planning.kernels`, because single-state calls
sit in the planner's inner loop), its collision shapes in their link frames, two conservative covers of
those shapes (spheres, capsules) for the compiled checker, self-collision between
non-adjacent links, and the metric, interpolation and displacement bound the planner needs.

Frames and units: metres and radians; a transform ``T`` is a (4, 4) float64 homogeneous
matrix mapping child coordinates to parent coordinates (``p_parent = T @ p_child``). The
robot's ``base`` pose places its root (the arm's root link, or the sphere/body workspace
origin) in the scene frame, so every transform returned here is in the scene frame.

Configuration spaces:

* ``"realvector"`` (sphere, arm): ``q`` is ``(dof,)`` numbers; the metric is the Euclidean
  one of OMPL's ``RealVectorStateSpace``; interpolation is linear.
* ``"se3"`` (rigid body): ``q = (x, y, z, qw, qx, qy, qz)``; bounds cover the position only;
  the metric is OMPL's ``SE3StateSpace`` one, ``|dp| + acos(|<q1, q2>|)`` (R3 and SO3 with
  weight 1); rotations interpolate by slerp along the shorter arc, as OMPL does.
"""

from __future__ import annotations

import abc
import copy
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from worldmodel.errors import InputError

from .kernels import (
    M_ROBOT, M_SELF, ROBOT_ARM, ROBOT_SE3, ROBOT_SPHERE, S_ARM_A, S_ARM_AXIS, S_ARM_C,
    S_ARM_JTYPE, S_ARM_ORIGIN, S_ARM_PARENT, S_BASE, S_BODY_RADIUS, S_D_ANCESTORS, S_D_CENTRES, S_D_DV,
    S_D_JOINTS, S_D_LINKS, S_D_LOCAL, S_D_RADII, S_D_REACH, S_LINKS1, S_LINKS2, S_LOWER, S_Q1, S_Q2, S_QX,
    S_SC_A, S_SC_B, S_SC_LINKS, S_SC_OUTA, S_SC_OUTB, S_SC_PAIRS, S_SC_R, S_UPPER, ProgramBuilder,
    arm_displacement_kernel, arm_fk_kernel, capsule_overlap_kernel, capsule_pairs_kernel, frames_kernel,
    points_kernel, se3_fk_kernel,
)
from .kernels import segment_distance  # noqa: F401 - public here since before the kernels moved

SHAPE_KINDS: tuple[str, ...] = ("sphere", "cylinder", "box", "capsule", "mesh")

# How far, relative to a round shape's radius, its sphere cover may bulge beyond it: spheres
# of radius <= (1 + COVER_EXCESS) * r. 0.1 gives 5 spheres on the Panda's longest capsule.
COVER_EXCESS = 0.1
# At most this many cover spheres along one axis of a box (keeps thin plates affordable).
MAX_CELLS_PER_AXIS = 32
# Voxels along the longest extent of a mesh robot's bounding box, for its covers.
MESH_VOXELS = 16
# Relative slack up to which a cover element just outside another one is absorbed by it.
ABSORB_SLACK = 5e-3
# Largest group (one link's cover elements) searched for elements inside others.
PRUNE_MAX = 512

# The standard Panda "ready" pose (franka_ros / MoveIt), radians.
PANDA_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
PANDA_FINGER_JOINT = "panda_finger_joint1"
PANDA_DEFAULT_OPENING = 0.04

# Self-collision filter (as MoveIt's setup assistant computes an SRDF): random samples and the
# fraction of samples in collision above which a link pair counts as "always colliding".
SELF_COLLISION_SAMPLES = 10000
ALWAYS_FRACTION = 0.95
SELF_COLLISION_SEED = 0

_EPS = 1e-12


# ---- shapes ---------------------------------------------------------------------------------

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
            raise InputError(f"shape kind must be one of {', '.join(SHAPE_KINDS)}, got {self.kind!r}")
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
                raise InputError(f"shape {name} must have shape {shape}, got {value.shape}")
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


def _shape_distance(shape: Shape, points: np.ndarray) -> np.ndarray:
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
    t = np.clip(np.einsum("...i,...i->...", p - a, d) / np.where(dd > _EPS, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + d * t[..., None]), axis=-1)



# ---- covers of single shapes (shape frame) ----------------------------------------------------

def _cylinder_spheres(radius: float, length: float, excess: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres on the axis covering a cylinder (or a capsule) along z, centred.

    Centres sit at both ends and at equal steps ``2h`` between; every point of the
    cylinder is then within ``h`` axially of a centre, so radius ``sqrt(r^2 + h^2)`` covers
    it. Capsule caps are covered by the end spheres (their radius is at least ``r``).
    """
    h_max = radius * math.sqrt((1 + excess) ** 2 - 1)
    n = max(1, math.ceil(length / (2 * h_max))) if length > 0 else 0
    h = length / (2 * n) if n else 0.0
    z = np.linspace(-length / 2, length / 2, n + 1)
    centres = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    return centres, np.full(len(z), math.hypot(radius, h))


def _box_spheres(size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumscribed spheres of a grid of near-cubic cells of edge about half the box's
    thinnest edge: each sphere reaches at most ~0.18 of that edge beyond any face (flatter
    cells would bulge less through the big faces but far more through the small ones)."""
    h = max(float(np.min(size)) / 2, _EPS)
    counts = np.minimum(np.maximum(1, np.ceil(size / h - 1e-9)).astype(int), MAX_CELLS_PER_AXIS)
    cell = size / counts
    axes = [(-size[i] / 2 + cell[i] * (np.arange(counts[i]) + 0.5)) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, np.full(len(centres), 0.5 * float(np.linalg.norm(cell)))


def _box_capsules(size: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules along the box's longest axis over a grid of near-square cells of its
    cross-section (edge about half the smaller cross-section edge); each runs the full
    length, since its caps must reach the end corners, so they bulge by their radius there."""
    k = int(np.argmax(size))
    u, v = [i for i in range(3) if i != k]
    h = max(min(size[u], size[v]) / 2, _EPS)
    nu = min(MAX_CELLS_PER_AXIS, max(1, math.ceil(size[u] / h - 1e-9)))
    nv = min(MAX_CELLS_PER_AXIS, max(1, math.ceil(size[v] / h - 1e-9)))
    cu, cv = size[u] / nu, size[v] / nv
    gu = -size[u] / 2 + cu * (np.arange(nu) + 0.5)
    gv = -size[v] / 2 + cv * (np.arange(nv) + 0.5)
    uu, vv = [g.ravel() for g in np.meshgrid(gu, gv, indexing="ij")]
    a = np.zeros((len(uu), 3))
    a[:, u], a[:, v], a[:, k] = uu, vv, -size[k] / 2
    b = a.copy()
    b[:, k] = size[k] / 2
    return a, b, np.full(len(uu), 0.5 * math.hypot(cu, cv))


def _triangle_box_overlap(tri: np.ndarray, centre: np.ndarray, half: float) -> np.ndarray:
    """Separating-axis test of triangles against axis-aligned cubes (Akenine-Moller), row by
    row: tri (N, 3, 3), centre (N, 3), half-edge ``half``; (N,) bool, touching counts."""
    v = tri - centre[:, None]
    h = half * (1 + 1e-9) + 1e-12
    hit = np.all((v.min(axis=1) <= h) & (v.max(axis=1) >= -h), axis=1)
    e = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)  # (N, 3, 3)
    n = np.cross(e[:, 0], e[:, 1])
    hit &= np.abs(np.einsum("ij,ij->i", n, v[:, 0])) <= h * np.abs(n).sum(axis=1)
    for i in range(3):
        for j in range(3):
            a = np.cross(np.eye(3)[i], e[:, j])  # (N, 3)
            proj = np.einsum("nkj,nj->nk", v, a)
            r = h * np.abs(a).sum(axis=1)
            hit &= (proj.min(axis=1) <= r) & (proj.max(axis=1) >= -r)
    return hit


def _mesh_voxels(vertices: np.ndarray, faces: np.ndarray, voxels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Voxels that together contain a mesh (its solid if watertight, else its surface).

    Kept: every voxel a triangle touches (exact triangle-box test) and, for a watertight
    mesh, every voxel whose centre is inside (winding number). That covers the solid: a
    voxel holding a solid point has its centre inside or is crossed by the surface.

    Returns
    -------
    cells : (M, 3) int64
        Voxel indices.
    interior : (M,) bool
        Voxels with the centre inside that no triangle touches.
    origin : (3,) float64
        Corner of voxel (0, 0, 0), mesh frame.
    pitch : float
        Voxel edge, metres.
    """
    import trimesh

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    pitch = max(float(np.max(hi - lo)) / voxels, 1e-6)
    n = np.maximum(1, np.ceil((hi - lo) / pitch - 1e-9).astype(np.int64))
    tri = vertices[faces]
    t_lo = np.clip(np.floor((tri.min(axis=1) - lo) / pitch).astype(np.int64), 0, n - 1)
    t_hi = np.clip(np.floor((tri.max(axis=1) - lo) / pitch).astype(np.int64), 0, n - 1)
    span = t_hi - t_lo + 1
    count = span.prod(axis=1)
    owner = np.repeat(np.arange(len(tri)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    sp = span[owner]
    offset = np.column_stack([local // (sp[:, 1] * sp[:, 2]), (local // sp[:, 2]) % sp[:, 1], local % sp[:, 2]])
    cand = t_lo[owner] + offset
    hit = _triangle_box_overlap(tri[owner], lo + (cand + 0.5) * pitch, pitch / 2)
    surface = np.unique(cand[hit], axis=0)
    inner = np.zeros((0, 3), dtype=np.int64)
    if trimesh.Trimesh(vertices, faces, process=False).is_watertight:
        grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), axis=-1).reshape(-1, 3)
        occupied = np.zeros(tuple(n), dtype=bool)
        occupied[tuple(surface.T)] = True
        grid = grid[~occupied.ravel()]  # only voxels off the surface need the inside test
        inner = grid[np.abs(winding_numbers(vertices, faces, lo + (grid + 0.5) * pitch)) > 0.5]
    cells = np.concatenate([surface, inner])
    interior = np.concatenate([np.zeros(len(surface), dtype=bool), np.ones(len(inner), dtype=bool)])
    return cells, interior, lo, pitch


def _merge_interior(cells: np.ndarray, interior: np.ndarray, origin: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres over voxels: full aligned 8x8x8, 4x4x4 and 2x2x2 blocks of interior voxels
    become one sphere each (circumscribing the block), every other voxel its own sphere."""
    centres, radii = [], []
    rest = cells[interior]
    for size in (8, 4, 2):
        if len(rest) == 0:
            break
        block = rest // size
        uniq, inv, counts = np.unique(block, axis=0, return_inverse=True, return_counts=True)
        full = counts == size**3
        centres.append(origin + (uniq[full] * size + size / 2) * pitch)
        radii.append(np.full(int(full.sum()), math.sqrt(3) / 2 * size * pitch))
        rest = rest[~full[inv.ravel()]]
    unit = np.concatenate([cells[~interior], rest])
    centres.append(origin + (unit + 0.5) * pitch)
    radii.append(np.full(len(unit), math.sqrt(3) / 2 * pitch))
    return np.concatenate(centres), np.concatenate(radii)


def _mesh_capsules(cells: np.ndarray, origin: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of consecutive voxels along x as capsules (the segment through the centres of a
    run, with the voxel's circumradius, contains every voxel of the run)."""
    order = np.lexsort((cells[:, 0], cells[:, 2], cells[:, 1]))
    idx = cells[order]
    new_run = np.ones(len(idx), dtype=bool)
    new_run[1:] = np.any(idx[1:, 1:] != idx[:-1, 1:], axis=1) | (idx[1:, 0] != idx[:-1, 0] + 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], len(idx)) - 1
    c = origin + (idx + 0.5) * pitch
    return c[starts], c[ends], np.full(len(starts), pitch * math.sqrt(3) / 2)


def shape_covers(shape: Shape, excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Conservative sphere and capsule covers of one shape, in its link frame.

    Spheres: a sphere shape is itself; cylinders and capsules get spheres along the axis
    (radius at most ``(1 + excess) r``); boxes a grid of near-cubic cell spheres; meshes voxel spheres
    (``voxels`` along the longest extent), full blocks of interior voxels merged.
    Capsules: a sphere is one capsule with ``a == b``; a cylinder of radius r and length l
    the capsule with the same axis segment and radius (it contains the cylinder); boxes
    parallel capsules along the longest edge; meshes runs of voxels.

    Parameters
    ----------
    shape : Shape
    excess : float
        Allowed relative bulge of the sphere cover.
    voxels : int
        Mesh voxel resolution.

    Returns
    -------
    spheres : (centres (K, 3), radii (K,))
        Link frame, metres.
    capsules : (a (K', 3), b (K', 3), radii (K',))
        Link frame, metres.
    """
    if shape.kind == "sphere":
        c, r = np.zeros((1, 3)), np.array([shape.radius])
        a, b, rc = c, c, r
    elif shape.kind in ("cylinder", "capsule"):
        c, r = _cylinder_spheres(shape.radius, shape.length, excess)
        half = np.array([[0.0, 0.0, shape.length / 2]])
        a, b, rc = -half, half, np.array([shape.radius])
    elif shape.kind == "box":
        c, r = _box_spheres(shape.size)
        a, b, rc = _box_capsules(shape.size)
    else:
        cells, interior, origin, pitch = _mesh_voxels(shape.vertices, shape.faces, voxels)
        c, r = _merge_interior(cells, interior, origin, pitch)
        a, b, rc = _mesh_capsules(cells, origin, pitch)
    rot, t = shape.local[:3, :3], shape.local[:3, 3]
    return (c @ rot.T + t, r), (a @ rot.T + t, b @ rot.T + t, rc)


def _prune_contained(a: np.ndarray, b: np.ndarray, r: np.ndarray, group: np.ndarray,
                     slack: float = ABSORB_SLACK) -> tuple[np.ndarray, np.ndarray]:
    """Drop capsules lying in another capsule of the same group (link).

    A capsule is the convex hull of its two end balls and capsules are convex, so capsule i
    lies in capsule j exactly when both end balls do. URDFs round their angles (the Panda's
    ``rpy="1.57 ..."``), leaving end spheres a few micrometres outside their cylinder's
    capsule; a capsule sticking out by at most ``slack * r_j`` is still absorbed, and capsule
    j grows by that much so the cover stays conservative. Of identical capsules the first
    is kept. Groups larger than ``PRUNE_MAX`` (voxel covers of meshes, whose equal voxel
    spheres never contain one another) are left as they are.

    Returns
    -------
    keep : (K',) int64
        Indices of the capsules kept.
    radii : (K,) float64
        Radii, grown where capsules were absorbed.
    """
    r = r.copy()
    keep = np.ones(len(r), dtype=bool)
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        if not 2 <= len(idx) <= PRUNE_MAX:
            continue
        ai, bi, ri = a[idx], b[idx], r[idx]
        # out[i, j]: how far capsule i reaches beyond capsule j.
        da = point_segment_distances(ai[:, None], ai[None], bi[None])
        db = point_segment_distances(bi[:, None], ai[None], bi[None])
        out = np.maximum(da, db) + ri[:, None] - ri[None]
        inside = out <= slack * ri[None]
        np.fill_diagonal(inside, False)
        # Larger capsules absorb first, so chains of near-containment end in one capsule.
        for i in np.argsort(ri, kind="stable"):
            for j in np.flatnonzero(inside[i]):
                if keep[idx[j]] and not (inside[j, i] and j > i):
                    keep[idx[i]] = False
                    r[idx[j]] = max(r[idx[j]], r[idx[j]] + out[i, j])
                    break
    return np.flatnonzero(keep), r


# ---- robots ---------------------------------------------------------------------------------

class Robot(abc.ABC):
    """Common machinery of every robot: shapes, covers, batched kinematics of the covers.

    Subclasses set ``name, dof, space, lower, upper, link_names, shapes, base``, call
    :meth:`_build_covers` and implement ``link_transforms_batch`` and ``max_displacement``
    (and ``interpolate`` / ``distance`` where the space is not Euclidean).

    Attributes
    ----------
    name : str
        The spec the robot was made from (e.g. "sphere:0.05", "panda").
    dof : int
        Configuration dimension (7 for SE(3): x, y, z, qw, qx, qy, qz).
    space : str
        "realvector" or "se3".
    lower, upper : (dof,) float64, or (3,) for "se3" (position bounds)
    link_names : list of str
    shapes : list of Shape
    base : (4, 4) float64
        Root (workspace origin) in the scene frame.
    sphere_centres_local, sphere_radii, sphere_links, sphere_shapes
        The sphere cover: centres (K, 3) in their link frames, radii (K,), link (K,) and
        source shape (K,) indices.
    capsule_a_local, capsule_b_local, capsule_radii, capsule_links, capsule_shapes
        The capsule cover, likewise.
    self_collision_pairs : (P, 2) int64
        Shape index pairs checked for self-collision (i < j).
    self_collision_capsule_pairs, self_collision_sphere_pairs : (P', 2) int64
        The same pairs expressed over the capsule and sphere covers.
    self_collision_link_pairs : (P'', 2) int64
        Link index pairs checked.
    moving_links : (L,) bool
        Links whose pose depends on the configuration (an arm's base and what is rigidly
        fixed to it do not move; every link of a sphere or rigid body does).
    cover_excess : dict
        ``{"spheres": m, "capsules": m}``: how far each cover reaches beyond the shapes.
    characteristic_length : float
        The thinnest part of the robot: the smallest shape radius (half the smallest box
        edge or mesh extent), metres.
    """

    name: str
    dof: int
    space: str
    lower: np.ndarray
    upper: np.ndarray
    link_names: list[str]
    shapes: list[Shape]
    base: np.ndarray

    # -- covers

    def _build_covers(self, excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS) -> None:
        sc, sr, sl, ss = [], [], [], []
        ca, cb, cr, cl, cs = [], [], [], [], []
        for i, shape in enumerate(self.shapes):
            (c, r), (a, b, rc) = shape_covers(shape, excess, voxels)
            sc.append(c), sr.append(r), sl.append(np.full(len(r), shape.link)), ss.append(np.full(len(r), i))
            r = rc
            ca.append(a), cb.append(b), cr.append(r), cl.append(np.full(len(r), shape.link)), cs.append(np.full(len(r), i))
        sc, sr, sl, ss = (np.concatenate(x) for x in (sc, sr, sl, ss))
        ca, cb, cr, cl, cs = (np.concatenate(x) for x in (ca, cb, cr, cl, cs))
        keep, sr = _prune_contained(sc, sc, sr, sl)
        self.sphere_centres_local, self.sphere_radii = _ro(sc[keep]), _ro(sr[keep])
        self.sphere_links, self.sphere_shapes = _ro(sl[keep].astype(np.int64)), _ro(ss[keep].astype(np.int64))
        keep, cr = _prune_contained(ca, cb, cr, cl)
        self.capsule_a_local, self.capsule_b_local = _ro(ca[keep]), _ro(cb[keep])
        self.capsule_radii = _ro(cr[keep])
        self.capsule_links, self.capsule_shapes = _ro(cl[keep].astype(np.int64)), _ro(cs[keep].astype(np.int64))
        # A flat mesh has no thickness: fall back to its cover's finest element.
        thin = min(sh.thickness for sh in self.shapes)
        self.characteristic_length = thin if thin > 0 else float(np.min(self.capsule_radii))
        self._shape_link_index = _ro(np.array([sh.link for sh in self.shapes], dtype=np.int64))
        self._shape_locals = _ro(np.stack([sh.local for sh in self.shapes]))
        self._set_self_collision_links(np.zeros((0, 2), dtype=np.int64))
        self.cover_excess = self._cover_excess()

    def _cover_excess(self, directions: int = 400) -> dict[str, float]:
        """How far each cover reaches beyond the robot's shapes, metres (the tolerance band
        within which a cover-based check may report contact that the shapes do not make).

        Analytic shapes: the largest distance from sampled boundary points of each cover
        element to its link's shapes (an estimate, accurate to the sampling). With a mesh
        shape on the link: the bound of the voxel construction instead (every voxel holds
        a point of the solid, so no point of a voxel sphere of radius R is farther than 2R
        from it, nor of a run capsule farther than 2R plus half a voxel).
        """
        # Fibonacci directions on the unit sphere: deterministic and even.
        k = np.arange(directions) + 0.5
        phi = np.arccos(1 - 2 * k / directions)
        theta = math.pi * (1 + 5**0.5) * k
        dirs = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
        excess = {}
        for name, a_loc, b_loc, radii, links in (
                ("spheres", self.sphere_centres_local, self.sphere_centres_local, self.sphere_radii, self.sphere_links),
                ("capsules", self.capsule_a_local, self.capsule_b_local, self.capsule_radii, self.capsule_links)):
            worst = 0.0
            for link in np.unique(links):
                idx = np.flatnonzero(links == link)
                shapes = [sh for sh in self.shapes if sh.link == link]
                if any(sh.kind == "mesh" for sh in shapes):
                    r = float(radii[idx].max())
                    worst = max(worst, 2 * r + (r / math.sqrt(3) if name == "capsules" else 0.0))
                    continue
                a, b, r = a_loc[idx], b_loc[idx], radii[idx]
                # Boundary of each capsule [a, b] (a sphere if a == b): spheres of its radius
                # along the segment, keeping the points on the capsule's surface.
                t = np.linspace(0.0, 1.0, 1 if name == "spheres" else 7)
                centres = a[:, None] + (b - a)[:, None] * t[None, :, None]  # (K, T, 3)
                pts = centres[:, :, None] + r[:, None, None, None] * dirs[None, None]  # (K, T, D, 3)
                pts = pts.reshape(len(idx), -1, 3)
                on_surface = point_segment_distances(pts, a[:, None], b[:, None]) >= r[:, None] * (1 - 1e-9)
                d = np.full(pts.shape[:2], np.inf)
                for sh in shapes:
                    d = np.minimum(d, _shape_distance(sh, pts.reshape(-1, 3)).reshape(d.shape))
                worst = max(worst, float(np.max(np.where(on_surface, d, 0.0))))
            excess[name] = worst
        return excess

    def _set_self_collision_links(self, link_pairs: np.ndarray) -> None:
        link_pairs = np.asarray(link_pairs, dtype=np.int64).reshape(-1, 2)
        self.self_collision_link_pairs = _ro(link_pairs)
        allowed = np.zeros((len(self.link_names),) * 2, dtype=bool)
        allowed[link_pairs[:, 0], link_pairs[:, 1]] = True
        allowed |= allowed.T

        def pairs(links: np.ndarray) -> np.ndarray:
            i, j = np.triu_indices(len(links), k=1)
            ok = allowed[links[i], links[j]]
            return _ro(np.column_stack([i[ok], j[ok]]).astype(np.int64))

        self.self_collision_pairs = pairs(np.array([s.link for s in self.shapes], dtype=np.int64))
        self.self_collision_capsule_pairs = pairs(self.capsule_links)
        self.self_collision_sphere_pairs = pairs(self.sphere_links)

    # -- kinematics

    def _as_batch(self, qs: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(qs, dtype=np.float64)
        if not q.flags.writeable:
            q = q.copy()  # one compiled signature: the kernels take writable inputs
        if q.ndim != 2 or q.shape[1] != self.dof:
            raise InputError(f"robot {self.name}: configurations must have shape (B, {self.dof}), got {q.shape}")
        return q

    @abc.abstractmethod
    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every link; qs (B, dof) -> (B, L, 4, 4) float64."""

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every link at ``q`` (dof,); (L, 4, 4) float64, scene frame."""
        return self.link_transforms_batch(np.asarray(q, dtype=np.float64)[None])[0]

    def shape_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every shape (link @ local); qs (B, dof) -> (B, S, 4, 4)."""
        links = self.link_transforms_batch(qs)
        out = np.empty((len(links), len(self.shapes), 4, 4))
        frames_kernel(links, self._shape_link_index, self._shape_locals, out)
        return out

    def shape_transforms(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every shape at ``q``; (S, 4, 4) float64, scene frame."""
        return self.shape_transforms_batch(np.asarray(q, dtype=np.float64)[None])[0]

    @staticmethod
    def _apply(links: np.ndarray, index: np.ndarray, local: np.ndarray) -> np.ndarray:
        out = np.empty((len(links), len(index), 3))
        points_kernel(links, index, local, out)
        return out

    def spheres_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sphere cover at many configurations: centres (B, K, 3) scene frame, radii (K,)."""
        links = self.link_transforms_batch(qs)
        return self._apply(links, self.sphere_links, self.sphere_centres_local), self.sphere_radii

    def spheres(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Conservative sphere cover at ``q``: centres (K, 3) scene frame, radii (K,), metres.

        Every sphere shape appears as itself; cylinders, capsules, boxes and meshes as
        overlapping spheres that together contain them; spheres inside another sphere of
        the same link are dropped.
        """
        c, r = self.spheres_batch(np.asarray(q, dtype=np.float64)[None])
        return c[0], r

    def capsules_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule cover at many configurations: a, b (B, K, 3) scene frame, radii (K,)."""
        links = self.link_transforms_batch(qs)
        return (self._apply(links, self.capsule_links, self.capsule_a_local),
                self._apply(links, self.capsule_links, self.capsule_b_local), self.capsule_radii)

    def capsules(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Conservative capsule cover at ``q``: a, b (K, 3) scene frame, radii (K,), metres.

        A sphere is a capsule with ``a == b``; a cylinder becomes the capsule on its axis
        segment with its radius; capsules inside another capsule of the same link (the
        Panda's end spheres inside its link capsules) are dropped.
        """
        a, b, r = self.capsules_batch(np.asarray(q, dtype=np.float64)[None])
        return a[0], b[0], r

    # -- self-collision

    def self_distances_batch(self, qs: np.ndarray) -> np.ndarray:
        """Signed distances of the checked capsule pairs; qs (B, dof) -> (B, P') metres
        (negative: penetration depth)."""
        return _capsule_pair_distances(self, self.self_collision_capsule_pairs, self._as_batch(qs))

    def in_self_collision_batch(self, qs: np.ndarray) -> np.ndarray:
        """Self-collision of many configurations (capsule cover); (B,) bool."""
        qs = self._as_batch(qs)
        out = np.zeros(len(qs), dtype=np.bool_)
        if len(self.self_collision_capsule_pairs):
            a, b, r = self.capsules_batch(qs)
            capsule_overlap_kernel(a, b, r, self.self_collision_capsule_pairs, out)
        return out

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether any checked pair of the capsule cover overlaps at ``q``."""
        return bool(self.in_self_collision_batch(np.asarray(q, dtype=np.float64)[None])[0])

    # -- configurations

    def with_bounds(self, lower: Sequence[float], upper: Sequence[float]) -> Robot:
        """A copy with other bounds (shape of ``self.lower``; for "se3" position bounds)."""
        lo = np.array(lower, dtype=np.float64).ravel()
        hi = np.array(upper, dtype=np.float64).ravel()
        n = len(self.lower)
        if lo.shape != (n,) or hi.shape != (n,):
            raise InputError(f"robot {self.name}: bounds must have {n} values each, got {lo.size} and {hi.size}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise InputError(f"robot {self.name}: bounds must be finite with lower < upper, got {lo.tolist()} and {hi.tolist()}")
        other = copy.copy(self)
        other.lower, other.upper = _ro(lo), _ro(hi)
        return other

    def check_configuration(self, q: Sequence[float], what: str = "configuration") -> np.ndarray:
        """Validate one configuration: ``dof`` finite numbers (a non-zero quaternion for
        "se3", returned normalised). Raises InputError naming ``what``."""
        a = np.array(q, dtype=np.float64).ravel()
        if a.shape != (self.dof,):
            raise InputError(f"{what}: robot {self.name} needs {self.dof} values, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{what}: values must be finite, got {a.tolist()}")
        if self.space == "se3":
            n = np.linalg.norm(a[3:])
            if n < 1e-9:
                raise InputError(f"{what}: the quaternion qw,qx,qy,qz must be non-zero")
            a[3:] /= n
        return a

    def within_bounds(self, q: np.ndarray) -> bool:
        """Whether ``q`` (dof,) lies within the bounds (position only for "se3")."""
        p = np.asarray(q, dtype=np.float64)[: len(self.lower)]
        return bool(np.all(p >= self.lower) and np.all(p <= self.upper))

    def random_configurations(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` configurations uniform in the bounds (uniform rotations for "se3"); (n, dof).

        Raises InputError when the bounds are infinite (give them with :meth:`with_bounds`).
        """
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise InputError(f"robot {self.name}: sampling needs finite bounds (use with_bounds)")
        p = rng.uniform(self.lower, self.upper, size=(n, len(self.lower)))
        if self.space != "se3":
            return p
        quat = rng.normal(size=(n, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        return np.hstack([p, quat])

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, t: float) -> np.ndarray:
        """The state a fraction ``t`` in [0, 1] along the straight line from q1 to q2; (dof,)."""
        a, b = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
        return a + (b - a) * t

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Euclidean distance in configuration space (OMPL's RealVectorStateSpace metric)."""
        return float(np.linalg.norm(np.asarray(q2, dtype=np.float64) - np.asarray(q1, dtype=np.float64)))

    @abc.abstractmethod
    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Upper bound on the path length of any point of the robot along the interpolation
        from q1 to q2, metres."""

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}, dof={self.dof}, space={self.space!r}, "
                f"shapes={len(self.shapes)}, spheres={len(self.sphere_radii)}, capsules={len(self.capsule_radii)})")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


class SphereRobot(Robot):
    """A ball of radius ``radius`` translating in R^3; q = (x, y, z) of its centre, in the
    frame of ``base``. Bounds default to +-inf: set them with :meth:`with_bounds`."""

    def __init__(self, radius: float, base: np.ndarray | None = None, name: str | None = None) -> None:
        if not (math.isfinite(radius) and radius > 0):
            raise InputError(f"sphere robot radius must be positive and finite, got {radius}")
        self.name = name or f"sphere:{radius:g}"
        self.radius = float(radius)
        self.dof, self.space = 3, "realvector"
        self.lower, self.upper = _ro(np.full(3, -np.inf)), _ro(np.full(3, np.inf))
        self.link_names = ["body"]
        self.base = _ro(np.eye(4) if base is None else base)
        self.shapes = [Shape("sphere", 0, np.eye(4), radius=radius)]
        self.moving_links = _ro(np.ones(1, dtype=bool))
        self._build_covers()

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transform of the ball's centre frame; qs (B, 3) -> (B, 1, 4, 4)."""
        q = self._as_batch(qs)
        out = np.empty((len(q), 1, 4, 4))
        out[:, 0] = self.base
        out[:, 0, :3, 3] = q @ self.base[:3, :3].T + self.base[:3, 3]
        return out

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Every point translates with the centre: the Euclidean distance (in the base
        frame, which ``base`` maps rigidly)."""
        return self.distance(q1, q2)


class RigidBodyRobot(Robot):
    """A rigid body (box or mesh) moving in SE(3); q = (x, y, z, qw, qx, qy, qz) of the body
    frame in the frame of ``base``. Position bounds default to +-inf: use :meth:`with_bounds`."""

    def __init__(self, shape: Shape, name: str, base: np.ndarray | None = None,
                 excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS) -> None:
        self.name = name
        self.dof, self.space = 7, "se3"
        self.lower, self.upper = _ro(np.full(3, -np.inf)), _ro(np.full(3, np.inf))
        self.link_names = ["body"]
        self.base = _ro(np.eye(4) if base is None else base)
        self.shapes = [shape]
        self.moving_links = _ro(np.ones(1, dtype=bool))
        self._build_covers(excess, voxels)
        # Every point of the body is within this distance of the body origin.
        self.body_radius = max(s.link_reach() for s in self.shapes)

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transform of the body; qs (B, 7) -> (B, 1, 4, 4) (quaternions normalised,
        a zero quaternion read as the identity)."""
        q = self._as_batch(qs)
        out = np.empty((len(q), 1, 4, 4))
        se3_fk_kernel(q, self.base, out)
        return out

    @staticmethod
    def _unit_quats(q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        a = np.asarray(q1, dtype=np.float64)[3:]
        b = np.asarray(q2, dtype=np.float64)[3:]
        a = a / np.linalg.norm(a)
        b = b / np.linalg.norm(b)
        return a, b, float(np.dot(a, b))

    def interpolate(self, q1: np.ndarray, q2: np.ndarray, t: float) -> np.ndarray:
        """Linear in position, slerp in rotation along the shorter arc (as OMPL's SO3)."""
        p1, p2 = np.asarray(q1, dtype=np.float64)[:3], np.asarray(q2, dtype=np.float64)[:3]
        a, b, dot = self._unit_quats(q1, q2)
        if dot < 0:
            b, dot = -b, -dot
        theta = math.acos(min(1.0, dot))
        if theta < 1e-9:
            quat = a + (b - a) * t
        else:
            quat = (math.sin((1 - t) * theta) * a + math.sin(t * theta) * b) / math.sin(theta)
        return np.concatenate([p1 + (p2 - p1) * t, quat / np.linalg.norm(quat)])

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """OMPL's SE3StateSpace metric: ``|p2 - p1| + acos(|<quat1, quat2>|)`` (the SO3 part
        is half the rotation angle, radians, with weight 1)."""
        p = np.asarray(q2, dtype=np.float64)[:3] - np.asarray(q1, dtype=np.float64)[:3]
        _, _, dot = self._unit_quats(q1, q2)
        return float(np.linalg.norm(p)) + math.acos(min(1.0, abs(dot)))

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """``|dp| + angle * body_radius``: the translation plus the arc of the farthest point
        under slerp (constant rotation axis, total angle ``2 acos(|<quat1, quat2>|)``)."""
        p = np.asarray(q2, dtype=np.float64)[:3] - np.asarray(q1, dtype=np.float64)[:3]
        _, _, dot = self._unit_quats(q1, q2)
        angle = 2.0 * math.acos(min(1.0, abs(dot)))
        return float(np.linalg.norm(p)) + angle * self.body_radius


# ---- URDF -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str  # revolute, continuous, prismatic, fixed
    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,) unit
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # (joint, multiplier, offset)


def _floats(text: str | None, n: int, what: str, path: Path, default: Sequence[float] | None = None) -> np.ndarray:
    if text is None:
        if default is None:
            raise InputError(f"{what} is missing", path)
        return np.array(default, dtype=np.float64)
    try:
        v = np.array([float(t) for t in text.split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"{what} must be {n} numbers, got {text!r}", path) from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{what} must be {n} finite numbers, got {text!r}", path)
    return v


def _float(el: ET.Element, attr: str, what: str, path: Path, default: float | None = None) -> float:
    text = el.get(attr)
    if text is None and default is not None:
        return default
    return float(_floats(text, 1, f"{what} {attr!r}", path)[0])


def _origin(el: ET.Element | None, what: str, path: Path) -> np.ndarray:
    o = None if el is None else el.find("origin")
    if o is None:
        return np.eye(4)
    return pose_matrix(_floats(o.get("xyz"), 3, f"{what} origin xyz", path, (0, 0, 0)),
                       _floats(o.get("rpy"), 3, f"{what} origin rpy", path, (0, 0, 0)))


def _resolve_mesh(filename: str, urdf: Path) -> Path:
    """A mesh file name of a URDF: relative to the URDF, ``file://``, or ``package://pkg/rel``
    looked up as ``rel`` beside the URDF and in its parent directories."""
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    if filename.startswith("package://"):
        rel = filename[len("package://"):].split("/", 1)
        rel_path = rel[1] if len(rel) == 2 else rel[0]
        for d in [urdf.parent, *urdf.parent.parents]:
            for cand in (d / rel_path, d / filename[len("package://"):]):
                if cand.is_file():
                    return cand
        return urdf.parent / rel_path
    p = Path(filename)
    return p if p.is_absolute() else urdf.parent / p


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
    except Exception as e:  # trimesh raises many types for unreadable files
        raise InputError(f"cannot read mesh: {e}", p) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("mesh has no triangles", p)
    return np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _geometry(el: ET.Element, link: int, local: np.ndarray, what: str, path: Path) -> Shape:
    g = el.find("geometry")
    if g is None or len(g) == 0:
        raise InputError(f"{what} has no geometry", path)
    geo = g[0]
    kind = geo.tag

    def positive(value: float, attr: str) -> float:
        if not value > 0:
            raise InputError(f"{what} {kind} {attr} must be positive, got {value}", path)
        return value

    if kind == "sphere":
        return Shape("sphere", link, local, radius=positive(_float(geo, "radius", what, path), "radius"))
    if kind in ("cylinder", "capsule"):
        return Shape(kind, link, local, radius=positive(_float(geo, "radius", what, path), "radius"),
                     length=positive(_float(geo, "length", what, path), "length"))
    if kind == "box":
        size = _floats(geo.get("size"), 3, f"{what} box size", path)
        if not np.all(size > 0):
            raise InputError(f"{what} box size must be positive, got {size.tolist()}", path)
        return Shape("box", link, local, size=size)
    if kind == "mesh":
        filename = geo.get("filename")
        if not filename:
            raise InputError(f"{what} mesh has no filename", path)
        scale = _floats(geo.get("scale"), 3, f"{what} mesh scale", path, (1, 1, 1))
        mesh_path = _resolve_mesh(filename, path)
        if not mesh_path.is_file():
            raise InputError(f"{what} mesh file {filename!r} not found (looked for {mesh_path})", path)
        v, f = load_mesh(mesh_path, scale)
        return Shape("mesh", link, local, vertices=v, faces=f)
    raise InputError(f"{what} has unsupported geometry <{kind}>", path)


class ArmRobot(Robot):
    """A robot arm (a tree of links) from a URDF, with compiled, batched forward kinematics.

    Every revolute, continuous or prismatic joint that is neither a mimic joint nor held
    is a configuration coordinate, in depth-first order from the root (children in document
    order). Continuous joints get bounds [-pi, pi] (OMPL's real-vector space has no wrap).
    Only ``<collision>`` elements are read; visuals are ignored.

    Self-collision is checked between links that are not adjacent (a joint connects them,
    links without geometry being merged into their parent, as MoveIt does), not rigidly
    connected (no active joint between them: their distance never changes), not in
    collision at the ready configuration ("default"), and not in collision in at least
    ``ALWAYS_FRACTION`` of ``samples`` random configurations ("always") -- the filters of
    MoveIt's setup assistant, computed on the capsule cover. Pairs that never collided in
    the samples are still checked (MoveIt would also drop them; it is cheap to keep them
    and it is the safe choice). ``self_collision_report`` counts the link pairs per reason.

    Parameters
    ----------
    urdf : path
    base : (4, 4) float64, optional
        Root link in the scene frame.
    hold : dict, optional
        Joint name -> value for joints held fixed (their mimic followers follow).
    name : str, optional
    ready : (dof,) float64, optional
        The ready configuration; defaults to zeros clipped into the limits.
    excess, voxels : cover resolution (see :func:`shape_covers`).
    samples, seed : the self-collision filter's sampling.
    """

    def __init__(self, urdf: str | os.PathLike, base: np.ndarray | None = None,
                 hold: dict[str, float] | None = None, name: str | None = None,
                 ready: Sequence[float] | None = None, excess: float = COVER_EXCESS,
                 voxels: int = MESH_VOXELS, samples: int = SELF_COLLISION_SAMPLES,
                 seed: int = SELF_COLLISION_SEED) -> None:
        path = Path(urdf)
        self.urdf_path = path
        self.name = name or f"urdf:{path}"
        self.space = "realvector"
        self.base = _ro(np.eye(4) if base is None else base)
        self._parse(path, dict(hold or {}))
        self._build_covers(excess, voxels)
        self._reach = self._joint_reach()
        self._joint_links = _ro(np.flatnonzero(self._jtype != 0))
        anc = np.zeros((len(self.link_names), len(self.link_names)), dtype=bool)  # anc[k, i]: i at or above k
        for k in range(len(self.link_names)):
            i = k
            while i >= 0:
                anc[k, i] = True
                i = self._parent[i]
        self._sphere_ancestors = _ro(anc[self.sphere_links][:, self._joint_links])
        self.moving_links = _ro(np.any(anc[:, self._joint_links], axis=1))
        if ready is None:
            r = np.clip(np.zeros(self.dof), self.lower, self.upper)
        else:
            r = np.array(ready, dtype=np.float64)
            if r.shape != (self.dof,):
                raise InputError(f"ready configuration needs {self.dof} values, got {r.size}", path)
        self.ready_configuration = _ro(r)
        link_pairs, self.self_collision_report = self._filter_self_collision(samples, seed)
        self._set_self_collision_links(link_pairs)

    # -- parsing

    def _parse(self, path: Path, hold: dict[str, float]) -> None:
        if not path.is_file():
            raise InputError("URDF file not found", path)
        try:
            root = ET.parse(path).getroot()
        except ET.ParseError as e:
            raise InputError(f"not valid XML: {e}", path) from None
        if root.tag != "robot":
            raise InputError(f"URDF root element must be <robot>, got <{root.tag}>", path)
        link_els = {}
        for el in root.findall("link"):
            n = el.get("name")
            if not n:
                raise InputError("a <link> has no name", path)
            if n in link_els:
                raise InputError(f"link {n!r} is defined twice", path)
            link_els[n] = el
        if not link_els:
            raise InputError("URDF has no links", path)
        joints: dict[str, _Joint] = {}
        by_child: dict[str, _Joint] = {}
        for el in root.findall("joint"):
            jn = el.get("name")
            kind = el.get("type")
            if not jn:
                raise InputError("a <joint> has no name", path)
            what = f"joint {jn!r}"
            if kind not in ("revolute", "continuous", "prismatic", "fixed"):
                raise InputError(f"{what} has unsupported type {kind!r} (revolute, continuous, prismatic, fixed)", path)
            p_el, c_el = el.find("parent"), el.find("child")
            parent = None if p_el is None else p_el.get("link")
            child = None if c_el is None else c_el.get("link")
            for role, ln in (("parent", parent), ("child", child)):
                if ln not in link_els:
                    raise InputError(f"{what} {role} link {ln!r} is not defined", path)
            if child in by_child:
                raise InputError(f"link {child!r} is the child of two joints", path)
            a_el = el.find("axis")
            axis = _floats(None if a_el is None else a_el.get("xyz"), 3, f"{what} axis", path, (1, 0, 0))
            if kind != "fixed" and np.linalg.norm(axis) < 1e-9:
                raise InputError(f"{what} axis must be non-zero", path)
            axis = axis / max(np.linalg.norm(axis), 1e-300)
            lower, upper = -math.pi, math.pi
            if kind in ("revolute", "prismatic"):
                lim = el.find("limit")
                if lim is None:
                    raise InputError(f"{what} ({kind}) needs a <limit>", path)
                lower = _float(lim, "lower", what + " limit", path, 0.0)
                upper = _float(lim, "upper", what + " limit", path, 0.0)
                if lower > upper:
                    raise InputError(f"{what} limit lower {lower} > upper {upper}", path)
            m_el = el.find("mimic")
            mimic = None
            if m_el is not None and kind != "fixed":
                mimic = (m_el.get("joint") or "", _float(m_el, "multiplier", what + " mimic", path, 1.0),
                         _float(m_el, "offset", what + " mimic", path, 0.0))
            j = _Joint(jn, kind, parent, child, _origin(el, what, path), axis, lower, upper, mimic)
            if jn in joints:
                raise InputError(f"joint {jn!r} is defined twice", path)
            joints[jn] = j
            by_child[child] = j
        for jn in hold:
            if jn not in joints or joints[jn].kind == "fixed":
                raise InputError(f"cannot hold joint {jn!r}: no such movable joint", path)
        roots = [n for n in link_els if n not in by_child]
        if len(roots) != 1:
            raise InputError(f"URDF must have exactly one root link, found {len(roots)}: {roots[:5]}", path)
        children: dict[str, list[_Joint]] = {n: [] for n in link_els}
        for j in joints.values():
            children[j.parent].append(j)
        order: list[str] = []
        stack = [roots[0]]
        while stack:
            n = stack.pop()
            order.append(n)
            stack.extend(j.child for j in reversed(children[n]))
        if len(order) != len(link_els):
            raise InputError("URDF link graph has a cycle or disconnected links", path)
        index = {n: i for i, n in enumerate(order)}
        self.link_names = order
        L = len(order)
        self._parent = np.full(L, -1, dtype=np.int64)
        self._origin = np.broadcast_to(np.eye(4), (L, 4, 4)).copy()
        self._jtype = np.zeros(L, dtype=np.int64)  # 0 fixed, 1 revolute, 2 prismatic
        self._axis = np.zeros((L, 3))
        self._travel = np.zeros(L)  # largest |value| of a prismatic joint
        # Active joints in link order.
        active = [by_child[n] for n in order[1:] if by_child[n].kind != "fixed"
                  and by_child[n].mimic is None and by_child[n].name not in hold]
        self.joint_names = [j.name for j in active]
        self.dof = len(active)
        if self.dof == 0:
            raise InputError("URDF has no movable joints", path)
        self.lower = _ro(np.array([j.lower for j in active]))
        self.upper = _ro(np.array([j.upper for j in active]))
        col = {j.name: k for k, j in enumerate(active)}
        # Each joint's value is A @ q + c (held joints: constant; mimic joints: follow).
        affine: dict[str, tuple[np.ndarray, float]] = {}

        def value_map(jn: str, seen: tuple[str, ...] = ()) -> tuple[np.ndarray, float]:
            if jn in affine:
                return affine[jn]
            if jn in seen or jn not in joints:
                raise InputError(f"mimic joint chain {' -> '.join(seen + (jn,))} is broken or cyclic", path)
            j = joints[jn]
            row = np.zeros(self.dof)
            if j.name in hold:
                res = (row, float(hold[j.name]))
            elif j.kind == "fixed":
                res = (row, 0.0)
            elif j.mimic is not None:
                m_row, m_c = value_map(j.mimic[0], seen + (jn,))
                res = (j.mimic[1] * m_row, j.mimic[1] * m_c + j.mimic[2])
            else:
                row[col[jn]] = 1.0
                res = (row, 0.0)
            affine[jn] = res
            return res

        A = np.zeros((L, self.dof))
        c = np.zeros(L)
        self.shapes = []
        self._moving = np.zeros(L, dtype=bool)
        for i, n in enumerate(order):
            for k, cel in enumerate(link_els[n].findall("collision")):
                what = f"link {n!r} collision {k}"
                self.shapes.append(_geometry(cel, i, _origin(cel, what, path), what, path))
            if i == 0:
                continue
            j = by_child[n]
            self._parent[i] = index[j.parent]
            row, const = value_map(j.name)
            kind = 0 if j.kind == "fixed" else (2 if j.kind == "prismatic" else 1)
            origin = j.origin.copy()
            if kind and not np.any(row):
                # A held joint (or a mimic of one) is a fixed joint at its value.
                origin = origin @ _joint_motion(kind, j.axis, const)
                kind, const = 0, 0.0
            self._jtype[i], self._axis[i], self._origin[i] = kind, j.axis, origin
            A[i], c[i] = row, const
            self._moving[i] = kind != 0
            if kind == 2:
                self._travel[i] = float(np.abs(row) @ np.maximum(np.abs(self.lower), np.abs(self.upper))) + abs(const)
        if not self.shapes:
            raise InputError("URDF has no collision geometry", path)
        self._A, self._c = A, c
        for name in ("_parent", "_origin", "_jtype", "_axis", "_A", "_c"):
            setattr(self, name, _ro(getattr(self, name)))

    # -- kinematics

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every link; qs (B, dof) radians/metres -> (B, L, 4, 4).

        Joint values outside the limits are not clipped (kinematics does not care).
        """
        q = self._as_batch(qs)
        out = np.empty((len(q), len(self.link_names), 4, 4))
        arm_fk_kernel(q, self._A, self._c, self._parent, self._origin, self._jtype, self._axis, self.base, out)
        return out

    def _joint_reach(self) -> np.ndarray:
        """Per link i (its joint): an upper bound on the distance from link i's origin (on the
        joint axis) to any point of the links at or below i, for every configuration (the
        chain stretched out: joint offsets plus prismatic travel plus the shapes' reach)."""
        L = len(self.link_names)
        own = np.zeros(L)
        for s in self.shapes:
            own[s.link] = max(own[s.link], s.link_reach())
        step = np.linalg.norm(self._origin[:, :3, 3], axis=1) + self._travel
        reach = own.copy()
        # Children come after parents in link order: accumulate bottom-up.
        for i in range(L - 1, 0, -1):
            p = self._parent[i]
            reach[p] = max(reach[p], step[i] + reach[i])
        return reach

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Upper bound on the path length of any robot point from q1 to q2 (straight line
        in joint space), metres.

        A point p moves at most ``sum_j |dv_j| * l_j`` where dv_j is joint j's change and
        l_j bounds p's distance from joint j's axis along the motion (1 for prismatic
        joints). Seen from link j, p moves only through the joints below j, so
        ``l_j <= dist(p, axis_j) at q1 + (that motion's own bound)``: a backward recursion
        over p's joints, evaluated on the sphere cover (distance of the centre plus the
        radius) and capped by ``reach_j`` (the arm stretched out). Done from q1 and from
        q2 (the reversed motion), keeping the smaller bound per sphere.
        """
        a = np.asarray(q1, dtype=np.float64)
        b = np.asarray(q2, dtype=np.float64)
        dv = np.abs((b - a) @ self._A.T)[self._joint_links]
        links = self.link_transforms_batch(np.stack([a, b]))
        centres = self._apply(links, self.sphere_links, self.sphere_centres_local)
        return arm_displacement_kernel(links, centres, self.sphere_radii, self._joint_links, self._jtype,
                                        self._axis, self._reach, self._sphere_ancestors, dv)

    # -- self-collision filter

    def _filter_self_collision(self, samples: int, seed: int) -> tuple[np.ndarray, dict[str, int]]:
        L = len(self.link_names)
        has_geo = np.zeros(L, dtype=bool)
        has_geo[self.capsule_links] = True
        # Parent with geometry (links without geometry merged into their parent).
        geo_parent = np.full(L, -1)
        for i in range(1, L):
            p = self._parent[i]
            while p > 0 and not has_geo[p]:
                p = self._parent[p]
            geo_parent[i] = p
        # Nearest ancestor joint that moves, per link (for rigid connections).
        body = np.arange(L)
        for i in range(1, L):
            if not self._moving[i]:
                body[i] = body[self._parent[i]]
        report = {"adjacent": 0, "rigid": 0, "default": 0, "always": 0, "never": 0, "checked": 0}
        self.self_collision_fraction: dict[tuple[str, str], float] = {}
        cand = []
        for i in range(L):
            for j in range(i + 1, L):
                if not (has_geo[i] and has_geo[j]):
                    continue
                if geo_parent[j] == i or geo_parent[i] == j:
                    report["adjacent"] += 1
                elif body[i] == body[j]:
                    report["rigid"] += 1
                else:
                    cand.append((i, j))
        cand_arr = np.array(cand, dtype=np.int64).reshape(-1, 2)
        if len(cand_arr) == 0:
            return cand_arr, report
        dist = _pair_link_distances(self, cand_arr, self.ready_configuration[None])[0]
        default = dist < 0
        rng = np.random.default_rng(seed)
        qs = rng.uniform(self.lower, self.upper, size=(samples, self.dof))
        frac = np.zeros(len(cand_arr))
        for chunk in np.array_split(qs, max(1, samples // 1000)):
            if len(chunk):
                frac += np.sum(_pair_link_distances(self, cand_arr, chunk) < 0, axis=0)
        frac /= max(samples, 1)
        always = ~default & (frac >= ALWAYS_FRACTION) if samples else np.zeros(len(cand_arr), dtype=bool)
        keep = ~default & ~always
        report["default"] = int(default.sum())
        report["always"] = int(always.sum())
        report["never"] = int(np.sum(keep & (frac == 0)))
        report["checked"] = int(keep.sum())
        self.self_collision_fraction = {(self.link_names[i], self.link_names[j]): float(f)
                                        for (i, j), f in zip(cand_arr, frac)}
        return cand_arr[keep], report


def _capsule_pair_distances(robot: Robot, pairs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Signed distances of capsule-cover pairs; qs (B, dof) -> (B, P) metres."""
    out = np.empty((len(qs), len(pairs)))
    if len(pairs):
        a, b, r = robot.capsules_batch(qs)
        capsule_pairs_kernel(a, b, r, _ro(np.array(pairs, dtype=np.int64)), out)
    return out


def _pair_link_distances(robot: Robot, link_pairs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Smallest signed capsule distance per link pair; (B, P) metres."""
    links = robot.capsule_links
    pairs, owner = [], []
    for k, (i, j) in enumerate(link_pairs):
        ii, jj = np.meshgrid(np.flatnonzero(links == i), np.flatnonzero(links == j), indexing="ij")
        pairs.append(np.column_stack([ii.ravel(), jj.ravel()]))
        owner.append(np.full(ii.size, k))
    pairs_arr, owner_arr = np.concatenate(pairs), np.concatenate(owner)
    d = _capsule_pair_distances(robot, pairs_arr, qs)
    out = np.full((len(qs), len(link_pairs)), np.inf)
    np.minimum.at(out.T, owner_arr, d.T)
    return out


def _joint_motion(kind: int, axis: np.ndarray, value: float) -> np.ndarray:
    t = np.eye(4)
    if kind == 1:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        t[:3, :3] = np.eye(3) + math.sin(value) * k + (1 - math.cos(value)) * (k @ k)
    elif kind == 2:
        t[:3, 3] = axis * value
    return t


# ---- fused-kernel programs --------------------------------------------------------------------

def kernel_program(robot: Robot) -> ProgramBuilder | None:
    """The robot's part of a fused-kernel program (see :mod:`planning.kernels`): bounds,
    base, kinematics, the self-collision capsules and pairs, what the displacement bound
    reads, and scratch space. Checkers add their own slots and build it.

    Returns None for a robot of any other type than the three here (a subclass may change
    the kinematics): the checkers then call the robot's methods instead.
    """
    kind = {SphereRobot: ROBOT_SPHERE, RigidBodyRobot: ROBOT_SE3, ArmRobot: ROBOT_ARM}.get(type(robot))
    if kind is None:
        return None
    p = ProgramBuilder()
    links, dof = len(robot.link_names), int(robot.dof)
    pairs = robot.self_collision_capsule_pairs
    p.meta[M_ROBOT] = kind
    # Robot.in_self_collision tests the capsule pairs; the checkers skip it without shape pairs
    p.meta[M_SELF] = int(len(robot.self_collision_pairs) > 0 and len(pairs) > 0)
    p.floats(S_LOWER, robot.lower)
    p.floats(S_UPPER, robot.upper)
    p.floats(S_BASE, robot.base)
    p.scratch(S_LINKS1, (1, links, 4, 4))
    p.scratch(S_LINKS2, (2, links, 4, 4))
    p.scratch(S_Q1, (1, dof))
    p.scratch(S_Q2, (2, dof))
    p.scratch(S_QX, (dof,))
    p.ints(S_SC_LINKS, robot.capsule_links)
    p.floats(S_SC_A, robot.capsule_a_local)
    p.floats(S_SC_B, robot.capsule_b_local)
    p.floats(S_SC_R, robot.capsule_radii)
    p.ints(S_SC_PAIRS, np.asarray(pairs).reshape(-1, 2))
    p.scratch(S_SC_OUTA, (1, len(robot.capsule_radii), 3))
    p.scratch(S_SC_OUTB, (1, len(robot.capsule_radii), 3))
    if kind == ROBOT_SE3:
        p.floats(S_BODY_RADIUS, [robot.body_radius])
    if kind == ROBOT_ARM:
        p.floats(S_ARM_A, robot._A)
        p.floats(S_ARM_C, robot._c)
        p.ints(S_ARM_PARENT, robot._parent)
        p.floats(S_ARM_ORIGIN, robot._origin)
        p.ints(S_ARM_JTYPE, robot._jtype)
        p.floats(S_ARM_AXIS, robot._axis)
        p.ints(S_D_LINKS, robot.sphere_links)
        p.floats(S_D_LOCAL, robot.sphere_centres_local)
        p.floats(S_D_RADII, robot.sphere_radii)
        p.ints(S_D_JOINTS, robot._joint_links)
        p.floats(S_D_REACH, robot._reach)
        p.ints(S_D_ANCESTORS, robot._sphere_ancestors)
        p.scratch(S_D_CENTRES, (2, len(robot.sphere_radii), 3))
        p.scratch(S_D_DV, (len(robot._joint_links),))
    return p


# ---- specs ----------------------------------------------------------------------------------

def _base_matrix(base: Sequence[float] | None) -> np.ndarray:
    if base is None:
        return np.eye(4)
    b = np.array(base, dtype=np.float64).ravel()
    if b.size not in (3, 6) or not np.all(np.isfinite(b)):
        raise InputError(f"robot base must be x,y,z or x,y,z,roll,pitch,yaw (finite), got {b.tolist()}")
    return pose_matrix(b[:3], b[3:] if b.size == 6 else (0.0, 0.0, 0.0))


def _spec_numbers(spec: str, text: str, n: int) -> list[float]:
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
        raise InputError(f"robot spec {spec!r}: expected {n} positive number{'s' if n > 1 else ''} after the colon")
    return v


@lru_cache(maxsize=16)
def _arm(urdf: str, base: tuple[float, ...], hold: tuple[tuple[str, float], ...], name: str,
         ready: tuple[float, ...] | None) -> ArmRobot:
    # The self-collision filter samples thousands of configurations; build each arm once.
    return ArmRobot(urdf, base=np.array(base).reshape(4, 4), hold=dict(hold), name=name, ready=ready)


def make_robot(spec: str, base: Sequence[float] | None = None) -> Robot:
    """A robot from its command-line spec.

    Parameters
    ----------
    spec : str
        ``sphere:R`` (ball of radius R in R^3), ``box:X,Y,Z`` (box of full edges X, Y, Z in
        SE(3)), ``mesh:PATH`` (a mesh file's body in SE(3)), ``urdf:PATH`` (an arm, every
        non-mimic joint active), ``panda`` or ``panda:OPENING`` (the bundled Franka Panda,
        7 dof, fingers held at OPENING metres each, default 0.04).
    base : sequence of float, optional
        Base pose ``x, y, z[, roll, pitch, yaw]`` (metres, radians, URDF rpy) placing the
        arm's root, or the sphere/body workspace origin, in the scene.

    Returns
    -------
    Robot
        Sphere and rigid-body robots come with infinite bounds; set them with
        ``with_bounds``. Arms are cached: equal specs share one (immutable) robot.

    Raises
    ------
    InputError
        A spec that does not parse, names a missing file, or has bad numbers.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"robot spec {spec!r}: expected sphere:R, box:X,Y,Z, mesh:PATH, urdf:PATH or panda")
    b = _base_matrix(base)
    kind, _, arg = spec.strip().partition(":")
    kind = kind.lower()
    if kind == "sphere":
        (r,) = _spec_numbers(spec, arg, 1)
        return SphereRobot(r, base=b, name=spec)
    if kind == "box":
        size = _spec_numbers(spec, arg, 3)
        return RigidBodyRobot(Shape("box", 0, np.eye(4), size=np.array(size)), name=spec, base=b)
    if kind == "mesh":
        if not arg:
            raise InputError(f"robot spec {spec!r}: expected mesh:PATH")
        v, f = load_mesh(arg)
        return RigidBodyRobot(Shape("mesh", 0, np.eye(4), vertices=v, faces=f), name=spec, base=b)
    if kind == "urdf":
        if not arg:
            raise InputError(f"robot spec {spec!r}: expected urdf:PATH")
        p = Path(arg).resolve()
        if not p.is_file():
            raise InputError(f"robot spec {spec!r}: URDF file not found", arg)
        return _arm(str(p), tuple(b.ravel()), (), spec, None)
    if kind == "panda":
        opening = PANDA_DEFAULT_OPENING
        if arg:
            try:
                opening = float(arg)
            except ValueError:
                opening = math.nan
            if not 0.0 <= opening <= 0.04:
                raise InputError(f"robot spec {spec!r}: the finger opening must be in [0, 0.04] metres")
        import fixtures

        return _arm(str(fixtures.PANDA_URDF), tuple(b.ravel()), ((PANDA_FINGER_JOINT, opening),), spec, PANDA_READY)
    raise InputError(f"robot spec {spec!r}: unknown robot kind {kind!r} (sphere:R, box:X,Y,Z, mesh:PATH, urdf:PATH, panda)")
