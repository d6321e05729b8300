"""What one benchmark run measures: :class:`BenchConfig`, its defaults and the constants.

The option defaults of ``worldmodel bench`` live here once: :data:`DEFAULTS` (by option
destination) is what :class:`BenchConfig`'s fields default to, and :data:`QUICK` the
``--quick`` preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from worldmodel.errors import InputError

from ..defaults import DEFAULT_ENGINE, DEFAULT_PLANNER

#: A collision checker of one representation (``prepare``, ``collide_prepared``,
#: ``collide_batch``, ``distance``, ``validity_checker``, ``motion_valid``, ``size_stats``):
#: the ``Checker`` protocol of ``planning.collision`` once that lands.
Checker = Any  # Checker

REPRESENTATIONS = ("model", "model_fast", "model_margin", "model_bare", "raw_mesh", "octree")
FIXTURE_SCENES = ("corner", "bowl", "pipe_rack", "quadric_zoo", "mug")
#: The representation every path is re-checked against, and the baseline of the ratios.
BASELINE = "raw_mesh"
#: Where the benchmark's world model comes from: ``auto`` segments the scan (a failure is an
#: error), ``ground_truth`` fits the simulated scene's labels (scenes with ground truth only).
MODEL_SOURCES = ("auto", "ground_truth")

#: The ``worldmodel bench`` option defaults, by option destination (``args.<key>``).
DEFAULTS: dict[str, Any] = {
    "robot": "sphere:0.05",
    "planners": DEFAULT_PLANNER,
    # a single-scene bench in about 3 minutes on 2 shared cores (the Panda in the corner the longest)
    "problems": 3, "runs": 2, "time": 5.0, "queries": 500, "motions": 100,
    "seed": 0,
    "margin_k": 3.0,
    "octree_resolution": None,
    "clearance": 0.02,
    "rays": None,
    "base": None,
    "model_source": "auto",
    "units": "auto",
    "engine": DEFAULT_ENGINE,
}
#: ``--quick`` (about a minute): these options' defaults instead; explicit options still win.
QUICK: dict[str, Any] = {"problems": 2, "runs": 1, "time": 2.0, "queries": 200, "motions": 30}

DEFAULT_MARGIN_K: float = DEFAULTS["margin_k"]
DEFAULT_CLEARANCE: float = DEFAULTS["clearance"]
# Octree voxel = this many median nearest-neighbour point spacings: a voxel a little larger
# than the spacing keeps a sampled surface gap-free in the octree.
OCTREE_SPACING_FACTOR = 1.5
SPACING_SAMPLE = 20_000
# Configurations closer than this to the model (or touching it) are "near surfaces".
NEAR_BAND = 0.05
# Draws per wanted query configuration before the near/free sets are given up on.
MAX_DRAWS_PER_QUERY = 200
TIMING_PASSES = 3
# Validity queries (the planner's full per-state call) timed per representation.
VALIDITY_QUERIES = 300
# Start/goal candidates drawn per problem, and candidate pairs tried per problem.
CANDIDATES_PER_PROBLEM = 40
PAIRS_PER_PROBLEM = 30
# Workspace of a sphere or rigid-body robot: the scan's box between these percentiles.
WORKSPACE_PERCENTILES = (0.5, 99.5)
# The seed paper's corner scene (Feddema & Little 1997, section 4): points, triangles of a
# simple triangulation, polygons of the fitted model.
PAPER_CORNER = {"input_points": 48000, "raw_triangles": 96000, "model_polygons": 500}


def planner_list(spec: str) -> list[str]:
    """The planners of a comma-separated ``--planners`` value.

    Examples
    --------
    >>> planner_list("RRTConnect, RRT,")
    ['RRTConnect', 'RRT']
    """
    return [p.strip() for p in str(spec).split(",") if p.strip()]


@dataclass
class BenchConfig:
    """What one benchmark run measures (the ``worldmodel bench`` options; defaults
    :data:`DEFAULTS`).

    Attributes
    ----------
    scene : str
        A fixture name (:data:`FIXTURE_SCENES`) or a scan file.
    robot : str
        Robot spec (``sphere:R``, ``box:X,Y,Z``, ``panda``, ``urdf:PATH``).
    planners : list of str
    problems, runs : int
        Start/goal pairs, and runs of every planner on every problem and representation.
    time_limit : float, seconds
    seed : int
        Seeds the scan simulation, the fit, the problems, the query sets and OMPL.
    queries : int
        Configurations per query set (near surfaces, free space).
    margin_k : float
        Inflation of ``model_margin`` in rms of each primitive.
    octree_resolution : float or None, metres
        None: :data:`OCTREE_SPACING_FACTOR` x the scan's median point spacing.
    clearance : float, metres
        Starts and goals keep at least this distance from every representation.
    rays : int or None
        Fixture scenes only: scan with about this many rays (fast tests).
    base : list of float or None
        Robot base pose (arms default to the scene's ``robot_base``).
    motions : int
        Straight motions timed through every representation's motion validator (for an
        arm the largest part of the collision timing).
    model_source : str
        One of :data:`MODEL_SOURCES`.
    engine : str
        Who plans on the compiled checkers (``model_fast``, ``model_margin``, ``model_bare``):
        ``ompl`` or ``compiled`` (:func:`planning.planner.plan`); the FCL representations
        always plan with OMPL.
    units : str
        Length unit of a scan-file scene (``auto``, ``m``, ``cm``, ``mm``; see
        :func:`worldmodel.units.load_scan_in_metres`); fixture scenes are in metres.

    Examples
    --------
    >>> c = BenchConfig(scene="bowl", model_source="ground_truth")
    >>> (c.problems, c.runs, c.time_limit, c.planners)
    (3, 2, 5.0, ['RRTConnect'])
    >>> c.check()
    """

    scene: str = "corner"
    robot: str = DEFAULTS["robot"]
    planners: list[str] = field(default_factory=lambda: planner_list(DEFAULTS["planners"]))
    problems: int = DEFAULTS["problems"]
    runs: int = DEFAULTS["runs"]
    time_limit: float = DEFAULTS["time"]
    seed: int = DEFAULTS["seed"]
    queries: int = DEFAULTS["queries"]
    margin_k: float = DEFAULTS["margin_k"]
    octree_resolution: float | None = DEFAULTS["octree_resolution"]
    clearance: float = DEFAULTS["clearance"]
    rays: int | None = DEFAULTS["rays"]
    base: list[float] | None = DEFAULTS["base"]
    motions: int = DEFAULTS["motions"]
    model_source: str = DEFAULTS["model_source"]
    units: str = DEFAULTS["units"]
    engine: str = DEFAULTS["engine"]

    def check(self) -> None:
        """Raise :class:`~worldmodel.errors.InputError` naming the first bad option."""
        from planning.planner import PLANNERS, check_engine

        for p in self.planners:
            if p not in PLANNERS:
                raise InputError(f"unknown planner {p!r} (available: {', '.join(sorted(PLANNERS))})")
        if not self.planners:
            raise InputError("--planners: give at least one planner")
        for p in self.planners:
            check_engine(self.engine, p)
        for name in ("problems", "runs", "queries", "motions"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"--{name} must be at least 1, got {getattr(self, name)}")
        if not (math.isfinite(self.time_limit) and self.time_limit > 0):
            raise InputError(f"--time must be positive, got {self.time_limit}")
        if not (math.isfinite(self.margin_k) and self.margin_k >= 0):
            raise InputError(f"--margin-k must be a non-negative number of rms, got {self.margin_k}")
        if self.octree_resolution is not None and not (math.isfinite(self.octree_resolution)
                                                        and self.octree_resolution > 0):
            raise InputError(f"--octree-resolution must be positive, got {self.octree_resolution}")
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise InputError(f"--clearance must be >= 0, got {self.clearance}")
        if self.rays is not None and self.rays < 1:
            raise InputError(f"--rays must be positive, got {self.rays}")
        from worldmodel.units import UNIT_CHOICES

        if self.units not in UNIT_CHOICES:
            raise InputError(f"--units must be one of {', '.join(UNIT_CHOICES)}, got {self.units!r}")
        if self.model_source not in MODEL_SOURCES:
            raise InputError(f"--model-source must be one of {', '.join(MODEL_SOURCES)}, got {self.model_source!r}")

