"""The corner scene as the checker- and planning-cost scripts measure it: the same four
representations and two robots, so their numbers compare."""

from __future__ import annotations

import platform
from typing import Any


def corner_setup(seed: int) -> tuple[Any, dict[str, Any], dict[str, Any], dict[str, str]]:
    """(simulated scan, representations by name, robots by spec, machine description)."""
    from fixtures.scenes import load_scene
    from planning.collision import FastChecker, model_scene, octree_scene, raw_mesh_scene
    from planning.robots import make_robot
    from worldmodel.mesh import triangulate_scan
    from worldmodel.model import WorldModel

    sim = load_scene("corner", seed=seed)
    v, f = triangulate_scan(sim.scan)
    model = WorldModel(primitives=list(sim.surfaces))
    reps = {
        "model-fast": FastChecker(model),
        "model-fcl": model_scene(model),
        "raw_mesh": raw_mesh_scene(v, f),
        "octree": octree_scene(sim.scan.points, 0.02),
    }
    robots = {
        "sphere:0.05": make_robot("sphere:0.05").with_bounds([0.05, 0.05, 0.05], [3.95, 3.95, 2.0]),
        "panda": make_robot("panda", base=sim.info["robot_base"]),
    }
    machine = {"platform": platform.platform(), "processor": platform.processor(),
               "python": platform.python_version()}
    return sim, reps, robots, machine
