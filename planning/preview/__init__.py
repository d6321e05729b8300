"""Meshcat previews of a world model, its scan, a planned path and the robot: this package
owns the scene's layers and their look (:mod:`.layers`, :mod:`.style`, :mod:`.legend`,
:mod:`.geometry`, :mod:`.labels`, :mod:`.view`), the in-process recorder that writes a
self-contained HTML page (:mod:`.recorder`), the live viewer on loopback (:mod:`.server`),
one entry point per output (:func:`preview_html` -> str, :func:`preview_live` ->
``meshcat.Visualizer``; :mod:`.render`) and the ``worldmodel preview`` command
(:mod:`.command`, the only module that reads parsed arguments). It may import
``worldmodel``, ``planning.robots`` and ``planning.pathio`` (the robot and the path it
shows), meshcat, trimesh and matplotlib (meshcat only inside the functions that draw); never
the collision, planning, benchmark or other command modules.

Typical use from a notebook::

    from planning.preview import preview_html, preview_live
    html = preview_html("model.json", scan="scan.pcd", path="path.json")   # a str
    vis = preview_live(model, scan=scan)   # vis.url(), vis.close()
"""

from .inputs import PreviewInputs, load_path, prepare
from .labels import nearest_primitive_labels
from .layers import SceneOptions, animation_states, build_scene
from .legend import LegendEntry, SceneSummary
from .recorder import SceneRecorder
from .render import preview_html, preview_live, record, serve
from .server import LiveServer
from .style import (
    ANIMATION_FPS,
    ANIMATION_SECONDS,
    COLOR_MODES,
    DEFAULT_MAX_POINTS,
    RESIDUAL_COLOR,
    TYPE_COLORS,
    UNMODELED_COLOR,
    primitive_name,
    segment_colors,
)
from .view import display_transform

__all__ = [
    "ANIMATION_FPS", "ANIMATION_SECONDS", "COLOR_MODES", "DEFAULT_MAX_POINTS", "RESIDUAL_COLOR",
    "TYPE_COLORS", "UNMODELED_COLOR", "LegendEntry", "LiveServer", "PreviewInputs", "SceneOptions",
    "SceneRecorder", "SceneSummary", "animation_states", "build_scene", "display_transform", "load_path",
    "nearest_primitive_labels", "prepare", "preview_html", "preview_live", "primitive_name", "record",
    "segment_colors", "serve",
]
