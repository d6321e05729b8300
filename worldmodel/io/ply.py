"""PLY (Stanford polygon format): ascii, binary_little_endian and binary_big_endian.

Reads the ``vertex`` element (``x y z``, optional normals ``nx ny nz``, colours ``red green
blue [alpha]``, any other scalar property under its name) and the ``face`` element
(``vertex_indices`` or ``vertex_index`` lists; polygons are split into triangle fans).
Other elements are skipped. Every element with fixed-size records is read with one
``numpy`` call; list properties whose lengths vary (mixed polygons) fall back to a loop
over those records only.
"""

from __future__ import annotations

import os
import struct

import numpy as np

from ..errors import InputError
from ..scan import Scan
from ._common import RawCloud, file_bytes, finish, gather_attributes

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 1 << 16
_FACE_LISTS = ("vertex_indices", "vertex_index")


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name = name
        self.count = count
        # (name, dtype) for scalars, (name, count dtype, item dtype) for lists
        self.props: list[tuple] = []

    @property
    def has_lists(self) -> bool:
        return any(len(p) == 3 for p in self.props)


def read_ply(path: str | os.PathLike) -> Scan:
    """Read a PLY file's vertices (and faces, normals, colours) into a Scan.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Scan
        Finite vertices as float64 points; ``faces`` (F, 3) re-indexed to them (faces
        touching a non-finite vertex dropped); ``normals``, ``rgb`` and other vertex
        properties in ``attributes``.

    Raises
    ------
    InputError
        For a missing, truncated or malformed file.
    """
    # Arbitrary file bytes may hold signalling NaNs or out-of-range values; casting them is
    # not an error of ours, and numpy's warnings about it would only be noise.
    with np.errstate(invalid="ignore", over="ignore"):
        return finish(parse_ply(file_bytes(path), path), path)


def parse_ply(data: bytes, path: str | os.PathLike) -> RawCloud:
    """Parse the bytes of a PLY file into a :class:`RawCloud`."""
    fmt, elements, start = _parse_header(data, path)
    if not any(e.name == "vertex" for e in elements):
        raise InputError("no 'vertex' element in the header", path)
    wanted = {"vertex", "face"}
    last_needed = max(i for i, e in enumerate(elements) if e.name in wanted)
    parsed: dict[str, dict[str, np.ndarray]] = {}
    if fmt is None:
        tokens = data[start:].split()
        pos = 0
        for e in elements[:last_needed + 1]:
            parsed[e.name], pos = _ascii_element(tokens, pos, e, path)
    else:
        pos = start
        for e in elements[:last_needed + 1]:
            parsed[e.name], pos = _binary_element(data, pos, e, fmt, path)
    vertex = parsed["vertex"]
    for axis in "xyz":
        if axis not in vertex:
            raise InputError(f"the vertex element has no {axis!r} property", path)
    points = np.column_stack([np.asarray(vertex[a], dtype=np.float64) for a in "xyz"])
    faces = None
    if "face" in parsed:
        lists = [k for k in _FACE_LISTS if k in parsed["face"]]
        if lists:
            faces = parsed["face"][lists[0]]
    scalars = {p[0] for p in next(e for e in elements if e.name == "vertex").props if len(p) == 2}
    attributes = gather_attributes({k: np.array(v) for k, v in vertex.items() if k in scalars})
    return RawCloud(points=points, attributes=attributes, faces=faces)


def _parse_header(data: bytes, path) -> tuple[str | None, list[_Element], int]:
    if not data:
        raise InputError("empty file", path)
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise InputError("not a PLY file: it does not start with 'ply'", path)
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if end < 0:
        raise InputError("not a PLY file: no end_header line", path)
    nl = data.find(b"\n", end)
    if nl < 0:
        raise InputError("truncated: nothing after end_header", path)
    try:
        lines = data[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise InputError("not a PLY file: the header is not text", path) from None
    fmt: str | None | bool = False
    elements: list[_Element] = []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in _FORMATS:
                raise InputError(f"unknown PLY format {' '.join(words[1:])!r}", path)
            fmt = _FORMATS[words[1]]
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise InputError(f"malformed header line {line.strip()!r}", path)
            elements.append(_Element(words[1], int(words[2])))
        elif key == "property":
            if not elements:
                raise InputError("a property comes before any element", path)
            if len(words) == 5 and words[1] == "list":
                if words[2] not in _TYPES or words[3] not in _TYPES:
                    raise InputError(f"unknown property type in {line.strip()!r}", path)
                elements[-1].props.append((words[4], np.dtype(_TYPES[words[2]]), np.dtype(_TYPES[words[3]])))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1].props.append((words[2], np.dtype(_TYPES[words[1]])))
            else:
                raise InputError(f"malformed property line {line.strip()!r}", path)
        else:
            raise InputError(f"unexpected header line {line.strip()[:40]!r}", path)
    if fmt is False:
        raise InputError("no format line in the header", path)
    return fmt, elements, nl + 1  # type: ignore[return-value]


def _triangle_fans(polys: np.ndarray) -> np.ndarray:
    """(F, L) polygons -> (F * (L - 2), 3) triangles (fans about each first vertex)."""
    f, n = polys.shape
    if n < 3:
        return np.zeros((0, 3), dtype=np.int64)
    k = np.arange(1, n - 1)
    tris = np.stack([np.repeat(polys[:, :1], n - 2, axis=1), polys[:, k], polys[:, k + 1]], axis=2)
    return tris.reshape(-1, 3).astype(np.int64)


def _fan_list(polys: list[np.ndarray]) -> np.ndarray:
    tris = [_triangle_fans(np.asarray(p, dtype=np.int64).reshape(1, -1)) for p in polys]
    return np.concatenate(tris) if tris else np.zeros((0, 3), dtype=np.int64)


def _record_dtype(e: _Element, order: str, lengths: dict[str, int]) -> np.dtype:
    names, formats = [], []
    for p in e.props:
        if len(p) == 2:
            names.append(p[0])
            formats.append(p[1].newbyteorder(order))
        else:
            names += [f"{p[0]}__n", p[0]]
            formats += [p[1].newbyteorder(order), (p[2].newbyteorder(order), (lengths[p[0]],))]
    return np.dtype({"names": names, "formats": formats})


def _binary_element(data: bytes, pos: int, e: _Element, order: str, path) -> tuple[dict, int]:
    if not e.has_lists:
        rec = np.dtype({"names": [p[0] for p in e.props], "formats": [p[1].newbyteorder(order) for p in e.props]})
        need = rec.itemsize * e.count
        if len(data) - pos < need:
            raise InputError(f"truncated: the {e.name!r} element needs {need} bytes, "
                             f"the file holds {len(data) - pos}", path)
        arr = np.frombuffer(data, dtype=rec, count=e.count, offset=pos)
        return {n: arr[n] for n in arr.dtype.names}, pos + need
    if e.count == 0:
        return {p[0]: np.zeros((0, 3), np.int64) for p in e.props if len(p) == 3}, pos
    # Guess that every record's lists are as long as the first record's (triangle meshes).
    lengths: dict[str, int] = {}
    q = pos
    for p in e.props:
        size = p[1].itemsize
        if len(data) < q + size:
            raise InputError(f"truncated inside the {e.name!r} element", path)
        if len(p) == 2:
            q += size
        else:
            n = int(np.frombuffer(data, p[1].newbyteorder(order), 1, q)[0])
            lengths[p[0]] = n
            q += size + n * p[2].itemsize
    rec = _record_dtype(e, order, lengths)
    need = rec.itemsize * e.count
    if len(data) - pos >= need:
        arr = np.frombuffer(data, dtype=rec, count=e.count, offset=pos)
        if all(np.all(arr[f"{k}__n"] == n) for k, n in lengths.items()):
            out = {}
            for p in e.props:
                out[p[0]] = arr[p[0]] if len(p) == 2 else _triangle_fans(arr[p[0]].reshape(e.count, -1))
            return out, pos + need
    return _binary_element_slow(data, pos, e, order, path)


def _binary_element_slow(data: bytes, pos: int, e: _Element, order: str, path) -> tuple[dict, int]:
    """Records whose lists vary in length: walk them one by one."""
    scalars: dict[str, list] = {p[0]: [] for p in e.props if len(p) == 2}
    lists: dict[str, list] = {p[0]: [] for p in e.props if len(p) == 3}
    codes = {np.dtype(v): k for k, v in
             {"b": "i1", "B": "u1", "h": "i2", "H": "u2", "i": "i4", "I": "u4", "f": "f4", "d": "f8"}.items()}
    try:
        for _ in range(e.count):
            for p in e.props:
                if len(p) == 2:
                    scalars[p[0]].append(struct.unpack_from(order + codes[p[1]], data, pos)[0])
                    pos += p[1].itemsize
                else:
                    (n,) = struct.unpack_from(order + codes[p[1]], data, pos)
                    pos += p[1].itemsize
                    lists[p[0]].append(struct.unpack_from(f"{order}{n}{codes[p[2]]}", data, pos))
                    pos += n * p[2].itemsize
    except struct.error:
        raise InputError(f"truncated inside the {e.name!r} element", path) from None
    out: dict = {k: np.array(v, dtype=dict((p[0], p[1]) for p in e.props if len(p) == 2)[k])
                 for k, v in scalars.items()}
    out.update({k: _fan_list(v) for k, v in lists.items()})
    return out, pos


def _numbers(tokens: list[bytes], e: _Element, path) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise InputError(f"non-numeric value {bad[:20]!r} in the {e.name!r} element", path) from None


def _is_number(t: bytes) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _ascii_element(tokens: list[bytes], pos: int, e: _Element, path) -> tuple[dict, int]:
    if not e.has_lists:
        width = len(e.props)
        need = width * e.count
        if len(tokens) - pos < need:
            raise InputError(f"truncated: the {e.name!r} element needs {e.count} rows of {width} values, "
                             f"the file holds {(len(tokens) - pos) // max(width, 1)}", path)
        table = _numbers(tokens[pos:pos + need], e, path).reshape(e.count, width)
        return {p[0]: table[:, i] for i, p in enumerate(e.props)}, pos + need
    if e.count == 0:
        return {p[0]: np.zeros((0, 3), np.int64) for p in e.props if len(p) == 3}, pos
    # Fast path: every record as long as the first.
    lengths = []
    q = pos
    try:
        for p in e.props:
            if len(p) == 2:
                lengths.append(1)
                q += 1
            else:
                n = int(tokens[q])
                lengths.append(n + 1)
                q += n + 1
    except IndexError:
        raise InputError(f"truncated: the {e.name!r} element ends early", path) from None
    except ValueError:
        raise InputError(f"malformed {e.name!r} element: a list length is not an integer", path) from None
    width = sum(lengths)
    need = width * e.count
    if len(tokens) - pos >= need:
        table = _numbers(tokens[pos:pos + need], e, path).reshape(e.count, width)
        col, out, ok = 0, {}, True
        for p, n in zip(e.props, lengths):
            if len(p) == 2:
                out[p[0]] = table[:, col]
            else:
                ok &= bool(np.all(table[:, col] == n - 1))
                out[p[0]] = _triangle_fans(table[:, col + 1:col + n].astype(np.int64))
            col += n
        if ok:
            return out, pos + need
    scalars: dict[str, list] = {p[0]: [] for p in e.props if len(p) == 2}
    lists: dict[str, list] = {p[0]: [] for p in e.props if len(p) == 3}
    try:
        for _ in range(e.count):
            for p in e.props:
                if len(p) == 2:
                    scalars[p[0]].append(float(tokens[pos]))
                    pos += 1
                else:
                    n = int(tokens[pos])
                    lists[p[0]].append([int(t) for t in tokens[pos + 1:pos + 1 + n]])
                    if len(lists[p[0]][-1]) != n:
                        raise IndexError
                    pos += n + 1
    except IndexError:
        raise InputError(f"truncated: the {e.name!r} element ends early", path) from None
    except ValueError:
        raise InputError(f"malformed {e.name!r} element: a value is not a number", path) from None
    out = {k: np.array(v) for k, v in scalars.items()}
    out.update({k: _fan_list(v) for k, v in lists.items()})
    return out, pos


def write_ply(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray | None = None, *,
              normals: np.ndarray | None = None, rgb: np.ndarray | None = None,
              vertex_type: str = "double") -> None:
    """Write a binary little-endian PLY, atomically.

    Parameters
    ----------
    vertices : (V, 3) float, metres
    faces : (F, 3) int, optional
        Triangles as vertex indices (written as ``uchar int`` lists).
    normals : (V, 3) float, optional
    rgb : (V, 3) uint8, optional
    vertex_type : {"double", "float"}
        Storage of coordinates and normals; ``double`` keeps float64 exactly.
    """
    from ..atomic import write_bytes

    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    ftype = {"double": "<f8", "float": "<f4"}[vertex_type]
    fields = [("x", ftype), ("y", ftype), ("z", ftype)]
    if normals is not None:
        fields += [("nx", ftype), ("ny", ftype), ("nz", ftype)]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(v), dtype=fields)
    rec["x"], rec["y"], rec["z"] = v.T
    if normals is not None:
        rec["nx"], rec["ny"], rec["nz"] = np.asarray(normals, dtype=np.float64).reshape(-1, 3).T
    if rgb is not None:
        rec["red"], rec["green"], rec["blue"] = np.asarray(rgb).reshape(-1, 3).T
    f = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    frec = np.empty(len(f), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    frec["n"] = 3
    frec["v"] = f
    names = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment written by worldmodel",
              f"element vertex {len(v)}"]
    header += [f"property {names[t]} {n}" for n, t in fields]
    if faces is not None:
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    body = rec.tobytes() + (frec.tobytes() if faces is not None else b"")
    write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + body)
