"""Re-checking paths against the raw triangulated scan at a cost that follows the path.

A path re-check at 1 mm steps poses the robot a few hundred to a few thousand times; an FCL
BVH of the whole raw scan (400 000 triangles for the mug) takes seconds to build and a
distance query against it milliseconds, so most of that work is spent on triangles far
from the path. :class:`RawScanChecker` builds a uniform grid of the triangles' bounding
boxes once (one compiled pass over the faces, :func:`planning.kernels.triangle_grid_build`)
and, for a given robot and set of states, collects the triangles whose boxes overlap the
boxes of the robot's FCL shapes at those states (grown by a distance ``reach``). Only those
go into an FCL scene (:func:`planning.collision.scene.raw_mesh_scene`), which answers the re-check.

Exactly as safe as the whole scan: a triangle that touches a shape has a box that overlaps
the shape's box, so every triangle that can touch the robot at a checked state is in the
local scene, and FCL's answers (collide: the same narrow phase on the same triangles) are
those of the full scene. A triangle left out is farther than ``reach`` from every checked
state, so a minimum distance below ``reach`` is the full scene's too. A mounted arm's base
links are not checked in the full scene when they touch it in nearly every sampled
configuration (:func:`planning.collision.robotstate.ignored_links`); the triangles that decision needs (of
the links whose boxes touch triangles often enough to qualify) are added, so the local
scene ignores the same links.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from ..kernels import (
    triangle_boxes,
    triangle_grid_build,
    triangle_grid_query,
    triangle_grid_touch,
)
from .protocol import RobotLike
from .robotstate import ALWAYS_FRACTION, MOUNT_SAMPLES, MOUNT_SEED, moving_links
from .scene import CollisionScene, mesh_arrays, raw_mesh_scene

if TYPE_CHECKING:
    from worldmodel.scan import Scan

# Grid cells: at most this many, and no smaller than the median triangle box (so that a
# triangle is listed in few cells).
MAX_CELLS = 2_000_000
# Shape boxes grow by this much beyond their exact extent (rounding of the poses).
BOX_PAD = 1e-6
# The code whose source decides a cached checker (worldmodel.cache.source_digest: the
# triangulation and this index) and the libraries it calls (scipy's Delaunay for scans
# without a grid).
_RAW_CODE = ("worldmodel.mesh", "worldmodel.scan", "worldmodel.tolerances", "planning.collision.rawscan",
             "planning.collision.scene", "planning.kernels")
_RAW_LIBRARIES = ("numpy", "scipy", "numba")


def _narrow(a: np.ndarray) -> np.ndarray:
    """An int64 index array as int32 when its values fit (half the bytes on disk)."""
    if a.size and (int(a.min()) < np.iinfo(np.int32).min or int(a.max()) > np.iinfo(np.int32).max):
        return a
    return a.astype(np.int32)


def shape_local_boxes(robot: RobotLike) -> tuple[np.ndarray, np.ndarray]:
    """Centres (S, 3) and half extents (S, 3) of the robot's FCL shapes in their own frames
    (FCL's conventions: cylinders and capsules along z, capsule ``length`` between the cap
    centres, box full edges)."""
    centres, halves = [], []
    for s in robot.shapes:
        c = np.zeros(3)
        if s.kind == "sphere":
            h = np.full(3, s.radius)
        elif s.kind == "cylinder":
            h = np.array([s.radius, s.radius, s.length / 2])
        elif s.kind == "capsule":
            h = np.array([s.radius, s.radius, s.length / 2 + s.radius])
        elif s.kind == "box":
            h = np.asarray(s.size, dtype=np.float64) / 2
        elif s.kind == "mesh":
            v = np.asarray(s.vertices, dtype=np.float64)
            c, h = (v.min(axis=0) + v.max(axis=0)) / 2, (v.max(axis=0) - v.min(axis=0)) / 2
        else:
            raise ValueError(f"robot shape kind {s.kind!r} is not supported")
        centres.append(c)
        halves.append(h)
    return np.array(centres, dtype=np.float64).reshape(-1, 3), np.array(halves, dtype=np.float64).reshape(-1, 3)


def shape_boxes(robot: RobotLike, qs: np.ndarray, pad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World boxes (lo, hi), each (B, S, 3), of the robot's FCL shapes at configurations
    ``qs`` (B, dof), grown by ``pad`` metres."""
    t = np.asarray(robot.shape_transforms_batch(np.atleast_2d(np.asarray(qs, dtype=np.float64))))
    c, h = shape_local_boxes(robot)
    rot = t[..., :3, :3]
    centre = np.einsum("bsij,sj->bsi", rot, c) + t[..., :3, 3]
    half = np.einsum("bsij,sj->bsi", np.abs(rot), h) + (pad + BOX_PAD)
    return centre - half, centre + half


class RawScanChecker:
    """The raw triangulated scan, indexed for path re-checks (module doc): a
    :class:`~planning.collision.protocol.LocalizingChecker`.

    Parameters
    ----------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int

    Attributes
    ----------
    triangles : int
    build_seconds : float
        Grid construction time.

    Examples
    --------
    >>> from planning.robots import make_robot
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
    >>> raw = RawScanChecker(v, f)
    >>> robot = make_robot("sphere:0.1")
    >>> raw.collide_batch(robot, np.array([[0.2, 0.2, 0.05], [0.2, 0.2, 0.5]])).tolist()
    [True, False]
    """

    name = "raw_mesh"

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, _grid: dict | None = None) -> None:
        t0 = time.perf_counter()
        v, f = mesh_arrays(vertices, faces)
        self.vertices, self.faces = v, f
        self.triangles = len(f)
        if len(f):
            self._tlo, self._thi = triangle_boxes(v, f)
            if _grid is not None:  # from the cache (from_scan): the grid built below, stored
                self.origin, self.cell, self.shape = _grid["origin"], float(_grid["cell"]), _grid["shape"]
                self._start, self._items = _grid["start"], _grid["items"]
            else:
                lo, hi = self._tlo.min(axis=0), self._thi.max(axis=0)
                extent = np.maximum(hi - lo, 1e-9)
                sample = slice(None, None, max(1, len(f) // 10_000))
                typical = float(np.median(np.max(self._thi[sample] - self._tlo[sample], axis=1)))
                h = max(float(np.prod(extent) / MAX_CELLS) ** (1 / 3), typical, 1e-6)
                # whole cells must not exceed MAX_CELLS: grow h until they fit
                while np.prod(np.floor(extent / h) + 1) > MAX_CELLS:
                    h *= 1.1
                self.origin = lo.astype(np.float64)
                self.cell = h
                self.shape = np.floor(extent / h).astype(np.int64) + 1
                self._start, self._items = triangle_grid_build(self._tlo, self._thi, self.origin, h, self.shape)
            self._mark = np.zeros(len(f), dtype=np.uint8)
        self.build_seconds = time.perf_counter() - t0

    @classmethod
    def from_scan(cls, scan: Scan, cache: bool = True) -> RawScanChecker:
        """The checker of a scan's raw triangulation (:func:`worldmodel.mesh.triangulate_scan`).

        With ``cache``, the triangles and the grid come from the on-disk cache
        (:mod:`worldmodel.cache`) when this scan was indexed before: the entry is keyed by a
        digest of the scan's content (points, sensor grid, viewpoint, file faces), the
        source of the triangulation and indexing code and the library versions, so a hit
        is the checker this call would build, array for array (about 0.05 s instead of
        0.6 s for the mug's 400 000 triangles).

        Examples
        --------
        >>> from worldmodel.scan import Scan
        >>> scan = Scan(points=np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), faces=np.array([[0, 1, 2]]))
        >>> RawScanChecker.from_scan(scan, cache=False).triangles
        1
        """
        from worldmodel import cache as store
        from worldmodel.mesh import triangulate_scan

        key = None
        if cache and store.cache_dir() is not None:
            key = store.Digest().update(store.source_digest(*_RAW_CODE), store.library_digest(*_RAW_LIBRARIES),
                                        "raw_scan", scan.points, scan.grid_shape, scan.grid_index,
                                        scan.viewpoint, scan.faces).hexdigest()
            hit = store.load("rawscan", key)
            if hit is not None:
                try:
                    return cls._from_arrays(scan, hit)
                except (KeyError, ValueError, TypeError, IndexError):
                    pass  # unreadable entry: build, and overwrite it
        raw = cls(*triangulate_scan(scan))
        if key is not None:
            store.store("rawscan", key, raw._to_arrays())
        return raw

    def _to_arrays(self) -> dict[str, np.ndarray]:
        """The triangles and the grid, index arrays narrowed to 32 bits where they fit."""
        out = {"faces": _narrow(self.faces)}
        if self.triangles:
            out.update(origin=self.origin, cell=np.float64(self.cell), shape=self.shape,
                       start=_narrow(self._start), items=_narrow(self._items))
        return out

    @classmethod
    def _from_arrays(cls, scan: Scan, a: dict[str, np.ndarray]) -> RawScanChecker:
        faces = a["faces"].astype(np.int64)
        if len(faces) and (faces.min() < 0 or faces.max() >= len(scan.points)):
            raise ValueError("cached faces do not index this scan")
        grid = None
        if len(faces):
            grid = {"origin": a["origin"].astype(np.float64), "cell": float(a["cell"]),
                    "shape": a["shape"].astype(np.int64), "start": a["start"].astype(np.int64),
                    "items": a["items"].astype(np.int64)}
            if int(np.prod(grid["shape"])) + 1 != len(grid["start"]) or int(grid["start"][-1]) != len(grid["items"]):
                raise ValueError("cached grid does not fit its shape")
        return cls(np.array(scan.points, dtype=np.float64), faces, _grid=grid)

    def triangles_near(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Sorted indices of the triangles whose boxes overlap any box ``lo[b]..hi[b]`` (B, 3)."""
        if not self.triangles:
            return np.zeros(0, dtype=np.int64)
        lo = np.ascontiguousarray(np.asarray(lo, dtype=np.float64).reshape(-1, 3))
        hi = np.ascontiguousarray(np.asarray(hi, dtype=np.float64).reshape(-1, 3))
        return triangle_grid_query(lo, hi, self._tlo, self._thi, self.origin, self.cell, self.shape,
                                   self._start, self._items, self._mark)

    def _touch(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if not self.triangles:
            return np.zeros(len(lo), dtype=bool)
        return triangle_grid_touch(np.ascontiguousarray(lo), np.ascontiguousarray(hi), self._tlo, self._thi,
                                   self.origin, self.cell, self.shape, self._start, self._items)

    def local_triangles(self, robot: RobotLike, qs: np.ndarray, reach: float = 0.0) -> np.ndarray:
        """Indices of every triangle within ``reach`` (box test) of the robot's moving
        shapes at ``qs``, and those the mounted-link test needs (module doc)."""
        moving = moving_links(robot)
        links = np.array([s.link for s in robot.shapes], dtype=np.int64)
        keep = moving[links]
        lo, hi = shape_boxes(robot, qs, reach)
        boxes_lo, boxes_hi = [lo[:, keep].reshape(-1, 3)], [hi[:, keep].reshape(-1, 3)]
        if not np.all(moving) and self.triangles:
            samples = robot.random_configurations(np.random.default_rng(MOUNT_SEED), MOUNT_SAMPLES)
            slo, shi = shape_boxes(robot, samples)
            touch = self._touch(slo.reshape(-1, 3), shi.reshape(-1, 3)).reshape(len(samples), len(links))
            per_link = np.zeros((len(samples), len(robot.link_names)), dtype=bool)
            for s, link in enumerate(links):
                per_link[:, link] |= touch[:, s]
            candidates = moving & (per_link.mean(axis=0) >= ALWAYS_FRACTION)
            sel = candidates[links]
            if np.any(sel):
                boxes_lo.append(slo[:, sel].reshape(-1, 3))
                boxes_hi.append(shi[:, sel].reshape(-1, 3))
        return self.triangles_near(np.vstack(boxes_lo), np.vstack(boxes_hi))

    def localized(self, robot: RobotLike, qs: np.ndarray, reach: float = 0.0) -> CollisionScene:
        """An FCL scene of the triangles near the robot at ``qs`` (:meth:`local_triangles`):
        it answers ``collide_batch`` for those states as the whole scan's scene does, and
        ``distance`` too wherever the distance is at most ``reach``."""
        idx = self.local_triangles(robot, qs, reach)
        f = self.faces[idx]
        used, inverse = np.unique(f, return_inverse=True)
        return raw_mesh_scene(self.vertices[used], inverse.reshape(-1, 3))

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """(B, dof) -> (B,) bool, as :meth:`CollisionScene.collide_batch` on the whole scan."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        return self.localized(robot, qs).collide_batch(robot, qs)
