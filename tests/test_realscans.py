"""Real scans as they come (issue 15): duplicated points, unorganized clouds, other units,
quantized depth. Each large scan is segmented once per module (module-scoped fixtures)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fixtures
from fixtures.mosd import mosd_scores
from worldmodel import WorldModel
from worldmodel.build import build_model
from worldmodel.cli import main
from worldmodel.io import load_scan

ROOM_SCAN = fixtures.DATA / "room_scan2.pcd"


def _same_primitive(a, b, tol: float) -> bool:
    """Same type and, for planes, normals within 0.5 degrees and offsets within ``tol``;
    for curved shapes, centres / apexes within ``tol``."""
    if a.type != b.type:
        return False
    if a.type == "plane":
        return float(a.normal @ b.normal) > np.cos(np.radians(0.5)) and abs(a.offset - b.offset) < tol
    ca = getattr(a, "center", getattr(a, "apex", None))
    cb = getattr(b, "center", getattr(b, "apex", None))
    return ca is None or float(np.linalg.norm(np.asarray(ca) - np.asarray(cb))) < tol


@pytest.mark.slow
def test_duplicated_room_scan_gives_the_model_of_its_deduplicated_copy(tmp_path, capfd):
    scan = load_scan(ROOM_SCAN)
    model_path, labels_path = tmp_path / "room.json", tmp_path / "labels.npy"
    assert main(["--quiet", "fit", str(ROOM_SCAN), "-o", str(model_path), "--point-labels", str(labels_path),
                 "--no-raw-mesh"]) == 0
    err = capfd.readouterr().err
    warnings = [line for line in err.splitlines() if "duplicate points" in line]
    model = WorldModel.load(model_path)
    dup = model.stats["duplicate_points"]
    # 56 433 points repeat another exactly (np.unique below); a few hundred more lie
    # within 2 % of the local spacing of another
    _, first = np.unique(scan.points, axis=0, return_index=True)
    assert len(scan) - len(first) == 56433
    assert 56433 <= dup <= 56433 + 1000
    assert len(warnings) == 1 and str(dup) in warnings[0] and "room_scan2.pcd" in warnings[0]

    # the de-duplicated copy (first occurrences, file order kept) gives the same fitted
    # primitives (the residual obstacles that cover the rest are grouped by point density,
    # which the copies double)
    clean = build_model(scan.subset(np.sort(first)), seed=0)
    fits = [p for p in model.primitives if p.source == "fit"]
    clean_fits = [p for p in clean.primitives if p.source == "fit"]
    assert len(fits) >= 15  # the failure this guards against: 0 primitives
    assert len(fits) == len(clean_fits)
    unmatched = [p for p in fits if not any(_same_primitive(p, q, 0.01) for q in clean_fits)]
    assert not unmatched

    # one label per input point in file order; a copy has its representative's label
    labels = np.load(labels_path)
    assert labels.shape == (scan.input_points,)
    per_point = labels[scan.source_index]
    groups = {}
    for row, lab in zip(map(tuple, scan.points), per_point):
        groups.setdefault(row, set()).add(int(lab))
    assert all(len(v) == 1 for v in groups.values())
    assert np.count_nonzero(per_point >= 0) == sum(p.inliers for p in fits)
    assert json.loads(model_path.read_text())["stats"]["duplicate_points"] == dup


# ---- units ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def milk_in_two_units(tmp_path_factory):
    """The real milk-carton scan as NPY files in metres and in millimetres (float64)."""
    out = tmp_path_factory.mktemp("units")
    pts = load_scan(fixtures.MILK_SCAN).points
    np.save(out / "milk_m.npy", pts)
    np.save(out / "milk_mm.npy", pts * 1000.0)
    return out


def test_a_scan_in_millimetres_warns_under_auto_and_fits_in_metres_with_units_mm(milk_in_two_units, capfd):
    d = milk_in_two_units
    assert main(["--quiet", "fit", str(d / "milk_mm.npy"), "-o", str(d / "auto.json"), "--no-raw-mesh"]) == 0
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if "--units mm" in line]
    assert len(lines) == 1 and "milk_mm.npy" in lines[0] and "warning" in lines[0]
    # under auto nothing is rescaled: the model is that of a scene 1000 x larger
    auto = WorldModel.load(d / "auto.json")
    assert main(["--quiet", "fit", str(d / "milk_mm.npy"), "--units", "mm", "-o", str(d / "mm.json"),
                 "--no-raw-mesh"]) == 0
    assert main(["--quiet", "fit", str(d / "milk_m.npy"), "-o", str(d / "m.json"), "--no-raw-mesh"]) == 0
    assert "--units" not in capfd.readouterr().err  # no warning in metres or with --units given
    mm, m = WorldModel.load(d / "mm.json"), WorldModel.load(d / "m.json")
    assert json.loads((d / "mm.json").read_text())["units"] == "m" and len(m.primitives) >= 2
    assert [p.type for p in mm.primitives] == [p.type for p in m.primitives]
    for a, b in zip(mm.primitives, m.primitives):
        assert _same_primitive(a, b, 1e-6) and a.inliers == b.inliers
        assert a.rms == pytest.approx(b.rms, rel=1e-6, abs=1e-9)
    # a plane of the auto model lies 1000 x farther from the origin than its metres twin
    planes_auto = [p for p in auto.primitives if p.type == "plane"]
    planes_m = [p for p in m.primitives if p.type == "plane"]
    assert planes_auto and abs(planes_auto[0].offset) > 100 * max(abs(p.offset) for p in planes_m)


def test_units_on_mesh_and_hull(milk_in_two_units, tmp_path, capfd):
    d = milk_in_two_units
    assert main(["--quiet", "mesh", str(d / "milk_mm.npy"), "--units", "mm", "-o", str(tmp_path / "mm.ply")]) == 0
    assert main(["--quiet", "mesh", str(d / "milk_m.npy"), "-o", str(tmp_path / "m.ply")]) == 0
    a, b = load_scan(tmp_path / "mm.ply"), load_scan(tmp_path / "m.ply")
    assert np.allclose(a.points, b.points, atol=1e-9) and np.array_equal(a.faces, b.faces)
    capfd.readouterr()
    assert main(["--quiet", "hull", str(d / "milk_mm.npy"), "--units", "cm", "--json"]) == 0
    cm = json.loads(capfd.readouterr().out)
    assert main(["--quiet", "hull", str(d / "milk_m.npy"), "--json"]) == 0
    m = json.loads(capfd.readouterr().out)
    assert cm["hull"]["volume"] == pytest.approx(m["hull"]["volume"] * 1e3, rel=1e-9)  # mm read as cm: 10 x longer


def test_suspected_units_of_known_sensors():
    from worldmodel.units import suspected_units

    # metres: a Kinect table scene, a room laser scan, a sparse 300 m outdoor scan
    assert suspected_units(0.0019, 1.5) == ()
    assert suspected_units(0.027, 33.0) == ()
    assert suspected_units(0.04, 300.0) == ()
    # the same scenes in millimetres and centimetres: not metres; millimetres suggested
    # first wherever they fit (a 33 m room in cm also reads as a 3.3 m room in mm)
    assert suspected_units(1.9, 1500.0) == ("mm", "cm")
    assert suspected_units(27.0, 33000.0) == ("mm",)
    assert suspected_units(0.19, 150.0) == ("mm", "cm")
    assert suspected_units(2.7, 3300.0) == ("mm", "cm")
    assert suspected_units(400.0, 300000.0) == ()  # nothing plausible: still not metres


# ---- unorganized clouds -----------------------------------------------------------------

MOSD_ORGANIZED = fixtures.DATA / "learn0.pcd"
MOSD_UNORGANIZED = fixtures.DATA / "test56_unorganized.pcd"


def _strip_grid(scan):
    from worldmodel.scan import Scan

    return Scan(points=scan.points, source_index=scan.source_index, input_points=scan.input_points,
                attributes=scan.attributes, viewpoint=scan.viewpoint, path=scan.path)


@pytest.fixture(scope="module")
def mosd_runs():
    """Each labelled mOSD scene segmented once: the organized learn0, the same without
    its grid, and test56 as saved without its grid."""
    from worldmodel.build import build_model_with_labels
    from worldmodel.preprocess import preprocess

    runs = {}
    organized = load_scan(MOSD_ORGANIZED)
    for name, scan in (("organized", organized), ("stripped", _strip_grid(organized)),
                       ("unorganized", load_scan(MOSD_UNORGANIZED))):
        model, ids = build_model_with_labels(scan, seed=0)
        runs[name] = (scan, preprocess(scan), model, ids)
    return runs


@pytest.mark.slow
def test_the_noise_model_without_a_grid_matches_the_grid_one(mosd_runs):
    grid = mosd_runs["organized"][1]
    cloud = mosd_runs["stripped"][1]
    assert grid.pitch is not None and cloud.pitch is not None
    assert cloud.pitch == pytest.approx(grid.pitch, rel=0.25)
    # the grid's window holds 81 points, the cloud's neighbourhood 49: 0.78 x the noise
    # (before, without a grid: 0.33 x and no range dependence)
    assert 0.6 < cloud.noise / grid.noise < 1.25
    assert abs(cloud.noise_exponent - grid.noise_exponent) < 0.3 and cloud.noise_exponent > 1.0
    # the noise at the same range agrees too
    r = np.array([[0.0, 0.0, 0.7], [0.0, 0.0, 1.2]])
    assert np.allclose(cloud.noise_at(r, np.zeros(3)), grid.noise_at(r, np.zeros(3)), rtol=0.4)


@pytest.mark.slow
def test_unorganized_mosd_scenes_segment_as_well_as_organized_ones(mosd_runs):
    scores = {}
    for name, (scan, _, _model, ids) in mosd_runs.items():
        table, ious = mosd_scores(scan.attributes["label"].astype(np.int64), ids)
        scores[name] = (table, float(np.mean(ious >= 0.5)), ious)
    # the table is one plane covering >= 90 % of its points in every scene (observed:
    # 0.97 organized, 0.97 stripped, 0.92 test56; before this issue 0.02 stripped)
    for name, (table, _, _) in scores.items():
        assert table >= 0.9, name
    # without its grid learn0 scores as with it: both object parts at IoU >= 0.5
    # (observed IoUs 0.53 / 0.74 with the grid, 0.57 / 0.73 without)
    assert scores["organized"][1] == scores["stripped"][1] == 1.0
    # test56's parts are whole objects (a box's two or three faces are one part), so one
    # plane reaches IoU 0.5 only where one face dominates: 8 of its 14 parts reach 0.5
    # (7 before the tops of two boxes of one height were kept apart; 7 is the margin)
    assert np.count_nonzero(scores["unorganized"][2] >= 0.5) >= 7
    scan, _, model, ids = mosd_runs["unorganized"]
    truth = scan.attributes["label"].astype(np.int64)
    # those two tops (parts 70 and 130, the floor seen between them) are two primitives
    top70, top130 = (np.bincount(ids[(truth == lab) & (ids >= 0)]).argmax() for lab in (70, 130))
    assert top70 != top130
    # with each assembled box holding its faces' points, 10 of 14 parts reach IoU 0.5
    # (71 %; 9 is the margin)
    boxes = {int(k): v for k, v in model.stats["boxes"].items()}
    assert np.count_nonzero(mosd_scores(truth, ids, boxes)[1] >= 0.5) >= 9
    assert model.unmodeled_points / len(scan) < 0.15  # 0.10 observed; 0.86 before


# ---- quantized depth --------------------------------------------------------------------

def _far_floor_scan(seed: int, depth_step: float):
    """A Kinect-like scan of a long floor (to 10 m), a far wall and a box face, with
    disparity-quantized depth: levels 0.3 m apart at the wall."""
    import math

    from fixtures.scanner import look_at, polygon_plane, rectangle, simulate_scan

    x, y, z = np.eye(3)
    floor = polygon_plane(rectangle([5.5, 0, 0], x, y, 4.5, 3.0))
    wall = polygon_plane(rectangle([10, 0, 1.25], y, z, 3.0, 1.25))
    box = polygon_plane(rectangle([6.0, 1.0, 0.5], y, z, 0.4, 0.5))
    return simulate_scan([floor, wall, box], look_at([0, 0, 1.2], [6, 0, 0.4]), (240, 320),
                         (math.radians(58), math.radians(45)), noise_sigma=0.002, depth_step=depth_step,
                         seed=seed)


def test_the_simulated_scanner_quantizes_disparity():
    sim = _far_floor_scan(0, 0.003)
    z = (sim.points - sim.pose[:3, 3]) @ sim.pose[:3, 2]
    disparity = 1.0 / (0.003 * z)
    assert np.allclose(disparity, np.rint(disparity), atol=1e-6)
    assert len(np.unique(np.rint(disparity))) < 200
    plain = _far_floor_scan(0, 0.0)
    assert len(np.unique(np.round(plain.points[:, 0], 9))) > 0.9 * len(plain.points)


@pytest.mark.parametrize("seed", [0, 1])
def test_no_depth_layer_planes_on_a_quantized_scan(seed):
    from worldmodel.build import build_model_with_labels
    from worldmodel.preprocess import preprocess

    sim = _far_floor_scan(seed, 0.003)
    pre = preprocess(sim.scan)
    q = pre.quantization
    assert q is not None and q.exponent == pytest.approx(2.0, abs=0.05)
    assert q.coefficient == pytest.approx(0.003, rel=0.02)
    assert float(q.axis @ sim.pose[:3, 2]) > 0.9999
    model, ids = build_model_with_labels(sim.scan, seed=seed)
    origin = sim.scan.viewpoint[:3]
    for p in (p for p in model.primitives if p.source == "fit"):  # residual obstacles label no point
        pts = sim.points[ids == p.id]
        levels = np.unique(np.rint(1.0 / (0.003 * q.depth(pts))))
        # a depth layer lies on one level with rms 0 (before: four such planes, the wall
        # in two layers at rms 0); here every primitive spans two levels or more and its
        # rms is at least 0.3 x the noise model (observed 0.45-0.99 over seeds 0-1)
        assert len(levels) >= 2
        assert p.rms >= 0.1 * np.median(pre.noise_at(pts, origin))
    # the floor and the far wall are one plane each
    for surface in (0, 1):
        on = ids[sim.labels == surface]
        assert np.mean(on == np.bincount(on[on >= 0]).argmax()) > 0.95


@pytest.mark.slow
def test_kinect_planes_are_never_flatter_than_a_tenth_of_the_noise(mosd_runs):
    # mOSD's scenes are Kinect scans with disparity-quantized depth
    for name, (scan, pre, model, ids) in mosd_runs.items():
        q = pre.quantization
        assert q is not None and q.exponent > 1.9 and 0.002 < q.coefficient < 0.003, name
        for p in model.primitives:
            if p.type == "plane":
                pts = scan.points[ids == p.id]
                assert p.rms >= 0.1 * np.median(pre.noise_at(pts, scan.viewpoint[:3])), (name, p.id)


# ---- scan-line strips -------------------------------------------------------------------

def _line_scanned_pole(seed: int):
    """A pole (radius 10 cm, 3 m tall, 5 m away) on the ground, seen by a line scanner:
    64 scan lines 0.63 degrees apart (5.5 cm at the pole) of 600 points each (3 mm
    apart), stored without the grid: rings of points around the cylinder."""
    import math

    from fixtures.scanner import look_at, polygon_plane, rectangle, simulate_scan
    from worldmodel.primitives import Cylinder
    from worldmodel.scan import Scan

    x, y, z = np.eye(3)
    pole = Cylinder(center=[5, 0, 1.5], axis=z, radius=0.1, height=3.0)
    ground = polygon_plane(rectangle([5, 0, 0], x, y, 3, 3))
    sim = simulate_scan([pole, ground], look_at([0, 0, 1.0], [5, 0, 1.0]), (64, 600),
                        (math.radians(20), math.radians(40)), noise_sigma=0.003, seed=seed)
    return sim, Scan(points=sim.points, viewpoint=sim.scan.viewpoint)


def test_scan_line_gap_of_a_line_scan_and_of_other_clouds():
    from worldmodel.preprocess import scan_line_gap

    sim, cloud = _line_scanned_pole(0)
    gap = scan_line_gap(cloud.points)
    # the lines are 0.63 degrees apart: 3.3 cm at 3 m, 5.5 cm at 5 m, and farther apart
    # on the ground seen at a grazing angle
    assert gap is not None and 0.03 < gap < 0.09
    assert scan_line_gap(load_scan(fixtures.MILK_SCAN).points) is None  # a Kinect cloud


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_line_scanned_pole_is_one_cylinder(seed):
    from worldmodel.build import build_model_with_labels

    sim, cloud = _line_scanned_pole(seed)
    model, ids = build_model_with_labels(cloud, seed=seed)
    on_pole = ids[sim.labels == 0]
    best = np.bincount(on_pole[on_pole >= 0]).argmax()
    prim = next(p for p in model.primitives if p.id == best)
    # one cylinder holds the pole (before: 26 planar strips of one ring each)
    assert prim.type == "cylinder"
    assert np.mean(on_pole == best) > 0.9
    assert not any(p.type == "plane" and np.mean(on_pole == p.id) > 0.02 for p in model.primitives)
    assert abs(prim.radius - 0.1) < 0.002  # 2 %
    assert np.degrees(np.arccos(min(1.0, abs(float(prim.axis[2]))))) < 2.0
