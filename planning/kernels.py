"""The compiled (numba) kernels of the planning layer, in one module.

Numba's on-disk cache (``cache=True``) checks only the source file a function is defined in:
a cached kernel that calls a kernel of another file keeps a stale copy of it after that
file changes. The fused validity kernels below call the robot kinematics and the
closed-form distances, so every compiled function they reach lives here, and
:mod:`planning.robots` and :mod:`planning.collision` import them (the names in
``__all__``; nothing outside this file reaches for a name with a leading underscore).

Three groups:

- robot kinematics (batched forward kinematics, cover points, capsule distances,
  self-collision, the arm's displacement bound), used by :mod:`planning.robots`;
- closed-form signed distances from points, spheres and capsules to the pieces of a
  primitive model, used by :mod:`planning.collision.fast` (see its module doc);
- *fused* kernels: a whole state-validity or motion-validity check in one compiled call,
  reading everything from a *program*, two flat buffers built once per (robot, checker)
  pair by :class:`ProgramBuilder` (see below). One call with four arguments costs well
  under a microsecond to dispatch; the same check as a chain of numpy and numba calls
  costs tens of microseconds.

Every fused kernel performs the same floating-point operations, in the same order, as the
unfused chain it replaces (it calls the same kernels), so the answers agree exactly;
``fastmath`` is off throughout.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit

__all__ = [
    # robot kinematics (planning.robots)
    "arm_fk_kernel", "se3_fk_kernel", "points_kernel", "frames_kernel", "segment_distance",
    "capsule_pairs_kernel", "capsule_overlap_kernel", "arm_displacement_kernel", "arm_segment_displacement_kernel",
    "DISPLACEMENT_SEGMENT", "DISPLACEMENT_SEGMENTS_MAX",
    # closed-form distances to model pieces (planning.collision.fast)
    "K_SPHERE", "K_BOX", "K_CYLINDER", "K_ELLIPSOID", "K_CONE", "K_PRISM", "K_POLYTOPE", "K_HALFSPACE",
    "K_TRIANGLE", "K_TORUS", "TORUS_HULL_OFFSET", "BIG", "spheres_min", "segment_sdf_min", "capsules_min",
    "pack_geometry", "geometry_views", "spheres_query", "capsules_query", "spheres_collide", "capsules_collide",
    "spheres_query_batch", "capsules_query_batch", "points_sdf",
    # fused-kernel programs: slots, meta entries, the builder
    "N_SLOTS", "S_META", "S_LOWER", "S_UPPER", "S_BASE", "S_BODY_RADIUS", "S_ARM_A", "S_ARM_C", "S_ARM_PARENT",
    "S_ARM_ORIGIN", "S_ARM_JTYPE", "S_ARM_AXIS", "S_LINKS1", "S_LINKS2", "S_Q1", "S_Q2", "S_QX", "S_SC_LINKS",
    "S_SC_A", "S_SC_B", "S_SC_R", "S_SC_PAIRS", "S_SC_OUTA", "S_SC_OUTB", "S_D_LINKS", "S_D_LOCAL", "S_D_RADII",
    "S_D_JOINTS", "S_D_REACH", "S_D_ANCESTORS", "S_D_CENTRES", "S_D_DV", "S_D_CAP", "S_D_SEG", "S_D_TWIST",
    "S_CV_LINKS", "S_CV_A", "S_CV_B",
    "S_CV_R", "S_CV_OUTA", "S_CV_OUTB", "S_G_KINDS", "S_G_STARTS", "S_G_MARGINS", "S_G_DATA", "S_G_LO",
    "S_G_HI", "S_G_GLO", "S_G_GHI", "S_G_GSTART", "S_G_GEND", "S_P_LINKS", "S_P_LOCAL", "S_P_OUT",
    "M_ROBOT", "M_SELF", "M_COVER", "M_GEOMETRY", "META_SIZE", "ROBOT_SPHERE", "ROBOT_SE3", "ROBOT_ARM",
    "COVER_SPHERES", "COVER_CAPSULES", "ProgramBuilder", "program_view",
    # fused checks
    "bisection_order_kernel", "fused_check", "fused_motion_states", "poses_from_transforms", "fused_pose_state",
    # certified motion checks and compiled shortcutting
    "S_X_LINKS", "S_X_LOCAL", "S_X_RADII", "S_X_ANC", "S_X_OUT", "S_X_BOUND", "S_X_DIST", "S_X_PAIR", "M_X_OBSTACLE",
    "S_LK_LINKS", "S_LK_LOCAL", "S_LK_R", "S_LK_START", "S_LK_ORDER", "S_LK_OUT", "M_LINKED", "spheres_min_linked",
    "spheres_min_each", "certified_check",
    "shortcut_path",
    # motion checks by per-element conservative advancement
    "S_V_BALL", "S_V_LINKS", "S_V_LOCAL", "S_V_RADII", "S_V_ANC", "S_V_PROF", "S_V_OUT", "S_V_LEVER",
    "S_V_PARAMS", "M_ADVANCE", "ADVANCE_REACH", "advance_check", "advance_count", "advance_evaluate", "pair_levers",
    "arm_segment_displacement_profile",
    # compiled RRT-Connect (planning.rrtc)
    "rrt_connect_kernel", "rrt_connect_seed",
    # the raw scan's triangle grid (planning.collision.rawscan)
    "triangle_boxes", "triangle_grid_build", "triangle_grid_query", "triangle_grid_touch",
]

# ---- robot kinematics -------------------------------------------------------------------------
# The FCL checker poses the robot once per state, so single-configuration kinematics sits in
# the planner's inner loop: numpy's per-call overhead on 4x4 matrices (~250 us for the
# Panda's 13 links) would dwarf the collision query. These loops are the same arithmetic,
# compiled; batches run through them too.

@numba.njit(cache=True)
def arm_fk_kernel(q, A, c, parent, origin, jtype, axis, base, out):  # pragma: no cover - compiled
    nb, nq = q.shape
    nl = parent.shape[0]
    p = np.empty((3, 4))
    rot = np.empty((3, 3))
    for b in range(nb):
        for r in range(4):
            for k in range(4):
                out[b, 0, r, k] = base[r, k]
        for i in range(1, nl):
            par = parent[i]
            for r in range(3):
                for k in range(4):
                    s = 0.0
                    for m in range(4):
                        s += out[b, par, r, m] * origin[i, m, k]
                    p[r, k] = s
            kind = jtype[i]
            if kind == 0:
                for r in range(3):
                    for k in range(4):
                        out[b, i, r, k] = p[r, k]
            else:
                v = c[i]
                for k in range(nq):
                    v += A[i, k] * q[b, k]
                x, y, z = axis[i, 0], axis[i, 1], axis[i, 2]
                if kind == 1:
                    sn, cs = np.sin(v), np.cos(v)
                    t = 1.0 - cs
                    rot[0, 0] = cs + t * x * x
                    rot[0, 1] = t * x * y - sn * z
                    rot[0, 2] = t * x * z + sn * y
                    rot[1, 0] = t * x * y + sn * z
                    rot[1, 1] = cs + t * y * y
                    rot[1, 2] = t * y * z - sn * x
                    rot[2, 0] = t * x * z - sn * y
                    rot[2, 1] = t * y * z + sn * x
                    rot[2, 2] = cs + t * z * z
                    for r in range(3):
                        for k in range(3):
                            out[b, i, r, k] = p[r, 0] * rot[0, k] + p[r, 1] * rot[1, k] + p[r, 2] * rot[2, k]
                        out[b, i, r, 3] = p[r, 3]
                else:
                    for r in range(3):
                        for k in range(3):
                            out[b, i, r, k] = p[r, k]
                        out[b, i, r, 3] = p[r, 3] + (p[r, 0] * x + p[r, 1] * y + p[r, 2] * z) * v
            out[b, i, 3, 0] = 0.0
            out[b, i, 3, 1] = 0.0
            out[b, i, 3, 2] = 0.0
            out[b, i, 3, 3] = 1.0


@numba.njit(cache=True)
def se3_fk_kernel(q, base, out):  # pragma: no cover - compiled
    m = np.empty((3, 4))
    for b in range(q.shape[0]):
        w, x, y, z = q[b, 3], q[b, 4], q[b, 5], q[b, 6]
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if n > 1e-12:
            w, x, y, z = w / n, x / n, y / n, z / n
        else:
            w, x, y, z = 1.0, 0.0, 0.0, 0.0
        m[0, 0] = 1 - 2 * (y * y + z * z)
        m[0, 1] = 2 * (x * y - w * z)
        m[0, 2] = 2 * (x * z + w * y)
        m[1, 0] = 2 * (x * y + w * z)
        m[1, 1] = 1 - 2 * (x * x + z * z)
        m[1, 2] = 2 * (y * z - w * x)
        m[2, 0] = 2 * (x * z - w * y)
        m[2, 1] = 2 * (y * z + w * x)
        m[2, 2] = 1 - 2 * (x * x + y * y)
        m[0, 3], m[1, 3], m[2, 3] = q[b, 0], q[b, 1], q[b, 2]
        for r in range(3):
            for k in range(4):
                s = base[r, 3] if k == 3 else 0.0
                for j in range(3):
                    s += base[r, j] * m[j, k]
                out[b, 0, r, k] = s
        out[b, 0, 3, 0] = 0.0
        out[b, 0, 3, 1] = 0.0
        out[b, 0, 3, 2] = 0.0
        out[b, 0, 3, 3] = 1.0


@numba.njit(cache=True)
def points_kernel(links, index, local, out):  # pragma: no cover - compiled
    for b in range(links.shape[0]):
        for k in range(index.shape[0]):
            li = index[k]
            for r in range(3):
                out[b, k, r] = (links[b, li, r, 0] * local[k, 0] + links[b, li, r, 1] * local[k, 1]
                                + links[b, li, r, 2] * local[k, 2] + links[b, li, r, 3])


@numba.njit(cache=True)
def frames_kernel(links, index, local, out):  # pragma: no cover - compiled
    for b in range(links.shape[0]):
        for k in range(index.shape[0]):
            li = index[k]
            for r in range(4):
                for j in range(4):
                    out[b, k, r, j] = (links[b, li, r, 0] * local[k, 0, j] + links[b, li, r, 1] * local[k, 1, j]
                                       + links[b, li, r, 2] * local[k, 2, j] + links[b, li, r, 3] * local[k, 3, j])


@numba.njit(cache=True, inline="always")
def _segment_distance_xyz(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):  # pragma: no cover - compiled
    # Scalars only: temporaries of 3-vectors would be heap allocations in the inner loop.
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-24 and e <= 1e-24:
        s, t = 0.0, 0.0
    elif a <= 1e-24:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-24:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            # Parallel segments: any s is as good; take 0 and let the clamps fix t.
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-12 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    dx = p1x + d1x * s - p2x - d2x * t
    dy = p1y + d1y * s - p2y - d2y * t
    dz = p1z + d1z * s - p2z - d2z * t
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def segment_distance(a1: np.ndarray, b1: np.ndarray, a2: np.ndarray, b2: np.ndarray) -> float:  # pragma: no cover - compiled
    """Distance between segments ``[a1, b1]`` and ``[a2, b2]`` ((3,) float64 each, metres).

    Closed form with clamped closest points (Ericson, *Real-Time Collision Detection*,
    5.1.9); degenerate segments (points) included. Compiled with numba: callable from
    Python and from other compiled code.
    """
    return _segment_distance_xyz(a1[0], a1[1], a1[2], b1[0], b1[1], b1[2],
                                 a2[0], a2[1], a2[2], b2[0], b2[1], b2[2])


@numba.njit(cache=True, inline="always")
def _capsule_distance(a, b, n, i, j):  # pragma: no cover - compiled
    return _segment_distance_xyz(a[n, i, 0], a[n, i, 1], a[n, i, 2], b[n, i, 0], b[n, i, 1], b[n, i, 2],
                                 a[n, j, 0], a[n, j, 1], a[n, j, 2], b[n, j, 0], b[n, j, 1], b[n, j, 2])


@numba.njit(cache=True)
def capsule_pairs_kernel(a, b, r, pairs, out):  # pragma: no cover - compiled
    for n in range(a.shape[0]):
        for p in range(pairs.shape[0]):
            i, j = pairs[p, 0], pairs[p, 1]
            out[n, p] = _capsule_distance(a, b, n, i, j) - r[i] - r[j]


@numba.njit(cache=True)
def capsule_overlap_kernel(a, b, r, pairs, out):  # pragma: no cover - compiled
    for n in range(a.shape[0]):
        hit = False
        for p in range(pairs.shape[0]):
            i, j = pairs[p, 0], pairs[p, 1]
            if _capsule_distance(a, b, n, i, j) < r[i] + r[j]:
                hit = True
                break
        out[n] = hit


@numba.njit(cache=True)
def arm_displacement_kernel(links, centres, radii, joint_links, jtype, axis, reach, ancestors, dv):  # pragma: no cover - compiled
    # See ArmRobot.max_displacement: per sphere and reference end, a backward recursion
    # over its joints; the smaller end per sphere, the largest sphere.
    worst = 0.0
    for k in range(centres.shape[1]):
        best = np.inf
        for n in range(2):
            below = 0.0
            for j in range(joint_links.shape[0] - 1, -1, -1):
                if not ancestors[k, j]:
                    continue
                li = joint_links[j]
                if jtype[li] == 2:
                    lever = 1.0
                else:
                    ux = links[n, li, 0, 0] * axis[li, 0] + links[n, li, 0, 1] * axis[li, 1] + links[n, li, 0, 2] * axis[li, 2]
                    uy = links[n, li, 1, 0] * axis[li, 0] + links[n, li, 1, 1] * axis[li, 1] + links[n, li, 1, 2] * axis[li, 2]
                    uz = links[n, li, 2, 0] * axis[li, 0] + links[n, li, 2, 1] * axis[li, 1] + links[n, li, 2, 2] * axis[li, 2]
                    rx = centres[n, k, 0] - links[n, li, 0, 3]
                    ry = centres[n, k, 1] - links[n, li, 1, 3]
                    rz = centres[n, k, 2] - links[n, li, 2, 3]
                    t = rx * ux + ry * uy + rz * uz
                    d = np.sqrt(max(rx * rx + ry * ry + rz * rz - t * t, 0.0)) + radii[k]
                    lever = min(reach[li], d + below)
                below += dv[j] * lever
            best = min(best, below)
        worst = max(worst, best)
    return worst


# The arm's segment displacement bound (ArmRobot.max_displacement): the motion cut into
# segments of at most this much joint motion (sum over joints of |dv|, radians or metres),
# and at most this many segments (each costs a forward kinematics and the cover's speeds,
# about a tenth of a state check; 32 keeps the bound within ~15 % of the true top speed on
# random Panda motions).
DISPLACEMENT_SEGMENT = 0.1
DISPLACEMENT_SEGMENTS_MAX = 32


@numba.njit(cache=True)
def _arm_point_speeds(links, n, centres_local, s_links, radii, parent, jtype, axis, dvl, twist,
                      out):  # pragma: no cover - compiled
    # Per sphere k of the cover at configuration links[n]: an upper bound on the speed (per unit
    # of t) of every point of the ball, |v_c| + |Omega| r, with v_c the centre's exact velocity
    # and Omega its link's angular velocity. The links' twists first, root to tips
    # (twist[i] = angular velocity, then the velocity of link i's origin, which lies on its
    # joint's axis): Omega_i = Omega_p + dv_i u_i (revolute), v_i = v_p + Omega_p x (o_i - o_p)
    # (+ dv_i u_i, prismatic); then v_c = v_L + Omega_L x (c - o_L).
    for r in range(6):
        twist[0, r] = 0.0
    for i in range(1, parent.shape[0]):
        p = parent[i]
        dx = links[n, i, 0, 3] - links[n, p, 0, 3]
        dy = links[n, i, 1, 3] - links[n, p, 1, 3]
        dz = links[n, i, 2, 3] - links[n, p, 2, 3]
        wx, wy, wz = twist[p, 0], twist[p, 1], twist[p, 2]
        vx = twist[p, 3] + wy * dz - wz * dy
        vy = twist[p, 4] + wz * dx - wx * dz
        vz = twist[p, 5] + wx * dy - wy * dx
        kind = jtype[i]
        if kind != 0:
            d = dvl[i]
            ux = (links[n, i, 0, 0] * axis[i, 0] + links[n, i, 0, 1] * axis[i, 1] + links[n, i, 0, 2] * axis[i, 2]) * d
            uy = (links[n, i, 1, 0] * axis[i, 0] + links[n, i, 1, 1] * axis[i, 1] + links[n, i, 1, 2] * axis[i, 2]) * d
            uz = (links[n, i, 2, 0] * axis[i, 0] + links[n, i, 2, 1] * axis[i, 1] + links[n, i, 2, 2] * axis[i, 2]) * d
            if kind == 1:
                wx += ux
                wy += uy
                wz += uz
            else:
                vx += ux
                vy += uy
                vz += uz
        twist[i, 0] = wx
        twist[i, 1] = wy
        twist[i, 2] = wz
        twist[i, 3] = vx
        twist[i, 4] = vy
        twist[i, 5] = vz
    for k in range(centres_local.shape[0]):
        li = s_links[k]
        x0, x1, x2 = centres_local[k, 0], centres_local[k, 1], centres_local[k, 2]
        # the centre's offset from the link origin, in the world frame
        rx = links[n, li, 0, 0] * x0 + links[n, li, 0, 1] * x1 + links[n, li, 0, 2] * x2
        ry = links[n, li, 1, 0] * x0 + links[n, li, 1, 1] * x1 + links[n, li, 1, 2] * x2
        rz = links[n, li, 2, 0] * x0 + links[n, li, 2, 1] * x1 + links[n, li, 2, 2] * x2
        wx, wy, wz = twist[li, 0], twist[li, 1], twist[li, 2]
        vx = twist[li, 3] + wy * rz - wz * ry
        vy = twist[li, 4] + wz * rx - wx * rz
        vz = twist[li, 5] + wx * ry - wy * rx
        out[k] = math.sqrt(vx * vx + vy * vy + vz * vz) + math.sqrt(wx * wx + wy * wy + wz * wz) * radii[k]


@numba.njit(cache=True, error_model="numpy")
def arm_segment_displacement_kernel(q1, q2, ends, links, qbuf, A, c, parent, origin, jtype, axis, base, s_links,
                                    centres_local, radii, joint_links, ancestors, lever_cap, scratch,
                                    twist):  # pragma: no cover - compiled
    """ArmRobot.max_displacement's segment bound: an upper bound on the speed, per unit of the
    motion's parameter t, of every point of the sphere cover's balls along q1 -> q2 (straight
    in joint space) -- so also on their path lengths, and equal steps of t move no point more
    than the bound divided by the number of steps (what the motion checks need).

    The motion is cut into M equal segments (M from the joint motion, DISPLACEMENT_SEGMENT).
    Along it the joint values move at constant rates dv (per unit of t), and a point p fixed
    in a link has velocity p' = sum_j w_j x (p - o_j) (w_j = dv_j u_j; dv_j u_j for a
    prismatic joint) whose rate of change is bounded by a constant:
    |p''| <= A_p = sum_j |dv_j| (2 W_j rho_j + V_j) over p's revolute joints j (W_j the sum of
    |dv_i| over the revolute joints i above j, rho_j >= |p - o_j|, V_j = sum over the joints
    i at or below j of |dv_i| rho_i, rho = 1 for prismatic i), plus |dv_j| W_j per prismatic
    joint. (d/dt [w_j x (p - o_j)] = w_j' x (p - o_j) + w_j x (p' - o_j'), with
    |w_j'| <= |dv_j| W_j because u_j turns with the links above j, and
    |p' - o_j'| <= W_j rho_j + V_j.) So on a segment [a, b] (h = b - a) whose ends see speeds
    s_a and s_b, the speed at s is at most min(s_a + A_p (s - a), s_b + A_p (b - s)) <=
    (s_a + s_b + A_p h) / 2. ``lever_cap`` (K, J) bounds rho_j for every point of ball k over
    all configurations (the chain from joint j to the ball stretched out, plus its radius);
    the speeds at the segment ends are exact (:func:`_arm_point_speeds`: the centre's
    velocity plus the link's angular speed times the radius). Returns the largest of these
    per ball and segment.

    ``ends`` (2, L, 4, 4) holds the link transforms at q1 and q2 (already computed), ``links``
    (1, L, 4, 4) and ``qbuf`` (1, dof) are scratch for the inner states, ``scratch`` (4, K)
    and ``twist`` (L, 7) too.
    """
    nj = joint_links.shape[0]
    nk = radii.shape[0]
    # joint rates per link (column 6 of twist; 0 for fixed links)
    dvl = twist[:, 6]
    for i in range(A.shape[0]):
        s = 0.0
        if jtype[i] != 0:
            for k in range(A.shape[1]):
                s += (q2[k] - q1[k]) * A[i, k]
        dvl[i] = s
    total = 0.0
    for j in range(nj):
        total += abs(dvl[joint_links[j]])
    m = min(DISPLACEMENT_SEGMENTS_MAX, max(1, int(math.ceil(total / DISPLACEMENT_SEGMENT))))
    h = 1.0 / m
    acc = scratch[0]
    prev = scratch[1]
    cur = scratch[2]
    for k in range(nk):
        w = 0.0
        a = 0.0
        for j in range(nj):
            if not ancestors[k, j]:
                continue
            dj = abs(dvl[joint_links[j]])
            if jtype[joint_links[j]] == 2:
                a += dj * w
                continue
            below = 0.0
            for i in range(j, nj):
                if ancestors[k, i]:
                    below += abs(dvl[joint_links[i]]) * (1.0 if jtype[joint_links[i]] == 2 else lever_cap[k, i])
            a += dj * (2.0 * w * lever_cap[k, j] + below)
            w += dj
        acc[k] = a
    _arm_point_speeds(ends, 0, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, prev)
    worst = 0.0
    for step in range(1, m + 1):
        if step == m:
            _arm_point_speeds(ends, 1, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, cur)
        else:
            t = step * h
            for k in range(q1.shape[0]):
                qbuf[0, k] = q1[k] + t * (q2[k] - q1[k])
            arm_fk_kernel(qbuf, A, c, parent, origin, jtype, axis, base, links)
            _arm_point_speeds(links, 0, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, cur)
        for k in range(nk):
            # within the segment the speed is at most prev + acc (s - a) and cur + acc (b - s)
            worst = max(worst, 0.5 * (prev[k] + cur[k] + acc[k] * h))
            prev[k] = cur[k]
    return worst


K_SPHERE, K_BOX, K_CYLINDER, K_ELLIPSOID, K_CONE, K_PRISM, K_POLYTOPE, K_HALFSPACE, K_TRIANGLE, K_TORUS = range(10)
# data of a K_TORUS piece: frame (12), major and minor radius, start and end angle, then the
# K_POLYTOPE data of its hull (capsule queries use the hull: the sector is not convex)
TORUS_HULL_OFFSET = 16
BIG = 1e300
_GOLDEN_ITERATIONS = 40
_NEWTON_ITERATIONS = 60


# ---- closed-form distances to model pieces --------------------------------------------------

@njit(cache=True, fastmath=False)
def _local(data, off, x):
    """Coordinates of x in the frame (origin data[off:off+3], rotation data[off+3:off+12])."""
    dx = x[0] - data[off]
    dy = x[1] - data[off + 1]
    dz = x[2] - data[off + 2]
    r = off + 3
    # rotation stored row-major; local = R^T (x - o)
    lx = data[r + 0] * dx + data[r + 3] * dy + data[r + 6] * dz
    ly = data[r + 1] * dx + data[r + 4] * dy + data[r + 7] * dz
    lz = data[r + 2] * dx + data[r + 5] * dy + data[r + 8] * dz
    return lx, ly, lz


@njit(cache=True, fastmath=False)
def _poly2_sdf(data, off, k, px, py):
    """Signed distance to a convex CCW polygon of k vertices at data[off:off+2k].

    Inside (no edge sees the point on its outer side): the largest signed edge distance.
    Outside: the nearest edge's distance. The sign of an edge's cross product decides
    inside or outside without its length, so an outside point costs one pass of squared
    edge distances and one square root (the prism of a bounded plane, the pieces a robot
    meets most often: README, "Arm planning speed"); the values are those of the per-edge
    formulas (the square root is monotone, so the root of the smallest square is the
    smallest root)."""
    outside = False
    for i in range(k):
        j = i + 1 if i + 1 < k else 0
        ax = data[off + 2 * i]
        ay = data[off + 2 * i + 1]
        ex = data[off + 2 * j] - ax
        ey = data[off + 2 * j + 1] - ay
        if ex * ex + ey * ey == 0.0:
            continue
        if (px - ax) * ey - (py - ay) * ex > 0.0:
            outside = True
            break
    if not outside:
        worst = -BIG
        for i in range(k):
            j = i + 1 if i + 1 < k else 0
            ax = data[off + 2 * i]
            ay = data[off + 2 * i + 1]
            ex = data[off + 2 * j] - ax
            ey = data[off + 2 * j + 1] - ay
            ln = math.sqrt(ex * ex + ey * ey)
            if ln == 0.0:
                continue
            s = ((px - ax) * ey - (py - ay) * ex) / ln
            if s > worst:
                worst = s
        return worst
    best = BIG
    for i in range(k):
        j = i + 1 if i + 1 < k else 0
        ax = data[off + 2 * i]
        ay = data[off + 2 * i + 1]
        ex = data[off + 2 * j] - ax
        ey = data[off + 2 * j + 1] - ay
        ll = ex * ex + ey * ey
        t = 0.0
        if ll > 0.0:
            t = ((px - ax) * ex + (py - ay) * ey) / ll
            t = min(1.0, max(0.0, t))
        dx = px - (ax + t * ex)
        dy = py - (ay + t * ey)
        d = dx * dx + dy * dy
        if d < best:
            best = d
    return math.sqrt(best)


@njit(cache=True, fastmath=False)
def _triangle_distance(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Distance from a point to a triangle (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        else:
            den = va + vb + vc
            if den == 0.0:  # degenerate triangle: nearest of its vertices
                qx, qy, qz = ax, ay, az
            else:
                v = vb / den
                w = vc / den
                qx = ax + abx * v + acx * w
                qy = ay + aby * v + acy * w
                qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, fastmath=False)
def _ellipsoid_sdf(y0, y1, y2, e0, e1, e2):
    y0 = abs(y0)
    y1 = abs(y1)
    y2 = abs(y2)
    k2 = (y0 / e0) ** 2 + (y1 / e1) ** 2 + (y2 / e2) ** 2
    if k2 <= 1.0:
        return -(1.0 - math.sqrt(k2)) * min(e0, min(e1, e2))
    # closest point x_i = e_i^2 y_i / (t + e_i^2), g(t) = sum (e_i y_i / (t + e_i^2))^2 - 1;
    # g is convex and decreasing for t > -min e^2, so Newton from t = 0 (g > 0) climbs
    # monotonically to the root without overshooting
    a0, a1, a2 = e0 * e0, e1 * e1, e2 * e2
    t = 0.0
    for _ in range(_NEWTON_ITERATIONS):
        r0 = e0 * y0 / (t + a0)
        r1 = e1 * y1 / (t + a1)
        r2 = e2 * y2 / (t + a2)
        g = r0 * r0 + r1 * r1 + r2 * r2 - 1.0
        dg = -2.0 * (r0 * r0 / (t + a0) + r1 * r1 / (t + a1) + r2 * r2 / (t + a2))
        if dg == 0.0:
            break
        step = g / dg
        t_new = t - step
        if not (t_new > t):
            break
        converged = t_new - t <= 1e-15 * (1.0 + t_new)
        t = t_new
        if converged:
            break
    x0 = a0 * y0 / (t + a0) - y0
    x1 = a1 * y1 / (t + a1) - y1
    x2 = a2 * y2 / (t + a2) - y2
    return math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


@njit(cache=True, fastmath=False)
def _torus_sector_sdf(data, off, x):
    """Signed distance to the points within r of the arc of tube centres (radius R, angles
    start..end about the frame's z from its x): inside the angular range the nearest arc
    point is in the section plane, d = sqrt((rho - R)^2 + h^2) - r; outside it, the arc's
    distance increases with the angle away from the point's, so the nearest arc point is an
    end of the arc (the nearer of the two)."""
    lx, ly, lz = _local(data, off, x)
    big = data[off + 12]
    small = data[off + 13]
    a0 = data[off + 14]
    a1 = data[off + 15]
    theta = math.atan2(ly, lx)
    u = (theta - a0) % (2.0 * math.pi)
    if u <= a1 - a0:
        rho = math.sqrt(lx * lx + ly * ly)
        return math.sqrt((rho - big) ** 2 + lz * lz) - small
    best = BIG
    for a in (a0, a1):
        dx = lx - big * math.cos(a)
        dy = ly - big * math.sin(a)
        d = math.sqrt(dx * dx + dy * dy + lz * lz)
        if d < best:
            best = d
    return best - small


@njit(cache=True, fastmath=False)
def _sdf(kind, data, off, x):
    """Signed distance from point x (3,) to the piece stored at data[off:]."""
    if kind == K_SPHERE:
        dx = x[0] - data[off]
        dy = x[1] - data[off + 1]
        dz = x[2] - data[off + 2]
        return math.sqrt(dx * dx + dy * dy + dz * dz) - data[off + 3]
    if kind == K_BOX:
        lx, ly, lz = _local(data, off, x)
        qx = abs(lx) - data[off + 12]
        qy = abs(ly) - data[off + 13]
        qz = abs(lz) - data[off + 14]
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)
    if kind == K_CYLINDER:
        lx, ly, lz = _local(data, off, x)
        qr = math.sqrt(lx * lx + ly * ly) - data[off + 12]
        qh = abs(lz) - data[off + 13]
        orr = max(qr, 0.0)
        oh = max(qh, 0.0)
        return math.sqrt(orr * orr + oh * oh) + min(max(qr, qh), 0.0)
    if kind == K_ELLIPSOID:
        lx, ly, lz = _local(data, off, x)
        return _ellipsoid_sdf(lx, ly, lz, data[off + 12], data[off + 13], data[off + 14])
    if kind == K_CONE:
        lx, ly, lz = _local(data, off, x)
        rho = math.sqrt(lx * lx + ly * ly)
        # mirrored trapezoid (4 vertices) stored after the frame
        return _poly2_sdf(data, off + 12, 4, rho, lz)
    if kind == K_PRISM:
        lx, ly, lz = _local(data, off, x)
        thickness = data[off + 12]
        k = int(data[off + 13])
        a = _poly2_sdf(data, off + 14, k, lx, ly)
        b = max(lz, -thickness - lz)
        oa = max(a, 0.0)
        ob = max(b, 0.0)
        return math.sqrt(oa * oa + ob * ob) + min(max(a, b), 0.0)
    if kind == K_POLYTOPE:
        nf = int(data[off])
        nv = int(data[off + 1])
        planes = off + 2
        verts = planes + 4 * nf
        faces = verts + 3 * nv
        worst = -BIG
        for f in range(nf):
            p = planes + 4 * f
            s = data[p] * x[0] + data[p + 1] * x[1] + data[p + 2] * x[2] - data[p + 3]
            if s > worst:
                worst = s
        if worst <= 0.0:
            return worst
        best = BIG
        for f in range(nf):
            p = planes + 4 * f
            s = data[p] * x[0] + data[p + 1] * x[1] + data[p + 2] * x[2] - data[p + 3]
            # a face the point is behind cannot hold the nearest point, but one it lies on
            # within rounding can: skip only those clearly behind (1 nm)
            if s < -1e-9 or s >= best:
                continue
            i = verts + 3 * int(data[faces + 3 * f])
            j = verts + 3 * int(data[faces + 3 * f + 1])
            m = verts + 3 * int(data[faces + 3 * f + 2])
            d = _triangle_distance(x[0], x[1], x[2], data[i], data[i + 1], data[i + 2],
                                   data[j], data[j + 1], data[j + 2], data[m], data[m + 1], data[m + 2])
            if d < best:
                best = d
        return best
    if kind == K_HALFSPACE:
        return data[off] * x[0] + data[off + 1] * x[1] + data[off + 2] * x[2] - data[off + 3]
    if kind == K_TORUS:
        return _torus_sector_sdf(data, off, x)
    # K_TRIANGLE
    return _triangle_distance(x[0], x[1], x[2], data[off], data[off + 1], data[off + 2],
                              data[off + 3], data[off + 4], data[off + 5],
                              data[off + 6], data[off + 7], data[off + 8])


@njit(cache=True, fastmath=False, inline="always")
def _aabb_far(x, lo, hi, reach):
    """Whether point x is at least ``reach`` from the box lo..hi, compared squared (no square
    root: the broad phase's test, about 200 per arm state)."""
    if reach <= 0.0:
        return True
    d = 0.0
    for a in range(3):
        if x[a] < lo[a]:
            d += (lo[a] - x[a]) ** 2
        elif x[a] > hi[a]:
            d += (x[a] - hi[a]) ** 2
    return d >= reach * reach


@njit(cache=True, fastmath=False)
def _aabb_segment(a, b, lo, hi):
    """A lower bound of the distance between segment a-b and a box: box vs the segment's box."""
    d = 0.0
    for k in range(3):
        smin = min(a[k], b[k])
        smax = max(a[k], b[k])
        if smax < lo[k]:
            d += (lo[k] - smax) ** 2
        elif smin > hi[k]:
            d += (smin - hi[k]) ** 2
    return math.sqrt(d)


@njit(cache=True, fastmath=False, inline="always")
def _group_min(c, r, p0, p1, kinds, starts, margins, data, lo, hi, best):
    """min(best, min over pieces p0..p1-1 of (signed distance from c - radius - margin)),
    skipping pieces whose box is at least ``best`` away (the inner loop of every sphere
    query below)."""
    for p in range(p0, p1):
        if _aabb_far(c, lo[p], hi[p], r + best):
            continue
        v = _sdf(kinds[p], data, starts[p], c) - margins[p] - r
        if v < best:
            best = v
    return best


@njit(cache=True, fastmath=False)
def spheres_min(centres, radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend, cap, stop_below):
    """min over spheres and pieces of (signed distance - radius - margin), or ``cap`` if
    none is below it.

    Pieces whose box is at least ``best`` away are skipped; returns as soon as the minimum
    drops below ``stop_below`` (a collision or clearance test)."""
    best = cap
    for s in range(centres.shape[0]):
        c = centres[s]
        r = radii[s]
        for g in range(gstart.shape[0]):
            if _aabb_far(c, glo[g], ghi[g], r + best):
                continue
            best = _group_min(c, r, gstart[g], gend[g], kinds, starts, margins, data, lo, hi, best)
            if best < stop_below:
                return best
    return best


@njit(cache=True, fastmath=False)
def segment_sdf_min(kind, data, off, a, b):
    """min over t in [0, 1] of the piece's signed distance at a + t (b - a) (golden section,
    exact for convex pieces; a torus sector answers for its convex hull, the solid FCL
    checks, which contains it)."""
    if kind == K_TORUS:
        kind = K_POLYTOPE
        off = off + TORUS_HULL_OFFSET
    x = np.empty(3)
    invphi = 0.6180339887498949
    lo_t = 0.0
    hi_t = 1.0
    t1 = hi_t - invphi * (hi_t - lo_t)
    t2 = lo_t + invphi * (hi_t - lo_t)
    for k in range(3):
        x[k] = a[k] + t1 * (b[k] - a[k])
    f1 = _sdf(kind, data, off, x)
    for k in range(3):
        x[k] = a[k] + t2 * (b[k] - a[k])
    f2 = _sdf(kind, data, off, x)
    for _ in range(_GOLDEN_ITERATIONS):
        if f1 <= f2:
            hi_t = t2
            t2 = t1
            f2 = f1
            t1 = hi_t - invphi * (hi_t - lo_t)
            for k in range(3):
                x[k] = a[k] + t1 * (b[k] - a[k])
            f1 = _sdf(kind, data, off, x)
        else:
            lo_t = t1
            t1 = t2
            f1 = f2
            t2 = lo_t + invphi * (hi_t - lo_t)
            for k in range(3):
                x[k] = a[k] + t2 * (b[k] - a[k])
            f2 = _sdf(kind, data, off, x)
    best = min(f1, f2)
    # the minimum may sit at an end point, which the open bracket only approaches
    fa = _sdf(kind, data, off, a)
    fb = _sdf(kind, data, off, b)
    return min(best, min(fa, fb))


@njit(cache=True, fastmath=False)
def capsules_min(a, b, radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend, cap, stop_below):
    best = cap
    for s in range(a.shape[0]):
        r = radii[s]
        for g in range(gstart.shape[0]):
            if _aabb_segment(a[s], b[s], glo[g], ghi[g]) - r >= best:
                continue
            for p in range(gstart[g], gend[g]):
                if _aabb_segment(a[s], b[s], lo[p], hi[p]) - r >= best:
                    continue
                v = segment_sdf_min(kinds[p], data, starts[p], a[s], b[s]) - margins[p] - r
                if v < best:
                    best = v
                    if best < stop_below:
                        return best
    return best


# The model geometry as two flat buffers, so that a query from Python passes two arrays
# instead of ten (unboxing the arguments, not the geometry, dominates a query against a
# few tens of pieces):
#   gi int64:   [n, g, kinds (n), starts (n), gstart (g), gend (g)]
#   gf float64: [margins (n), lo (n, 3), hi (n, 3), glo (g, 3), ghi (g, 3), data]
# n pieces in g groups (one group per model piece, see planning.collision.fast.pack_pieces).

def pack_geometry(kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend) -> tuple[np.ndarray, np.ndarray]:
    """The buffers ``(gi, gf)`` of a packed model (layout in the comment above)."""
    n, g = len(kinds), len(gstart)
    gi = np.concatenate([np.array([n, g]), kinds, starts, gstart, gend]).astype(np.int64)
    gf = np.concatenate([margins, np.ravel(lo), np.ravel(hi), np.ravel(glo), np.ravel(ghi), data]).astype(np.float64)
    return np.ascontiguousarray(gi), np.ascontiguousarray(gf)


@njit(cache=True, inline="always")
def geometry_views(gi, gf):  # pragma: no cover - compiled
    """(kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend): views into the
    buffers of :func:`pack_geometry` (``geometry_views.py_func`` gives numpy views)."""
    n = gi[0]
    g = gi[1]
    kinds = gi[2:2 + n]
    starts = gi[2 + n:2 + 2 * n]
    gstart = gi[2 + 2 * n:2 + 2 * n + g]
    gend = gi[2 + 2 * n + g:2 + 2 * n + 2 * g]
    margins = gf[0:n]
    o = n
    lo = gf[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    hi = gf[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    glo = gf[o:o + 3 * g].reshape((g, 3))
    o += 3 * g
    ghi = gf[o:o + 3 * g].reshape((g, 3))
    o += 3 * g
    data = gf[o:]
    return kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend


@njit(cache=True, fastmath=False)
def spheres_query(centres, radii, i, gi, gf, cap, stop_below):
    """spheres_min of configuration i of centres (B, K, 3) / radii (B, K) against the
    packed model (gi, gf)."""
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    return spheres_min(centres[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                        cap, stop_below)


@njit(cache=True, fastmath=False)
def capsules_query(a, b, radii, i, gi, gf, cap, stop_below):
    """capsules_min of configuration i of a, b (B, K, 3) / radii (B, K) against the
    packed model (gi, gf)."""
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    return capsules_min(a[i], b[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                         cap, stop_below)


@njit(cache=True, fastmath=False)
def spheres_collide(centres, radii, i, gi, gf):
    """Whether configuration i of centres (B, K, 3) / radii (B, K) touches the packed
    model: spheres_query(..., 0.0, 0.0) < 0.0 with two arguments fewer to unbox (the
    benchmark's tight loop)."""
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    return spheres_min(centres[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                        0.0, 0.0) < 0.0


@njit(cache=True, fastmath=False)
def capsules_collide(a, b, radii, i, gi, gf):
    """capsules_query(..., 0.0, 0.0) < 0.0, as spheres_collide."""
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    return capsules_min(a[i], b[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                         0.0, 0.0) < 0.0


@njit(cache=True, fastmath=False)
def spheres_query_batch(centres, radii, order, gi, gf, cap, stop_below, first_only):
    """Per configuration (B, K, 3) / (B, K): the capped minimum against the packed model
    (gi, gf); with ``first_only`` stop at the first configuration (in ``order``) below
    ``stop_below``."""
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    out = np.full(centres.shape[0], cap)
    for i in order:
        out[i] = spheres_min(centres[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi,
                              gstart, gend, cap, stop_below)
        if first_only and out[i] < stop_below:
            break
    return out


@njit(cache=True, fastmath=False)
def capsules_query_batch(a, b, radii, order, gi, gf, cap, stop_below, first_only):
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = geometry_views(gi, gf)
    out = np.full(a.shape[0], cap)
    for i in order:
        out[i] = capsules_min(a[i], b[i], radii[i], kinds, starts, margins, data, lo, hi, glo, ghi,
                               gstart, gend, cap, stop_below)
        if first_only and out[i] < stop_below:
            break
    return out


@njit(cache=True, fastmath=False, error_model="numpy")
def points_sdf(points, kinds, starts, margins, data):
    # the numpy error model, as in the queries: a degenerate triangle's 0/0 is a NaN that
    # never wins the minimum, not a ZeroDivisionError
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        best = BIG
        for p in range(kinds.shape[0]):
            v = _sdf(kinds[p], data, starts[p], points[i]) - margins[p]
            if v < best:
                best = v
        out[i] = best
    return out


# ---- programs -----------------------------------------------------------------------------
# A program is a pair (fb float64, ib int64) of flat buffers. ib starts with a header of
# N_SLOTS x 5 integers, (offset, d0, d1, d2, d3) per slot: the slot's array is
# fb[offset:offset + d0 d1 d2 d3] (float slots) or ib[...] (int slots), of shape (d0, .., d3)
# with trailing 1s. Slots a program does not use are empty. Kernels read slots through the
# accessors below (views, no copies); "scratch" slots are work space the kernels write.

N_SLOTS = 80
# robot (filled by the robot's kernel_program method, planning.robots)
S_META = 0          # int: M_* entries (robot type, self-collision flag, cover, model not empty)
S_LOWER = 1         # float (n,): bounds (position bounds for SE(3))
S_UPPER = 2
S_BASE = 3          # float (4, 4)
S_BODY_RADIUS = 4   # float (1,): SE(3) body radius (max_displacement)
S_ARM_A = 5         # float (L, dof), S_ARM_C (L,): joint values A q + c
S_ARM_C = 6
S_ARM_PARENT = 7    # int (L,)
S_ARM_ORIGIN = 8    # float (L, 4, 4)
S_ARM_JTYPE = 9     # int (L,)
S_ARM_AXIS = 10     # float (L, 3)
S_LINKS1 = 11       # scratch float (1, L, 4, 4)
S_LINKS2 = 12       # scratch float (2, L, 4, 4)
S_Q1 = 13           # scratch float (1, dof)
S_Q2 = 14           # scratch float (2, dof)
S_QX = 15           # scratch float (dof,): the state being checked in a motion
S_SC_LINKS = 16     # int (Kc,): self-collision capsule cover (the whole capsule cover)
S_SC_A = 17         # float (Kc, 3) link frame
S_SC_B = 18
S_SC_R = 19         # float (Kc,)
S_SC_PAIRS = 20     # int (P, 2)
S_SC_OUTA = 21      # scratch float (1, Kc, 3)
S_SC_OUTB = 22
S_D_LINKS = 23      # int (Ks,): the whole sphere cover, for the arm's displacement bound
S_D_LOCAL = 24      # float (Ks, 3)
S_D_RADII = 25      # float (Ks,)
S_D_JOINTS = 26     # int (J,): links of the moving joints
S_D_REACH = 27      # float (L,)
S_D_ANCESTORS = 28  # int (Ks, J): 0/1
S_D_CENTRES = 29    # scratch float (2, Ks, 3)
S_D_DV = 30         # scratch float (J,)
S_D_CAP = 64        # float (Ks, J): lever caps of the segment bound (arm_segment_displacement_kernel)
S_D_SEG = 65        # scratch float (4, Ks)
S_D_TWIST = 66      # scratch float (L, 7)
# environment cover (filled by the checker: the cover elements it tests)
S_CV_LINKS = 32     # int (K,)
S_CV_A = 33         # float (K, 3): sphere centres or capsule ends a, link frame
S_CV_B = 34         # float (K, 3): capsule ends b
S_CV_R = 35         # float (K,)
S_CV_OUTA = 36      # scratch float (1, K, 3)
S_CV_OUTB = 37
# model geometry (planning.collision.fast's packed pieces)
S_G_KINDS = 40
S_G_STARTS = 41
S_G_MARGINS = 42
S_G_DATA = 43
S_G_LO = 44
S_G_HI = 45
S_G_GLO = 46
S_G_GHI = 47
S_G_GSTART = 48
S_G_GEND = 49
# FCL poses (filled by planning.collision.scene: the robot shapes it checks)
S_P_LINKS = 52      # int (S,)
S_P_LOCAL = 53      # float (S, 4, 4)
S_P_OUT = 54        # output float (S, 7): tx ty tz qw qx qy qz per shape

# S_META entries
M_ROBOT, M_SELF, M_COVER, M_GEOMETRY = range(4)
META_SIZE = 8
ROBOT_SPHERE, ROBOT_SE3, ROBOT_ARM = range(3)
COVER_SPHERES, COVER_CAPSULES = range(2)


class ProgramBuilder:
    """Collects the arrays of a program and packs them (see the comment above
    ``N_SLOTS``). ``meta`` is the S_META row, edited in place before :meth:`build`."""

    def __init__(self) -> None:
        self._float: dict[int, np.ndarray] = {}
        self._int: dict[int, np.ndarray] = {}
        self.meta = np.zeros(META_SIZE, dtype=np.int64)

    def floats(self, slot: int, array) -> None:
        self._float[slot] = np.array(array, dtype=np.float64)

    def ints(self, slot: int, array) -> None:
        self._int[slot] = np.array(array, dtype=np.int64)

    def scratch(self, slot: int, shape: tuple[int, ...]) -> None:
        self._float[slot] = np.zeros(shape, dtype=np.float64)

    def build(self) -> tuple[np.ndarray, np.ndarray]:
        """The program ``(fb, ib)``."""
        self._int[S_META] = self.meta.copy()
        header = np.zeros((N_SLOTS, 5), dtype=np.int64)
        header[:, 1:] = 1
        header[:, 1] = 0
        f_parts, i_parts = [], []
        f_off, i_off = 0, header.size
        for table, parts, is_int in ((self._float, f_parts, False), (self._int, i_parts, True)):
            for slot in sorted(table):
                a = table[slot]
                if a.ndim > 4:
                    raise ValueError(f"program slot {slot}: at most 4 dimensions, got {a.shape}")
                dims = list(a.shape) + [1] * (4 - a.ndim)
                header[slot] = [i_off if is_int else f_off, *dims]
                parts.append(a.ravel())
                if is_int:
                    i_off += a.size
                else:
                    f_off += a.size
        fb = np.concatenate(f_parts) if f_parts else np.zeros(0)
        ib = np.concatenate([header.ravel(), *i_parts])
        return np.ascontiguousarray(fb, dtype=np.float64), np.ascontiguousarray(ib, dtype=np.int64)


def program_view(fb: np.ndarray, ib: np.ndarray, slot: int, ndim: int) -> np.ndarray:
    """The float array of ``slot`` (of ``ndim`` dimensions) as a numpy view into ``fb``
    (for outputs)."""
    o, *dims = (int(v) for v in ib[5 * slot:5 * slot + 5])
    return fb[o:o + int(np.prod(dims))].reshape(dims[:ndim])


@njit(cache=True, inline="always")
def _f1(fb, ib, s):  # pragma: no cover - compiled
    h = 5 * s
    o = ib[h]
    return fb[o:o + ib[h + 1] * ib[h + 2] * ib[h + 3] * ib[h + 4]]


@njit(cache=True, inline="always")
def _f2(fb, ib, s):  # pragma: no cover - compiled
    h = 5 * s
    return _f1(fb, ib, s).reshape((ib[h + 1], ib[h + 2]))


@njit(cache=True, inline="always")
def _f3(fb, ib, s):  # pragma: no cover - compiled
    h = 5 * s
    return _f1(fb, ib, s).reshape((ib[h + 1], ib[h + 2], ib[h + 3]))


@njit(cache=True, inline="always")
def _f4(fb, ib, s):  # pragma: no cover - compiled
    h = 5 * s
    return _f1(fb, ib, s).reshape((ib[h + 1], ib[h + 2], ib[h + 3], ib[h + 4]))


@njit(cache=True, inline="always")
def _i1(ib, s):  # pragma: no cover - compiled
    h = 5 * s
    o = ib[h]
    return ib[o:o + ib[h + 1] * ib[h + 2] * ib[h + 3] * ib[h + 4]]


@njit(cache=True, inline="always")
def _i2(ib, s):  # pragma: no cover - compiled
    h = 5 * s
    return _i1(ib, s).reshape((ib[h + 1], ib[h + 2]))


@njit(cache=True, inline="always")
def _program_geometry(fb, ib):  # pragma: no cover - compiled
    """A kernel program's model geometry (:func:`geometry_views`' ten arrays, in the program's
    slots): piece kinds, data offsets, margins and data, piece and group boxes, group ranges."""
    return (_i1(ib, S_G_KINDS), _i1(ib, S_G_STARTS), _f1(fb, ib, S_G_MARGINS), _f1(fb, ib, S_G_DATA),
            _f2(fb, ib, S_G_LO), _f2(fb, ib, S_G_HI), _f2(fb, ib, S_G_GLO), _f2(fb, ib, S_G_GHI),
            _i1(ib, S_G_GSTART), _i1(ib, S_G_GEND))


# ---- fused checks -------------------------------------------------------------------------------

@njit(cache=True)
def bisection_order_kernel(n):  # pragma: no cover - compiled
    """planning.collision.motion.bisection_order, compiled: the end first, then the midpoints of
    ever finer halves (breadth first), then index 0 (the only index never a midpoint)."""
    order = np.empty(max(n, 0), dtype=np.int64)
    if n <= 0:
        return order
    order[0] = n - 1
    m = 1
    qa = np.empty(2 * n + 1, dtype=np.int64)
    qb = np.empty(2 * n + 1, dtype=np.int64)
    head = 0
    tail = 1
    qa[0] = 0
    qb[0] = n - 1
    while head < tail:
        a = qa[head]
        b = qb[head]
        head += 1
        if b - a < 2:
            continue
        mid = (a + b) // 2
        order[m] = mid
        m += 1
        qa[tail] = a
        qb[tail] = mid
        qa[tail + 1] = mid
        qb[tail + 1] = b
        tail += 2
    if n > 1:
        order[m] = 0
    return order


@njit(cache=True)
def _in_bounds(q, fb, ib):  # pragma: no cover - compiled
    lo = _f1(fb, ib, S_LOWER)
    hi = _f1(fb, ib, S_UPPER)
    for i in range(lo.shape[0]):
        if not (q[i] >= lo[i] and q[i] <= hi[i]):
            return False
    return True


@njit(cache=True)
def _sphere_link(q, base, links, b):  # pragma: no cover - compiled
    # SphereRobot.link_transforms_batch: the base rotation, translated to base @ q
    for r in range(4):
        for k in range(4):
            links[b, 0, r, k] = base[r, k]
    for r in range(3):
        links[b, 0, r, 3] = q[b, 0] * base[r, 0] + q[b, 1] * base[r, 1] + q[b, 2] * base[r, 2] + base[r, 3]


@njit(cache=True, inline="always")
def _link_transforms(qs, fb, ib, links):  # pragma: no cover - compiled
    """Forward kinematics of configurations qs (B, dof) into links (B, L, 4, 4)."""
    kind = _i1(ib, S_META)[M_ROBOT]
    base = _f2(fb, ib, S_BASE)
    if kind == ROBOT_ARM:
        arm_fk_kernel(qs, _f2(fb, ib, S_ARM_A), _f1(fb, ib, S_ARM_C), _i1(ib, S_ARM_PARENT),
                       _f3(fb, ib, S_ARM_ORIGIN), _i1(ib, S_ARM_JTYPE), _f2(fb, ib, S_ARM_AXIS), base, links)
    elif kind == ROBOT_SE3:
        se3_fk_kernel(qs, base, links)
    else:
        for b in range(qs.shape[0]):
            _sphere_link(qs, base, links, b)


@njit(cache=True)
def _self_collides(links, fb, ib):  # pragma: no cover - compiled
    """Robot.in_self_collision at the configuration of links (1, L, 4, 4)."""
    sl = _i1(ib, S_SC_LINKS)
    a = _f3(fb, ib, S_SC_OUTA)
    b = _f3(fb, ib, S_SC_OUTB)
    r = _f1(fb, ib, S_SC_R)
    pairs = _i2(ib, S_SC_PAIRS)
    la = _f2(fb, ib, S_SC_A)
    lb = _f2(fb, ib, S_SC_B)
    points_kernel(links, sl, la, a)
    points_kernel(links, sl, lb, b)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        # the segments lie in the balls around their midpoints of half their (rigid) lengths:
        # two capsules whose balls stay apart by more than both radii cannot touch, which
        # settles most pairs without the segment distance (a relative slack of 1e-9 keeps
        # the verdict at rounding-level contact to the exact test)
        reach = (_half_length(la, lb, i) + _half_length(la, lb, j) + r[i] + r[j]) * (1.0 + 1e-9) + 1e-12
        mx = 0.5 * (a[0, i, 0] + b[0, i, 0] - a[0, j, 0] - b[0, j, 0])
        my = 0.5 * (a[0, i, 1] + b[0, i, 1] - a[0, j, 1] - b[0, j, 1])
        mz = 0.5 * (a[0, i, 2] + b[0, i, 2] - a[0, j, 2] - b[0, j, 2])
        if mx * mx + my * my + mz * mz > reach * reach:
            continue
        if _capsule_distance(a, b, 0, i, j) < r[i] + r[j]:
            return True
    return False


@njit(cache=True, inline="always")
def _half_length(la, lb, i):  # pragma: no cover - compiled
    """Half the length of capsule i's segment (link frame ends la, lb: rigid, so the same in
    every configuration)."""
    dx = lb[i, 0] - la[i, 0]
    dy = lb[i, 1] - la[i, 1]
    dz = lb[i, 2] - la[i, 2]
    return 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, error_model="numpy")
def _displacement(q1, q2, fb, ib):  # pragma: no cover - compiled
    """Robot.max_displacement(q1, q2) of the program's robot."""
    meta = _i1(ib, S_META)
    kind = meta[M_ROBOT]
    if kind == ROBOT_SPHERE:
        s = 0.0
        for k in range(q1.shape[0]):
            s += (q2[k] - q1[k]) * (q2[k] - q1[k])
        return math.sqrt(s)
    if kind == ROBOT_SE3:
        p = 0.0
        for k in range(3):
            p += (q2[k] - q1[k]) * (q2[k] - q1[k])
        na = math.sqrt(q1[3] * q1[3] + q1[4] * q1[4] + q1[5] * q1[5] + q1[6] * q1[6])
        nb = math.sqrt(q2[3] * q2[3] + q2[4] * q2[4] + q2[5] * q2[5] + q2[6] * q2[6])
        dot = 0.0
        for k in range(3, 7):
            dot += (q1[k] / na) * (q2[k] / nb)
        angle = 2.0 * math.acos(min(1.0, abs(dot)))
        return math.sqrt(p) + angle * _f1(fb, ib, S_BODY_RADIUS)[0]
    qs = _f2(fb, ib, S_Q2)
    for k in range(qs.shape[1]):
        qs[0, k] = q1[k]
        qs[1, k] = q2[k]
    links = _f4(fb, ib, S_LINKS2)
    _link_transforms(qs, fb, ib, links)
    centres = _f3(fb, ib, S_D_CENTRES)
    points_kernel(links, _i1(ib, S_D_LINKS), _f2(fb, ib, S_D_LOCAL), centres)
    A = _f2(fb, ib, S_ARM_A)
    joints = _i1(ib, S_D_JOINTS)
    dv = _f1(fb, ib, S_D_DV)
    for j in range(joints.shape[0]):
        s = 0.0
        for k in range(A.shape[1]):
            s += (q2[k] - q1[k]) * A[joints[j], k]
        dv[j] = abs(s)
    coarse = arm_displacement_kernel(links, centres, _f1(fb, ib, S_D_RADII), joints, _i1(ib, S_ARM_JTYPE),
                                     _f2(fb, ib, S_ARM_AXIS), _f1(fb, ib, S_D_REACH), _i2(ib, S_D_ANCESTORS), dv)
    fine = arm_segment_displacement_kernel(q1, q2, links, _f4(fb, ib, S_LINKS1), _f2(fb, ib, S_Q1), A,
                                           _f1(fb, ib, S_ARM_C), _i1(ib, S_ARM_PARENT), _f3(fb, ib, S_ARM_ORIGIN),
                                           _i1(ib, S_ARM_JTYPE), _f2(fb, ib, S_ARM_AXIS), _f2(fb, ib, S_BASE),
                                           _i1(ib, S_D_LINKS), _f2(fb, ib, S_D_LOCAL), _f1(fb, ib, S_D_RADII), joints,
                                           _i2(ib, S_D_ANCESTORS), _f2(fb, ib, S_D_CAP), _f2(fb, ib, S_D_SEG),
                                           _f2(fb, ib, S_D_TWIST))
    return min(coarse, fine)


@njit(cache=True, error_model="numpy")
def _slerp_setup(q1, q2):  # pragma: no cover - compiled
    """RigidBodyRobot.interpolate's rotation set-up: unit quaternions on the
    shorter arc, and the arc's angle (-1: the linear branch)."""
    qa = np.empty(4)
    qb = np.empty(4)
    na = math.sqrt(q1[3] * q1[3] + q1[4] * q1[4] + q1[5] * q1[5] + q1[6] * q1[6])
    nb = math.sqrt(q2[3] * q2[3] + q2[4] * q2[4] + q2[5] * q2[5] + q2[6] * q2[6])
    dot = 0.0
    for k in range(4):
        qa[k] = q1[3 + k] / na
        qb[k] = q2[3 + k] / nb
        dot += qa[k] * qb[k]
    if dot < 0:
        for k in range(4):
            qb[k] = -qb[k]
        dot = -dot
    theta = -1.0
    if not dot > 1 - 1e-12:
        theta = math.acos(min(dot, 1.0))
    return qa, qb, theta


@njit(cache=True, error_model="numpy")
def _interpolate(q1, q2, t, se3, qa, qb, theta, x):  # pragma: no cover - compiled
    """The state a fraction t along q1 -> q2 into x (the arithmetic of the robots' interpolate methods)."""
    if not se3:
        for k in range(q1.shape[0]):
            x[k] = q1[k] + t * (q2[k] - q1[k])
        return
    for k in range(3):
        x[k] = q1[k] + t * (q2[k] - q1[k])
    if theta < 0:
        for k in range(4):
            x[3 + k] = qa[k] + t * (qb[k] - qa[k])
    else:
        s = math.sin(theta)
        wa = math.sin((1 - t) * theta)
        wb = math.sin(t * theta)
        for k in range(4):
            x[3 + k] = (wa * qa[k] + wb * qb[k]) / s
    n = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for k in range(4):
        x[3 + k] = x[3 + k] / n


@njit(cache=True, error_model="numpy", inline="always")
def _motion_count(q1, q2, resolution, fb, ib):  # pragma: no cover - compiled
    """planning.collision.motion.motion_parameters' state count."""
    d = _displacement(q1, q2, fb, ib)
    if math.isfinite(d):
        return max(1, int(math.ceil(d / resolution)))
    return 1


@njit(cache=True, error_model="numpy")
def fused_check(q1, q2, resolution, fb, ib, clearance, motion):  # pragma: no cover - compiled
    """FastChecker's validity checks, one call each.

    ``motion`` False: the state q1 -- bounds, forward kinematics, cover, self-collision,
    and the model at least ``clearance`` metres away; returns (valid, 1).

    ``motion`` True: the motion q1 -> q2 (q1 assumed valid) -- the state count from the
    displacement bound and ``resolution`` (motion_parameters), the bounds of the last state,
    then every state in bisection order (interpolation, kinematics, self-collision, the
    model), stopping at the first invalid one; returns (valid, checked), ``checked`` the
    states evaluated (all n when valid; 1 when the last state is out of bounds), as
    CollisionScene.motion_valid counts them.

    One entry point for both, with the distance calls written once, because numba optimises
    every compiled function together with all it calls: each extra layer around the distance
    code would compile it again.
    """
    meta = _i1(ib, S_META)
    kind = meta[M_ROBOT]
    se3 = kind == ROBOT_SE3
    # (a single state allocates nothing: the unused motion variables are placeholders)
    scratch = _f1(fb, ib, S_QX)
    qa, qb, theta = _slerp_setup(q1, q2) if (motion and se3) else (scratch, scratch, -1.0)
    n = 1
    x = q1
    if motion:
        n = _motion_count(q1, q2, resolution, fb, ib)
        x = scratch
        _interpolate(q1, q2, n / n, se3, qa, qb, theta, x)
    if not _in_bounds(x, fb, ib):
        return False, 1
    order = bisection_order_kernel(n) if motion else meta
    direct = kind == ROBOT_SPHERE and meta[M_COVER] == COVER_SPHERES
    links = _f4(fb, ib, S_LINKS1)
    qs = _f2(fb, ib, S_Q1)
    base = _f2(fb, ib, S_BASE)
    cv_links = _i1(ib, S_CV_LINKS)
    a = _f3(fb, ib, S_CV_OUTA)
    b = _f3(fb, ib, S_CV_OUTB)
    radii = _f1(fb, ib, S_CV_R)
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = _program_geometry(fb, ib)
    for k in range(n):
        if motion:
            _interpolate(q1, q2, (order[k] + 1) / n, se3, qa, qb, theta, x)
        if direct:
            # a sphere robot's cover is its one ball, at the link origin base @ q
            # (Robot.spheres' arithmetic)
            for r in range(3):
                a[0, 0, r] = x[0] * base[r, 0] + x[1] * base[r, 1] + x[2] * base[r, 2] + base[r, 3]
        else:
            for j in range(qs.shape[1]):
                qs[0, j] = x[j]
            _link_transforms(qs, fb, ib, links)
            if meta[M_SELF] and _self_collides(links, fb, ib):
                return False, k + 1
        if not meta[M_GEOMETRY]:
            continue
        if meta[M_COVER] == COVER_SPHERES:
            if not direct:
                points_kernel(links, cv_links, _f2(fb, ib, S_CV_A), a)
            if meta[M_LINKED]:
                lk = _f3(fb, ib, S_LK_OUT)
                points_kernel(links, _i1(ib, S_LK_LINKS), _f2(fb, ib, S_LK_LOCAL), lk)
                d = spheres_min_linked(a[0], radii, lk[0], _f1(fb, ib, S_LK_R), _i1(ib, S_LK_START),
                                       _i1(ib, S_LK_ORDER), kinds, starts, margins, data, lo, hi, glo, ghi, gstart,
                                       gend, clearance, clearance)
            else:
                d = spheres_min(a[0], radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                                clearance, clearance)
        else:
            points_kernel(links, cv_links, _f2(fb, ib, S_CV_A), a)
            points_kernel(links, cv_links, _f2(fb, ib, S_CV_B), b)
            d = capsules_min(a[0], b[0], radii, kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                              clearance, clearance)
        if d < clearance:
            return False, k + 1
    return True, n


@njit(cache=True, error_model="numpy")
def fused_motion_states(q1, q2, resolution, fb, ib):  # pragma: no cover - compiled
    """The states of a motion check in the order they are checked: (n, dof), bisection
    order (what planning.collision.motion computes for CollisionScene.motion_valid)."""
    n = _motion_count(q1, q2, resolution, fb, ib)
    se3 = _i1(ib, S_META)[M_ROBOT] == ROBOT_SE3
    qa, qb, theta = _slerp_setup(q1, q2) if se3 else (np.zeros(4), np.zeros(4), -1.0)
    order = bisection_order_kernel(n)
    out = np.empty((n, q1.shape[0]))
    for k in range(n):
        i = order[k]
        _interpolate(q1, q2, (i + 1) / n, se3, qa, qb, theta, out[k])
    return out


@njit(cache=True)
def _quaternion(m, out, o):  # pragma: no cover - compiled
    """Unit quaternion (w, x, y, z) of the rotation m[:3, :3] into out[o:o + 4] (Shepperd)."""
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    out[o] = w / n
    out[o + 1] = x / n
    out[o + 2] = y / n
    out[o + 3] = z / n


@njit(cache=True)
def poses_from_transforms(transforms, index, out):  # pragma: no cover - compiled
    """FCL poses (S', 7) = (translation, quaternion w x y z) of the shapes ``index`` (S',)
    from their world transforms (S, 4, 4)."""
    for k in range(index.shape[0]):
        t = transforms[index[k]]
        out[k, 0] = t[0, 3]
        out[k, 1] = t[1, 3]
        out[k, 2] = t[2, 3]
        _quaternion(t, out[k], 3)


@njit(cache=True)
def fused_pose_state(q, fb, ib):  # pragma: no cover - compiled
    """The robot half of CollisionScene's state validity in one call: bounds, forward
    kinematics, self-collision, and the FCL poses (S_P_OUT) of the checked shapes (the
    Robot.shape_transforms arithmetic). False when the state is already invalid."""
    if not _in_bounds(q, fb, ib):
        return False
    meta = _i1(ib, S_META)
    links = _f4(fb, ib, S_LINKS1)
    qs = _f2(fb, ib, S_Q1)
    for k in range(qs.shape[1]):
        qs[0, k] = q[k]
    _link_transforms(qs, fb, ib, links)
    if meta[M_SELF] and _self_collides(links, fb, ib):
        return False
    shape_links = _i1(ib, S_P_LINKS)
    local = _f3(fb, ib, S_P_LOCAL)
    out = _f2(fb, ib, S_P_OUT)
    m = np.empty((3, 4))
    for k in range(shape_links.shape[0]):
        li = shape_links[k]
        for r in range(3):
            for j in range(4):
                m[r, j] = (links[0, li, r, 0] * local[k, 0, j] + links[0, li, r, 1] * local[k, 1, j]
                           + links[0, li, r, 2] * local[k, 2, j] + links[0, li, r, 3] * local[k, 3, j])
        out[k, 0] = m[0, 3]
        out[k, 1] = m[1, 3]
        out[k, 2] = m[2, 3]
        _quaternion(m, out[k], 3)
    return True


# ---- the raw scan's triangle grid (planning.collision.rawscan) --------------------------------------
# A uniform grid of cells of side h over the triangles' bounding boxes: each triangle is
# listed in every cell its box overlaps (CSR: cell_start, items). A query box visits only
# the cells it overlaps, so re-checking a path costs in proportion to the path, not the scan.

@njit(cache=True)
def _cell_range(lo, hi, origin, h, shape, out):  # pragma: no cover - compiled
    """Cell index ranges [out[a, 0], out[a, 1]] (inclusive) of the box lo..hi, clipped to
    the grid; False when the box misses the grid."""
    for a in range(3):
        i0 = int(math.floor((lo[a] - origin[a]) / h))
        i1 = int(math.floor((hi[a] - origin[a]) / h))
        if i1 < 0 or i0 >= shape[a]:
            return False
        out[a, 0] = max(i0, 0)
        out[a, 1] = min(i1, shape[a] - 1)
    return True


@njit(cache=True)
def triangle_boxes(vertices, faces):  # pragma: no cover - compiled
    """Bounding boxes (F, 3) lo and hi of the triangles."""
    nf = faces.shape[0]
    tlo = np.empty((nf, 3))
    thi = np.empty((nf, 3))
    for t in range(nf):
        for a in range(3):
            x0 = vertices[faces[t, 0], a]
            x1 = vertices[faces[t, 1], a]
            x2 = vertices[faces[t, 2], a]
            tlo[t, a] = min(x0, min(x1, x2))
            thi[t, a] = max(x0, max(x1, x2))
    return tlo, thi


@njit(cache=True)
def triangle_grid_build(tlo, thi, origin, h, shape):  # pragma: no cover - compiled
    """The grid's CSR lists of triangle boxes tlo/thi (F, 3): cell_start (C+1,) and items,
    cells in x-major order ``(i * shape[1] + j) * shape[2] + k``."""
    nf = tlo.shape[0]
    ncell = shape[0] * shape[1] * shape[2]
    count = np.zeros(ncell + 1, dtype=np.int64)
    r = np.empty((3, 2), dtype=np.int64)
    for t in range(nf):
        if not _cell_range(tlo[t], thi[t], origin, h, shape, r):
            continue
        for i in range(r[0, 0], r[0, 1] + 1):
            for j in range(r[1, 0], r[1, 1] + 1):
                for k in range(r[2, 0], r[2, 1] + 1):
                    count[(i * shape[1] + j) * shape[2] + k + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    items = np.empty(count[ncell], dtype=np.int64)
    fill = count[:ncell].copy()
    for t in range(nf):
        if not _cell_range(tlo[t], thi[t], origin, h, shape, r):
            continue
        for i in range(r[0, 0], r[0, 1] + 1):
            for j in range(r[1, 0], r[1, 1] + 1):
                for k in range(r[2, 0], r[2, 1] + 1):
                    c = (i * shape[1] + j) * shape[2] + k
                    items[fill[c]] = t
                    fill[c] += 1
    return count, items


@njit(cache=True)
def _box_overlap(tlo, thi, t, lo, hi):  # pragma: no cover - compiled
    for a in range(3):
        if tlo[t, a] > hi[a] or thi[t, a] < lo[a]:
            return False
    return True


@njit(cache=True)
def triangle_grid_query(lo, hi, tlo, thi, origin, h, shape, cell_start, items, mark):  # pragma: no cover - compiled
    """Indices (sorted) of the triangles whose boxes overlap any query box lo[b]..hi[b]
    (B, 3). ``mark`` (F,) uint8 scratch, zero on entry and on return."""
    found = np.empty(1024, dtype=np.int64)
    n = 0
    r = np.empty((3, 2), dtype=np.int64)
    for b in range(lo.shape[0]):
        if not _cell_range(lo[b], hi[b], origin, h, shape, r):
            continue
        for i in range(r[0, 0], r[0, 1] + 1):
            for j in range(r[1, 0], r[1, 1] + 1):
                for k in range(r[2, 0], r[2, 1] + 1):
                    c = (i * shape[1] + j) * shape[2] + k
                    for p in range(cell_start[c], cell_start[c + 1]):
                        t = items[p]
                        if mark[t] == 0 and _box_overlap(tlo, thi, t, lo[b], hi[b]):
                            mark[t] = 1
                            if n == found.shape[0]:
                                grown = np.empty(2 * n, dtype=np.int64)
                                grown[:n] = found
                                found = grown
                            found[n] = t
                            n += 1
    out = np.sort(found[:n])
    for t in out:
        mark[t] = 0
    return out


@njit(cache=True)
def triangle_grid_touch(lo, hi, tlo, thi, origin, h, shape, cell_start, items):  # pragma: no cover - compiled
    """(B,) bool: whether any triangle's box overlaps query box b."""
    out = np.zeros(lo.shape[0], dtype=np.bool_)
    r = np.empty((3, 2), dtype=np.int64)
    for b in range(lo.shape[0]):
        if not _cell_range(lo[b], hi[b], origin, h, shape, r):
            continue
        hit = False
        for i in range(r[0, 0], r[0, 1] + 1):
            for j in range(r[1, 0], r[1, 1] + 1):
                for k in range(r[2, 0], r[2, 1] + 1):
                    c = (i * shape[1] + j) * shape[2] + k
                    for p in range(cell_start[c], cell_start[c + 1]):
                        if _box_overlap(tlo, thi, items[p], lo[b], hi[b]):
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    break
            if hit:
                break
        out[b] = hit
    return out


# ---- certified motion checks and compiled shortcutting ------------------------------------------
#
# Conservative advancement (planning.collision.fast.FastChecker.certified_motion_valid). A state x
# on the motion q1 -> q2 whose cover keeps distance d >= clearance c from the model, and whose
# self-collision capsule pairs keep margin s >= 0, certifies every state x(t') with
# |t' - t| * B <= d - c (and 2 |t' - t| * B_self <= s): B bounds how far any point of the cover
# moves per unit of t. For an arm, B is the backward recursion of ArmRobot.max_displacement
# evaluated at x for the whole motion's joint changes (valid for every |t' - t| <= 1, because
# the recursion only grows with the step), on "certification points": each cover element's
# centre (sphere centre; capsule segment midpoint with the half length as the lever's extra
# radius), without the reach cap (which bounds the robot's shapes, not its covers). For an
# SE(3) body B = |dp| + angle * max|point| (slerp turns at a constant rate), for a sphere robot
# |dq|. The signed distances of the model are 1-Lipschitz in the cover's position, so every
# certified state is valid. The states are those of the dense check (the same n equal steps
# of motion_parameters); each is either evaluated or certified, so the answer is the dense
# check's, from fewer evaluations.

S_X_LINKS = 55      # int (K,): certification points' links (obstacle cover first, then self cover)
S_X_LOCAL = 56      # float (K, 3): in the link frame
S_X_RADII = 57      # float (K,): extra lever radius (capsule half length; 0 for sphere centres)
S_X_ANC = 58        # int (K, J): 0/1, joint j moves point k (arms)
S_X_OUT = 59        # scratch float (1, K, 3)
S_X_BOUND = 60      # scratch float (K,): each point's motion bound for a step of t
S_X_DIST = 61       # scratch float (K,): the obstacle cover's distances at the evaluated state
S_X_PAIR = 62       # scratch float (P,): the self-collision pairs' margins there
M_X_OBSTACLE = 4    # meta: how many of the certification points belong to the obstacle cover
# Link culling of a sphere cover (FastChecker's sphere cover): the spheres grouped by link, each
# group inside one bounding sphere, so that a model group far from a link's bounding sphere is
# skipped for all of that link's spheres with one box test.
S_LK_LINKS = 31     # int (G,): the link of each sphere group
S_LK_LOCAL = 38     # float (G, 3): its bounding sphere's centre, link frame
S_LK_R = 39         # float (G,): and radius
S_LK_START = 50     # int (G + 1,): group g holds spheres S_LK_ORDER[start[g]:start[g + 1]]
S_LK_ORDER = 51     # int (K,)
S_LK_OUT = 63       # scratch float (1, G, 3)
M_LINKED = 5        # meta: 1 when the program has the link groups
# relative slack kept off every certified step (floating-point rounding of d, B and t)
_CERT_SLACK = 1e-9
# Distances are searched only this far beyond the clearance (metres): certifying a longer
# step from one state would need exact distances to far pieces, which the box tests no
# longer skip, and costs more than the evaluations it saves.
CERT_REACH = 0.05


@njit(cache=True, error_model="numpy")
def _cert_bound(dq, step, fb, ib, links, theta):  # pragma: no cover - compiled
    """Fill S_X_BOUND: per certification point, an upper bound (metres) on its motion while t
    changes by at most ``step`` from the state whose link transforms are ``links`` (already
    computed), along dq (q2 - q1). For an arm, the backward recursion of the displacement
    bound with the joint changes of that step: the levers grow with the motion below them,
    so the bound per unit of t, bound / step, only grows with ``step``."""
    meta = _i1(ib, S_META)
    kind = meta[M_ROBOT]
    bound = _f1(fb, ib, S_X_BOUND)
    if kind == ROBOT_SPHERE:
        s = 0.0
        for k in range(dq.shape[0]):
            s += dq[k] * dq[k]
        for k in range(bound.shape[0]):
            bound[k] = step * math.sqrt(s)
        return
    xl = _i1(ib, S_X_LINKS)
    local = _f2(fb, ib, S_X_LOCAL)
    rad = _f1(fb, ib, S_X_RADII)
    if kind == ROBOT_SE3:
        p = math.sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2])
        angle = 2.0 * theta if theta > 0 else 0.0
        for k in range(xl.shape[0]):
            v = p + angle * (math.sqrt(local[k, 0] ** 2 + local[k, 1] ** 2 + local[k, 2] ** 2) + rad[k])
            # the linear branch of the interpolation (quaternions within 1e-12): a turn too
            # small to bound by its angle; a relative allowance covers it
            bound[k] = step * (v * (1.0 + 1e-6) + 1e-12)
        return
    out = _f3(fb, ib, S_X_OUT)
    points_kernel(links, xl, local, out)
    A = _f2(fb, ib, S_ARM_A)
    joints = _i1(ib, S_D_JOINTS)
    jtype = _i1(ib, S_ARM_JTYPE)
    axis = _f2(fb, ib, S_ARM_AXIS)
    anc = _i2(ib, S_X_ANC)
    dv = _f1(fb, ib, S_D_DV)
    for j in range(joints.shape[0]):
        s = 0.0
        for k in range(A.shape[1]):
            s += dq[k] * A[joints[j], k]
        dv[j] = abs(s) * step
    for k in range(xl.shape[0]):
        below = 0.0
        for j in range(joints.shape[0] - 1, -1, -1):
            if not anc[k, j]:
                continue
            li = joints[j]
            if jtype[li] == 2:
                lever = 1.0
            else:
                ux = links[0, li, 0, 0] * axis[li, 0] + links[0, li, 0, 1] * axis[li, 1] + links[0, li, 0, 2] * axis[li, 2]
                uy = links[0, li, 1, 0] * axis[li, 0] + links[0, li, 1, 1] * axis[li, 1] + links[0, li, 1, 2] * axis[li, 2]
                uz = links[0, li, 2, 0] * axis[li, 0] + links[0, li, 2, 1] * axis[li, 1] + links[0, li, 2, 2] * axis[li, 2]
                rx = out[0, k, 0] - links[0, li, 0, 3]
                ry = out[0, k, 1] - links[0, li, 1, 3]
                rz = out[0, k, 2] - links[0, li, 2, 3]
                t = rx * ux + ry * uy + rz * uz
                lever = math.sqrt(max(rx * rx + ry * ry + rz * rz - t * t, 0.0)) + rad[k] + below
            below += dv[j] * lever
        bound[k] = below


@njit(cache=True, error_model="numpy")
def _cert_width(step, fb, ib, clearance):  # pragma: no cover - compiled
    """The largest w <= step that S_X_BOUND (computed for ``step``) certifies with the
    distances in S_X_DIST and pair margins in S_X_PAIR: every element's bound scaled to w
    stays within its margin (bound / step grows with step, so scaling down is safe)."""
    meta = _i1(ib, S_META)
    bound = _f1(fb, ib, S_X_BOUND)
    dist = _f1(fb, ib, S_X_DIST)
    k_obs = meta[M_X_OBSTACLE]
    w = step
    if meta[M_GEOMETRY]:
        for k in range(k_obs):
            if bound[k] > 0:
                w = min(w, (dist[k] - clearance) * step / bound[k])
    if meta[M_SELF]:
        pairs = _i2(ib, S_SC_PAIRS)
        margin = _f1(fb, ib, S_X_PAIR)
        for p in range(pairs.shape[0]):
            # both capsules move: the pair's distance drops at most by the sum of their bounds
            rate = bound[k_obs + pairs[p, 0]] + bound[k_obs + pairs[p, 1]]
            if rate > 0:
                w = min(w, margin[p] * step / rate)
    return max(w * (1.0 - _CERT_SLACK), 0.0)


@njit(cache=True, error_model="numpy")
def _cert_evaluate(x, dq, theta, span, fb, ib, clearance):  # pragma: no cover - compiled
    """Evaluate state x of a motion: (valid, certified half-width in t, at most ``span``, the
    half-width worth certifying, which also caps the distance search)."""
    meta = _i1(ib, S_META)
    kind = meta[M_ROBOT]
    direct = kind == ROBOT_SPHERE and meta[M_COVER] == COVER_SPHERES
    links = _f4(fb, ib, S_LINKS1)
    qs = _f2(fb, ib, S_Q1)
    a = _f3(fb, ib, S_CV_OUTA)
    b = _f3(fb, ib, S_CV_OUTB)
    if direct:
        base = _f2(fb, ib, S_BASE)
        for r in range(3):
            a[0, 0, r] = x[0] * base[r, 0] + x[1] * base[r, 1] + x[2] * base[r, 2] + base[r, 3]
    else:
        for j in range(qs.shape[1]):
            qs[0, j] = x[j]
        _link_transforms(qs, fb, ib, links)
    _cert_bound(dq, span, fb, ib, links, theta)
    bound = _f1(fb, ib, S_X_BOUND)
    dist = _f1(fb, ib, S_X_DIST)
    if meta[M_SELF]:
        sl = _i1(ib, S_SC_LINKS)
        sa = _f3(fb, ib, S_SC_OUTA)
        sb = _f3(fb, ib, S_SC_OUTB)
        sr = _f1(fb, ib, S_SC_R)
        pairs = _i2(ib, S_SC_PAIRS)
        margin = _f1(fb, ib, S_X_PAIR)
        points_kernel(links, sl, _f2(fb, ib, S_SC_A), sa)
        points_kernel(links, sl, _f2(fb, ib, S_SC_B), sb)
        for p in range(pairs.shape[0]):
            i, j = pairs[p, 0], pairs[p, 1]
            v = _capsule_distance(sa, sb, 0, i, j) - sr[i] - sr[j]
            if v < 0.0:
                return False, 0.0
            margin[p] = v
    if meta[M_GEOMETRY]:
        radii = _f1(fb, ib, S_CV_R)
        kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = _program_geometry(fb, ib)
        spheres = meta[M_COVER] == COVER_SPHERES
        cl = _i1(ib, S_CV_LINKS)
        if not direct:
            points_kernel(links, cl, _f2(fb, ib, S_CV_A), a)
        if not spheres:
            points_kernel(links, cl, _f2(fb, ib, S_CV_B), b)
        # per cover element: its own distance (searched only up to what certifies the span)
        # and its own bound, so elements that barely move (the arm's base, near its mount)
        # do not limit the step of those that move far from everything
        if spheres and meta[M_LINKED]:
            lk = _f3(fb, ib, S_LK_OUT)
            points_kernel(links, _i1(ib, S_LK_LINKS), _f2(fb, ib, S_LK_LOCAL), lk)
            # dist starts as the caps (spheres_min_each reads each cap before it lowers it)
            for k in range(radii.shape[0]):
                dist[k] = clearance + min(bound[k] * (1.0 + 2 * _CERT_SLACK) + 1e-12, CERT_REACH)
            if not spheres_min_each(a[0], radii, dist, dist, lk[0], _f1(fb, ib, S_LK_R), _i1(ib, S_LK_START),
                                    _i1(ib, S_LK_ORDER), kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend,
                                    clearance):
                return False, 0.0
        for k in range(radii.shape[0]):
            if spheres and meta[M_LINKED]:
                break
            cap = clearance + min(bound[k] * (1.0 + 2 * _CERT_SLACK) + 1e-12, CERT_REACH)
            if spheres:
                d = spheres_min(a[0, k:k + 1], radii[k:k + 1], kinds, starts, margins, data, lo, hi, glo, ghi,
                                gstart, gend, cap, clearance)
            else:
                d = capsules_min(a[0, k:k + 1], b[0, k:k + 1], radii[k:k + 1], kinds, starts, margins, data, lo, hi,
                                 glo, ghi, gstart, gend, cap, clearance)
            if d < clearance:
                return False, 0.0
            dist[k] = d
    w = _cert_width(span, fb, ib, clearance)
    return True, w


@njit(cache=True, error_model="numpy")
def certified_check(q1, q2, resolution, fb, ib, clearance):  # pragma: no cover - compiled
    """The motion q1 -> q2 at the dense check's states (fused_check with motion=True: the
    same n, the same bounds test of the end), each state evaluated or certified by an
    evaluated neighbour's clearance (the comment above S_X_LINKS). Returns (valid, evaluated,
    n): the states evaluated (q1 included) and the dense check's state count.

    Unlike fused_check, q1 is evaluated too (an invalid q1 rejects the motion).

    Evaluation order: the end, then q1, then the middles of the uncertified runs,
    breadth-first (a collision is found about as early as in bisection order).
    """
    meta = _i1(ib, S_META)
    se3 = meta[M_ROBOT] == ROBOT_SE3
    scratch = _f1(fb, ib, S_QX)
    qa, qb, theta = _slerp_setup(q1, q2) if se3 else (scratch, scratch, -1.0)
    n = _motion_count(q1, q2, resolution, fb, ib)
    x = scratch
    _interpolate(q1, q2, 1.0, se3, qa, qb, theta, x)
    if not _in_bounds(x, fb, ib):
        return False, 1, n
    dq = np.empty(q1.shape[0])
    for k in range(q1.shape[0]):
        dq[k] = q2[k] - q1[k]
    ok, rho_end = _cert_evaluate(x, dq, theta, 1.0, fb, ib, clearance)
    if not ok:
        return False, 1, n
    evaluated = 1
    if n == 1:
        return True, 1, n
    ok, rho_start = _cert_evaluate(q1, dq, theta, 1.0, fb, ib, clearance)
    evaluated += 1
    if not ok:
        # the start is checked too (a shortcut's ends are points between checked states)
        return False, evaluated, n
    # uncertified states: indices lo..hi (state i at t = i / n)
    lo = 1 + int(math.floor(rho_start * n))
    hi = n - 1 - int(math.floor(rho_end * n))
    if lo > hi:
        return True, evaluated, n
    qlo = np.empty(2 * n + 2, dtype=np.int64)
    qhi = np.empty(2 * n + 2, dtype=np.int64)
    head, tail = 0, 1
    qlo[0], qhi[0] = lo, hi
    while head < tail:
        lo, hi = qlo[head], qhi[head]
        head += 1
        mid = (lo + hi) // 2
        _interpolate(q1, q2, mid / n, se3, qa, qb, theta, x)
        span = max(mid - lo, hi - mid) / n
        ok, rho = _cert_evaluate(x, dq, theta, span, fb, ib, clearance)
        evaluated += 1
        if not ok:
            return False, evaluated, n
        w = int(math.floor(rho * n)) if rho < n else n
        if mid - w - 1 >= lo:
            qlo[tail], qhi[tail] = lo, mid - w - 1
            tail += 1
        if mid + w + 1 <= hi:
            qlo[tail], qhi[tail] = mid + w + 1, hi
            tail += 1
    return True, evaluated, n


@njit(cache=True, error_model="numpy")
def _space_distance(a, b, se3):  # pragma: no cover - compiled
    """OMPL's metric of the robot's space: Euclidean; SE(3): position distance plus the
    quaternion angle acos(|a . b|) (SO3StateSpace::distance)."""
    if not se3:
        s = 0.0
        for k in range(a.shape[0]):
            s += (b[k] - a[k]) * (b[k] - a[k])
        return math.sqrt(s)
    s = 0.0
    for k in range(3):
        s += (b[k] - a[k]) * (b[k] - a[k])
    dot = 0.0
    na = 0.0
    nb = 0.0
    for k in range(3, 7):
        dot += a[k] * b[k]
        na += a[k] * a[k]
        nb += b[k] * b[k]
    c = abs(dot) / math.sqrt(na * nb)
    return math.sqrt(s) + (0.0 if c > 1.0 - 1e-15 else math.acos(c))


@njit(cache=True, error_model="numpy")
def _segment_point(p, q, t, se3, out):  # pragma: no cover - compiled
    qa, qb, theta = _slerp_setup(p, q) if se3 else (out, out, -1.0)
    _interpolate(p, q, t, se3, qa, qb, theta, out)


@njit(cache=True, error_model="numpy")
def _motion_ok(q1, q2, resolution, fb, ib, clearance, certified):  # pragma: no cover - compiled
    """(valid, evaluated) of a shortcut motion, q1 checked too: ``certified`` 1 certified_check;
    2 advance_check (the dense check's verdict from fewer states); 0 q1's state check and
    then fused_check's dense motion check."""
    if certified == 1:
        ok, ev, _ = certified_check(q1, q2, resolution, fb, ib, clearance)
        return ok, ev
    if certified == 2:
        return advance_check(q1, q2, resolution, fb, ib, clearance, True)
    ok, _ = fused_check(q1, q1, resolution, fb, ib, clearance, False)
    if not ok:
        return False, 1
    ok, ev = fused_check(q1, q2, resolution, fb, ib, clearance, True)
    return ok, ev + 1


@njit(cache=True, error_model="numpy")
def _reduce_vertices(buf, count, resolution, fb, ib, clearance, counts, certified, unverified):  # pragma: no cover - compiled
    """Greedy vertex reduction: from each kept waypoint, jump to the farthest later one the
    straight motion reaches (checked: the jump's segment is verified). ``unverified[k]``
    marks segment k (buf[k] -> buf[k + 1]) as not checked as it is. Returns the new count."""
    i = 0
    while i < count - 2:
        j = count - 1
        while j > i + 1:
            ok, ev = _motion_ok(buf[i], buf[j], resolution, fb, ib, clearance, certified)
            counts[0] += 1
            counts[1] += ev
            if ok:
                break
            j -= 1
        if j > i + 1:
            gap = j - i - 1
            for k in range(j, count):
                buf[k - gap] = buf[k]
                unverified[k - gap] = unverified[k]
            unverified[i] = False
            count -= gap
        i += 1
    return count


@njit(cache=True, error_model="numpy")
def _shortcut_pass(buf, count, resolution, fb, ib, clearance, attempts, max_failures, certified, lazy, counts,
                   unverified):  # pragma: no cover - compiled
    """shortcut_path's vertex reduction, random shortcuts and vertex reduction on buf[:count]
    (room for two more waypoints per attempt). ``lazy``: the kept pieces of the two segments
    a shortcut cuts are marked unverified instead of checked. Returns the new count."""
    dof = buf.shape[1]
    se3 = _i1(ib, S_META)[M_ROBOT] == ROBOT_SE3
    count = _reduce_vertices(buf, count, resolution, fb, ib, clearance, counts, certified, unverified)
    cum = np.empty(buf.shape[0])
    pa = np.empty(dof)
    pb = np.empty(dof)
    tmp = np.empty((buf.shape[0], dof))
    tmpu = np.zeros(buf.shape[0], dtype=np.bool_)
    fails = 0
    for _ in range(attempts):
        if count < 3 or fails >= max_failures:
            break
        cum[0] = 0.0
        for i in range(1, count):
            cum[i] = cum[i - 1] + _space_distance(buf[i - 1], buf[i], se3)
        total = cum[count - 1]
        if not total > 0:
            break
        ta = np.random.random() * total
        tb = np.random.random() * total
        if ta > tb:
            ta, tb = tb, ta
        ia = 0
        while ia < count - 2 and cum[ia + 1] <= ta:
            ia += 1
        ib_ = ia
        while ib_ < count - 2 and cum[ib_ + 1] <= tb:
            ib_ += 1
        if ia == ib_:
            fails += 1
            continue
        la = cum[ia + 1] - cum[ia]
        lb = cum[ib_ + 1] - cum[ib_]
        _segment_point(buf[ia], buf[ia + 1], (ta - cum[ia]) / la if la > 0 else 0.0, se3, pa)
        _segment_point(buf[ib_], buf[ib_ + 1], (tb - cum[ib_]) / lb if lb > 0 else 0.0, se3, pb)
        old = (cum[ia + 1] - ta) + (tb - cum[ib_])
        for k in range(ia + 1, ib_):
            old += cum[k + 1] - cum[k]
        if not _space_distance(pa, pb, se3) < old * (1.0 - 1e-9):
            fails += 1
            continue
        ok, ev = _motion_ok(pa, pb, resolution, fb, ib, clearance, certified)
        counts[0] += 1
        counts[1] += ev
        if ok and not lazy:
            # the pieces kept of the two cut segments are checked again at their own states
            # (between the states checked on a segment, a point may touch within the
            # intrusion tolerance): every segment of the result passes the check
            ok, ev = _motion_ok(buf[ia], pa, resolution, fb, ib, clearance, certified)
            counts[0] += 1
            counts[1] += ev
            if ok:
                ok, ev = _motion_ok(pb, buf[ib_ + 1], resolution, fb, ib, clearance, certified)
                counts[0] += 1
                counts[1] += ev
        if not ok:
            fails += 1
            continue
        fails = 0
        # new path: buf[0..ia], pa, pb, buf[ib_+1..]; buf[ia] -> pa and pb -> buf[ib_+1] are
        # the kept pieces, pa -> pb was checked
        nt = 0
        for k in range(ia + 1):
            tmp[nt] = buf[k]
            tmpu[nt] = unverified[k]
            nt += 1
        tmpu[ia] = lazy
        tmp[nt] = pa
        tmpu[nt] = False
        nt += 1
        tmp[nt] = pb
        tmpu[nt] = lazy
        nt += 1
        for k in range(ib_ + 1, count):
            tmp[nt] = buf[k]
            tmpu[nt] = unverified[k]
            nt += 1
        for k in range(nt):
            buf[k] = tmp[k]
            unverified[k] = tmpu[k]
        count = nt
    return _reduce_vertices(buf, count, resolution, fb, ib, clearance, counts, certified, unverified)


@njit(cache=True, error_model="numpy")
def shortcut_path(path, resolution, fb, ib, clearance, seed, attempts, max_failures, certified):  # pragma: no cover - compiled
    """Shorten a valid path (m, dof) in one compiled call: greedy vertex reduction, then
    random shortcuts between two points drawn uniformly along the path's length (OMPL's
    shortcutPath: the points may lie inside segments, so corners are cut), kept when their
    straight motion passes :func:`certified_check` (``certified`` 1), the dense check's
    verdict by advance_check (2) or the dense fused_check (0), start state included, and is
    shorter, then vertex reduction again. Stops
    after ``attempts`` draws or ``max_failures`` draws in a row without gain. Deterministic
    under ``seed``.

    Every segment of the result passes that check as it is. A shortcut leaves two kept
    pieces of the segments it cuts (buf[ia] -> pa, pb -> buf[ib + 1]); most are cut again
    by later shortcuts or jumped over by the vertex reduction, so they are checked only if
    they are still in the result, at the end (on the Panda corner problems that saves about
    a third of the simplification's states: README, "Arm planning speed"). A kept piece lies
    on its checked segment, so it fails its own check only where that segment grazes the
    model within the intrusion tolerance between two of its checked states; then the whole
    shortening is done again from the same seed checking every kept piece when it is made
    (each shortcut kept only if its pieces pass), and that result is returned.

    Returns (path (m', dof), motions checked, states evaluated), the counts over all passes.
    """
    m, dof = path.shape
    buf = np.empty((m + 2 * attempts + 2, dof))
    unverified = np.zeros(buf.shape[0], dtype=np.bool_)
    counts = np.zeros(2, dtype=np.int64)
    for lazy in (True, False):
        np.random.seed(seed)
        for i in range(m):
            buf[i] = path[i]
        unverified[:] = False
        count = _shortcut_pass(buf, m, resolution, fb, ib, clearance, attempts, max_failures, certified, lazy, counts,
                               unverified)
        ok = True
        for k in range(count - 1):
            if unverified[k]:
                ok, ev = _motion_ok(buf[k], buf[k + 1], resolution, fb, ib, clearance, certified)
                counts[0] += 1
                counts[1] += ev
                if not ok:
                    break
        if ok:
            break
    return buf[:count].copy(), counts[0], counts[1]


@njit(cache=True, fastmath=False)
def spheres_min_linked(centres, radii, lk_c, lk_r, lk_start, order, kinds, starts, margins, data, lo, hi, glo, ghi,
                       gstart, gend, cap, stop_below):  # pragma: no cover - compiled
    """:func:`spheres_min` with link culling: a model group at least ``best`` from a link's
    bounding sphere (``lk_c``, ``lk_r``; it holds the spheres ``order[lk_start[l]:lk_start[l + 1]]``)
    is skipped for all of them (a sphere inside it is at least as far). The same answer: the
    minimum over every sphere and piece, or ``cap``.

    Before the links, each group is tested once against the box around all the link spheres
    (the whole robot): its largest axis gap to the group's box is a lower bound of every
    sphere's box distance, so a group it puts at least ``best`` away is skipped with six
    comparisons instead of one square root per link. On the Panda corner problems about 8
    of the 95 groups pass it per state (README, "Arm planning speed")."""
    best = cap
    rlo0, rlo1, rlo2 = BIG, BIG, BIG
    rhi0, rhi1, rhi2 = -BIG, -BIG, -BIG
    for L in range(lk_r.shape[0]):
        rlo0 = min(rlo0, lk_c[L, 0] - lk_r[L])
        rlo1 = min(rlo1, lk_c[L, 1] - lk_r[L])
        rlo2 = min(rlo2, lk_c[L, 2] - lk_r[L])
        rhi0 = max(rhi0, lk_c[L, 0] + lk_r[L])
        rhi1 = max(rhi1, lk_c[L, 1] + lk_r[L])
        rhi2 = max(rhi2, lk_c[L, 2] + lk_r[L])
    for g in range(gstart.shape[0]):
        gap = max(glo[g, 0] - rhi0, rlo0 - ghi[g, 0], glo[g, 1] - rhi1, rlo1 - ghi[g, 1], glo[g, 2] - rhi2,
                  rlo2 - ghi[g, 2])
        if gap >= best:
            continue
        for L in range(lk_r.shape[0]):
            if _aabb_far(lk_c[L], glo[g], ghi[g], lk_r[L] + best):
                continue
            for idx in range(lk_start[L], lk_start[L + 1]):
                s = order[idx]
                c = centres[s]
                r = radii[s]
                if _aabb_far(c, glo[g], ghi[g], r + best):
                    continue
                best = _group_min(c, r, gstart[g], gend[g], kinds, starts, margins, data, lo, hi, best)
                if best < stop_below:
                    return best
    return best


@njit(cache=True, fastmath=False)
def spheres_min_each(centres, radii, caps, best, lk_c, lk_r, lk_start, order, kinds, starts, margins, data, lo, hi,
                     glo, ghi, gstart, gend, stop_below):  # pragma: no cover - compiled
    """Per sphere s: ``best[s]`` = min over pieces of (signed distance - radius - margin), or
    ``caps[s]`` if none is below it, with link culling (a group is skipped for a link when
    its bounding sphere is at least the largest of its spheres' current ``best`` away).
    Returns False as soon as one drops below ``stop_below`` (``best`` then incomplete)."""
    for s in range(radii.shape[0]):
        best[s] = caps[s]
    for L in range(lk_r.shape[0]):
        for g in range(gstart.shape[0]):
            worst = -BIG
            for idx in range(lk_start[L], lk_start[L + 1]):
                worst = max(worst, best[order[idx]])
            if _aabb_far(lk_c[L], glo[g], ghi[g], lk_r[L] + worst):
                continue
            for idx in range(lk_start[L], lk_start[L + 1]):
                s = order[idx]
                c = centres[s]
                r = radii[s]
                if _aabb_far(c, glo[g], ghi[g], r + best[s]):
                    continue
                best[s] = _group_min(c, r, gstart[g], gend[g], kinds, starts, margins, data, lo, hi, best[s])
                if best[s] < stop_below:
                    return False
    return True


# ---- compiled RRT-Connect (planning.rrtc) ------------------------------------------------------

@njit(cache=True, error_model="numpy")
def _rrtc_extend(nodes, parent, counts, t, x, max_step, resolution, fb, ib, clearance, work,
                 tallies):  # pragma: no cover - compiled
    """Extend tree t toward x (RRT-Connect's EXTEND): from its nearest node, a step of at
    most ``max_step`` toward x, kept if the motion passes the dense check (advance_check's
    answer, the same verdict as fused_check). Returns (status,
    index): 0 trapped (or the tree is full), 1 advanced, 2 reached x."""
    dof = x.shape[0]
    best = -1
    bd = np.inf
    for i in range(counts[t]):
        d = 0.0
        for k in range(dof):
            e = nodes[t, i, k] - x[k]
            d += e * e
        if d < bd:
            bd = d
            best = i
    if counts[t] >= nodes.shape[1]:
        return 0, -1
    d = math.sqrt(bd)
    status = 2
    if d > max_step:
        status = 1
        f = max_step / d
        for k in range(dof):
            work[k] = nodes[t, best, k] + f * (x[k] - nodes[t, best, k])
    else:
        for k in range(dof):
            work[k] = x[k]
    # the dense check's verdict (so the same tree), from fewer evaluated states
    ok, n = advance_check(nodes[t, best], work, resolution, fb, ib, clearance, False)
    tallies[0] += 1
    tallies[1] += n
    if not ok:
        return 0, -1
    m = counts[t]
    for k in range(dof):
        nodes[t, m, k] = work[k]
    parent[t, m] = best
    counts[t] = m + 1
    return status, m


@njit(cache=True, error_model="numpy")
def rrt_connect_kernel(nodes, parent, counts, state, resolution, fb, ib, clearance, max_step,
                       iterations):  # pragma: no cover - compiled
    """Up to ``iterations`` iterations of RRT-Connect (Kuffner and LaValle 2000, as OMPL's
    RRTConnect: sample uniformly in the bounds, EXTEND the current tree toward the sample,
    CONNECT the other tree to the new node by repeated EXTEND, swap the trees) on trees held
    in ``nodes`` (2, N, dof), ``parent`` (2, N) and ``counts`` (2,) (tree 0 rooted at the
    start, tree 1 at the goal), every motion checked by fused_check at ``resolution``.

    ``state`` (int64, 6): the tree to extend next, the two meeting nodes when solved (tree
    0's, tree 1's), motions checked, states evaluated, iterations done. Numba's random
    stream is seeded by the caller (rrt_connect_seed) so a plan is reproducible. Returns 1
    when the trees met, 2 when a tree is full, 0 otherwise (call again to go on).
    """
    lo = _f1(fb, ib, S_LOWER)
    hi = _f1(fb, ib, S_UPPER)
    dof = lo.shape[0]
    x = np.empty(dof)
    target = np.empty(dof)
    work = np.empty(dof)
    tallies = np.zeros(2, dtype=np.int64)
    result = 0
    for _ in range(iterations):
        a = state[0]
        b = 1 - a
        for k in range(dof):
            x[k] = lo[k] + np.random.random() * (hi[k] - lo[k])
        state[5] += 1
        status, ia = _rrtc_extend(nodes, parent, counts, a, x, max_step, resolution, fb, ib, clearance, work, tallies)
        if status != 0:
            for k in range(dof):
                target[k] = nodes[a, ia, k]
            while True:
                sb, ib_ = _rrtc_extend(nodes, parent, counts, b, target, max_step, resolution, fb, ib, clearance, work,
                                       tallies)
                if sb != 1:
                    break
            if sb == 2:
                state[1 + a] = ia
                state[1 + b] = ib_
                result = 1
        state[0] = b
        if result == 1:
            break
        if counts[0] >= nodes.shape[1] or counts[1] >= nodes.shape[1]:
            result = 2
            break
    state[3] += tallies[0]
    state[4] += tallies[1]
    return result


@njit(cache=True)
def rrt_connect_seed(seed):  # pragma: no cover - compiled
    """Seed numba's random stream (the compiled planner's samples)."""
    np.random.seed(seed)


# ---- motion checks by per-element conservative advancement ---------------------------------------
# advance_check answers the dense motion check (fused_check with motion=True: the same states,
# the same verdict) from far fewer evaluated states. Each checked cover sphere and each
# self-collision capsule pair keeps its own lower bound of its margin (distance minus
# clearance; capsule distance minus both radii) along the motion: an evaluated state gives the
# exact margin (up to a cap), and a bound of how far the element moves between two values of
# the motion's parameter t carries it to the states around. A stretch of the motion is skipped
# when, for every element, the margins at its two ends cover the element's motion in between;
# otherwise its middle is evaluated, for the elements not yet covered only. On the Panda
# corner problems 0.5 % of the (state, sphere) pairs of valid motions lie within 5 cm of the
# model, so most spheres are covered over long stretches from few evaluated states.
#
# The spheres' motion bounds: their cumulative displacement profile, the segment bound that
# gives the dense check its state count (arm_segment_displacement_profile: the same pass and
# arithmetic, so the same n), integrated per ball. A pair's: the lever bound
# (arm_displacement_kernel's recursion, per point) of each capsule's midpoint ball (radius
# half its length) over the joints between the pair's deepest common link and the capsule:
# the joints above that link move both capsules together and leave their distance alone.
S_V_BALL = 67       # int (K,): each checked cover sphere's index in the whole sphere cover (S_D_*)
S_V_LINKS = 68      # int (2P,): the pair points' links (capsules i, j of pair p at 2p, 2p + 1)
S_V_LOCAL = 69      # float (2P, 3): their capsules' midpoints, link frame
S_V_RADII = 70      # float (2P,): half the capsules' lengths
S_V_ANC = 71        # int (2P, J): 0/1, joint j moves the point but not the pair's common link
S_V_PROF = 72       # scratch float (DISPLACEMENT_SEGMENTS_MAX + 1, Ks): cumulative displacement bounds
S_V_OUT = 73        # scratch float (2, 2P, 3): the pair points at q1 and q2
S_V_LEVER = 74      # scratch float (2P,): the pair points' displacement bounds over the motion
S_V_PARAMS = 75     # float (1,): the margin search's reach (metres)
M_ADVANCE = 6       # meta: 1 when the program has the advance check's slots
#: Margins are searched this far at most (metres; the program's S_V_PARAMS[0]): a state needs
#: them only up to what covers the stretches beside it, and far pieces are no longer skipped
#: by box tests.
ADVANCE_REACH = 0.15
_ADV_SLACK = 1e-9
_ADV_TINY = 1e-12


@numba.njit(cache=True, error_model="numpy")
def arm_segment_displacement_profile(q1, q2, ends, links, qbuf, A, c, parent, origin, jtype, axis, base, s_links,
                                     centres_local, radii, joint_links, ancestors, lever_cap, scratch, twist,
                                     prof):  # pragma: no cover - compiled
    """arm_segment_displacement_kernel (the same operations, so the same value) that also
    writes each ball's integrated bound: ``prof[s, k]`` bounds the path length of every point
    of ball k from t = 0 to t = s / m, s = 0..m. Returns (the bound, m)."""
    nj = joint_links.shape[0]
    nk = radii.shape[0]
    dvl = twist[:, 6]
    for i in range(A.shape[0]):
        s = 0.0
        if jtype[i] != 0:
            for k in range(A.shape[1]):
                s += (q2[k] - q1[k]) * A[i, k]
        dvl[i] = s
    total = 0.0
    for j in range(nj):
        total += abs(dvl[joint_links[j]])
    m = min(DISPLACEMENT_SEGMENTS_MAX, max(1, int(math.ceil(total / DISPLACEMENT_SEGMENT))))
    h = 1.0 / m
    acc = scratch[0]
    prev = scratch[1]
    cur = scratch[2]
    for k in range(nk):
        w = 0.0
        a = 0.0
        for j in range(nj):
            if not ancestors[k, j]:
                continue
            dj = abs(dvl[joint_links[j]])
            if jtype[joint_links[j]] == 2:
                a += dj * w
                continue
            below = 0.0
            for i in range(j, nj):
                if ancestors[k, i]:
                    below += abs(dvl[joint_links[i]]) * (1.0 if jtype[joint_links[i]] == 2 else lever_cap[k, i])
            a += dj * (2.0 * w * lever_cap[k, j] + below)
            w += dj
        acc[k] = a
        prof[0, k] = 0.0
    _arm_point_speeds(ends, 0, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, prev)
    worst = 0.0
    for step in range(1, m + 1):
        if step == m:
            _arm_point_speeds(ends, 1, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, cur)
        else:
            t = step * h
            for k in range(q1.shape[0]):
                qbuf[0, k] = q1[k] + t * (q2[k] - q1[k])
            arm_fk_kernel(qbuf, A, c, parent, origin, jtype, axis, base, links)
            _arm_point_speeds(links, 0, centres_local, s_links, radii, parent, jtype, axis, dvl, twist, cur)
        for k in range(nk):
            v = 0.5 * (prev[k] + cur[k] + acc[k] * h)
            worst = max(worst, v)
            prof[step, k] = prof[step - 1, k] + v * h
            prev[k] = cur[k]
    return worst, m


@njit(cache=True, error_model="numpy")
def advance_count(q1, q2, resolution, fb, ib):  # pragma: no cover - compiled
    """_motion_count's n (the same operations as _displacement, so the same n) and the
    spheres' displacement profile in S_V_PROF (rows 0..m; returns (n, m)). The link
    transforms at q1 and q2 are left in S_LINKS2 (arms)."""
    meta = _i1(ib, S_META)
    prof = _f2(fb, ib, S_V_PROF)
    if meta[M_ROBOT] != ROBOT_ARM:
        s = 0.0
        for k in range(q1.shape[0]):
            s += (q2[k] - q1[k]) * (q2[k] - q1[k])
        d = math.sqrt(s)
        prof[0, 0] = 0.0
        prof[1, 0] = d
        m = 1
    else:
        qs = _f2(fb, ib, S_Q2)
        for k in range(qs.shape[1]):
            qs[0, k] = q1[k]
            qs[1, k] = q2[k]
        links = _f4(fb, ib, S_LINKS2)
        _link_transforms(qs, fb, ib, links)
        centres = _f3(fb, ib, S_D_CENTRES)
        points_kernel(links, _i1(ib, S_D_LINKS), _f2(fb, ib, S_D_LOCAL), centres)
        A = _f2(fb, ib, S_ARM_A)
        joints = _i1(ib, S_D_JOINTS)
        dv = _f1(fb, ib, S_D_DV)
        for j in range(joints.shape[0]):
            s = 0.0
            for k in range(A.shape[1]):
                s += (q2[k] - q1[k]) * A[joints[j], k]
            dv[j] = abs(s)
        coarse = arm_displacement_kernel(links, centres, _f1(fb, ib, S_D_RADII), joints, _i1(ib, S_ARM_JTYPE),
                                         _f2(fb, ib, S_ARM_AXIS), _f1(fb, ib, S_D_REACH), _i2(ib, S_D_ANCESTORS), dv)
        fine, m = arm_segment_displacement_profile(q1, q2, links, _f4(fb, ib, S_LINKS1), _f2(fb, ib, S_Q1), A,
                                                   _f1(fb, ib, S_ARM_C), _i1(ib, S_ARM_PARENT),
                                                   _f3(fb, ib, S_ARM_ORIGIN), _i1(ib, S_ARM_JTYPE),
                                                   _f2(fb, ib, S_ARM_AXIS), _f2(fb, ib, S_BASE), _i1(ib, S_D_LINKS),
                                                   _f2(fb, ib, S_D_LOCAL), _f1(fb, ib, S_D_RADII), joints,
                                                   _i2(ib, S_D_ANCESTORS), _f2(fb, ib, S_D_CAP), _f2(fb, ib, S_D_SEG),
                                                   _f2(fb, ib, S_D_TWIST), prof)
        d = min(coarse, fine)
    n = 1
    if math.isfinite(d):
        n = max(1, int(math.ceil(d / resolution)))
    return n, m


@njit(cache=True, error_model="numpy")
def pair_levers(q1, q2, fb, ib):  # pragma: no cover - compiled
    """S_V_LEVER: per pair point, the lever bound of its path length relative to the pair's
    common link (arm_displacement_kernel's recursion over the joints of S_V_ANC, from both
    ends, the smaller), from the link transforms at q1 and q2 in S_LINKS2."""
    links = _f4(fb, ib, S_LINKS2)
    out = _f3(fb, ib, S_V_OUT)
    lever = _f1(fb, ib, S_V_LEVER)
    points_kernel(links, _i1(ib, S_V_LINKS), _f2(fb, ib, S_V_LOCAL), out)
    rad = _f1(fb, ib, S_V_RADII)
    anc = _i2(ib, S_V_ANC)
    joints = _i1(ib, S_D_JOINTS)
    jtype = _i1(ib, S_ARM_JTYPE)
    axis = _f2(fb, ib, S_ARM_AXIS)
    reach = _f1(fb, ib, S_D_REACH)
    A = _f2(fb, ib, S_ARM_A)
    dv = _f1(fb, ib, S_D_DV)
    for j in range(joints.shape[0]):
        s = 0.0
        for k in range(A.shape[1]):
            s += (q2[k] - q1[k]) * A[joints[j], k]
        dv[j] = abs(s)
    for k in range(rad.shape[0]):
        best = np.inf
        for e in range(2):
            below = 0.0
            for j in range(joints.shape[0] - 1, -1, -1):
                if not anc[k, j]:
                    continue
                li = joints[j]
                if jtype[li] == 2:
                    lev = 1.0
                else:
                    ux = links[e, li, 0, 0] * axis[li, 0] + links[e, li, 0, 1] * axis[li, 1] + links[e, li, 0, 2] * axis[li, 2]
                    uy = links[e, li, 1, 0] * axis[li, 0] + links[e, li, 1, 1] * axis[li, 1] + links[e, li, 1, 2] * axis[li, 2]
                    uz = links[e, li, 2, 0] * axis[li, 0] + links[e, li, 2, 1] * axis[li, 1] + links[e, li, 2, 2] * axis[li, 2]
                    rx = out[e, k, 0] - links[e, li, 0, 3]
                    ry = out[e, k, 1] - links[e, li, 1, 3]
                    rz = out[e, k, 2] - links[e, li, 2, 3]
                    t = rx * ux + ry * uy + rz * uz
                    d = math.sqrt(max(rx * rx + ry * ry + rz * rz - t * t, 0.0)) + rad[k]
                    lev = min(reach[li], d + below)
                below += dv[j] * lev
            best = min(best, below)
        lever[k] = best


@njit(cache=True, inline="always")
def _prof_at(prof, m, k, t):  # pragma: no cover - compiled
    """Ball k's displacement bound from t = 0 to t (S_V_PROF, piecewise linear in t)."""
    u = t * m
    s = int(u)
    if s >= m:
        return prof[m, k]
    return prof[s, k] + (prof[s + 1, k] - prof[s, k]) * (u - s)


@njit(cache=True, fastmath=False)
def _spheres_margins(centres, radii, active, best, linked, lk_c, lk_r, lk_start, order, kinds, starts, margins, data,
                     lo, hi, glo, ghi, gstart, gend, clearance):  # pragma: no cover - compiled
    """Per active sphere s: ``best[s]`` (its cap on entry) lowered to the minimum over pieces of
    (signed distance - radius - margin) where that is below it. Returns False as soon as one
    drops below ``clearance`` (the dense check's contact verdict; ``best`` then incomplete).

    A group is skipped when its box misses the box around every active sphere's search ball
    (six comparisons), then per link (``linked``: the bounding sphere of its spheres, at the
    largest search radius among its active ones), then per sphere, as spheres_min_linked."""
    b0, b1, b2 = BIG, BIG, BIG
    e0, e1, e2 = -BIG, -BIG, -BIG
    found = False
    for s in range(radii.shape[0]):
        if not active[s]:
            continue
        found = True
        e = radii[s] + best[s]
        b0 = min(b0, centres[s, 0] - e)
        b1 = min(b1, centres[s, 1] - e)
        b2 = min(b2, centres[s, 2] - e)
        e0 = max(e0, centres[s, 0] + e)
        e1 = max(e1, centres[s, 1] + e)
        e2 = max(e2, centres[s, 2] + e)
    if not found:
        return True
    for g in range(gstart.shape[0]):
        if glo[g, 0] > e0 or ghi[g, 0] < b0 or glo[g, 1] > e1 or ghi[g, 1] < b1 or glo[g, 2] > e2 or ghi[g, 2] < b2:
            continue
        if linked:
            for L in range(lk_r.shape[0]):
                worst = -BIG
                for idx in range(lk_start[L], lk_start[L + 1]):
                    s = order[idx]
                    if active[s]:
                        worst = max(worst, best[s])
                if worst == -BIG or _aabb_far(lk_c[L], glo[g], ghi[g], lk_r[L] + worst):
                    continue
                for idx in range(lk_start[L], lk_start[L + 1]):
                    s = order[idx]
                    if not active[s] or _aabb_far(centres[s], glo[g], ghi[g], radii[s] + best[s]):
                        continue
                    best[s] = _group_min(centres[s], radii[s], gstart[g], gend[g], kinds, starts, margins, data, lo,
                                         hi, best[s])
                    if best[s] < clearance:
                        return False
        else:
            for s in range(radii.shape[0]):
                if not active[s] or _aabb_far(centres[s], glo[g], ghi[g], radii[s] + best[s]):
                    continue
                best[s] = _group_min(centres[s], radii[s], gstart[g], gend[g], kinds, starts, margins, data, lo, hi,
                                     best[s])
                if best[s] < clearance:
                    return False
    return True


@njit(cache=True, inline="always")
def _link_point(links, li, local, k, out):  # pragma: no cover - compiled
    """out[0, k] = links[0, li] @ local[k] (points_kernel's arithmetic, one point)."""
    for r in range(3):
        out[0, k, r] = (links[0, li, r, 0] * local[k, 0] + links[0, li, r, 1] * local[k, 1]
                        + links[0, li, r, 2] * local[k, 2] + links[0, li, r, 3])


@njit(cache=True, error_model="numpy")
def advance_evaluate(x, row, caps, active, fb, ib, clearance):  # pragma: no cover - compiled
    """Evaluate state x for advance_check: each active element e (the checked cover spheres,
    then the self-collision capsule pairs) gets its margin in row[e], exact where it is below
    caps[e] (else a lower bound of at least caps[e]). Returns False at the first element in
    contact, with the dense check's tests (distance < clearance; capsule distance < r_i + r_j)."""
    meta = _i1(ib, S_META)
    k_obs = meta[M_X_OBSTACLE]
    links = _f4(fb, ib, S_LINKS1)
    if meta[M_ROBOT] == ROBOT_SPHERE:
        a = _f3(fb, ib, S_CV_OUTA)
        base = _f2(fb, ib, S_BASE)
        for r in range(3):
            a[0, 0, r] = x[0] * base[r, 0] + x[1] * base[r, 1] + x[2] * base[r, 2] + base[r, 3]
    else:
        qs = _f2(fb, ib, S_Q1)
        for j in range(qs.shape[1]):
            qs[0, j] = x[j]
        _link_transforms(qs, fb, ib, links)
    if meta[M_SELF]:
        sl = _i1(ib, S_SC_LINKS)
        sa = _f3(fb, ib, S_SC_OUTA)
        sb = _f3(fb, ib, S_SC_OUTB)
        sr = _f1(fb, ib, S_SC_R)
        la = _f2(fb, ib, S_SC_A)
        lb = _f2(fb, ib, S_SC_B)
        pairs = _i2(ib, S_SC_PAIRS)
        for p in range(pairs.shape[0]):
            e = k_obs + p
            if not active[e]:
                continue
            i, j = pairs[p, 0], pairs[p, 1]
            # only the capsules of the pairs evaluated here (points_kernel's arithmetic)
            _link_point(links, sl[i], la, i, sa)
            _link_point(links, sl[i], lb, i, sb)
            _link_point(links, sl[j], la, j, sa)
            _link_point(links, sl[j], lb, j, sb)
            # the balls around the segments' midpoints first: a lower bound of the margin
            mx = 0.5 * (sa[0, i, 0] + sb[0, i, 0] - sa[0, j, 0] - sb[0, j, 0])
            my = 0.5 * (sa[0, i, 1] + sb[0, i, 1] - sa[0, j, 1] - sb[0, j, 1])
            mz = 0.5 * (sa[0, i, 2] + sb[0, i, 2] - sa[0, j, 2] - sb[0, j, 2])
            v = (math.sqrt(mx * mx + my * my + mz * mz) - _half_length(la, lb, i) - _half_length(la, lb, j)
                 - sr[i] - sr[j]) * (1.0 - _ADV_SLACK) - _ADV_TINY
            if v >= caps[e]:
                row[e] = v
                continue
            d = _capsule_distance(sa, sb, 0, i, j)
            if d < sr[i] + sr[j]:
                return False
            row[e] = d - sr[i] - sr[j]
    if not meta[M_GEOMETRY]:
        for e in range(k_obs):
            row[e] = BIG
        return True
    radii = _f1(fb, ib, S_CV_R)
    a = _f3(fb, ib, S_CV_OUTA)
    sphere = meta[M_ROBOT] == ROBOT_SPHERE
    cvl = _i1(ib, S_CV_LINKS)
    cva = _f2(fb, ib, S_CV_A)
    for e in range(k_obs):
        if active[e]:
            row[e] = clearance + caps[e]
            if not sphere:
                _link_point(links, cvl[e], cva, e, a)
    kinds, starts, margins, data, lo, hi, glo, ghi, gstart, gend = _program_geometry(fb, ib)
    if meta[M_LINKED]:
        lk = _f3(fb, ib, S_LK_OUT)
        lkl = _i1(ib, S_LK_LINKS)
        lkc = _f2(fb, ib, S_LK_LOCAL)
        lks = _i1(ib, S_LK_START)
        lko = _i1(ib, S_LK_ORDER)
        for L in range(lkl.shape[0]):
            for idx in range(lks[L], lks[L + 1]):
                if active[lko[idx]]:
                    _link_point(links, lkl[L], lkc, L, lk)
                    break
        ok = _spheres_margins(a[0], radii, active[:k_obs], row[:k_obs], True, lk[0], _f1(fb, ib, S_LK_R),
                              _i1(ib, S_LK_START), _i1(ib, S_LK_ORDER), kinds, starts, margins, data, lo, hi, glo, ghi,
                              gstart, gend, clearance)
    else:
        ok = _spheres_margins(a[0], radii, active[:k_obs], row[:k_obs], False, a[0], radii, gstart, gstart, kinds,
                              starts, margins, data, lo, hi, glo, ghi, gstart, gend, clearance)
    if not ok:
        return False
    for e in range(k_obs):
        if active[e]:
            row[e] -= clearance
    return True


@njit(cache=True, error_model="numpy")
def advance_check(q1, q2, resolution, fb, ib, clearance, check_start):  # pragma: no cover - compiled
    """The dense motion check's verdict (fused_check with motion=True: the states k / n,
    k = 1..n, of the same n; valid iff every one of them is) by per-element conservative
    advancement (the comment above S_V_BALL). Returns (valid, evaluated): the states whose
    kinematics and (some) distances were computed, q1 included.

    Every dense state is either evaluated, with the dense check's own contact tests for the
    elements evaluated there, or certified for each element by a margin that exceeds the
    element's displacement bound from an evaluated state, so a motion the dense check rejects
    is rejected and one it accepts is accepted. Order: the end (before the state count's
    bound, which a motion ending in contact then never needs), the middle, q1 (for its
    margins; ``check_start`` also rejects the motion when q1 itself is invalid, else q1 is
    assumed valid, as by fused_check, and an invalid q1 only certifies nothing), then the
    middles of the stretches not yet certified, breadth-first (as bisection order). Robots or covers without the advance slots
    (M_ADVANCE 0: SE(3) bodies, capsule covers) get fused_check."""
    meta = _i1(ib, S_META)
    if not meta[M_ADVANCE]:
        if check_start:
            ok, _ = fused_check(q1, q1, resolution, fb, ib, clearance, False)
            if not ok:
                return False, 1
            ok, ev = fused_check(q1, q2, resolution, fb, ib, clearance, True)
            return ok, ev + 1
        return fused_check(q1, q2, resolution, fb, ib, clearance, True)
    # the end (t = n / n = 1, whatever n) comes first, before the state count's bound: a
    # motion ending in contact costs one evaluation
    x = _f1(fb, ib, S_QX)
    for k in range(q1.shape[0]):
        x[k] = q1[k] + 1.0 * (q2[k] - q1[k])
    if not _in_bounds(x, fb, ib):
        return False, 1
    k_obs = meta[M_X_OBSTACLE]
    npairs = _i2(ib, S_SC_PAIRS).shape[0] if meta[M_SELF] else 0
    width = k_obs + npairs
    reach = _f1(fb, ib, S_V_PARAMS)[0]
    caps = np.empty(width)
    active = np.ones(width, dtype=np.bool_)
    for e in range(width):
        caps[e] = reach
    end = np.empty(width)
    if not advance_evaluate(x, end, caps, active, fb, ib, clearance):
        return False, 1
    evaluated = 1
    n, m = advance_count(q1, q2, resolution, fb, ib)
    if n == 1 and not check_start:
        return True, 1
    prof = _f2(fb, ib, S_V_PROF)
    ball = _i1(ib, S_V_BALL)
    rows = np.empty((n + 1, width))
    rows[n] = end
    head, tail = 0, 1
    qa = np.empty(2 * n + 2, dtype=np.int64)
    qb = np.empty(2 * n + 2, dtype=np.int64)
    qa[0], qb[0] = 0, n
    if n > 1:
        # then the middle (where bisection order looks next), every element, before q1: a
        # motion blocked half way costs two evaluations
        mid = n // 2
        for k in range(q1.shape[0]):
            x[k] = q1[k] + (mid / n) * (q2[k] - q1[k])
        evaluated += 1
        if not advance_evaluate(x, rows[mid], caps, active, fb, ib, clearance):
            return False, evaluated
        qa[0], qb[0] = 0, mid
        qa[1], qb[1] = mid, n
        tail = 2
    ok = advance_evaluate(q1, rows[0], caps, active, fb, ib, clearance)
    evaluated += 1
    if not ok:
        if check_start:
            return False, evaluated
        for e in range(width):
            rows[0, e] = -BIG
    if n == 1:
        return True, evaluated
    lever = _f1(fb, ib, S_V_LEVER)
    if npairs:
        pair_levers(q1, q2, fb, ib)
    grow = 1.0 + _ADV_SLACK
    while head < tail:
        a, b = qa[head], qb[head]
        head += 1
        if b - a < 2:
            continue
        mid = (a + b) // 2
        ta, tm, tb = a / n, mid / n, b / n
        pending = False
        for e in range(width):
            if e < k_obs:
                k = ball[e]
                pm = _prof_at(prof, m, k, tm)
                da = pm - _prof_at(prof, m, k, ta)
                db = _prof_at(prof, m, k, tb) - pm
            else:
                speed = lever[2 * (e - k_obs)] + lever[2 * (e - k_obs) + 1]
                da = speed * (tm - ta)
                db = speed * (tb - tm)
            da = da * grow + _ADV_TINY
            db = db * grow + _ADV_TINY
            ma, mb = rows[a, e], rows[b, e]
            if ma + mb >= da + db:
                # covered over the whole stretch: the margin carried to the middle
                active[e] = False
                rows[mid, e] = max(ma - da, mb - db)
            else:
                active[e] = True
                pending = True
                # what covers both halves, with headroom: a margin found at the cap is stored
                # as the cap, and the halves' own tests add their rounding allowances again
                caps[e] = min(max(da - ma, db - mb) * 1.001 + 1e-9, reach)
        if not pending:
            continue
        for k in range(q1.shape[0]):
            x[k] = q1[k] + tm * (q2[k] - q1[k])
        evaluated += 1
        if not advance_evaluate(x, rows[mid], caps, active, fb, ib, clearance):
            return False, evaluated
        qa[tail], qb[tail] = a, mid
        qa[tail + 1], qb[tail + 1] = mid, b
        tail += 2
    return True, evaluated
