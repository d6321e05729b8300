"""One scan file -> one model file (and its point labels): what ``worldmodel fit`` and each
task of a batch fit run, from paths and a small options record, never argparse."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from .atomic import atomic_paths
from .model import WorldModel


@dataclass(frozen=True, kw_only=True)
class FitOptions:
    """The per-scan options of ``worldmodel fit``; their defaults are the command's.

    The field names are the command's option names (``--no-raw-mesh`` -> ``no_raw_mesh``),
    and a batch's ``index.json`` records them as they are (``--resume`` compares them).
    """

    seed: int = 0
    units: str = "auto"
    no_raw_mesh: bool = False
    no_regularize: bool = False
    regularize_guard: str = "rms"


def fit_file(scan_path: str | os.PathLike, output: str | os.PathLike, options: FitOptions = FitOptions(), *,
             labels_path: str | os.PathLike | None = None,
             point_labels: str | os.PathLike | None = None) -> WorldModel:
    """Load a scan, (segment,) fit, and write the model (and per-point labels) atomically.

    Parameters
    ----------
    scan_path : path
        The scan, in any format :func:`worldmodel.io.load_scan` reads.
    output : path
        The model to write (JSON, worldmodel version 1).
    options : FitOptions
    labels_path : path, optional
        Per-point segment labels in file order; default: segment automatically.
    point_labels : path, optional
        Write every input point's primitive id here (int64 NPY: -1 unmodeled, -2 non-finite).

    Returns
    -------
    WorldModel
        The model written. An interrupted or failed call leaves neither output (nor a
        temporary file) behind, and the inputs as they were.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> d = Path(tempfile.mkdtemp())
    >>> u, v = np.meshgrid(np.linspace(0, 1, 30), np.linspace(0, 1, 30))
    >>> np.save(d / "floor.npy", np.dstack([u, v, 0.01 * u]))
    >>> model = fit_file(d / "floor.npy", d / "floor.json", FitOptions(no_raw_mesh=True))
    >>> [p.type for p in model.primitives], (d / "floor.json").exists()
    (['plane'], True)
    """
    from .lightimports import defer_numpy_extras

    defer_numpy_extras()  # scipy's namespace clone would import numpy.f2py, numpy.testing ... (0.1-0.15 s)
    from .scipydocs import quick_scipy_docstrings

    quick_scipy_docstrings()  # scipy's import-time docstring rewriting (0.3 s of parsing)
    from .blasthreads import blas_threads
    from .build import build_model_with_labels
    from .io import load_labels
    from .units import load_scan_in_metres

    scan = load_scan_in_metres(scan_path, options.units, "worldmodel fit")
    labels = load_labels(labels_path, scan.input_points) if labels_path else None
    with blas_threads(1):  # the same model; spinning BLAS threads cost 0.5-0.8 s of CPU
        raw = None
        if not options.no_raw_mesh:
            from concurrent.futures import ThreadPoolExecutor

            from .mesh import raw_triangle_count

            # the raw mesh's count is independent of the model: numpy releases the GIL for
            # most of it, so it runs beside the segmentation on a second core
            pool = ThreadPoolExecutor(max_workers=1)
            raw = pool.submit(raw_triangle_count, scan)
            pool.shutdown(wait=False)
        model, ids = build_model_with_labels(scan, labels, seed=options.seed, regularize=not options.no_regularize,
                                             regularize_guard=options.regularize_guard)
        if raw is not None:
            model = dataclasses.replace(model, raw_triangles=int(raw.result()))
    outputs = [output] + ([point_labels] if point_labels else [])
    with atomic_paths(*outputs, suffixes=[".json", ".npy"][:len(outputs)]) as tmps:
        model.save(tmps[0])
        if point_labels:
            np.save(tmps[1], scan.per_input_point(ids, fill=-2).astype(np.int64))
    return model


def model_table(model: WorldModel) -> str:
    """The per-primitive table ``worldmodel fit`` prints."""
    rows = [f"{'id':>5}  {'type':<10} {'class':<28} {'inliers':>8}  {'rms (m)':>10}  {'margin (m)':>10}"]
    for p in model.primitives:
        if p.source == "fit":
            rows.append(f"{p.id:>5}  {p.type:<10} {p.quadric_class or '-':<28} {p.inliers:>8}  {p.rms:>10.5f}  "
                        f"{p.margin if p.margin is not None else float('nan'):>10.5f}")
    cov = model.stats.get("coverage")
    if cov:
        rows.append(f"residual obstacles: {cov['residual_obstacles']} boxes covering {cov['residual_points']} points "
                    f"no fitted solid holds; {cov['isolated_outliers']} isolated outliers left out")
    return "\n".join(rows)
