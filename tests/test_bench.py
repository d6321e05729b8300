"""The planning benchmark's mechanics: problems, query sets, OMPL logs, results files, plots.

One small benchmark (a coarse corner scan, 2 problems, 1 run, 0.5 s) runs once for the
module; the tests check what it measured against independent re-computation. Wall-clock
numbers are never asserted (they are the benchmark's output, not its correctness).
"""

from __future__ import annotations

import csv
import json
import sqlite3

import numpy as np
import pytest
from seeding import sweep

from planning import bench
from planning.bench.plots import PLOTS
from planning.bench.run import run_planning
from planning.bench.timing import MOTION_FRACTION
from planning.collision.screened import ScreenedMesh, TruthScene, triangle_samples
from planning.validate import VALIDATION_STEP, check_path
from worldmodel.cli import main
from worldmodel.errors import InputError

PLANNERS = ["RRTConnect", "RRT"]
PROBLEMS = 2
RUNS = 1


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    config = bench.BenchConfig(scene="corner", robot="sphere:0.05", planners=PLANNERS, problems=PROBLEMS,
                               runs=RUNS, time_limit=0.5, seed=3, queries=60, rays=8000)
    res = bench.run_benchmark(config)
    out = tmp_path_factory.mktemp("bench")
    bench.write_outputs(res, out)
    return res, out


def test_problems_free_in_every_representation(result):
    res, _ = result
    assert len(res.problems) == PROBLEMS
    raw = res.checkers["raw_mesh"]
    from planning.planner import default_resolution

    for p in res.problems:
        for q in (p.start, p.goal):
            for name, checker in res.checkers.items():
                assert not checker.collide(res.robot, q), name
                assert checker.distance(res.robot, q) >= res.config.clearance - 1e-9, name
            assert res.robot.within_bounds(np.asarray(q))
        ok, _ = raw.motion_valid(res.robot, p.start, p.goal, default_resolution(res.robot))
        assert ok is not p.straight_collides
        # and outside the simulated scene's true solids
        assert not TruthScene(res.scene.sim).collide_batch(res.robot, np.array([p.start, p.goal])).any()
    assert res.results["hard_problems"] == sum(p.straight_collides for p in res.problems)


def test_query_sets_identical_across_representations(result):
    res, _ = result
    doc = res.results
    for set_name, qs in res.queries.items():
        key = bench.digest(qs)
        assert doc["query_digests"][set_name] == key
        for rep in doc["representations"]:
            assert rep["query_digests"][set_name] == key
        for name, checker in res.checkers.items():
            timing = res.timings[set_name][name]
            assert timing.digest == key and len(timing.us) == len(qs)
            assert np.all(np.isfinite(timing.us)) and np.all(timing.us > 0)
            # the timed loop answered for exactly these configurations
            np.testing.assert_array_equal(timing.hits, checker.collide_batch(res.robot, qs))
    # near / free sets sorted by the distance to the model
    d_near = res.checkers["model_fast"].min_distance_batch(res.robot, res.queries["near"])
    d_free = res.checkers["model_fast"].min_distance_batch(res.robot, res.queries["free"])
    assert np.all(d_near < bench.NEAR_BAND) and np.all(d_free >= bench.NEAR_BAND)
    assert len(res.queries["near"]) == len(res.queries["free"]) == 60


def test_digest_tells_query_sets_apart(rng):
    qs = rng.uniform(size=(10, 3))
    other = qs.copy()
    other[4, 1] = np.nextafter(other[4, 1], 2.0)
    assert bench.digest(qs) == bench.digest(qs.copy())
    assert bench.digest(qs) != bench.digest(other)
    assert bench.digest(qs) != bench.digest(qs[:9])


def test_ompl_logs_read_by_ompl(result, tmp_path):
    from ompl import tools as ot

    res, out = result
    logs = sorted(str(out / f"{name}.log") for name in bench.REPRESENTATIONS)
    db = tmp_path / "bench.db"
    ot.readBenchmarkLog(str(db), logs, False)
    con = sqlite3.connect(db)
    experiments = dict(con.execute("SELECT id, name FROM experiments").fetchall())
    assert sorted(experiments.values()) == sorted(f"corner_sphere_0.05_{n}" for n in bench.REPRESENTATIONS)
    rows = con.execute(
        "SELECT experiments.name, plannerConfigs.name, solved, time, validity_checks, status, valid_against_raw "
        "FROM runs JOIN plannerConfigs ON runs.plannerid = plannerConfigs.id "
        "JOIN experiments ON runs.experimentid = experiments.id").fetchall()
    assert len(rows) == len(bench.REPRESENTATIONS) * len(PLANNERS) * PROBLEMS * RUNS
    assert {r[1] for r in rows} == {f"geometric_{p}" for p in PLANNERS}
    records = res.records
    for rep in bench.REPRESENTATIONS:
        mine = [r for r in rows if r[0].endswith(rep)]
        theirs = [r for r in records if r["representation"] == rep]
        assert sorted(bool(r[2]) for r in mine) == sorted(bool(r["solved"]) for r in theirs)
        assert sorted(r[4] for r in mine) == sorted(r["validity_checks"] for r in theirs)
    statuses = dict(con.execute("SELECT value, description FROM enums WHERE name='status'").fetchall())
    for r in rows:
        assert (statuses[r[5]] in ("exact solution", "approximate solution")) == bool(r[2])


def test_results_json_schema(result):
    res, out = result
    doc = json.loads((out / "results.json").read_text())
    assert doc["format"] == "worldmodel-bench" and doc["version"] == 1
    assert doc["problems"] == PROBLEMS and doc["runs"] == RUNS
    assert isinstance(doc["machine"], dict) and doc["machine"]["nproc"] >= 1 and doc["machine"]["cpu"]
    assert doc["model_source"] == "auto"  # segmented automatically, never silently replaced
    assert doc["model_note"] == "fitted to the automatic segmentation"
    reps = doc["representations"]
    assert [r["name"] for r in reps] == list(bench.REPRESENTATIONS)
    for r in reps:
        assert isinstance(r["triangles"], int) and isinstance(r["primitives"], int)
        assert isinstance(r["build_seconds"], float) and r["build_seconds"] >= 0
        for key in ("collision_check_us", "planning_seconds"):
            assert set(r[key]) == {"median", "p90"}
            assert 0 < r[key]["median"] <= r[key]["p90"]
        assert 0.0 <= r["success_rate"] <= 1.0
        assert set(r["path_length"]) == {"median"}
        mine = [x for x in doc["run_records"] if x["representation"] == r["name"]]
        assert len(mine) == PROBLEMS * RUNS * len(PLANNERS)
        exact = [x for x in mine if x["exact"]]
        assert r["success_rate"] == pytest.approx(len(exact) / len(mine))
        if exact:
            assert r["valid_against_raw"] == pytest.approx(np.mean([x["valid_against_raw"] for x in exact]))
            assert r["path_length"]["median"] == pytest.approx(np.median([x["path_length"] for x in exact]))
        assert r["batch_agrees_with_loop"] is True
    by = {r["name"]: r for r in reps}
    assert by["model"]["primitives"] == by["model_fast"]["primitives"] == len(res.scene.model.primitives)
    assert by["raw_mesh"]["triangles"] == len(res.scene.faces)
    d = doc["data_reduction"]
    assert d["input_points"] == res.scene.scan.input_points
    assert d["raw_triangles"] == len(res.scene.faces)
    assert d["model_parameters"] == sum(p.parameters for p in res.scene.model.primitives)
    assert d["triangle_reduction"] == pytest.approx(d["raw_triangles"] / d["model_triangles"])
    assert d["point_to_parameter_reduction"] == pytest.approx(3 * d["input_points"] / d["model_parameters"])
    assert d["paper"]["input_points"] == 48000


def test_valid_against_raw_is_the_dense_raw_check(result):
    res, _ = result
    raw = res.checkers["raw_mesh"]
    truth = TruthScene(res.scene.sim)
    checked = 0
    for r in res.records:
        if r["exact"]:
            pc = check_path(res.robot, raw, r["states"], step=VALIDATION_STEP, distances=False)
            assert pc.valid == r["valid_against_raw"]
            tc = check_path(res.robot, truth, r["states"], step=VALIDATION_STEP, distances=False)
            assert tc.valid == r["valid_against_truth"]
            checked += 1
        else:
            assert r["valid_against_raw"] is None and r["valid_against_truth"] is None
    assert checked > 0


def test_screened_mesh_gives_fcl_answers(result):
    res, _ = result
    raw = res.checkers["raw_mesh"]
    screen = ScreenedMesh(raw, res.scene.vertices, res.scene.faces, res.robot, cell=0.03)
    rng = np.random.default_rng(sweep(11))
    # near-surface configurations: scan points pushed off by up to 8 cm
    pts = res.scene.scan.points[rng.choice(len(res.scene.scan.points), 400)]
    dirs = rng.normal(size=pts.shape)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    qs = np.vstack([pts + dirs * rng.uniform(0, 0.08, size=(len(pts), 1)),
                    res.robot.random_configurations(rng, 400)])
    expect = raw.collide_batch(res.robot, qs)
    got = screen.collide_batch(res.robot, qs)
    np.testing.assert_array_equal(got, expect)
    assert 0 < expect.sum() < len(qs)
    assert screen.screened > 0 and screen.passed > 0


def test_triangle_samples_cover_the_triangle(rng):
    v = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.2, 0.7, 0]])
    f = np.array([[0, 1, 2]])
    s = triangle_samples(v, f, 0.05)
    w = rng.dirichlet([1, 1, 1], size=2000)
    p = w @ v
    from scipy.spatial import cKDTree

    d, _ = cKDTree(s).query(p)
    assert d.max() <= 0.05
    assert np.allclose(s[:, 2], 0.0)


def test_csv_rows_are_representations_times_planners(result):
    res, out = result
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(bench.REPRESENTATIONS) * len(PLANNERS)
    assert {(r["representation"], r["planner"]) for r in rows} == {
        (n, p) for n in bench.REPRESENTATIONS for p in PLANNERS}
    assert list(rows[0]) == list(bench.CSV_COLUMNS)
    by = {r["name"]: r for r in res.results["representations"]}
    for r in rows:
        rep = by[r["representation"]]
        assert int(r["triangles"]) == rep["triangles"]
        assert float(r["success_rate"]) == pytest.approx(rep["planners"][r["planner"]]["success_rate"], abs=1e-5)


def test_plots_are_png(result):
    import matplotlib.image as mpimg

    _, out = result
    for name in PLOTS:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert img[..., :3].std() > 0.01  # not a blank canvas


def test_summary_tables(result, capsys):
    res, out = result
    bench.print_summary(res.results)
    text = capsys.readouterr().out
    for name in bench.REPRESENTATIONS:
        assert name in text
    assert "data reduction" in text
    md = (out / "summary.md").read_text()
    assert "model source `auto` (fitted to the automatic segmentation)" in md.splitlines()[0]
    assert text.splitlines()[0].endswith("model: auto")
    assert md.count("\n| model") == 4 and "| raw_mesh |" in md  # model, model_fast, model_margin, model_bare
    combined = bench.combined_markdown([out / "results.json", out / "results.json"])
    for text in (md, combined):
        for block in text.split("\n\n"):
            rows = [line for line in block.splitlines() if line.startswith("|")]
            assert len({line.count("|") for line in rows}) <= 1, block
    assert combined.count("| corner | sphere:0.05 |") == 4  # the speed table and the safety table


def test_no_free_configurations_is_an_input_error(result):
    res, _ = result
    from planning.robots import make_robot

    big = make_robot("sphere:3.0").with_bounds(res.robot.lower, res.robot.upper)
    with pytest.raises(InputError, match="free"):
        bench.make_problems(res.checkers, big, 1, seed=0)


def test_cli_unknown_scene(tmp_path, capsys):
    assert main(["bench", "no_such_scene", "-o", str(tmp_path / "b")]) == 2
    assert "neither a scan file nor a fixture" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_cli_unknown_planner(tmp_path, capsys):
    assert main(["bench", "corner", "-o", str(tmp_path / "b"), "--planners", "RRTConnect,Nope"]) == 2
    assert "unknown planner 'Nope'" in capsys.readouterr().err


def test_cli_output_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["bench", "corner", "-o", str(f)]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert f.read_text() == "x"


def test_cli_bad_numbers(tmp_path, capsys):
    assert main(["bench", "corner", "-o", str(tmp_path / "b"), "--problems", "0"]) == 2
    assert "--problems must be at least 1" in capsys.readouterr().err
    assert main(["bench", "corner", "-o", str(tmp_path / "b"), "--margin-k", "-1"]) == 2
    assert "--margin-k" in capsys.readouterr().err


def test_motions_are_bounded_and_timed(result):
    res, _ = result
    motions = bench.sample_motions(res.robot, res.queries["free"], n=20, seed=1)
    assert len(motions) == 20
    diag = np.linalg.norm(np.asarray(res.robot.upper) - np.asarray(res.robot.lower))
    for a, b in motions:
        assert np.linalg.norm(b - a) <= MOTION_FRACTION * diag + 1e-9
        assert res.robot.within_bounds(a) and res.robot.within_bounds(b)
    for rep in res.results["representations"]:
        m = rep["motion_check_us"]
        assert 0 < m["median"] <= m["p90"] and m["states"] >= 1


# ---- the model source: explicit, never a silent fallback -------------------------------------

def _primitives(model):
    return [p.to_dict() for p in model.primitives]


def test_model_source_ground_truth_fits_the_scene_labels():
    from worldmodel.build import build_model

    scene = bench.load_bench_scene("corner", seed=1, rays=3000, model_source="ground_truth")
    assert scene.model_source == "ground_truth" and "ground-truth labels" in scene.model_note
    # the model is the fit of the simulated scene's own labels (the independent partition)
    direct = build_model(scene.scan, labels=scene.sim.labels, seed=1, raw_triangles=len(scene.faces))
    assert _primitives(scene.model) == _primitives(direct)


def test_model_source_ground_truth_needs_a_scene_with_labels():
    with pytest.raises(InputError, match="'mug' has no ground-truth labels"):
        bench.load_bench_scene("mug", model_source="ground_truth")


@pytest.mark.parametrize("error, kind", [(InputError("too few points"), InputError),
                                         (ZeroDivisionError("bug"), RuntimeError)])
def test_failed_segmentation_is_an_error_naming_the_scene(monkeypatch, error, kind):
    import worldmodel.build

    calls = []

    def failing(scan, labels=None, **kw):
        calls.append(labels)
        raise error

    monkeypatch.setattr(worldmodel.build, "build_model", failing)
    with pytest.raises(kind, match="scene 'corner': automatic segmentation failed") as info:
        bench.load_bench_scene("corner", rays=3000)
    assert info.value.__cause__ is error
    assert calls == [None]  # no second build from the ground-truth labels


def test_cli_model_source_ground_truth_on_the_mug(tmp_path, capsys):
    assert main(["bench", "mug", "-o", str(tmp_path / "b"), "--model-source", "ground_truth"]) == 2
    assert "no ground-truth labels" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_model_source_option_reaches_the_config():
    from worldmodel.cli import build_parser

    def config(*extra):
        return bench.config_from_args(build_parser().parse_args(["bench", "corner", "-o", "x", *extra]))

    assert config().model_source == bench.DEFAULTS["model_source"] == "auto"
    assert config("--model-source", "ground_truth").model_source == "ground_truth"
    with pytest.raises(InputError, match="--model-source"):
        bench.BenchConfig(model_source="guess").check()


def test_a_scan_file_in_millimetres_benchmarks_as_the_same_scene_in_metres(tmp_path, capsys):
    """`--units mm` rescales a scan file before everything else: the scene (raw mesh, model)
    equals the one of the same scan written in metres; a fixture scene refuses --units."""
    from fixtures.scenes import load_scene

    points = load_scene("corner", seed=0, rays=3000).scan.points
    np.save(tmp_path / "corner_m.npy", points)
    np.save(tmp_path / "corner_mm.npy", points * 1000.0)
    metres = bench.load_bench_scene(str(tmp_path / "corner_m.npy"))
    millimetres = bench.load_bench_scene(str(tmp_path / "corner_mm.npy"), units="mm")
    assert "warning" not in capsys.readouterr().err  # a unit given is not second-guessed
    np.testing.assert_allclose(millimetres.scan.points, metres.scan.points, rtol=0, atol=1e-12)
    assert len(millimetres.faces) == len(metres.faces)
    assert ([(p.type, p.source) for p in millimetres.model.primitives]
            == [(p.type, p.source) for p in metres.model.primitives])
    with pytest.raises(InputError, match="--units applies to scan files only"):
        bench.load_bench_scene("corner", rays=3000, units="mm")


def test_compiled_engine_plans_on_the_compiled_checkers_only(result):
    """`--engine compiled` reaches the config; in run_planning it plans on the compiled
    checkers, the FCL representations keep OMPL, and every solved path is re-checked as before."""
    from worldmodel.cli import build_parser

    res, _ = result
    args = build_parser().parse_args(["bench", "corner", "-o", "x", "--engine", "compiled"])
    assert bench.config_from_args(args).engine == "compiled"
    assert bench.config_from_args(build_parser().parse_args(["bench", "corner", "-o", "x"])).engine == "ompl"
    with pytest.raises(InputError, match="RRTConnect only"):
        bench.BenchConfig(engine="compiled", planners=["RRT"]).check()
    checkers = {k: res.checkers[k] for k in ("model", "model_fast")}
    records = run_planning(checkers, res.robot, res.problems, ["RRTConnect"], 1, 2.0, 3, res.checkers["raw_mesh"],
                           engine="compiled")
    assert {r["representation"]: r["engine"] for r in records} == {"model": "ompl", "model_fast": "compiled"}
    # every solved path is re-checked against the raw scan as before (its verdict is not
    # asserted: which path a plan finds depends on the seed that first seeded OMPL in this
    # process, planning.planner.restart_ompl_stream, and a path may meet a raw-mesh veil)
    for r in records:
        assert r["exact"], r["representation"]
        assert r["raw_checked_states"] > 0 and r["valid_against_raw"] is not None, r["representation"]
