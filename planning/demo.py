"""The planning stage of ``worldmodel demo``: a sphere robot planned around the fitted
model, its path re-checked densely against the raw triangulated scan (and, for simulated
scenes, against the ground truth)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .validate import VALIDATION_STEP

DEMO_ROBOT_RADIUS_FRACTION = 0.03  # of the scene's diagonal


def pick_problem(robot: Any, checker: Any, rng: np.random.Generator, tries: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """A start/goal pair that is free, far apart, and not joined by a free straight line.

    Samples configurations inside the robot's bounds; of the free ones, prefers the
    farthest pair whose straight segment collides (so the planner has work to do).
    """
    qs = robot.random_configurations(rng, tries)
    free = qs[~checker.collide_batch(robot, qs)]
    if len(free) < 2:
        raise RuntimeError("the demo scene has no free space for the robot")
    best, best_d = (free[0], free[1]), -1.0
    for _ in range(200):
        i, j = rng.choice(len(free), 2, replace=False)
        d = float(np.linalg.norm(free[i] - free[j]))
        if d <= best_d:
            continue
        line = np.linspace(free[i], free[j], 64)
        if checker.collide_batch(robot, line).any():
            best, best_d = (free[i], free[j]), d
    return best


def demo_plan(model: Any, scan: Any, sim: Any, outdir: Path) -> str:
    """Plan for a sphere robot on ``model`` and validate the path; write ``path.json``."""
    from worldmodel.mesh import triangulate_scan

    from .collision import FastChecker, RawScanChecker, model_scene
    from .pathio import path_dict, write_path
    from .planner import plan
    from .robots import make_robot
    from .validate import check_path
    from .workspace import workspace_bounds

    # The model's extent, not the scan's: gross outliers lie behind walls, and a robot
    # sampled there would be "free" only because nothing was seen.
    lo, hi = workspace_bounds(model, None, [], 0.0)
    radius = round(float(np.linalg.norm(hi - lo)) * DEMO_ROBOT_RADIUS_FRACTION, 3)
    robot = make_robot(f"sphere:{radius}").with_bounds(lo + radius, hi - radius)
    # every primitive inflated by its certified margin (the model's own, as `worldmodel plan`
    # does by default): what makes a path planned on the model safe against the raw scan
    checker = FastChecker(model)
    start, goal = pick_problem(robot, checker, np.random.default_rng(0))
    result = plan(robot, checker, start, goal, time_limit=5.0, seed=0)
    raw = RawScanChecker(*triangulate_scan(scan))  # the path's neighbourhood of the raw scan
    notes = []
    extra: dict[str, Any] = {"against": "model", "checker": "fast", "margin": "model"}
    if result.solved:
        rc = check_path(robot, raw, result.states, step=VALIDATION_STEP)
        extra["valid_against_raw"] = rc.valid
        notes.append(f"raw scan {'clear' if rc.valid else 'COLLIDES'}")
        if sim is not None:
            gt = model_scene(sim.ground_truth_model())
            gc = check_path(robot, gt, result.states, step=VALIDATION_STEP)
            extra["valid_against_ground_truth"] = gc.valid
            notes.append(f"ground truth {'clear' if gc.valid else 'COLLIDES'}")
    write_path(outdir / "path.json", path_dict(result, robot.name, **extra))
    status = "solved" if result.exact else ("approximate" if result.solved else "unsolved")
    return (f"{outdir / 'path.json'}: sphere r={radius} m, certified margins, "
            f"{status} in {result.seconds:.2f} s, "
            f"{result.validity_checks} checks, {len(result.states)} waypoints"
            + (f"; {', '.join(notes)} at 1 mm steps" if notes else ""))
