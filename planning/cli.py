"""The ``worldmodel plan`` handler: plan on the model (or the raw scan, or its octree), then
re-check the path densely against the raw triangulated scan."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from worldmodel.errors import InputError

# Workspace padding around the scene when a sphere or rigid-body robot has no bounds, metres.
WORKSPACE_PAD = 0.1
DEFAULT_OCTREE_RESOLUTION = 0.02
VALIDATION_STEP = 0.001
# Exit code of a plan that finds no path (interfaces.md).
NO_PATH_EXIT = 3


def no_path_reason(result: Any, robot: Any, start: np.ndarray, goal: np.ndarray, against: str,
                   margin: float | None, clearance: float, time_limit: float) -> str:
    """One line saying why ``result`` (a :class:`~planning.planner.PlanResult` without an
    exact path) has none: the start or goal in collision (with the obstacles or the robot
    itself), or the time limit. ``margin``: None for the primitives' certified margins, else
    the ``--margin`` K (x rms)."""
    from .scene import has_self_collision

    status = result.status.lower()
    for what, q in (("start", start), ("goal", goal)):
        if status.startswith(f"invalid {what}"):
            if has_self_collision(robot) and robot.in_self_collision(q):
                return f"the {what} configuration is in self-collision"
            where = "the model" if against == "model" else ("the raw scan" if against == "raw" else "the octree")
            if against == "model" and margin is None:
                where += " inflated by its certified margins"
            elif against == "model" and margin > 0:
                where += f" inflated by {margin:g} x rms (--margin)"
            close = f" or closer than --clearance {clearance:g} m to it" if clearance > 0 else ""
            return f"the {what} configuration is in collision with {where}{close}"
    if result.solved:
        gap = float(np.linalg.norm(np.asarray(result.states[-1], dtype=np.float64) - goal))
        return (f"no exact path within the time limit of {time_limit:g} s (--time): the best path found ends "
                f"{gap:.3g} from the goal in configuration space")
    return f"no path found within the time limit of {time_limit:g} s ({result.status}; try a longer --time)"


def primitive_bounds(prim: Any) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (lo, hi) containing a primitive's solid, from its parameters
    (no display mesh)."""
    d = prim.to_dict()
    t = d["type"]
    if t == "plane":
        v = np.asarray(d["polygon"], dtype=np.float64).reshape(-1, 3)
        return v.min(axis=0), v.max(axis=0)
    if t in ("sphere",):
        c = np.asarray(d["center"], dtype=np.float64)
        return c - d["radius"], c + d["radius"]
    if t == "box":
        c, r = np.asarray(d["center"], dtype=np.float64), np.asarray(d["rotation"], dtype=np.float64)
        ext = np.abs(r) @ (0.5 * np.asarray(d["size"], dtype=np.float64))
        return c - ext, c + ext
    if t == "ellipsoid":
        c, r = np.asarray(d["center"], dtype=np.float64), np.asarray(d["rotation"], dtype=np.float64)
        ext = np.sqrt((r ** 2) @ (np.asarray(d["radii"], dtype=np.float64) ** 2))
        return c - ext, c + ext
    if t == "cylinder":
        c, a = np.asarray(d["center"], dtype=np.float64), np.asarray(d["axis"], dtype=np.float64)
        ext = d["radius"] * np.sqrt(np.maximum(1 - a ** 2, 0)) + 0.5 * d["height"] * np.abs(a)
        return c - ext, c + ext
    if t == "cone":
        apex, a = np.asarray(d["apex"], dtype=np.float64), np.asarray(d["axis"], dtype=np.float64)
        ends = [apex + h * a for h in d["range"]]
        rad = [h * np.tan(d["half_angle"]) * np.sqrt(np.maximum(1 - a ** 2, 0)) for h in d["range"]]
        return np.minimum(ends[0] - rad[0], ends[1] - rad[1]), np.maximum(ends[0] + rad[0], ends[1] + rad[1])
    if t == "convex":
        v = np.asarray(d["vertices"], dtype=np.float64).reshape(-1, 3)
        return v.min(axis=0), v.max(axis=0)
    if t == "quadric":
        b = np.asarray(d["bounds"], dtype=np.float64)
        return b[0], b[1]
    v = np.asarray(prim.to_mesh().vertices, dtype=np.float64).reshape(-1, 3)  # a type without a rule here
    return v.min(axis=0), v.max(axis=0)


def workspace_bounds(model: Any, points: np.ndarray | None, extra: list[np.ndarray], pad: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box around the model's primitives (:func:`primitive_bounds`), the scan
    points and ``extra`` positions, grown by ``pad`` metres."""
    chunks = [np.vstack(primitive_bounds(p)) for p in model.primitives]
    if points is not None:
        chunks.append(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    chunks.extend(np.asarray(e, dtype=np.float64).reshape(-1, 3) for e in extra)
    allp = np.vstack([c for c in chunks if len(c)])
    return allp.min(axis=0) - pad, allp.max(axis=0) + pad


def _checker(kind: str, model: Any, margin: float | None, checker: str, scan: Any, resolution: float):
    from .scene import model_scene, octree_scene, raw_mesh_scene

    if kind == "model":
        if checker == "fast":
            from .checker import FastChecker

            return FastChecker(model, margin=margin)
        return model_scene(model, margin=margin)
    if scan is None:
        raise InputError(f"--against {kind} needs --scan (the scan the model came from)")
    if kind == "raw":
        from worldmodel.mesh import triangulate_scan

        v, f = triangulate_scan(scan)
        return raw_mesh_scene(v, f)
    return octree_scene(scan.points, resolution)


def run_plan(args: argparse.Namespace) -> int:
    """Plan a motion around a world model and write the path JSON (interfaces.md).

    Uses ``args``: model, robot, start, goal, output, planner, time, seed, margin, against
    (model | raw | octree), scan, base, and the optional checker (fast | fcl),
    octree_resolution, bounds, clearance.
    """
    from worldmodel.model import WorldModel

    from .pathio import path_dict, write_path
    from .planner import plan, set_ompl_log
    from .robots import make_robot
    from .validate import check_path

    # None: every primitive's certified margin (the model's own); K: K x rms of each fit
    margin = None if getattr(args, "margin", None) is None else float(args.margin)
    if margin is not None and not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"--margin must be a non-negative number of rms, got {margin}")
    set_ompl_log(bool(getattr(args, "verbose", False)))
    model = WorldModel.load(args.model)
    robot = make_robot(args.robot, base=args.base)
    scan = None
    if args.scan:
        from worldmodel.units import load_scan_in_metres

        scan = load_scan_in_metres(args.scan, getattr(args, "units", "auto") or "auto", "worldmodel plan")
    start = robot.check_configuration(args.start, "--start")
    goal = robot.check_configuration(args.goal, "--goal")
    bounds = getattr(args, "bounds", None)
    if bounds is not None:
        if len(bounds) != 6:
            raise InputError(f"--bounds needs 6 numbers (min x,y,z, max x,y,z), got {len(bounds)}")
        robot = robot.with_bounds(bounds[:3], bounds[3:])
    elif not (np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper))):
        base = np.asarray(robot.base)
        ends = [base[:3, :3] @ q[:3] + base[:3, 3] for q in (start, goal)]
        lo, hi = workspace_bounds(model, None if scan is None else scan.points, ends, WORKSPACE_PAD)
        # bounds are in the robot's base frame; the box is in the scene frame
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        local = (corners - base[:3, 3]) @ base[:3, :3]
        robot = robot.with_bounds(local.min(axis=0), local.max(axis=0))

    against = args.against
    checker_kind = getattr(args, "checker", None) or "fast"
    res = getattr(args, "octree_resolution", None) or DEFAULT_OCTREE_RESOLUTION
    checker = _checker(against, model, margin, checker_kind, scan, res)
    result = plan(robot, checker, start, goal, planner=args.planner, time_limit=args.time, seed=args.seed,
                  clearance=float(getattr(args, "clearance", 0.0) or 0.0))

    raw_check = None
    if scan is not None and result.solved and result.states:
        if against == "raw":
            raw = checker
        else:
            # the path's neighbourhood only (planning.rawcheck): as safe as the whole scan
            from worldmodel.mesh import triangulate_scan

            from .rawcheck import RawScanChecker

            raw = RawScanChecker(*triangulate_scan(scan))
        raw_check = check_path(robot, raw, result.states, step=VALIDATION_STEP)

    extra = {"margin": "model" if margin is None else margin, "against": against,
             "checker": checker_kind if against == "model" else "fcl",
             "valid_against_raw": None if raw_check is None else raw_check.valid}
    if raw_check is not None:
        extra["raw_check"] = raw_check.to_dict()
    if args.base is not None:
        extra["base"] = [float(v) for v in args.base]  # previews place the robot with it
    write_path(args.output, path_dict(result, robot.name, **extra))

    verdict = "exact" if result.exact else ("approximate" if result.solved else "no")
    print(f"solved: {verdict} ({result.status}) with {result.planner} on {against}"
          f"{' (' + checker_kind + ')' if against == 'model' else ''}")
    print(f"time: {result.seconds:.3f} s, validity checks: {result.validity_checks}, "
          f"waypoints: {len(result.states)}, path length: {result.path_length:.4g}")
    if raw_check is None:
        why = "no --scan given" if scan is None else "no path"
        print(f"raw-scan validation: not run ({why})")
    elif raw_check.valid:
        dist = (f"min distance {raw_check.min_distance:.4f} m" if raw_check.min_distance is not None
                else f"min distance > {raw_check.distance_reach:g} m")
        print(f"raw-scan validation: collision-free at {VALIDATION_STEP * 1000:g} mm steps "
              f"({raw_check.checked} states, {dist})")
    else:
        print(f"raw-scan validation: COLLIDES in segment {raw_check.first_invalid} "
              f"({raw_check.checked} states checked at {VALIDATION_STEP * 1000:g} mm steps)")
    print(f"wrote {args.output}")
    if not result.exact:
        reason = no_path_reason(result, robot, start, goal, against, margin,
                                float(getattr(args, "clearance", 0.0) or 0.0), float(args.time))
        print(f"worldmodel plan: no path: {reason}", file=sys.stderr)
        return NO_PATH_EXIT
    return 0
