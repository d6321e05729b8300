"""What every reader shares: the raw cloud a reader returns, and turning it into a Scan.

A reader parses one format into a :class:`RawCloud` (every point of the file, finite or
not, with per-point attributes in file order); :func:`finish` drops the non-finite points,
re-indexes faces and attributes, and builds the :class:`~worldmodel.scan.Scan`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..scan import Scan


@dataclass
class RawCloud:
    """Every point of one file, before non-finite points are dropped.

    Attributes
    ----------
    points : (M, 3) float64
        All points in file order (may hold NaN / inf).
    attributes : dict of str to (M, ...) arrays
        Per-point fields in file order.
    grid_shape : (H, W) or None
        Organized clouds: ``H * W == M`` and the order is row-major.
    viewpoint : (7,) float64 or None
    faces : (F, 3) int64 or None
        Triangles as indices into ``points`` (all M of them).
    """

    points: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    grid_shape: tuple[int, int] | None = None
    viewpoint: np.ndarray | None = None
    faces: np.ndarray | None = None


def finish(raw: RawCloud, path: str | os.PathLike) -> Scan:
    """Drop non-finite points, re-index faces, and build the Scan.

    Faces touching a non-finite vertex are dropped; the remaining ones index the finite
    points. A file with no points, or with no finite point, is an :class:`InputError`.
    """
    pts = np.asarray(raw.points, dtype=np.float64)
    m = len(pts)
    if m == 0:
        raise InputError("the file holds no points", path)
    finite = np.isfinite(pts).all(axis=1)
    src = np.flatnonzero(finite)
    if len(src) == 0:
        raise InputError(f"none of its {m} points is finite", path)
    faces = None
    if raw.faces is not None:
        f = np.asarray(raw.faces, dtype=np.int64).reshape(-1, 3)
        if len(f) and (f.min() < 0 or f.max() >= m):
            raise InputError(f"a face refers to a vertex that does not exist (vertex indices 0..{m - 1})", path)
        new_index = np.full(m, -1, dtype=np.int64)
        new_index[src] = np.arange(len(src))
        f = new_index[f]
        faces = f[(f >= 0).all(axis=1)]
    all_finite = len(src) == m
    attrs = {k: (v if all_finite else v[src]) for k, v in raw.attributes.items()}
    grid = raw.grid_shape
    if grid is not None and grid[0] * grid[1] != m:
        raise InputError(f"grid {grid[0]}x{grid[1]} does not match {m} points", path)
    return Scan(
        points=pts if all_finite else pts[src],
        source_index=src,
        input_points=m,
        grid_shape=grid,
        grid_index=src if grid is not None else None,
        attributes=attrs,
        viewpoint=raw.viewpoint,
        faces=faces,
        path=os.fspath(path),
    )


def unpack_rgb(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split PCL's packed ``0xAARRGGBB`` colours into (M, 3) uint8 rgb and (M,) uint8 alpha."""
    v = np.asarray(packed).astype(np.uint32, copy=False)
    rgb = np.empty((len(v), 3), dtype=np.uint8)
    rgb[:, 0] = (v >> 16) & 0xFF
    rgb[:, 1] = (v >> 8) & 0xFF
    rgb[:, 2] = v & 0xFF
    return rgb, (v >> 24).astype(np.uint8)


def pack_rgb(rgb: np.ndarray, alpha: np.ndarray | int = 255) -> np.ndarray:
    """(M, 3) uint8 colours -> PCL's packed ``0xAARRGGBB`` as (M,) uint32."""
    c = np.asarray(rgb).astype(np.uint32)
    a = np.broadcast_to(np.asarray(alpha, dtype=np.uint32), (len(c),))
    return (a << 24) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


# Per-point field names (across PCD, PLY and text headers) that gather into one attribute.
_NORMALS = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))
_COLOURS = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def gather_attributes(fields: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Map a file's per-point fields (beyond x y z) to Scan attributes.

    ``normal_x..z`` / ``nx..nz`` become ``normals`` (M, 3) float64; ``red green blue``
    (or ``r g b``) become ``rgb`` (M, 3) uint8 (floats in [0, 1] are scaled by 255);
    ``alpha`` stays; every other field keeps its name (``intensity``, ``curvature``, ...).
    Padding fields named ``_`` are dropped.
    """
    rest = {k: v for k, v in fields.items() if k not in ("x", "y", "z") and k.strip("_") != ""}
    out: dict[str, np.ndarray] = {}
    for names in _NORMALS:
        if all(n in rest for n in names):
            out["normals"] = np.column_stack([np.asarray(rest.pop(n), np.float64) for n in names])
            break
    for names in _COLOURS:
        if all(n in rest for n in names):
            cols = [np.asarray(rest.pop(n)) for n in names]
            if all(np.issubdtype(c.dtype, np.integer) for c in cols):
                out["rgb"] = np.column_stack(cols).astype(np.uint8)
            else:
                c = np.column_stack(cols).astype(np.float64)
                finite = c[np.isfinite(c)]
                scale = 255.0 if finite.size and finite.max() <= 1.0 else 1.0
                out["rgb"] = np.clip(np.nan_to_num(np.rint(c * scale)), 0, 255).astype(np.uint8)
            break
    if "alpha" in rest:
        out["alpha"] = np.asarray(rest.pop("alpha"))
    out.update(rest)
    return out


def file_bytes(path: str | os.PathLike) -> bytes:
    """The whole file, or an :class:`InputError` naming why it cannot be read."""
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a scan file", path) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e.__class__.__name__}", path) from None
