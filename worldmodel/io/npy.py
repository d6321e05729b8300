"""NPY point arrays: (N, 3) (or (N, 3 + k)), organized (H, W, 3), or structured with x y z fields."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ..scan import Scan
from ._common import RawCloud, finish, gather_attributes


def load_array(path: str | os.PathLike) -> np.ndarray:
    """``np.load`` without pickles, with every failure as an InputError naming the file."""
    try:
        with open(path, "rb") as fh:
            if not fh.read(1):
                raise InputError("empty file", path)
            fh.seek(0)
            _check_header_size(fh, path)
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except IsADirectoryError:
        raise InputError("is a directory, not an NPY file", path) from None
    except Exception as e:  # a corrupt header can fail inside numpy's parser in many ways
        msg = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
        raise InputError(f"not a readable NPY file: {msg}", path) from None


def _check_header_size(fh, path) -> None:
    """Reject a header whose shape needs more bytes than the file holds, before numpy
    allocates the array it describes (a header may claim 10^12 rows over a few bytes)."""
    from numpy.lib import format as npformat

    version = npformat.read_magic(fh)
    # version 3.0 is 2.0 with a UTF-8 header: the same layout for these ASCII fields
    read_header = {(1, 0): npformat.read_array_header_1_0, (2, 0): npformat.read_array_header_2_0,
                   (3, 0): npformat.read_array_header_2_0}.get(version)
    if read_header is None:
        return  # let np.load name the version it does not know
    # numpy reads the header length it is told before it checks it: check it first
    start = fh.tell()
    width = 2 if version == (1, 0) else 4
    raw = fh.read(width)
    size = os.fstat(fh.fileno()).st_size
    if len(raw) < width:
        raise InputError("truncated NPY header", path)
    header_length = int.from_bytes(raw, "little")
    if header_length > size - start - width:
        raise InputError(f"the NPY header claims {header_length} header bytes, the file holds "
                         f"{size - start - width}", path)
    fh.seek(start)
    shape, _, dtype = read_header(fh)
    if dtype.hasobject:
        return  # refused by np.load(allow_pickle=False)
    need = int(np.prod(shape, dtype=object)) * dtype.itemsize
    have = size - fh.tell()
    if need > have:
        raise InputError(f"the NPY header claims shape {shape} of {dtype} ({need} bytes), the file holds "
                         f"{have} bytes of data", path)


def read_npy(path: str | os.PathLike) -> Scan:
    """Read an NPY point array into a Scan.

    Parameters
    ----------
    path : str or os.PathLike
        Holding an (N, 3) array (extra columns kept as ``attributes["extra_columns"]``),
        an (H, W, 3) organized grid (H > 1 gives ``grid_shape``), or a structured (N,)
        array with fields ``x y z`` (other fields kept as attributes by name).

    Returns
    -------
    Scan

    Raises
    ------
    InputError
        Unreadable file, object/complex/text dtype, or a shape that is not a point array.
    """
    return finish(parse_array(load_array(path), path), path)


def parse_array(a: np.ndarray, path) -> RawCloud:
    """An array from an NPY file -> :class:`RawCloud`."""
    if a.dtype.names:
        if a.ndim != 1 or not all(n in a.dtype.names for n in "xyz"):
            raise InputError(f"a structured NPY array must be 1-D with fields x y z, got fields {a.dtype.names}", path)
        points = np.column_stack([a[n].astype(np.float64) for n in "xyz"])
        return RawCloud(points=points, attributes=gather_attributes({n: np.array(a[n]) for n in a.dtype.names}))
    if a.dtype.kind not in "biuf":
        raise InputError(f"NPY points must be numeric, got dtype {a.dtype}", path)
    a = a.astype(np.float64, copy=False)
    if a.ndim == 3 and a.shape[2] == 3:
        h, w = a.shape[:2]
        return RawCloud(points=a.reshape(-1, 3), grid_shape=(h, w) if h > 1 else None)
    if a.ndim == 2 and a.shape[1] >= 3:
        attributes = {"extra_columns": a[:, 3:]} if a.shape[1] > 3 else {}
        return RawCloud(points=a[:, :3], attributes=attributes)
    raise InputError(f"NPY points must have shape (N, 3) or (H, W, 3), got {a.shape}", path)
