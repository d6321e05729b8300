"""How a preview looks: colours by primitive type and layer, the point colour maps, the
display choices (opacity, animation length, sample size) and the names and one-line
descriptions primitives get in the scene tree and the legend."""

from __future__ import annotations

import math

import numpy as np

from worldmodel.primitives import Primitive

#: At most this many scan points are shown (a seeded random sample).
DEFAULT_MAX_POINTS = 100_000
#: How scan points may be coloured ("auto": their own rgb where the scan has it, else by segment).
COLOR_MODES = ("auto", "segment", "residual", "rgb")

#: Colours by primitive type (tab10-like, chosen to stand out on meshcat's blue background).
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
#: A primitive type the table does not name.
OTHER_TYPE_COLOR = 0xFFFFFF
UNMODELED_COLOR = 0x9A9A9A
#: Residual obstacles (points no fitted surface explains): a colour no primitive type uses.
RESIDUAL_COLOR = 0xF0E442
RAW_MESH_COLOR = 0xB4B4B4
PATH_COLOR = 0xD62728
START_COLOR = 0x2CA02C
ROBOT_COLOR = 0xE8E8E8
ROBOT_OPACITY = 0.9
PRIMITIVE_OPACITY = 0.75
ANIMATION_FPS = 30
ANIMATION_SECONDS = 6.0
#: A legend with more entries than this starts folded, so that it does not cover the scene.
LEGEND_OPEN_MAX = 10


def segment_colors(n: int) -> list[int]:
    """``n`` segment colours (matplotlib's tab20b, cycled): muted tones that the bright
    type colours of :data:`TYPE_COLORS` are not confused with.

    Examples
    --------
    >>> cs = segment_colors(21)
    >>> len(cs), cs[0] == cs[20], f"{cs[0]:06x}"
    (21, True, '393b79')
    """
    import matplotlib

    rgb = np.round(np.asarray(matplotlib.colormaps["tab20b"].colors) * 255).astype(int)
    return [int(r) << 16 | int(g) << 8 | int(b) for r, g, b in (rgb[i % len(rgb)] for i in range(n))]


def viridis(values: np.ndarray) -> np.ndarray:
    """(N, 3) float64 rgb in [0, 1] of ``values`` (N,) on matplotlib's viridis, clipped to [0, 1]."""
    import matplotlib

    return np.asarray(matplotlib.colormaps["viridis"](np.clip(values, 0, 1))[:, :3], float)


def viridis_hex(n: int) -> list[int]:
    """``n`` evenly spaced stops of viridis as 0xRRGGBB integers (the legend's colour bar)."""
    rgb = np.round(viridis(np.linspace(0, 1, n)) * 255).astype(int)
    return [int(r) << 16 | int(g) << 8 | int(b) for r, g, b in rgb]


def hex_color(color: int) -> str:
    """``0xRRGGBB`` as CSS ``#rrggbb``."""
    return f"#{color:06x}"


def rgb01(color: int) -> np.ndarray:
    """``0xRRGGBB`` as (3,) float64 rgb in [0, 1]."""
    return np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255], float) / 255.0


def primitive_name(prim: Primitive) -> str:
    """The node name of a primitive in the scene tree: ``<type>_<id>``."""
    return f"{prim.type}_{prim.id}"


def describe(prim: Primitive) -> str:
    """One line of the primitive's geometry for the legend."""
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
