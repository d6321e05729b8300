"""PNG plots of a ``worldmodel bench`` result (matplotlib, Agg backend, written atomically)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

PLOTS = ("planning_time.png", "collision_cost.png", "data_reduction.png")
_COLORS = {"model": "#4c72b0", "model_fast": "#55a868", "model_margin": "#8172b2", "raw_mesh": "#c44e52",
           "octree": "#dd8452", "model_bare": "#937860"}


def _figure(width: float = 7.0, height: float = 4.2):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110)


def _save(fig, path: Path) -> Path:
    from worldmodel.atomic import atomic_path

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def _title(results: dict[str, Any]) -> str:
    return f"{results['scene']}, robot {results['robot']}"


def planning_time_plot(results: dict[str, Any], path: str | os.PathLike) -> Path:
    """Box plot of planning time (every run, log scale) per representation."""
    fig = _figure()
    ax = fig.add_subplot()
    names = [r["name"] for r in results["representations"]]
    data = [[max(rec["plan_seconds"], 1e-6) for rec in results["run_records"] if rec["representation"] == n]
            for n in names]
    box = ax.boxplot(data, tick_labels=names, patch_artist=True, showfliers=True)
    for patch, n in zip(box["boxes"], names):
        patch.set_facecolor(_COLORS.get(n, "#999999"))
        patch.set_alpha(0.7)
    for i, rep in enumerate(results["representations"], start=1):
        sr = rep["success_rate"]
        ax.annotate(f"{0 if sr is None else sr:.0%}", (i, 1.0), xycoords=("data", "axes fraction"),
                    ha="center", va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("planning time, s (log)")
    ax.set_title(f"Planning time per representation ({_title(results)}); success rate above", fontsize=9, pad=16)
    ax.tick_params(axis="x", labelsize=8)
    return _save(fig, Path(path))


def collision_cost_plot(results: dict[str, Any], path: str | os.PathLike) -> Path:
    """Bars of the median collision query (near surfaces, free space) and the full validity
    query, microseconds, log scale, p90 as error bars."""
    fig = _figure()
    ax = fig.add_subplot()
    reps = results["representations"]
    x = np.arange(len(reps))
    width = 0.27
    series = (("collision_check_us_near", "collision query, near surfaces"),
              ("collision_check_us_free", "collision query, free space"),
              ("validity_query_us", "full validity query (kinematics + checks)"))
    for k, (key, label) in enumerate(series):
        med = np.array([r[key]["median"] or np.nan for r in reps], dtype=float)
        p90 = np.array([r[key]["p90"] or np.nan for r in reps], dtype=float)
        ax.bar(x + (k - 1) * width, med, width, label=label,
               yerr=np.vstack([np.zeros_like(med), np.maximum(p90 - med, 0)]), capsize=2, alpha=0.85)
    ax.set_xticks(x, [r["name"] for r in reps], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("microseconds per query (log)")
    ax.set_title(f"Collision cost ({_title(results)}): bar = median, whisker = p90", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, Path(path))


def data_reduction_plot(results: dict[str, Any], path: str | os.PathLike) -> Path:
    """Bars (log scale) of the data-reduction table: points, raw triangles, model
    primitives, parameters, display triangles."""
    fig = _figure()
    ax = fig.add_subplot()
    d = results["data_reduction"]
    labels = ["input points", "raw triangles", "model primitives", "model parameters", "model triangles"]
    values = [d["input_points"], d["raw_triangles"], d["model_primitives"], d["model_parameters"],
              d["model_triangles"]]
    colors = ["#999999", _COLORS["raw_mesh"], _COLORS["model"], _COLORS["model_fast"], _COLORS["model_margin"]]
    bars = ax.bar(labels, [max(v, 0.5) for v in values], color=colors)
    for b, v in zip(bars, values):
        ax.annotate(f"{v:,}", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center", va="bottom", fontsize=8)
    ax.set_yscale("log")
    tri = d.get("triangle_reduction")
    par = d.get("point_to_parameter_reduction")
    ax.set_title(f"Data reduction ({results['scene']}): triangles {tri or 0:.0f}:1, "
                 f"points to parameters {par or 0:.0f}:1", fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    return _save(fig, Path(path))


def write_plots(results: dict[str, Any], output: str | os.PathLike) -> list[Path]:
    """The three plots of :data:`PLOTS` into ``output``."""
    out = Path(output)
    return [planning_time_plot(results, out / PLOTS[0]), collision_cost_plot(results, out / PLOTS[1]),
            data_reduction_plot(results, out / PLOTS[2])]
