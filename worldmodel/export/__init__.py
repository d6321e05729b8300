"""World models as the files planners and simulators load: URDF, SDF, MJCF, MoveIt .scene, glTF/GLB, USD.

Every exporter writes the same solids (:func:`worldmodel.export.solids.export_solids`): the
convex pieces that the FCL scene and the compiled checker collide with, margins applied as
FCL applies them. One module per format:

| format | module | file |
| --- | --- | --- |
| ``urdf`` | :mod:`.urdf` | ``.urdf`` + ``<stem>_meshes/*.stl`` |
| ``sdf`` | :mod:`.sdf` | ``.sdf`` (SDFormat 1.9) + ``<stem>_meshes/*.stl`` |
| ``mjcf`` | :mod:`.mjcf` | ``.xml`` / ``.mjcf`` (meshes inline) |
| ``scene`` | :mod:`.moveit` | ``.scene`` (MoveIt's text format) |
| ``glb`` | :mod:`.gltf` | ``.glb`` (binary) or ``.gltf`` (buffers embedded) |
| ``usd`` | :mod:`.usd` | ``.usda`` (text) or ``.usd`` / ``.usdc`` (binary), needs ``usd-core`` |

Outputs are atomic: every file is written into a temporary folder beside the target and
moved into place when all are complete.

Owns the world formats; imports the model, :mod:`worldmodel.pieces`, trimesh and, for USD
only, ``usd-core`` (the ``export`` extra, through :mod:`worldmodel.optional`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..primitives import PLANE_DEPTH

__all__ = ["FORMATS", "SUFFIXES", "ExportResult", "export", "format_for_path"]

# format -> the module (in this package) whose ``write(solids, out)`` writes it
FORMATS: dict[str, str] = {
    "urdf": "urdf", "sdf": "sdf", "mjcf": "mjcf", "scene": "moveit", "glb": "gltf", "usd": "usd",
}
SUFFIXES: dict[str, str] = {
    ".urdf": "urdf", ".sdf": "sdf", ".xml": "mjcf", ".mjcf": "mjcf", ".scene": "scene",
    ".glb": "glb", ".gltf": "glb", ".usda": "usd", ".usd": "usd", ".usdc": "usd",
}


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    Attributes
    ----------
    path : Path
        The main file.
    format : str
    files : tuple of Path
        Every file written (the main file first, then mesh files).
    bodies : int
        Bodies / links / objects / nodes holding geometry, one per primitive.
    solids : int
        Collision solids written (geoms, ``<collision>`` elements, shapes, prims).
    """

    path: Path
    format: str
    files: tuple[Path, ...]
    bodies: int
    solids: int


def format_for_path(path: str | os.PathLike, format: str | None = None) -> str:
    """The export format: ``format`` if given, else the one named by the file's suffix.

    Examples
    --------
    >>> format_for_path("world.xml"), format_for_path("w.out", "urdf")
    ('mjcf', 'urdf')
    """
    if format is not None:
        f = str(format).lower()
        if f not in FORMATS:
            raise InputError(f"unknown export format {format!r} (one of {', '.join(FORMATS)})")
        return f
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"cannot tell the export format from the suffix {suffix or '(none)'!r}: "
                         f"use one of {', '.join(SUFFIXES)} or --format", path)
    return SUFFIXES[suffix]


class OutputFolder:
    """A temporary folder beside the target; files written here are moved into place together."""

    def __init__(self, target: Path, tmp: Path) -> None:
        self.target = target
        self.tmp = tmp
        self.main = tmp / target.name
        self.sidecars: list[str] = []   # top-level folders beside the main file
        self.up = np.array([0.0, 0.0, 1.0])  # the scan frame's up direction (for Y-up formats)

    def sidecar(self, name: str) -> Path:
        """A folder that ends up beside the main file (for mesh files)."""
        d = self.tmp / name
        d.mkdir(exist_ok=True)
        if name not in self.sidecars:
            self.sidecars.append(name)
        return d


def _check_target(target: Path) -> None:
    if target.is_dir():
        raise InputError("is a directory, not an output file", target)
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the output folder: {e.strerror or e}", target) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError("the output folder is not writable", target)


@contextlib.contextmanager
def output_folder(path: str | os.PathLike) -> Iterator[OutputFolder]:
    """Write into a temporary folder beside ``path``; move everything into place on success.

    Sidecar folders are swapped in first (an old one is replaced whole), the main file
    last, so a reader never sees a main file that names missing meshes.
    """
    target = Path(path)
    _check_target(target)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror or e}", target) from None
    try:
        out = OutputFolder(target, tmp)
        yield out
        umask = os.umask(0)
        os.umask(umask)
        for name in out.sidecars:
            final = target.parent / name
            src = tmp / name
            for dirpath, _, files in os.walk(src):
                os.chmod(dirpath, 0o777 & ~umask)
                for f in files:
                    os.chmod(os.path.join(dirpath, f), 0o666 & ~umask)
            if final.is_dir() and not final.is_symlink():
                old = tmp / f".old-{name}"
                os.replace(final, old)
            elif final.exists():
                raise InputError(f"{final.name} beside the output is a file, not a folder of meshes", target)
            os.replace(src, final)
        os.chmod(out.main, 0o666 & ~umask)
        os.replace(out.main, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def export(model: Any, path: str | os.PathLike, format: str | None = None, *, margin: float | None = None,
           plane_thickness: float = PLANE_DEPTH, up: Any = (0.0, 0.0, 1.0)) -> ExportResult:
    """Write a world model as a file another tool loads.

    Parameters
    ----------
    model : WorldModel, sequence of Primitive, or path of a world-model JSON file
    path : str or os.PathLike
        The output file; its suffix chooses the format unless ``format`` is given.
    format : {"urdf", "sdf", "mjcf", "scene", "glb", "usd"}, optional
    margin : float, optional
        Passed to :func:`worldmodel.pieces.model_pieces` (inflation, in multiples of each
        primitive's rms); None keeps its default, 0 writes the bare fitted surfaces.
    plane_thickness : float, metres
        Thickness of the slab a bounded plane becomes, behind its normal.
    up : (3,) float
        The scan frame's up direction. glTF is +Y up: its root node turns ``up`` onto +Y
        (the default, +Z, is a -90 degree turn about X). The other formats keep the scan's
        frame (USD states ``upAxis = "Z"``).

    Returns
    -------
    ExportResult

    Raises
    ------
    InputError
        Unknown format or suffix, unwritable path, a model with no primitives.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from worldmodel.primitives import Box
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> r = export([Box(id=0, center=[0, 0, 0.5], size=[1, 1, 1])], d / "world.xml")
    >>> r.format, r.bodies, r.solids
    ('mjcf', 1, 1)
    """
    from ..model import WorldModel
    from .solids import export_solids

    fmt = format_for_path(path, format)
    up_vec = np.asarray(up, dtype=np.float64).reshape(-1)
    if up_vec.shape != (3,) or not np.all(np.isfinite(up_vec)) or np.linalg.norm(up_vec) == 0:
        raise InputError(f"up must be a non-zero direction x,y,z, got {up!r}")
    if isinstance(model, (str, os.PathLike)):
        source = model
        model = WorldModel.load(source)
        if not model.primitives:
            raise InputError("the model has no primitives: nothing to export", source)
    writer: Callable = import_module(f".{FORMATS[fmt]}", __name__).write
    solids = export_solids(model, margin=margin, plane_thickness=plane_thickness)
    target = Path(path)
    with output_folder(target) as out:
        out.up = up_vec / np.linalg.norm(up_vec)
        solid_count = writer(solids, out)
        files = [target] + [target.parent / name / f.name for name in out.sidecars
                            for f in sorted((out.tmp / name).iterdir())]
    bodies = len({s.primitive_id for s in solids})
    return ExportResult(target, fmt, tuple(files), bodies, int(solid_count))


class _CallableModule(type(contextlib)):
    """This package, callable as :func:`export`.

    ``worldmodel.export`` is both this package (its format modules import as
    ``worldmodel.export.urdf`` ...) and the function of the public API; importing a
    submodule binds the package to that name, so the package itself forwards calls.
    """

    def __call__(self, *args: Any, **kwargs: Any) -> ExportResult:
        return export(*args, **kwargs)


import sys as _sys  # noqa: E402

_sys.modules[__name__].__class__ = _CallableModule
