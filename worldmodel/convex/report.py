"""Hull and hierarchy statistics and query answers: what ``worldmodel hull POINTS`` reports."""

from __future__ import annotations

import time

import numpy as np

from .hierarchy import ConvexHierarchy
from .hull import convex_hull


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.6g}" for x in v) + ")"


def hull_report(points: np.ndarray, method: str = "qhull", extreme=None, contains=None) -> dict:
    """Hull, hierarchy and query answers as a JSON-safe dict (what ``worldmodel hull`` prints).

    Parameters
    ----------
    points : (N, 3) float64
    method : str
        A :func:`convex_hull` method.
    extreme, contains : (3,) float or None
        A direction for :meth:`ConvexHierarchy.extreme_vertex`, a point for
        :meth:`ConvexHierarchy.contains` and :meth:`ConvexHierarchy.distance`.
    """
    from scipy.spatial import ConvexHull  # noqa: F401  (imports are not hull time)

    from . import _kernels  # noqa: F401

    t0 = time.perf_counter()
    poly = convex_hull(points, method=method)
    hull_seconds = time.perf_counter() - t0
    hier = ConvexHierarchy(poly)
    out = {"points": int(len(points)), "method": method, "hull_seconds": hull_seconds,
           "hull": poly.stats(), "hierarchy": hier.stats()}
    if extreme is not None:
        i, visited = hier.extreme_vertex(extreme)
        out["extreme"] = {"direction": list(map(float, extreme)), "vertex": i,
                          "input_index": int(poly.point_indices[i]),
                          "position": poly.vertices[i].tolist(), "visited": visited}
    if contains is not None:
        inside, visited = hier.contains(contains)
        dist, closest, dvisited = hier.distance(contains)
        out["contains"] = {"point": list(map(float, contains)), "inside": inside, "visited": visited,
                           "distance": dist, "closest": closest.tolist(), "distance_visited": dvisited}
    return out


def hull_text(rep: dict, name: str) -> str:
    """The lines ``worldmodel hull`` prints for a :func:`hull_report` of the points in ``name``."""
    lines: list[str] = []
    h, s = rep["hull"], rep["hierarchy"]
    lines.append(f"{name}: {rep['points']} points, hull by {rep['method']} in {rep['hull_seconds']:.3f} s")
    lines.append(f"hull: {h['vertices']} vertices, {h['faces']} faces, {h['edges']} edges, "
                 f"V - E + F = {h['euler_characteristic']} ({'ok' if h['euler_ok'] else 'NOT a sphere'}), "
                 f"volume {h['volume']:.6g}, area {h['area']:.6g}")
    sizes = " ".join(map(str, s["level_vertices"]))
    lines.append(f"hierarchy: {s['levels']} levels built in {s['build_seconds']:.3f} s, "
                 f"{s['total_vertices']} vertices in all; vertices per level: {sizes}")
    if "extreme" in rep:
        e = rep["extreme"]
        lines.append(f"extreme vertex along {_fmt(e['direction'])}: vertex {e['vertex']} (input point "
                     f"{e['input_index']}) at {_fmt(e['position'])}, visited {e['visited']} of {h['vertices']}")
    if "contains" in rep:
        c = rep["contains"]
        lines.append(f"point {_fmt(c['point'])}: {'inside' if c['inside'] else 'outside'} "
                     f"(visited {c['visited']}), distance {c['distance']:.6g} to {_fmt(c['closest'])} "
                     f"(visited {c['distance_visited']})")
    return "\n".join(lines)
