"""The compiled fast path for primitive world models: closed-form distances in numba.

FCL through python-fcl pays about 2 us of Python-binding overhead per query even against a
single primitive, so for a model of a few tens of primitives the binding, not geometry,
dominates. :class:`FastChecker` answers the same questions in one compiled call per
configuration (or per batch of configurations), from the robot's conservative cover:
``robot.spheres(q)`` (default) or ``robot.capsules(q)``.

The obstacles are the :class:`~worldmodel.pieces.Piece` solids of :func:`~worldmodel.pieces.model_pieces`,
the same ones FCL is built from. Signed distances from a point (negative inside):

- sphere, box, finite cylinder: exact;
- cone (the solid frustum ``near <= h <= far`` of the range): exact, as the 2-D distance in
  the (radius, height) half-plane to the trapezoid of the frustum;
- bounded plane (the prism ``polygon x [-thickness, 0]`` of each convex piece of its extent
  polygon): exact, the product of the 2-D polygon distance and the interval distance;
- convex polyhedron: exact (inside: nearest face plane; outside: nearest face triangle
  among the faces that see the point);
- ellipsoid: exact outside (Newton on the closest-point equation, monotone from t = 0);
  inside a lower bound of the depth, ``-(1 - k) * min(radii)`` at scaled radius ``k``
  (the sign, which is all a collision test needs, is exact);
- quadric patch: unsigned distance to the triangles of its patch mesh (a surface, as FCL
  treats the same mesh as a BVH);
- half-space (a plane without extent): exact.
- torus sector (a pipe elbow, see :func:`worldmodel.pieces.torus_pieces`): exact,
  ``sqrt((rho - R)^2 + h^2) - r`` inside its angular range, the distance to the nearer end
  of the arc of tube centres minus ``r`` outside it. Not convex: a capsule is checked
  against the sector's convex hull (the solid FCL checks), which contains it.

A margin (each primitive's certified margin, or k x rms) is subtracted from the distance: the rounded Minkowski sum, which FCL's
inflated shapes contain (see :func:`planning.collision.fclgeometry.fcl_geometry`).

A capsule (segment ``a-b``, radius ``r``) is checked against each convex piece by
golden-section search for the minimum of the piece's signed distance along the segment:
the signed distance of a convex set is a convex function, so the search finds the global
minimum (to ``0.618^40`` of the segment length).

The kernels live in :mod:`planning.kernels`, compiled with ``cache=True`` (the first run
in a fresh checkout compiles for some seconds) and ``fastmath=False`` (no reassociation:
answers are reproducible and agree with the FCL reference to rounding).

The planner's checks (:meth:`FastChecker.validity_checker`, :meth:`FastChecker.motion_valid`)
are one compiled call each (:func:`planning.kernels.fused_check`): bounds, the robot's
kinematics and cover, self-collision and the distances, from a program of flat arrays built
once per robot; they answer exactly as the chain of robot methods and queries they replace.
A sphere cover is queried with link culling (:func:`planning.kernels.spheres_min_linked`:
one bounding sphere per link skips far model groups for all of the link's spheres).

Beyond the protocol: :meth:`FastChecker.advance_motion_valid` (the dense check's verdict by
per-element conservative advancement, :func:`planning.kernels.advance_check`: the planner's
default on this checker), :meth:`FastChecker.certified_motion_valid` (the dense check's verdict
by conservative advancement of whole states, :func:`planning.kernels.certified_check`) and
:meth:`FastChecker.shortcut` (compiled path shortening, :func:`planning.kernels.shortcut_path`),
which :func:`planning.planner.plan` uses on this checker.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from worldmodel.pieces import Piece, cached_model_pieces, model_pieces, piece_solid_vertices
from worldmodel.primitives import PLANE_DEPTH

from ..kernels import (
    ADVANCE_REACH,
    BIG,
    COVER_CAPSULES,
    COVER_SPHERES,
    DISPLACEMENT_SEGMENTS_MAX,
    K_BOX,
    K_CONE,
    K_CYLINDER,
    K_ELLIPSOID,
    K_HALFSPACE,
    K_POLYTOPE,
    K_PRISM,
    K_SPHERE,
    K_TORUS,
    K_TRIANGLE,
    M_ADVANCE,
    M_COVER,
    M_GEOMETRY,
    M_LINKED,
    M_ROBOT,
    M_SELF,
    M_X_OBSTACLE,
    ROBOT_ARM,
    ROBOT_SPHERE,
    S_CV_A,
    S_CV_B,
    S_CV_LINKS,
    S_CV_OUTA,
    S_CV_OUTB,
    S_CV_R,
    S_G_DATA,
    S_G_GEND,
    S_G_GHI,
    S_G_GLO,
    S_G_GSTART,
    S_G_HI,
    S_G_KINDS,
    S_G_LO,
    S_G_MARGINS,
    S_G_STARTS,
    S_LK_LINKS,
    S_LK_LOCAL,
    S_LK_ORDER,
    S_LK_OUT,
    S_LK_R,
    S_LK_START,
    S_V_ANC,
    S_V_BALL,
    S_V_LEVER,
    S_V_LINKS,
    S_V_LOCAL,
    S_V_OUT,
    S_V_PARAMS,
    S_V_PROF,
    S_V_RADII,
    S_X_ANC,
    S_X_BOUND,
    S_X_DIST,
    S_X_LINKS,
    S_X_LOCAL,
    S_X_OUT,
    S_X_PAIR,
    S_X_RADII,
    advance_check,
    capsules_collide,
    capsules_query,
    capsules_query_batch,
    certified_check,
    fused_check,
    geometry_views,
    pack_geometry,
    points_sdf,
    shortcut_path,
    spheres_collide,
    spheres_query,
    spheres_query_batch,
)
from .motion import bisection_order, check_resolution, motion_parameters
from .protocol import RobotLike, Validity
from .robotstate import (
    admissible,
    has_self_collision,
    ignored_links,
    margin_label,
    state_array,
    within_bounds,
)

if TYPE_CHECKING:
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Primitive

_COVERS = ("spheres", "capsules")
# The program slots of the packed model, in the order of FastChecker._geometry.
_GEOMETRY_SLOTS = (S_G_KINDS, S_G_STARTS, S_G_MARGINS, S_G_DATA, S_G_LO, S_G_HI, S_G_GLO, S_G_GHI, S_G_GSTART,
                   S_G_GEND)


# ---- packing the model -----------------------------------------------------------------

#: Residual obstacles share one broad-phase box this many at a time.
RESIDUAL_GROUP = 8


def _frame(origin: np.ndarray, rotation: np.ndarray) -> list[float]:
    return list(np.asarray(origin, float)) + list(np.asarray(rotation, float).ravel())


def spatial_order(pieces: list[Piece], leaf: int = RESIDUAL_GROUP) -> tuple[list[Piece], list[tuple[int, int]]]:
    """Pieces reordered for the broad phase, and their groups as (start, end) index pairs.

    Each fitted piece is a group of its own (a primitive's box is tight). Residual obstacles
    are many small boxes: they are grouped ``leaf`` at a time by a k-d split of their
    centres, so a query skips a whole group of far ones with one box test.
    """
    fits = [p for p in pieces if p.source == "fit"]
    rest = [p for p in pieces if p.source != "fit"]
    groups = [(i, i + 1) for i in range(len(fits))]
    if not rest:
        return fits, groups
    centres = np.array([_piece_centre(p) for p in rest])
    stack, leaves = [np.arange(len(rest))], []
    while stack:
        idx = stack.pop()
        if len(idx) <= leaf:
            leaves.append(idx)
            continue
        c = centres[idx]
        axis = int(np.argmax(np.ptp(c, axis=0)))
        order = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        stack.extend([order[half:], order[:half]])
    out = list(fits)
    for idx in leaves:
        groups.append((len(out), len(out) + len(idx)))
        out.extend(rest[i] for i in idx)
    return out, groups


def _piece_centre(piece: Piece) -> np.ndarray:
    p = piece.params
    for key in ("center", "origin", "apex"):
        if key in p:
            return np.asarray(p[key], dtype=np.float64)
    if "vertices" in p:
        return np.asarray(p["vertices"], dtype=np.float64).mean(axis=0)
    return np.zeros(3)


def _polytope_data(v: np.ndarray, f: np.ndarray) -> list[float]:
    """K_POLYTOPE data: counts, face planes, vertices, faces."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    planes = np.column_stack([n, np.einsum("ij,ij->i", n, a)])
    return [len(f), len(v)] + list(planes.ravel()) + list(v.ravel()) + list(f.ravel())


def pack_pieces(pieces: list[Piece], piece_groups: list[tuple[int, int]] | None = None):
    """Flatten pieces into (kinds, starts, margins, data, lo, hi, group start/end/lo/hi).

    ``piece_groups``: (start, end) ranges of pieces that share a broad-phase box (default:
    one group per piece)."""
    kinds: list[int] = []
    starts: list[int] = []
    margins: list[float] = []
    data: list[float] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    groups: list[tuple[int, int]] = []
    piece_rows: list[tuple[int, int]] = []

    def add(kind: int, values: list[float], box_lo: np.ndarray, box_hi: np.ndarray, m: float) -> None:
        kinds.append(kind)
        starts.append(len(data))
        margins.append(m)
        data.extend(float(v) for v in values)
        lo.append(np.asarray(box_lo, float) - m)
        hi.append(np.asarray(box_hi, float) + m)

    for piece in pieces:
        p, m = piece.params, piece.margin
        first = len(kinds)
        if piece.kind == "sphere":
            c, r = p["center"], p["radius"]
            add(K_SPHERE, list(c) + [r], c - r, c + r, m)
        elif piece.kind == "box":
            ext = np.abs(p["rotation"]) @ p["half"]
            add(K_BOX, _frame(p["center"], p["rotation"]) + list(p["half"]), p["center"] - ext,
                p["center"] + ext, m)
        elif piece.kind == "cylinder":
            axis = p["rotation"][:, 2]
            ext = p["radius"] * np.sqrt(np.maximum(1 - axis**2, 0)) + p["half_height"] * np.abs(axis)
            add(K_CYLINDER, _frame(p["center"], p["rotation"]) + [p["radius"], p["half_height"]],
                p["center"] - ext, p["center"] + ext, m)
        elif piece.kind == "ellipsoid":
            ext = np.sqrt((p["rotation"] ** 2) @ (p["radii"] ** 2))
            add(K_ELLIPSOID, _frame(p["center"], p["rotation"]) + list(p["radii"]), p["center"] - ext,
                p["center"] + ext, m)
        elif piece.kind == "cone":
            tan = math.tan(p["half_angle"])
            near, far = p["near"], p["far"]
            trap = [-near * tan, near, near * tan, near, far * tan, far, -far * tan, far]
            v = piece_solid_vertices(piece)
            add(K_CONE, _frame(p["apex"], p["rotation"]) + trap, v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "prism":
            poly = p["polygon"]
            v = piece_solid_vertices(piece)
            add(K_PRISM, _frame(p["origin"], p["rotation"]) + [p["thickness"], len(poly)] + list(poly.ravel()),
                v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "polytope":
            v, f = p["vertices"], p["faces"]
            add(K_POLYTOPE, _polytope_data(v, f), v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "torus":
            v, f = p["vertices"], p["faces"]
            head = _frame(p["center"], p["rotation"]) + [p["major_radius"], p["minor_radius"], p["start"], p["end"]]
            add(K_TORUS, head + _polytope_data(v, f), v.min(axis=0), v.max(axis=0), m)
        elif piece.kind == "halfspace":
            add(K_HALFSPACE, list(p["normal"]) + [p["offset"]], np.full(3, -BIG), np.full(3, BIG), m)
        elif piece.kind == "mesh":
            v, f = p["vertices"], p["faces"]
            tri = v[f]  # (F, 3, 3)
            tlo, thi = tri.min(axis=1), tri.max(axis=1)
            for t in range(len(f)):
                add(K_TRIANGLE, list(tri[t].ravel()), tlo[t], thi[t], m)
        else:
            raise ValueError(f"unknown piece kind {piece.kind!r}")
        piece_rows.append((first, len(kinds)))
    for s_, e_ in (piece_groups if piece_groups is not None else [(i, i + 1) for i in range(len(pieces))]):
        first, last = piece_rows[s_][0], piece_rows[e_ - 1][1]
        if last > first:
            groups.append((first, last))
    lo_a = np.array(lo, dtype=np.float64).reshape(-1, 3)
    hi_a = np.array(hi, dtype=np.float64).reshape(-1, 3)
    gstart = np.array([g[0] for g in groups], dtype=np.int64)
    gend = np.array([g[1] for g in groups], dtype=np.int64)
    glo = np.array([lo_a[s:e].min(axis=0) for s, e in groups], dtype=np.float64).reshape(-1, 3)
    ghi = np.array([hi_a[s:e].max(axis=0) for s, e in groups], dtype=np.float64).reshape(-1, 3)
    return (np.array(kinds, dtype=np.int64), np.array(starts, dtype=np.int64),
            np.array(margins, dtype=np.float64), np.array(data, dtype=np.float64),
            lo_a, hi_a, glo, ghi, gstart, gend)


class FastChecker:
    """Compiled collision and distance queries of a robot against a primitive world model
    (a :class:`~planning.collision.protocol.Checker`).

    Parameters
    ----------
    model : WorldModel or sequence of Primitive
    margin : float, optional
        None: every primitive's own certified margin; a number ``k``: ``k x rms`` of every
        fitted primitive (:func:`worldmodel.pieces.model_pieces`). Subtracted from the exact
        distance (the rounded Minkowski sum).
    plane_thickness : float, metres
        Thickness of the prism of a bounded plane (behind its normal), as in FCL's scene.
    cover : {"spheres", "capsules"}
        Which conservative cover of the robot to test: ``robot.spheres`` or
        ``robot.capsules``.
    quadric_sections : int, optional
        Grid resolution of general quadric patch meshes.
    margin_metres : float, optional
        One inflation in metres for every primitive instead.
    residual : bool
        Include the residual obstacles (``source == "residual"``).
    cache : bool
        Read the pieces from, and add them to, the on-disk cache
        (:func:`worldmodel.pieces.cached_model_pieces`: the same pieces, bit for bit; the
        interactive ``plan`` command uses it).

    Attributes
    ----------
    name : str
        ``"model-fast"``.
    primitives, triangles, memory_bytes, build_seconds
        Size of the representation, as for :class:`~planning.collision.scene.CollisionScene`.
    """

    def __init__(self, model: WorldModel | Sequence[Primitive], margin: float | None = None, plane_thickness: float = PLANE_DEPTH,
                 cover: str = "spheres", quadric_sections: int | None = None, *,
                 margin_metres: float | None = None, residual: bool = True, cache: bool = False) -> None:
        if cover not in _COVERS:
            raise ValueError(f"cover must be one of {', '.join(_COVERS)}, got {cover!r}")
        t0 = time.perf_counter()
        self.cover = cover
        self.margin = margin_label(margin, margin_metres)
        build = cached_model_pieces if cache else model_pieces
        self.pieces, piece_groups = spatial_order(build(model, margin, plane_thickness, quadric_sections,
                                                        margin_metres=margin_metres, residual=residual))
        # the queries take the model as two buffers (planning.kernels.pack_geometry: two
        # arguments to unbox per call instead of ten); the arrays are views into them
        self._gi, self._gf = pack_geometry(*pack_pieces(self.pieces, piece_groups))
        self._geometry = geometry_views.py_func(self._gi, self._gf)
        (self._kinds, self._starts, self._margins, self._data, self._lo, self._hi,
         self._glo, self._ghi, self._gstart, self._gend) = self._geometry
        self.name = "model-fast"
        prims = getattr(model, "primitives", model)
        self.primitives = len(prims)
        self.triangles = int(np.sum(self._kinds == K_TRIANGLE))
        self.memory_bytes = int(self._gi.nbytes + self._gf.nbytes)
        self.build_seconds = time.perf_counter() - t0
        self.stats = {"pieces": len(self.pieces), "margin": self.margin, "cover": cover}
        self._masks: dict[tuple[int, str], tuple[RobotLike, np.ndarray | None]] = {}
        self._programs: dict[int, tuple[RobotLike, tuple[np.ndarray, np.ndarray] | None]] = {}

    def __repr__(self) -> str:
        return f"FastChecker(pieces={len(self.pieces)}, cover={self.cover!r}, margin={self.margin})"

    def size_stats(self) -> dict[str, Any]:
        d = {"name": self.name, "primitives": self.primitives, "triangles": self.triangles,
             "objects": len(self._kinds), "memory_bytes": self.memory_bytes, "build_seconds": self.build_seconds}
        d.update(self.stats)
        return d

    # ---- raw kernels -----------------------------------------------------------------
    def point_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (N,) from points (N, 3) to the (inflated) model; for tests."""
        pts = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
        if len(self._kinds) == 0:
            return np.full(len(pts), np.inf)
        return points_sdf(pts, self._kinds, self._starts, self._margins, self._data)

    def _moving(self, robot: RobotLike) -> np.ndarray | None:
        """Indices of the cover elements on moving links (None: all of them)."""
        key = (id(robot), self.cover)
        hit = self._masks.get(key)
        if hit is not None and hit[0] is robot:
            return hit[1]
        links = np.asarray(robot.sphere_links if self.cover == "spheres" else robot.capsule_links)
        skip = ignored_links(robot, lambda qs: self._link_hits(robot, links, qs))[links]
        index = None if not np.any(skip) else np.flatnonzero(~skip)
        self._masks[key] = (robot, index)
        return index

    def _link_hits(self, robot: RobotLike, links: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """(B, L) bool: links whose cover elements touch the model (for ``ignored_links``)."""
        out = np.zeros((len(qs), len(robot.link_names)), dtype=bool)
        if len(self._kinds) == 0:
            return out
        if self.cover == "spheres":
            c, r = robot.spheres_batch(qs)
            c = np.ascontiguousarray(c, dtype=np.float64)
            r = np.ascontiguousarray(np.broadcast_to(r, c.shape[:2]), dtype=np.float64)
            for b in range(len(qs)):
                for k in range(c.shape[1]):
                    ck = np.ascontiguousarray(c[b:b + 1, k:k + 1])
                    rk = np.ascontiguousarray(r[b:b + 1, k:k + 1])
                    if spheres_query(ck, rk, 0, self._gi, self._gf, 0.0, 0.0) < 0.0:
                        out[b, links[k]] = True
            return out
        a, bb, r = robot.capsules_batch(qs)
        a = np.ascontiguousarray(a, dtype=np.float64)
        bb = np.ascontiguousarray(bb, dtype=np.float64)
        r = np.ascontiguousarray(np.broadcast_to(r, a.shape[:2]), dtype=np.float64)
        for b in range(len(qs)):
            for k in range(a.shape[1]):
                ak = np.ascontiguousarray(a[b:b + 1, k:k + 1])
                bk = np.ascontiguousarray(bb[b:b + 1, k:k + 1])
                rk = np.ascontiguousarray(r[b:b + 1, k:k + 1])
                if capsules_query(ak, bk, rk, 0, self._gi, self._gf, 0.0, 0.0) < 0.0:
                    out[b, links[k]] = True
        return out

    def ignored_links(self, robot: RobotLike) -> list[str]:
        """Names of the robot's links this checker does not test (see
        :func:`planning.collision.robotstate.ignored_links`)."""
        idx = self._moving(robot)
        links = np.asarray(robot.sphere_links if self.cover == "spheres" else robot.capsule_links)
        kept = set(links.tolist() if idx is None else links[idx].tolist())
        return [n for k, n in enumerate(robot.link_names) if k not in kept]

    def _cover(self, robot: RobotLike, q: np.ndarray) -> tuple[np.ndarray, ...]:
        idx = self._moving(robot)
        if self.cover == "spheres":
            c, r = robot.spheres(q)
            out = (c, r)
        else:
            out = robot.capsules(q)
        if idx is not None:
            out = tuple(np.asarray(x)[idx] for x in out)
        # writable copies (the radii are the robot's read-only array), as a batch of one
        # configuration: the distance kernels then run under one compiled signature,
        # prepare's
        return tuple(np.array(x, dtype=np.float64)[None] for x in out)

    def _query(self, robot: RobotLike, q: np.ndarray, cap: float, stop_below: float) -> float:
        if len(self._kinds) == 0:
            return math.inf
        cover = self._cover(robot, q)
        if self.cover == "spheres":
            return spheres_query(cover[0], cover[1], 0, self._gi, self._gf, cap, stop_below)
        return capsules_query(cover[0], cover[1], cover[2], 0, self._gi, self._gf, cap, stop_below)

    def _query_batch(self, robot: RobotLike, qs: np.ndarray, cap: float, stop_below: float,
                     order: np.ndarray | None = None, first_only: bool = False) -> np.ndarray:
        if len(self._kinds) == 0:
            return np.full(len(qs), math.inf)
        if order is None:
            order = np.arange(len(qs), dtype=np.int64)
        cover = self.prepare(robot, qs)
        if self.cover == "spheres":
            return spheres_query_batch(cover[0], cover[1], order, self._gi, self._gf, cap, stop_below, first_only)
        return capsules_query_batch(cover[0], cover[1], cover[2], order, self._gi, self._gf, cap, stop_below,
                               first_only)

    # ---- the CollisionScene interface ----------------------------------------------------
    def collide(self, robot: RobotLike, q: Sequence[float]) -> bool:
        """Whether the robot's cover at ``q`` touches the model (no bounds/self test)."""
        return bool(self._query(robot, np.asarray(q, dtype=np.float64), 0.0, 0.0) < 0.0)

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """(B, dof) -> (B,) bool: one vectorised cover computation and one compiled call."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        return self._query_batch(robot, qs, 0.0, 0.0) < 0.0

    def prepare(self, robot: RobotLike, qs: np.ndarray) -> tuple[np.ndarray, ...]:
        """The robot's cover at many configurations, for :meth:`collide_prepared`:
        ``(centres (B, K, 3), radii (B, K))`` or ``(a, b, radii)`` for capsules."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        idx = self._moving(robot)
        if self.cover == "spheres":
            c, r = robot.spheres_batch(qs)
            ends = [np.asarray(c)]
        else:
            a, b, r = robot.capsules_batch(qs)
            ends = [np.asarray(a), np.asarray(b)]
        r = np.broadcast_to(np.asarray(r, dtype=np.float64), ends[0].shape[:2])
        if idx is not None:
            ends = [e[:, idx] for e in ends]
            r = r[:, idx]
        return tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (*ends, r))

    def collide_prepared(self, robot: RobotLike, prepared: tuple[np.ndarray, ...], i: int) -> bool:
        """:meth:`collide` for configuration ``i`` of :meth:`prepare`'s output: one
        compiled call on the packed model (the robot's kinematics excluded)."""
        if len(self._kinds) == 0:
            return False
        if self.cover == "spheres":
            return spheres_collide(prepared[0], prepared[1], i, self._gi, self._gf)
        return capsules_collide(prepared[0], prepared[1], prepared[2], i, self._gi, self._gf)

    def min_distance(self, robot: RobotLike, q: Sequence[float]) -> float:
        """Signed minimum distance (metres) between the robot's cover and the model:
        positive apart, negative overlapping (an underestimate of the depth inside an
        ellipsoid); ``inf`` for an empty model. A lower bound of the robot's true distance,
        exact for a sphere robot."""
        return float(self._query(robot, np.asarray(q, dtype=np.float64), math.inf, -math.inf))

    def min_distance_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """:meth:`min_distance` for (B, dof) configurations -> (B,)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        return self._query_batch(robot, qs, math.inf, -math.inf)

    def distance(self, robot: RobotLike, q: Sequence[float]) -> float:
        """As :meth:`CollisionScene.distance`: the minimum distance, 0.0 in contact."""
        return max(self.min_distance(robot, q), 0.0)

    # ---- the planner's checks ----------------------------------------------------------
    def program(self, robot: RobotLike) -> tuple[np.ndarray, np.ndarray] | None:
        """The fused-kernel program of ``robot`` with this checker's cover and model
        (:mod:`planning.kernels`), built once per robot; None for a robot type the fused
        kernels do not know."""
        key = id(robot)
        hit = self._programs.get(key)
        if hit is not None and hit[0] is robot:
            return hit[1]
        p = robot.kernel_program()
        program = None
        if p is not None:
            idx = self._moving(robot)
            if self.cover == "spheres":
                links, a, b, r = robot.sphere_links, robot.sphere_centres_local, None, robot.sphere_radii
            else:
                links, a, b, r = robot.capsule_links, robot.capsule_a_local, robot.capsule_b_local, robot.capsule_radii
            keep = np.arange(len(r)) if idx is None else idx
            p.meta[M_COVER] = COVER_SPHERES if self.cover == "spheres" else COVER_CAPSULES
            p.meta[M_GEOMETRY] = int(len(self._kinds) > 0)
            p.ints(S_CV_LINKS, np.asarray(links)[keep])
            p.floats(S_CV_A, np.asarray(a).reshape(-1, 3)[keep])
            if b is not None:
                p.floats(S_CV_B, np.asarray(b).reshape(-1, 3)[keep])
            p.floats(S_CV_R, np.asarray(r)[keep])
            p.scratch(S_CV_OUTA, (1, len(keep), 3))
            p.scratch(S_CV_OUTB, (1, len(keep), 3))
            for slot, value in zip(_GEOMETRY_SLOTS, self._geometry):
                (p.ints if value.dtype.kind == "i" else p.floats)(slot, value)
            if self.cover == "spheres":
                _link_groups(p, np.asarray(links)[keep], np.asarray(a).reshape(-1, 3)[keep], np.asarray(r)[keep])
            _certification_points(p, robot, np.asarray(links)[keep], np.asarray(a).reshape(-1, 3)[keep],
                                  None if b is None else np.asarray(b).reshape(-1, 3)[keep])
            if self.cover == "spheres":
                _advance_slots(p, robot, keep)
            program = p.build()
        self._programs[key] = (robot, program)
        return program

    def validity_checker(self, robot: RobotLike, clearance: float = 0.0) -> Validity:
        """A ``q -> bool`` state validity test: joint bounds, self-collision, and the model
        at least ``clearance`` metres away (touching counts as invalid).

        One compiled call per state (:func:`planning.kernels.fused_check`: bounds,
        kinematics, cover, self-collision, distances); a (dof,) float64 array goes in
        without conversion."""
        program = self.program(robot)
        if program is None:
            return self._validity_unfused(robot, clearance)
        fb, ib = program
        c = float(clearance)
        kernel = fused_check
        ndarray, f64, shape = np.ndarray, np.dtype(np.float64), (int(robot.dof),)

        def valid(q: Sequence[float]) -> bool:
            if q.__class__ is not ndarray or q.dtype is not f64 or q.shape != shape:
                q = state_array(robot, q)
            return kernel(q, q, 0.0, fb, ib, c, False)[0]

        return valid

    def _validity_unfused(self, robot: RobotLike, clearance: float = 0.0) -> Validity:
        """:meth:`validity_checker` through the robot's methods (any robot type; the
        reference the fused kernel is tested against)."""
        self_check = has_self_collision(robot)
        query = self._query
        c = float(clearance)

        def valid(q: Sequence[float]) -> bool:
            x = np.asarray(q, dtype=np.float64)
            if not admissible(robot, x, self_check):
                return False
            return not query(robot, x, c, c) < c

        return valid

    def motion_valid(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                     clearance: float = 0.0) -> tuple[bool, int]:
        """Whether the motion ``q1 -> q2`` is valid at states no more than ``resolution``
        metres of robot motion apart (:func:`planning.collision.motion.motion_parameters`): one
        compiled call (:func:`planning.kernels.fused_check`) interpolates, poses
        and checks the states in bisection order, stopping at the first invalid one.
        ``q1`` is assumed valid (the planner checked it).

        Returns
        -------
        (valid, checked)
            ``checked``: the states evaluated (the validity checks it stands for): all of
            them for a valid motion, up to and including the first invalid one otherwise
            (1 when the last state is out of bounds), as
            :meth:`CollisionScene.motion_valid <planning.collision.scene.CollisionScene.motion_valid>` counts.
        """
        program = self.program(robot)
        if program is None:
            return self._motion_valid_unfused(robot, q1, q2, resolution, clearance)
        check_resolution(resolution)
        ok, n = fused_check(state_array(robot, q1), state_array(robot, q2), float(resolution),
                            program[0], program[1], float(clearance), True)
        return bool(ok), int(n)

    def _motion_valid_unfused(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                              clearance: float = 0.0) -> tuple[bool, int]:
        """:meth:`motion_valid` through the robot's methods and batched queries (any robot
        type; the reference the fused kernel is tested against)."""
        states = robot.interpolate(q1, q2, motion_parameters(robot, q1, q2, resolution))
        if not within_bounds(robot, states[-1]):
            return False, 1
        order = bisection_order(len(states))
        # position (in bisection order) of the first invalid state; len(states): none
        first = len(states)
        if len(self._kinds):
            c = float(clearance)
            # the states after the first hit are not evaluated: they keep the cap c
            hit = self._query_batch(robot, states, c, c, order, True)[order] < c
            if np.any(hit):
                first = int(np.argmax(hit))
        if has_self_collision(robot):
            for k in range(first):
                if robot.in_self_collision(states[order[k]]):
                    first = k
                    break
        if first < len(states):
            return False, first + 1
        return True, len(states)

    # ---- certified motion checks and compiled shortcutting ------------------------------
    def certified_motion_valid(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                               clearance: float = 0.0) -> tuple[bool, int] | None:
        """:meth:`motion_valid`'s answer from fewer evaluated states, by conservative
        advancement (:func:`planning.kernels.certified_check`): every state of the dense check
        (the same ``resolution`` steps) is either evaluated or certified free by the
        clearance of an evaluated one and a bound of the cover's motion. ``q1`` is evaluated
        too. None for a robot type the fused kernels do not know.

        Returns
        -------
        (valid, evaluated) or None
            ``evaluated``: the states whose distances were computed (``q1`` included).

        Examples
        --------
        >>> import numpy as np
        >>> from worldmodel.model import WorldModel
        >>> from worldmodel.primitives import Box
        >>> from planning.robots import make_robot
        >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]),
        ...            size=np.array([0.2, 1.0, 1.0]))
        >>> ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
        >>> fc = FastChecker(WorldModel([wall]))
        >>> fc.certified_motion_valid(ball, [-0.5, 0, 0.5], [0.5, 0, 0.5], 0.01)[0]
        False
        >>> ok, evaluated = fc.certified_motion_valid(ball, [-0.5, 0.8, 0.5], [0.5, 0.8, 0.5], 0.01)
        >>> ok, evaluated < fc.motion_valid(ball, [-0.5, 0.8, 0.5], [0.5, 0.8, 0.5], 0.01)[1]
        (True, True)
        """
        program = self.program(robot)
        if program is None:
            return None
        check_resolution(resolution)
        ok, n, _ = certified_check(state_array(robot, q1), state_array(robot, q2), float(resolution),
                                   program[0], program[1], float(clearance))
        return bool(ok), int(n)

    def advance_motion_valid(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                             clearance: float = 0.0, check_start: bool = False) -> tuple[bool, int] | None:
        """:meth:`motion_valid`'s verdict (the same states, ``resolution`` apart, each valid)
        from few evaluated states, by per-element conservative advancement
        (:func:`planning.kernels.advance_check`): each cover sphere and self-collision capsule
        pair carries its own margin from the states evaluated for it, along a bound of its own
        motion, and a stretch of the motion is skipped once every element's margins at its
        ends cover its motion in between. Sphere covers on arms and sphere robots; other
        robots and covers get the dense check. ``check_start``: also reject the motion when
        ``q1`` is invalid (else it is assumed valid, as by :meth:`motion_valid`). None for a
        robot type the fused kernels do not know.

        Returns
        -------
        (valid, evaluated) or None
            ``evaluated``: the states whose kinematics and distances were computed (``q1``
            included).

        Examples
        --------
        >>> import numpy as np
        >>> from worldmodel.model import WorldModel
        >>> from worldmodel.primitives import Box
        >>> from planning.robots import make_robot
        >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]),
        ...            size=np.array([0.2, 1.0, 1.0]))
        >>> ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
        >>> fc = FastChecker(WorldModel([wall]))
        >>> fc.advance_motion_valid(ball, [-0.5, 0, 0.5], [0.5, 0, 0.5], 0.01)[0]
        False
        >>> ok, evaluated = fc.advance_motion_valid(ball, [-0.5, 0.8, 0.5], [0.5, 0.8, 0.5], 0.01)
        >>> ok, evaluated, fc.motion_valid(ball, [-0.5, 0.8, 0.5], [0.5, 0.8, 0.5], 0.01)[1]
        (True, 5, 100)
        """
        program = self.program(robot)
        if program is None:
            return None
        check_resolution(resolution)
        ok, n = advance_check(state_array(robot, q1), state_array(robot, q2), float(resolution), program[0],
                              program[1], float(clearance), bool(check_start))
        return bool(ok), int(n)

    def shortcut(self, robot: RobotLike, states: np.ndarray, resolution: float, clearance: float = 0.0,
                 seed: int = 0, attempts: int = 200, max_failures: int = 40, certified: bool = True,
                 advance: bool = False) -> tuple[np.ndarray, int, int] | None:
        """Shorten a valid path in one compiled call (:func:`planning.kernels.shortcut_path`:
        vertex reduction, random shortcuts, vertex reduction), every new motion passing
        :meth:`certified_motion_valid` (``certified``; else the dense check of
        :meth:`motion_valid` with its start state checked too, answered by
        :meth:`advance_motion_valid` when ``advance``: the same verdicts, so the same path, from
        fewer evaluated states). Deterministic under ``seed``. None for a robot type the fused
        kernels do not know.

        Returns
        -------
        (states (m', dof), motions checked, states evaluated) or None

        Examples
        --------
        >>> import numpy as np
        >>> from worldmodel.model import WorldModel
        >>> from worldmodel.primitives import Box
        >>> from planning.robots import make_robot
        >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]),
        ...            size=np.array([0.2, 1.0, 1.0]))
        >>> ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
        >>> zigzag = np.array([[-0.5, 0.8, 0.5], [0.0, 0.9, 0.5], [0.5, 0.8, 0.5]])
        >>> out, motions, evaluated = FastChecker(WorldModel([wall])).shortcut(ball, zigzag, 0.01)
        >>> len(out)  # the straight motion at y = 0.8 clears the wall
        2
        """
        program = self.program(robot)
        if program is None:
            return None
        check_resolution(resolution)
        path = np.ascontiguousarray(np.asarray(states, dtype=np.float64).reshape(len(states), int(robot.dof)))
        out, motions, evaluated = shortcut_path(path, float(resolution), program[0], program[1], float(clearance),
                                                int(seed) & 0x7FFFFFFF, int(attempts), int(max_failures),
                                                1 if certified else (2 if advance else 0))
        return out, int(motions), int(evaluated)


def _link_groups(p: Any, links: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> None:
    """The sphere cover grouped by link, each group in one bounding sphere (link culling in
    :func:`planning.kernels.spheres_min_linked`); only for robots with more than one link
    among their spheres (a single group would be a test more per model group)."""
    groups = list(dict.fromkeys(links.tolist()))
    if len(groups) < 2:
        return
    order, start, local, rad = [], [0], [], []
    for li in groups:
        idx = np.flatnonzero(links == li)
        c = centres[idx]
        mid = 0.5 * (c.min(axis=0) + c.max(axis=0))
        local.append(mid)
        rad.append(float(np.max(np.linalg.norm(c - mid, axis=1) + radii[idx])) * (1 + 1e-12) + 1e-12)
        order.extend(idx.tolist())
        start.append(len(order))
    p.meta[M_LINKED] = 1
    p.ints(S_LK_LINKS, groups)
    p.floats(S_LK_LOCAL, np.array(local).reshape(-1, 3))
    p.floats(S_LK_R, rad)
    p.ints(S_LK_START, start)
    p.ints(S_LK_ORDER, order)
    p.scratch(S_LK_OUT, (1, len(groups), 3))


def _mids(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Capsule segments' midpoints and half lengths (the sphere around each segment)."""
    return 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)


def _certification_points(p: Any, robot: RobotLike, links: np.ndarray, a: np.ndarray, b: np.ndarray | None) -> None:
    """The certification points of :func:`planning.kernels.certified_check` (the comment above
    ``S_X_LINKS``): the checked cover's elements (sphere centres; capsule midpoints with half
    their length as extra radius), then the self-collision capsules'."""
    if b is None:
        local, rad = a, np.zeros(len(a))
    else:
        local, rad = _mids(a, b)
    xl, xloc, xrad = [links], [local], [rad]
    if p.meta[M_SELF]:
        sm, sr = _mids(np.asarray(robot.capsule_a_local).reshape(-1, 3), np.asarray(robot.capsule_b_local).reshape(-1, 3))
        xl.append(np.asarray(robot.capsule_links))
        xloc.append(sm)
        xrad.append(sr)
    all_links = np.concatenate(xl).astype(np.int64)
    p.meta[M_X_OBSTACLE] = len(links)
    p.ints(S_X_LINKS, all_links)
    p.floats(S_X_LOCAL, np.concatenate(xloc).reshape(-1, 3))
    p.floats(S_X_RADII, np.concatenate(xrad))
    if p.meta[M_ROBOT] == ROBOT_ARM:
        p.ints(S_X_ANC, robot.joint_ancestors(all_links))
    else:
        p.ints(S_X_ANC, np.zeros((len(all_links), 1), dtype=np.int64))
    p.scratch(S_X_OUT, (1, len(all_links), 3))
    p.scratch(S_X_BOUND, (len(all_links),))
    p.scratch(S_X_DIST, (len(all_links),))
    p.scratch(S_X_PAIR, (max(len(np.asarray(robot.self_collision_capsule_pairs).reshape(-1, 2)), 1),))


def _advance_slots(p: Any, robot: RobotLike, keep: np.ndarray) -> None:
    """The slots of :func:`planning.kernels.advance_check` (the comment above its ``S_V_BALL``)
    for a sphere cover on an arm or a sphere robot (others keep the dense check: M_ADVANCE 0):
    the checked spheres' indices ``keep`` in the whole sphere cover, whose displacement
    profile the state count's bound computes, and both capsules of each self-collision pair
    as balls around their midpoints, moved by the joints below the pair's common link."""
    kind = p.meta[M_ROBOT]
    if kind not in (ROBOT_ARM, ROBOT_SPHERE):
        return
    keep = np.asarray(keep, dtype=np.int64)
    p.ints(S_V_BALL, keep)
    p.scratch(S_V_PROF, (DISPLACEMENT_SEGMENTS_MAX + 1, max(len(np.asarray(robot.sphere_radii)), 1)))
    p.floats(S_V_PARAMS, [ADVANCE_REACH])
    pairs = np.asarray(robot.self_collision_capsule_pairs, dtype=np.int64).reshape(-1, 2)
    if p.meta[M_SELF] and kind == ROBOT_ARM:
        mids, halves = _mids(np.asarray(robot.capsule_a_local).reshape(-1, 3),
                             np.asarray(robot.capsule_b_local).reshape(-1, 3))
        cl = np.asarray(robot.capsule_links, dtype=np.int64)
        parent = np.asarray(robot._parent)
        idx = pairs.ravel()
        refs = np.repeat([_common_link(parent, int(cl[i]), int(cl[j])) for i, j in pairs], 2)
        links = cl[idx]
        p.ints(S_V_LINKS, links)
        p.floats(S_V_LOCAL, mids[idx])
        p.floats(S_V_RADII, halves[idx])
        # joints that move a point but not its pair's common link (those move both alike)
        p.ints(S_V_ANC, robot.joint_ancestors(links) * (1 - robot.joint_ancestors(refs)))
        p.scratch(S_V_OUT, (2, len(idx), 3))
        p.scratch(S_V_LEVER, (len(idx),))
    elif p.meta[M_SELF]:
        return
    else:
        p.scratch(S_V_LEVER, (1,))
    p.meta[M_ADVANCE] = 1


def _common_link(parent: np.ndarray, i: int, j: int) -> int:
    """The deepest link that is an ancestor of (or equal to) both links i and j."""
    up = {i}
    while i != 0:
        i = int(parent[i])
        up.add(i)
    while j not in up:
        j = int(parent[j])
    return j
