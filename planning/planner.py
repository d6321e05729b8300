"""OMPL set-up: planners by name, state spaces from robots, motion validation by robot motion.

Any :class:`~planning.collision.protocol.Checker` plans (it is asked for
``validity_checker(robot, clearance)`` and ``motion_valid(robot, q1, q2, resolution,
clearance)``): a :class:`~planning.collision.scene.CollisionScene` (model, raw mesh, octree)
or a :class:`~planning.collision.fast.FastChecker`.

Motion validation. OMPL's default checks a motion at states 1 % of the space's extent apart
(about 6 cm in a 4 m room), so a path may clip an obstacle between two checked states. Here
the motion validator is a Python ``ob.MotionValidator`` that checks every motion at states
so close that no point of the robot moves more than ``resolution`` metres between two of
them (``robot.max_displacement``). The default resolution comes from the robot's size and
the clearance it must keep:

- with ``clearance > 0`` every checked state keeps that distance, and states are at most
  ``clearance`` of robot motion apart, so the whole motion is collision-free;
- otherwise, a robot feature of radius ``r`` (``robot.characteristic_length``, the
  smallest radius of its capsule cover) moving ``d`` between two collision-free states can
  cut into an obstacle edge by at most ``r - sqrt(r^2 - d^2 / 4)``; the resolution keeps
  that below ``intrusion`` (0.5 mm by default): ``d = 2 sqrt(2 r delta - delta^2)``.

Advance motion checks (the compiled checker, :class:`~planning.collision.fast.FastChecker`,
with a sphere cover on an arm or a ball: ``motion_check="auto"``). Each motion gets the dense
check's verdict at the dense check's states (so the same plans, and the guarantee above), from
few evaluated states
(:meth:`~planning.collision.fast.FastChecker.advance_motion_valid`, per-element conservative
advancement): every cover sphere and self-collision capsule pair carries a lower bound of its
margin from the states evaluated for it along a bound of its own motion, and a stretch of the
motion is skipped once every element's margins at its ends cover its motion in between. On the
Panda corner problems it evaluates about 1 of 13 of the dense states of valid motions (README,
"Arm planning speed"). ``motion_check="dense"`` evaluates every state.

Certified motion checks and compiled simplification (the compiled checker,
:class:`~planning.collision.fast.FastChecker`, only). ``motion_check="certified"`` answers
each motion with :meth:`~planning.collision.fast.FastChecker.certified_motion_valid`: the same
states as the dense check above (so the same guarantee), each either evaluated or certified
free by an evaluated state's clearance and a bound of how far the robot's cover moves in
between (conservative advancement). It evaluates about a third fewer states on the Panda
corner problems, but each evaluation needs distances (up to 5 cm) where the dense check only
needs a contact test that box tests mostly settle, so it is slower there (one margin per
state for all elements: the advance check keeps one per element instead). ``simplifier="compiled"`` (``auto``'s choice
on the fast checker) shortens the solution in one compiled call
(:meth:`~planning.collision.fast.FastChecker.shortcut`: vertex reduction and random shortcuts,
every new segment checked as the planner checks motions, seeded from OMPL's stream) instead
of OMPL's ``simplifySolution``, which calls back into Python once per motion (its motions
checked as the planner's: by the advance check under ``auto``). Other checkers keep the dense
check and OMPL's simplification.

State conversion. OMPL hands the callbacks its states; they are copied into numpy buffers
with one ``serialize`` call each (:func:`state_reader`) and passed to the checker as they are,
which takes a (dof,) float64 array without conversion.

Seeds: OMPL lets the global seed be set once per process, before any sampling
(``ou.RNG.setSeed``); :func:`seed_ompl` does that on the first plan and leaves later
plans of the same process on the same seeded stream, so a fixed sequence of plans in a fresh
process is reproducible (one ``worldmodel plan`` run is fully determined by its seed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from worldmodel.errors import InputError

from .collision.protocol import Checker, RobotLike
from .defaults import DEFAULT_ENGINE, DEFAULT_PLANNER, DEFAULT_TIME_LIMIT, ENGINES

_CANDIDATES = ("RRTConnect", "RRT", "RRTstar", "PRM", "PRMstar", "BITstar", "KPIECE1", "BKPIECE1",
               "LBKPIECE1", "EST", "BiEST", "SBL", "LazyPRM", "LazyPRMstar", "InformedRRTstar",
               "SORRTstar", "AORRTC", "FMT", "BFMT", "TRRT", "LazyRRT", "ABITstar", "AITstar", "EITstar")
DEFAULT_INTRUSION = 5e-4
# Time given to path simplification, as a fraction of the planning time limit.
SIMPLIFY_FRACTION = 0.2


MOTION_CHECKS = ("auto", "advance", "certified", "dense")
SIMPLIFIERS = ("auto", "compiled", "ompl")
# Compiled shortcutting: random shortcut draws, and draws in a row without gain before it stops.
SHORTCUT_ATTEMPTS = 60
SHORTCUT_MAX_FAILURES = 12
# The compiled engine's (planning.rrtc): fewer draws. On the corner sphere problems its
# simplification then takes a third of the time for paths 0.1 % longer (README, "Arm planning
# speed"); the OMPL engine keeps the draws above (paths of the Panda about 4 % shorter).
COMPILED_SHORTCUT_ATTEMPTS = 30
COMPILED_SHORTCUT_MAX_FAILURES = 8

#: Planner name -> ``ompl.geometric`` class, for the planners these bindings offer.
PLANNERS: dict[str, Any] = {name: getattr(og, name) for name in _CANDIDATES if hasattr(og, name)}

_SEEDED: list[int] = []
# nanobind passes ``void *`` as a capsule of this name (the bytes stay alive with the module)
_NB_VOID_CAPSULE = b"nb_handle"
# OMPL serialises an SE(3) state as x, y, z, qx, qy, qz, qw: these indices reorder it to
# the robots' x, y, z, qw, qx, qy, qz
_OMPL_SE3_ORDER = np.array([0, 1, 2, 6, 3, 4, 5])


# OMPL's log level for this process: quiet unless asked (set_ompl_log); OMPL's own
# default prints every planner's progress and warnings on stderr.
_LOG_LEVEL = [ou.LOG_NONE]


def set_ompl_log(verbose: bool) -> None:
    """Show OMPL's own log (``LOG_INFO``) or silence it (the default: the commands say
    in their own words what went wrong)."""
    _LOG_LEVEL[0] = ou.LOG_INFO if verbose else ou.LOG_NONE
    ou.setLogLevel(_LOG_LEVEL[0])


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's global generator if this process has not sampled yet; True if it took."""
    ou.setLogLevel(_LOG_LEVEL[0])
    if _SEEDED:
        return _SEEDED[0] == int(seed)
    # OMPL rejects seed 0; seeds are shifted by one so that every int maps to a valid one
    ou.RNG.setSeed((int(seed) & 0x3FFFFFFF) + 1)
    _SEEDED.append(int(seed))
    return True


#: Seeds of OMPL's generator that one plan's stream may use before the next run's starts.
STREAM_STRIDE = 64


def restart_ompl_stream(seed: int, run: int = 0) -> bool:
    """Start OMPL's seed stream afresh for one plan: the plan is then the same whatever the
    process planned before (a benchmark's plans on any worker, in any order).

    OMPL seeds every generator it creates from one global stream that can be seeded only
    once per process, but re-seeding with that seed restarts the stream (OMPL logs an error,
    silenced here). ``run`` skips ``run * STREAM_STRIDE`` seeds, so the repeated runs of a
    problem differ. Returns False when this process was first seeded with another seed
    (then the plan is not reproducible from ``seed``).

    Examples
    --------
    >>> reproducible = restart_ompl_stream(0)  # False if an earlier caller seeded OMPL otherwise
    >>> a = ou.RNG().uniform01()
    >>> _ = restart_ompl_stream(0)
    >>> (a == ou.RNG().uniform01()) == reproducible
    True
    """
    if not seed_ompl(seed):
        return False
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed((int(_SEEDED[0]) & 0x3FFFFFFF) + 1)
    finally:
        ou.setLogLevel(ou.LOG_WARN)
    for _ in range(int(run) * STREAM_STRIDE):
        ou.RNG()  # each new generator draws the stream's next seed
    return True


def default_resolution(robot: RobotLike, clearance: float = 0.0, intrusion: float = DEFAULT_INTRUSION) -> float:
    """Robot motion (metres) allowed between two checked states of a motion (module doc).

    Raises ValueError for a robot without a characteristic length and no clearance.
    """
    r = float(robot.characteristic_length or 0.0)
    d = math.inf
    if clearance > 0:
        d = float(clearance)
    if r > 0:
        delta = min(float(intrusion), r)
        d = min(d, 2.0 * math.sqrt(max(2 * r * delta - delta * delta, 0.0)))
    if not math.isfinite(d) or d <= 0:
        raise ValueError(f"robot {robot.name}: cannot derive a motion-check resolution; give one")
    return d


@dataclass
class PlanResult:
    """The outcome of :func:`plan`.

    Attributes
    ----------
    solved : bool
        OMPL found a path (exact, or approximate: ending near the goal).
    exact : bool
        The path reaches the goal.
    states : list of list of float
        Waypoints (after simplification), in the robot's configuration space.
    seconds : float
        Wall time of planning plus simplification.
    validity_checks : int
        States checked: one per state-validity call plus every state of every checked
        motion.
    planner : str
    path_length : float
        Length in OMPL's metric of the configuration space (0 when not solved).
    status : str
        OMPL's planner status ("Exact solution", "Invalid goal state", ...).
    motion_checks : int
        Motions checked by the motion validator.
    resolution : float
        Robot motion (metres) between checked states of a motion.
    plan_seconds, simplify_seconds : float
    """

    solved: bool
    exact: bool
    states: list[list[float]]
    seconds: float
    validity_checks: int
    planner: str
    path_length: float
    status: str = ""
    motion_checks: int = 0
    resolution: float = 0.0
    plan_seconds: float = 0.0
    simplify_seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def state_space(robot: RobotLike) -> ob.StateSpace:
    """OMPL's state space of ``robot`` (real vector, or SE(3) with position bounds), with
    its bounds. Raises ValueError for infinite bounds."""
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"robot {robot.name}: planning needs finite bounds (give them with with_bounds)")
    if robot.space == "se3":
        space = ob.SE3StateSpace()
        bounds = ob.RealVectorBounds(3)
    else:
        space = ob.RealVectorStateSpace(int(robot.dof))
        bounds = ob.RealVectorBounds(int(robot.dof))
    for i, (a, b) in enumerate(zip(lo, hi)):
        bounds.setLow(i, float(a))
        bounds.setHigh(i, float(b))
    space.setBounds(bounds)
    return space


def _element_reader(robot: RobotLike) -> Callable[[Any], np.ndarray]:
    dof = int(robot.dof)
    if robot.space == "se3":
        def read(s) -> np.ndarray:
            r = s.rotation()
            return np.array([s.getX(), s.getY(), s.getZ(), r.w, r.x, r.y, r.z])
    else:
        rng = range(dof)

        def read(s) -> np.ndarray:
            return np.array([s[i] for i in rng])
    return read


def state_reader(robot: RobotLike, space: ob.StateSpace) -> Callable[[Any], np.ndarray]:
    """A function ``state -> (dof,) float64 array`` for the planner's callbacks.

    ``space.serialize`` copies a state's values into memory in one call (OMPL's own
    layout: the real vector; for SE(3) x, y, z then the quaternion as x, y, z, w), here a
    numpy buffer behind a capsule, which costs a fraction of reading the values one by one
    through the bindings. The returned array is that same buffer on every call (copy it to
    keep it). Bindings that do not take the capsule fall back to element reads.
    """
    dof = int(robot.dof)
    se3 = robot.space == "se3"
    raw = np.zeros(dof)
    slow = _element_reader(robot)
    try:
        capsule = _capsule(raw)
        probe = space.allocState()
        values = np.array([0.5, -1.5, 2.5, 0.5, 0.5, -0.5, 0.5] if se3 else np.arange(1.0, dof + 1.0))
        write_state(robot, probe, values)
        space.serialize(capsule, probe)
        layout_ok = np.array_equal(raw[_OMPL_SE3_ORDER] if se3 else raw, values)
    except (TypeError, ValueError, AttributeError, OSError):
        layout_ok = False
    if not layout_ok:
        return slow
    serialize = space.serialize
    if not se3:
        def read(s) -> np.ndarray:
            serialize(capsule, s)
            return raw
        return read
    out = np.zeros(dof)
    take, order = np.take, _OMPL_SE3_ORDER

    def read_se3(s) -> np.ndarray:
        serialize(capsule, s)
        return take(raw, order, out=out)

    return read_se3


def _capsule(buffer: np.ndarray):
    """A PyCapsule holding the address of ``buffer`` under nanobind's name for ``void *``
    arguments (the caller keeps ``buffer`` alive)."""
    import ctypes

    new = ctypes.pythonapi.PyCapsule_New
    new.restype = ctypes.py_object
    new.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
    return new(buffer.ctypes.data, _NB_VOID_CAPSULE, None)


def write_state(robot: RobotLike, s: Any, q: np.ndarray) -> None:
    """Write configuration ``q`` (dof,) into OMPL state ``s`` of :func:`state_space`."""
    if robot.space == "se3":
        s.setXYZ(float(q[0]), float(q[1]), float(q[2]))
        r = s.rotation()
        r.w, r.x, r.y, r.z = (float(v) for v in q[3:7])
    else:
        for i, v in enumerate(q):
            s[i] = float(v)


def _configuration(robot: RobotLike, q: Sequence[float], what: str) -> np.ndarray:
    a = robot.check_configuration(q, what)
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    x = a[: len(lo)]
    if np.any(x < lo) or np.any(x > hi):
        raise InputError(f"{what} {a.tolist()} is outside the robot's bounds {lo.tolist()} .. {hi.tolist()}")
    return a


def plan(robot: RobotLike, checker: Checker, start: Sequence[float], goal: Sequence[float], planner: str = DEFAULT_PLANNER,
         time_limit: float = DEFAULT_TIME_LIMIT, seed: int = 0, simplify: bool = True, clearance: float = 0.0,
         resolution: float | None = None, intrusion: float = DEFAULT_INTRUSION, motion_check: str = "auto",
         simplifier: str = "auto", engine: str = DEFAULT_ENGINE) -> PlanResult:
    """Plan a collision-free motion with OMPL.

    Parameters
    ----------
    robot : RobotLike
        With finite bounds (``with_bounds`` for sphere and rigid-body robots).
    checker : Checker
        A :class:`~planning.collision.scene.CollisionScene` or
        :class:`~planning.collision.fast.FastChecker`.
    start, goal : (dof,) float
        Configurations (SE(3): x, y, z, qw, qx, qy, qz).
    planner : str
        A key of :data:`PLANNERS`.
    time_limit : float, seconds
        For planning; simplification gets a further ``SIMPLIFY_FRACTION`` of it.
    seed : int
        OMPL's seed (see the module doc on OMPL's once-per-process seeding).
    simplify : bool
        Shorten the path: compiled shortcutting on the fast checker, else OMPL's
        ``simplifySolution`` (shortcuts and smoothing; see ``simplifier``).
    clearance : float, metres
        Distance every checked state keeps from obstacles (0: contact-free only).
    resolution : float, metres, optional
        Robot motion between checked states of a motion; default
        :func:`default_resolution`.
    intrusion : float, metres
        Tolerated cut into an obstacle edge between checked states (for the default
        resolution).
    motion_check : {"auto", "advance", "certified", "dense"}
        How motions are checked (module doc): ``auto`` is ``advance`` where the checker offers
        it (the dense check's verdicts from fewer evaluated states), else ``dense``;
        ``advance`` and ``certified`` need a :class:`~planning.collision.fast.FastChecker`.
    simplifier : {"auto", "compiled", "ompl"}
        ``auto``: compiled shortcutting where the checker offers it, else OMPL's
        ``simplifySolution``.
    engine : {"ompl", "compiled"}
        ``compiled``: :func:`planning.rrtc.rrt_connect`, RRT-Connect in one compiled loop
        (planner ``RRTConnect``, a :class:`~planning.collision.fast.FastChecker`, a
        real-vector robot, dense motion checks), then the compiled shortcutting; no Python
        call per state. Same guarantee; its own random stream, seeded from OMPL's.

    Returns
    -------
    PlanResult

    Raises
    ------
    InputError
        Unknown planner, bad time limit, clearance or resolution, a start or goal of the
        wrong size or outside the bounds.
    ValueError
        Infinite bounds (the caller sets them).

    Examples
    --------
    A ball of radius 0.1 m goes round a 1 m wide wall between it and the goal:

    >>> import numpy as np
    >>> from worldmodel.model import WorldModel
    >>> from worldmodel.primitives import Box
    >>> from planning.collision import FastChecker
    >>> from planning.robots import make_robot
    >>> wall = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]), size=np.array([0.2, 1.0, 1.0]))
    >>> ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
    >>> result = plan(ball, FastChecker(WorldModel([wall])), [-0.5, 0, 0.5], [0.5, 0, 0.5], time_limit=1.0, seed=0)
    >>> result.exact, result.path_length > 1.0  # longer than the 1 m straight line through the wall
    (True, True)
    """
    if planner not in PLANNERS:
        raise InputError(f"unknown planner {planner!r} (available: {', '.join(sorted(PLANNERS))})")
    if not (math.isfinite(time_limit) and time_limit > 0):
        raise InputError(f"time limit must be positive, got {time_limit}")
    if not (math.isfinite(clearance) and clearance >= 0):
        raise InputError(f"clearance must be >= 0, got {clearance}")
    q_start = _configuration(robot, start, "start")
    q_goal = _configuration(robot, goal, "goal")
    res = default_resolution(robot, clearance, intrusion) if resolution is None else float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise InputError(f"resolution must be positive, got {resolution}")
    if motion_check not in MOTION_CHECKS:
        raise InputError(f"unknown motion check {motion_check!r} (one of {', '.join(MOTION_CHECKS)})")
    if simplifier not in SIMPLIFIERS:
        raise InputError(f"unknown simplifier {simplifier!r} (one of {', '.join(SIMPLIFIERS)})")
    check_engine(engine, planner)

    seed_ompl(seed)
    space = state_space(robot)
    si = ob.SpaceInformation(space)
    read, read_a, read_b = (state_reader(robot, space) for _ in range(3))
    valid_q = checker.validity_checker(robot, clearance)
    motion_valid = checker.motion_valid
    certified = getattr(checker, "certified_motion_valid", None)
    shortcut = getattr(checker, "shortcut", None)
    advance = getattr(checker, "advance_motion_valid", None)
    use_certified = motion_check == "certified" and certified is not None and \
        certified(robot, q_start, q_start, res, clearance) is not None
    use_advance = motion_check in ("auto", "advance") and advance is not None and \
        advance(robot, q_start, q_start, res, clearance) is not None
    if use_certified:
        motion_valid = certified  # the certified check replaces the dense one
    elif use_advance:
        motion_valid = advance  # the dense check's verdict, from fewer states
    elif motion_check in ("certified", "advance"):
        raise InputError(f"checker {getattr(checker, 'name', checker)!r} has no {motion_check} motion check for robot "
                         f"{robot.name}")
    compiled_simplify = simplifier != "ompl" and shortcut is not None and \
        shortcut(robot, np.stack([q_start, q_start]), res, clearance) is not None
    if simplifier == "compiled" and not compiled_simplify:
        raise InputError(f"checker {getattr(checker, 'name', checker)!r} has no compiled simplifier for robot "
                         f"{robot.name}")
    # the first queries build the checker's per-robot state (FCL bodies, ignored links,
    # programs, numba dispatch): do them before the clock starts
    start_ok = bool(valid_q(q_start))
    motion_valid(robot, q_start, q_start, res, clearance)
    if not start_ok or not valid_q(q_goal):
        # OMPL would report the invalid start at once but keep sampling for an invalid goal
        # until the time limit: answer both at once, with OMPL's status texts
        return PlanResult(solved=False, exact=False, states=[], seconds=0.0, validity_checks=2 if start_ok else 1,
                          planner=planner, path_length=0.0,
                          status="Invalid start" if not start_ok else "Invalid goal", resolution=res)
    if engine == "compiled":
        return _plan_compiled(robot, checker, q_start, q_goal, planner, time_limit, simplify, clearance, res,
                              motion_check, simplifier, shortcut)
    counts = {"states": 0, "motions": 0}

    def is_valid(state) -> bool:
        counts["states"] += 1
        return bool(valid_q(read(state)))

    class _MotionValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
            ok, n = motion_valid(robot, read_a(s1), read_b(s2), res, clearance)
            counts["motions"] += 1
            counts["states"] += int(n)
            return bool(ok)

    si.setStateValidityChecker(is_valid)
    validator = _MotionValidator(si)
    si.setMotionValidator(validator)
    si.setup()
    ss = og.SimpleSetup(si)
    s0, s1 = space.allocState(), space.allocState()
    write_state(robot, s0, q_start)
    write_state(robot, s1, q_goal)
    ss.setStartAndGoalStates(s0, s1)
    ss.setPlanner(PLANNERS[planner](si))

    t0 = time.perf_counter()
    status = ss.solve(float(time_limit))
    t1 = time.perf_counter()
    status_text = status.asString() if hasattr(status, "asString") else str(status)
    solved = bool(status) and ss.haveSolutionPath()
    exact = bool(solved and ss.haveExactSolutionPath())
    states: list[list[float]] = []
    length = 0.0
    path = None
    if solved:
        # a straight two-state path has nothing to shortcut
        path = ss.getSolutionPath()
        if simplify and exact and path.getStateCount() > 2:
            if compiled_simplify:
                raw = np.array([read(path.getState(i)).copy() for i in range(path.getStateCount())])
                # the shortcut's seed comes from OMPL's stream: reproducible with the plan
                out, n_motions, n_states = shortcut(robot, raw, res, clearance, seed=ou.RNG().uniformInt(0, 2**30),
                                                    attempts=SHORTCUT_ATTEMPTS, max_failures=SHORTCUT_MAX_FAILURES,
                                                    certified=use_certified, advance=use_advance)
                counts["motions"] += n_motions
                counts["states"] += n_states
                path = og.PathGeometric(si)
                st = space.allocState()
                for q in out:
                    write_state(robot, st, q)
                    path.append(st)
            else:
                ss.simplifySolution(float(time_limit) * SIMPLIFY_FRACTION)
                path = ss.getSolutionPath()
        states = [read(path.getState(i)).tolist() for i in range(path.getStateCount())]
        length = float(path.length())
    t2 = time.perf_counter()
    result = PlanResult(solved=solved, exact=exact, states=states, seconds=t2 - t0,
                        validity_checks=counts["states"], planner=planner, path_length=length,
                        status=status_text, motion_checks=counts["motions"], resolution=res,
                        plan_seconds=t1 - t0, simplify_seconds=t2 - t1)
    # release OMPL objects (and the Python validator they hold) before returning
    del ss, validator, path, si
    return result


def check_engine(engine: str, planner: str) -> None:
    """Raise :class:`~worldmodel.errors.InputError` unless ``planner`` can run on ``engine``
    (the compiled engine is RRT-Connect only).

    Examples
    --------
    >>> check_engine("compiled", "RRTConnect")
    >>> check_engine("compiled", "PRM")
    Traceback (most recent call last):
    ...
    worldmodel.errors.InputError: the compiled engine plans with RRTConnect only, not 'PRM'
    """
    if engine not in ENGINES:
        raise InputError(f"unknown engine {engine!r} (one of {', '.join(ENGINES)})")
    if engine == "compiled" and planner != "RRTConnect":
        raise InputError(f"the compiled engine plans with RRTConnect only, not {planner!r}")


def _plan_compiled(robot: RobotLike, checker: Checker, q_start: np.ndarray, q_goal: np.ndarray, planner: str,
                   time_limit: float, simplify: bool, clearance: float, res: float, motion_check: str,
                   simplifier: str, shortcut: Any) -> PlanResult:
    """plan(..., engine="compiled"): the compiled RRT-Connect, then compiled shortcutting."""
    from . import rrtc

    name = getattr(checker, "name", checker)
    if motion_check == "certified" or simplifier == "ompl":
        raise InputError("the compiled engine uses the dense check's verdicts and the compiled simplifier")
    if not rrtc.available(robot, checker) or shortcut is None:
        raise InputError(f"checker {name!r} has no compiled planner for robot {robot.name}")
    t0 = time.perf_counter()
    out = rrtc.rrt_connect(robot, checker, q_start, q_goal, float(time_limit), res, clearance)
    t1 = time.perf_counter()
    states = out["states"]
    motions, checked = out["motions"], out["checked"]
    if out["solved"] and simplify and len(states) > 2:
        states, n_motions, n_states = shortcut(robot, states, res, clearance, seed=ou.RNG().uniformInt(0, 2**30),
                                               attempts=COMPILED_SHORTCUT_ATTEMPTS,
                                               max_failures=COMPILED_SHORTCUT_MAX_FAILURES, certified=False,
                                               advance=True)
        motions += n_motions
        checked += n_states
    t2 = time.perf_counter()
    solved = bool(out["solved"])
    return PlanResult(solved=solved, exact=solved, states=[list(map(float, q)) for q in states], seconds=t2 - t0,
                      validity_checks=int(checked), planner=planner,
                      path_length=rrtc.path_length(np.asarray(states)) if solved else 0.0,
                      status="Exact solution" if solved else "Timeout", motion_checks=int(motions), resolution=res,
                      plan_seconds=t1 - t0, simplify_seconds=t2 - t1,
                      extra={"engine": "compiled", "iterations": out["iterations"], "nodes": out["nodes"]})
