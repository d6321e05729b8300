"""Scan loaders: files written independently of the reader (hand-built bytes, numpy,
trimesh, python-lzf) must come back as the same points; malformed files give one
InputError naming the file."""

from __future__ import annotations

import io
import struct

import lzf
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import fixtures
import worldmodel
from worldmodel.errors import InputError
from worldmodel.io import load_labels, load_scan, save_points
from worldmodel.io.pcd import read_pcd
from worldmodel.tolerances import MAX_COORDINATE

# ---- an independent PCD writer (the test's own, from the format description) -----------

_NP = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4",
       ("U", 8): "<u8", ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8"}


def pcd_bytes(fields: list[tuple[str, str, int, int]], values: dict[str, np.ndarray], encoding: str,
              width: int, height: int = 1, viewpoint: str | None = "0 0 0 1 0 0 0",
              points: int | None = None, version: str = "0.7") -> bytes:
    """fields: (name, TYPE, SIZE, COUNT); values[name]: (M,) or (M, COUNT) arrays."""
    m = width * height
    header = [f"# .PCD v{version} - written by the test", f"VERSION {version}",
              "FIELDS " + " ".join(f[0] for f in fields),
              "SIZE " + " ".join(str(f[2]) for f in fields),
              "TYPE " + " ".join(f[1] for f in fields),
              "COUNT " + " ".join(str(f[3]) for f in fields),
              f"WIDTH {width}", f"HEIGHT {height}"]
    if viewpoint is not None:
        header.append(f"VIEWPOINT {viewpoint}")
    header += [f"POINTS {m if points is None else points}", f"DATA {encoding}"]
    head = ("\n".join(header) + "\n").encode()
    cols = [np.asarray(values.get(n, np.zeros((m, c)))).astype(_NP[(t, s)]).reshape(m, c) for n, t, s, c in fields]
    if encoding == "ascii":
        lines = []
        for i in range(m):
            row = []
            for (_n, t, _s, _c), col in zip(fields, cols):
                row += [repr(float(v)) if t == "F" else str(int(v)) for v in col[i]]
            lines.append(" ".join(row))
        return head + ("\n".join(lines) + "\n").encode()
    if encoding == "binary":
        return head + b"".join(b"".join(col[i].tobytes() for col in cols) for i in range(m))
    raw = b"".join(col.tobytes() for col in cols)  # field-major
    comp = lzf.compress(raw, len(raw) + len(raw) // 16 + 64)  # room for incompressible data
    return head + struct.pack("<II", len(comp), len(raw)) + comp


def packed_float(rgb: np.ndarray, alpha: int = 0) -> np.ndarray:
    v = (np.uint32(alpha) << 24) | (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    return v.astype(np.uint32).view(np.float32)


ENCODINGS = ["ascii", "binary", "binary_compressed"]


@pytest.fixture
def cloud(rng):
    m = 40
    xyz = rng.normal(size=(m, 3)).astype(np.float32)
    xyz[[3, 17, 30]] = np.nan
    xyz[22, 1] = np.inf
    return {
        "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
        "rgb": rng.integers(0, 256, size=(m, 3), dtype=np.uint8),
        "intensity": rng.integers(0, 60000, size=m).astype(np.uint16),
        "normal_x": rng.normal(size=m), "normal_y": rng.normal(size=m), "normal_z": rng.normal(size=m),
        "curvature": rng.random(m).astype(np.float32),
        "hist": rng.integers(-100, 100, size=(m, 3)).astype(np.int8),
    }


FULL_FIELDS = [("x", "F", 4, 1), ("y", "F", 4, 1), ("z", "F", 4, 1), ("rgb", "F", 4, 1),
               ("intensity", "U", 2, 1), ("normal_x", "F", 8, 1), ("normal_y", "F", 8, 1),
               ("normal_z", "F", 8, 1), ("curvature", "F", 4, 1), ("hist", "I", 1, 3)]


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_all_encodings_give_the_same_points_and_attributes(tmp_path, cloud, encoding):
    values = dict(cloud, rgb=packed_float(cloud["rgb"]))
    path = tmp_path / "c.pcd"
    path.write_bytes(pcd_bytes(FULL_FIELDS, values, encoding, width=40))
    scan = load_scan(path)
    xyz = np.column_stack([cloud[a] for a in "xyz"]).astype(np.float64)
    finite = np.isfinite(xyz).all(axis=1)
    assert scan.input_points == 40 and len(scan) == 36 and scan.dropped_points == 4
    np.testing.assert_array_equal(scan.points, xyz[finite])
    np.testing.assert_array_equal(scan.source_index, np.flatnonzero(finite))
    np.testing.assert_array_equal(scan.attributes["rgb"], cloud["rgb"][finite])
    np.testing.assert_array_equal(scan.attributes["intensity"], cloud["intensity"][finite])
    normals = np.column_stack([cloud[f"normal_{a}"] for a in "xyz"])
    np.testing.assert_array_equal(scan.attributes["normals"], normals[finite])
    np.testing.assert_array_equal(scan.attributes["curvature"], cloud["curvature"][finite])
    np.testing.assert_array_equal(scan.attributes["hist"], cloud["hist"][finite])
    assert scan.grid_shape is None and scan.grid_index is None
    assert "alpha" not in scan.attributes  # rgb (not rgba) carries no alpha


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("typ", list(_NP))
def test_pcd_every_type_and_size(tmp_path, rng, encoding, typ):
    t, s = typ
    dt = np.dtype(_NP[typ])
    if dt.kind == "f":
        xyz = rng.normal(size=(12, 3)) * 100
    else:
        info = np.iinfo(dt)
        # extremes of the type, to catch a reader that goes through the wrong width
        xyz = rng.integers(info.min, info.max, size=(12, 3), endpoint=True, dtype=dt)
        xyz[0] = [info.min, info.max, 0]
    xyz = xyz.astype(dt)
    fields = [(a, t, s, 1) for a in "xyz"]
    path = tmp_path / "t.pcd"
    path.write_bytes(pcd_bytes(fields, {a: xyz[:, i] for i, a in enumerate("xyz")}, encoding, width=12))
    # The reader itself decodes every width exactly; load_scan then rejects coordinates no
    # scan can have (the 32- and 64-bit integer extremes), naming the file.
    scan = read_pcd(path)
    np.testing.assert_array_equal(scan.points, xyz.astype(np.float64))
    if np.abs(xyz.astype(np.float64)).max() > MAX_COORDINATE:
        with pytest.raises(InputError, match=r"t\.pcd: coordinates reach .* \(see --units\)"):
            load_scan(path)
    else:
        np.testing.assert_array_equal(load_scan(path).points, scan.points)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_organized_keeps_grid_and_grid_index(tmp_path, rng, encoding):
    h, w = 4, 5
    xyz = rng.normal(size=(h * w, 3)).astype(np.float32)
    holes = [0, 7, 8, 19]
    xyz[holes] = np.nan
    path = tmp_path / "o.pcd"
    path.write_bytes(pcd_bytes([(a, "F", 4, 1) for a in "xyz"], {a: xyz[:, i] for i, a in enumerate("xyz")},
                               encoding, width=w, height=h, viewpoint="1 2 3 0 1 0 0"))
    scan = load_scan(path)
    keep = np.setdiff1d(np.arange(h * w), holes)
    assert scan.grid_shape == (h, w)
    np.testing.assert_array_equal(scan.grid_index, keep)
    np.testing.assert_array_equal(scan.points, xyz[keep].astype(np.float64))
    np.testing.assert_array_equal(scan.viewpoint, [1, 2, 3, 0, 1, 0, 0])
    np.testing.assert_array_equal(scan.sensor_origin, [1, 2, 3])


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_rgba_uint_gives_rgb_and_alpha(tmp_path, rng, encoding):
    m = 9
    xyz = rng.normal(size=(m, 3))
    rgb = rng.integers(0, 256, size=(m, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, size=m, dtype=np.uint8)
    packed = ((alpha.astype(np.uint32) << 24) | (rgb[:, 0].astype(np.uint32) << 16)
              | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2])
    fields = [(a, "F", 4, 1) for a in "xyz"] + [("rgba", "U", 4, 1)]
    path = tmp_path / "rgba.pcd"
    path.write_bytes(pcd_bytes(fields, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "rgba": packed},
                               encoding, width=m))
    scan = load_scan(path)
    np.testing.assert_array_equal(scan.attributes["rgb"], rgb)
    np.testing.assert_array_equal(scan.attributes["alpha"], alpha)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_rgb_as_three_bytes(tmp_path, rng, encoding):
    m = 7
    xyz = rng.normal(size=(m, 3))
    rgb = rng.integers(0, 256, size=(m, 3), dtype=np.uint8)
    fields = [(a, "F", 8, 1) for a in "xyz"] + [("rgb", "U", 1, 3)]
    path = tmp_path / "rgb3.pcd"
    path.write_bytes(pcd_bytes(fields, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "rgb": rgb}, encoding, width=m))
    np.testing.assert_array_equal(load_scan(path).attributes["rgb"], rgb)


def test_pcd_ascii_rgb_printed_as_integer_like_pcl(tmp_path):
    # PCL prints float rgb fields of opaque colours as the uint32 (the float is NaN).
    text = ("VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            f"POINTS 2\nDATA ascii\n0 0 1 {0xFF102030}\n1 0 1 {0xFFA0B0C0}\n")
    path = tmp_path / "a.pcd"
    path.write_text(text)
    np.testing.assert_array_equal(load_scan(path).attributes["rgb"], [[0x10, 0x20, 0x30], [0xA0, 0xB0, 0xC0]])


def test_pcd_v06_without_viewpoint_and_padding_fields(tmp_path, rng):
    m = 6
    xyz = rng.normal(size=(m, 3)).astype(np.float32)
    fields = [("x", "F", 4, 1), ("_", "U", 1, 4), ("y", "F", 4, 1), ("z", "F", 4, 1), ("_", "F", 4, 1)]
    values = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}  # padding is zeros
    path = tmp_path / "v06.pcd"
    path.write_bytes(pcd_bytes(fields, values, "binary", width=m, viewpoint=None, version="0.6"))
    scan = load_scan(path)
    np.testing.assert_array_equal(scan.points, xyz.astype(np.float64))
    np.testing.assert_array_equal(scan.viewpoint, [0, 0, 0, 1, 0, 0, 0])
    assert scan.attributes == {}


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_pcd_random_layouts_round_trip(tmp_path_factory, data):
    """Any mix of types and counts, any encoding: values come back bit for bit."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    encoding = data.draw(st.sampled_from(ENCODINGS))
    m = data.draw(st.integers(1, 30))
    extra = data.draw(st.lists(st.tuples(st.sampled_from(list(_NP)), st.integers(1, 4)), max_size=4))
    xyz_type = data.draw(st.sampled_from([("F", 4), ("F", 8)]))
    fields = [(a, *xyz_type, 1) for a in "xyz"] + [(f"f{i}", t, s, c) for i, ((t, s), c) in enumerate(extra)]
    values = {a: rng.normal(size=m) for a in "xyz"}
    for name, t, s, c in fields[3:]:
        dt = np.dtype(_NP[(t, s)])
        if dt.kind == "f":
            values[name] = rng.normal(size=(m, c)).astype(dt)
        else:
            values[name] = rng.integers(np.iinfo(dt).min, np.iinfo(dt).max, size=(m, c), endpoint=True, dtype=dt)
    path = tmp_path_factory.mktemp("pcd") / "r.pcd"
    path.write_bytes(pcd_bytes(fields, values, encoding, width=m))
    scan = load_scan(path)
    xyz = np.column_stack([values[a].astype(_NP[xyz_type]) for a in "xyz"]).astype(np.float64)
    np.testing.assert_array_equal(scan.points, xyz)
    for name, _t, _s, c in fields[3:]:
        got = scan.attributes[name]
        assert got.shape == ((m,) if c == 1 else (m, c))
        np.testing.assert_array_equal(got.reshape(m, c), values[name])


# ---- the real PCL scans -----------------------------------------------------------------

def test_mug_scan_invariants():
    scan = load_scan(fixtures.MUG_SCAN)
    assert scan.grid_shape == (480, 640)
    assert scan.input_points == 307200
    assert len(scan) + scan.dropped_points == 307200
    assert 0 < scan.dropped_points < 307200
    assert np.all(np.isfinite(scan.points))
    np.testing.assert_array_equal(scan.grid_index, scan.source_index)
    assert scan.attributes["rgb"].shape == (len(scan), 3) and scan.attributes["rgb"].dtype == np.uint8
    assert scan.attributes["rgb"].std() > 10  # a textured scene, not a constant
    assert np.all(scan.points[:, 2] > 0)  # a camera looking down +z
    np.testing.assert_array_equal(scan.viewpoint, [0, 0, 0, 0, 1, 0, 0])
    assert worldmodel.load_scan is load_scan


def test_plane_scan_ascii_with_normals_and_curvature():
    scan = load_scan(fixtures.PLANE_SCAN)
    assert scan.input_points == len(scan) == 3283 and scan.grid_shape is None
    n = scan.attributes["normals"]
    unknown = np.isnan(n).any(axis=1)
    assert unknown.sum() == 15  # the file has 15 points whose normal and curvature are nan
    np.testing.assert_allclose(np.linalg.norm(n[~unknown], axis=1), 1.0, atol=1e-5)
    assert scan.attributes["curvature"].shape == (3283,)
    np.testing.assert_array_equal(np.isnan(scan.attributes["curvature"]), unknown)
    np.testing.assert_allclose(scan.points[0], [1.068, 0.094720997, -0.016231], rtol=1e-6)


def test_milk_scan_compressed_unorganized():
    scan = load_scan(fixtures.MILK_SCAN)
    assert scan.input_points == len(scan) == 13704 and scan.grid_shape is None
    extent = np.ptp(scan.points, axis=0)
    assert np.all(extent > 0.05) and np.all(extent < 0.5)  # a milk carton, in metres


# ---- PLY ---------------------------------------------------------------------------------

@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_ply_written_by_trimesh(tmp_path, rng, encoding):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.vertices = mesh.vertices + rng.normal(scale=1e-3, size=mesh.vertices.shape)
    path = tmp_path / "m.ply"
    path.write_bytes(mesh.export(file_type="ply", encoding=encoding))
    scan = load_scan(path)
    if encoding == "binary":  # trimesh stores vertices as float32
        np.testing.assert_array_equal(scan.points, mesh.vertices.astype(np.float32))
    else:  # and prints those float32 values with 8 decimals
        np.testing.assert_allclose(scan.points, mesh.vertices.astype(np.float32), atol=5e-9, rtol=0)
    np.testing.assert_array_equal(scan.faces, mesh.faces)


def _ply_header(fmt: str, nv: int, nf: int | None, vprops: list[str], face_count: str = "uchar") -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment hand-built", f"element vertex {nv}"]
    lines += [f"property {p}" for p in vprops]
    if nf is not None:
        lines += [f"element face {nf}", f"property list {face_count} int vertex_indices"]
    return ("\n".join(lines + ["end_header"]) + "\n").encode()


@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_binary_both_endians_with_normals_colours_quads(tmp_path, rng, order):
    nv = 6
    v = rng.normal(size=(nv, 3)).astype(np.float32)
    n = rng.normal(size=(nv, 3)).astype(np.float32)
    c = rng.integers(0, 256, size=(nv, 3), dtype=np.uint8)
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order]
    head = _ply_header(fmt, nv, 2, ["float x", "float y", "float z", "float nx", "float ny", "float nz",
                                    "uchar red", "uchar green", "uchar blue"])
    body = b"".join(struct.pack(order + "6f3B", *v[i], *n[i], *c[i]) for i in range(nv))
    body += struct.pack(order + "B4i", 4, 0, 1, 2, 3) + struct.pack(order + "B4i", 4, 2, 3, 4, 5)
    path = tmp_path / "q.ply"
    path.write_bytes(head + body)
    scan = load_scan(path)
    np.testing.assert_array_equal(scan.points, v.astype(np.float64))
    np.testing.assert_array_equal(scan.attributes["normals"], n.astype(np.float64))
    np.testing.assert_array_equal(scan.attributes["rgb"], c)
    np.testing.assert_array_equal(scan.faces, [[0, 1, 2], [0, 2, 3], [2, 3, 4], [2, 4, 5]])


@pytest.mark.parametrize("encoding", ["binary_little_endian", "ascii"])
def test_ply_mixed_polygons_and_nonfinite_vertices(tmp_path, encoding):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [np.nan, 0, 0], [2, 0, 0]], dtype=np.float64)
    polys = [[0, 1, 2], [0, 2, 3, 1], [1, 4, 5], [1, 5, 2]]
    head = _ply_header(encoding, len(v), len(polys), ["double x", "double y", "double z"])
    if encoding == "ascii":
        body = "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in v)
        body += "".join(f"{len(p)} " + " ".join(map(str, p)) + "\n" for p in polys)
        data = head + body.encode()
    else:
        data = head + v.astype("<f8").tobytes() + b"".join(struct.pack(f"<B{len(p)}i", len(p), *p) for p in polys)
    path = tmp_path / "p.ply"
    path.write_bytes(data)
    scan = load_scan(path)
    assert scan.input_points == 6 and len(scan) == 5
    np.testing.assert_array_equal(scan.source_index, [0, 1, 2, 3, 5])
    # the triangle through vertex 4 is gone; vertex 5 is now index 4
    np.testing.assert_array_equal(scan.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 4, 2]])


# ---- XYZ / CSV / TXT, NPY -----------------------------------------------------------------

@pytest.mark.parametrize("suffix, delimiter, header", [
    (".xyz", " ", None), (".txt", "\t", None), (".csv", ",", "x,y,z,intensity"),
    (".csv", ";", "X;Y;Z;intensity"), (".txt", " ", "# a comment line\nintensity z y x"),
])
def test_text_tables(tmp_path, rng, suffix, delimiter, header):
    pts = rng.normal(size=(25, 3))
    pts[4] = np.nan
    inten = rng.random(25)
    path = tmp_path / f"t{suffix}"
    if header is not None and header.startswith("#"):  # columns in another order, named
        np.savetxt(path, np.column_stack([inten, pts[:, ::-1]]), delimiter=delimiter, header=header, comments="")
    elif header is not None:
        np.savetxt(path, np.column_stack([pts, inten]), delimiter=delimiter, header=header, comments="")
    else:
        np.savetxt(path, np.column_stack([pts, inten]), delimiter=delimiter)
    scan = load_scan(path)
    finite = np.isfinite(pts).all(axis=1)
    np.testing.assert_allclose(scan.points, pts[finite], rtol=1e-15)
    got = scan.attributes["intensity"] if header else scan.attributes["extra_columns"][:, 0]
    np.testing.assert_allclose(got, inten[finite], rtol=1e-15)
    assert scan.input_points == 25 and len(scan) == 24


def test_npy_flat_and_organized(tmp_path, rng):
    pts = rng.normal(size=(10, 3))
    np.save(tmp_path / "f.npy", pts)
    np.testing.assert_array_equal(load_scan(tmp_path / "f.npy").points, pts)
    grid = rng.normal(size=(3, 4, 3)).astype(np.float32)
    grid[1, 2] = np.nan
    np.save(tmp_path / "g.npy", grid)
    scan = load_scan(tmp_path / "g.npy")
    assert scan.grid_shape == (3, 4)
    np.testing.assert_array_equal(scan.grid_index, np.setdiff1d(np.arange(12), [6]))
    np.testing.assert_array_equal(scan.points, grid.reshape(-1, 3)[scan.grid_index].astype(np.float64))


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".xyz", ".csv", ".npy"])
def test_save_points_round_trip(tmp_path, rng, suffix):
    pts = rng.normal(size=(4, 5, 3))
    pts[0, 0] = np.nan
    path = tmp_path / f"s{suffix}"
    save_points(path, pts)
    scan = load_scan(path)
    flat = pts.reshape(-1, 3)
    rtol = 1e-7 if suffix == ".pcd" else 0  # PCD stores float32
    np.testing.assert_allclose(scan.points, flat[1:], rtol=rtol)
    assert scan.grid_shape == ((4, 5) if suffix in (".pcd", ".npy") else None)


# ---- labels --------------------------------------------------------------------------------

def test_labels_npy_and_text(tmp_path):
    labels = np.array([0, 1, -1, 2, 2], dtype=np.int32)
    np.save(tmp_path / "l.npy", labels)
    np.savetxt(tmp_path / "l.txt", labels, fmt="%d")
    for name in ("l.npy", "l.txt"):
        got = load_labels(tmp_path / name, 5)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, labels)


def test_labels_errors(tmp_path):
    np.save(tmp_path / "short.npy", np.arange(4))
    with pytest.raises(InputError, match=r"short\.npy: holds 4 labels for 5 input points"):
        load_labels(tmp_path / "short.npy", 5)
    np.save(tmp_path / "frac.npy", np.array([0.5, 1, 2]))
    with pytest.raises(InputError, match=r"frac\.npy: labels must be integers"):
        load_labels(tmp_path / "frac.npy", 3)
    (tmp_path / "bad.txt").write_text("1\n2\nthree\n")
    with pytest.raises(InputError, match=r"bad\.txt: labels must be integers, found 'three'"):
        load_labels(tmp_path / "bad.txt", 3)
    with pytest.raises(InputError, match=r"nope\.txt: no such file"):
        load_labels(tmp_path / "nope.txt", 3)


# ---- malformed files: one InputError each, naming the file --------------------------------

def _good_pcd(encoding: str, m: int = 8) -> bytes:
    xyz = np.arange(3 * m, dtype=np.float32).reshape(m, 3)
    return pcd_bytes([(a, "F", 4, 1) for a in "xyz"], {a: xyz[:, i] for i, a in enumerate("xyz")}, encoding, width=m)


def _lying_pcd(points: int, width: int, height: int) -> bytes:
    return (f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\n"
            f"POINTS {points}\nDATA binary\n").encode() + bytes(12 * points)


BAD_PCD = {
    "empty": (b"", r"empty file"),
    "garbage": (bytes(range(256)) * 4, r"not a PCD file"),
    "text garbage": (b"hello world\nthis is not a point cloud\n", r"not a PCD file: unexpected header line"),
    "no data line": (b"VERSION 0.7\nFIELDS x y z\n", r"not a PCD file: no DATA line"),
    "truncated binary": (_good_pcd("binary")[:-5], r"truncated: the header promises 8 points"),
    "truncated compressed": (_good_pcd("binary_compressed")[:-3], r"truncated: the compressed block"),
    "compressed no prefix": (_good_pcd("binary_compressed").split(b"DATA binary_compressed\n")[0]
                             + b"DATA binary_compressed\n\x01", r"truncated: binary_compressed data lack their 8-byte size prefix"),
    "truncated ascii": (_good_pcd("ascii").rsplit(b"\n", 3)[0] + b"\n", r"truncated: the header promises 8 points, the data hold 6"),
    "ascii extra rows": (_good_pcd("ascii") + b"1 2 3\n", r"lying header: the header promises 8 points, the data hold 9"),
    "ascii ragged": (_good_pcd("ascii").replace(b"\n3.0 4.0 5.0", b"\n3.0 4.0"), r"malformed ascii data"),
    "ascii words": (_good_pcd("ascii").replace(b"\n3.0 4.0 5.0", b"\n3.0 four 5.0"), r"malformed ascii data"),
    "points vs width*height": (_lying_pcd(6, 3, 3), r"header says POINTS 6 but WIDTH\*HEIGHT = 3\*3 = 9"),
    "compressed size lies": (_good_pcd("binary_compressed", 8).replace(b"POINTS 8", b"POINTS 9").replace(b"WIDTH 8", b"WIDTH 9"),
                             r"header promises 9 points \(108 bytes\) but the compressed block holds 96"),
    "corrupt lzf": (_good_pcd("binary_compressed", 64)[:-40] + b"\xff" * 40, r"corrupt binary_compressed data"),
    "bad encoding": (_good_pcd("binary").replace(b"DATA binary", b"DATA zipped"), r"unknown DATA encoding 'zipped'"),
    "bad type": (_good_pcd("binary").replace(b"TYPE F F F", b"TYPE F F Q"), r"field 'z' has unsupported TYPE Q SIZE 4"),
    "size count mismatch": (_good_pcd("binary").replace(b"SIZE 4 4 4", b"SIZE 4 4"), r"header SIZE has 2 entries for 3 FIELDS"),
    "no z": (_good_pcd("binary").replace(b"FIELDS x y z", b"FIELDS x y w"), r"no 'z' field"),
    "bad viewpoint": (_good_pcd("binary").replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 1"), r"header VIEWPOINT must hold 7 finite numbers"),
    "bad width": (_good_pcd("binary").replace(b"WIDTH 8", b"WIDTH eight"), r"header WIDTH must hold integers"),
    "zero points": (_lying_pcd(0, 0, 1), r"the file holds no points"),
}


@pytest.mark.parametrize("case", list(BAD_PCD))
def test_bad_pcd(tmp_path, case):
    data, match = BAD_PCD[case]
    path = tmp_path / "bad.pcd"
    path.write_bytes(data)
    with pytest.raises(InputError, match=r"bad\.pcd: " + match) as info:
        load_scan(path)
    assert "\n" not in str(info.value)


def test_all_nan_pcd(tmp_path):
    nan = np.full(4, np.nan, np.float32)
    path = tmp_path / "nan.pcd"
    path.write_bytes(pcd_bytes([(a, "F", 4, 1) for a in "xyz"], {"x": nan, "y": nan, "z": nan}, "binary", width=4))
    with pytest.raises(InputError, match=r"nan\.pcd: none of its 4 points is finite"):
        load_scan(path)


def _good_ply(fmt: str = "binary_little_endian") -> bytes:
    mesh = trimesh.creation.box()
    return mesh.export(file_type="ply", encoding="ascii" if fmt == "ascii" else "binary")


BAD_PLY = {
    "empty": (b"", r"empty file"),
    "garbage": (bytes(range(256)) * 4, r"not a PLY file: it does not start with 'ply'"),
    "no end_header": (b"ply\nformat ascii 1.0\nelement vertex 3\n", r"not a PLY file: no end_header line"),
    "truncated binary": (_good_ply()[:-7], r"truncated inside the 'face' element"),
    "truncated ascii": (_good_ply("ascii").rsplit(b"\n", 6)[0], r"truncated: the 'face' element ends early"),
    "lying vertex count": (_good_ply().replace(b"element vertex 8", b"element vertex 800"), r"truncated: the 'vertex' element needs"),
    "bad format": (_good_ply().replace(b"binary_little_endian", b"binary_middle_endian"), r"unknown PLY format"),
    "no vertex": (b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n", r"no 'vertex' element"),
    "no z": (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
             r"the vertex element has no 'z' property"),
    "bad property": (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quaternion x\nend_header\n1\n", r"malformed property line"),
    "words in ascii": (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                       b"end_header\n1 two 3\n", r"non-numeric value b'two'"),
    "face out of range": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                          b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
                          r"a face refers to a vertex that does not exist"),
}


@pytest.mark.parametrize("case", list(BAD_PLY))
def test_bad_ply(tmp_path, case):
    data, match = BAD_PLY[case]
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    with pytest.raises(InputError, match=r"bad\.ply: " + match) as info:
        load_scan(path)
    assert "\n" not in str(info.value)


BAD_TEXT = {
    "empty": (b"", r"empty file"),
    "blank": (b"\n\n  \n", r"empty file"),
    "binary": (bytes(range(256)), r"not a text file"),
    "two columns": (b"1 2\n3 4\n", r"a point table needs at least 3 numeric columns \(x y z\), found 2"),
    "ragged": (b"1 2 3\n4 5 6 7\n", r"malformed point table"),
    "words": (b"1 2 3\n4 five 6\n", r"malformed point table"),
    "header mismatch": (b"x y z w\n1 2 3\n", r"the header names 4 columns, the rows have 3"),
    "header only": (b"x y z\n", r"the file holds no points \(only a header line\)"),
}


@pytest.mark.parametrize("case", list(BAD_TEXT))
def test_bad_text(tmp_path, case):
    data, match = BAD_TEXT[case]
    path = tmp_path / "bad.xyz"
    path.write_bytes(data)
    with pytest.raises(InputError, match=r"bad\.xyz: " + match):
        load_scan(path)


def test_bad_npy(tmp_path):
    np.save(tmp_path / "shape.npy", np.zeros((4, 2)))
    with pytest.raises(InputError, match=r"shape\.npy: NPY points must have shape \(N, 3\) or \(H, W, 3\), got \(4, 2\)"):
        load_scan(tmp_path / "shape.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match=r"obj\.npy: not a readable NPY file"):
        load_scan(tmp_path / "obj.npy")
    np.save(tmp_path / "cut.npy", np.zeros((100, 3)))
    (tmp_path / "cut.npy").write_bytes((tmp_path / "cut.npy").read_bytes()[:-50])
    with pytest.raises(InputError, match=r"cut\.npy: the NPY header claims shape \(100, 3\) of float64 \(2400 bytes\), the file holds 2350"):
        load_scan(tmp_path / "cut.npy")
    np.save(tmp_path / "str.npy", np.array([["a", "b", "c"]]))
    with pytest.raises(InputError, match=r"str\.npy: NPY points must be numeric"):
        load_scan(tmp_path / "str.npy")


def test_missing_directory_unknown_suffix(tmp_path):
    with pytest.raises(InputError, match=r"missing\.pcd: no such file"):
        load_scan(tmp_path / "missing.pcd")
    (tmp_path / "dir.pcd").mkdir()
    with pytest.raises(InputError, match=r"dir\.pcd: is a directory"):
        load_scan(tmp_path / "dir.pcd")
    (tmp_path / "scan.las").write_bytes(b"LASF")
    with pytest.raises(InputError, match=r"scan\.las: unknown scan format '\.las' \(known: \.pcd, \.ply"):
        load_scan(tmp_path / "scan.las")


def _fuzz_sources() -> dict[str, bytes]:
    rng = np.random.default_rng(7)
    m = 12
    values = {"x": rng.normal(size=m), "y": rng.normal(size=m), "z": rng.normal(size=m),
              "rgb": packed_float(rng.integers(0, 256, size=(m, 3))), "intensity": rng.integers(0, 99, m),
              "normal_x": rng.normal(size=m), "normal_y": rng.normal(size=m), "normal_z": rng.normal(size=m),
              "curvature": rng.random(m), "hist": rng.integers(0, 5, size=(m, 3))}
    sources = {f"{e}.pcd": pcd_bytes(FULL_FIELDS, values, e, width=4, height=3) for e in ENCODINGS}
    mesh = trimesh.creation.icosphere(subdivisions=0)
    sources["binary.ply"] = mesh.export(file_type="ply")
    sources["ascii.ply"] = mesh.export(file_type="ply", encoding="ascii")
    buffer = io.BytesIO()
    np.save(buffer, rng.normal(size=(m, 3)))  # a corrupt NPY header once crashed numpy's parser
    sources["points.npy"] = buffer.getvalue()
    return sources


FUZZ_SOURCES = _fuzz_sources()


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(FUZZ_SOURCES)), data=st.data())
def test_corrupted_files_raise_input_error_or_load(tmp_path_factory, name, data):
    """Truncate, overwrite, insert or delete bytes anywhere: a Scan or one InputError, nothing else."""
    b = bytearray(FUZZ_SOURCES[name])
    i = data.draw(st.integers(0, len(b) - 1))
    op = data.draw(st.sampled_from(["truncate", "overwrite", "insert", "delete"]))
    chunk = data.draw(st.binary(min_size=1, max_size=8))
    if op == "truncate":
        b = b[:i]
    elif op == "overwrite":
        b[i:i + len(chunk)] = chunk
    elif op == "insert":
        b[i:i] = chunk
    else:
        del b[i:i + len(chunk)]
    path = tmp_path_factory.mktemp("fuzz") / name
    path.write_bytes(bytes(b))
    try:
        scan = load_scan(path)
    except InputError as e:
        assert "\n" not in str(e) and str(path) in str(e)
    else:
        assert np.all(np.isfinite(scan.points))
