"""Batch fit (worldmodel/batch.py): many scans, serially, on a LocalCluster and on a cluster of
separate ``dask scheduler`` / ``dask worker`` processes; models must equal single-scan fits."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fixtures.scenes import load_scene
from worldmodel.batch import INDEX_NAME, expand_scans, fit_many
from worldmodel.cli import main
from worldmodel.fitfile import FitOptions
from worldmodel.io import save_points

BIN = Path(sys.executable).parent
SCENES = [("corner", 1), ("bowl", 2), ("pipe_rack", 3), ("corner", 4), ("bowl", 5), ("pipe_rack", 6)]
#: Small scans (about 3000 rays, a few tenths of a second each) keep the module fast.
RAYS = 3000


def _timeless(d):
    """A model's JSON without its timing fields (wall times differ between any two runs)."""
    if isinstance(d, dict):
        return {k: _timeless(v) for k, v in d.items() if "seconds" not in k}
    if isinstance(d, list):
        return [_timeless(v) for v in d]
    return d


def _model(path):
    return _timeless(json.loads(Path(path).read_text()))


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Six organized PCD scans of the simulated scenes (other seeds each) and a corrupt one."""
    d = tmp_path_factory.mktemp("scans")
    for name, seed in SCENES:
        sim = load_scene(name, seed=seed, rays=RAYS)
        pts = np.full((sim.scan.input_points, 3), np.nan)
        pts[sim.scan.source_index] = sim.scan.points
        save_points(d / f"{name}_{seed}.pcd", pts, grid_shape=sim.scan.grid_shape, viewpoint=sim.scan.viewpoint)
    head = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 90\nHEIGHT 1\nPOINTS 90\nDATA binary\n"
    (d / "broken.pcd").write_bytes(head + b"\0" * 100)  # 100 bytes of the 1080 it claims
    return d


@pytest.fixture(scope="module")
def single_fits(scans, tmp_path_factory):
    """Each good scan fitted by the single-scan command, with point labels: the reference."""
    out = tmp_path_factory.mktemp("single")
    for name, seed in SCENES:
        stem = f"{name}_{seed}"
        assert main(["--quiet", "fit", str(scans / f"{stem}.pcd"), "-o", str(out / f"{stem}.json"),
                     "--point-labels", str(out / f"{stem}.npy")]) == 0
    return out


@pytest.fixture(scope="session")
def dask_client():
    """One LocalCluster of 2 worker processes (one thread each) for the whole session."""
    pytest.importorskip("distributed")
    from worldmodel.batch import batch_client

    with batch_client(workers=2) as client:
        yield client


def _check_against_singles(batch, scans, single_fits, out, labels_dir):
    by_name = {Path(r.scan).name: r for r in batch.results}
    assert set(by_name) == {f"{n}_{s}.pcd" for n, s in SCENES} | {"broken.pcd"}
    broken = by_name.pop("broken.pcd")
    assert broken.status == "failed" and broken.model is None
    assert str(scans / "broken.pcd") in broken.error and "\n" not in broken.error
    assert not (out / "broken.json").exists()
    for name, r in by_name.items():
        stem = Path(name).stem
        assert r.status == "ok", r.error
        assert _model(out / f"{stem}.json") == _model(single_fits / f"{stem}.json"), stem
        assert np.array_equal(np.load(labels_dir / f"{stem}.npy"), np.load(single_fits / f"{stem}.npy"))
        model = json.loads((out / f"{stem}.json").read_text())
        assert r.primitives == len(model["primitives"]) > 0
        assert r.unmodeled_share == pytest.approx(model["unmodeled_points"] / model["source"]["finite_points"])
    index = json.loads((out / INDEX_NAME).read_text())
    assert index["format"] == "worldmodel-batch"
    assert index["summary"] == {**index["summary"], "scans": 7, "ok": 6, "failed": 1, "up_to_date": 0}
    entries = {Path(e["scan"]).name: e for e in index["scans"]}
    assert entries["broken.pcd"]["status"] == "failed" and "broken.pcd" in entries["broken.pcd"]["error"]
    assert entries["corner_1.pcd"]["model"] == "corner_1.json"


def test_batch_on_a_local_cluster_equals_single_fits(dask_client, scans, single_fits, tmp_path):
    out, labels = tmp_path / "models", tmp_path / "labels"
    batch = fit_many([scans], out, dask_client, point_labels_dir=labels)
    _check_against_singles(batch, scans, single_fits, out, labels)
    # the scans ran in the worker processes, not here
    names = {str(w["name"]) for w in dask_client.scheduler_info()["workers"].values()}
    assert {r.worker for r in batch.results} <= names and len(names) == 2


def test_serial_batch_equals_single_fits_and_resumes(scans, single_fits, tmp_path, capsys):
    out = tmp_path / "models"
    batch = fit_many([scans], out, None, point_labels_dir=out)
    assert batch.engine == "serial" and all(r.worker is None for r in batch.results)
    _check_against_singles(batch, scans, single_fits, out, out)

    capsys.readouterr()
    code = main(["--quiet", "fit", str(scans / "*.pcd"), "-o", f"{out}/", "--point-labels", f"{out}/", "--resume"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 4  # the broken scan fails again; the six others are up to date
    assert len(err) == 1 and str(scans / "broken.pcd") in err[0]
    statuses = [e["status"] for e in json.loads((out / INDEX_NAME).read_text())["scans"]]
    assert sorted(statuses) == ["failed"] + ["up_to_date"] * 6

    # --resume refits exactly what changed: a touched scan, a removed model, other options
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.json")}
    os.utime(scans / "bowl_2.pcd")
    (out / "pipe_rack_3.json").unlink()
    assert main(["--quiet", "fit", str(scans), "-o", f"{out}/", "--point-labels", f"{out}/", "--resume"]) == 4
    index = {Path(e["scan"]).stem: e["status"] for e in json.loads((out / INDEX_NAME).read_text())["scans"]}
    assert index == {"broken": "failed", "bowl_2": "ok", "pipe_rack_3": "ok", "corner_1": "up_to_date",
                     "corner_4": "up_to_date", "bowl_5": "up_to_date", "pipe_rack_6": "up_to_date"}
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("*.json")}
    assert all(after[f"{s}.json"] == before[f"{s}.json"] for s in ("corner_1", "corner_4", "bowl_5", "pipe_rack_6"))
    assert _model(out / "bowl_2.json") == _model(single_fits / "bowl_2.json")
    good = [str(scans / f"{n}_{s}.pcd") for n, s in SCENES[:2]]
    assert main(["--quiet", "fit", *good, "-o", str(out), "--point-labels", str(out), "--resume", "--seed", "1"]) == 0
    assert {e["status"] for e in json.loads((out / INDEX_NAME).read_text())["scans"]} == {"ok"}


def test_batch_usage_errors_exit_2(scans, tmp_path, capsys):
    cases = [
        (["fit", str(tmp_path / "nothing" / "*.pcd"), "-o", f"{tmp_path}/o/"], "no scans match"),
        (["fit", str(tmp_path), "-o", f"{tmp_path}/o/"], "no scans in this directory"),
        (["fit", str(scans / "corner_1.pcd"), "-o", str(tmp_path / "m.json"), "--workers", "2"], "for a batch"),
        (["fit", str(scans / "corner_1.pcd"), str(scans / "bowl_2.pcd"), "-o", str(tmp_path / "m.json")],
         "-o must be a directory"),
        (["fit", str(scans), "-o", f"{tmp_path}/o/", "--labels", "x.npy"], "--labels"),
        (["fit", str(scans), "-o", f"{tmp_path}/o/", "--workers", "0"], "at least 1"),
        (["fit", str(scans), "-o", f"{tmp_path}/o/", "--scheduler", "nohost"], "not a scheduler address"),
        (["bench", "corner", "bowl", "-o", f"{tmp_path}/o/", "--workers", "0"], "at least 1"),
        (["bench", "corner", "-o", f"{tmp_path}/o/", "--workers", "1", "--chunk", "0"], "--chunk"),
        (["bench", "corner", "-o", f"{tmp_path}/o/", "--scheduler", "tcp://h:x"], "not a scheduler address"),
    ]
    twin = tmp_path / "twin"
    twin.mkdir()
    (twin / "corner_1.pcd").write_bytes((scans / "corner_1.pcd").read_bytes())
    cases.append((["fit", str(scans), str(twin), "-o", f"{tmp_path}/o/"], "two scans would write corner_1.json"))
    for argv, words in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)
    assert not (tmp_path / "o").exists()


def test_a_serial_batch_never_imports_dask(scans, tmp_path):
    code = ("import sys; from worldmodel.batch import fit_many; from worldmodel.fitfile import FitOptions; "
            f"b = fit_many([{str(scans / 'corner_1.pcd')!r}], {str(tmp_path)!r}, options=FitOptions(no_raw_mesh=True)); "
            "assert b.results[0].status == 'ok'; assert 'distributed' not in sys.modules and 'dask' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_directories_and_globs_expand_to_scans(scans):
    found = [p.name for p in expand_scans([scans, str(scans / "corner_*.pcd")])]
    assert found == sorted(p.name for p in scans.glob("*.pcd"))  # each scan once, in name order


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_exits_2_within_15_s(scans, tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"  # nobody listens there
    t0 = time.monotonic()
    code = main(["fit", str(scans), "-o", f"{tmp_path}/o/", "--scheduler", address])
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and address in err[0]
    assert elapsed < 15
    assert not (tmp_path / "o").exists()


def test_fit_on_separate_scheduler_and_worker_processes(scans, single_fits, tmp_path):
    pytest.importorskip("distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(2):
            procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1",
                                           "--no-dashboard", "--no-nanny", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          cwd=tmp_path))
        subset = [str(scans / f"{n}_{s}.pcd") for n, s in SCENES[:3]] + [str(scans / "broken.pcd")]
        out = tmp_path / "models"
        run = subprocess.run([str(BIN / "worldmodel"), "--quiet", "fit", *subset, "-o", f"{out}/",
                              "--scheduler", address], capture_output=True, text=True, timeout=120)
        assert run.returncode == 4, run.stderr
        err = run.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"worldmodel fit: error: {scans / 'broken.pcd'}: "), err
        index = json.loads((out / INDEX_NAME).read_text())
        assert index["engine"].startswith(f"dask {address}")
        for e in index["scans"]:
            stem = Path(e["scan"]).stem
            if stem == "broken":
                assert e["status"] == "failed"
                continue
            assert e["status"] == "ok" and e["worker"] is not None
            assert _model(out / f"{stem}.json") == _model(single_fits / f"{stem}.json")
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=30)


# ---- the benchmark on the cluster ----------------------------------------------------------

#: Timing fields of a run record; everything else (paths, lengths, checks, validity) must agree.
TIMING = ("plan_seconds", "simplify_seconds", "seconds")


def _records(results):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in results["run_records"]]


def test_chunked_planning_on_the_cluster_equals_a_serial_run(dask_client):
    """The planning stage of ``bench_distributed``: chunks of problems on the workers (each
    builds the scene itself) against ``run_planning`` of the same problems in this process."""
    from planning.bench import BenchConfig, make_problems, run_planning
    from planning.bench.batch import chunked_planning, worker_scene

    config = BenchConfig(scene="corner", problems=3, runs=2, rays=RAYS, seed=3)
    robot, checkers, screen, truth = worker_scene(config)
    problems = make_problems(checkers, robot, config.problems, config.seed, config.clearance, truth=truth)
    args = (checkers, robot, problems, config.planners, config.runs, config.time_limit, config.seed, screen, truth)
    s0 = screen.screened
    serial = run_planning(*args)
    s1 = screen.screened
    spread = chunked_planning(config, dask_client, chunk=1)(*args)  # 3 chunks over the 2 workers
    reps = len(checkers)
    assert len(serial) == 3 * 2 * reps and sum(r["exact"] for r in serial) >= 5 * reps
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in spread] == [
        {k: v for k, v in r.items() if k not in TIMING} for r in serial]
    assert screen.screened - s1 == s1 - s0  # the workers' dense re-checks, added up
    # the two runs of a problem plan on different OMPL streams (records: problem, run, representation)
    assert sum(a["validity_checks"] != b["validity_checks"]
               for a, b in zip(serial[0::2 * reps], serial[reps::2 * reps])) >= 2


@pytest.mark.slow
def test_bench_of_several_scenes_writes_one_summary(dask_client, tmp_path):
    from planning.bench import BenchConfig
    from planning.bench.batch import bench_many

    configs = [BenchConfig(scene=s, problems=1, runs=1, queries=10, rays=RAYS) for s in ("corner", "pipe_rack")]
    configs.append(BenchConfig(scene=str(tmp_path / "missing.pcd"), problems=1, runs=1, queries=10))
    done = bench_many(configs, tmp_path / "out", dask_client)
    assert [d["status"] for d in done] == ["ok", "ok", "failed"]
    assert "missing.pcd" in done[2]["error"]
    first_table = (tmp_path / "out" / "summary.md").read_text().split("\n\n")[0]
    rows = [line for line in first_table.splitlines() if line.startswith("| ")]
    assert [r.split("|")[1].strip() for r in rows[2:]] == ["corner", "pipe_rack"]
    for scene in ("corner", "pipe_rack"):
        doc = json.loads((tmp_path / "out" / scene / "results.json").read_text())
        assert doc["scene"] == scene and doc["problems"] == 1


def test_a_task_that_fails_on_the_cluster_is_reported_and_the_others_go_on(dask_client, scans, tmp_path,
                                                                           monkeypatch):
    """A task that raises past fit_one's own handling (as Dask's KilledWorker does once a
    scan has killed its worker often enough) fails that scan only."""
    import worldmodel.batch as batch

    real = batch.fit_one

    def fit_or_fail(job):
        if "pipe_rack" in job.scan:
            raise MemoryError("simulated: the worker ran out of memory")
        return real(job)

    monkeypatch.setattr(batch, "fit_one", fit_or_fail)
    out = tmp_path / "models"
    result = batch.fit_many([scans / "corner_1.pcd", scans / "pipe_rack_3.pcd", scans / "bowl_2.pcd"], out,
                            dask_client, options=FitOptions(no_raw_mesh=True))
    assert [r.status for r in result.results] == ["ok", "failed", "ok"]
    assert str(scans / "pipe_rack_3.pcd") in result.results[1].error and "MemoryError" in result.results[1].error
    assert (out / "corner_1.json").exists() and (out / "bowl_2.json").exists()
    index = json.loads((out / INDEX_NAME).read_text())
    assert index["summary"]["failed"] == 1 and index["summary"]["ok"] == 2
