"""Scan files in and out: one reader per format, chosen by the file's suffix.

==========================  ===========================================================
suffix                      format
==========================  ===========================================================
``.pcd``                    PCL point cloud, DATA ascii / binary / binary_compressed
``.ply``                    Stanford PLY, ascii / binary little / big endian
``.xyz`` ``.csv`` ``.txt``  point tables, 3+ numeric columns, optional header line
``.npy``                    (N, 3) or organized (H, W, 3) arrays
==========================  ===========================================================

Every reader drops non-finite points (counted in ``Scan.input_points``, mapped back by
``Scan.source_index``) and reports every malformed file as one
:class:`~worldmodel.errors.InputError` naming the file and the problem.

Owns the file formats of scans and labels; imports only numpy, :mod:`worldmodel.scan`,
:mod:`worldmodel.errors`, :mod:`worldmodel.tolerances` and :mod:`worldmodel.atomic`.
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..scan import Scan
from ..tolerances import MAX_COORDINATE
from .npy import load_array, read_npy
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .text import decode_text, read_text, write_text

READERS: dict[str, Callable[[str | os.PathLike], Scan]] = {
    ".pcd": read_pcd,
    ".ply": read_ply,
    ".xyz": read_text,
    ".csv": read_text,
    ".txt": read_text,
    ".npy": read_npy,
}

__all__ = ["READERS", "check_magnitude", "load_labels", "load_scan", "save_points"]


def _check_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_dir():
        raise InputError("is a directory, not a file", path)
    if not p.exists():
        raise InputError("no such file", path)
    return p


def _suffixes() -> str:
    return ", ".join(READERS)


def load_scan(path: str | os.PathLike) -> Scan:
    """Read a scan file of any supported format (chosen by suffix).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.pcd``, ``.ply``, ``.xyz``, ``.csv``, ``.txt`` or ``.npy`` file.

    Returns
    -------
    Scan
        ``points`` (N, 3) float64, metres, scan frame: the finite points in file order;
        ``input_points`` counts every point the file held; ``source_index`` maps each
        finite point to its index in the file; organized clouds keep ``grid_shape``
        (H, W) and ``grid_index``; optional attributes, VIEWPOINT and faces as read.

    Raises
    ------
    InputError
        Missing file, directory, unknown suffix, or any malformed content (truncated,
        a header that contradicts itself or the data, garbage, empty), in one line that
        names the file.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "three.xyz"
    >>> _ = path.write_text("x y z\\n0 0 1\\n1 0 1\\nnan 0 1\\n")
    >>> scan = load_scan(path)
    >>> len(scan), scan.input_points, scan.source_index.tolist()
    (2, 3, [0, 1])
    >>> load_scan(path.with_suffix(".pcd"))
    Traceback (most recent call last):
    ...
    worldmodel.errors.InputError: .../three.pcd: no such file
    """
    p = _check_file(path)
    reader = READERS.get(p.suffix.lower())
    if reader is None:
        raise InputError(f"unknown scan format {p.suffix or '(no suffix)'!r} (known: {_suffixes()})", path)
    try:
        scan = reader(path)
    except InputError:
        raise
    except (ValueError, IndexError, KeyError, struct.error, OverflowError, MemoryError) as e:
        # A defect the format checks missed must still reach the user as one line.
        raise InputError(f"malformed {p.suffix.lower()[1:].upper()} file: {e.__class__.__name__}: {e}", path) from None
    check_magnitude(scan.points, path)
    return scan


def check_magnitude(points: np.ndarray, path: str | os.PathLike) -> None:
    """Reject coordinates beyond what a range scan can hold (:data:`MAX_COORDINATE` metres).

    Raises
    ------
    InputError
        Naming the file, the largest coordinate, and the likely cause (other units).

    Examples
    --------
    >>> check_magnitude(np.zeros((3, 3)), "scan.xyz")
    >>> check_magnitude(np.full((1, 3), 1e30), "scan.xyz")
    Traceback (most recent call last):
    ...
    worldmodel.errors.InputError: scan.xyz: coordinates reach 1e+30, beyond any scan (|x| <= 1e+07 m): ...
    """
    if len(points) == 0:
        return
    largest = float(np.abs(points).max())
    if largest > MAX_COORDINATE:
        raise InputError(f"coordinates reach {largest:.3g}, beyond any scan (|x| <= {MAX_COORDINATE:.0e} m): "
                         "a file in other units or a corrupt one (see --units)", path)


def load_labels(path: str | os.PathLike, n_points: int) -> np.ndarray:
    """Read per-point segment labels: one integer per input point, in file order.

    Parameters
    ----------
    path : str or os.PathLike
        An ``.npy`` array of shape (n_points,) or (n_points, 1) with integer (or
        whole-number float / bool) values, or a text file of whitespace/comma separated
        integers (``#`` comments allowed).
    n_points : int
        The scan's ``input_points`` (labels refer to every point of the file, finite or
        not).

    Returns
    -------
    (n_points,) int64

    Raises
    ------
    InputError
        Missing or unreadable file, a non-integer value, or the wrong number of labels.
    """
    p = _check_file(path)
    if p.suffix.lower() == ".npy":
        a = load_array(path)
        if a.dtype.kind not in "biuf":
            raise InputError(f"labels must be integers, got dtype {a.dtype}", path)
        if a.ndim == 2 and a.shape[1] == 1:
            a = a[:, 0]
        if a.ndim != 1:
            raise InputError(f"labels must be a 1-D array, got shape {a.shape}", path)
        if a.dtype.kind == "f" and not (np.all(np.isfinite(a)) and np.all(a == np.rint(a))):
            raise InputError("labels must be integers, the array holds fractional or non-finite values", path)
        if a.dtype.kind in "fu" and a.size and float(np.max(np.abs(a))) >= 2.0**63:
            raise InputError("labels must fit in 64 bits", path)
        labels = a.astype(np.int64)
    else:
        from ._common import file_bytes

        text = decode_text(file_bytes(path), path)
        text = re.sub(r"#[^\n]*", " ", text)
        tokens = re.sub(r"[,;]", " ", text).split()
        try:
            labels = np.array(tokens, dtype=np.int64)
        except (ValueError, OverflowError):
            bad = next((t for t in tokens if not re.fullmatch(r"[+-]?\d+", t)), None)
            if bad is None:  # integer syntax, but beyond int64
                bad = max(tokens, key=len)
                raise InputError(f"labels must fit in 64 bits, found {bad[:20]!r}", path) from None
            raise InputError(f"labels must be integers, found {bad[:20]!r}", path) from None
    if len(labels) != n_points:
        raise InputError(f"holds {len(labels)} labels for {n_points} input points", path)
    return labels


def save_points(path: str | os.PathLike, points: np.ndarray, *, rgb: np.ndarray | None = None,
                normals: np.ndarray | None = None, grid_shape: tuple[int, int] | None = None,
                viewpoint: np.ndarray | None = None) -> None:
    """Write points to a scan file by suffix, atomically (NaN points allowed).

    Parameters
    ----------
    path : str or os.PathLike
        ``.pcd`` (binary, keeps grid and viewpoint), ``.ply`` (binary, float64),
        ``.xyz`` / ``.txt`` / ``.csv`` (with a header line), ``.npy`` ((H, W, 3) when
        organized).
    points : (M, 3) or (H, W, 3) float, metres
    rgb : (M, 3) uint8, optional
    normals : (M, 3) float, optional
    grid_shape : (H, W), optional
        Organized order (taken from ``points`` when it is (H, W, 3)).
    viewpoint : (7,) float, optional (PCD only)

    Raises
    ------
    InputError
        Unknown suffix, or an option the format cannot hold.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 3 and pts.shape[2] == 3 and grid_shape is None:
        grid_shape = pts.shape[:2]
    pts = pts.reshape(-1, 3)
    suffix = Path(path).suffix.lower()
    if suffix == ".pcd":
        write_pcd(path, pts, rgb=rgb, normals=normals, grid_shape=grid_shape, viewpoint=viewpoint)
    elif suffix == ".ply":
        write_ply(path, pts, normals=normals, rgb=rgb)
    elif suffix in (".xyz", ".txt", ".csv"):
        write_text(path, pts, normals=normals, rgb=rgb)
    elif suffix == ".npy":
        if rgb is not None or normals is not None:
            raise InputError("NPY point files hold coordinates only (no rgb or normals)", path)
        from ..atomic import atomic_path

        with atomic_path(path) as tmp:
            np.save(tmp, pts.reshape(*grid_shape, 3) if grid_shape is not None else pts)
    else:
        raise InputError(f"unknown point file format {suffix or '(no suffix)'!r} (known: {_suffixes()})", path)
