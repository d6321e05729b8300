"""Robots for planning: a sphere in R^3, a rigid body in SE(3), a serial arm from URDF.

This package owns the robots' collision shapes and their conservative covers (spheres,
capsules), the three robot types with batched forward kinematics (compiled, in
:mod:`planning.kernels`), self-collision, the metric, interpolation and displacement bound
the planner needs, each type's part of a fused-kernel program (``robot.kernel_program()``),
the URDF reader and :func:`make_robot` for command-line specs. It may import
:mod:`worldmodel` (errors) and :mod:`planning.kernels` (the bundled Panda lies in ``data/``),
never ``fixtures``, the collision layer, the planner or the commands: :mod:`planning.collision` reads a
robot only through its ``RobotLike`` protocol.
"""

from .arm import ALWAYS_FRACTION, SELF_COLLISION_SAMPLES, SELF_COLLISION_SEED, ArmRobot
from .base import Robot
from .covers import COVER_EXCESS, MESH_VOXELS, shape_covers
from .rigid import RigidBodyRobot
from .shapes import (
    SHAPE_KINDS,
    Shape,
    load_mesh,
    point_segment_distances,
    pose_matrix,
    rpy_matrix,
    winding_numbers,
)
from .specs import PANDA_DEFAULT_OPENING, PANDA_FINGER_JOINT, PANDA_READY, make_robot
from .sphere import SphereRobot
from .urdf import UrdfChain, parse_urdf

__all__ = [
    "ALWAYS_FRACTION", "COVER_EXCESS", "MESH_VOXELS", "PANDA_DEFAULT_OPENING", "PANDA_FINGER_JOINT", "PANDA_READY",
    "SELF_COLLISION_SAMPLES", "SELF_COLLISION_SEED", "SHAPE_KINDS", "ArmRobot", "RigidBodyRobot", "Robot", "Shape",
    "SphereRobot", "UrdfChain", "load_mesh", "make_robot", "parse_urdf", "point_segment_distances", "pose_matrix",
    "rpy_matrix", "shape_covers", "winding_numbers",
]
