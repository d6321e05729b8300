"""Benchmark-only collision scenes for dense path re-checking: :class:`ScreenedMesh` (the
raw-mesh FCL scene behind an exact distance-grid screen) and :class:`TruthScene` (a
simulated scene's ground truth in FCL). Both answer ``collide_batch`` like a scene."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from worldmodel.primitives import Primitive

from .protocol import RobotLike
from .scene import CollisionScene, model_scene, raw_mesh_scene


class GroundTruth(Protocol):
    """A simulated scene that knows its true geometry (``fixtures.scanner.SimulatedScan``)."""

    #: The scene's solid objects (boxes, cylinders, plane prisms) as primitives.
    objects: Sequence[Primitive]
    #: Its rough surfaces (height fields), each with ``to_mesh()``.
    rough: Sequence[Any]


def _barycentric_grid(n: int) -> np.ndarray:
    """Barycentric weights (S, 3) of the points (i/n, j/n) with i + j <= n."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    a = i[keep] / n
    b = j[keep] / n
    return np.column_stack([1.0 - a - b, a, b])


def triangle_samples(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points (M, 3) on every triangle such that each point of the triangle lies within
    ``spacing`` of one of them (a barycentric grid whose cells' longest edge is <= spacing)."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    n = np.maximum(1, np.ceil(longest / spacing)).astype(np.int64)
    out = []
    for k in np.unique(n):
        w = _barycentric_grid(int(k))
        out.append(np.einsum("sk,tkd->tsd", w, tri[n == k]).reshape(-1, 3))
    return np.vstack(out) if out else np.zeros((0, 3))


class ScreenedMesh:
    """``collide_batch`` of a raw-mesh :class:`~planning.collision.CollisionScene` with an
    exact screen in front of FCL, for the dense re-checking of paths (thousands of states
    per path; through python-fcl an arm state against the raw BVH costs ~0.3 ms).

    The screen is a distance grid: the voxels (side ``h``) holding points sampled on every
    triangle no more than ``h / 2`` apart, and the Euclidean distance transform of the rest.
    For a point ``p`` in a voxel at grid distance ``D`` from the nearest occupied voxel, the
    distance from ``p`` to the mesh is at least ``D - (sqrt(3) + 1/2) h`` (half a voxel
    diagonal at each end, half a sample spacing). The robot's sphere cover contains its FCL
    shapes, so a state all of whose checked cover spheres clear that bound is collision-free
    in the FCL scene; only the other states go to FCL, and the answers are FCL's, state for
    state. The links the scene does not check (a mounted arm's base) are left out of the
    screen as they are out of the scene's check. Outside the grid (padded by the largest
    cover radius) nothing can touch the mesh.
    """

    MAX_VOXELS = 8_000_000
    MIN_CELL = 0.005

    def __init__(self, scene: CollisionScene, vertices: np.ndarray, faces: np.ndarray, robot: RobotLike,
                 cell: float | None = None) -> None:
        from scipy.ndimage import distance_transform_edt

        self.scene = scene
        ignored = set(scene.ignored_links(robot))
        self.mask = np.array([robot.link_names[k] not in ignored for k in robot.sphere_links], dtype=bool)
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        self.screened = 0
        self.passed = 0
        self.grid = None
        if len(f) == 0 or not np.any(self.mask):
            return
        used = v[np.unique(f)]
        lo, hi = used.min(axis=0), used.max(axis=0)
        rmax = float(np.max(np.asarray(robot.sphere_radii)[self.mask]))
        extent = hi - lo
        if cell is None:
            cell = max(self.MIN_CELL, float(np.prod(extent + 2 * rmax) / self.MAX_VOXELS) ** (1 / 3))
        h = float(cell)
        pad = rmax + 2 * h
        self.cell = h
        self.origin = lo - pad
        self.shape = np.ceil((extent + 2 * pad) / h).astype(np.int64) + 1
        occupied = np.zeros(tuple(self.shape), dtype=bool)
        pts = triangle_samples(v, f, h / 2)
        idx = np.floor((pts - self.origin) / h).astype(np.int64)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        self.grid = (distance_transform_edt(~occupied) * h).astype(np.float32)
        self.slack = (math.sqrt(3.0) + 0.5) * h

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        out = np.zeros(len(qs), dtype=bool)
        if self.grid is None:
            return out
        c, r = robot.spheres_batch(qs)
        c = c[:, self.mask]
        r = np.asarray(r, dtype=np.float64)[self.mask]
        idx = np.floor((c - self.origin) / self.cell).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < self.shape), axis=2)
        idx = np.clip(idx, 0, self.shape - 1)
        d = np.where(inside, self.grid[idx[..., 0], idx[..., 1], idx[..., 2]].astype(np.float64), np.inf)
        cand = ~np.all(d - self.slack > r, axis=1)
        self.screened += int(np.sum(~cand))
        self.passed += int(np.sum(cand))
        if np.any(cand):
            out[cand] = self.scene.collide_batch(robot, qs[cand])
        return out


class TruthScene:
    """The ground truth of a simulated scene, for dense path checks: its objects (solid
    boxes and cylinders, plane prisms) and its rough surfaces (height fields, as BVHs) in
    FCL, against the robot's exact shapes (not the conservative cover the compiled
    checker tests). ``collide_batch`` like a scene."""

    def __init__(self, sim: GroundTruth) -> None:
        self.objects = model_scene(sim.objects) if len(sim.objects) else None
        meshes = [h.to_mesh() for h in sim.rough]
        self.rough = [raw_mesh_scene(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
                      for m in meshes if len(m.faces)]

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        out = np.zeros(len(qs), dtype=bool)
        if self.objects is not None:
            out |= np.asarray(self.objects.collide_batch(robot, qs), dtype=bool)
        for scene in self.rough:
            todo = ~out
            if np.any(todo):
                out[todo] = scene.collide_batch(robot, qs[todo])
        return out

