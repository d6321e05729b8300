"""A serial (tree) arm from a URDF, with compiled, batched forward kinematics and the
self-collision filter of MoveIt's setup assistant."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..kernels import (
    ROBOT_ARM,
    S_ARM_A,
    S_ARM_AXIS,
    S_ARM_C,
    S_ARM_JTYPE,
    S_ARM_ORIGIN,
    S_ARM_PARENT,
    S_D_ANCESTORS,
    S_D_CAP,
    S_D_CENTRES,
    S_D_DV,
    S_D_JOINTS,
    S_D_LINKS,
    S_D_LOCAL,
    S_D_RADII,
    S_D_REACH,
    S_D_SEG,
    S_D_TWIST,
    ProgramBuilder,
    arm_displacement_kernel,
    arm_fk_kernel,
    arm_segment_displacement_kernel,
)
from .base import Robot, capsule_pair_distances
from .covers import COVER_EXCESS, MESH_VOXELS
from .shapes import readonly
from .urdf import parse_urdf

# Self-collision filter (as MoveIt's setup assistant computes an SRDF): random samples and the
# fraction of samples in collision above which a link pair counts as "always colliding".
SELF_COLLISION_SAMPLES = 10000
ALWAYS_FRACTION = 0.95
SELF_COLLISION_SEED = 0
# Proof that a link pair never collides within the joint limits (branch and bound over the
# joints between the two links): configurations evaluated per pair before giving up, and the
# most joints between the two links it tries.
PROOF_BUDGET = 100000
PROOF_MAX_JOINTS = 4


class ArmRobot(Robot):
    """A robot arm (a tree of links) from a URDF, with compiled, batched forward kinematics.

    Every revolute, continuous or prismatic joint that is neither a mimic joint nor held
    is a configuration coordinate, in depth-first order from the root (children in document
    order). Continuous joints get bounds [-pi, pi] (OMPL's real-vector space has no wrap).
    Only ``<collision>`` elements are read; visuals are ignored.

    Self-collision is checked between links that are not adjacent (a joint connects them,
    links without geometry being merged into their parent, as MoveIt does), not rigidly
    connected (no active joint between them: their distance never changes), not in
    collision at the ready configuration ("default"), and not in collision in at least
    ``ALWAYS_FRACTION`` of ``samples`` random configurations ("always") -- the filters of
    MoveIt's setup assistant, computed on the capsule cover. Pairs that never collided in
    the samples are dropped only when :meth:`link_pair_never_collides` proves it ("proven":
    a branch and bound over the joints between the two links; on the Panda 14 of the 41
    candidate pairs, 56 capsule pairs becoming 41); the others are still checked ("never":
    MoveIt would drop them on the samples' word, which is no proof).
    ``self_collision_report`` counts the link pairs per reason.

    Parameters
    ----------
    urdf : path
    base : (4, 4) float64, optional
        Root link in the scene frame.
    hold : dict, optional
        Joint name -> value for joints held fixed (their mimic followers follow).
    name : str, optional
    ready : (dof,) float64, optional
        The ready configuration; defaults to zeros clipped into the limits.
    excess, voxels : cover resolution (see :func:`shape_covers`).
    samples, seed : the self-collision filter's sampling.
    """

    def __init__(self, urdf: str | os.PathLike, base: np.ndarray | None = None,
                 hold: dict[str, float] | None = None, name: str | None = None,
                 ready: Sequence[float] | None = None, excess: float = COVER_EXCESS,
                 voxels: int = MESH_VOXELS, samples: int = SELF_COLLISION_SAMPLES,
                 seed: int = SELF_COLLISION_SEED) -> None:
        path = Path(urdf)
        self.urdf_path = path
        self.name = name or f"urdf:{path}"
        self.space = "realvector"
        self.base = readonly(np.eye(4) if base is None else base)
        chain = parse_urdf(path, dict(hold or {}))
        self.link_names, self.joint_names, self.dof = chain.link_names, chain.joint_names, chain.dof
        self.lower, self.upper, self.shapes = chain.lower, chain.upper, chain.shapes
        self._parent, self._origin, self._jtype, self._axis = chain.parent, chain.origin, chain.jtype, chain.axis
        self._A, self._c, self._travel, self._moving = chain.A, chain.c, chain.travel, chain.moving
        self._build_covers(excess, voxels)
        self._reach = self._joint_reach()
        self._joint_links = readonly(np.flatnonzero(self._jtype != 0))
        anc = np.zeros((len(self.link_names), len(self.link_names)), dtype=bool)  # anc[k, i]: i at or above k
        for k in range(len(self.link_names)):
            i = k
            while i >= 0:
                anc[k, i] = True
                i = self._parent[i]
        self._sphere_ancestors = readonly(anc[self.sphere_links][:, self._joint_links])
        self._ancestors = readonly(anc)
        self._lever_cap = readonly(self._sphere_lever_caps())
        self.moving_links = readonly(np.any(anc[:, self._joint_links], axis=1))
        if ready is None:
            r = np.clip(np.zeros(self.dof), self.lower, self.upper)
        else:
            r = np.array(ready, dtype=np.float64)
            if r.shape != (self.dof,):
                raise ValueError(f"{path}: the ready configuration needs {self.dof} values, got {r.size}")
        self.ready_configuration = readonly(r)
        link_pairs, self.self_collision_report = self._filter_self_collision(samples, seed)
        self._set_self_collision_links(link_pairs)

    # -- kinematics

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transforms of every link; qs (B, dof) radians/metres -> (B, L, 4, 4).

        Joint values outside the limits are not clipped (kinematics does not care).
        """
        q = self._as_batch(qs)
        out = np.empty((len(q), len(self.link_names), 4, 4))
        arm_fk_kernel(q, self._A, self._c, self._parent, self._origin, self._jtype, self._axis, self.base, out)
        return out

    def _joint_reach(self) -> np.ndarray:
        """Per link i (its joint): an upper bound on the distance from link i's origin (on the
        joint axis) to any point of the links at or below i, for every configuration (the
        chain stretched out: joint offsets plus prismatic travel plus the shapes' reach)."""
        L = len(self.link_names)
        own = np.zeros(L)
        for s in self.shapes:
            own[s.link] = max(own[s.link], s.link_reach())
        step = np.linalg.norm(self._origin[:, :3, 3], axis=1) + self._travel
        reach = own.copy()
        # Children come after parents in link order: accumulate bottom-up.
        for i in range(L - 1, 0, -1):
            p = self._parent[i]
            reach[p] = max(reach[p], step[i] + reach[i])
        return reach

    def _sphere_lever_caps(self) -> np.ndarray:
        """(K, J): per cover sphere k and moving joint j above it, an upper bound on the
        distance from joint j's origin (on its axis) to any point of ball k, for every
        configuration: the chain from link j down to the ball's link stretched out (each
        joint offset plus its prismatic travel), plus the centre's offset in its link, plus
        the radius (the triangle inequality; 0 where j does not move the ball)."""
        caps = np.zeros((len(self.sphere_radii), len(self._joint_links)))
        step = np.linalg.norm(self._origin[:, :3, 3], axis=1) + self._travel
        for k, (link, local, radius) in enumerate(zip(self.sphere_links, self.sphere_centres_local,
                                                      self.sphere_radii)):
            for j, li in enumerate(self._joint_links):
                if not self._sphere_ancestors[k, j]:
                    continue
                d, m = float(np.linalg.norm(local)) + float(radius), int(link)
                while m != li:
                    d += step[m]
                    m = int(self._parent[m])
                caps[k, j] = d
        return caps

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Upper bound on the path length of any robot point from q1 to q2 (straight line
        in joint space), metres: the smaller of two rigorous bounds, each evaluated on the
        sphere cover (every point of every ball). Both bound the points' speed per unit of
        the motion's parameter t at every t, so n equal steps of t move no point more than
        the bound / n (what the motion checks' equal steps rely on).

        *Lever bound.* A point p moves at most ``sum_j |dv_j| * l_j`` where dv_j is joint
        j's change and l_j bounds p's distance from joint j's axis along the motion (1 for
        prismatic joints). Seen from link j, p moves only through the joints below j, so
        ``l_j <= dist(p, axis_j) at q1 + (that motion's own bound)``: a backward recursion
        over p's joints, evaluated on the sphere cover (distance of the centre plus the
        radius) and capped by ``reach_j`` (the arm stretched out). Done from q1 and from
        q2 (the reversed motion), keeping the smaller bound per sphere.

        *Segment bound* (:func:`~planning.kernels.arm_segment_displacement_kernel`). The
        motion cut into up to 32 segments of at most 0.1 rad of joint motion; within each,
        a ball's points move no faster than ``(s_a + s_b + A h) / 2``, with s_a, s_b their
        exact speed bounds at the segment's ends (the centre's velocity from the joints'
        twists, plus the link's angular speed times the radius) and A a bound on their
        acceleration along the motion. The lever bound sums joint contributions by the
        triangle inequality and grows with the square of the motion: on random Panda
        motions it is about 3x the true top speed, the segment bound 1.1-1.25x.
        """
        a = np.asarray(q1, dtype=np.float64)
        b = np.asarray(q2, dtype=np.float64)
        dv = np.abs((b - a) @ self._A.T)[self._joint_links]
        links = self.link_transforms_batch(np.stack([a, b]))
        centres = self._apply(links, self.sphere_links, self.sphere_centres_local)
        coarse = arm_displacement_kernel(links, centres, self.sphere_radii, self._joint_links, self._jtype,
                                         self._axis, self._reach, self._sphere_ancestors, dv)
        # scratch per call (the fused kernels use the program's; this path may run in threads)
        fine = arm_segment_displacement_kernel(a, b, links, np.empty((1, len(self.link_names), 4, 4)),
                                               np.empty((1, self.dof)), self._A, self._c,
                                               self._parent, self._origin, self._jtype, self._axis, self.base,
                                               self.sphere_links, self.sphere_centres_local, self.sphere_radii,
                                               self._joint_links, self._sphere_ancestors, self._lever_cap,
                                               np.empty((4, len(self.sphere_radii))),
                                               np.empty((len(self.link_names), 7)))
        return min(coarse, fine)

    def joint_ancestors(self, links: np.ndarray) -> np.ndarray:
        """(K, J) int 0/1: whether moving joint j (of the joints that move) moves link
        ``links[k]`` (the joint's link is at or above it), for the certified motion checks."""
        return self._ancestors[np.asarray(links, dtype=np.int64)][:, self._joint_links].astype(np.int64)

    # -- fused-kernel program

    def kernel_program(self) -> ProgramBuilder | None:
        """The common slots (:meth:`Robot.kernel_program`) and the arm's kinematics: joint
        maps, tree, joint frames and axes, and what the displacement bound reads (sphere
        cover, joint links, reach, ancestors)."""
        p = self._common_program(ROBOT_ARM, ArmRobot)
        if p is None:
            return None
        p.floats(S_ARM_A, self._A)
        p.floats(S_ARM_C, self._c)
        p.ints(S_ARM_PARENT, self._parent)
        p.floats(S_ARM_ORIGIN, self._origin)
        p.ints(S_ARM_JTYPE, self._jtype)
        p.floats(S_ARM_AXIS, self._axis)
        p.ints(S_D_LINKS, self.sphere_links)
        p.floats(S_D_LOCAL, self.sphere_centres_local)
        p.floats(S_D_RADII, self.sphere_radii)
        p.ints(S_D_JOINTS, self._joint_links)
        p.floats(S_D_REACH, self._reach)
        p.ints(S_D_ANCESTORS, self._sphere_ancestors)
        p.floats(S_D_CAP, self._lever_cap)
        p.scratch(S_D_SEG, (4, len(self.sphere_radii)))
        p.scratch(S_D_TWIST, (len(self.link_names), 7))
        p.scratch(S_D_CENTRES, (2, len(self.sphere_radii), 3))
        p.scratch(S_D_DV, (len(self._joint_links),))
        return p

    # -- self-collision filter

    def _filter_self_collision(self, samples: int, seed: int) -> tuple[np.ndarray, dict[str, int]]:
        L = len(self.link_names)
        has_geo = np.zeros(L, dtype=bool)
        has_geo[self.capsule_links] = True
        # Parent with geometry (links without geometry merged into their parent).
        geo_parent = np.full(L, -1)
        for i in range(1, L):
            p = self._parent[i]
            while p > 0 and not has_geo[p]:
                p = self._parent[p]
            geo_parent[i] = p
        # Nearest ancestor joint that moves, per link (for rigid connections).
        body = np.arange(L)
        for i in range(1, L):
            if not self._moving[i]:
                body[i] = body[self._parent[i]]
        report = {"adjacent": 0, "rigid": 0, "default": 0, "always": 0, "proven": 0, "never": 0, "checked": 0}
        self.self_collision_fraction: dict[tuple[str, str], float] = {}
        cand = []
        for i in range(L):
            for j in range(i + 1, L):
                if not (has_geo[i] and has_geo[j]):
                    continue
                if geo_parent[j] == i or geo_parent[i] == j:
                    report["adjacent"] += 1
                elif body[i] == body[j]:
                    report["rigid"] += 1
                else:
                    cand.append((i, j))
        cand_arr = np.array(cand, dtype=np.int64).reshape(-1, 2)
        if len(cand_arr) == 0:
            return cand_arr, report
        dist = pair_link_distances(self, cand_arr, self.ready_configuration[None])[0]
        default = dist < 0
        rng = np.random.default_rng(seed)
        qs = rng.uniform(self.lower, self.upper, size=(samples, self.dof))
        frac = np.zeros(len(cand_arr))
        for chunk in np.array_split(qs, max(1, samples // 1000)):
            if len(chunk):
                frac += np.sum(pair_link_distances(self, cand_arr, chunk) < 0, axis=0)
        frac /= max(samples, 1)
        always = ~default & (frac >= ALWAYS_FRACTION) if samples else np.zeros(len(cand_arr), dtype=bool)
        keep = ~default & ~always
        # pairs that never collided in the samples: try to prove it (no sample is a proof)
        proven = np.zeros(len(cand_arr), dtype=bool)
        if samples:
            for k in np.flatnonzero(keep & (frac == 0)):
                proven[k] = self.link_pair_never_collides(int(cand_arr[k, 0]), int(cand_arr[k, 1]))
        keep &= ~proven
        report["default"] = int(default.sum())
        report["always"] = int(always.sum())
        report["proven"] = int(proven.sum())
        report["never"] = int(np.sum(keep & (frac == 0)))
        report["checked"] = int(keep.sum())
        self.self_collision_fraction = {(self.link_names[i], self.link_names[j]): float(f)
                                        for (i, j), f in zip(cand_arr, frac)}
        return cand_arr[keep], report


    def link_pair_never_collides(self, i: int, j: int, budget: int = PROOF_BUDGET) -> bool:
        """True if links i and j's capsules provably never touch within the joint limits.

        Branch and bound over the configuration coordinates that move link j relative to
        link i (the joints on the path from i down to j; i must be an ancestor of j, and at
        most ``PROOF_MAX_JOINTS`` of them): a box of those coordinates is free when the
        capsules' signed distance at its centre exceeds the most the distance can change in
        it, ``sum_k half_width_k * lever_k``, where ``lever_k`` bounds how fast any point of
        j's capsule axes moves (in link i's frame) per unit of coordinate k: for every joint
        it drives, |A| times the chain from that joint down to the capsule's end stretched
        out (1 for a prismatic joint). (The segments' distance changes at most as fast as
        their ends move.) Boxes that are neither free nor in collision at their centre are
        halved along their widest bound. False when a centre collides, when the budget of
        evaluated boxes runs out, or when the pair does not fit the scheme: a proof or
        nothing, never a sampled guess.
        """
        if not self._ancestors[j, i] or i == j:
            return False
        on_path = [jj for jj, li in enumerate(self._joint_links) if self._ancestors[j, li] and not self._ancestors[i, li]]
        if not on_path:
            return False
        links = self._joint_links[on_path]
        coords = np.flatnonzero(np.any(self._A[links] != 0, axis=0))
        if len(coords) == 0 or len(coords) > PROOF_MAX_JOINTS:
            return False
        ci, cj = np.flatnonzero(self.capsule_links == i), np.flatnonzero(self.capsule_links == j)
        if len(ci) == 0 or len(cj) == 0:
            return False
        pairs = np.array([(a, b) for a in ci for b in cj], dtype=np.int64)
        # lever per coordinate: sum over its joints of |A| x (stretched chain to j's capsule ends)
        step = np.linalg.norm(self._origin[:, :3, 3], axis=1) + self._travel
        ends = max(float(np.max(np.linalg.norm(np.vstack([self.capsule_a_local[cj], self.capsule_b_local[cj]]),
                                               axis=1))), 0.0)
        lever = np.zeros(len(coords))
        for li in links:
            d, m = ends, int(j)
            while m != li:
                d += step[m]
                m = int(self._parent[m])
            arm = 1.0 if self._jtype[li] == 2 else d
            lever += np.abs(self._A[li, coords]) * arm
        base_q = np.asarray(self.ready_configuration, dtype=np.float64)
        lo = np.asarray(self.lower, dtype=np.float64)[coords][None]
        hi = np.asarray(self.upper, dtype=np.float64)[coords][None]
        used = 0
        while len(lo):
            used += len(lo)
            if used > budget:
                return False
            mid = 0.5 * (lo + hi)
            qs = np.repeat(base_q[None], len(mid), axis=0)
            qs[:, coords] = mid
            d = np.min(capsule_pair_distances(self, pairs, qs), axis=1)
            if np.any(d <= 0):
                return False
            half = 0.5 * (hi - lo) * lever
            open_ = d <= np.sum(half, axis=1) * (1 + 1e-9)
            lo, hi, half = lo[open_], hi[open_], half[open_]
            if not len(lo):
                return True
            # halve each open box along its widest term
            axis = np.argmax(half, axis=1)
            rows = np.arange(len(lo))
            cut = 0.5 * (lo[rows, axis] + hi[rows, axis])
            lo2, hi2 = lo.copy(), hi.copy()
            hi[rows, axis] = cut
            lo2[rows, axis] = cut
            lo, hi = np.vstack([lo, lo2]), np.vstack([hi, hi2])
        return True



def pair_link_distances(robot: Robot, link_pairs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Smallest signed capsule distance per link pair; (B, P) metres."""
    links = robot.capsule_links
    pairs, owner = [], []
    for k, (i, j) in enumerate(link_pairs):
        ii, jj = np.meshgrid(np.flatnonzero(links == i), np.flatnonzero(links == j), indexing="ij")
        pairs.append(np.column_stack([ii.ravel(), jj.ravel()]))
        owner.append(np.full(ii.size, k))
    pairs_arr, owner_arr = np.concatenate(pairs), np.concatenate(owner)
    d = capsule_pair_distances(robot, pairs_arr, qs)
    out = np.full((len(qs), len(link_pairs)), np.inf)
    np.minimum.at(out.T, owner_arr, d.T)
    return out
