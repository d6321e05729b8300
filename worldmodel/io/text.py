"""XYZ / CSV / TXT point tables: 3 or more numeric columns, one point per row.

Columns are separated by whitespace, commas or semicolons; ``#`` starts a comment. An
optional first line of column names is recognised by not being numeric: with it, columns
named ``x y z`` (any case) are the coordinates and the others become attributes by name
(``nx ny nz`` / ``normal_x..z`` -> ``normals``, ``red green blue`` / ``r g b`` -> ``rgb``,
``intensity``, ...). Without it, the first three columns are x y z and any further
columns are kept as ``attributes["extra_columns"]`` (N, k) float64.
"""

from __future__ import annotations

import io
import os
import re

import numpy as np

from ..errors import InputError
from ..scan import Scan
from ._common import RawCloud, file_bytes, finish, gather_attributes

_SEPARATORS = re.compile(r"[,;]")


def read_text(path: str | os.PathLike) -> Scan:
    """Read an XYZ/CSV/TXT point table into a Scan.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Scan

    Raises
    ------
    InputError
        Empty file, fewer than 3 numeric columns, ragged rows, non-numeric values.
    """
    return finish(parse_text(file_bytes(path), path), path)


def decode_text(data: bytes, path) -> str:
    """Bytes -> text (UTF-8, BOM dropped), or an InputError for binary garbage."""
    if not data.strip():
        raise InputError("empty file", path)
    if b"\x00" in data[:4096]:
        raise InputError("not a text file (it holds NUL bytes)", path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not a text file (not valid UTF-8)", path) from None


def _first_content_line(text: str) -> tuple[str, int]:
    """The first line that is neither blank nor a comment, and the offset after it."""
    pos = 0
    while pos < len(text):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        line = text[pos:end].strip()
        if line and not line.startswith("#"):
            return line, end + 1
        pos = end + 1
    return "", len(text)


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def parse_text(data: bytes, path: str | os.PathLike) -> RawCloud:
    """Parse a point table into a :class:`RawCloud`."""
    text = _SEPARATORS.sub(" ", decode_text(data, path))
    first, after = _first_content_line(text)
    if not first:
        raise InputError("the file holds no points", path)
    names = None
    if not all(_is_number(t) for t in first.split()):
        names = [t.strip("\"'").lower() for t in first.split()]
        text = text[after:]
        if not _first_content_line(text)[0]:
            raise InputError("the file holds no points (only a header line)", path)
    try:
        table = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, comments="#")
    except ValueError as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else "unreadable"
        raise InputError(f"malformed point table: {msg}", path) from None
    if table.size == 0:
        raise InputError("the file holds no points", path)
    ncols = table.shape[1]
    if ncols < 3:
        raise InputError(f"a point table needs at least 3 numeric columns (x y z), found {ncols}", path)
    if names is None:
        points = table[:, :3]
        attributes = {"extra_columns": table[:, 3:]} if ncols > 3 else {}
        return RawCloud(points=points, attributes=attributes)
    if len(names) != ncols:
        raise InputError(f"the header names {len(names)} columns, the rows have {ncols}", path)
    if len(set(names)) != len(names):
        raise InputError("the header names a column twice", path)
    if all(a in names for a in "xyz"):
        xyz = [names.index(a) for a in "xyz"]
    else:
        xyz = [0, 1, 2]
    points = table[:, xyz]
    fields = {n: table[:, i] for i, n in enumerate(names) if i not in xyz}
    return RawCloud(points=points, attributes=gather_attributes(fields))


def write_text(path: str | os.PathLike, points: np.ndarray, *, normals: np.ndarray | None = None,
               rgb: np.ndarray | None = None) -> None:
    """Write a point table with a header line (comma-separated for ``.csv``), atomically."""
    from ..atomic import atomic_open

    cols = [np.asarray(points, dtype=np.float64).reshape(-1, 3)]
    names = ["x", "y", "z"]
    if normals is not None:
        cols.append(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
        names += ["nx", "ny", "nz"]
    if rgb is not None:
        cols.append(np.asarray(rgb).reshape(-1, 3).astype(np.float64))
        names += ["red", "green", "blue"]
    sep = "," if str(path).lower().endswith(".csv") else " "
    with atomic_open(path, "w", encoding="utf-8") as fh:
        np.savetxt(fh, np.hstack(cols), fmt="%.17g", delimiter=sep, header=sep.join(names), comments="")
