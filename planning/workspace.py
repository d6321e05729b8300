"""The workspace of a scene: the box a sphere or rigid-body robot may move in when the
user gives no ``--bounds`` (the model's primitives, the scan and the start and goal, padded)."""

from __future__ import annotations

import numpy as np

from worldmodel.model import WorldModel
from worldmodel.primitives import Primitive

#: Padding around the scene when a sphere or rigid-body robot has no bounds, metres.
WORKSPACE_PAD = 0.1


def primitive_bounds(prim: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (lo, hi) containing a primitive's solid, from its parameters
    (no display mesh)."""
    d = prim.to_dict()
    t = d["type"]
    if t == "plane":
        v = np.asarray(d["polygon"], dtype=np.float64).reshape(-1, 3)
        return v.min(axis=0), v.max(axis=0)
    if t in ("sphere",):
        c = np.asarray(d["center"], dtype=np.float64)
        return c - d["radius"], c + d["radius"]
    if t == "box":
        c, r = np.asarray(d["center"], dtype=np.float64), np.asarray(d["rotation"], dtype=np.float64)
        ext = np.abs(r) @ (0.5 * np.asarray(d["size"], dtype=np.float64))
        return c - ext, c + ext
    if t == "ellipsoid":
        c, r = np.asarray(d["center"], dtype=np.float64), np.asarray(d["rotation"], dtype=np.float64)
        ext = np.sqrt((r ** 2) @ (np.asarray(d["radii"], dtype=np.float64) ** 2))
        return c - ext, c + ext
    if t == "cylinder":
        c, a = np.asarray(d["center"], dtype=np.float64), np.asarray(d["axis"], dtype=np.float64)
        ext = d["radius"] * np.sqrt(np.maximum(1 - a ** 2, 0)) + 0.5 * d["height"] * np.abs(a)
        return c - ext, c + ext
    if t == "cone":
        apex, a = np.asarray(d["apex"], dtype=np.float64), np.asarray(d["axis"], dtype=np.float64)
        ends = [apex + h * a for h in d["range"]]
        rad = [h * np.tan(d["half_angle"]) * np.sqrt(np.maximum(1 - a ** 2, 0)) for h in d["range"]]
        return np.minimum(ends[0] - rad[0], ends[1] - rad[1]), np.maximum(ends[0] + rad[0], ends[1] + rad[1])
    if t == "convex":
        v = np.asarray(d["vertices"], dtype=np.float64).reshape(-1, 3)
        return v.min(axis=0), v.max(axis=0)
    if t == "quadric":
        b = np.asarray(d["bounds"], dtype=np.float64)
        return b[0], b[1]
    v = np.asarray(prim.to_mesh().vertices, dtype=np.float64).reshape(-1, 3)  # a type without a rule here
    return v.min(axis=0), v.max(axis=0)


def workspace_bounds(model: WorldModel, points: np.ndarray | None, extra: list[np.ndarray],
                     pad: float = WORKSPACE_PAD) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box around the model's primitives (:func:`primitive_bounds`), the scan
    points and ``extra`` positions, grown by ``pad`` metres."""
    chunks = [np.vstack(primitive_bounds(p)) for p in model.primitives]
    if points is not None:
        chunks.append(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    chunks.extend(np.asarray(e, dtype=np.float64).reshape(-1, 3) for e in extra)
    allp = np.vstack([c for c in chunks if len(c)])
    return allp.min(axis=0) - pad, allp.max(axis=0) + pad
