"""The two interfaces the planning layer revolves around, written down.

:class:`Checker` is what the planner (:func:`planning.planner.plan`), the benchmark and the
dense re-check (:func:`planning.validate.check_path`) ask of a collision representation;
:class:`~planning.collision.scene.CollisionScene` (FCL: model, raw mesh, octree) and
:class:`~planning.collision.fast.FastChecker` (compiled, closed form) implement it.
:class:`RobotLike` is what the checkers, the planner and the re-check read of a robot
(:mod:`planning.robots` implements it), so that nothing here imports the robots.

Units: metres and radians. A configuration ``q`` is a (dof,) float64 array (SE(3):
``x, y, z, qw, qx, qy, qz``); a batch ``qs`` is (B, dof). Transforms are (4, 4) float64
homogeneous matrices in the scene frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from ..kernels import ProgramBuilder

#: A state validity test ``q -> bool`` (True: valid).
Validity = Callable[[Sequence[float]], bool]


class ShapeLike(Protocol):
    """One collision shape of a robot link (:class:`planning.robots.Shape`).

    Attributes
    ----------
    kind : str
        "sphere", "cylinder", "box", "capsule" or "mesh".
    link : int
        Index into the robot's ``link_names``.
    local : (4, 4) float64
        Shape frame in the link frame; cylinders and capsules along its z axis, centred.
    radius, length : float
        Sphere/cylinder/capsule radius; cylinder full length, capsule distance between the
        cap centres. Metres.
    size : (3,) float64 or None
        Box full edges, metres.
    vertices, faces : (V, 3) float64, (F, 3) int64, or None
        A mesh in the shape frame.
    """

    kind: str
    link: int
    local: np.ndarray
    radius: float
    length: float
    size: np.ndarray | None
    vertices: np.ndarray | None
    faces: np.ndarray | None


class RobotLike(Protocol):
    """What the collision layer, the planner and the re-check read of a robot.

    Attributes
    ----------
    name : str
        The spec it was made from (messages).
    dof : int
        Configuration dimension.
    space : str
        "realvector" or "se3" (OMPL's state space).
    lower, upper : (n,) float64
        Bounds (n = dof; position bounds, n = 3, for "se3"); may be infinite until set.
    link_names : list of str
    shapes : sequence of ShapeLike
        The exact collision shapes (what FCL checks).
    base : (4, 4) float64
        The robot's root in the scene frame.
    sphere_centres_local, sphere_radii, sphere_links
        The conservative sphere cover: centres (K, 3) in their link frames, radii (K,), links (K,).
    capsule_a_local, capsule_b_local, capsule_radii, capsule_links
        The conservative capsule cover, likewise ((K', 3), (K', 3), (K',), (K',)).
    self_collision_pairs : (P, 2) int64
        Shape pairs checked for self-collision (none: the robot checks none).
    characteristic_length : float
        The robot's thinnest feature (its smallest radius), metres: sets the planner's
        default motion resolution.
    """

    name: str
    dof: int
    space: str
    lower: np.ndarray
    upper: np.ndarray
    link_names: list[str]
    shapes: Sequence[ShapeLike]
    base: np.ndarray
    sphere_centres_local: np.ndarray
    sphere_radii: np.ndarray
    sphere_links: np.ndarray
    capsule_a_local: np.ndarray
    capsule_b_local: np.ndarray
    capsule_radii: np.ndarray
    capsule_links: np.ndarray
    self_collision_pairs: np.ndarray
    characteristic_length: float

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every link: qs (B, dof) -> (B, L, 4, 4)."""
        ...

    def shape_transforms(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every shape at ``q`` (dof,): (S, 4, 4)."""
        ...

    def shape_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every shape: qs (B, dof) -> (B, S, 4, 4)."""
        ...

    def spheres(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sphere cover at ``q``: centres (K, 3) scene frame, radii (K,), metres."""
        ...

    def spheres_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sphere cover at qs (B, dof): centres (B, K, 3), radii (K,)."""
        ...

    def capsules(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The capsule cover at ``q``: ends a, b (K', 3) scene frame, radii (K',), metres."""
        ...

    def capsules_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The capsule cover at qs (B, dof): a, b (B, K', 3), radii (K',)."""
        ...

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether any checked pair of the robot's own links overlaps at ``q``."""
        ...

    def random_configurations(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` configurations uniform in the (finite) bounds: (n, dof)."""
        ...

    def check_configuration(self, q: Sequence[float], what: str = "configuration") -> np.ndarray:
        """``q`` validated as a user's configuration (InputError naming ``what``): (dof,)."""
        ...

    def interpolate(self, q1: Sequence[float], q2: Sequence[float], t: float | np.ndarray) -> np.ndarray:
        """States a fraction ``t`` along the straight motion q1 -> q2 in the robot's space:
        (dof,) for a number, (T, dof) for ``t`` (T,)."""
        ...

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """The configuration-space metric (OMPL's for ``space``)."""
        ...

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Upper bound on the path length of any point of the robot from q1 to q2, metres."""
        ...

    def kernel_program(self) -> ProgramBuilder | None:
        """The robot's part of a fused-kernel program (:mod:`planning.kernels`), or None:
        the checkers then call the methods above instead."""
        ...


class Checker(Protocol):
    """A collision representation the planner plans on and the benchmark times.

    Every method takes the robot first; a checker caches per-robot state (FCL bodies,
    ignored links, kernel programs) keyed by the robot's identity. Joint bounds and
    self-collision are part of :meth:`validity_checker` and :meth:`motion_valid` only;
    the other queries test the environment alone.

    Attributes
    ----------
    name : str
        The representation's name in benchmark results ("model", "model-fast", "raw_mesh",
        "octree", ...).
    """

    name: str

    def prepare(self, robot: RobotLike, qs: np.ndarray) -> Any:
        """The robot's pose data at configurations ``qs`` (B, dof), in the checker's own
        form, for :meth:`collide_prepared` (so that a benchmark times the query without the
        robot's kinematics)."""
        ...

    def collide_prepared(self, robot: RobotLike, prepared: Any, i: int) -> bool:
        """Whether configuration ``i`` of :meth:`prepare`'s output touches the environment."""
        ...

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """Environment contact of many configurations: qs (B, dof) -> (B,) bool."""
        ...

    def distance(self, robot: RobotLike, q: Sequence[float]) -> float:
        """Minimum distance between the robot at ``q`` and the environment, metres: 0.0 in
        contact, ``inf`` for an empty environment."""
        ...

    def validity_checker(self, robot: RobotLike, clearance: float = 0.0) -> Validity:
        """A state validity test ``q -> bool``: within bounds, free of self-collision, and
        at least ``clearance`` metres from the environment (touching is invalid)."""
        ...

    def motion_valid(self, robot: RobotLike, q1: Sequence[float], q2: Sequence[float], resolution: float,
                     clearance: float = 0.0) -> tuple[bool, int]:
        """Whether the straight motion q1 -> q2 is valid, checked at states no more than
        ``resolution`` metres of robot motion apart (:func:`~planning.collision.motion.motion_parameters`)
        in bisection order; ``q1`` is assumed valid. Returns ``(valid, states checked)``."""
        ...

    def size_stats(self) -> dict[str, Any]:
        """The representation's size: ``name``, ``primitives``, ``triangles``, ``objects``,
        ``memory_bytes`` (bytes, estimated), ``build_seconds`` (seconds), and its own
        further numbers."""
        ...


class BatchCollider(Protocol):
    """The least a dense path re-check needs (:func:`planning.validate.check_path` with
    ``distances=False``): every :class:`Checker` is one, and so are the benchmark's screened
    raw mesh and ground-truth scenes."""

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """Environment contact of many configurations: qs (B, dof) -> (B,) bool."""
        ...


@runtime_checkable
class LocalizingChecker(Protocol):
    """An indexed environment too large to query whole
    (:class:`~planning.collision.rawscan.RawScanChecker`): it builds, for given states, a
    scene of just the geometry near them, which :func:`planning.validate.check_path` then
    queries (checked with ``isinstance``)."""

    def collide_batch(self, robot: RobotLike, qs: np.ndarray) -> np.ndarray:
        """Environment contact of many configurations: qs (B, dof) -> (B,) bool."""
        ...

    def localized(self, robot: RobotLike, qs: np.ndarray, reach: float = 0.0) -> Checker:
        """A checker of the geometry within ``reach`` metres of the robot at ``qs`` (B, dof):
        it answers ``collide_batch`` for those states as the whole environment does, and
        ``distance`` wherever the distance is at most ``reach``."""
        ...
