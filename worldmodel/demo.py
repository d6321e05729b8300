"""``worldmodel demo``: the whole pipeline on the bundled fixtures, outputs under one folder.

Every stage runs the real code. The planning layer comes in through the ``plan`` and
``preview`` callables the command passes (:mod:`planning.commands`), so ``worldmodel``
itself never imports ``planning``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .atomic import atomic_path
from .model import WorldModel
from .scan import Scan


class DemoHooks(Protocol):
    """The planning layer's part of the demo, passed in by ``planning.commands``."""

    def plan(self, model: WorldModel, scan: Scan, sim: Any, outdir: Path) -> str:
        """Plan on ``model`` (and check against ``scan``), write ``outdir/path.json``, return a one-line summary."""
        ...

    def preview(self, model: WorldModel, *, scan: Scan, path: str | None) -> str:
        """A self-contained meshcat HTML scene of the model, scan points and path."""
        ...


class _Stages:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str]] = []

    def run(self, name: str, fn: Callable[[], str]) -> bool:
        t0 = time.perf_counter()
        detail = fn()
        dt = time.perf_counter() - t0
        self.rows.append((name, "ok", detail))
        print(f"  {name:<28} {dt:6.2f} s  {detail}", flush=True)
        return True


def _save_npy(path: Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        np.save(tmp, array)


def _floor_normal(model, scan) -> np.ndarray:
    """The up direction for Y-up exports: the normal of the plane with the most inliers
    (the floor or table the scanner looks at), turned to the sensor's side; +Z without planes."""
    planes = [p for p in model.primitives if p.type == "plane"]
    if not planes:
        return np.array([0.0, 0.0, 1.0])
    big = max(planes, key=lambda p: p.inliers)
    vp = getattr(scan, "viewpoint", None)
    eye = np.zeros(3) if vp is None else np.asarray(vp, dtype=np.float64)[:3]  # (tx ty tz qw qx qy qz)
    n = np.asarray(big.normal, dtype=np.float64)
    return n if n @ eye >= big.offset else -n


def _scene_pipeline(st: _Stages, out: Path, name: str, scan: Scan, sim: Any, hooks: DemoHooks) -> None:
    from .build import build_model
    from .mesh import save_mesh, triangulate_scan

    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    state: dict = {}

    def mesh() -> str:
        v, f = triangulate_scan(scan)
        save_mesh(d / "raw.ply", v, f)
        state["raw_triangles"] = len(f)
        return f"{d / 'raw.ply'}: {len(v)} vertices, {len(f)} triangles"

    def fit() -> str:
        model = build_model(scan, seed=0, raw_triangles=state.get("raw_triangles"))
        model.save(d / "model.json")
        state["model"] = model
        s = model.stats
        kinds: dict[str, int] = {}
        for p in model.primitives:
            kinds[p.type] = kinds.get(p.type, 0) + 1
        return (f"{d / 'model.json'}: {len(model.primitives)} primitives "
                f"({', '.join(f'{v} {k}' for k, v in sorted(kinds.items()))}), "
                f"{s['parameters']} parameters, {s['model_triangles']} display triangles "
                f"vs {s['raw_triangles']} raw")

    def plan() -> str:
        return hooks.plan(state["model"], scan, sim, d)

    def preview() -> str:
        from .atomic import write_text

        path = d / "path.json"
        html = hooks.preview(state["model"], scan=scan, path=str(path) if path.exists() else None)
        write_text(d / "scene.html", html)
        return f"{d / 'scene.html'} ({len(html) // 1024} KiB)"

    def export_worlds() -> str:
        from .export import export

        model = state["model"]
        up = _floor_normal(model, scan)
        written = [export(model, d / f"world{suffix}", up=up) for suffix in (".urdf", ".xml", ".glb")]
        return (", ".join(f"{r.path.name} ({r.solids} solids)" for r in written)
                + f"; glTF up = ({', '.join(f'{u:.2f}' for u in up)})")

    st.run(f"{name}: raw mesh", mesh)
    if st.run(f"{name}: fit", fit):
        st.run(f"{name}: export", export_worlds)
        st.run(f"{name}: plan", plan)
        st.run(f"{name}: preview", preview)


def run_demo(output: str | os.PathLike, hooks: DemoHooks, corner: Any, mug: Scan) -> int:
    """Run every stage on a simulated scene with ground truth and a real scan; print a summary.

    The command passes them (the bundled corner scene, ``fixtures.scenes.load_scene``, and
    the mug scan) and ``hooks``, which brings the planning layer in, so ``worldmodel``
    imports neither ``planning`` nor ``fixtures``.
    """
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    st = _Stages()
    print(f"worldmodel demo -> {out}/")
    sim = corner
    _save_npy(out / "corner" / "scan.npy", sim.scan.points)
    _save_npy(out / "corner" / "ground_truth_labels.npy", sim.labels)
    _scene_pipeline(st, out, "corner", sim.scan, sim, hooks)
    _scene_pipeline(st, out, "mug", mug, None, hooks)

    def hull() -> str:
        from .convex import ConvexHierarchy, convex_hull

        pts = np.load(out / "corner" / "scan.npy")
        poly = convex_hull(pts)
        h = ConvexHierarchy(poly)
        return (f"hull of the corner scan: {len(poly.vertices)} vertices, "
                f"{len(h.levels)} hierarchy levels ({' > '.join(str(len(p.vertices)) for p in h.levels)})")

    st.run("convex hierarchy", hull)
    summary = {"stages": [{"stage": a, "status": b, "detail": c} for a, b, c in st.rows]}
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=1) + "\n")
    ok = sum(r[1] == "ok" for r in st.rows)
    print(f"{ok} of {len(st.rows)} stages ran; summary in {out / 'summary.json'}")
    return 0
