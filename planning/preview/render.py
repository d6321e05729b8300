"""The two outputs of a preview, one function each: a self-contained HTML page
(:func:`preview_html`) and a live viewer (:func:`preview_live`); :func:`record` and
:func:`serve` do the same from loaded inputs and also return what the scene holds."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from .inputs import ModelLike, PathLike, PreviewInputs, ScanLike, prepare
from .layers import SceneOptions, build_scene_from
from .legend import SceneSummary
from .recorder import SceneRecorder
from .server import LiveServer
from .style import DEFAULT_MAX_POINTS

if TYPE_CHECKING:
    import meshcat

    from planning.robots import Robot


def record(inputs: PreviewInputs, options: SceneOptions, title: str | None = None) -> tuple[str, SceneSummary]:
    """The page of the scene of ``inputs``.

    Parameters
    ----------
    inputs : PreviewInputs
    options : SceneOptions
    title : str, optional
        Page title and legend heading (default: the model's file name).

    Returns
    -------
    html : str
        One self-contained HTML page.
    summary : SceneSummary
    """
    import meshcat

    title = inputs.title if title is None else title
    recorder = SceneRecorder()
    summary = build_scene_from(meshcat.Visualizer(window=recorder), inputs, options)
    return recorder.html(title=title, legend_html=summary.legend_html(title)), summary


def serve(inputs: PreviewInputs, options: SceneOptions) -> tuple[meshcat.Visualizer, SceneSummary]:
    """A live viewer on 127.0.0.1 showing the scene of ``inputs``, and what it holds;
    ``vis.close()`` stops its server."""
    server = LiveServer()
    try:
        vis = server.visualizer()
        summary = build_scene_from(vis, inputs, options)
    except BaseException:
        server.stop()
        raise
    return vis, summary


def preview_html(model: ModelLike, scan: ScanLike | None = None, path: PathLike | None = None,
                 robot: Robot | str | None = None, *,
                 labels: np.ndarray | str | os.PathLike | None = None, color: str = "auto",
                 max_points: int = DEFAULT_MAX_POINTS, raw_mesh: bool = False, lod: bool = True,
                 seed: int = 0, title: str | None = None) -> str:
    """A self-contained HTML page (meshcat's viewer and the scene, no network needed) of a
    world model, its scan, a planned path and the robot.

    Parameters
    ----------
    model : WorldModel or path to MODEL.json
    scan : Scan or path to a scan file, optional
    path : dict or path to PATH.json (format "worldmodel-path" v1), optional
        Drawn as a line (the origin of the robot's last link: the body of a sphere or
        box robot, the last link of an arm) with the robot animated along it. An
        optional ``base`` field (``x,y,z[,roll,pitch,yaw]``) places the robot.
    robot : str or planning.robots.Robot, optional
        A ``planning.robots.make_robot`` spec (``sphere:R``, ``box:X,Y,Z``, ``panda``...);
        defaults to the path's ``robot`` field.
    labels : (N,) int array or NPY/text file, optional
        Point labels (primitive ids, -1 unmodeled) per input or per finite point.
    color : "auto", "segment", "residual" or "rgb"
        How scan points are coloured ("auto": their own rgb where the scan has it,
        else by segment).
    max_points : int
        At most this many scan points are shown (a seeded random sample).
    raw_mesh : bool
        Also show the raw triangulated scan.
    lod : bool
        Show the convex hierarchy levels of convex primitives (hidden layers).
    seed : int
        Seed of the point sample.
    title : str, optional
        Page title and legend heading (default: the model's file name).

    Returns
    -------
    str
        The page; write it with ``worldmodel.atomic.write_text``.

    Examples
    --------
    >>> from worldmodel.model import WorldModel
    >>> from worldmodel.primitives import Sphere
    >>> page = preview_html(WorldModel([Sphere(id=1, center=[0, 0, 0.5], radius=0.2)]), title="ball")
    >>> page.startswith("<!DOCTYPE html>"), "<title>ball</title>" in page, "sphere_1" in page
    (True, True, True)
    """
    inputs = prepare(model, scan, path, robot)
    options = SceneOptions(labels=labels, color=color, max_points=max_points, raw_mesh=raw_mesh, lod=lod, seed=seed)
    return record(inputs, options, title)[0]


def preview_live(model: ModelLike, scan: ScanLike | None = None, path: PathLike | None = None,
                 robot: Robot | str | None = None, *,
                 labels: np.ndarray | str | os.PathLike | None = None, color: str = "auto",
                 max_points: int = DEFAULT_MAX_POINTS, raw_mesh: bool = False, lod: bool = True,
                 seed: int = 0) -> meshcat.Visualizer:
    """A live meshcat viewer on 127.0.0.1 of a world model, its scan, a path and the robot.

    The parameters are :func:`preview_html`'s (without the title).

    Returns
    -------
    meshcat.Visualizer
        ``vis.url()`` is the viewer page; ``vis.close()`` stops the server (a thread of
        this process, :class:`~planning.preview.server.LiveServer`).

    Examples
    --------
    >>> from worldmodel.model import WorldModel
    >>> vis = preview_live(WorldModel([]))
    >>> vis.url().startswith("http://127.0.0.1:")
    True
    >>> vis.close()
    """
    inputs = prepare(model, scan, path, robot)
    options = SceneOptions(labels=labels, color=color, max_points=max_points, raw_mesh=raw_mesh, lod=lod, seed=seed)
    return serve(inputs, options)[0]
