"""The ``results.json`` document of one benchmark run (format "worldmodel-bench", version 1,
interfaces.md): per-representation sizes, timings and planning summaries, the comparisons
against the raw mesh, the data-reduction table, the model's safety figures, the machine."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from planning.validate import VALIDATION_STEP

from .config import (
    BASELINE,
    NEAR_BAND,
    PAPER_CORNER,
    TIMING_PASSES,
    BenchConfig,
    Checker,
)
from .stats import median_p90, rate, ratio
from .timing import QueryTiming, digest

if TYPE_CHECKING:
    from planning.robots import Robot
    from worldmodel.model import WorldModel

    from .problems import Problem
    from .scenes import BenchScene


def planning_summary(records: Sequence[dict]) -> dict[str, Any]:
    """Aggregate run records (of one representation, maybe one planner)."""
    exact = [r for r in records if r["exact"]]
    return {
        "planning_seconds": median_p90([r["plan_seconds"] for r in records]),
        "total_seconds": median_p90([r["seconds"] for r in records]),
        "simplify_seconds": median_p90([r["simplify_seconds"] for r in records]),
        "success_rate": float(len(exact) / len(records)) if records else None,
        "valid_against_raw": rate([r["valid_against_raw"] for r in exact]),
        "valid_against_truth": rate([r["valid_against_truth"] for r in exact]),
        "path_length": {"median": median_p90([r["path_length"] for r in exact])["median"]},
        "validity_checks": median_p90([r["validity_checks"] for r in records]),
        "runs": len(records),
        "solved_runs": len(exact),
        "approximate_runs": sum(1 for r in records if r["solved"] and not r["exact"]),
    }


def reduction_table(scene: BenchScene) -> dict[str, Any]:
    """The seed paper's data-reduction table for one scene."""
    m = scene.model
    s = m.stats
    points = int(scene.scan.input_points)
    raw_tris = len(scene.faces)
    model_tris = int(s["model_triangles"])
    params = int(s["parameters"])
    out = {
        "scene": scene.name, "input_points": points, "finite_points": len(scene.scan.points),
        "raw_triangles": raw_tris, "model_primitives": len(m.primitives), "model_parameters": params,
        "model_triangles": model_tris, "unmodeled_points": int(m.unmodeled_points),
        "triangle_reduction": raw_tris / model_tris if model_tris else None,
        "point_to_parameter_reduction": 3 * points / params if params else None,
        "points_per_primitive": points / len(m.primitives) if m.primitives else None,
    }
    if scene.name == "corner":
        out["paper"] = dict(PAPER_CORNER, triangle_reduction=PAPER_CORNER["raw_triangles"]
                            / PAPER_CORNER["model_polygons"])
    return out


def model_safety(model: WorldModel) -> dict[str, Any]:
    """What the build did for safety: residual obstacles, isolated outliers, support ratios,
    boxes from faces (the model's ``stats``)."""
    st = model.stats
    cov = st.get("coverage") or {}
    sup = st.get("support") or {}
    return {"fits": sum(p.source == "fit" for p in model.primitives),
            "residual_obstacles": sum(p.source == "residual" for p in model.primitives),
            "residual_points": cov.get("residual_points"), "isolated_outliers": cov.get("isolated_outliers"),
            "max_support_ratio": sup.get("max_ratio"), "support_changes": sup.get("changed") or {},
            "boxes_from_faces": len(st.get("boxes") or {})}


def machine_info() -> dict[str, Any]:
    """The machine the numbers come from."""
    import fcl
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    from importlib.metadata import PackageNotFoundError, version

    def ver(dist: str) -> str | None:
        try:
            return version(dist)
        except PackageNotFoundError:
            return None

    return {"cpu": cpu, "nproc": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__,
            "python-fcl": ver("python-fcl") or getattr(fcl, "__version__", None), "ompl": ver("ompl"),
            "numba": numba.__version__,
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}



def results_document(config: BenchConfig, scene: BenchScene, robot: Robot, checkers: dict[str, Checker],
                     queries: dict[str, np.ndarray], timings: dict[str, dict[str, QueryTiming]],
                     batch: dict[str, tuple[float, np.ndarray]], validity_us: dict[str, np.ndarray],
                     motion_us: dict[str, dict[str, float | None]], profile: dict[str, Any], overhead: float,
                     problems: Sequence[Problem], records: Sequence[dict], seeded: bool, seconds: float,
                     load0: list[float] | None) -> dict[str, Any]:
    """The results.json document of one run from its measurements (see :func:`run_benchmark`)."""
    base_hits = {s: timings[s][BASELINE].hits for s in queries}
    reps = []
    for name, c in checkers.items():
        size = c.size_stats()
        near, free = timings["near"][name], timings["free"][name]
        both = np.concatenate([near.us, free.us])
        hits = np.concatenate([near.hits, free.hits])
        base = np.concatenate([base_hits["near"], base_hits["free"]])
        mine = [r for r in records if r["representation"] == name]
        summary = planning_summary(mine)
        rep = {
            "name": name,
            "triangles": int(size["triangles"]),
            "primitives": int(size["primitives"]),
            "build_seconds": float(size["build_seconds"]),
            "collision_check_us": median_p90(both),
            "planning_seconds": summary["planning_seconds"],
            "success_rate": summary["success_rate"],
            "valid_against_raw": summary["valid_against_raw"],
            "path_length": summary["path_length"],
            "valid_against_truth": summary["valid_against_truth"],
            # further fields
            "checker": "fcl" if name in ("model", "raw_mesh", "octree") else "fast",
            "objects": int(size["objects"]),
            "memory_bytes": int(size["memory_bytes"]),
            "input_seconds": scene.fit_seconds if name.startswith("model") else
            (scene.mesh_seconds if name == "raw_mesh" else 0.0),
            "collision_check_us_near": median_p90(near.us),
            "collision_check_us_free": median_p90(free.us),
            "validity_query_us": median_p90(validity_us[name]),
            "batch_check_us": batch[name][0],
            "motion_check_us": motion_us[name],
            "batch_agrees_with_loop": bool(np.array_equal(batch[name][1], hits)),
            "collision_fraction": {"near": float(near.hits.mean()) if len(near.hits) else None,
                                   "free": float(free.hits.mean()) if len(free.hits) else None},
            "agreement_with_raw": {
                "same": float(np.mean(hits == base)) if len(hits) else None,
                "collides_only_here": float(np.mean(hits & ~base)) if len(hits) else None,
                "collides_only_in_raw": float(np.mean(~hits & base)) if len(hits) else None,
            },
            "query_digests": {s: timings[s][name].digest for s in queries},
            "total_seconds": summary["total_seconds"],
            "simplify_seconds": summary["simplify_seconds"],
            "validity_checks": summary["validity_checks"],
            "solved_runs": summary["solved_runs"],
            "approximate_runs": summary["approximate_runs"],
            "planners": {p: planning_summary([r for r in mine if r["planner"] == p]) for p in config.planners},
            "stats": {k: v for k, v in size.items()
                      if k not in ("name", "primitives", "triangles", "objects", "memory_bytes", "build_seconds")},
        }
        reps.append(rep)
    by = {r["name"]: r for r in reps}
    comparisons = {}
    for name in ("model", "model_fast", "model_margin", "model_bare", "octree"):
        a, b = by[name], by[BASELINE]
        comparisons[f"{name}_vs_{BASELINE}"] = {
            "collision_check_speedup": ratio(a["collision_check_us"]["median"], b["collision_check_us"]["median"]),
            "validity_query_speedup": ratio(a["validity_query_us"]["median"], b["validity_query_us"]["median"]),
            "batch_check_speedup": ratio(a["batch_check_us"], b["batch_check_us"]),
            "motion_check_speedup": ratio(a["motion_check_us"]["median"], b["motion_check_us"]["median"]),
            "planning_speedup": ratio(a["planning_seconds"]["median"], b["planning_seconds"]["median"]),
            "planning_with_simplification_speedup": ratio(a["total_seconds"]["median"], b["total_seconds"]["median"]),
            "success_rate_difference": (None if a["success_rate"] is None or b["success_rate"] is None
                                        else a["success_rate"] - b["success_rate"]),
        }
    machine = machine_info()
    machine["load_average_start"] = load0
    run_records = [{k: v for k, v in r.items() if k != "states"} for r in records]
    return {
        "format": "worldmodel-bench", "version": 1,
        "machine": machine,
        "problems": len(problems),
        "runs": int(config.runs),
        "representations": reps,
        "scene": scene.name,
        "robot": robot.name,
        "robot_dof": int(robot.dof),
        "robot_bounds": {"lower": np.asarray(robot.lower).tolist(), "upper": np.asarray(robot.upper).tolist()},
        "planners": list(config.planners),
        "engine": config.engine,
        "time_limit": float(config.time_limit),
        "seed": int(config.seed),
        "ompl_seeded": bool(seeded),
        "margin_k": float(config.margin_k),
        "clearance": float(config.clearance),
        "model_source": scene.model_source,
        "model_note": scene.model_note,
        "fit_seconds": scene.fit_seconds,
        "mesh_seconds": scene.mesh_seconds,
        "data_reduction": reduction_table(scene),
        "model_safety": model_safety(scene.model),
        "queries": {s: len(q) for s, q in queries.items()},
        "query_digests": {s: digest(q) for s, q in queries.items()},
        "near_band": NEAR_BAND,
        "timing_passes": TIMING_PASSES,
        "timer_overhead_us": overhead,
        "profile": profile,
        "validation_step": VALIDATION_STEP,
        "problem_list": [p.to_dict() for p in problems],
        "hard_problems": int(sum(p.straight_collides for p in problems)),
        "comparisons": comparisons,
        "run_records": run_records,
        "seconds": seconds,
    }
