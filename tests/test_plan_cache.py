"""The on-disk geometry cache (worldmodel.cache) that interactive plans read: a hit is what a
fresh build gives, bit for bit (pieces of every kind, the raw scan's triangles and grid, the
path and re-check a plan writes); any change to the input, the parameters or the code is a
miss; a damaged, foreign or unwritable cache only costs time."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from planning.collision import FastChecker, RawScanChecker, model_scene
from planning.robots import make_robot
from planning.validate import check_path
from worldmodel import cache
from worldmodel.model import WorldModel
from worldmodel.pieces import cached_model_pieces, model_pieces, pieces_from_arrays, pieces_to_arrays
from worldmodel.primitives import Box, Cone, Convex, Cylinder, Plane, Quadric, Sphere, Torus
from worldmodel.scan import Scan


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(cache.CACHE_ENV, str(d))
    monkeypatch.delenv(cache.SIZE_ENV, raising=False)
    return d


def _primitives():
    """One primitive of every piece kind, a clipped cylinder (half-space intersection) among them."""
    clip = np.array([[1.0, 0.0, 0.0, 0.02]])  # keep x <= 0.02 of the cylinder
    return [
        Plane(id=0, inliers=50, rms=0.001, margin=0.003, normal=[0, 0, 1], offset=0.0,
              polygon=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [0, 1.5, 0], [-1, 1, 0]]),
        Plane(id=1, rms=0.001, normal=[1, 0, 0], offset=-2.0, polygon=np.zeros((0, 3))),
        Box(id=2, rms=0.002, margin=0.004, center=[0.3, 0, 0.2], size=[0.1, 0.2, 0.3], source="residual"),
        Cylinder(id=3, rms=0.001, margin=0.002, center=[0, 0.5, 0.2], axis=[0, 0, 1], radius=0.05, height=0.3,
                 clip=clip),
        Cylinder(id=4, rms=0.001, center=[0.5, 0.5, 0.2], axis=[0, 1, 0], radius=0.04, height=0.2),
        Sphere(id=5, rms=0.001, center=[-0.5, 0, 0.3], radius=0.1),
        Cone(id=6, rms=0.001, apex=[0, -0.5, 0.5], axis=[0, 0, -1], half_angle=0.4, range=[0.05, 0.3]),
        Torus(id=7, rms=0.001, center=[0.6, -0.6, 0.2], axis=[0, 0, 1], major_radius=0.1, minor_radius=0.02,
              ref=[1, 0, 0], angle_range=[0.0, math.pi / 2]),
        _convex(8, np.random.default_rng(0).uniform(-0.05, 0.05, (20, 3)) + [0, 0, 1]),
        Quadric(id=9, rms=0.001, coefficients=[1, 1, 0, 0, 0, 0, 0, 0, 0, -0.01],
                bounds=[[-0.2, -0.2, 0.6], [0.2, 0.2, 0.8]]),
    ]


def _same_pieces(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert (x.kind, x.primitive_id, x.source) == (y.kind, y.primitive_id, y.source)
        assert type(x.margin) is type(y.margin) and x.margin == y.margin
        assert list(x.params) == list(y.params)
        for k, u in x.params.items():
            v = y.params[k]
            assert type(u) is type(v), k
            if isinstance(u, np.ndarray):
                assert (u.dtype, u.shape, u.tobytes()) == (v.dtype, v.shape, v.tobytes()), k
            else:
                assert u == v, k


def _convex(pid, points):
    from worldmodel.pieces import hull_mesh

    v, f = hull_mesh(points)
    return Convex(id=pid, rms=0.001, vertices=v, faces=f)


@pytest.fixture(scope="module")
def prims():
    return _primitives()


def test_pieces_round_trip_bit_for_bit(prims):
    pieces = model_pieces(prims, margin=2.0)
    assert {p.kind for p in pieces} >= {"prism", "halfspace", "box", "polytope", "cylinder", "sphere", "cone",
                                         "torus", "mesh"}
    _same_pieces(pieces, pieces_from_arrays(pieces_to_arrays(pieces)))


def test_a_hit_is_the_fresh_build_and_skips_it(prims, cache_dir, monkeypatch):
    fresh = model_pieces(prims)
    first = cached_model_pieces(prims)
    _same_pieces(fresh, first)
    assert len(list((cache_dir / "pieces").glob("*.npz"))) == 1
    import worldmodel.pieces as wp

    def no_build(*a, **k):
        raise AssertionError("a hit must not build")

    monkeypatch.setattr(wp, "model_pieces", no_build)
    _same_pieces(fresh, cached_model_pieces(prims))
    # the checker built from cached pieces answers exactly as one built fresh
    monkeypatch.undo()
    monkeypatch.setenv(cache.CACHE_ENV, str(cache_dir))
    pts = np.random.default_rng(1).uniform([-1, -1, -0.1], [1, 1, 1.1], (2000, 3))
    assert np.array_equal(FastChecker(prims).point_distance(pts), FastChecker(prims, cache=True).point_distance(pts))
    # and FCL's scene (--checker fcl) too
    ball = make_robot("sphere:0.05")
    hits = model_scene(prims).collide_batch(ball, pts[:300])
    assert 0 < hits.sum() < len(hits)
    assert np.array_equal(hits, model_scene(prims, cache=True).collide_batch(ball, pts[:300]))


def test_any_change_is_a_miss(prims, cache_dir, monkeypatch):
    base = cached_model_pieces(prims)
    # another primitive value, margin choice or plane thickness: each its own entry, each right
    moved = [Sphere(id=5, rms=0.001, center=[-0.5, 0, 0.3], radius=0.1000001) if p.id == 5 else p for p in prims]
    for args, kwargs in (((moved,), {}), ((prims, 1.0), {}), ((prims,), {"plane_thickness": 0.02}),
                         ((prims,), {"margin_metres": 0.01}), ((prims,), {"residual": False})):
        _same_pieces(model_pieces(*args, **kwargs), cached_model_pieces(*args, **kwargs))
    assert len(list((cache_dir / "pieces").glob("*.npz"))) == 6
    # other code (an edit to a module that builds pieces): a miss, not the old entry
    import worldmodel.pieces as wp

    monkeypatch.setattr(wp, "_PIECE_CODE", (*wp._PIECE_CODE, "worldmodel.atomic"))
    calls = []
    real = wp.model_pieces
    monkeypatch.setattr(wp, "model_pieces", lambda *a, **k: calls.append(1) or real(*a, **k))
    _same_pieces(base, cached_model_pieces(prims))
    assert calls == [1]


def test_damaged_or_foreign_entries_are_rebuilt(prims, cache_dir):
    fresh = model_pieces(prims)
    cached_model_pieces(prims)
    [entry] = (cache_dir / "pieces").glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    _same_pieces(fresh, cached_model_pieces(prims))
    # an entry of other content under this name (the key inside differs): not read
    other = [p for p in prims if p.id != 5]
    cached_model_pieces(other)
    [other_entry] = [p for p in (cache_dir / "pieces").glob("*.npz") if p != entry]
    os.replace(other_entry, entry)
    _same_pieces(fresh, cached_model_pieces(prims))


def test_off_or_unwritable_cache_only_costs_time(prims, tmp_path, monkeypatch):
    fresh = model_pieces(prims)
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    assert cache.cache_dir() is None
    _same_pieces(fresh, cached_model_pieces(prims))
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "cache"))
    _same_pieces(fresh, cached_model_pieces(prims))
    assert not cache.store("pieces", "0" * 40, {"x": np.zeros(1)})


def test_least_recently_used_entries_are_pruned(cache_dir, monkeypatch):
    monkeypatch.setenv(cache.SIZE_ENV, "0.25")  # 250 kB: two entries of 100 kB fit, not three
    keys = [cache.Digest().update(i).hexdigest() for i in range(3)]
    for i, key in enumerate(keys):
        assert cache.store("demo", key, {"x": np.zeros(12_500) + i})
        path = cache_dir / "demo" / f"{key}.npz"
        os.utime(path, (1000.0 + i, 1000.0 + i))
    assert cache.load("demo", keys[0]) is None  # the oldest went when the third came
    assert cache.load("demo", keys[2])["x"][0] == 2.0


def test_digest_tells_types_and_values_apart():
    d = lambda *v: cache.Digest().update(*v).hexdigest()  # noqa: E731
    assert d(1.0) != d(1) != d(np.float64(1.0)) != d(True)
    assert d(np.zeros(3)) != d(np.zeros((3, 1))) != d(np.zeros(3, np.float32))
    assert d([1, 2]) != d([[1, 2]]) and d("ab", "c") != d("a", "bc")
    assert d(np.arange(6.0).reshape(2, 3).T) == d(np.ascontiguousarray(np.arange(6.0).reshape(2, 3).T))
    with pytest.raises(TypeError):
        d(object())


@pytest.fixture(scope="module")
def corner_scan():
    from fixtures.scenes import load_scene

    return load_scene("corner", seed=0, rays=20_000).scan


def test_raw_scan_checker_from_cache_is_the_fresh_one(corner_scan, cache_dir):
    fresh = RawScanChecker.from_scan(corner_scan, cache=False)
    first = RawScanChecker.from_scan(corner_scan)
    hit = RawScanChecker.from_scan(corner_scan)
    assert len(list((cache_dir / "rawscan").glob("*.npz"))) == 1
    for raw in (first, hit):
        for name in ("vertices", "faces", "origin", "shape", "_start", "_items", "_tlo", "_thi"):
            a, b = getattr(fresh, name), getattr(raw, name)
            assert (a.dtype, a.shape, a.tobytes()) == (b.dtype, b.shape, b.tobytes()), name
        assert raw.cell == fresh.cell and type(raw.cell) is type(fresh.cell)
    robot = make_robot("sphere:0.05")
    rng = np.random.default_rng(3)
    lo, hi = fresh.vertices.min(axis=0), fresh.vertices.max(axis=0)
    verdicts = set()
    for _ in range(6):
        path = rng.uniform(lo, hi, size=(3, 3)).tolist()
        a, b = check_path(robot, fresh, path, step=0.002), check_path(robot, hit, path, step=0.002)
        assert a == b
        verdicts.add(a.valid)
    assert verdicts == {True, False}
    # one point moved by 1 um: another scan, another entry
    pts = corner_scan.points.copy()
    pts[0, 2] += 1e-6
    moved = Scan(points=pts, grid_shape=corner_scan.grid_shape, grid_index=corner_scan.grid_index,
                 viewpoint=corner_scan.viewpoint)
    RawScanChecker.from_scan(moved)
    assert len(list((cache_dir / "rawscan").glob("*.npz"))) == 2


def test_cached_entry_that_does_not_fit_the_scan_is_rebuilt(corner_scan, cache_dir):
    fresh = RawScanChecker.from_scan(corner_scan, cache=False)
    RawScanChecker.from_scan(corner_scan)
    [entry] = (cache_dir / "rawscan").glob("*.npz")
    with np.load(entry) as z:
        arrays = dict(z)
    arrays["faces"] = arrays["faces"] + len(corner_scan.points)  # indices beyond the scan
    with open(entry, "wb") as fh:
        np.savez(fh, **arrays)
    again = RawScanChecker.from_scan(corner_scan)
    assert np.array_equal(again.faces, fresh.faces) and np.array_equal(again._items, fresh._items)


def test_plan_writes_the_same_path_with_and_without_the_cache(tmp_path, cache_dir):
    """The command end to end: a cold cache, a warm one and no cache give the same path JSON
    and raw-scan re-check (timings aside)."""
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model

    sim = load_scene("corner", seed=0, rays=20_000)
    scan_path = tmp_path / "corner.npy"
    np.save(scan_path, sim.scan.points)
    model_path = tmp_path / "corner.json"
    build_model(sim.scan, labels=sim.labels, seed=0).save(model_path)
    pts = sim.scan.points
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    start = [lo[0] + 0.3 * (hi[0] - lo[0]), lo[1] + 0.3 * (hi[1] - lo[1]), 0.3]
    goal = [lo[0] + 0.7 * (hi[0] - lo[0]), lo[1] + 0.7 * (hi[1] - lo[1]), 0.3]
    outs = []
    # one process each: OMPL seeds once per process (planning.planner)
    for i, setting in enumerate((str(cache_dir), str(cache_dir), "off")):
        out = tmp_path / f"path{i}.json"
        done = subprocess.run([sys.executable, "-m", "worldmodel", "--quiet", "plan", str(model_path), "--robot",
                               "sphere:0.05", f"--start={','.join(map(str, start))}",
                               f"--goal={','.join(map(str, goal))}", "--scan", str(scan_path), "-o", str(out)],
                              env=dict(os.environ, **{cache.CACHE_ENV: setting}), capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        d = json.loads(out.read_text())
        d.pop("seconds")
        outs.append(d)
    assert outs[0]["raw_check"]["checked"] > 0 and outs[0]["valid_against_raw"] is not None
    assert outs[0] == outs[1] == outs[2]
    assert {p.name for p in cache_dir.iterdir()} == {"pieces", "rawscan"}
    WorldModel.load(model_path)  # the model file is untouched and still loads
