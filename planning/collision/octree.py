"""An occupancy octree of scan points as an FCL scene (``fcl.OcTree``), the way MoveIt
represents sensed geometry, serialised here in octomap's binary format (no octomap library
needed)."""

from __future__ import annotations

import math
import time

import numpy as np

from worldmodel.errors import InputError

from ..defaults import DEFAULT_OCTREE_RESOLUTION
from .scene import CollisionScene

# Rough sizes of octomap's nodes (bytes), for the ``memory_bytes`` estimate, and its depth.
OCTREE_NODE = 16          # octomap OcTreeNode: float value + children pointer
OCTREE_CHILDREN = 64      # its 8-pointer child array (inner nodes only)
OCTREE_DEPTH = 16
OCTREE_MAX_KEY = 1 << (OCTREE_DEPTH - 1)


def octree_keys(points: np.ndarray, resolution: float) -> np.ndarray:
    """Unique octomap voxel keys (M, 3) int64 of the cells that contain ``points``."""
    keys = np.floor(np.asarray(points, dtype=np.float64) / resolution).astype(np.int64) + OCTREE_MAX_KEY
    if len(keys) and (keys.min() < 0 or keys.max() >= 2 * OCTREE_MAX_KEY):
        raise InputError(f"points lie outside the octree's reach of +-{OCTREE_MAX_KEY * resolution:g} m "
                         f"at resolution {resolution:g} m")
    return np.unique(keys, axis=0)


def octomap_binary(keys: np.ndarray) -> tuple[bytes, int]:
    """Serialise occupied voxels as octomap's binary tree data (``readBinaryData`` format).

    Every node writes two bytes, bits (2i, 2i+1) for child i (i = x bit + 2 y bit +
    4 z bit): (0, 1) occupied leaf, (1, 1) inner node, (0, 0) unknown; the nodes in
    depth-first order. Built level by level with numpy: the pre-order of a trie is the order of its
    nodes' prefixes padded with zeros, ties broken by depth.

    Returns
    -------
    (data, inner_nodes)
    """
    k = keys.astype(np.uint64)
    code = np.zeros(len(k), dtype=np.uint64)
    for b in range(OCTREE_DEPTH):
        for a in range(3):
            code |= ((k[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + a)
    code = np.unique(code)
    order_keys, masks, depths = [], [], []
    for d in range(OCTREE_DEPTH):
        parents = np.unique(code >> np.uint64(3 * (OCTREE_DEPTH - d)))
        children = np.unique(code >> np.uint64(3 * (OCTREE_DEPTH - d - 1)))
        idx = (children & np.uint64(7)).astype(np.int64)
        owner = np.searchsorted(parents, children >> np.uint64(3))
        pattern = 0b10 if d == OCTREE_DEPTH - 1 else 0b11
        bits = np.zeros(len(parents), dtype=np.int64)
        np.bitwise_or.at(bits, owner, pattern << (2 * idx))
        masks.append(bits)
        order_keys.append(parents << np.uint64(3 * (OCTREE_DEPTH - d)))
        depths.append(np.full(len(parents), d))
    okey = np.concatenate(order_keys)
    depth = np.concatenate(depths)
    mask = np.concatenate(masks)
    order = np.lexsort((depth, okey))
    mask = mask[order]
    data = np.empty(2 * len(mask), dtype=np.uint8)
    data[0::2] = mask & 0xFF
    data[1::2] = (mask >> 8) & 0xFF
    return data.tobytes(), len(mask)


def octree_scene(points: np.ndarray, resolution: float = DEFAULT_OCTREE_RESOLUTION) -> CollisionScene:
    """An occupancy octree of scan points as one ``fcl.OcTree`` (MoveIt's representation
    of sensed geometry): every voxel of side ``resolution`` that holds a point is
    occupied, the rest unknown (FCL treats only occupied cells as obstacles).

    python-fcl builds an ``OcTree`` only from octomap's binary data, so the tree is
    serialised here (:func:`octomap_binary`); no octomap library is needed.

    Parameters
    ----------
    points : (N, 3) float64, metres
    resolution : float, metres
        Leaf voxel size.
    """
    import fcl

    if not (math.isfinite(resolution) and resolution > 0):
        raise InputError(f"octree resolution must be positive, got {resolution}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    t0 = time.perf_counter()
    keys = octree_keys(pts, resolution)
    objects, inner = [], 0
    if len(keys):
        data, inner = octomap_binary(keys)
        # python-fcl copies the bytes through a vector<char> (signed)
        tree = fcl.OcTree(float(resolution), np.frombuffer(data, dtype=np.int8).tolist())
        objects = [fcl.CollisionObject(tree, fcl.Transform())]
    mem = inner * (OCTREE_NODE + OCTREE_CHILDREN) + len(keys) * OCTREE_NODE
    scene = CollisionScene("octree", objects, primitives=0, triangles=0, memory_bytes=mem, build_seconds=0.0,
                           stats={"leaves": len(keys), "resolution": float(resolution)})
    scene.build_seconds = time.perf_counter() - t0
    return scene

