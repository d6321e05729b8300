"""A rigid body (box or mesh) moving in SE(3)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..kernels import ROBOT_SE3, S_BODY_RADIUS, ProgramBuilder, se3_fk_kernel
from .base import Robot
from .covers import COVER_EXCESS, MESH_VOXELS
from .shapes import Shape, readonly


class RigidBodyRobot(Robot):
    """A rigid body (box or mesh) moving in SE(3); q = (x, y, z, qw, qx, qy, qz) of the body
    frame in the frame of ``base``. Position bounds default to +-inf: use :meth:`with_bounds`."""

    def __init__(self, shape: Shape, name: str, base: np.ndarray | None = None,
                 excess: float = COVER_EXCESS, voxels: int = MESH_VOXELS) -> None:
        self.name = name
        self.dof, self.space = 7, "se3"
        self.lower, self.upper = readonly(np.full(3, -np.inf)), readonly(np.full(3, np.inf))
        self.link_names = ["body"]
        self.base = readonly(np.eye(4) if base is None else base)
        self.shapes = [shape]
        self.moving_links = readonly(np.ones(1, dtype=bool))
        self._build_covers(excess, voxels)
        # Every point of the body is within this distance of the body origin.
        self.body_radius = max(s.link_reach() for s in self.shapes)

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transform of the body; qs (B, 7) -> (B, 1, 4, 4) (quaternions normalised,
        a zero quaternion read as the identity)."""
        q = self._as_batch(qs)
        out = np.empty((len(q), 1, 4, 4))
        se3_fk_kernel(q, self.base, out)
        return out

    @staticmethod
    def _unit_quats(q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        a = np.asarray(q1, dtype=np.float64)[3:]
        b = np.asarray(q2, dtype=np.float64)[3:]
        a = a / np.linalg.norm(a)
        b = b / np.linalg.norm(b)
        return a, b, float(np.dot(a, b))

    def interpolate(self, q1: Sequence[float], q2: Sequence[float], t: float | np.ndarray) -> np.ndarray:
        """Linear in position, slerp in rotation along the shorter arc (as OMPL's SO3), the
        quaternion renormalised; (dof,) for a number ``t``, (T, dof) for ``t`` (T,).

        Nearly parallel rotations (``<qa, qb> > 1 - 1e-12``) interpolate linearly, where
        slerp's ``sin(theta)`` would divide by almost zero; the fused kernels
        (:func:`planning.kernels.fused_check`) do the same arithmetic.
        """
        a, b = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
        tt = np.asarray(t, dtype=np.float64)[..., None]
        pos = a[:3] + tt * (b[:3] - a[:3])
        qa = a[3:] / np.linalg.norm(a[3:])
        qb = b[3:] / np.linalg.norm(b[3:])
        dot = float(qa @ qb)
        if dot < 0:
            qb, dot = -qb, -dot
        if dot > 1 - 1e-12:
            rot = qa + tt * (qb - qa)
        else:
            theta = math.acos(min(dot, 1.0))
            rot = (np.sin((1 - tt) * theta) * qa + np.sin(tt * theta) * qb) / math.sin(theta)
        rot = rot / np.linalg.norm(rot, axis=-1, keepdims=True)
        return np.concatenate([pos, rot], axis=-1)

    def distance(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """OMPL's SE3StateSpace metric: ``|p2 - p1| + acos(|<quat1, quat2>|)`` (the SO3 part
        is half the rotation angle, radians, with weight 1)."""
        p = np.asarray(q2, dtype=np.float64)[:3] - np.asarray(q1, dtype=np.float64)[:3]
        _, _, dot = self._unit_quats(q1, q2)
        return float(np.linalg.norm(p)) + math.acos(min(1.0, abs(dot)))

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """``|dp| + angle * body_radius``: the translation plus the arc of the farthest point
        under slerp (constant rotation axis, total angle ``2 acos(|<quat1, quat2>|)``)."""
        p = np.asarray(q2, dtype=np.float64)[:3] - np.asarray(q1, dtype=np.float64)[:3]
        _, _, dot = self._unit_quats(q1, q2)
        angle = 2.0 * math.acos(min(1.0, abs(dot)))
        return float(np.linalg.norm(p)) + angle * self.body_radius

    def kernel_program(self) -> ProgramBuilder | None:
        """The common slots (:meth:`Robot.kernel_program`) and the body radius the
        displacement bound reads."""
        p = self._common_program(ROBOT_SE3, RigidBodyRobot)
        if p is not None:
            p.floats(S_BODY_RADIUS, [self.body_radius])
        return p
