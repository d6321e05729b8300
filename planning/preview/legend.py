"""What a built scene holds, and its legend: one entry per scene-tree layer with its
colour(s) and a line of text, written as an HTML box for the page or as text lines for the
terminal of a live viewer."""

from __future__ import annotations

import html as html_lib
from dataclasses import dataclass, field

import numpy as np

from .style import LEGEND_OPEN_MAX, hex_color, viridis_hex


@dataclass
class LegendEntry:
    """One line of the legend: a scene-tree path, its colour(s) and what it is.

    ``primitive`` is the id of the primitive the entry draws (its scan points then get
    ``segment_color`` when they are coloured by segment).
    """

    path: str
    color: int | None
    text: str
    hidden: bool = False
    segment_color: int | None = None
    primitive: int | None = None


@dataclass
class SceneSummary:
    """What :func:`~planning.preview.layers.build_scene` put into the scene.

    Attributes
    ----------
    entries : list of LegendEntry
    notes : list of str
        What the legend says besides the entries (primitives not drawn, the sample size).
    points_shown, points_total : int
        Scan points drawn, and in the scan.
    color_mode : str
        How the points are coloured ("none" without a scan).
    residual_scale : float or None
        Metres at the top of the residual colour bar (``color_mode == "residual"``).
    paths : list of str
        Every scene-tree path an object was put at.
    bounds : (2, 3) float64 or None, metres, model frame
        The box that is framed: model meshes, the bulk of the points, path and robot.
    display : (4, 4) float64 or None
        The model frame in the viewer's frame (``/worldmodel``'s transform).
    """

    entries: list[LegendEntry] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    points_shown: int = 0
    points_total: int = 0
    color_mode: str = "none"
    residual_scale: float | None = None
    paths: list[str] = field(default_factory=list)
    bounds: np.ndarray | None = None
    display: np.ndarray | None = None

    def add(self, entry: LegendEntry) -> None:
        """Record an object put at ``entry.path``, with its legend line."""
        self.entries.append(entry)
        self.paths.append(entry.path)

    def legend_html(self, title: str) -> str:
        """The legend as an HTML ``<details>`` box (no scripts, no external resources)."""
        def swatch(c: int | None, tip: str) -> str:
            if c is None:
                return ""
            return f'<span class="sw" title="{tip}" style="background:{hex_color(c)}"></span>'

        rows = []
        for e in self.entries:
            hid = " <i>(hidden)</i>" if e.hidden else ""
            rel = e.path.removeprefix("/worldmodel/")
            rows.append(
                f"<tr><td>{swatch(e.color, 'colour')}{swatch(e.segment_color, 'segment colour')}</td>"
                f"<td><b>{html_lib.escape(rel)}</b></td><td>{html_lib.escape(e.text)}{hid}</td></tr>")
        extra = ""
        if self.color_mode == "residual" and self.residual_scale is not None:
            stops = ",".join(hex_color(c) for c in viridis_hex(9))
            extra = (f'<div>point residual: 0 <span class="bar" style="background:linear-gradient(to right,{stops})">'
                     f"</span> {self.residual_scale * 1000:.3g} mm and above</div>")
        notes = "".join(f'<div class="note">{html_lib.escape(n)}</div>' for n in self.notes)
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
