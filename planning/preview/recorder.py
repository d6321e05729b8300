"""The in-process scene recorder: a meshcat "window" that keeps the scene tree the way
meshcat's server does and writes it out as one self-contained HTML page (meshcat's viewer
bundle inlined, every scene command embedded; no network needed to open it), without
starting meshcat's server."""

from __future__ import annotations

import base64
import html as html_lib
import os
from typing import Protocol


class _Command(Protocol):
    """A meshcat command (``meshcat.commands.SetObject``, ``SetTransform``, ...)."""

    def lower(self) -> dict: ...


class SceneRecorder:
    """A meshcat window that records the scene instead of sending it to a server.

    ``meshcat.Visualizer(window=SceneRecorder())`` accepts the usual ``set_object``,
    ``set_transform``, ``set_property``, ``set_animation`` and ``delete`` calls; the
    recorder keeps the resulting scene tree exactly as meshcat's ZMQ server does (last
    object, transform and animation per node, properties in order) and :meth:`html` packs
    it, with the viewer's JavaScript bundle, into one self-contained page.

    Examples
    --------
    >>> import meshcat
    >>> from meshcat import geometry as g
    >>> recorder = SceneRecorder()
    >>> vis = meshcat.Visualizer(window=recorder)
    >>> vis["/ball"].set_object(g.Sphere(0.1))
    >>> vis["/ball"].set_object(g.Sphere(0.2))   # replaces the first: one object per node
    >>> len(recorder.commands()), recorder.html(title="ball").startswith("<!DOCTYPE html>")
    (1, True)
    """

    server_proc = None  # meshcat code looks for this on a window; there is no server

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self._tree_factory = SceneTree
        self.tree = SceneTree()
        self.web_url = None

    def send(self, command: _Command) -> None:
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

