"""FCL collision scenes: the world model and the raw triangulated scan behind one class,
:class:`CollisionScene` (the occupancy octree, :func:`planning.collision.octree.octree_scene`,
is one too), because the benchmark compares them:

- :func:`model_scene`: every primitive of a :class:`~worldmodel.model.WorldModel` as the
  matching FCL geometry with its pose, all in one ``DynamicAABBTreeCollisionManager``;
- :func:`raw_mesh_scene`: the raw triangulated scan as one ``BVHModel`` (OBBRSS).

A query poses the robot's FCL shapes (``robot.shapes`` at ``robot.shape_transforms(q)``) and
makes ONE manager call (robot manager vs scene manager; object vs scene manager for a
single-shape robot; a plain ``fcl.collide`` when both sides are one object, as for a sphere
robot against the raw mesh or the octree). python-fcl then calls back into Python once per
broad-phase candidate pair; there is never a Python loop over the obstacles. In the planner's
per-state check the robot half (bounds, kinematics, self-collision, the shape poses) is one
compiled call (:func:`planning.kernels.fused_pose_state`), and only the moving links' shapes
are posed.

The geometry of a primitive model is decomposed once, by :func:`worldmodel.pieces.model_pieces`,
into convex *pieces* (and, for general quadric patches, triangle meshes) that both this module
and the compiled fast path (:mod:`planning.collision.fast`) use, so the two answer for the same
solids.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from worldmodel.pieces import cached_model_pieces, model_pieces
from worldmodel.primitives import PLANE_DEPTH

from ..kernels import (
    S_P_LINKS,
    S_P_LOCAL,
    S_P_OUT,
    ProgramBuilder,
    fused_motion_states,
    fused_pose_state,
    poses_from_transforms,
    program_view,
)
from .fclgeometry import (
    AABB_TREE_NODE,
    fcl_bvh,
    fcl_geometry,
    mesh_bytes,
    robot_fcl_geometry,
)
from .motion import bisection_order, check_resolution, motion_parameters
from .protocol import RobotLike, Validity
from .robotstate import (
    admissible,
    has_self_collision,
    ignored_links,
    margin_label,
    state_array,
)

if TYPE_CHECKING:
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Primitive

# ---- the robot in FCL -------------------------------------------------------------------

class _FclVector:
    """A 3-vector that python-fcl reads without a copy.

    python-fcl converts a vector argument with ``arr.astype(numpy.float64)`` (a new array)
    and then takes a typed memoryview of the result; for a numpy row that costs about as much
    as the rest of ``setTranslation``. ``astype`` here returns a memoryview of the row
    itself, which Cython reads in place (the row's current values: the buffer is updated in
    place before every pose).
    """

    __slots__ = ("_view",)

    def __init__(self, row: np.ndarray) -> None:
        self._view = memoryview(row)

    def astype(self, dtype: Any, *args: Any, **kwargs: Any) -> memoryview:
        return self._view


class _RobotBody:
    """The robot's shapes as FCL objects in their own manager, posed per query.

    Poses go through a buffer ``poses`` (S', 7): translation and unit quaternion (w, x, y, z)
    per checked shape, written by a compiled kernel and handed to python-fcl with one
    ``setTranslation`` per shape and one ``setQuatRotation`` per non-spherical shape (a
    quaternion is read element by element, far cheaper than a 3x3 matrix argument).
    ``program`` is the fused-kernel program (:func:`planning.kernels.fused_pose_state`)
    that fills the buffer from a configuration, or None for a robot type it does not know.
    """

    def __init__(self, robot: RobotLike, skip_links: np.ndarray | None = None) -> None:
        import fcl

        self.robot = robot
        self.objects = []
        self.rotates = []
        skip = np.zeros(len(robot.link_names), dtype=bool) if skip_links is None else skip_links
        self.index = np.array([i for i, shape in enumerate(robot.shapes) if not skip[shape.link]], dtype=np.int64)
        for i in self.index:
            shape = robot.shapes[i]
            self.objects.append(fcl.CollisionObject(robot_fcl_geometry(shape), fcl.Transform()))
            self.rotates.append(shape.kind != "sphere")
        if not robot.shapes:
            raise ValueError(f"robot {robot.name!r} has no collision shapes")
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        if self.objects:
            self.manager.registerObjects(self.objects)
        self.manager.setup()
        self.single = self.objects[0] if len(self.objects) == 1 else None
        self.empty = not self.objects
        builder = robot.kernel_program()
        fused = builder is not None
        if builder is None:
            builder = ProgramBuilder()
        builder.ints(S_P_LINKS, [robot.shapes[i].link for i in self.index])
        builder.floats(S_P_LOCAL, np.array([robot.shapes[i].local for i in self.index]).reshape(-1, 4, 4))
        builder.scratch(S_P_OUT, (len(self.index), 7))
        fb, ib = builder.build()
        self.program = (fb, ib) if fused else None
        self.poses = program_view(fb, ib, S_P_OUT, 2)
        self._translations = [(obj.setTranslation, _FclVector(self.poses[k, :3])) for k, obj in enumerate(self.objects)]
        self._rotations = [(obj.setQuatRotation, memoryview(self.poses[k, 3:]))
                           for k, (obj, rot) in enumerate(zip(self.objects, self.rotates)) if rot]

    def place(self) -> None:
        """Hand the poses in ``poses`` to FCL."""
        for set_translation, t in self._translations:
            set_translation(t)
        for set_rotation, r in self._rotations:
            set_rotation(r)
        if self.single is None:
            self.manager.update()

    def pose(self, transforms: np.ndarray) -> None:
        """Place every checked shape; ``transforms`` (S, 4, 4) float64 world-from-shape,
        for all the robot's shapes."""
        poses_from_transforms(np.ascontiguousarray(transforms, dtype=np.float64), self.index, self.poses)
        self.place()



# ---- the scene ----------------------------------------------------------------------------

class _Hit:
    __slots__ = ("hit",)

    def __init__(self) -> None:
        self.hit = False


def _robot_first_distance(scene_obj, robot_obj, data):
    """Distance callback for ``scene_manager.distance(robot)``: FCL passes the scene's
    object first; the pair is evaluated robot first, because FCL's GJK distance is not
    symmetric and far more accurate with the robot's primitive first (a sphere 0.96 m from
    a plane prism: 2e-6 m error that way, 2 mm the other)."""
    import fcl

    if data.done:
        return True, data.result.min_distance
    fcl.distance(robot_obj, scene_obj, data.request, data.result)
    dist = data.result.min_distance
    return dist <= 0, dist


class CollisionScene:
    """A world as FCL geometry in one collision manager; the general checker for every
    representation (a :class:`~planning.collision.protocol.Checker`).

    Attributes
    ----------
    name : str
        ``"model"``, ``"raw_mesh"`` or ``"octree"`` (the benchmark's representation name).
    primitives : int
        World-model primitives it represents (0 for the scan-based scenes).
    triangles : int
        Triangles held in FCL geometry (BVH meshes and convex hulls).
    objects : int
        FCL collision objects in the manager.
    memory_bytes : int
        Estimate of the memory of FCL's geometry and its broad-phase tree.
    build_seconds : float
        Wall time to build the FCL structures from the input.
    stats : dict
        Further numbers of the representation (octree leaves, resolution, ...).

    Examples
    --------
    A 0.2 m thick wall and a ball of radius 0.1 m:

    >>> import numpy as np
    >>> from worldmodel.model import WorldModel
    >>> from worldmodel.primitives import Box
    >>> from planning.robots import make_robot
    >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]), size=np.array([0.2, 1.0, 1.0]))
    >>> scene = model_scene(WorldModel([wall]), margin=0)
    >>> scene.name, scene.primitives, scene.objects
    ('model', 1, 1)
    >>> ball = make_robot("sphere:0.1")
    >>> scene.collide_batch(ball, np.array([[0.0, 0.0, 0.5], [0.5, 0.0, 0.5]])).tolist()
    [True, False]
    >>> round(scene.distance(ball, [0.5, 0.0, 0.5]), 3)  # 0.5 - 0.1 (wall) - 0.1 (ball)
    0.3
    """

    def __init__(self, name: str, objects: list, *, primitives: int, triangles: int, memory_bytes: int,
                 build_seconds: float, stats: dict | None = None) -> None:
        import fcl

        self.name = name
        self._fcl_objects = list(objects)
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        if self._fcl_objects:
            self.manager.registerObjects(self._fcl_objects)
        self.manager.setup()
        self.primitives = int(primitives)
        self.triangles = int(triangles)
        self.objects = len(self._fcl_objects)
        self.memory_bytes = int(memory_bytes + AABB_TREE_NODE * max(2 * self.objects - 1, 0))
        self.build_seconds = float(build_seconds)
        self.stats = dict(stats or {})
        self._bodies: dict[int, _RobotBody] = {}
        self._validity: dict[tuple[int, float], tuple[RobotLike, Validity]] = {}
        self._request = fcl.CollisionRequest()
        # python-fcl builds a CollisionResult per call unless given one; the contacts it
        # appends are cleared after each hit (only the call's return value is read)
        self._result = fcl.CollisionResult()
        self._fcl_collide = fcl.collide
        self._hit = _Hit()
        self._only = self._fcl_objects[0] if len(self._fcl_objects) == 1 else None
        req, res, collide = self._request, self._result, fcl.collide

        def callback(o1, o2, d):
            if collide(o1, o2, req, res) > 0:
                res.contacts.clear()
                d.hit = True
                return True
            return False

        self._callback = callback

    def __repr__(self) -> str:
        return (f"CollisionScene({self.name!r}, objects={self.objects}, primitives={self.primitives}, "
                f"triangles={self.triangles})")

    def size_stats(self) -> dict[str, Any]:
        """primitives, triangles, objects, memory_bytes, build_seconds (and ``stats``)."""
        d = {"name": self.name, "primitives": self.primitives, "triangles": self.triangles,
             "objects": self.objects, "memory_bytes": self.memory_bytes, "build_seconds": self.build_seconds}
        d.update(self.stats)
        return d

    def _body(self, robot: RobotLike) -> _RobotBody:
        body = self._bodies.get(id(robot))
        if body is None or body.robot is not robot:
            full = _RobotBody(robot)
            body = _RobotBody(robot, ignored_links(robot, lambda qs: self._link_hits(full, qs)))
            self._bodies[id(robot)] = body
        return body

    def _link_hits(self, full: _RobotBody, qs: np.ndarray) -> np.ndarray:
        """(B, L) bool: links touching the scene, shape by shape (for :func:`ignored_links`)."""
        import fcl

        robot = full.robot
        out = np.zeros((len(qs), len(robot.link_names)), dtype=bool)
        if not self._fcl_objects:
            return out
        req = self._request

        def callback(o1, o2, d):
            if fcl.collide(o1, o2, req) > 0:
                d.hit = True
                return True
            return False

        for b, t in enumerate(robot.shape_transforms_batch(qs)):
            full.pose(t)
            for i, obj in zip(full.index, full.objects):
                data = _Hit()
                self.manager.collide(obj, data, callback)
                out[b, robot.shapes[i].link] |= data.hit
        return out

    def ignored_links(self, robot: RobotLike) -> list[str]:
        """Names of the robot's links this scene does not check (see :func:`ignored_links`)."""
        body = self._body(robot)
        kept = {robot.shapes[i].link for i in body.index}
        return [n for k, n in enumerate(robot.link_names) if k not in kept]

    def _collide_posed(self, body: _RobotBody) -> bool:
        if not self._fcl_objects or body.empty:
            return False
        if body.single is not None and self._only is not None:
            # one object against one: the manager would only add its box test and a
            # Python callback; FCL's narrow phase starts with the same test
            if self._fcl_collide(self._only, body.single, self._request, self._result) > 0:
                self._result.contacts.clear()
                return True
            return False
        data = self._hit
        data.hit = False
        if body.single is not None:
            self.manager.collide(body.single, data, self._callback)
        else:
            self.manager.collide(body.manager, data, self._callback)
        return data.hit

    def _distance_posed(self, body: _RobotBody) -> float:
        if not self._fcl_objects or body.empty:
            return math.inf
        if self._collide_posed(body):
            return 0.0
        import fcl

        data = fcl.DistanceData()
        if body.single is not None:
            self.manager.distance(body.single, data, _robot_first_distance)
        else:
            self.manager.distance(body.manager, data, _robot_first_distance)
        return max(float(data.result.min_distance), 0.0)

    def collide(self, robot: RobotLike, q: Sequence[float]) -> bool:
        """Whether the robot at configuration ``q`` touches the scene (no bounds or
        self-collision test; see :meth:`validity_checker`).

        Parameters
        ----------
        robot : RobotLike
        q : (dof,) float64
        """
        body = self._body(robot)
        body.pose(robot.shape_transforms(np.asarray(q, dtype=np.float64)))
        return self._collide_posed(body)

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """:meth:`collide` for many configurations (B, dof) -> (B,) bool.

        FCL has no batched query: the shape poses come from one
        ``shape_transforms_batch`` call, then one manager call per configuration.
        """
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        body = self._body(robot)
        transforms = robot.shape_transforms_batch(qs)
        out = np.zeros(len(qs), dtype=bool)
        for i, t in enumerate(transforms):
            body.pose(t)
            out[i] = self._collide_posed(body)
        return out

    def prepare(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """Pose data of many configurations for :meth:`collide_prepared`: the shape
        transforms (B, S, 4, 4). With the same call on a :class:`~planning.collision.fast.FastChecker`
        this lets a benchmark time the collision query alone, per representation, on the
        same configurations (the robot's kinematics excluded)."""
        return robot.shape_transforms_batch(np.atleast_2d(np.asarray(qs, dtype=np.float64)))

    def collide_prepared(self, robot: RobotLike, prepared: np.ndarray, i: int) -> bool:
        """:meth:`collide` for configuration ``i`` of :meth:`prepare`'s output: pose the
        shapes, one manager call."""
        body = self._body(robot)
        body.pose(prepared[i])
        return self._collide_posed(body)

    def distance(self, robot: RobotLike, q: Sequence[float]) -> float:
        """Minimum distance (metres) between the robot at ``q`` and the scene.

        Returns 0.0 when they touch or overlap (FCL's penetration depths are not reliable
        across geometry types, so none is reported), ``inf`` for an empty scene.
        """
        if not self._fcl_objects:
            return math.inf
        body = self._body(robot)
        if body.empty:
            return math.inf
        body.pose(robot.shape_transforms(np.asarray(q, dtype=np.float64)))
        return self._distance_posed(body)

    def validity_checker(self, robot: RobotLike, clearance: float = 0.0) -> Validity:
        """A ``q -> bool`` state validity test: joint bounds, self-collision, and the scene
        at least ``clearance`` metres away (a distance query per state when > 0).

        The robot half is one compiled call (:func:`planning.kernels.fused_pose_state`:
        bounds, kinematics, self-collision, the shapes' poses), then the poses go to FCL and
        one manager call answers; a (dof,) float64 array goes in without conversion."""
        body = self._body(robot)
        if body.program is None:
            return self._validity_unfused(robot, clearance)
        fb, ib = body.program
        pose, place = fused_pose_state, body.place
        collide, distance = self._collide_posed, self._distance_posed
        c = float(clearance)
        ndarray, f64, shape = np.ndarray, np.dtype(np.float64), (int(robot.dof),)

        def valid(q: Sequence[float]) -> bool:
            if q.__class__ is not ndarray or q.dtype is not f64 or q.shape != shape:
                q = state_array(robot, q)
            if not pose(q, fb, ib):
                return False
            place()
            if c > 0:
                return distance(body) >= c
            return not collide(body)

        return valid

    def _validity_unfused(self, robot: RobotLike, clearance: float = 0.0) -> Validity:
        """:meth:`validity_checker` through the robot's methods (any robot type; the
        reference the fused path is tested against)."""
        body = self._body(robot)
        self_check = has_self_collision(robot)
        shape_transforms = robot.shape_transforms
        collide = self._collide_posed
        c = float(clearance)

        def valid(q: Sequence[float]) -> bool:
            x = np.asarray(q, dtype=np.float64)
            if not admissible(robot, x, self_check):
                return False
            if c > 0:
                return self.distance(robot, x) >= c
            body.pose(shape_transforms(x))
            return not collide(body)

        return valid

    def _cached_validity(self, robot: RobotLike, clearance: float) -> Validity:
        key = (id(robot), float(clearance))
        hit = self._validity.get(key)
        if hit is None or hit[0] is not robot:
            hit = (robot, self.validity_checker(robot, clearance))
            self._validity[key] = hit
        return hit[1]

    def motion_valid(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                     clearance: float = 0.0) -> tuple[bool, int]:
        """Whether the straight motion ``q1 -> q2`` is valid, checked at states no more than
        ``resolution`` metres of robot motion apart (``robot.max_displacement``), in
        bisection order so that a collision is found early. ``q1`` is assumed valid.

        The states come from one compiled call (:func:`planning.kernels.fused_motion_states`,
        the arithmetic of :func:`~planning.collision.motion.motion_parameters` and
        ``robot.interpolate``), each is checked as by
        :meth:`validity_checker`.

        Returns
        -------
        (valid, checked)
            ``checked``: the states tested.
        """
        body = self._body(robot)
        if body.program is None:
            return self._motion_valid_unfused(robot, q1, q2, resolution, clearance)
        check_resolution(resolution)
        valid = self._cached_validity(robot, clearance)
        fb, ib = body.program
        states = fused_motion_states(state_array(robot, q1), state_array(robot, q2), float(resolution), fb, ib)
        for n, x in enumerate(states, start=1):
            if not valid(x):
                return False, n
        return True, len(states)

    def _motion_valid_unfused(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                              clearance: float = 0.0) -> tuple[bool, int]:
        """:meth:`motion_valid` through the robot's methods (any robot type; the reference
        the fused path is tested against)."""
        valid = self._validity_unfused(robot, clearance)
        states = robot.interpolate(q1, q2, motion_parameters(robot, q1, q2, resolution))
        for n, i in enumerate(bisection_order(len(states)), start=1):
            if not valid(states[i]):
                return False, n
        return True, len(states)


def model_scene(model: WorldModel | Sequence[Primitive], margin: float | None = None, plane_thickness: float = PLANE_DEPTH,
                quadric_sections: int | None = None, *, margin_metres: float | None = None,
                residual: bool = True, cache: bool = False) -> CollisionScene:
    """The world model as FCL geometry, one object per convex piece, in one manager.

    Parameters
    ----------
    model : WorldModel or sequence of Primitive
    margin : float, optional
        None: every primitive's own certified margin; a number ``k``: ``k x rms`` of every
        fitted primitive (:func:`worldmodel.pieces.model_pieces`; FCL grows the shapes, see
        :func:`fcl_geometry`).
    plane_thickness : float, metres
        Thickness of the prism a bounded plane becomes, behind its normal.
    quadric_sections : int, optional
        Grid resolution of general quadric patch meshes.
    margin_metres : float, optional
        One inflation in metres for every primitive instead.
    residual : bool
        Include the residual obstacles (``source == "residual"``).
    cache : bool
        Read the pieces from, and add them to, the on-disk cache
        (:func:`worldmodel.pieces.cached_model_pieces`).
    """
    import fcl

    t0 = time.perf_counter()
    build = cached_model_pieces if cache else model_pieces
    pieces = build(model, margin, plane_thickness, quadric_sections, margin_metres=margin_metres, residual=residual)
    objects, tris, mem = [], 0, 0
    for piece in pieces:
        geom, tf, nt, nb = fcl_geometry(piece)
        objects.append(fcl.CollisionObject(geom, tf))
        tris += nt
        mem += nb
    prims = getattr(model, "primitives", model)
    scene = CollisionScene("model", objects, primitives=len(prims), triangles=tris, memory_bytes=mem,
                           build_seconds=0.0, stats={"pieces": len(pieces), "margin": margin_label(margin, margin_metres)})
    scene.build_seconds = time.perf_counter() - t0
    return scene



def mesh_arrays(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh as contiguous float64 vertices (V, 3) and int64 faces (F, 3), checked.

    Raises
    ------
    ValueError
        Vertices not (V, 3), or faces not (F, 3) indices into them.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"mesh vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (len(f) and (f.min() < 0 or f.max() >= len(v))):
        raise ValueError(f"mesh faces must be (F, 3) indices into the {len(v)} vertices")
    return v, f


def raw_mesh_scene(vertices: np.ndarray, faces: np.ndarray) -> CollisionScene:
    """The raw triangulated scan as one FCL ``BVHModel`` (OBBRSS).

    Parameters
    ----------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int
    """
    import fcl

    v, f = mesh_arrays(vertices, faces)
    t0 = time.perf_counter()
    objects = [fcl.CollisionObject(fcl_bvh(v, f), fcl.Transform())] if len(f) else []
    scene = CollisionScene("raw_mesh", objects, primitives=0, triangles=len(f),
                           memory_bytes=mesh_bytes(len(v), len(f)), build_seconds=0.0,
                           stats={"vertices": len(v)})
    scene.build_seconds = time.perf_counter() - t0
    return scene

