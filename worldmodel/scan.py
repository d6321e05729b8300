"""The :class:`Scan` type: the finite points of one range scan and what came with them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Scan:
    """One range scan, reduced to its finite points.

    Attributes
    ----------
    points : (N, 3) float64, metres, scan frame
        The finite points, in file order.
    source_index : (N,) int64
        For every finite point, its index among the file's ``input_points`` points, so
        per-point outputs (labels) can be written back in file order.
    input_points : int
        How many points the file held, finite or not.
    grid_shape : (H, W) or None
        For organized scans, the sensor grid; ``None`` otherwise.
    grid_index : (N,) int64 or None
        For organized scans, the row-major grid cell ``row * W + col`` of every finite
        point (equal to ``source_index`` for PCD, whose organized order is row-major).
    attributes : dict of str to (N, ...) arrays
        Optional per-point fields beyond x y z (``rgb`` as (N, 3) uint8, ``intensity``,
        ``normals`` (N, 3), ``curvature``, ...), aligned with ``points``.
    viewpoint : (7,) float64
        Sensor pose ``tx ty tz qw qx qy qz`` (PCD's VIEWPOINT); identity at the origin
        when the file has none.
    faces : (F, 3) int64 or None
        Triangles the file already carried (PLY), as indices into ``points``.
    path : str or None
        Where the scan came from.
    """

    points: np.ndarray
    source_index: np.ndarray | None = None
    input_points: int | None = None
    grid_shape: tuple[int, int] | None = None
    grid_index: np.ndarray | None = None
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    viewpoint: np.ndarray | None = None
    faces: np.ndarray | None = None
    path: str | None = None

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points must have shape (N, 3), got {pts.shape}", self.path)
        if not np.all(np.isfinite(pts)):
            raise InputError("Scan.points must be finite; drop non-finite points first", self.path)
        n = len(pts)
        object.__setattr__(self, "points", _readonly(pts))
        src = np.arange(n) if self.source_index is None else np.asarray(self.source_index)
        if src.shape != (n,):
            raise InputError(f"source_index must have shape ({n},), got {src.shape}", self.path)
        object.__setattr__(self, "source_index", _readonly(src.astype(np.int64)))
        total = n if self.input_points is None else int(self.input_points)
        if total < n:
            raise InputError(f"input_points ({total}) is smaller than the finite points ({n})", self.path)
        object.__setattr__(self, "input_points", total)
        if self.grid_shape is not None:
            h, w = (int(v) for v in self.grid_shape)
            object.__setattr__(self, "grid_shape", (h, w))
            gi = src if self.grid_index is None else np.asarray(self.grid_index)
            if gi.shape != (n,):
                raise InputError(f"grid_index must have shape ({n},), got {gi.shape}", self.path)
            if n and (gi.min() < 0 or gi.max() >= h * w):
                raise InputError("grid_index lies outside the grid", self.path)
            object.__setattr__(self, "grid_index", _readonly(gi.astype(np.int64)))
        elif self.grid_index is not None:
            raise InputError("grid_index given without grid_shape", self.path)
        vp = np.array([0, 0, 0, 1, 0, 0, 0], float) if self.viewpoint is None else np.asarray(self.viewpoint, float)
        if vp.shape != (7,):
            raise InputError(f"viewpoint must have 7 numbers (tx ty tz qw qx qy qz), got {vp.shape}", self.path)
        object.__setattr__(self, "viewpoint", _readonly(vp))
        attrs = {}
        for name, value in dict(self.attributes).items():
            a = np.asarray(value)
            if len(a) != n:
                raise InputError(f"attribute {name!r} has {len(a)} rows for {n} points", self.path)
            attrs[name] = _readonly(a)
        object.__setattr__(self, "attributes", attrs)
        if self.faces is not None:
            f = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
            if len(f) and (f.min() < 0 or f.max() >= n):
                raise InputError("faces index points that do not exist", self.path)
            object.__setattr__(self, "faces", _readonly(f))

    def __len__(self) -> int:
        return len(self.points)

    @property
    def dropped_points(self) -> int:
        """How many of the file's points were non-finite and dropped."""
        return self.input_points - len(self.points)

    @property
    def is_organized(self) -> bool:
        return self.grid_shape is not None

    @property
    def sensor_origin(self) -> np.ndarray:
        """(3,) float64: the sensor's position (the viewpoint's translation)."""
        return self.viewpoint[:3].copy()

    def subset(self, mask: np.ndarray) -> Scan:
        """A scan of the points selected by a boolean mask or index array (faces dropped)."""
        idx = np.arange(len(self))[mask]
        return Scan(
            points=self.points[idx],
            source_index=self.source_index[idx],
            input_points=self.input_points,
            grid_shape=self.grid_shape,
            grid_index=None if self.grid_index is None else self.grid_index[idx],
            attributes={k: v[idx] for k, v in self.attributes.items()},
            viewpoint=self.viewpoint,
            path=self.path,
        )

    def per_input_point(self, values: np.ndarray, fill: int = -2) -> np.ndarray:
        """Scatter per-finite-point ``values`` back to the file's order, ``fill`` elsewhere."""
        values = np.asarray(values)
        out = np.full(self.input_points, fill, dtype=values.dtype)
        out[self.source_index] = values
        return out
