"""A ball translating in R^3."""

from __future__ import annotations

import math

import numpy as np

from ..kernels import ROBOT_SPHERE, ProgramBuilder
from .base import Robot
from .shapes import Shape, readonly


class SphereRobot(Robot):
    """A ball of radius ``radius`` translating in R^3; q = (x, y, z) of its centre, in the
    frame of ``base``. Bounds default to +-inf: set them with :meth:`with_bounds`."""

    def __init__(self, radius: float, base: np.ndarray | None = None, name: str | None = None) -> None:
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"sphere robot radius must be positive and finite, got {radius}")
        self.name = name or f"sphere:{radius:g}"
        self.radius = float(radius)
        self.dof, self.space = 3, "realvector"
        self.lower, self.upper = readonly(np.full(3, -np.inf)), readonly(np.full(3, np.inf))
        self.link_names = ["body"]
        self.base = readonly(np.eye(4) if base is None else base)
        self.shapes = [Shape("sphere", 0, np.eye(4), radius=radius)]
        self.moving_links = readonly(np.ones(1, dtype=bool))
        self._build_covers()

    def link_transforms_batch(self, qs: np.ndarray) -> np.ndarray:
        """World transform of the ball's centre frame; qs (B, 3) -> (B, 1, 4, 4)."""
        q = self._as_batch(qs)
        out = np.empty((len(q), 1, 4, 4))
        out[:, 0] = self.base
        out[:, 0, :3, 3] = q @ self.base[:3, :3].T + self.base[:3, 3]
        return out

    def max_displacement(self, q1: np.ndarray, q2: np.ndarray) -> float:
        """Every point translates with the centre: the Euclidean distance (in the base
        frame, which ``base`` maps rigidly)."""
        return self.distance(q1, q2)

    def kernel_program(self) -> ProgramBuilder | None:
        """The common slots only (:meth:`Robot.kernel_program`): the compiled kinematics
        of a ball is its translation."""
        return self._common_program(ROBOT_SPHERE, SphereRobot)
