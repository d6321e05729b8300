"""The collision layer: every way the planning layer asks "does the robot touch the world?".

This package owns the written interfaces (:class:`Checker`, :class:`RobotLike` and the two
small ones the dense re-check needs, in :mod:`.protocol`), the floor all checkers share
(robot-state helpers and the mounted-link filter, :mod:`.robotstate`; motion discretisation,
:mod:`.motion`; FCL geometry, :mod:`.fclgeometry`), the FCL scenes of the model and the raw
mesh (:mod:`.scene`) and of an occupancy octree (:mod:`.octree`), the compiled closed-form
checker (:mod:`.fast`), the indexed raw-scan re-check (:mod:`.rawscan`) and the benchmark's
screened raw mesh and ground-truth scene (:mod:`.screened`). It may import
:mod:`worldmodel` (pieces, primitives, errors), :mod:`planning.kernels` and
:mod:`planning.defaults`, never
:mod:`planning.robots`, the planner, the benchmark, the previews or a command module: a
robot is read only through :class:`RobotLike`.
"""

from .fast import FastChecker
from .motion import bisection_order, motion_parameters
from .octree import octomap_binary, octree_keys, octree_scene
from .protocol import (
    BatchCollider,
    Checker,
    LocalizingChecker,
    RobotLike,
    ShapeLike,
    Validity,
)
from .rawscan import RawScanChecker
from .robotstate import (
    has_self_collision,
    ignored_links,
    moving_links,
    state_array,
    within_bounds,
)
from .scene import CollisionScene, model_scene, raw_mesh_scene

__all__ = [
    "BatchCollider", "Checker", "CollisionScene", "FastChecker", "LocalizingChecker", "RawScanChecker", "RobotLike",
    "ShapeLike", "Validity", "bisection_order", "has_self_collision", "ignored_links", "model_scene",
    "motion_parameters", "moving_links", "octomap_binary", "octree_keys", "octree_scene", "raw_mesh_scene",
    "state_array", "within_bounds",
]
