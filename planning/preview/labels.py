"""Which primitive each scan point shows: labels given by the user (an array or a file), or
the nearest primitive surface within its tolerance, and each point's residual to it."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from worldmodel.errors import InputError
from worldmodel.primitives import Primitive
from worldmodel.scan import Scan

from .geometry import mesh_bounds, primitive_mesh

if TYPE_CHECKING:
    import trimesh


def load_labels(labels: np.ndarray | str | os.PathLike, scan: Scan) -> np.ndarray:
    """Per-finite-point labels (len(scan),) int64 from an array or a file.

    A file (NPY or text, ``worldmodel.io.load_labels``) holds one label per input point in
    file order, as ``worldmodel fit --point-labels`` writes it; an array may hold one per
    input point or one per finite point of ``scan``.
    """
    if isinstance(labels, (str, os.PathLike)):
        from worldmodel.io import load_labels as read_labels

        return read_labels(labels, scan.input_points)[scan.source_index]
    arr = np.asarray(labels).reshape(-1)
    integral = arr.dtype.kind in "biu" or (
        arr.dtype.kind == "f" and bool(np.all(np.isfinite(arr)) and np.all(arr == np.rint(arr))))
    if not integral:
        raise InputError(f"labels must be integers, got {arr.dtype} values")
    arr = arr.astype(np.int64)
    if len(arr) == scan.input_points:
        return arr[scan.source_index]
    if len(arr) == len(scan):
        return arr
    raise InputError(f"{len(arr)} labels for a scan of {scan.input_points} points ({len(scan)} finite)")


def _extent(prim: Primitive, mesh: trimesh.Trimesh | None) -> np.ndarray | None:
    """(2, 3) box a primitive's surface lies in (its display mesh's), or None if unbounded."""
    if mesh is not None:
        return mesh_bounds(mesh.vertices)
    if prim.type == "quadric":
        return np.asarray(prim.bounds, float)
    return None


def label_tolerance(prim: Primitive, scale: float) -> float:
    """How far (metres) a point may lie from a primitive and still be taken as its inlier,
    in a scene of size ``scale`` (metres)."""
    tol = 3.0 * prim.rms
    if prim.max_residual is not None:
        tol = max(tol, prim.max_residual)
    return max(tol, 2e-3 * scale)


def nearest_primitive_labels(points: np.ndarray, primitives: Sequence[Primitive],
                             meshes: Sequence[trimesh.Trimesh | None] | None = None
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Label points by their nearest primitive, and their residual to it.

    A point belongs to the primitive whose surface is nearest, among those it lies within
    ``max(3 rms, max_residual, 0.2 % of the scene size)`` of and inside whose bounded extent
    (the display mesh's bounding box, grown by that tolerance) it falls.

    Parameters
    ----------
    points : (N, 3) float64, metres, model frame
    primitives : sequence of Primitive
    meshes : sequence of trimesh.Trimesh or None, optional
        The primitives' display meshes, when already made.

    Returns
    -------
    labels : (N,) int64
        The primitive id, or -1 (unmodeled).
    residual : (N,) float64, metres
        Distance to the nearest primitive surface among those whose grown extent holds
        the point (``inf`` where none does).

    Examples
    --------
    >>> from worldmodel.primitives import Sphere
    >>> ball = Sphere(id=4, center=[0, 0, 0], radius=1.0, rms=0.001)
    >>> labels, residual = nearest_primitive_labels(np.array([[1.0, 0, 0], [0, 0, 5.0]]), [ball])
    >>> labels.tolist(), residual.round(6).tolist()
    ([4, -1], [0.0, inf])
    """
    pts = np.asarray(points, float)
    n = len(pts)
    labels = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    residual = np.full(n, np.inf)
    if n == 0 or not primitives:
        return labels, residual
    if meshes is None:
        meshes = [primitive_mesh(p)[0] for p in primitives]
    scale = float(np.linalg.norm(np.ptp(pts, axis=0))) or 1.0
    for prim, mesh in zip(primitives, meshes, strict=True):
        box = _extent(prim, mesh)
        tol = label_tolerance(prim, scale)
        near = np.ones(n, bool) if box is None else np.all((pts >= box[0] - tol) & (pts <= box[1] + tol), axis=1)
        idx = np.flatnonzero(near)
        if len(idx) == 0:
            continue
        d = prim.distance(pts[idx])
        residual[idx] = np.minimum(residual[idx], d)
        take = (d <= tol) & (d < best[idx])
        labels[idx[take]] = prim.id
        best[idx[take]] = d[take]
    return labels, residual
