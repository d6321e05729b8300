"""The common machinery of every robot: shapes, covers, batched kinematics of the covers,
self-collision, configurations.

Configuration spaces:

* ``"realvector"`` (sphere, arm): ``q`` is ``(dof,)`` numbers; the metric is the Euclidean
  one of OMPL's ``RealVectorStateSpace``; interpolation is linear.
* ``"se3"`` (rigid body): ``q = (x, y, z, qw, qx, qy, qz)``; bounds cover the position only;
  the metric is OMPL's ``SE3StateSpace`` one, ``|dp| + acos(|<q1, q2>|)`` (R3 and SO3 with
  weight 1); rotations interpolate by slerp along the shorter arc, as OMPL does.
"""

from __future__ import annotations

import abc
import copy
import math
from collections.abc import Sequence

import numpy as np

from worldmodel.errors import InputError

from ..kernels import (
    M_ROBOT,
    M_SELF,
    S_BASE,
    S_LINKS1,
    S_LINKS2,
    S_LOWER,
    S_Q1,
    S_Q2,
    S_QX,
    S_SC_A,
    S_SC_B,
    S_SC_LINKS,
    S_SC_OUTA,
    S_SC_OUTB,
    S_SC_PAIRS,
    S_SC_R,
    S_UPPER,
    ProgramBuilder,
    capsule_overlap_kernel,
    capsule_pairs_kernel,
    frames_kernel,
    points_kernel,
)
from .covers import COVER_EXCESS, MESH_VOXELS, prune_contained, shape_covers
from .shapes import Shape, point_segment_distances, readonly, shape_distance

# ---- robots ---------------------------------------------------------------------------------

class Robot(abc.ABC):
    """Common machinery of every robot: shapes, covers, batched kinematics of the covers.

    Subclasses set ``name, dof, space, lower, upper, link_names, shapes, base``, call
    :meth:`_build_covers` and implement ``link_transforms_batch`` and ``max_displacement``
    (and ``interpolate`` / ``distance`` where the space is not Euclidean), and
    ``kernel_program`` when the fused kernels know their kinematics. Every robot is a
    :class:`~planning.collision.protocol.RobotLike`.

    Attributes
    ----------
    name : str
        The spec the robot was made from (e.g. "sphere:0.05", "panda").
    dof : int
        Configuration dimension (7 for SE(3): x, y, z, qw, qx, qy, qz).
    space : str
        "realvector" or "se3".
    lower, upper : (dof,) float64, or (3,) for "se3" (position bounds)
    link_names : list of str
    shapes : list of Shape
    base : (4, 4) float64
        Root (workspace origin) in the scene frame.
    sphere_centres_local, sphere_radii, sphere_links, sphere_shapes
        The sphere cover: centres (K, 3) in their link frames, radii (K,), link (K,) and
        source shape (K,) indices.
    capsule_a_local, capsule_b_local, capsule_radii, capsule_links, capsule_shapes
        The capsule cover, likewise.
    self_collision_pairs : (P, 2) int64
        Shape index pairs checked for self-collision (i < j).
    self_collision_capsule_pairs, self_collision_sphere_pairs : (P', 2) int64
        The same pairs expressed over the capsule and sphere covers.
    self_collision_link_pairs : (P'', 2) int64
        Link index pairs checked.
    moving_links : (L,) bool
        Links whose pose depends on the configuration (an arm's base and what is rigidly
        fixed to it do not move; every link of a sphere or rigid body does).
    cover_excess : dict
        ``{"spheres": m, "capsules": m}``: how far each cover reaches beyond the shapes.
    characteristic_length : float
        The thinnest part of the robot: the smallest shape radius (half the smallest box
        edge or mesh extent), metres.
    """

    name: str
    dof: int
    space: str
    lower: np.ndarray
    upper: np.ndarray
    link_names: list[str]
    shapes: list[Shape]
    base: np.ndarray

    # -- covers

    def _build_covers(self, excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS) -> None:
        sc, sr, sl, ss = [], [], [], []
        ca, cb, cr, cl, cs = [], [], [], [], []
        for i, shape in enumerate(self.shapes):
            (c, r), (a, b, rc) = shape_covers(shape, excess, voxels)
            sc.append(c), sr.append(r), sl.append(np.full(len(r), shape.link)), ss.append(np.full(len(r), i))
            r = rc
            ca.append(a), cb.append(b), cr.append(r), cl.append(np.full(len(r), shape.link)), cs.append(np.full(len(r), i))
        sc, sr, sl, ss = (np.concatenate(x) for x in (sc, sr, sl, ss))
        ca, cb, cr, cl, cs = (np.concatenate(x) for x in (ca, cb, cr, cl, cs))
        keep, sr = prune_contained(sc, sc, sr, sl)
        self.sphere_centres_local, self.sphere_radii = readonly(sc[keep]), readonly(sr[keep])
        self.sphere_links, self.sphere_shapes = readonly(sl[keep].astype(np.int64)), readonly(ss[keep].astype(np.int64))
        keep, cr = prune_contained(ca, cb, cr, cl)
        self.capsule_a_local, self.capsule_b_local = readonly(ca[keep]), readonly(cb[keep])
        self.capsule_radii = readonly(cr[keep])
        self.capsule_links, self.capsule_shapes = readonly(cl[keep].astype(np.int64)), readonly(cs[keep].astype(np.int64))
        # A flat mesh has no thickness: fall back to its cover's finest element.
        thin = min(sh.thickness for sh in self.shapes)
        self.characteristic_length = thin if thin > 0 else float(np.min(self.capsule_radii))
        self._shape_link_index = readonly(np.array([sh.link for sh in self.shapes], dtype=np.int64))
        self._shape_locals = readonly(np.stack([sh.local for sh in self.shapes]))
        self._set_self_collision_links(np.zeros((0, 2), dtype=np.int64))
        self.cover_excess = self._cover_excess()

    def _cover_excess(self, directions: int = 400) -> dict[str, float]:
        """How far each cover reaches beyond the robot's shapes, metres (the tolerance band
        within which a cover-based check may report contact that the shapes do not make).

        Analytic shapes: the largest distance from sampled boundary points of each cover
        element to its link's shapes (an estimate, accurate to the sampling). With a mesh
        shape on the link: the bound of the voxel construction instead (every voxel holds
        a point of the solid, so no point of a voxel sphere of radius R is farther than 2R
        from it, nor of a run capsule farther than 2R plus half a voxel).
        """
        # Fibonacci directions on the unit sphere: deterministic and even.
        k = np.arange(directions) + 0.5
        phi = np.arccos(1 - 2 * k / directions)
        theta = math.pi * (1 + 5**0.5) * k
        dirs = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
        excess = {}
        for name, a_loc, b_loc, radii, links in (
                ("spheres", self.sphere_centres_local, self.sphere_centres_local, self.sphere_radii, self.sphere_links),
                ("capsules", self.capsule_a_local, self.capsule_b_local, self.capsule_radii, self.capsule_links)):
            worst = 0.0
            for link in np.unique(links):
                idx = np.flatnonzero(links == link)
                shapes = [sh for sh in self.shapes if sh.link == link]
                if any(sh.kind == "mesh" for sh in shapes):
                    r = float(radii[idx].max())
                    worst = max(worst, 2 * r + (r / math.sqrt(3) if name == "capsules" else 0.0))
                    continue
                a, b, r = a_loc[idx], b_loc[idx], radii[idx]
                # Boundary of each capsule [a, b] (a sphere if a == b): spheres of its radius
                # along the segment, keeping the points on the capsule's surface.
                t = np.linspace(0.0, 1.0, 1 if name == "spheres" else 7)
                centres = a[:, None] + (b - a)[:, None] * t[None, :, None]  # (K, T, 3)
                pts = centres[:, :, None] + r[:, None, None, None] * dirs[None, None]  # (K, T, D, 3)
                pts = pts.reshape(len(idx), -1, 3)
                on_surface = point_segment_distances(pts, a[:, None], b[:, None]) >= r[:, None] * (1 - 1e-9)
                d = np.full(pts.shape[:2], np.inf)
                for sh in shapes:
                    d = np.minimum(d, shape_distance(sh, pts.reshape(-1, 3)).reshape(d.shape))
                worst = max(worst, float(np.max(np.where(on_surface, d, 0.0))))
            excess[name] = worst
        return excess

    def _set_self_collision_links(self, link_pairs: np.ndarray) -> None:
        link_pairs = np.asarray(link_pairs, dtype=np.int64).reshape(-1, 2)
        self.self_collision_link_pairs = readonly(link_pairs)
        allowed = np.zeros((len(self.link_names),) * 2, dtype=bool)
        allowed[link_pairs[:, 0], link_pairs[:, 1]] = True
        allowed |= allowed.T

        def pairs(links: np.ndarray) -> np.ndarray:
            i, j = np.triu_indices(len(links), k=1)
            ok = allowed[links[i], links[j]]
            return readonly(np.column_stack([i[ok], j[ok]]).astype(np.int64))

        self.self_collision_pairs = pairs(np.array([s.link for s in self.shapes], dtype=np.int64))
        self.self_collision_capsule_pairs = pairs(self.capsule_links)
        self.self_collision_sphere_pairs = pairs(self.sphere_links)

    # -- kinematics

    def _as_batch(self, qs: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(qs, dtype=np.float64)
        if not q.flags.writeable:
            q = q.copy()  # one compiled signature: the kernels take writable inputs
        if q.ndim != 2 or q.shape[1] != self.dof:
            raise ValueError(f"robot {self.name}: configurations must have shape (B, {self.dof}), got {q.shape}")
        return q

    @abc.abstractmethod
    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every link; qs (B, dof) -> (B, L, 4, 4) float64."""

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every link at ``q`` (dof,); (L, 4, 4) float64, scene frame."""
        return self.link_transforms_batch(np.asarray(q, dtype=np.float64)[None])[0]

    def shape_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every shape (link @ local); qs (B, dof) -> (B, S, 4, 4)."""
        links = self.link_transforms_batch(qs)
        out = np.empty((len(links), len(self.shapes), 4, 4))
        frames_kernel(links, self._shape_link_index, self._shape_locals, out)
        return out

    def shape_transforms(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every shape at ``q``; (S, 4, 4) float64, scene frame."""
        return self.shape_transforms_batch(np.asarray(q, dtype=np.float64)[None])[0]

    @staticmethod
    def _apply(links: np.ndarray, index: np.ndarray, local: np.ndarray) -> np.ndarray:
        out = np.empty((len(links), len(index), 3))
        points_kernel(links, index, local, out)
        return out

    def spheres_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sphere cover at many configurations: centres (B, K, 3) scene frame, radii (K,)."""
        links = self.link_transforms_batch(qs)
        return self._apply(links, self.sphere_links, self.sphere_centres_local), self.sphere_radii

    def spheres(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Conservative sphere cover at ``q``: centres (K, 3) scene frame, radii (K,), metres.

        Every sphere shape appears as itself; cylinders, capsules, boxes and meshes as
        overlapping spheres that together contain them; spheres inside another sphere of
        the same link are dropped.
        """
        c, r = self.spheres_batch(np.asarray(q, dtype=np.float64)[None])
        return c[0], r

    def capsules_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule cover at many configurations: a, b (B, K, 3) scene frame, radii (K,)."""
        links = self.link_transforms_batch(qs)
        return (self._apply(links, self.capsule_links, self.capsule_a_local),
                self._apply(links, self.capsule_links, self.capsule_b_local), self.capsule_radii)

    def capsules(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Conservative capsule cover at ``q``: a, b (K, 3) scene frame, radii (K,), metres.

        A sphere is a capsule with ``a == b``; a cylinder becomes the capsule on its axis
        segment with its radius; capsules inside another capsule of the same link (the
        Panda's end spheres inside its link capsules) are dropped.
        """
        a, b, r = self.capsules_batch(np.asarray(q, dtype=np.float64)[None])
        return a[0], b[0], r

    # -- self-collision

    def self_distances_batch(self, qs: np.ndarray) -> np.ndarray:
        """Signed distances of the checked capsule pairs; qs (B, dof) -> (B, P') metres
        (negative: penetration depth)."""
        return capsule_pair_distances(self, self.self_collision_capsule_pairs, self._as_batch(qs))

    def in_self_collision_batch(self, qs: np.ndarray) -> np.ndarray:
        """Self-collision of many configurations (capsule cover); (B,) bool."""
        qs = self._as_batch(qs)
        out = np.zeros(len(qs), dtype=np.bool_)
        if len(self.self_collision_capsule_pairs):
            a, b, r = self.capsules_batch(qs)
            capsule_overlap_kernel(a, b, r, self.self_collision_capsule_pairs, out)
        return out

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether any checked pair of the capsule cover overlaps at ``q``."""
        return bool(self.in_self_collision_batch(np.asarray(q, dtype=np.float64)[None])[0])

    # -- configurations

    def with_bounds(self, lower: Sequence[float], upper: Sequence[float]) -> Robot:
        """A copy with other bounds (shape of ``self.lower``; for "se3" position bounds)."""
        lo = np.array(lower, dtype=np.float64).ravel()
        hi = np.array(upper, dtype=np.float64).ravel()
        n = len(self.lower)
        if lo.shape != (n,) or hi.shape != (n,):
            raise InputError(f"robot {self.name}: bounds must have {n} values each, got {lo.size} and {hi.size}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise InputError(f"robot {self.name}: bounds must be finite with lower < upper, got {lo.tolist()} and {hi.tolist()}")
        other = copy.copy(self)
        other.lower, other.upper = readonly(lo), readonly(hi)
        return other

    def check_configuration(self, q: Sequence[float], what: str = "configuration") -> np.ndarray:
        """Validate one configuration: ``dof`` finite numbers (a non-zero quaternion for
        "se3", returned normalised). Raises InputError naming ``what``."""
        a = np.array(q, dtype=np.float64).ravel()
        if a.shape != (self.dof,):
            raise InputError(f"{what}: robot {self.name} needs {self.dof} values, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{what}: values must be finite, got {a.tolist()}")
        if self.space == "se3":
            n = np.linalg.norm(a[3:])
            if n < 1e-9:
                raise InputError(f"{what}: the quaternion qw,qx,qy,qz must be non-zero")
            a[3:] /= n
        return a

    def within_bounds(self, q: np.ndarray) -> bool:
        """Whether ``q`` (dof,) lies within the bounds (position only for "se3")."""
        p = np.asarray(q, dtype=np.float64)[: len(self.lower)]
        return bool(np.all(p >= self.lower) and np.all(p <= self.upper))

    def random_configurations(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` configurations uniform in the bounds (uniform rotations for "se3"); (n, dof).

        Raises ValueError when the bounds are infinite (give them with :meth:`with_bounds`).
        """
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise ValueError(f"robot {self.name}: sampling needs finite bounds (use with_bounds)")
        p = rng.uniform(self.lower, self.upper, size=(n, len(self.lower)))
        if self.space != "se3":
            return p
        quat = rng.normal(size=(n, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        return np.hstack([p, quat])

    def interpolate(self, q1: Sequence[float], q2: Sequence[float], t: float | np.ndarray) -> np.ndarray:
        """The states a fraction ``t`` in [0, 1] along the straight motion from q1 to q2
        (linear here; slerp for "se3"): (dof,) for a number ``t``, (T, dof) for ``t`` (T,).

        The one definition of the planner's interpolation: the dense re-check
        (:mod:`planning.validate`) and the checkers' motion tests use it, and the fused
        kernels (:func:`planning.kernels.fused_check`) do the same arithmetic.
        """
        a, b = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
        return a + np.asarray(t, dtype=np.float64)[..., None] * (b - a)

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Euclidean distance in configuration space (OMPL's RealVectorStateSpace metric)."""
        return float(np.linalg.norm(np.asarray(q2, dtype=np.float64) - np.asarray(q1, dtype=np.float64)))

    @abc.abstractmethod
    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Upper bound on the path length of any point of the robot along the interpolation
        from q1 to q2, metres."""

    # -- fused-kernel program

    #: The methods a fused-kernel program computes in compiled form: a subclass that
    #: overrides any of them gets no program (its checks go through its methods).
    COMPILED_METHODS = ("link_transforms_batch", "shape_transforms_batch", "spheres_batch", "capsules_batch",
                        "in_self_collision_batch", "max_displacement", "interpolate")

    def kernel_program(self) -> ProgramBuilder | None:
        """The robot's part of a fused-kernel program (see :mod:`planning.kernels`): bounds,
        base, kinematics, the self-collision capsules and pairs, what the displacement bound
        reads, and scratch space. Checkers add their own slots and build it.

        None (this base class, or a subclass that overrides a method in
        :data:`COMPILED_METHODS`): the checkers then call the robot's methods instead.
        """
        return None

    def _common_program(self, kind: int, owner: type) -> ProgramBuilder | None:
        """The slots every robot type fills, for robot type ``kind`` (``planning.kernels.ROBOT_*``)
        of class ``owner``; None when ``type(self)`` overrides one of ``owner``'s
        :data:`COMPILED_METHODS`."""
        cls = type(self)
        if any(getattr(cls, m) is not getattr(owner, m) for m in self.COMPILED_METHODS):
            return None
        p = ProgramBuilder()
        links, dof = len(self.link_names), int(self.dof)
        pairs = self.self_collision_capsule_pairs
        p.meta[M_ROBOT] = kind
        # in_self_collision tests the capsule pairs; the checkers skip it without shape pairs
        p.meta[M_SELF] = int(len(self.self_collision_pairs) > 0 and len(pairs) > 0)
        p.floats(S_LOWER, self.lower)
        p.floats(S_UPPER, self.upper)
        p.floats(S_BASE, self.base)
        p.scratch(S_LINKS1, (1, links, 4, 4))
        p.scratch(S_LINKS2, (2, links, 4, 4))
        p.scratch(S_Q1, (1, dof))
        p.scratch(S_Q2, (2, dof))
        p.scratch(S_QX, (dof,))
        p.ints(S_SC_LINKS, self.capsule_links)
        p.floats(S_SC_A, self.capsule_a_local)
        p.floats(S_SC_B, self.capsule_b_local)
        p.floats(S_SC_R, self.capsule_radii)
        p.ints(S_SC_PAIRS, np.asarray(pairs).reshape(-1, 2))
        p.scratch(S_SC_OUTA, (1, len(self.capsule_radii), 3))
        p.scratch(S_SC_OUTB, (1, len(self.capsule_radii), 3))
        return p

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}, dof={self.dof}, space={self.space!r}, "
                f"shapes={len(self.shapes)}, spheres={len(self.sphere_radii)}, capsules={len(self.capsule_radii)})")



def capsule_pair_distances(robot: Robot, pairs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Signed distances of capsule-cover pairs; qs (B, dof) -> (B, P) metres."""
    out = np.empty((len(qs), len(pairs)))
    if len(pairs):
        a, b, r = robot.capsules_batch(qs)
        capsule_pairs_kernel(a, b, r, readonly(np.array(pairs, dtype=np.int64)), out)
    return out
