"""Defaults the planning library and its commands share, in a module that imports nothing:
the command parser states them in ``--help`` without importing OMPL or numba."""

#: The OMPL geometric planner of ``worldmodel plan`` and ``planning.planner.plan``.
DEFAULT_PLANNER = "RRTConnect"
#: Planning time limit, seconds.
DEFAULT_TIME_LIMIT = 5.0
#: Voxel size of an octree of the scan, metres (``--against octree``).
DEFAULT_OCTREE_RESOLUTION = 0.02
#: Who runs the planner: OMPL (the default), or the compiled RRT-Connect (planning.rrtc;
#: RRTConnect on the compiled checker, real-vector robots).
ENGINES = ("ompl", "compiled")
DEFAULT_ENGINE = "ompl"
