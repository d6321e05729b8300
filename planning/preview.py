"""Meshcat scene previews: the scan, the world model, a planned path and the robot.

Two outputs from one scene builder:

- a **self-contained HTML page** (meshcat's viewer bundle inlined, every scene command
  embedded; no network needed to open it), built in this process without starting
  meshcat's server: :class:`SceneRecorder` is a meshcat "window" that keeps the scene tree
  the way meshcat's server does and writes it out like ``Visualizer.static_html()``;
- a **live viewer** (:class:`LiveServer`): meshcat's ZMQ/websocket bridge run in a
  background thread of this process, bound to 127.0.0.1 only, stopped cleanly.

Scene tree (every node is a toggleable layer in the viewer's "Open Controls -> Scene"):

- ``/worldmodel/model/<type>_<id>``: each primitive's bounded display mesh, coloured by type;
- ``/worldmodel/residual``: the residual obstacles (``"source": "residual"``), one object in
  :data:`RESIDUAL_COLOR`;
- ``/worldmodel/scan/modeled`` and ``/worldmodel/scan/unmodeled``: the (sub-sampled) scan
  points, coloured by segment, residual or their own rgb;
- ``/worldmodel/raw_mesh``: the raw triangulated scan (optional, hidden at first);
- ``/worldmodel/lod/convex_<id>/level_<k>``: convex hierarchy levels (hidden at first);
- ``/worldmodel/path/line``, ``start``, ``goal`` and ``/worldmodel/robot/<k>_<link>_<kind>``:
  the path and the robot, animated along it ("Open Controls -> Animations").

``/worldmodel`` carries a display transform: the scene's centre is moved to the viewer's
origin (meshcat's orbit camera always looks there) and scans in a depth camera's own frame
are turned upright (:func:`display_transform`); ``/Axes`` marks the model frame's origin.
A legend in the page names every object with its colour, geometry and fit.

Typical use from a notebook::

    from planning.preview import preview
    html = preview("model.json", scan="scan.pcd", path="path.json")   # a str
    vis = preview(model, scan=scan, serve=True)   # live; vis.url(), vis.close()
"""

from __future__ import annotations

import base64
import functools
import html as html_lib
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.primitives import Primitive
from worldmodel.scan import Scan

DEFAULT_MAX_POINTS = 100_000
COLOR_MODES = ("auto", "segment", "residual", "rgb")
HOST = "127.0.0.1"

# Colours by primitive type (tab10-like, chosen to stand out on meshcat's blue background).
TYPE_COLORS: dict[str, int] = {
    "plane": 0xD9C38C,
    "box": 0x8C564B,
    "cylinder": 0xFF7F0E,
    "sphere": 0x2CA02C,
    "ellipsoid": 0xE377C2,
    "cone": 0x9467BD,
    "convex": 0x17BECF,
    "quadric": 0xBCBD22,
}
UNMODELED_COLOR = 0x9A9A9A
# Residual obstacles (points no fitted surface explains): a colour no primitive type uses.
RESIDUAL_COLOR = 0xF0E442
RAW_MESH_COLOR = 0xB4B4B4
PATH_COLOR = 0xD62728
ROBOT_COLOR = 0xE8E8E8
PRIMITIVE_OPACITY = 0.75
ANIMATION_FPS = 30
ANIMATION_SECONDS = 6.0
LEGEND_OPEN_MAX = 10


def segment_colors(n: int) -> list[int]:
    """``n`` segment colours (matplotlib's tab20b, cycled): muted tones that the bright
    type colours of :data:`TYPE_COLORS` are not confused with."""
    import matplotlib

    rgb = np.round(np.asarray(matplotlib.colormaps["tab20b"].colors) * 255).astype(int)
    return [int(r) << 16 | int(g) << 8 | int(b) for r, g, b in (rgb[i % len(rgb)] for i in range(n))]


# ---- small helpers ------------------------------------------------------------------------

def _hex(color: int) -> str:
    return f"#{color:06x}"


def _rgb01(color: int) -> np.ndarray:
    return np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255], float) / 255.0


def primitive_name(prim: Primitive) -> str:
    """The node name of a primitive in the scene tree: ``<type>_<id>``."""
    return f"{prim.type}_{prim.id}"


def _describe(prim: Primitive) -> str:
    """One line of the primitive's geometry for the legend (millimetres where small)."""
    t = prim.type
    if t == "plane":
        return f"plane, {len(prim.polygon)}-gon"
    if t == "cylinder":
        return f"cylinder r={prim.radius:.3g} m h={prim.height:.3g} m"
    if t == "sphere":
        return f"sphere r={prim.radius:.3g} m"
    if t == "box":
        return "box " + "x".join(f"{s:.3g}" for s in prim.size) + " m"
    if t == "ellipsoid":
        return "ellipsoid radii " + "/".join(f"{s:.3g}" for s in prim.radii) + " m"
    if t == "cone":
        return f"cone half-angle {math.degrees(prim.half_angle):.1f} deg"
    if t == "convex":
        return f"convex, {len(prim.vertices)} vertices"
    if t == "quadric":
        return f"quadric ({prim.quadric_class or 'unclassified'})"
    return t


def _rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[1:3, 1:3] = [[c, -s], [s, c]]
    return t


# ---- the in-process scene recorder (static HTML) ------------------------------------------

class SceneRecorder:
    """A meshcat window that records the scene instead of sending it to a server.

    ``meshcat.Visualizer(window=SceneRecorder())`` accepts the usual ``set_object``,
    ``set_transform``, ``set_property``, ``set_animation`` and ``delete`` calls; the
    recorder keeps the resulting scene tree exactly as meshcat's ZMQ server does (last
    object, transform and animation per node, properties in order) and :meth:`html` packs
    it, with the viewer's JavaScript bundle, into one self-contained page.
    """

    server_proc = None  # meshcat code looks for this on a window; there is no server

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self._tree_factory = SceneTree
        self.tree = SceneTree()
        self.web_url = None

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        packed = umsgpack.packb(data)
        path = [p for p in data["path"].split("/") if p]
        kind = data["type"]
        if kind == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "set_animation":
            find_node(self.tree, path).animation = packed
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = self._tree_factory()
        else:
            raise ValueError(f"SceneRecorder cannot record a {kind!r} command")

    def get_scene(self) -> str:
        """The scene as HTML (what ``Visualizer.static_html()`` returns)."""
        return self.html()

    def close(self) -> None:
        """Nothing to stop: the recorder runs no server."""

    def commands(self) -> list[bytes]:
        """The recorded scene as msgpack command blobs, in meshcat's replay order."""
        from meshcat.servers.tree import walk

        out: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out

    def html(self, title: str = "worldmodel preview", legend_html: str = "") -> str:
        """One self-contained HTML page: meshcat's bundle, the scene, an optional legend.

        The commands are replayed synchronously in order (base64 decoded in the page),
        unlike meshcat's own ``static_html`` whose ``fetch`` calls may resolve out of order.
        """
        from meshcat.servers.zmqserver import VIEWER_ROOT

        with open(os.path.join(VIEWER_ROOT, "main.min.js"), encoding="utf-8") as fh:
            bundle = fh.read()
        blobs = ",\n".join('"' + base64.b64encode(b).decode("ascii") + '"' for b in self.commands())
        return _PAGE.format(
            title=html_lib.escape(title),
            bundle=bundle,
            commands=blobs,
            legend=legend_html,
        )


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#worldmodel-legend {{ position: absolute; left: 6px; top: 6px; max-height: 32vh; max-width: 55vw;
  overflow: auto; background: rgba(255,255,255,0.82); font: 11px/1.3 sans-serif; color: #111;
  padding: 3px 6px; border-radius: 4px; }}
#worldmodel-legend .note {{ color: #444; }}
#worldmodel-legend summary {{ font-weight: bold; cursor: pointer; }}
#worldmodel-legend table {{ border-collapse: collapse; }}
#worldmodel-legend td {{ padding: 0 6px 0 0; vertical-align: top; }}
#worldmodel-legend td:nth-child(-n+2) {{ white-space: nowrap; }}
#worldmodel-legend .sw {{ display: inline-block; width: 9px; height: 9px; border: 1px solid #444; margin-right: 1px; }}
#worldmodel-legend .bar {{ display: inline-block; width: 120px; height: 10px; vertical-align: middle; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{legend}
<script>
{bundle}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var worldmodelCommands = [
{commands}
];
(function () {{
  for (var i = 0; i < worldmodelCommands.length; i++) {{
    var bin = atob(worldmodelCommands[i]);
    var bytes = new Uint8Array(bin.length);
    for (var j = 0; j < bin.length; j++) bytes[j] = bin.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
  document.body.setAttribute("data-worldmodel-loaded", String(worldmodelCommands.length));
}})();
</script>
</body>
</html>
"""


# ---- the live server ----------------------------------------------------------------------

def _is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is a loopback address (127.0.0.0/8, ::1)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LiveServer:
    """meshcat's ZMQ/websocket bridge in a background thread, bound to 127.0.0.1 only.

    meshcat's own ``Visualizer()`` starts the bridge as a subprocess whose web server
    listens on every interface; this one binds both its HTTP/websocket port and its ZMQ
    port to ``host`` and owns no process. Use as a context manager or call :meth:`stop`.

    Attributes
    ----------
    web_url : str
        The viewer page, ``http://127.0.0.1:<port>/static/``.
    zmq_url : str
        Where :class:`meshcat.Visualizer` clients connect (``tcp://127.0.0.1:<port>``).
    """

    def __init__(self, host: str = HOST, start_timeout: float = 20.0, *, allow_remote: bool = False) -> None:
        if not (allow_remote or _is_loopback(host)):
            raise InputError(f"the preview server binds loopback addresses only, not {host!r} "
                             "(a viewer on other interfaces must be asked for explicitly: allow_remote=True)")
        self.host = host
        self.web_url: str = ""
        self.zmq_url: str = ""
        self._bridge = None
        self._http_servers: list = []
        self._loop = None
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="meshcat-bridge", daemon=True)
        self._thread.start()
        if not self._ready.wait(start_timeout):
            raise RuntimeError("the meshcat bridge did not start in time")
        if self._error is not None:
            raise RuntimeError(f"the meshcat bridge failed to start: {self._error}") from self._error

    def _run(self) -> None:
        import asyncio

        import tornado.ioloop
        import tornado.web
        from meshcat.servers import zmqserver

        asyncio.set_event_loop(asyncio.new_event_loop())
        servers = self._http_servers
        host = self.host

        class _LoopbackApp(tornado.web.Application):
            def listen(self, port, address=host, **kwargs):  # noqa: D401 - tornado's signature
                server = super().listen(port, address=address, **kwargs)
                servers.append(server)
                return server

        class _LoopbackBridge(zmqserver.ZMQWebSocketBridge):
            def make_app(self):
                return _LoopbackApp([
                    (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                     {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                    (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
                ])

        try:
            self._bridge = _LoopbackBridge(host=host)
            self._loop = tornado.ioloop.IOLoop.current()
            self.web_url = self._bridge.web_url
            self.zmq_url = self._bridge.zmq_url
        except BaseException as e:  # reported to the starting thread
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        try:
            self._loop.start()
        finally:
            self._loop.close(all_fds=True)
            self._stopped.set()

    def _shutdown(self) -> None:
        for server in self._http_servers:
            server.stop()
        for ws in list(self._bridge.websocket_pool):
            ws.close()
        self._bridge.zmq_stream.close(linger=0)
        self._loop.stop()

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stopped.is_set()

    @property
    def port(self) -> int:
        """The HTTP/websocket port."""
        return int(self._bridge.fileserver_port)

    def visualizer(self):
        """A :class:`meshcat.Visualizer` connected to this server; ``close()`` stops it."""
        import meshcat

        return meshcat.Visualizer(window=_live_window(self))

    def stop(self, timeout: float = 10.0) -> None:
        """Close the sockets and end the bridge thread (idempotent)."""
        if self._loop is not None and self._thread.is_alive():
            self._loop.add_callback(self._shutdown)
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError("the meshcat bridge did not stop in time")

    def __enter__(self) -> "LiveServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


@functools.lru_cache(maxsize=None)
def _live_window_class():
    # Defined on first use: meshcat (and zmq) are imported only by the code that needs them.
    from meshcat.visualizer import ViewerWindow

    class _Window(ViewerWindow):
        """A meshcat window on a :class:`LiveServer` (no subprocess, no URL printout)."""

        def __init__(self, server: LiveServer) -> None:
            self.server = server
            self.server_proc = None
            self.zmq_url = server.zmq_url
            self.web_url = server.web_url
            self.connect_zmq()

        def connect_zmq(self) -> None:
            import zmq

            self.zmq_socket = self.context.socket(zmq.REQ)
            # A stopped server must not hang the caller forever.
            self.zmq_socket.setsockopt(zmq.RCVTIMEO, 60_000)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.connect(self.zmq_url)

        def close(self) -> None:
            self.zmq_socket.close(linger=0)
            self.server.stop()

    return _Window


def _live_window(server: LiveServer):
    return _live_window_class()(server)


# ---- inputs -------------------------------------------------------------------------------

def _as_model(model: WorldModel | str | os.PathLike) -> WorldModel:
    if isinstance(model, WorldModel):
        return model
    return WorldModel.load(model)


def _as_scan(scan: Scan | str | os.PathLike | None) -> Scan | None:
    if scan is None or isinstance(scan, Scan):
        return scan
    from worldmodel.io import load_scan

    return load_scan(scan)


def _load_labels(labels: np.ndarray | str | os.PathLike, scan: Scan) -> np.ndarray:
    """Per-finite-point labels from an array or a file.

    A file (NPY or text, ``worldmodel.io.load_labels``) holds one label per input point in
    file order, as ``worldmodel fit --point-labels`` writes it; an array may hold one per
    input point or one per finite point of ``scan``.
    """
    if isinstance(labels, (str, os.PathLike)):
        from worldmodel.io import load_labels

        return load_labels(labels, scan.input_points)[scan.source_index]
    arr = np.asarray(labels).reshape(-1)
    if arr.dtype.kind not in "biu":
        if arr.dtype.kind != "f" or not (np.all(np.isfinite(arr)) and np.all(arr == np.rint(arr))):
            raise InputError(f"labels must be integers, got {arr.dtype} values")
    arr = arr.astype(np.int64)
    if len(arr) == scan.input_points:
        return arr[scan.source_index]
    if len(arr) == len(scan):
        return arr
    raise InputError(f"{len(arr)} labels for a scan of {scan.input_points} points ({len(scan)} finite)")


def load_path(path: dict | str | os.PathLike) -> dict:
    """Read and validate a path JSON (format "worldmodel-path", version 1).

    Returns
    -------
    dict
        The JSON with ``states`` as an (M, D) float64 array, M >= 1.
    """
    from planning.pathio import read_path, validate_path_dict

    where = None if isinstance(path, dict) else os.fspath(path)
    d = validate_path_dict(path) if where is None else read_path(where)
    if not d["states"]:
        raise InputError("the path has no states to show", where)
    out = dict(d)
    out["states"] = np.array(d["states"], dtype=np.float64)
    return out


def _as_robot(robot: Any, base: Any = None):
    if robot is None or not isinstance(robot, str):
        return robot
    from planning.robots import make_robot

    return make_robot(robot, base=base)


# ---- scene content ------------------------------------------------------------------------

@dataclass
class LegendEntry:
    """One line of the legend: a scene-tree path, its colour(s) and what it is."""

    path: str
    color: int | None
    text: str
    hidden: bool = False
    segment_color: int | None = None


@dataclass
class SceneSummary:
    """What :func:`build_scene` put into the scene."""

    entries: list[LegendEntry] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    points_shown: int = 0
    points_total: int = 0
    color_mode: str = "none"
    residual_scale: float | None = None
    paths: list[str] = field(default_factory=list)
    bounds: np.ndarray | None = None
    display: np.ndarray | None = None

    def legend_html(self, title: str) -> str:
        """The legend as an HTML ``<details>`` box (no scripts, no external resources)."""
        def swatch(c: int | None, tip: str) -> str:
            if c is None:
                return ""
            return f'<span class="sw" title="{tip}" style="background:{_hex(c)}"></span>'

        rows = []
        for e in self.entries:
            hid = " <i>(hidden)</i>" if e.hidden else ""
            rel = e.path.removeprefix("/worldmodel/")
            rows.append(
                f"<tr><td>{swatch(e.color, 'colour')}{swatch(e.segment_color, 'segment colour')}</td>"
                f"<td><b>{html_lib.escape(rel)}</b></td><td>{html_lib.escape(e.text)}{hid}</td></tr>")
        extra = ""
        if self.color_mode == "residual" and self.residual_scale is not None:
            stops = ",".join(_hex(c) for c in _viridis_hex(9))
            extra = (f'<div>point residual: 0 <span class="bar" style="background:linear-gradient(to right,{stops})">'
                     f"</span> {self.residual_scale * 1000:.3g} mm and above</div>")
        notes = "".join(f'<div class="note">{html_lib.escape(n)}</div>' for n in self.notes)
        # A long legend starts folded so that it does not cover the scene.
        state = " open" if len(self.entries) <= LEGEND_OPEN_MAX else ""
        return (f'<details id="worldmodel-legend"{state}><summary>{html_lib.escape(title)} '
                f"({len(self.entries)} objects)</summary>"
                f"<table>{''.join(rows)}</table>{extra}{notes}"
                '<div class="note">Layers: Open Controls &rarr; Scene &rarr; worldmodel '
                "(tick to show or hide).</div></details>")

    def legend_text(self) -> str:
        """The legend as plain text lines (for the terminal of a live viewer)."""
        lines = [f"  {e.path}: {e.text}{' (hidden)' if e.hidden else ''}" for e in self.entries]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])


def _viridis(values: np.ndarray) -> np.ndarray:
    import matplotlib

    return np.asarray(matplotlib.colormaps["viridis"](np.clip(values, 0, 1))[:, :3], float)


def _viridis_hex(n: int) -> list[int]:
    rgb = np.round(_viridis(np.linspace(0, 1, n)) * 255).astype(int)
    return [int(r) << 16 | int(g) << 8 | int(b) for r, g, b in rgb]


def _safe_mesh(prim: Primitive):
    """The primitive's display mesh, or (None, why) when it cannot be made."""
    try:
        mesh = prim.to_mesh()
    except (ModuleNotFoundError, ImportError, NotImplementedError) as e:
        return None, f"no display mesh ({e.__class__.__name__}: {e})"
    if len(mesh.faces) == 0:
        return None, "empty display mesh"
    return mesh, ""


def _prim_bounds(prim: Primitive, mesh) -> np.ndarray | None:
    if mesh is not None:
        v = np.asarray(mesh.vertices)
        return np.array([v.min(axis=0), v.max(axis=0)])
    if prim.type == "quadric":
        return np.asarray(prim.bounds, float)
    return None


def _label_tolerance(prim: Primitive, scale: float) -> float:
    """How far a point may lie from a primitive and still be taken as its inlier."""
    tol = 3.0 * prim.rms
    if prim.max_residual is not None:
        tol = max(tol, prim.max_residual)
    return max(tol, 2e-3 * scale)


def nearest_primitive_labels(points: np.ndarray, primitives: list[Primitive],
                             meshes: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Label points by their nearest primitive, and their residual to it.

    A point belongs to the primitive whose surface is nearest, among those it lies within
    ``max(3 rms, max_residual, 0.2 % of the scene size)`` of and inside whose bounded extent
    (the display mesh's bounding box, grown by that tolerance) it falls.

    Parameters
    ----------
    points : (N, 3) float64, metres, model frame
    primitives : list of Primitive
    meshes : list of trimesh.Trimesh or None, optional
        The primitives' display meshes, when already made.

    Returns
    -------
    labels : (N,) int64
        The primitive id, or -1 (unmodeled).
    residual : (N,) float64, metres
        Distance to the nearest primitive surface among those whose grown extent holds
        the point (``inf`` where none does).
    """
    pts = np.asarray(points, float)
    n = len(pts)
    labels = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    residual = np.full(n, np.inf)
    if n == 0 or not primitives:
        return labels, residual
    if meshes is None:
        meshes = [_safe_mesh(p)[0] for p in primitives]
    scale = float(np.linalg.norm(np.ptp(pts, axis=0))) or 1.0
    for prim, mesh in zip(primitives, meshes):
        box = _prim_bounds(prim, mesh)
        tol = _label_tolerance(prim, scale)
        if box is None:
            near = np.ones(n, bool)
        else:
            near = np.all((pts >= box[0] - tol) & (pts <= box[1] + tol), axis=1)
        idx = np.flatnonzero(near)
        if len(idx) == 0:
            continue
        d = prim.distance(pts[idx])
        residual[idx] = np.minimum(residual[idx], d)
        take = (d <= tol) & (d < best[idx])
        labels[idx[take]] = prim.id
        best[idx[take]] = d[take]
    return labels, residual


def _points_object(points: np.ndarray, colors01: np.ndarray, size: float):
    """A meshcat Points object with uint8 (normalised) vertex colours, half the bytes of float32."""
    import umsgpack
    from meshcat import geometry as g

    class _Geometry(g.PointsGeometry):
        def lower(self, object_data):
            rgb = np.ascontiguousarray(np.clip(np.round(self.color * 255), 0, 255).astype(np.uint8))
            return {
                "uuid": self.uuid,
                "type": "BufferGeometry",
                "data": {"attributes": {
                    "position": g.pack_numpy_array(self.position),
                    "color": {"itemSize": 3, "type": "Uint8Array",
                              "array": umsgpack.Ext(0x12, rgb.tobytes("F")), "normalized": True},
                }},
            }

    geom = _Geometry(np.asarray(points, np.float32).T, np.asarray(colors01, float).T)
    return g.Points(geom, g.PointsMaterial(size=float(size)))


def _point_size(points: np.ndarray) -> float:
    """A display size (m) of about one point spacing for points spread over a surface."""
    if len(points) < 2:
        return 0.01
    ext = np.ptp(points, axis=0)
    diag = float(np.linalg.norm(ext)) or 1.0
    # Points of a range scan cover surfaces: spacing ~ sqrt(area / n), area ~ the two
    # largest extents' product.
    a, b = np.sort(ext)[-2:]
    spacing = math.sqrt(max(a * b, (diag * 1e-3) ** 2) / len(points))
    return float(np.clip(1.5 * spacing, diag * 2e-4, diag * 2e-2))


def _mesh_object(vertices: np.ndarray, faces: np.ndarray, color: int, opacity: float = 1.0,
                 wireframe: bool = False):
    from meshcat import geometry as g

    geom = g.TriangularMeshGeometry(np.asarray(vertices, np.float32), np.asarray(faces, np.uint32))
    if wireframe:
        mat = g.MeshBasicMaterial(color=color, wireframe=True, opacity=opacity)
    else:
        mat = g.MeshLambertMaterial(color=color, opacity=opacity)
    return g.Mesh(geom, mat)


def _robot_geometry(shape: Any):
    """The meshcat geometry of one robot shape in its own frame (cylinders along local z)."""
    import trimesh
    from meshcat import geometry as g

    kind = shape.kind
    if kind == "sphere":
        return g.Sphere(float(shape.radius))
    if kind == "box":
        return g.Box([float(s) for s in np.asarray(shape.size).reshape(3)])
    if kind == "cylinder":
        class _ZCylinder(g.Cylinder):
            # three.js cylinders lie along y; the robot's along z.
            def intrinsic_transform(self):
                return _rotation_x(math.pi / 2)

        return _ZCylinder(float(shape.length), float(shape.radius))
    if kind == "capsule":
        m = trimesh.creation.capsule(height=float(shape.length), radius=float(shape.radius), count=[16, 16])
        return g.TriangularMeshGeometry(np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32))
    if kind == "mesh":
        return g.TriangularMeshGeometry(np.asarray(shape.vertices, np.float32), np.asarray(shape.faces, np.uint32))
    raise InputError(f"robot shape kind {kind!r} cannot be shown")


def interpolate_states(robot: Any, states: np.ndarray, frames: int) -> np.ndarray:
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
    """
    q = np.asarray(states, float)
    if len(q) == 1:
        return q.copy()
    seg = np.array([robot.distance(a, b) for a, b in zip(q[:-1], q[1:])])
    total = float(seg.sum())
    weights = seg / total if total > 0 else np.full(len(seg), 1.0 / len(seg))
    counts = np.maximum(1, np.round(weights * max(frames - 1, len(seg))).astype(int))
    out = [robot.interpolate(q[i], q[i + 1], k / n) for i, n in enumerate(counts) for k in range(n)]
    out.append(q[-1])
    return np.array(out, dtype=np.float64)


def _trace(robot: Any, states: np.ndarray) -> np.ndarray:
    """The path's line (F, 3), scene frame: the origin of the robot's last link (the body of
    a sphere or rigid-body robot, the last link of an arm) at every state."""
    links = np.asarray(robot.link_transforms_batch(states), float)
    return links[:, -1, :3, 3].copy()


def _check_states(robot: Any, states: np.ndarray, where: str | None) -> None:
    """Every path state must be a valid configuration of the robot."""
    for i, q in enumerate(states):
        try:
            robot.check_configuration(q, what=f"path state {i}")
        except InputError as e:
            raise InputError(e.reason, where) from None


def display_transform(scan: Scan | None, model: WorldModel | None = None) -> np.ndarray:
    """(4, 4) rotation turning the model frame so that "up" is the viewer's +z.

    An organized scan whose sensor sits at the origin holds points in the sensor's optical
    frame (the convention of organized clouds from depth cameras: x right, y down,
    z forward; the viewpoint's rotation is not trusted for this, PCL's own sample files
    carry a 180-degree one). Up is then the normal of the model's largest plane (the
    table or floor) where one lies within 60 degrees of the camera's -y, else -y; the
    sensor looks along +x. Any other scan is taken to be in a z-up world frame and shown
    as it is.
    """
    t = np.eye(4)
    if scan is None or not scan.is_organized or np.any(scan.sensor_origin != 0):
        return t
    up = np.array([0.0, -1, 0])
    planes = [p for p in (model.primitives if model is not None else []) if p.type == "plane"]
    if planes:
        n = np.asarray(max(planes, key=lambda p: p.inliers).normal, float)
        n = n if n @ up >= 0 else -n
        if n @ up >= 0.5:
            up = n
    forward = np.array([0.0, 0, 1]) - up[2] * up
    if np.linalg.norm(forward) < 1e-6:  # looking straight down: keep the image's up
        forward = np.array([0.0, -1, 0]) - up[1] * up
    forward /= np.linalg.norm(forward)
    t[:3, :3] = np.vstack([forward, np.cross(up, forward), up])
    return t


def _camera_commands(vis, bounds: np.ndarray, toward: np.ndarray | None) -> None:
    """Aim meshcat's orbit camera at the viewer origin (where the scene's centre has been
    put) from the direction of ``toward`` (the sensor, when it lies outside the scene) or
    a default side, far enough to hold ``bounds`` (viewer frame); put the grid under it."""
    # meshcat's orbit controls always look at the viewer origin (three.js lookAt works in
    # world coordinates), so the scene is moved there rather than the camera target.
    radius = max(float(np.linalg.norm(bounds[1] - bounds[0])) / 2, 1e-3)
    direction = np.array([1.0, -1.2, 0.9])
    if toward is not None and np.linalg.norm(toward) > radius * 0.5:
        # From the sensor, raised a little so the scene is seen from above.
        direction = np.asarray(toward, float) / np.linalg.norm(toward) + np.array([0, 0, 0.35])
    direction = direction / np.linalg.norm(direction)
    # meshcat's camera fov is 75 degrees (vertical); keep the bounding sphere in view.
    dist = radius / math.tan(math.radians(75 / 2)) * 1.1
    offset = direction * dist
    # The camera lives in meshcat's y-up "rotated" frame: world (x, y, z) = local (x, -z, y).
    cam = vis["/Cameras/default/rotated/<object>"]
    cam.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    cam.set_property("far", float(max(100.0, 4 * (dist + radius))))
    cam.set_property("near", float(max(dist * 1e-3, 1e-4)))
    grid = np.eye(4)
    grid[2, 3] = bounds[0, 2]
    vis["/Grid"].set_transform(grid)


def _box_corners(box: np.ndarray) -> np.ndarray:
    return np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def build_scene(vis, model: WorldModel, scan: Scan | None = None, path: dict | None = None,
                robot: Any = None, *, labels: np.ndarray | str | os.PathLike | None = None,
                color: str = "auto", max_points: int = DEFAULT_MAX_POINTS, raw_mesh: bool = False,
                lod: bool = True, seed: int = 0, path_where: str | None = None) -> SceneSummary:
    """Put a world model, its scan, a path and a robot into a meshcat visualizer.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Live (connected to a server) or recording (``Visualizer(window=SceneRecorder())``).
    model : WorldModel
    scan : Scan, optional
        Its points are sub-sampled (seeded) to ``max_points`` for display.
    path : dict, optional
        A validated path (:func:`load_path`).
    robot : planning.robots.Robot, optional
        Uses ``shapes``, ``shape_transforms_batch``, ``link_transforms_batch``, ``space``
        and ``dof``.
    labels : (N,) int array or file, optional
        Point labels (primitive id, -1 unmodeled), per input or per finite point; without
        them points are labelled by their nearest primitive.
    color : "auto", "segment", "residual" or "rgb"
        Point colours; "auto" is "rgb" where the scan has colour, else "segment".
    raw_mesh : bool
        Add the raw triangulated scan as a layer.
    lod : bool
        Add convex hierarchy levels of ``convex`` primitives as (hidden) layers.

    Returns
    -------
    SceneSummary
    """
    from meshcat import geometry as g
    from meshcat.animation import Animation

    if color not in COLOR_MODES:
        raise InputError(f"unknown colour mode {color!r} (choose one of {', '.join(COLOR_MODES)})")
    if int(max_points) < 1:
        raise InputError(f"max_points must be at least 1, got {max_points}")
    summary = SceneSummary()
    boxes: list[np.ndarray] = []

    # -- primitives
    meshes = []
    _entry_primitive: dict[str, int] = {}
    residual_meshes = []
    for prim in model.primitives:
        mesh, why = _safe_mesh(prim)
        meshes.append(mesh)
        if prim.source == "residual":  # drawn together below, in their own colour
            if mesh is not None:
                residual_meshes.append(mesh)
            continue
        name = f"/worldmodel/model/{primitive_name(prim)}"
        colour = TYPE_COLORS.get(prim.type, 0xFFFFFF)
        text = f"{_describe(prim)}; {prim.inliers} inliers, rms {prim.rms * 1000:.3g} mm"
        if mesh is None:
            summary.notes.append(f"{primitive_name(prim)}: not drawn, {why}")
            continue
        vis[name].set_object(_mesh_object(mesh.vertices, mesh.faces, colour, PRIMITIVE_OPACITY))
        summary.entries.append(LegendEntry(name, colour, text))
        _entry_primitive[name] = prim.id
        summary.paths.append(name)
        boxes.append(np.array([mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)]))

    if residual_meshes:
        # hundreds of small obstacles: one object and one legend line
        import trimesh

        merged = trimesh.util.concatenate(residual_meshes)
        name = "/worldmodel/residual"
        vis[name].set_object(_mesh_object(merged.vertices, merged.faces, RESIDUAL_COLOR, PRIMITIVE_OPACITY))
        n_pts = sum(p.inliers for p in model.primitives if p.source == "residual")
        summary.entries.append(LegendEntry(name, RESIDUAL_COLOR, f"{len(residual_meshes)} residual obstacles "
                                           f"covering {n_pts} points no fitted surface explains"))
        summary.paths.append(name)
        boxes.append(np.array([merged.vertices.min(axis=0), merged.vertices.max(axis=0)]))

    # -- levels of detail of convex primitives
    convex = [p for p in model.primitives if p.type == "convex"]
    if lod and convex:
        try:
            from worldmodel.convex import ConvexHierarchy, convex_hull
        except (ModuleNotFoundError, ImportError):
            summary.notes.append("convex hierarchy levels not shown: worldmodel.convex has not landed (issue 5)")
        else:
            for prim in convex:
                levels = ConvexHierarchy(convex_hull(np.asarray(prim.vertices))).levels
                colour = TYPE_COLORS["convex"]
                for k, level in enumerate(levels):
                    name = f"/worldmodel/lod/{primitive_name(prim)}/level_{k}"
                    vis[name].set_object(_mesh_object(level.vertices, level.faces, colour, 1.0, wireframe=True))
                    vis[name].set_property("visible", False)
                    summary.entries.append(LegendEntry(
                        name, colour, f"hierarchy level P{k}: {len(level.vertices)} vertices, "
                        f"{len(level.faces)} faces", hidden=True))
                    summary.paths.append(name)

    # -- scan points
    toward = None
    if scan is not None and len(scan):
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
        if labels is not None:
            lab = _load_labels(labels, scan)[keep]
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
        else:
            lab, residual = nearest_primitive_labels(pts, model.primitives, meshes)
        modeled = lab >= 0
        if mode == "rgb":
            cols = np.asarray(rgb, float)[keep][:, :3] / 255.0
        elif mode == "segment":
            cols = np.tile(_rgb01(UNMODELED_COLOR), (len(pts), 1))
            for prim, c in zip(model.primitives, segment_colors(len(model.primitives))):
                cols[lab == prim.id] = _rgb01(c)
        else:
            finite = residual[np.isfinite(residual) & modeled]
            scale = float(np.percentile(finite, 95)) if len(finite) else 0.0
            if scale <= 0:
                scale = max([p.rms for p in model.primitives] + [1e-3])
            summary.residual_scale = scale
            cols = _viridis(np.where(np.isfinite(residual), residual / scale, 1.0))
        size = _point_size(pts)
        for layer, sel, text in (
            ("modeled", modeled, "points on a primitive"),
            ("unmodeled", ~modeled, "points on no primitive"),
        ):
            if not np.any(sel):
                continue
            name = f"/worldmodel/scan/{layer}"
            vis[name].set_object(_points_object(pts[sel], cols[sel], size))
            swatch = UNMODELED_COLOR if (layer == "unmodeled" and mode == "segment") else None
            summary.entries.append(LegendEntry(
                name, swatch, f"{int(sel.sum())} {text}, coloured by {mode}"))
            summary.paths.append(name)
        if mode == "segment":
            seg_colour = dict(zip((p.id for p in model.primitives), segment_colors(len(model.primitives))))
            for e in summary.entries:
                pid = _entry_primitive.get(e.path)
                if pid is not None and np.any(lab == pid):
                    e.segment_color = seg_colour[pid]
        if len(keep) < n:
            summary.notes.append(f"{len(keep)} of {n} scan points shown (seeded sample)")
        # Frame the bulk of the points: a few stray returns must not shrink the view.
        boxes.append(np.percentile(pts, [0.5, 99.5], axis=0))
        toward = scan.sensor_origin

    # -- raw triangulated scan
    if raw_mesh:
        if scan is None:
            raise InputError("the raw mesh layer needs the scan (--scan)")
        from worldmodel.mesh import triangulate_scan

        verts, faces = triangulate_scan(scan)
        if len(faces):
            name = "/worldmodel/raw_mesh"
            vis[name].set_object(_mesh_object(verts, faces, RAW_MESH_COLOR, 1.0))
            # Hidden at first: the opaque mesh would cover the points and the model.
            vis[name].set_property("visible", False)
            summary.entries.append(LegendEntry(
                name, RAW_MESH_COLOR, f"raw triangulated scan, {len(faces)} triangles", hidden=True))
            summary.paths.append(name)
        else:
            summary.notes.append("raw mesh: the scan triangulates to no triangles")

    # -- path and robot
    if path is not None:
        states = path["states"]
        if robot is None:
            raise InputError("a path needs its robot (the path's 'robot' field or --robot)", path_where)
        _check_states(robot, states, path_where)
        frames = int(ANIMATION_FPS * ANIMATION_SECONDS)
        dense = interpolate_states(robot, states, frames)
        transforms = np.asarray(robot.shape_transforms_batch(dense), float)
        trace = _trace(robot, dense)
        if len(trace) >= 2:
            line = g.Line(g.PointsGeometry(trace.astype(np.float32).T),
                          g.LineBasicMaterial(color=PATH_COLOR, linewidth=2.0))
            vis["/worldmodel/path/line"].set_object(line)
            summary.paths.append("/worldmodel/path/line")
            summary.entries.append(LegendEntry(
                "/worldmodel/path/line", PATH_COLOR,
                f"path, {len(states)} waypoints ({path.get('planner', '?')}, "
                f"{'solved' if path.get('solved', True) else 'NOT solved'})"))
        boxes.append(np.array([trace.min(axis=0), trace.max(axis=0)]))
        ext = float(np.linalg.norm(np.ptp(np.vstack(boxes), axis=0))) if boxes else 1.0
        marker = max(ext * 0.006, 1e-3)
        for tag, p, c in (("start", trace[0], 0x2CA02C), ("goal", trace[-1], PATH_COLOR)):
            name = f"/worldmodel/path/{tag}"
            vis[name].set_object(g.Sphere(marker), g.MeshLambertMaterial(color=c))
            t = np.eye(4)
            t[:3, 3] = p
            vis[name].set_transform(t)
            summary.paths.append(name)
        shape_names = []
        for k, shape in enumerate(robot.shapes):
            name = f"/worldmodel/robot/{k:02d}_{shape.link}_{shape.kind}"
            vis[name].set_object(_robot_geometry(shape), g.MeshLambertMaterial(color=ROBOT_COLOR, opacity=0.9))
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
        boxes.append(np.array([origins.min(axis=0), origins.max(axis=0)]))

    if boxes:
        allb = np.vstack(boxes)
        summary.bounds = np.array([allb.min(axis=0), allb.max(axis=0)])
        display = display_transform(scan, model)
        corners = _box_corners(summary.bounds) @ display[:3, :3].T
        display[:3, 3] = -0.5 * (corners.min(axis=0) + corners.max(axis=0))
        corners += display[:3, 3]
        view = np.array([corners.min(axis=0), corners.max(axis=0)])
        sensor = None if toward is None else display[:3, :3] @ toward + display[:3, 3]
        summary.display = display
        vis["/worldmodel"].set_transform(display)
        # The axes mark the model frame's origin, wherever the display puts it, at a
        # size that suits the scene (meshcat's are 0.5 m long).
        radius = float(np.linalg.norm(view[1] - view[0])) / 2
        vis["/Axes"].set_transform(display @ np.diag([*[max(0.2 * radius, 1e-3) / 0.5] * 3, 1.0]))
        _camera_commands(vis, view, sensor)
    return summary


# ---- the public entry points --------------------------------------------------------------

def _prepare(model, scan, path, robot):
    model = _as_model(model)
    scan = _as_scan(scan)
    where = None
    base = None
    if path is not None:
        if not isinstance(path, dict):
            where = os.fspath(path)
        path = load_path(path)
        # A planner that placed the robot with a base pose records it with the path.
        base = path.get("base")
        if robot is None:
            robot = path.get("robot")
            if not isinstance(robot, str) or not robot:
                raise InputError("the path names no robot; give one (--robot)", where)
    return model, scan, path, _as_robot(robot, base), where


def preview(model: WorldModel | str | os.PathLike, scan: Scan | str | os.PathLike | None = None,
            path: dict | str | os.PathLike | None = None, robot: Any = None, *,
            labels: np.ndarray | str | os.PathLike | None = None, color: str = "auto",
            max_points: int = DEFAULT_MAX_POINTS, raw_mesh: bool = False, lod: bool = True,
            serve: bool = False, seed: int = 0, title: str | None = None):
    """A meshcat preview of a world model, its scan, a planned path and the robot.

    Parameters
    ----------
    model : WorldModel or path to MODEL.json
    scan : Scan or path to a scan file, optional
    path : dict or path to PATH.json (format "worldmodel-path" v1), optional
        Drawn as a line (the origin of the robot's last link: the body of a sphere or
        box robot, the last link of an arm) with the robot animated along it. An
        optional ``base`` field (``x,y,z[,roll,pitch,yaw]``) places the robot.
    robot : str or robot object, optional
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
    serve : bool
        False: return the self-contained HTML page (str). True: start a live viewer on
        127.0.0.1 and return its ``meshcat.Visualizer`` (``vis.url()`` is the page,
        ``vis.close()`` stops the server).
    seed : int
        Seed of the point sample.
    title : str, optional
        Page title and legend heading.

    Returns
    -------
    str or meshcat.Visualizer
    """
    html, vis, _ = _render(model, scan, path, robot, labels=labels, color=color,
                           max_points=max_points, raw_mesh=raw_mesh, lod=lod, serve=serve,
                           seed=seed, title=title)
    return vis if serve else html


def _render(model, scan, path, robot, *, labels, color, max_points, raw_mesh, lod, serve, seed,
            title, want_html: bool = True):
    import meshcat

    model, scan, path, robot, where = _prepare(model, scan, path, robot)
    if title is None:
        src = model.source.get("path") if isinstance(model.source, dict) else ""
        title = f"worldmodel preview: {os.path.basename(src) if src else 'model'}"
    kwargs = dict(labels=labels, color=color, max_points=max_points, raw_mesh=raw_mesh, lod=lod,
                  seed=seed, path_where=where)
    html = None
    if want_html or not serve:
        recorder = SceneRecorder()
        summary = build_scene(meshcat.Visualizer(window=recorder), model, scan, path, robot, **kwargs)
        html = recorder.html(title=title, legend_html=summary.legend_html(title))
    vis = None
    if serve:
        server = LiveServer()
        try:
            vis = server.visualizer()
            summary = build_scene(vis, model, scan, path, robot, **kwargs)
        except BaseException:
            server.stop()
            raise
    return html, vis, summary


def _wait_for_stop(server: LiveServer) -> None:
    """Block until Ctrl-C (SIGINT) or SIGTERM, or until the server dies."""
    def _term(signum, frame):
        raise KeyboardInterrupt

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _term)
    try:
        while server.running:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def run_preview(args) -> int:
    """``worldmodel preview``: write the HTML (``-o``) and/or serve a live viewer (``--serve``)."""
    output = getattr(args, "output", None)
    serve = bool(getattr(args, "serve", False))
    if not output and not serve:
        raise InputError("worldmodel preview needs -o SCENE.html, --serve, or both")
    if output:
        out = Path(output).resolve()
        for name in ("model", "scan", "path", "labels"):
            src = getattr(args, name, None)
            if src and Path(src).resolve() == out:
                raise InputError(f"the output would overwrite the {name} input", output)
    t0 = time.perf_counter()
    scan = getattr(args, "scan", None)
    if scan:
        from worldmodel.units import load_scan_in_metres

        scan = load_scan_in_metres(scan, getattr(args, "units", "auto") or "auto", "worldmodel preview")
    html, vis, summary = _render(
        args.model, scan, getattr(args, "path", None), getattr(args, "robot", None),
        labels=getattr(args, "labels", None), color=getattr(args, "color", "auto") or "auto",
        max_points=DEFAULT_MAX_POINTS if getattr(args, "max_points", None) is None else args.max_points,
        raw_mesh=bool(getattr(args, "raw_mesh", False)), lod=not getattr(args, "no_lod", False),
        serve=serve, seed=getattr(args, "seed", 0) or 0, title=None, want_html=bool(output))
    if output:
        from worldmodel.atomic import write_text

        write_text(output, html)
        pts = f", {summary.points_shown} of {summary.points_total} points ({summary.color_mode})" \
            if summary.points_total else ""
        print(f"{output}: {len(summary.paths)} scene objects{pts}, "
              f"{len(html.encode('utf-8')) / 1e6:.2f} MB, {time.perf_counter() - t0:.2f} s")
    if serve:
        server = vis.window.server
        try:
            print(f"meshcat viewer: {server.web_url}  (Ctrl-C to stop)", flush=True)
            print(summary.legend_text(), flush=True)
            _wait_for_stop(server)
        finally:
            vis.close()
        print("meshcat viewer stopped", file=sys.stderr)
    return 0
