"""The scene's layers, one function each, and :func:`build_scene` that composes them.

Scene tree (every node is a toggleable layer in the viewer's "Open Controls -> Scene"):

- ``/worldmodel/model/<type>_<id>``: each primitive's bounded display mesh, coloured by type;
- ``/worldmodel/residual``: the residual obstacles (``"source": "residual"``), one object in
  :data:`~planning.preview.style.RESIDUAL_COLOR`;
- ``/worldmodel/lod/convex_<id>/level_<k>``: convex hierarchy levels (hidden at first);
- ``/worldmodel/scan/modeled`` and ``/worldmodel/scan/unmodeled``: the (sub-sampled) scan
  points, coloured by segment, residual or their own rgb;
- ``/worldmodel/raw_mesh``: the raw triangulated scan (optional, hidden at first);
- ``/worldmodel/path/line``, ``start``, ``goal`` and ``/worldmodel/robot/<k>_<link>_<kind>``:
  the path and the robot, animated along it ("Open Controls -> Animations").

``/worldmodel`` carries the display transform (:func:`~planning.preview.view.frame_scene`);
``/Axes`` marks the model frame's origin. Each layer function adds its objects and legend
entries to a :class:`~planning.preview.legend.SceneSummary` and returns the boxes
((2, 3) float64, metres, model frame) the view should hold.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from worldmodel.convex import ConvexHierarchy, convex_hull
from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.scan import Scan

from .geometry import mesh_bounds, mesh_object, point_size, points_object, primitive_mesh, robot_geometry
from .inputs import PreviewInputs
from .labels import load_labels, nearest_primitive_labels
from .legend import LegendEntry, SceneSummary
from .style import (
    ANIMATION_FPS,
    ANIMATION_SECONDS,
    COLOR_MODES,
    DEFAULT_MAX_POINTS,
    OTHER_TYPE_COLOR,
    PATH_COLOR,
    PRIMITIVE_OPACITY,
    RAW_MESH_COLOR,
    RESIDUAL_COLOR,
    ROBOT_COLOR,
    ROBOT_OPACITY,
    START_COLOR,
    TYPE_COLORS,
    UNMODELED_COLOR,
    describe,
    primitive_name,
    rgb01,
    segment_colors,
    viridis,
)
from .view import frame_scene

if TYPE_CHECKING:
    import meshcat
    import trimesh

    from planning.robots import Robot

#: (mesh or None, why not) per primitive, as :func:`~planning.preview.geometry.primitive_mesh` returns.
PrimitiveMeshes = Sequence[tuple["trimesh.Trimesh | None", str]]


# ---- the world model ----------------------------------------------------------------------

def add_model_layer(vis: meshcat.Visualizer, summary: SceneSummary, model: WorldModel,
                    meshes: PrimitiveMeshes) -> list[np.ndarray]:
    """``/worldmodel/model/<type>_<id>``: every fitted primitive's display mesh, in its type's
    colour (residual obstacles are :func:`add_residual_layer`'s)."""
    boxes = []
    for prim, (mesh, why) in zip(model.primitives, meshes, strict=True):
        if prim.source == "residual":
            continue
        if mesh is None:
            summary.notes.append(f"{primitive_name(prim)}: not drawn, {why}")
            continue
        name = f"/worldmodel/model/{primitive_name(prim)}"
        colour = TYPE_COLORS.get(prim.type, OTHER_TYPE_COLOR)
        vis[name].set_object(mesh_object(mesh.vertices, mesh.faces, colour, PRIMITIVE_OPACITY))
        text = f"{describe(prim)}; {prim.inliers} inliers, rms {prim.rms * 1000:.3g} mm"
        summary.add(LegendEntry(name, colour, text, primitive=prim.id))
        boxes.append(mesh_bounds(mesh.vertices))
    return boxes


def add_residual_layer(vis: meshcat.Visualizer, summary: SceneSummary, model: WorldModel,
                       meshes: PrimitiveMeshes) -> list[np.ndarray]:
    """``/worldmodel/residual``: the residual obstacles as one object and one legend line
    (there may be hundreds of small ones)."""
    import trimesh

    parts = [mesh for prim, (mesh, _) in zip(model.primitives, meshes, strict=True)
             if prim.source == "residual" and mesh is not None]
    if not parts:
        return []
    merged = trimesh.util.concatenate(parts)
    name = "/worldmodel/residual"
    vis[name].set_object(mesh_object(merged.vertices, merged.faces, RESIDUAL_COLOR, PRIMITIVE_OPACITY))
    n_pts = sum(p.inliers for p in model.primitives if p.source == "residual")
    summary.add(LegendEntry(name, RESIDUAL_COLOR, f"{len(parts)} residual obstacles "
                            f"covering {n_pts} points no fitted surface explains"))
    return [mesh_bounds(merged.vertices)]


def add_hierarchy_layer(vis: meshcat.Visualizer, summary: SceneSummary, model: WorldModel) -> None:
    """``/worldmodel/lod/convex_<id>/level_<k>``: the Dobkin-Kirkpatrick hierarchy levels
    of every convex primitive, as hidden wireframes."""
    colour = TYPE_COLORS["convex"]
    for prim in model.primitives:
        if prim.type != "convex":
            continue
        levels = ConvexHierarchy(convex_hull(np.asarray(prim.vertices))).levels
        for k, level in enumerate(levels):
            name = f"/worldmodel/lod/{primitive_name(prim)}/level_{k}"
            vis[name].set_object(mesh_object(level.vertices, level.faces, colour, 1.0, wireframe=True))
            vis[name].set_property("visible", False)
            summary.add(LegendEntry(name, colour, f"hierarchy level P{k}: {len(level.vertices)} vertices, "
                                    f"{len(level.faces)} faces", hidden=True))


# ---- the scan -----------------------------------------------------------------------------

def _point_labels(pts: np.ndarray, keep: np.ndarray, model: WorldModel, scan: Scan,
                  labels: np.ndarray | str | os.PathLike | None, mode: str,
                  meshes: Sequence[trimesh.Trimesh | None]) -> tuple[np.ndarray, np.ndarray]:
    """Labels (primitive id or -1) and residuals (metres; only where ``mode`` needs them
    when the labels are given) of the shown points ``pts = scan.points[keep]``."""
    if labels is None:
        return nearest_primitive_labels(pts, model.primitives, meshes)
    lab = load_labels(labels, scan)[keep]
    unknown = sorted(set(np.unique(lab[lab >= 0]).tolist()) - {p.id for p in model.primitives})
    if unknown:
        raise InputError(f"labels name primitive ids {unknown[:5]} that the model does not have")
    lab = np.where(lab >= 0, lab, -1)
    residual = np.full(len(pts), np.inf)
    if mode == "residual":
        for prim in model.primitives:
            sel = lab == prim.id
            if np.any(sel):
                residual[sel] = prim.distance(pts[sel])
        # Unlabelled points: distance to the nearest primitive around them.
        rest = lab < 0
        if np.any(rest):
            residual[rest] = nearest_primitive_labels(pts[rest], model.primitives, meshes)[1]
    return lab, residual


def _point_colors(mode: str, model: WorldModel, rgb: np.ndarray | None, keep: np.ndarray, lab: np.ndarray,
                  residual: np.ndarray, summary: SceneSummary) -> np.ndarray:
    """(N, 3) float64 rgb in [0, 1] of the shown points, by ``mode``."""
    if mode == "rgb":
        return np.asarray(rgb, float)[keep][:, :3] / 255.0
    if mode == "segment":
        cols = np.tile(rgb01(UNMODELED_COLOR), (len(lab), 1))
        for prim, c in zip(model.primitives, segment_colors(len(model.primitives)), strict=True):
            cols[lab == prim.id] = rgb01(c)
        return cols
    finite = residual[np.isfinite(residual) & (lab >= 0)]
    scale = float(np.percentile(finite, 95)) if len(finite) else 0.0
    if scale <= 0:
        scale = max([p.rms for p in model.primitives] + [1e-3])
    summary.residual_scale = scale
    return viridis(np.where(np.isfinite(residual), residual / scale, 1.0))


def add_scan_layer(vis: meshcat.Visualizer, summary: SceneSummary, model: WorldModel, scan: Scan,
                   meshes: Sequence[trimesh.Trimesh | None], *,
                   labels: np.ndarray | str | os.PathLike | None = None, color: str = "auto",
                   max_points: int = DEFAULT_MAX_POINTS, seed: int = 0) -> list[np.ndarray]:
    """``/worldmodel/scan/modeled`` and ``unmodeled``: a seeded sample of at most
    ``max_points`` scan points, split by whether a primitive explains them, coloured by
    ``color`` (see :func:`build_scene`)."""
    n = len(scan)
    summary.points_total = n
    rng = np.random.default_rng(seed)
    keep = np.arange(n) if n <= max_points else np.sort(rng.choice(n, int(max_points), replace=False))
    pts = scan.points[keep]
    summary.points_shown = len(keep)
    rgb = scan.attributes.get("rgb")
    mode = color
    if mode == "auto":
        mode = "rgb" if rgb is not None else "segment"
    if mode == "rgb" and rgb is None:
        raise InputError("the scan has no rgb colour; use --color segment or residual", scan.path)
    summary.color_mode = mode
    lab, residual = _point_labels(pts, keep, model, scan, labels, mode, meshes)
    modeled = lab >= 0
    cols = _point_colors(mode, model, rgb, keep, lab, residual, summary)
    size = point_size(pts)
    for layer, sel, text in (
        ("modeled", modeled, "points on a primitive"),
        ("unmodeled", ~modeled, "points on no primitive"),
    ):
        if not np.any(sel):
            continue
        name = f"/worldmodel/scan/{layer}"
        vis[name].set_object(points_object(pts[sel], cols[sel], size))
        swatch = UNMODELED_COLOR if (layer == "unmodeled" and mode == "segment") else None
        summary.add(LegendEntry(name, swatch, f"{int(sel.sum())} {text}, coloured by {mode}"))
    if mode == "segment":
        seg_colour = dict(zip((p.id for p in model.primitives), segment_colors(len(model.primitives)), strict=True))
        for e in summary.entries:
            if e.primitive is not None and np.any(lab == e.primitive):
                e.segment_color = seg_colour[e.primitive]
    if len(keep) < n:
        summary.notes.append(f"{len(keep)} of {n} scan points shown (seeded sample)")
    # Frame the bulk of the points: a few stray returns must not shrink the view.
    return [np.percentile(pts, [0.5, 99.5], axis=0)]


def add_raw_mesh_layer(vis: meshcat.Visualizer, summary: SceneSummary, scan: Scan | None) -> None:
    """``/worldmodel/raw_mesh``: the raw triangulated scan, hidden at first (the opaque mesh
    would cover the points and the model)."""
    if scan is None:
        raise InputError("the raw mesh layer needs the scan (--scan)")
    from worldmodel.mesh import triangulate_scan

    verts, faces = triangulate_scan(scan)
    if not len(faces):
        summary.notes.append("raw mesh: the scan triangulates to no triangles")
        return
    name = "/worldmodel/raw_mesh"
    vis[name].set_object(mesh_object(verts, faces, RAW_MESH_COLOR, 1.0))
    vis[name].set_property("visible", False)
    summary.add(LegendEntry(name, RAW_MESH_COLOR, f"raw triangulated scan, {len(faces)} triangles", hidden=True))


# ---- the path and the robot ---------------------------------------------------------------

def animation_states(robot: Robot, states: np.ndarray, frames: int) -> np.ndarray:
    """Densify a path into about ``frames`` configurations for the animation.

    Each segment gets frames in proportion to its length in the robot's metric
    (``robot.distance``) and its states come from ``robot.interpolate``, so the animation
    shows the motion the planner validated (linear, or slerp for SE(3) rotations).

    Parameters
    ----------
    robot : planning.robots.Robot
    states : (M, D) float64
        The path's waypoints; every one of them is kept.
    frames : int
        The number of configurations wanted (at least one per segment plus the goal).

    Returns
    -------
    (F, D) float64

    Examples
    --------
    >>> from planning.robots import make_robot
    >>> dense = animation_states(make_robot("sphere:0.1"), np.array([[0.0, 0, 0], [1, 0, 0], [1, 3, 0]]), 5)
    >>> dense.tolist()   # 1 m then 3 m: one step, then three
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 3.0, 0.0]]
    """
    q = np.asarray(states, float)
    if len(q) == 1:
        return q.copy()
    seg = np.array([robot.distance(a, b) for a, b in itertools.pairwise(q)])
    total = float(seg.sum())
    weights = seg / total if total > 0 else np.full(len(seg), 1.0 / len(seg))
    counts = np.maximum(1, np.round(weights * max(frames - 1, len(seg))).astype(int))
    out = [robot.interpolate(q[i], q[i + 1], k / n) for i, n in enumerate(counts) for k in range(n)]
    out.append(q[-1])
    return np.array(out, dtype=np.float64)


def check_states(robot: Robot, states: np.ndarray, where: str | None) -> None:
    """Every path state must be a valid configuration of the robot (InputError naming the file)."""
    for i, q in enumerate(states):
        try:
            robot.check_configuration(q, what=f"path state {i}")
        except InputError as e:
            raise InputError(e.reason, where) from None


def add_path_layer(vis: meshcat.Visualizer, summary: SceneSummary, path: dict[str, Any], robot: Robot,
                   dense: np.ndarray, boxes: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``/worldmodel/path/line``, ``start`` and ``goal``: the path traced by the origin of the
    robot's last link (the body of a sphere or rigid-body robot, the last link of an arm) at
    the animation's states ``dense``; the markers are sized to the scene (``boxes`` so far
    and the line)."""
    from meshcat import geometry as g

    trace = np.asarray(robot.link_transforms_batch(dense), float)[:, -1, :3, 3].copy()
    if len(trace) >= 2:
        name = "/worldmodel/path/line"
        vis[name].set_object(g.Line(g.PointsGeometry(trace.astype(np.float32).T),
                                    g.LineBasicMaterial(color=PATH_COLOR, linewidth=2.0)))
        summary.add(LegendEntry(
            name, PATH_COLOR,
            f"path, {len(path['states'])} waypoints ({path.get('planner', '?')}, "
            f"{'solved' if path.get('solved', True) else 'NOT solved'})"))
    trace_box = mesh_bounds(trace)
    ext = float(np.linalg.norm(np.ptp(np.vstack([*boxes, trace_box]), axis=0)))
    marker = max(ext * 0.006, 1e-3)
    for tag, p, c in (("start", trace[0], START_COLOR), ("goal", trace[-1], PATH_COLOR)):
        name = f"/worldmodel/path/{tag}"
        vis[name].set_object(g.Sphere(marker), g.MeshLambertMaterial(color=c))
        t = np.eye(4)
        t[:3, 3] = p
        vis[name].set_transform(t)
        summary.paths.append(name)
    return [trace_box]


def add_robot_layer(vis: meshcat.Visualizer, summary: SceneSummary, path: dict[str, Any], robot: Robot,
                    dense: np.ndarray) -> list[np.ndarray]:
    """``/worldmodel/robot/<k>_<link>_<kind>``: the robot's shapes at the path's start,
    animated through ``dense`` at :data:`~planning.preview.style.ANIMATION_FPS`."""
    from meshcat import geometry as g
    from meshcat.animation import Animation

    transforms = np.asarray(robot.shape_transforms_batch(dense), float)
    shape_names = []
    for k, shape in enumerate(robot.shapes):
        name = f"/worldmodel/robot/{k:02d}_{shape.link}_{shape.kind}"
        vis[name].set_object(robot_geometry(shape), g.MeshLambertMaterial(color=ROBOT_COLOR, opacity=ROBOT_OPACITY))
        vis[name].set_transform(transforms[0, k])
        shape_names.append(name)
        summary.paths.append(name)
    summary.entries.append(LegendEntry(
        "/worldmodel/robot", ROBOT_COLOR,
        f"robot {path.get('robot', '')}: {len(shape_names)} shapes, animated along the path "
        f"({len(dense)} frames; Open Controls -> Animations)"))
    if len(dense) > 1:
        anim = Animation(default_framerate=ANIMATION_FPS)
        for i in range(len(dense)):
            with anim.at_frame(vis, i) as frame:
                for k, name in enumerate(shape_names):
                    frame[name].set_transform(transforms[i, k])
        vis.set_animation(anim, play=True, repetitions=1_000_000)
    origins = transforms[:, :, :3, 3].reshape(-1, 3)
    return [mesh_bounds(origins)]


# ---- the composer -------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class SceneOptions:
    """What to show and how: :func:`build_scene`'s keywords, carried together (the
    ``worldmodel preview`` options take their defaults from here)."""

    labels: np.ndarray | str | os.PathLike | None = None
    color: str = "auto"
    max_points: int = DEFAULT_MAX_POINTS
    raw_mesh: bool = False
    lod: bool = True
    seed: int = 0


def build_scene(vis: meshcat.Visualizer, model: WorldModel, scan: Scan | None = None,
                path: dict[str, Any] | None = None, robot: Robot | None = None, *,
                labels: np.ndarray | str | os.PathLike | None = None, color: str = "auto",
                max_points: int = DEFAULT_MAX_POINTS, raw_mesh: bool = False, lod: bool = True,
                seed: int = 0, path_where: str | None = None) -> SceneSummary:
    """Put a world model, its scan, a path and a robot into a meshcat visualizer.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Live (:meth:`planning.preview.LiveServer.visualizer`) or recording
        (``Visualizer(window=SceneRecorder())``).
    model : WorldModel
    scan : Scan, optional
        Its points are sub-sampled (seeded) to ``max_points`` for display.
    path : dict, optional
        A validated path (:func:`~planning.preview.inputs.load_path`).
    robot : planning.robots.Robot, optional
        The robot of the path (needed with one).
    labels : (N,) int array or file, optional
        Point labels (primitive id, -1 unmodeled), per input or per finite point; without
        them points are labelled by their nearest primitive.
    color : "auto", "segment", "residual" or "rgb"
        Point colours; "auto" is "rgb" where the scan has colour, else "segment".
    max_points : int
        At most this many scan points are shown.
    raw_mesh : bool
        Add the raw triangulated scan as a layer.
    lod : bool
        Add convex hierarchy levels of ``convex`` primitives as (hidden) layers.
    seed : int
        Seed of the point sample.
    path_where : str, optional
        The path's file, named in messages about its states.

    Returns
    -------
    SceneSummary

    Examples
    --------
    >>> import meshcat
    >>> from worldmodel.primitives import Sphere
    >>> from planning.preview import SceneRecorder
    >>> model = WorldModel([Sphere(id=1, center=[0, 0, 0.5], radius=0.2)])
    >>> summary = build_scene(meshcat.Visualizer(window=SceneRecorder()), model)
    >>> summary.paths
    ['/worldmodel/model/sphere_1']
    """
    if color not in COLOR_MODES:
        raise InputError(f"unknown colour mode {color!r} (choose one of {', '.join(COLOR_MODES)})")
    if int(max_points) < 1:
        raise InputError(f"max_points must be at least 1, got {max_points}")
    summary = SceneSummary()
    meshes = [primitive_mesh(p) for p in model.primitives]
    boxes = add_model_layer(vis, summary, model, meshes)
    boxes += add_residual_layer(vis, summary, model, meshes)
    if lod:
        add_hierarchy_layer(vis, summary, model)
    sensor = None
    if scan is not None and len(scan):
        boxes += add_scan_layer(vis, summary, model, scan, [m for m, _ in meshes],
                                labels=labels, color=color, max_points=max_points, seed=seed)
        sensor = scan.sensor_origin
    if raw_mesh:
        add_raw_mesh_layer(vis, summary, scan)
    if path is not None:
        if robot is None:
            raise InputError("a path needs its robot (the path's 'robot' field or --robot)", path_where)
        check_states(robot, path["states"], path_where)
        dense = animation_states(robot, path["states"], int(ANIMATION_FPS * ANIMATION_SECONDS))
        boxes += add_path_layer(vis, summary, path, robot, dense, boxes)
        boxes += add_robot_layer(vis, summary, path, robot, dense)
    if boxes:
        allb = np.vstack(boxes)
        summary.bounds = np.array([allb.min(axis=0), allb.max(axis=0)])
        summary.display = frame_scene(vis, summary.bounds, scan, model, sensor)
    return summary


def build_scene_from(vis: meshcat.Visualizer, inputs: PreviewInputs, options: SceneOptions) -> SceneSummary:
    """:func:`build_scene` of loaded inputs (:func:`~planning.preview.inputs.prepare`)."""
    return build_scene(vis, inputs.model, inputs.scan, inputs.path, inputs.robot, labels=options.labels,
                       color=options.color, max_points=options.max_points, raw_mesh=options.raw_mesh,
                       lod=options.lod, seed=options.seed, path_where=inputs.path_where)
