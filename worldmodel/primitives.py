"""Frozen primitive types of the world model: their fields, JSON form, distances and meshes.

Every primitive carries the bookkeeping of its fit (``id``, ``inliers``, ``rms``,
``max_residual``, ``quadric_class``) and its geometry as read-only float64 arrays. The JSON
form is the one of ``interfaces.md`` (format "worldmodel", version 1); :func:`from_dict`
validates it and names the offending field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from .errors import InputError

QUADRIC_CLASSES: tuple[str, ...] = (
    "real_ellipsoid", "imaginary_ellipsoid", "hyperboloid_one_sheet", "hyperboloid_two_sheets",
    "real_cone", "imaginary_cone", "elliptic_paraboloid", "hyperbolic_paraboloid",
    "real_elliptic_cylinder", "imaginary_elliptic_cylinder", "hyperbolic_cylinder",
    "real_intersecting_planes", "imaginary_intersecting_planes", "parabolic_cylinder",
    "real_parallel_planes", "imaginary_parallel_planes", "coincident_planes",
)

#: Where a primitive comes from: a fitted surface, or an obstacle covering unexplained points.
SOURCES: tuple[str, ...] = ("fit", "residual")

# Display resolution: the seed paper shows its cylinder with a few tens of faces.
DEFAULT_SECTIONS = 32
#: Depth (metres) of a plane's solid behind its surface, on the side the sensor did not see:
#: every consumer (collision scenes, the compiled checker, exports, the certified margins)
#: models a bounded plane as its extent polygon times this slab, inflated by the margin. It
#: only has to be a volume: motion checks move no robot point by more than the robot's
#: smallest radius between checked states, so no robot crosses even a thin slab unseen;
#: inliers deeper behind the surface count in the plane's certified margin. Space behind a
#: seen surface is unknown, and 4 mm instead of 1 cm left 2-3 points fewer of the near
#: queries over-conservative on the mug and learn0 (README, "Safety of the model").
PLANE_DEPTH = 0.004
#: Faces of the display mesh of a sphere or an ellipsoid (an icosphere subdivided twice).
ICOSPHERE_TRIANGLES = 320


def _arr(value: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"field {name!r} must be numeric, got {value!r:.60}") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"field {name!r} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"field {name!r} must be finite")
    a.setflags(write=False)
    return a


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InputError(f"field {name!r} must be a non-zero vector")
    # Leave already-unit vectors untouched so JSON round trips are bit-exact.
    u = v if abs(n - 1.0) < 1e-14 else v / n
    u.setflags(write=False)
    return u


def _rotation(value: Any, name: str) -> np.ndarray:
    r = _arr(value, (3, 3), name)
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6):
        raise InputError(f"field {name!r} must be a rotation matrix (orthonormal columns)")
    if np.linalg.det(r) < 0:
        r = r.copy()
        r[:, 2] *= -1
        r.setflags(write=False)
    return r


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"field {name!r} must be a number, got {value!r:.60}") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"field {name!r} must be positive and finite, got {v}")
    return v


def orthonormal_frame(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is the unit ``axis``."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    z0, z1, z2 = float(z[0]), float(z[1]), float(z[2])
    # the cross products written out (np.cross costs ten times more on 3-vectors; the
    # fitting loops call this hundreds of times per segment)
    if abs(z0) < 0.9:  # helper (1, 0, 0)
        x = np.array([0.0, -z2, z1])
    else:  # helper (0, 1, 0)
        x = np.array([z2, 0.0, -z0])
    x /= np.linalg.norm(x)
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    y = np.array([z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0])
    return np.column_stack([x, y, z])


def ellipsoid_signed_distance(local: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Exact signed distance (negative inside) to the ellipsoid ``sum (x_i / e_i)^2 = 1``.

    Parameters
    ----------
    local : (N, 3) float64
        Points in the ellipsoid's principal frame (centre at the origin).
    radii : (3,) float64
        Semi-axes ``e``.

    Notes
    -----
    The closest point is ``x_i = e_i^2 y_i / (t + e_i^2)`` with ``t`` the root of the
    decreasing ``g(t) = sum (e_i y_i / (t + e_i^2))^2 - 1`` on ``t > -e_min^2`` (Eberly),
    found by Newton's method from the left (monotone, as g is convex). For points on the
    principal plane of the smallest axis (``y_min = 0``, e.g. the centre) that root may
    not exist; then the closest point has
    ``t = -e_min^2`` and a free component along the smallest axis,
    ``x_j = e_j^2 y_j / (e_j^2 - e_min^2)`` elsewhere. Both candidates are points of the
    ellipsoid, and the nearer one is the answer.
    """
    e = np.asarray(radii, dtype=np.float64)
    order = np.argsort(e)
    e = e[order]
    y = np.abs(np.asarray(local, dtype=np.float64))[:, order]
    e2 = e**2
    ey = e * y
    # g is convex and decreasing on t > -e_min^2, and g >= 0 at max_i(e_i y_i - e_i^2)
    # (one term alone reaches 1 there): Newton from that point rises monotonically to the
    # root, never overshooting.
    t = np.maximum(np.max(ey - e2, axis=1), -e2[0])
    for _ in range(40):
        den = t[:, None] + e2
        ok = den > 0
        r = np.where(ok & (ey > 0), ey / np.where(ok, den, 1.0), 0.0)
        g = np.sum(r * r, axis=1) - 1.0
        dg = -2.0 * np.sum(np.where(ok, r * r / np.where(ok, den, 1.0), 0.0), axis=1)
        step = np.where(dg < 0, -g / np.where(dg < 0, dg, -1.0), 0.0)
        step = np.where(g > 0, step, 0.0)
        t = t + step
        if np.all(step <= 1e-15 * np.maximum(np.abs(t), 1e-300)):
            break
    den = t[:, None] + e2
    # Rescale onto the surface (guards the last Newton step); a root that does not
    # exist (y_min = 0 inside) leaves xa far from the surface and is discarded.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        xa = np.where(y > 0, e2 * y / np.where(den > 0, den, 1e-300), 0.0)
        level = np.sqrt(np.sum((xa / e) ** 2, axis=1))
        xa /= np.maximum(level, 1e-300)[:, None]
        dist = np.where(np.abs(level - 1.0) < 1e-3, np.linalg.norm(xa - y, axis=1), np.inf)
    same = e2 - e2[0] <= 1e-12 * e2[0]
    rest = ~same
    xb = np.zeros_like(y)
    xb[:, rest] = e2[rest] * y[:, rest] / (e2[rest] - e2[0])
    rem = 1.0 - np.sum((xb[:, rest] / e[rest]) ** 2, axis=1)
    ys = y[:, same]
    ns = np.linalg.norm(ys, axis=1)
    direction = np.where(ns[:, None] > 0, ys / np.maximum(ns, 1e-300)[:, None], 0.0)
    direction[ns == 0, 0] = 1.0
    xb[:, same] = e[0] * np.sqrt(np.maximum(rem, 0.0))[:, None] * direction
    db = np.linalg.norm(xb - y, axis=1)
    dist = np.where(rem >= 0, np.minimum(dist, db), dist)
    dist = np.where(np.isfinite(dist), dist, db)
    inside = np.sum((y / e) ** 2, axis=1) < 1.0
    return np.where(inside, -dist, dist)


def _points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {p.shape}")
    return p


@dataclass(frozen=True, eq=False, kw_only=True)
class Primitive:
    """Fields common to every primitive.

    Attributes
    ----------
    id : int
        The primitive's id in its model (also the label of its inliers).
    inliers : int
        Points the primitive was fitted to.
    rms, max_residual : float, metres
        Orthogonal residuals of those inliers.
    quadric_class : str or None
        One of :data:`QUADRIC_CLASSES` where a quadric was fitted.
    margin : float or None, metres
        The inflation collision checks give the primitive's solid (it bounds the residuals of
        its inliers); None where the model states none.
    source : str
        ``"fit"`` (a fitted surface) or ``"residual"`` (an obstacle built from points that no
        fitted surface explains).
    clip : (K, 4) float64 or None
        Half-spaces ``n . x <= d`` (rows ``n_x n_y n_z d``, ``n`` unit) that bound the
        primitive's solid where its points do not support all of it (a pipe seen over a
        small arc: :mod:`worldmodel.fit.support`); the surface fields stay as fitted.
    """

    type: ClassVar[str] = ""
    id: int = 0
    inliers: int = 0
    rms: float = 0.0
    max_residual: float | None = None
    quadric_class: str | None = None
    margin: float | None = None
    source: str = "fit"
    clip: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "inliers", int(self.inliers))
        object.__setattr__(self, "rms", float(self.rms))
        if self.max_residual is not None:
            object.__setattr__(self, "max_residual", float(self.max_residual))
        if self.quadric_class is not None and self.quadric_class not in QUADRIC_CLASSES:
            raise InputError(f"unknown quadric_class {self.quadric_class!r}")
        if self.margin is not None:
            try:
                margin = float(self.margin)
            except (TypeError, ValueError):
                raise InputError(f"field 'margin' must be a number, got {self.margin!r:.60}") from None
            if not (math.isfinite(margin) and margin >= 0):
                raise InputError(f"field 'margin' must be non-negative and finite, got {margin}")
            object.__setattr__(self, "margin", margin)
        if self.source not in SOURCES:
            raise InputError(f"field 'source' must be one of {', '.join(SOURCES)}, got {self.source!r:.60}")
        if self.clip is not None:
            clip = _arr(self.clip, (None, 4), "clip")
            if len(clip) == 0 or np.any(np.abs(np.linalg.norm(clip[:, :3], axis=1) - 1) > 1e-6):
                raise InputError("field 'clip' must hold half-spaces [nx, ny, nz, d] with unit normals")
            object.__setattr__(self, "clip", clip)
        self._check()

    def _check(self) -> None:  # geometry validation, per type
        pass

    # ---- JSON -------------------------------------------------------------------------
    _geometry: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict:
        """JSON-safe dict in the world-model schema (vectors as lists of floats)."""
        d: dict[str, Any] = {"id": self.id, "type": self.type, "inliers": self.inliers, "rms": self.rms}
        if self.max_residual is not None:
            d["max_residual"] = self.max_residual
        if self.quadric_class is not None:
            d["quadric_class"] = self.quadric_class
        if self.margin is not None:
            d["margin"] = self.margin
        if self.source != "fit":
            d["source"] = self.source
        if self.clip is not None:
            d["clip"] = self.clip.tolist()
        for name in self._geometry:
            v = getattr(self, name)
            d[name] = v.tolist() if isinstance(v, np.ndarray) else float(v)
        return d

    @property
    def parameters(self) -> int:
        """Numbers needed to describe the geometry (the seed paper's data-reduction count)."""
        return int(sum(np.size(getattr(self, n)) for n in self._geometry))

    def with_fit(self, **changes: Any) -> Primitive:
        """A copy with some fields replaced (``id``, ``inliers``, ``rms``...)."""
        return replace(self, **changes)

    # ---- geometry ---------------------------------------------------------------------
    def distance(self, points: np.ndarray) -> np.ndarray:
        """Orthogonal distance from each point to the primitive's (unbounded) surface.

        Parameters
        ----------
        points : (N, 3) float64, metres, model frame

        Returns
        -------
        (N,) float64, metres
        """
        raise NotImplementedError

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        """A display mesh (``trimesh.Trimesh``) of the bounded primitive."""
        raise NotImplementedError

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        """Triangles of :meth:`to_mesh` (the model's display-triangle count), without
        building the mesh where the count is known in closed form."""
        return len(self.to_mesh(sections).faces)


@dataclass(frozen=True, eq=False, kw_only=True)
class Plane(Primitive):
    """A bounded plane: ``normal . x = offset`` inside the polygon ``polygon``."""

    type: ClassVar[str] = "plane"
    _geometry: ClassVar[tuple[str, ...]] = ("normal", "offset", "polygon")
    normal: np.ndarray
    offset: float = 0.0
    polygon: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def _check(self) -> None:
        object.__setattr__(self, "normal", _unit(_arr(self.normal, (3,), "normal"), "normal"))
        object.__setattr__(self, "offset", float(self.offset))
        poly = np.zeros((0, 3)) if self.polygon is None else self.polygon
        object.__setattr__(self, "polygon", _arr(np.reshape(poly, (-1, 3)), (None, 3), "polygon"))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return _points(points) @ self.normal - self.offset

    def distance(self, points: np.ndarray) -> np.ndarray:
        return np.abs(self.signed_distance(points))

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        poly = self.polygon
        if len(poly) < 3:
            return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False)
        # Ear clipping in the plane's frame: the extent may be concave (L-shaped walls,
        # notched tables), where a fan about the centroid would cover the notch.
        faces = self._faces()
        return trimesh.Trimesh(poly, faces, process=False)

    def _faces(self) -> np.ndarray:
        from .polygon import triangulate_polygon

        poly = self.polygon
        frame = orthonormal_frame(self.normal)
        return triangulate_polygon((poly - poly.mean(axis=0)) @ frame[:, :2])

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return len(self._faces()) if len(self.polygon) >= 3 else 0


@dataclass(frozen=True, eq=False, kw_only=True)
class Box(Primitive):
    """A box: ``center``, ``rotation`` (columns = box axes), full edge lengths ``size``."""

    type: ClassVar[str] = "box"
    _geometry: ClassVar[tuple[str, ...]] = ("center", "rotation", "size")
    center: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    size: np.ndarray

    def _check(self) -> None:
        object.__setattr__(self, "center", _arr(self.center, (3,), "center"))
        object.__setattr__(self, "rotation", _rotation(np.eye(3) if self.rotation is None else self.rotation, "rotation"))
        size = _arr(self.size, (3,), "size")
        if np.any(size <= 0):
            raise InputError("field 'size' must be positive")
        object.__setattr__(self, "size", size)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        local = (_points(points) - self.center) @ self.rotation
        q = np.abs(local) - self.size / 2
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        inside = np.minimum(q.max(axis=1), 0)
        return outside + inside

    def distance(self, points: np.ndarray) -> np.ndarray:
        return np.abs(self.signed_distance(points))

    def transform(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.center
        return t

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        return trimesh.creation.box(extents=self.size, transform=self.transform())

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return 12


@dataclass(frozen=True, eq=False, kw_only=True)
class Cylinder(Primitive):
    """A finite circular cylinder about ``axis`` through ``center`` (the axis mid-point)."""

    type: ClassVar[str] = "cylinder"
    _geometry: ClassVar[tuple[str, ...]] = ("center", "axis", "radius", "height")
    center: np.ndarray
    axis: np.ndarray
    radius: float = 1.0
    height: float = 1.0

    def _check(self) -> None:
        object.__setattr__(self, "center", _arr(self.center, (3,), "center"))
        object.__setattr__(self, "axis", _unit(_arr(self.axis, (3,), "axis"), "axis"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))
        object.__setattr__(self, "height", _positive(self.height, "height"))

    def radial_distance(self, points: np.ndarray) -> np.ndarray:
        d = _points(points) - self.center
        along = d @ self.axis
        return np.linalg.norm(d - np.outer(along, self.axis), axis=1)

    def distance(self, points: np.ndarray) -> np.ndarray:
        return np.abs(self.radial_distance(points) - self.radius)

    def transform(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = orthonormal_frame(self.axis)
        t[:3, 3] = self.center
        return t

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        return trimesh.creation.cylinder(
            radius=self.radius, height=self.height, sections=sections, transform=self.transform()
        )

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return 4 * sections  # two caps and the side


@dataclass(frozen=True, eq=False, kw_only=True)
class Sphere(Primitive):
    """A sphere."""

    type: ClassVar[str] = "sphere"
    _geometry: ClassVar[tuple[str, ...]] = ("center", "radius")
    center: np.ndarray
    radius: float = 1.0

    def _check(self) -> None:
        object.__setattr__(self, "center", _arr(self.center, (3,), "center"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def distance(self, points: np.ndarray) -> np.ndarray:
        return np.abs(np.linalg.norm(_points(points) - self.center, axis=1) - self.radius)

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=2, radius=self.radius)
        m.apply_translation(self.center)
        return m

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return ICOSPHERE_TRIANGLES


@dataclass(frozen=True, eq=False, kw_only=True)
class Ellipsoid(Primitive):
    """An ellipsoid: ``center``, ``rotation`` (columns = principal axes), semi-axes ``radii``."""

    type: ClassVar[str] = "ellipsoid"
    _geometry: ClassVar[tuple[str, ...]] = ("center", "rotation", "radii")
    center: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    radii: np.ndarray

    def _check(self) -> None:
        object.__setattr__(self, "center", _arr(self.center, (3,), "center"))
        object.__setattr__(self, "rotation", _rotation(np.eye(3) if self.rotation is None else self.rotation, "rotation"))
        radii = _arr(self.radii, (3,), "radii")
        if np.any(radii <= 0):
            raise InputError("field 'radii' must be positive")
        object.__setattr__(self, "radii", radii)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Exact orthogonal distance (see :func:`ellipsoid_signed_distance`)."""
        local = (_points(points) - self.center) @ self.rotation
        return np.abs(ellipsoid_signed_distance(local, self.radii))

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        verts = (m.vertices * self.radii) @ self.rotation.T + self.center
        return trimesh.Trimesh(verts, m.faces, process=False)

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return ICOSPHERE_TRIANGLES


@dataclass(frozen=True, eq=False, kw_only=True)
class Cone(Primitive):
    """A circular cone with ``apex``, unit ``axis`` into the cone, ``half_angle`` (radians)
    and the covered ``range`` ``[near, far]`` of distances from the apex along the axis."""

    type: ClassVar[str] = "cone"
    _geometry: ClassVar[tuple[str, ...]] = ("apex", "axis", "half_angle", "range")
    apex: np.ndarray
    axis: np.ndarray
    half_angle: float = 0.5
    range: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0]))

    def _check(self) -> None:
        object.__setattr__(self, "apex", _arr(self.apex, (3,), "apex"))
        object.__setattr__(self, "axis", _unit(_arr(self.axis, (3,), "axis"), "axis"))
        ha = _positive(self.half_angle, "half_angle")
        if ha >= math.pi / 2:
            raise InputError("field 'half_angle' must be below pi/2")
        object.__setattr__(self, "half_angle", ha)
        rng = _arr([0.0, 1.0] if self.range is None else self.range, (2,), "range")
        if not (0 <= rng[0] < rng[1]):
            raise InputError("field 'range' must be [near, far] with 0 <= near < far")
        object.__setattr__(self, "range", rng)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the infinite one-sided cone surface (the nappe along ``axis``)."""
        d = _points(points) - self.apex
        h = d @ self.axis
        rho = np.linalg.norm(d - np.outer(h, self.axis), axis=1)
        s, c = math.sin(self.half_angle), math.cos(self.half_angle)
        along = h * c + rho * s  # coordinate along the generator
        perp = np.abs(rho * c - h * s)
        return np.where(along >= 0, perp, np.hypot(h, rho))

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        near, far = self.range
        tan = math.tan(self.half_angle)
        ang = np.linspace(0, 2 * np.pi, sections, endpoint=False)
        ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(sections)])
        frame = orthonormal_frame(self.axis)
        rings = []
        for h in (near, far):
            local = ring * (h * tan) + np.array([0, 0, h])
            rings.append(local @ frame.T + self.apex)
        verts = np.vstack(rings)
        i = np.arange(sections)
        j = (i + 1) % sections
        faces = np.vstack([np.column_stack([i, j, sections + i]), np.column_stack([j, sections + j, sections + i])])
        return trimesh.Trimesh(verts, faces, process=False)

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return 2 * sections


@dataclass(frozen=True, eq=False, kw_only=True)
class Convex(Primitive):
    """A convex polyhedron: ``vertices`` and outward triangular ``faces``."""

    type: ClassVar[str] = "convex"
    _geometry: ClassVar[tuple[str, ...]] = ("vertices", "faces")
    vertices: np.ndarray
    faces: np.ndarray

    def _check(self) -> None:
        v = _arr(self.vertices, (None, 3), "vertices")
        if len(v) < 4:
            raise InputError("field 'vertices' needs at least 4 points")
        try:
            f = np.array(self.faces, dtype=np.int64)
        except (TypeError, ValueError):
            raise InputError("field 'faces' must be integer triples") from None
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
            raise InputError(f"field 'faces' must have shape (F>=4, 3), got {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise InputError("field 'faces' indexes vertices that do not exist")
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["faces"] = self.faces.tolist()
        return d

    def face_planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward unit normals (F, 3) and offsets (F,) of the faces."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        return n, np.einsum("ij,ij->i", n, a)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the boundary: exact inside (nearest face plane); outside, the
        distance to the nearest triangle."""
        p = _points(points)
        n, off = self.face_planes()
        signed = p @ n.T - off
        worst = signed.max(axis=1)
        out = np.abs(worst)
        outside = worst > 0
        if np.any(outside):
            from .solids import triangles_distance

            out[outside] = triangles_distance(p[outside], self.vertices[self.faces])
        return out

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        return len(self.faces)


@dataclass(frozen=True, eq=False, kw_only=True)
class Quadric(Primitive):
    """A general quadric patch: 10 ``coefficients`` (a b c f g h u v w d) within ``bounds``."""

    type: ClassVar[str] = "quadric"
    _geometry: ClassVar[tuple[str, ...]] = ("coefficients", "bounds")
    coefficients: np.ndarray
    bounds: np.ndarray

    def _check(self) -> None:
        q = _arr(self.coefficients, (10,), "coefficients")
        if not np.any(q[:9]):
            raise InputError("field 'coefficients' must not be all zero")
        object.__setattr__(self, "coefficients", q)
        b = _arr(self.bounds, (2, 3), "bounds")
        if np.any(b[0] > b[1]):
            raise InputError("field 'bounds' must be [min xyz, max xyz]")
        object.__setattr__(self, "bounds", b)

    def value_and_gradient(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b, c, f, g, h, u, v, w, d = self.coefficients
        x, y, z = _points(points).T
        val = a * x * x + b * y * y + c * z * z + 2 * (f * y * z + g * z * x + h * x * y + u * x + v * y + w * z) + d
        grad = 2 * np.column_stack([a * x + h * y + g * z + u, h * x + b * y + f * z + v, g * x + f * y + c * z + w])
        return val, grad

    def distance(self, points: np.ndarray) -> np.ndarray:
        """First-order (Sampson) orthogonal distance |f| / |grad f|."""
        val, grad = self.value_and_gradient(points)
        return np.abs(val) / np.maximum(np.linalg.norm(grad, axis=1), 1e-300)

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        """Surface inside ``bounds`` by marching tetrahedra on a ``sections``^3 grid."""
        from .quadric_mesh import quadric_patch_mesh

        return quadric_patch_mesh(self.coefficients, self.bounds, sections)


@dataclass(frozen=True, eq=False, kw_only=True)
class Torus(Primitive):
    """A ring torus (a pipe elbow): the circle of ``minor_radius`` swept about ``axis``
    through ``center`` at distance ``major_radius``, over ``angle_range`` (radians about
    ``axis`` from the unit ``ref`` in the torus plane; the whole ring when not given).

    The bounded solid collision checks use is the set of points within ``minor_radius``
    of the swept arc of the tube's centre line (the swept disc with rounded ends).
    Spindle tori (``major_radius <= minor_radius``) are rejected: a pipe bends about an
    axis outside the pipe.
    """

    type: ClassVar[str] = "torus"
    _geometry: ClassVar[tuple[str, ...]] = ("center", "axis", "major_radius", "minor_radius")
    _optional: ClassVar[tuple[str, ...]] = ("ref", "angle_range")
    center: np.ndarray
    axis: np.ndarray
    major_radius: float = 1.0
    minor_radius: float = 0.1
    ref: np.ndarray | None = None
    angle_range: np.ndarray | None = None

    def _check(self) -> None:
        object.__setattr__(self, "center", _arr(self.center, (3,), "center"))
        axis = _unit(_arr(self.axis, (3,), "axis"), "axis")
        object.__setattr__(self, "axis", axis)
        big = _positive(self.major_radius, "major_radius")
        small = _positive(self.minor_radius, "minor_radius")
        if small >= big:
            raise InputError(f"field 'minor_radius' ({small}) must be below 'major_radius' ({big})")
        object.__setattr__(self, "major_radius", big)
        object.__setattr__(self, "minor_radius", small)
        if self.ref is not None:
            ref = _unit(_arr(self.ref, (3,), "ref"), "ref")
            if abs(float(ref @ axis)) > 1e-6:
                raise InputError("field 'ref' must be perpendicular to 'axis' (in the torus plane)")
            object.__setattr__(self, "ref", ref)
        if self.angle_range is not None:
            rng = _arr(self.angle_range, (2,), "angle_range")
            if not (rng[0] < rng[1] <= rng[0] + 2 * math.pi + 1e-9):
                raise InputError("field 'angle_range' must be [start, end] with start < end <= start + 2 pi")
            object.__setattr__(self, "angle_range", rng)

    def to_dict(self) -> dict:
        d = super().to_dict()
        for name in self._optional:
            v = getattr(self, name)
            if v is not None:
                d[name] = v.tolist()
        return d

    @property
    def parameters(self) -> int:
        return super().parameters + int(sum(np.size(getattr(self, n)) for n in self._optional
                                            if getattr(self, n) is not None))

    def frame(self) -> np.ndarray:
        """(3, 3) rotation: ``ref`` (or a fixed perpendicular), ``axis x ref``, ``axis``."""
        if self.ref is None:
            return orthonormal_frame(self.axis)
        return np.column_stack([self.ref, np.cross(self.axis, self.ref), self.axis])

    @property
    def span(self) -> tuple[float, float]:
        """``(start, end)`` of the swept angle about ``axis`` from the frame's first column."""
        if self.angle_range is None:
            return 0.0, 2 * math.pi
        return float(self.angle_range[0]), float(self.angle_range[1])

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (negative inside) to the unbounded torus surface,
        ``sqrt((rho - R)^2 + h^2) - r``."""
        d = _points(points) - self.center
        h = d @ self.axis
        rho = np.linalg.norm(d - np.outer(h, self.axis), axis=1)
        return np.hypot(rho - self.major_radius, h) - self.minor_radius

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Exact orthogonal distance to the unbounded torus surface."""
        return np.abs(self.signed_distance(points))

    def solid_signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the bounded solid: within ``minor_radius`` of the arc of tube
        centres over the angular range (outside the range the nearest arc point is an end)."""
        local = (_points(points) - self.center) @ self.frame()
        a0, a1 = self.span
        big = self.major_radius
        theta = np.arctan2(local[:, 1], local[:, 0])
        inside = np.mod(theta - a0, 2 * math.pi) <= (a1 - a0) + 1e-12
        rho = np.hypot(local[:, 0], local[:, 1])
        d_in = np.hypot(rho - big, local[:, 2])
        ends = [np.linalg.norm(local - big * np.array([math.cos(a), math.sin(a), 0.0]), axis=1) for a in (a0, a1)]
        return np.where(inside, d_in, np.minimum(*ends)) - self.minor_radius

    def to_mesh(self, sections: int = DEFAULT_SECTIONS):
        """The tube over the angular range (``sections`` around the tube, rings every
        ``2 pi / sections`` along the sweep), closed by flat end discs when partial."""
        import trimesh

        verts, faces = self._mesh_arrays(sections)
        return trimesh.Trimesh(verts, faces, process=False)

    def _rings(self, sections: int) -> int:
        a0, a1 = self.span
        return max(2, int(math.ceil(sections * (a1 - a0) / (2 * math.pi))) + 1)

    def _mesh_arrays(self, sections: int) -> tuple[np.ndarray, np.ndarray]:
        a0, a1 = self.span
        full = a1 - a0 >= 2 * math.pi - 1e-9
        n_rings = self._rings(sections) - (1 if full else 0)
        phi = np.linspace(a0, a1, n_rings, endpoint=not full)
        psi = np.linspace(0, 2 * math.pi, sections, endpoint=False)
        rad = self.major_radius + self.minor_radius * np.cos(psi)
        z = self.minor_radius * np.sin(psi)
        local = np.stack([np.outer(np.cos(phi), rad), np.outer(np.sin(phi), rad), np.broadcast_to(z, (n_rings, sections))],
                         axis=-1).reshape(-1, 3)
        i = np.arange(n_rings if full else n_rings - 1)[:, None]
        j = np.arange(sections)[None, :]
        a = i * sections + j
        b = i * sections + (j + 1) % sections
        c = ((i + 1) % n_rings) * sections + j
        d = ((i + 1) % n_rings) * sections + (j + 1) % sections
        faces = [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
        verts = local
        if not full:
            centres = self.major_radius * np.array([[math.cos(a0), math.sin(a0), 0.0], [math.cos(a1), math.sin(a1), 0.0]])
            base = len(verts)
            verts = np.vstack([verts, centres])
            jj = np.arange(sections)
            jn = (jj + 1) % sections
            last = (n_rings - 1) * sections
            faces.append(np.column_stack([np.full(sections, base), jj, jn]))
            faces.append(np.column_stack([np.full(sections, base + 1), last + jn, last + jj]))
        verts = verts @ self.frame().T + self.center
        return verts, np.vstack(faces).astype(np.int64)

    def display_triangles(self, sections: int = DEFAULT_SECTIONS) -> int:
        a0, a1 = self.span
        full = a1 - a0 >= 2 * math.pi - 1e-9
        n_rings = self._rings(sections) - (1 if full else 0)
        return 2 * sections * (n_rings if full else n_rings - 1) + (0 if full else 2 * sections)


PRIMITIVE_TYPES: dict[str, type[Primitive]] = {
    cls.type: cls for cls in (Plane, Box, Cylinder, Sphere, Ellipsoid, Cone, Convex, Quadric, Torus)
}


def from_dict(d: dict) -> Primitive:
    """Build a primitive from its JSON dict, validating every field.

    Raises
    ------
    InputError
        On a missing field, an unknown type, or a field of the wrong shape or value.
    """
    if not isinstance(d, dict):
        raise InputError(f"a primitive must be a JSON object, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in PRIMITIVE_TYPES:
        raise InputError(f"unknown primitive type {kind!r} (known: {', '.join(PRIMITIVE_TYPES)})")
    cls = PRIMITIVE_TYPES[kind]
    known = {f.name for f in fields(cls)}
    kwargs = {}
    for name in ("id", "inliers", "rms") + cls._geometry:
        if name not in d:
            raise InputError(f"{kind} primitive {d.get('id', '?')}: missing field {name!r}")
    for name in known:
        if name in d:
            kwargs[name] = d[name]
    try:
        return cls(**kwargs)
    except InputError as e:
        raise InputError(f"{kind} primitive {d.get('id', '?')}: {e.reason}") from None
