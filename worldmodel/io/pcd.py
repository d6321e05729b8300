"""PCD (Point Cloud Library) v0.5-v0.7: DATA ascii, binary and binary_compressed.

Format facts this reader relies on (PCL's ``pcd_io.cpp``):

- The header is text, one ``KEY values`` line each, ``#`` comments, ending at the
  ``DATA`` line; the data start right after that line's newline.
- ``binary``: point-major, each point the packed fields in header order (little endian).
- ``binary_compressed``: two little-endian uint32 (compressed size, uncompressed size),
  then an LZF block that decompresses to *field-major* data: all values of field 1,
  then all of field 2, ...
- Colours are PCL's packed ``0xAARRGGBB`` in a 4-byte field ``rgb`` or ``rgba``, stored
  either as uint32 or as the float with the same bits.
- ``HEIGHT > 1`` means an organized cloud in row-major order.
"""

from __future__ import annotations

import io
import os
import struct

import numpy as np

from ..errors import InputError
from ..scan import Scan
from ._common import RawCloud, file_bytes, finish, gather_attributes, pack_rgb, unpack_rgb

_TYPES = {
    ("F", 4): "<f4", ("F", 8): "<f8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
}
_KEYS = ("VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
         "VIEWPOINT", "POINTS", "DATA")
_MAX_HEADER = 1 << 16
# LZF never expands more than ~88x (a 3-byte back reference copies at most 264 bytes);
# a header claiming more is lying, and believing it would allocate absurd buffers.
_LZF_MAX_RATIO = 100


def read_pcd(path: str | os.PathLike) -> Scan:
    """Read a PCD file (any DATA encoding, any SIZE/TYPE/COUNT) into a Scan.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Scan
        Finite points as float64; ``rgb`` (N, 3) uint8 (and ``alpha`` for ``rgba``),
        ``normals`` (N, 3), ``curvature``, ``intensity`` and any other field under its
        name in ``attributes``; ``grid_shape`` for organized clouds; the VIEWPOINT.

    Raises
    ------
    InputError
        For a missing, truncated or malformed file, or a header that contradicts itself
        or the data.
    """
    # Arbitrary file bytes may hold signalling NaNs or out-of-range values; casting them is
    # not an error of ours, and numpy's warnings about it would only be noise.
    with np.errstate(invalid="ignore", over="ignore"):
        return finish(parse_pcd(file_bytes(path), path), path)


def parse_pcd(data: bytes, path: str | os.PathLike) -> RawCloud:
    """Parse the bytes of a PCD file into a :class:`RawCloud` (every point, in file order)."""
    header, start = _parse_header(data, path)
    names, dtypes, counts = _fields(header, path)
    width, height, npoints = _dimensions(header, path)
    viewpoint = _viewpoint(header, path)
    encoding = header["DATA"][0].lower() if header["DATA"] else ""
    if encoding == "ascii":
        columns = _read_ascii(data[start:], names, dtypes, counts, npoints, path)
    elif encoding == "binary":
        columns = _read_binary(data, start, names, dtypes, counts, npoints, path)
    elif encoding == "binary_compressed":
        columns = _read_compressed(data, start, names, dtypes, counts, npoints, path)
    else:
        raise InputError(f"unknown DATA encoding {' '.join(header['DATA'])!r} "
                         "(expected ascii, binary or binary_compressed)", path)
    for axis in "xyz":
        if axis not in columns:
            raise InputError(f"no {axis!r} field (FIELDS {' '.join(header['FIELDS'])})", path)
        if columns[axis].ndim != 1:
            raise InputError(f"field {axis!r} must have COUNT 1", path)
    points = np.column_stack([columns[a].astype(np.float64) for a in "xyz"])
    return RawCloud(
        points=points,
        attributes=_attributes(columns, path),
        grid_shape=(height, width) if height > 1 else None,
        viewpoint=viewpoint,
    )


def _parse_header(data: bytes, path) -> tuple[dict[str, list[str]], int]:
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        if pos >= len(data) or pos > _MAX_HEADER:
            if not data:
                raise InputError("empty file", path)
            what = "no DATA line" if header else "no PCD header"
            raise InputError(f"not a PCD file: {what}", path)
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        raw_line = data[pos:end]
        pos = end + 1
        try:
            line = raw_line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise InputError("not a PCD file: the header is not text", path) from None
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        key = key.upper()
        if key not in _KEYS:
            raise InputError(f"not a PCD file: unexpected header line {line[:40]!r}", path)
        header["FIELDS" if key == "COLUMNS" else key] = values
        if key == "DATA":
            return header, pos


def _ints(header, key, path) -> list[int]:
    try:
        return [int(v) for v in header[key]]
    except ValueError:
        raise InputError(f"header {key} must hold integers, got {' '.join(header[key])!r}", path) from None


def _fields(header, path) -> tuple[list[str], list[np.dtype], list[int]]:
    if "FIELDS" not in header or not header["FIELDS"]:
        raise InputError("header has no FIELDS line", path)
    names = list(header["FIELDS"])
    n = len(names)
    for key in ("SIZE", "TYPE"):
        if key not in header:
            raise InputError(f"header has no {key} line", path)
        if len(header[key]) != n:
            raise InputError(f"header {key} has {len(header[key])} entries for {n} FIELDS", path)
    sizes = _ints(header, "SIZE", path)
    counts = _ints(header, "COUNT", path) if "COUNT" in header else [1] * n
    if len(counts) != n:
        raise InputError(f"header COUNT has {len(counts)} entries for {n} FIELDS", path)
    if any(c < 1 for c in counts):
        raise InputError("header COUNT entries must be positive", path)
    dtypes = []
    for name, size, typ in zip(names, sizes, header["TYPE"]):
        key = (typ.upper(), size)
        if key not in _TYPES:
            raise InputError(f"field {name!r} has unsupported TYPE {typ} SIZE {size}", path)
        dtypes.append(np.dtype(_TYPES[key]))
    seen: set[str] = set()
    for i, name in enumerate(names):
        if name.strip("_") == "":  # PCL's padding fields: any number of them, all named "_"
            names[i] = f"_{i}"
        elif name in seen:
            raise InputError(f"field {name!r} appears twice in FIELDS", path)
        seen.add(names[i])
    return names, dtypes, counts


def _dimensions(header, path) -> tuple[int, int, int]:
    width = _ints(header, "WIDTH", path)[0] if header.get("WIDTH") else None
    height = _ints(header, "HEIGHT", path)[0] if header.get("HEIGHT") else 1
    points = _ints(header, "POINTS", path)[0] if header.get("POINTS") else None
    if width is None and points is None:
        raise InputError("header has neither WIDTH nor POINTS", path)
    if width is None:
        width = points
    if points is None:
        points = width * height
    if width < 0 or height < 1 or points < 0:
        raise InputError(f"header has impossible dimensions WIDTH {width} HEIGHT {height} POINTS {points}", path)
    if points != width * height:
        raise InputError(f"header says POINTS {points} but WIDTH*HEIGHT = {width}*{height} = {width * height}", path)
    return width, height, points


def _viewpoint(header, path) -> np.ndarray | None:
    if "VIEWPOINT" not in header:
        return None
    try:
        vp = np.array([float(v) for v in header["VIEWPOINT"]])
    except ValueError:
        raise InputError(f"header VIEWPOINT must hold 7 numbers, got {' '.join(header['VIEWPOINT'])!r}", path) from None
    if vp.shape != (7,) or not np.all(np.isfinite(vp)):
        raise InputError(f"header VIEWPOINT must hold 7 finite numbers (tx ty tz qw qx qy qz), got {len(vp)}", path)
    return vp


def _shaped(values: np.ndarray, count: int) -> np.ndarray:
    return values if count == 1 else values.reshape(-1, count)


def _read_binary(data, start, names, dtypes, counts, npoints, path) -> dict[str, np.ndarray]:
    offsets = np.concatenate([[0], np.cumsum([d.itemsize * c for d, c in zip(dtypes, counts)])])
    point_size = int(offsets[-1])
    need = npoints * point_size
    have = len(data) - start
    if have < need:
        raise InputError(f"truncated: the header promises {npoints} points ({need} bytes of binary data), "
                         f"the file holds {have} bytes", path)
    record = np.dtype({
        "names": names,
        "formats": [d if c == 1 else (d, (c,)) for d, c in zip(dtypes, counts)],
        "offsets": [int(o) for o in offsets[:-1]],
        "itemsize": point_size,
    })
    rec = np.frombuffer(data, dtype=record, count=npoints, offset=start)
    return {name: rec[name] for name in names}


def _read_compressed(data, start, names, dtypes, counts, npoints, path) -> dict[str, np.ndarray]:
    import lzf

    if len(data) - start < 8:
        raise InputError("truncated: binary_compressed data lack their 8-byte size prefix", path)
    compressed, uncompressed = struct.unpack_from("<II", data, start)
    sizes = [d.itemsize * c * npoints for d, c in zip(dtypes, counts)]
    need = sum(sizes)
    if uncompressed != need:
        raise InputError(f"header promises {npoints} points ({need} bytes) but the compressed block "
                         f"holds {uncompressed} bytes", path)
    body = data[start + 8:start + 8 + compressed]
    if len(body) < compressed:
        raise InputError(f"truncated: the compressed block should be {compressed} bytes, "
                         f"the file holds {len(body)}", path)
    if need == 0:
        return {name: np.zeros((0,) if c == 1 else (0, c), d) for name, d, c in zip(names, dtypes, counts)}
    if uncompressed > _LZF_MAX_RATIO * compressed + 64:
        raise InputError(f"corrupt binary_compressed data: {compressed} bytes cannot expand to {uncompressed}", path)
    try:
        raw = lzf.decompress(body, uncompressed)
    except ValueError:
        raw = None
    if raw is None or len(raw) != uncompressed:
        raise InputError("corrupt binary_compressed data (LZF decompression failed)", path)
    columns = {}
    offset = 0
    for name, d, c, size in zip(names, dtypes, counts, sizes):
        columns[name] = _shaped(np.frombuffer(raw, dtype=d, count=npoints * c, offset=offset), c)
        offset += size
    return columns


def _read_ascii(text_bytes, names, dtypes, counts, npoints, path) -> dict[str, np.ndarray]:
    try:
        text = text_bytes.decode("ascii")
    except UnicodeDecodeError:
        raise InputError("DATA ascii holds bytes that are not text", path) from None
    # Integers parse as their own type (exact up to 64 bits, range-checked by numpy);
    # floats as float64, then narrowed, so PCL's integer-printed rgb survives (see below).
    record = np.dtype({
        "names": names,
        "formats": [(np.float64 if d.kind == "f" else d) if c == 1 else ((np.float64 if d.kind == "f" else d), (c,))
                    for d, c in zip(dtypes, counts)],
    })
    if text.strip():
        try:
            table = np.loadtxt(io.StringIO(text), dtype=record, ndmin=1, comments="#")
        except ValueError as e:
            raise InputError(f"malformed ascii data: {_first_line(e)}", path) from None
    else:
        table = np.zeros(0, dtype=record)
    rows = len(table)
    if rows != npoints:
        what = "truncated" if rows < npoints else "lying header"
        raise InputError(f"{what}: the header promises {npoints} points, the data hold {rows} rows", path)
    columns = {}
    for name, d in zip(names, dtypes):
        values = table[name]
        if name in ("rgb", "rgba") and d.kind == "f" and d.itemsize == 4 and values.ndim == 1:
            columns[name] = _ascii_packed_colour(values)
        else:
            columns[name] = values.astype(d)
    return columns


def _ascii_packed_colour(values: np.ndarray) -> np.ndarray:
    """PCL writes a float ``rgb`` in ascii either as the float or as the uint32 of its bits.

    A packed float is almost never a whole number (that needs alpha >= 0x3F and zero low
    mantissa bits), while opaque colours are NaN as floats, which is why PCL prints them as
    integers; so whole numbers in [0, 2**32) are read as the packed uint32 itself.
    """
    if (np.all(np.isfinite(values)) and np.all(values == np.rint(values))
            and values.min(initial=0) >= 0 and values.max(initial=0) < 2**32):
        return values.astype(np.uint32)
    return values.astype(np.float32).view(np.uint32)


def _attributes(columns: dict[str, np.ndarray], path) -> dict[str, np.ndarray]:
    fields: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        if name in ("x", "y", "z") or name.startswith("_"):
            continue
        if name in ("rgb", "rgba") and values.ndim == 2 and values.dtype == np.uint8 and values.shape[1] in (3, 4):
            fields["rgb"] = np.array(values[:, :3])  # plain bytes (U1 COUNT 3 or 4), not PCL-packed
            if values.shape[1] == 4:
                fields["alpha"] = np.array(values[:, 3])
        elif name in ("rgb", "rgba"):
            if values.ndim != 1 or values.dtype.itemsize != 4:
                raise InputError(f"field {name!r} must be one packed 4-byte value per point "
                                 "(or U1 with COUNT 3 or 4)", path)
            packed = values.view(np.uint32) if values.dtype.kind == "f" else values.astype(np.uint32)
            rgb, alpha = unpack_rgb(packed)
            fields["rgb"] = rgb
            if name == "rgba":
                fields["alpha"] = alpha
        else:
            fields[name] = np.array(values)  # own the memory: the file's bytes can go
    return gather_attributes(fields)


def _first_line(e: Exception) -> str:
    return str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__


def write_pcd(path: str | os.PathLike, points: np.ndarray, *, rgb: np.ndarray | None = None,
              normals: np.ndarray | None = None, grid_shape: tuple[int, int] | None = None,
              viewpoint: np.ndarray | None = None) -> None:
    """Write points (NaN allowed) as a binary PCD v0.7, atomically.

    Parameters
    ----------
    points : (M, 3) float, metres
        Every point in file order; organized clouds in row-major order.
    rgb : (M, 3) uint8, optional
        Written as PCL's packed float ``rgb`` (alpha 255).
    normals : (M, 3) float, optional
        Written as ``normal_x normal_y normal_z``.
    grid_shape : (H, W), optional
        Organized clouds: ``H * W == M``.
    viewpoint : (7,) float, optional
        ``tx ty tz qw qx qy qz``.
    """
    from ..atomic import write_bytes

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = len(pts)
    h, w = (1, m) if grid_shape is None else (int(grid_shape[0]), int(grid_shape[1]))
    if h * w != m:
        raise InputError(f"grid {h}x{w} does not match {m} points", path)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("normal_x", "<f4"), ("normal_y", "<f4"), ("normal_z", "<f4")]
    if rgb is not None:
        fields += [("rgb", "<u4")]
    rec = np.empty(m, dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts.T
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64).reshape(m, 3)
        rec["normal_x"], rec["normal_y"], rec["normal_z"] = n.T
    if rgb is not None:
        rec["rgb"] = pack_rgb(np.asarray(rgb).reshape(m, 3))
    vp = np.array([0, 0, 0, 1, 0, 0, 0], float) if viewpoint is None else np.asarray(viewpoint, float)
    names = [f for f, _ in fields]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(names)}\nSIZE {' '.join('4' for _ in names)}\n"
        f"TYPE {' '.join('U' if f == 'rgb' else 'F' for f in names)}\nCOUNT {' '.join('1' for _ in names)}\n"
        f"WIDTH {w}\nHEIGHT {h}\nVIEWPOINT {' '.join(repr(float(v)) for v in vp)}\nPOINTS {m}\nDATA binary\n"
    )
    write_bytes(path, header.encode("ascii") + rec.tobytes())
