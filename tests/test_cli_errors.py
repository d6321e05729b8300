"""The CLI's error convention: bad input -> exit 2, ONE line on stderr naming the file and
the problem, no traceback, no output (not even a temporary file), input untouched."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

import fixtures
from worldmodel.cli import main
from worldmodel.io import load_scan


def _pcd(encoding: str = "binary", points: int = 8, width: int = 8, height: int = 1) -> bytes:
    head = (f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {encoding}\n").encode()
    xyz = np.arange(3 * width * height, dtype="<f4") + 1
    if encoding == "ascii":
        return head + "".join(f"{a} {b} {c}\n" for a, b, c in xyz.reshape(-1, 3)).encode()
    return head + xyz.tobytes()


def _ply() -> bytes:
    return trimesh.creation.box().export(file_type="ply")


BAD_SCANS = {
    "truncated.pcd": _pcd()[:-10],
    "garbage.pcd": bytes(range(256)) * 8,
    "empty.pcd": b"",
    "lying_points.pcd": _pcd(points=9),
    "short_ascii.pcd": _pcd("ascii").rsplit(b"\n", 3)[0] + b"\n",
    "lying_grid.pcd": _pcd(points=8, width=4, height=3),
    "truncated.ply": _ply()[:-9],
    "garbage.ply": b"ply\n" + bytes(range(256)) * 4,
    "empty.ply": b"",
    "lying_count.ply": _ply().replace(b"element vertex 8", b"element vertex 80"),
    "ragged.xyz": b"1 2 3\n4 5\n",
    "empty.npy": b"",
    "scan.las": b"LASF....",
}


def _snapshot(directory):
    return {p.name: (p.read_bytes() if p.is_file() else None) for p in directory.iterdir()}


def assert_error_convention(capsys, argv, bad, directory, outputs):
    """Run ``main(argv)``; check exit 2, one stderr line naming ``bad``, nothing written."""
    before = _snapshot(directory)
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(bad) in lines[0]
    assert "Traceback" not in err and out == ""
    for o in outputs:
        assert not o.exists()
    assert _snapshot(directory) == before  # no output, no temporary file, inputs byte-identical
    return lines[0]


@pytest.mark.parametrize("name", list(BAD_SCANS))
def test_mesh_bad_scan(tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD_SCANS[name])
    out = tmp_path / "raw.ply"
    line = assert_error_convention(capsys, ["mesh", str(bad), "-o", str(out)], bad, tmp_path, [out])
    assert line.startswith("worldmodel mesh: error: ")


def test_mesh_missing_file_and_directory(tmp_path, capsys):
    out = tmp_path / "raw.ply"
    line = assert_error_convention(capsys, ["mesh", str(tmp_path / "nope.pcd"), "-o", str(out)],
                                   tmp_path / "nope.pcd", tmp_path, [out])
    assert line.endswith("nope.pcd: no such file")
    (tmp_path / "d.pcd").mkdir()
    line = assert_error_convention(capsys, ["mesh", str(tmp_path / "d.pcd"), "-o", str(out)],
                                   tmp_path / "d.pcd", tmp_path, [out])
    assert "is a directory" in line


def test_mesh_bad_output(tmp_path, capsys):
    scan = tmp_path / "s.pcd"
    scan.write_bytes(_pcd())
    out = tmp_path / "raw.vtk"
    line = assert_error_convention(capsys, ["mesh", str(scan), "-o", str(out)], out, tmp_path, [out])
    assert "unknown mesh format '.vtk'" in line
    # the output may never overwrite the input
    ply = tmp_path / "m.ply"
    ply.write_bytes(_ply())
    line = assert_error_convention(capsys, ["mesh", str(ply), "-o", str(ply)], ply, tmp_path, [])
    assert "would overwrite the input" in line


def test_mesh_bad_factor(tmp_path, capsys):
    scan = tmp_path / "s.pcd"
    scan.write_bytes(_pcd())
    out = tmp_path / "raw.ply"
    before = _snapshot(tmp_path)
    assert main(["mesh", str(scan), "-o", str(out), "--max-edge-factor", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "max_edge_factor must be a positive number" in err[0]
    assert _snapshot(tmp_path) == before


def test_mesh_usage_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(["mesh", "scan.pcd"])  # no -o
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "-o/--output" in err[0]


def test_mesh_success(tmp_path, capsys):
    out = tmp_path / "raw.ply"
    before = fixtures.PLANE_SCAN.read_bytes()
    assert main(["mesh", str(fixtures.PLANE_SCAN), "-o", str(out)]) == 0
    stdout = capsys.readouterr().out
    mesh = load_scan(out)
    assert f"{len(mesh)} vertices, {len(mesh.faces)} triangles" in stdout
    assert len(mesh) == 3283 and len(mesh.faces) > 6000
    assert [p.name for p in tmp_path.iterdir()] == ["raw.ply"]
    assert fixtures.PLANE_SCAN.read_bytes() == before


# ---- other commands ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["truncated.pcd", "garbage.ply", "ragged.xyz", "empty.npy"])
def test_fit_segment_bad_points(tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD_SCANS[name])
    assert_error_convention(capsys, ["fit-segment", str(bad)], bad, tmp_path, [])


@pytest.mark.parametrize("name", ["truncated.pcd", "lying_count.ply"])
def test_fit_bad_scan(tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD_SCANS[name])
    out = tmp_path / "model.json"
    assert_error_convention(capsys, ["fit", str(bad), "-o", str(out)], bad, tmp_path, [out])


def test_fit_bad_labels(tmp_path, capsys):
    scan = tmp_path / "s.pcd"
    scan.write_bytes(_pcd())
    labels = tmp_path / "labels.npy"
    np.save(labels, np.zeros(5, dtype=np.int64))  # 5 labels for 8 points
    out = tmp_path / "model.json"
    assert_error_convention(capsys, ["fit", str(scan), "--labels", str(labels), "-o", str(out)],
                            labels, tmp_path, [out])


def test_hull_bad_points(tmp_path, capsys):
    bad = tmp_path / "garbage.pcd"
    bad.write_bytes(BAD_SCANS["garbage.pcd"])
    assert_error_convention(capsys, ["hull", str(bad)], bad, tmp_path, [])


BAD_MODELS = {
    "not_json.json": b"{ this is not json",
    "wrong_format.json": json.dumps({"format": "something", "version": 1}).encode(),
    "missing_field.json": json.dumps({"format": "worldmodel", "version": 1, "source": {},
                                      "primitives": [], "unmodeled_points": 0}).encode(),
    "wrong_version.json": json.dumps({"format": "worldmodel", "version": 99}).encode(),
    "binary.json": struct.pack("<8d", *range(8)),
}


@pytest.mark.parametrize("name", list(BAD_MODELS))
def test_preview_bad_model(tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD_MODELS[name])
    out = tmp_path / "scene.html"
    assert_error_convention(capsys, ["preview", str(bad), "-o", str(out)], bad, tmp_path, [out])


@pytest.mark.parametrize("name", list(BAD_MODELS))
def test_plan_bad_model(tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD_MODELS[name])
    out = tmp_path / "path.json"
    assert_error_convention(capsys, ["plan", str(bad), "--robot", "sphere:0.05", "--start", "0,0,0",
                                     "--goal", "1,1,1", "-o", str(out)], bad, tmp_path, [out])


# ---- degenerate and absurd geometry -----------------------------------------------------

def _line(n: int = 1000) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return t * np.array([0.3, -1.2, 2.0]) + np.array([0.5, -0.2, 1.7])


def _text(points: np.ndarray, digits: int = 9) -> bytes:
    return "".join(" ".join(f"{v:.{digits}g}" for v in row) + "\n" for row in points).encode()


DEGENERATE = {
    # points on a line printed to 9 significant digits: collinear within the rounding
    "line_9_digits.xyz": _text(_line()),
    # the same line stored as float32 (PCD), which rounds by 6e-8 relative
    "line_float32.npy": _line().astype(np.float32).astype(np.float64),
    "coincident.xyz": _text(np.tile([[1.0, 2.0, 3.0]], (50, 1))),
    "two_points.xyz": _text(_line(2)),
    "huge.xyz": _text(np.random.default_rng(0).normal(size=(200, 3)) * 1e30),
    "millions_of_km.npy": np.random.default_rng(1).normal(size=(200, 3)) * 1e8,
}


def _write(path, content) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        np.save(path, content)


@pytest.mark.parametrize("kind", ["plane", "quadric", "auto", "cylinder"])
@pytest.mark.parametrize("name", list(DEGENERATE))
def test_fit_segment_degenerate_points(tmp_path, capsys, name, kind):
    bad = tmp_path / name
    _write(bad, DEGENERATE[name])
    line = assert_error_convention(capsys, ["fit-segment", str(bad), "--kind", kind], bad, tmp_path, [])
    assert any(w in line for w in ("collinear", "coincide", "at least", "beyond any scan")), line


@pytest.mark.parametrize("name", ["huge.xyz", "millions_of_km.npy"])
@pytest.mark.parametrize("command", ["fit", "mesh", "hull"])
def test_absurd_magnitudes_are_an_input_error(tmp_path, capsys, name, command):
    bad = tmp_path / name
    _write(bad, DEGENERATE[name])
    out = tmp_path / ("model.json" if command == "fit" else "raw.ply")
    argv = [command, str(bad)] + (["-o", str(out)] if command != "hull" else [])
    line = assert_error_convention(capsys, argv, bad, tmp_path, [out])
    assert "beyond any scan" in line and "--units" in line


def test_fit_of_a_collinear_scan_models_nothing_and_says_so(tmp_path, capsys):
    """A whole scan on a line is degenerate geometry, not bad input: the fit succeeds with no
    fitted primitive (no surface through a line) and every point unmodelled by a fit; the
    points are still obstacles, covered by residual ones."""
    scan = tmp_path / "line.xyz"
    scan.write_bytes(DEGENERATE["line_9_digits.xyz"])
    out = tmp_path / "model.json"
    assert main(["--quiet", "fit", str(scan), "-o", str(out), "--no-raw-mesh"]) == 0
    model = json.loads(out.read_text())
    assert model["unmodeled_points"] == 1000
    assert model["primitives"] and all(p.get("source") == "residual" for p in model["primitives"])


HUGE_HEADERS = {
    # headers claiming 10^12 points over a few bytes of data: rejected before allocating
    "trillion.pcd": _pcd().replace(b"WIDTH 8", b"WIDTH 1000000000000").replace(b"POINTS 8", b"POINTS 1000000000000"),
    "trillion_ascii.pcd": _pcd("ascii").replace(b"WIDTH 8", b"WIDTH 1000000000000").replace(b"POINTS 8",
                                                                                          b"POINTS 1000000000000"),
    "trillion.ply": _ply().replace(b"element vertex 8", b"element vertex 1000000000000"),
    "trillion_faces.ply": _ply().replace(b"element face 12", b"element face 1000000000000"),
}


def _npy_claiming(rows: int, version: tuple[int, int]) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.zeros((12, 3)), version=version)
    return buf.getvalue().replace(b"(12, 3)", f"({rows}, 3)".encode())


HUGE_HEADERS["trillion.npy"] = _npy_claiming(10**12, (1, 0))
HUGE_HEADERS["trillion_v3.npy"] = _npy_claiming(10**12, (3, 0))  # found by benchmarks/fuzz_readers.py


@pytest.mark.parametrize("name", list(HUGE_HEADERS))
def test_huge_counts_fail_before_allocating(tmp_path, capsys, name):
    import tracemalloc

    bad = tmp_path / name
    bad.write_bytes(HUGE_HEADERS[name])
    out = tmp_path / "raw.ply"
    tracemalloc.start()
    try:
        assert_error_convention(capsys, ["mesh", str(bad), "-o", str(out)], bad, tmp_path, [out])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 * 2**20  # what a file of a few hundred bytes justifies, with the parser's own needs
