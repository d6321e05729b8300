"""The benchmark's world: a scan, its raw triangulation, its fitted model, the robot placed
in it, and the six representations (:data:`~planning.bench.config.REPRESENTATIONS`)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from worldmodel.errors import InputError

from .config import (
    DEFAULT_MARGIN_K,
    FIXTURE_SCENES,
    OCTREE_SPACING_FACTOR,
    SPACING_SAMPLE,
    WORKSPACE_PERCENTILES,
    Checker,
)

if TYPE_CHECKING:
    from fixtures.scanner import SimulatedScan
    from planning.robots import Robot
    from worldmodel.model import WorldModel
    from worldmodel.scan import Scan


@dataclass
class BenchScene:
    """A scan, its raw triangulation and its fitted model.

    Attributes
    ----------
    name : str
    scan : worldmodel.scan.Scan
    sim : fixtures.scanner.SimulatedScan or None
        The ground truth, for simulated scenes.
    model : worldmodel.model.WorldModel
    model_source : str
        ``"auto"`` (automatic segmentation) or ``"ground_truth"`` (the simulated scene's
        labels), as asked for (:data:`~planning.bench.config.MODEL_SOURCES`).
    model_note : str
        What the model was fitted to, in words.
    vertices : (V, 3) float64, faces : (F, 3) int64
        The raw triangulated scan.
    fit_seconds, mesh_seconds : float
    """

    name: str
    scan: Scan
    sim: SimulatedScan | None
    model: WorldModel
    model_source: str
    model_note: str
    vertices: np.ndarray
    faces: np.ndarray
    fit_seconds: float
    mesh_seconds: float


def load_bench_scene(scene: str, seed: int = 0, rays: int | None = None, model_source: str = "auto",
                     units: str = "auto") -> BenchScene:
    """Load (or simulate) a scan, triangulate it, and fit its world model.

    Parameters
    ----------
    scene : str
        ``corner``, ``bowl``, ``pipe_rack``, ``quadric_zoo`` (simulated, with ground
        truth), ``mug`` (the bundled real PCL scan) or the path of a scan file.
    seed : int
        Seeds the simulated scan and the fit.
    rays : int, optional
        Simulated scenes: about this many rays instead of the scene's default grid.
    model_source : {"auto", "ground_truth"}
        ``auto``: segment the scan automatically; ``ground_truth``: fit the simulated
        scene's labels.
    units : {"auto", "m", "cm", "mm"}
        A scan file's length unit (:func:`worldmodel.units.load_scan_in_metres`: ``auto``
        warns when the scan looks like another unit); the fixture scenes are in metres.

    Raises
    ------
    InputError
        An unknown scene or unreadable scan; ``ground_truth`` for a scene without labels;
        ``units`` other than ``auto`` for a fixture scene;
        a scan whose automatic segmentation fails or finds nothing (named).

    Examples
    --------
    >>> s = load_bench_scene("corner", rays=3000, model_source="ground_truth")
    >>> s.model_source, len(s.model.primitives) > 0, s.faces.shape[1]
    ('ground_truth', True, 3)
    """
    import fixtures
    from worldmodel.build import build_model
    from worldmodel.io import load_scan
    from worldmodel.mesh import triangulate_scan
    from worldmodel.units import load_scan_in_metres

    if model_source not in ("auto", "ground_truth"):
        raise ValueError(f"model_source must be 'auto' or 'ground_truth', got {model_source!r}")
    if units != "auto" and scene in FIXTURE_SCENES:
        raise InputError(f"--units applies to scan files only; the fixture scene {scene!r} is in metres", scene)
    sim = None
    if scene in FIXTURE_SCENES and scene != "mug":
        from fixtures.scenes import load_scene

        sim = load_scene(scene, seed=seed, **({"rays": rays} if rays else {}))
        scan, name = sim.scan, scene
    elif scene == "mug":
        scan, name = load_scan(fixtures.MUG_SCAN), "mug"
    elif os.path.exists(scene):
        scan, name = load_scan_in_metres(scene, units, "worldmodel bench"), Path(scene).stem
    else:
        raise InputError(f"scene {scene!r} is neither a scan file nor a fixture ({', '.join(FIXTURE_SCENES)})",
                         scene)
    if rays and sim is None:
        raise InputError(f"--rays applies to simulated fixture scenes only, not {scene!r}", scene)
    if model_source == "ground_truth" and sim is None:
        raise InputError(f"scene {scene!r} has no ground-truth labels (--model-source ground_truth takes a "
                         f"simulated fixture scene: {', '.join(s for s in FIXTURE_SCENES if s != 'mug')})", scene)
    t0 = time.perf_counter()
    vertices, faces = triangulate_scan(scan)
    mesh_seconds = time.perf_counter() - t0
    if len(faces) == 0:
        raise InputError(f"scene {scene!r}: the scan triangulates to no triangles", scene)

    t0 = time.perf_counter()
    if model_source == "ground_truth":
        model = build_model(scan, labels=sim.labels, seed=seed, raw_triangles=len(faces))
        note = "fitted to the simulated scene's ground-truth labels"
    else:
        try:
            model = build_model(scan, seed=seed, raw_triangles=len(faces))
        except InputError as e:
            raise InputError(f"scene {scene!r}: automatic segmentation failed: {e}", scene) from e
        except Exception as e:  # a bug in segmentation: named, never replaced by another model
            raise RuntimeError(f"scene {scene!r}: automatic segmentation failed "
                               f"({e.__class__.__name__}: {e})") from e
        note = "fitted to the automatic segmentation"
    fit_seconds = time.perf_counter() - t0
    if not model.primitives:
        raise InputError(f"scene {scene!r}: the world model ({model_source} model source) has no primitives", scene)
    return BenchScene(name, scan, sim, model, model_source, note, np.asarray(vertices), np.asarray(faces),
                      fit_seconds, mesh_seconds)


def bench_robot(spec: str, scene: BenchScene, base: Sequence[float] | None = None) -> Robot:
    """The robot placed in the scene: arms at ``base`` or the scene's ``robot_base``; a
    sphere or rigid body bounded by the scan's box (:data:`WORKSPACE_PERCENTILES`)."""
    from planning.robots import make_robot

    if base is None and not spec.startswith(("sphere", "box", "mesh")):
        info = (scene.sim.info if scene.sim is not None else None) or {}
        if "robot_base" not in info:
            raise InputError(f"scene {scene.name!r} has no robot base for {spec!r}; give --base x,y,z")
        base = list(info["robot_base"])
    robot = make_robot(spec, base=base)
    if not (np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper))):
        lo, hi = np.percentile(scene.scan.points, WORKSPACE_PERCENTILES, axis=0)
        b = np.asarray(robot.base)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        local = (corners - b[:3, 3]) @ b[:3, :3]
        robot = robot.with_bounds(local.min(axis=0), local.max(axis=0))
    return robot


def build_representations(scene: BenchScene, margin_k: float = DEFAULT_MARGIN_K,
                          octree_resolution: float | None = None, seed: int = 0) -> dict[str, Checker]:
    """The checkers of :data:`~planning.bench.config.REPRESENTATIONS`, each with ``size_stats()``."""
    from planning.collision import FastChecker, model_scene, octree_scene, raw_mesh_scene
    from worldmodel.preprocess import point_spacing

    res = octree_resolution
    spacing = point_spacing(scene.scan.points, sample=SPACING_SAMPLE, seed=seed)
    if res is None:
        if spacing <= 0:
            raise InputError(f"scene {scene.name!r}: cannot derive an octree resolution (coincident points)")
        res = OCTREE_SPACING_FACTOR * spacing
    reps = {
        "model": model_scene(scene.model),
        "model_fast": FastChecker(scene.model),
        "model_margin": FastChecker(scene.model, margin=margin_k),
        "model_bare": FastChecker(scene.model, margin=0.0, residual=False),
        "raw_mesh": raw_mesh_scene(scene.vertices, scene.faces),
        "octree": octree_scene(scene.scan.points, res),
    }
    reps["octree"].stats["point_spacing"] = spacing
    return reps
