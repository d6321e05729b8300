"""The fit's speed-ups give the results of the code they replaced (issue 16).

Each replaced routine is checked against its old implementation (kept here as the reference)
or a brute force, on random input and on degenerate input (duplicates, -0.0, coincident
and collinear points, ties), for exact equality: the fit's models must not change.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from itertools import combinations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from seeding import sweep

from worldmodel.cover import _cells_and_frames, _distinct, residual_boxes, second_neighbour_distance
from worldmodel.primitives import Box, Plane

# ---- the old implementations, as they were before the speed-ups --------------------------


def _old_distinct(points):
    order = np.lexsort(points.T[::-1])
    s = points[order]
    new = np.empty(len(s), dtype=bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(s), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return s[new], inverse


def _old_residual_boxes(pts, sp, first_id=0, reach=None):
    finite = np.isfinite(sp) & (sp > 0)
    fill = float(np.median(sp[finite])) if finite.any() else 1e-3
    sp = np.where(finite, sp, fill)
    rc = sp if reach is None else np.where(np.isfinite(reach), reach, sp)
    boxes = []
    for idx in (c[0] for c in _cells_and_frames(pts, sp)):
        p = pts[idx]
        s = float(np.median(sp[idx]))
        c = p.mean(axis=0)
        if len(p) >= 3:
            _, _, vt = np.linalg.svd(p - c, full_matrices=False)
            rot = vt.T
            if np.linalg.det(rot) < 0:
                rot[:, 2] *= -1
        else:
            rot = np.eye(3)
        proj = (p - c) @ rot
        lo, hi = proj.min(axis=0), proj.max(axis=0)
        centre = c + rot @ ((lo + hi) / 2)
        size = np.maximum(hi - lo, 0.5 * s)
        boxes.append(Box(id=first_id + len(boxes), inliers=len(idx), rms=0.0, margin=float(np.median(rc[idx])),
                         source="residual", center=centre, rotation=rot, size=size))
    return boxes


def _old_pairs(planes, pts, spacing):
    from worldmodel.fit.boxes import EDGE_GAP_SPACINGS, ORTHOGONAL_DEGREES, _behind

    sin_tol = math.sin(math.radians(ORTHOGONAL_DEGREES))
    trees = [cKDTree(p) for p in pts]
    gap = EDGE_GAP_SPACINGS * spacing
    ok = set()
    for i, j in combinations(range(len(planes)), 2):
        if abs(float(planes[i].normal @ planes[j].normal)) > sin_tol:
            continue
        tol = 2.0 * spacing + max(planes[i].margin or 0.0, planes[j].margin or 0.0, 0.0)
        d, _ = trees[j].query(pts[i], k=1, distance_upper_bound=gap)
        if not np.any(np.isfinite(d)):
            continue
        if _behind(planes[i], pts[j], tol) and _behind(planes[j], pts[i], tol):
            ok.add((i, j))
    return ok


# ---- inputs ---------------------------------------------------------------------------


def _clouds(seed: int):
    """Random clouds with the degenerate cases the fit meets: duplicates (exact, and 0.0
    against -0.0), quantized coordinates (ties of distances), collinear and coincident
    points."""
    rng = np.random.default_rng(sweep(seed))
    plain = rng.normal(size=(400, 3))
    dup = np.vstack([plain[:300], plain[rng.integers(0, 300, 100)]])
    zeros = rng.normal(size=(60, 3))
    zeros[:20, 0] = 0.0
    signed = zeros.copy()
    signed[:20, 0] = -0.0  # equal to the rows above: duplicates of them
    quant = np.round(rng.uniform(0, 1, (300, 3)) * 8) / 8
    line = np.outer(rng.uniform(0, 1, 50), [1.0, 2.0, 3.0])
    same = np.tile([[0.5, 0.25, 1.0]], (5, 1))
    return {"plain": plain, "duplicates": dup, "signed_zero": np.vstack([zeros, signed]), "quantized": quant,
            "collinear": line, "coincident": np.vstack([same, plain[:3]])}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distinct_rows_match_the_lexsort(seed):
    for name, pts in _clouds(seed).items():
        uniq, inverse = _distinct(pts)
        old_uniq, _ = _old_distinct(pts)
        # the same set of rows (the fast path keeps the file order), each point mapped to its own
        assert len(uniq) == len(old_uniq), name
        assert np.array_equal(uniq[np.lexsort(uniq.T[::-1])], old_uniq), name
        assert np.all(uniq[inverse] == pts), name


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_second_neighbour_distance_matches_brute_force(seed):
    for name, pts in _clouds(seed).items():
        d2 = second_neighbour_distance(pts)
        uniq = np.unique(pts + 0.0, axis=0)
        for i in range(0, len(pts), 7):
            dist = np.sqrt(np.sum((uniq - pts[i]) ** 2, axis=1))
            dist = np.sort(dist[dist > 0])
            want = dist[1] if len(dist) >= 2 else np.inf
            assert d2[i] == pytest.approx(want, rel=1e-12, abs=0), (name, i)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_only_trees_give_the_same_distances(seed):
    """The premise of the faster-built k-d trees: their shape does not enter distances."""
    for name, pts in _clouds(seed).items():
        q = pts[::3]
        for k in (1, 2, 3):
            a = cKDTree(pts).query(q, k=k)[0]
            b = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(q, k=k)[0]
            assert np.array_equal(a, b), (name, k)
        bound = 0.1
        a = cKDTree(pts).query(q, k=1, distance_upper_bound=bound)[0]
        b = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(q, k=1, distance_upper_bound=bound)[0]
        assert np.array_equal(a, b), name


def _same_box(a: Box, b: Box) -> bool:
    return (a.id == b.id and a.inliers == b.inliers and a.margin == b.margin and np.array_equal(a.center, b.center)
            and np.array_equal(a.rotation, b.rotation) and np.array_equal(a.size, b.size))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_residual_boxes_are_those_of_the_old_code(seed):
    rng = np.random.default_rng(sweep(100 + seed))
    blobs = [rng.normal(c, s, (n, 3)) for c, s, n in
             [((0, 0, 1), 0.01, 200), ((0.3, 0, 1), 0.002, 40), ((0, 0.5, 2), 0.05, 300)]]
    streak = np.outer(np.linspace(0, 0.4, 30), [0.0, 0.0, 1.0]) + [0.5, 0.5, 1.0]  # collinear
    pair = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0005]])  # a two-point cell
    flat = np.column_stack([rng.uniform(0, 0.1, 80), rng.uniform(0, 0.1, 80), np.full(80, 1.5)])  # coplanar
    pts = np.vstack(blobs + [streak, pair, flat])
    sp = rng.uniform(0.002, 0.006, len(pts))
    sp[::17] = np.inf  # unknown spacings take the median
    reach = np.where(rng.uniform(size=len(pts)) < 0.1, np.inf, 2 * sp)
    new = residual_boxes(pts, sp, first_id=3, reach=reach)
    old = _old_residual_boxes(pts, sp.copy(), first_id=3, reach=reach)
    assert len(new) == len(old) > 5
    assert all(_same_box(a, b) for a, b in zip(new, old))


def _face(rng, normal, centre, size, n=150, noise=0.001):
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    from worldmodel.primitives import orthonormal_frame

    f = orthonormal_frame(normal)
    uv = rng.uniform(-0.5, 0.5, (n, 2)) * size
    pts = np.asarray(centre) + uv @ f[:, :2].T + rng.normal(0, noise, (n, 1)) * normal
    return Plane(id=0, normal=normal, offset=float(normal @ centre), margin=0.003), pts


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_box_face_pairs_are_those_of_the_old_code(seed):
    from worldmodel.fit.boxes import _pairs

    rng = np.random.default_rng(sweep(200 + seed))
    faces = []
    for b in range(4):  # boxes of three visible faces (a corner each), some far apart
        c = rng.uniform(-1, 1, 3) * (0.3 if b < 2 else 3.0)
        s = rng.uniform(0.1, 0.3)
        for axis in range(3):
            n = np.zeros(3)
            n[axis] = -1.0  # faces toward a sensor at -infinity on each axis
            centre = c.copy()
            centre[axis] -= s / 2
            faces.append(_face(rng, n, centre, s))
    faces.append(_face(rng, [1, 1, 0], [0, 0, 0], 0.5))  # oblique
    faces.append((faces[0][0], np.zeros((0, 3))))  # a face without points
    planes = [f[0] for f in faces]
    pts = [f[1] for f in faces]
    found = 0
    for spacing in (0.002, 0.01, 0.05):
        got = _pairs(planes, pts, spacing)
        assert got == _old_pairs(planes, pts, spacing)
        found += len(got)
    assert found > 0  # not vacuous: some corners' faces pair up


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_smallest_along_first_is_the_sort(seed):
    from worldmodel.preprocess import _smallest_along_first

    rng = np.random.default_rng(sweep(300 + seed))
    a = np.round(rng.uniform(0, 4, (8, 30, 40)))  # ties
    a[rng.uniform(size=a.shape) < 0.3] = np.inf  # missing neighbours
    a[:, 0, 0] = np.inf  # none at all
    for k in (1, 2, 3, 8):
        assert np.array_equal(_smallest_along_first(a, k), np.sort(a, axis=0)[:k])


@pytest.mark.parametrize("seed", [0, 1])
def test_ranks_are_argsort_of_argsort(seed):
    from worldmodel.fit.regularize import _ranks

    rng = np.random.default_rng(sweep(400 + seed))
    for x in (rng.normal(size=1000), np.round(rng.normal(size=1000)), np.zeros(7), np.zeros(0)):
        assert np.array_equal(_ranks(x), np.argsort(np.argsort(x)))


def test_clipped_solid_cache_returns_the_computed_solid():
    from worldmodel import pieces
    from worldmodel.primitives import Sphere

    clip = np.array([[0.0, 0.0, 1.0, 0.02]])  # keep z <= 0.02 of a sphere about the origin
    s = Sphere(id=1, center=[0.0, 0.0, 0.0], radius=0.05, clip=clip, margin=0.001)
    want = pieces._clipped_solid_uncached(s)
    pieces._clipped_cache.clear()
    first = pieces.clipped_solid(s)
    first[0][:] = 0.0  # the caller's copy: the cache keeps its own
    again = pieces.clipped_solid(Sphere(id=7, center=[0.0, 0.0, 0.0], radius=0.05, clip=clip, margin=0.01, rms=1.0))
    assert np.array_equal(again[0], want[0]) and np.array_equal(again[1], want[1])
    other = pieces.clipped_solid(Sphere(id=1, center=[0.0, 0.0, 0.0], radius=0.05 + 1e-12, clip=clip))
    assert np.array_equal(other[0], pieces._clipped_solid_uncached(
        Sphere(id=1, center=[0.0, 0.0, 0.0], radius=0.05 + 1e-12, clip=clip))[0])
    assert len(pieces._clipped_cache) == 2  # one entry per geometry, not per fit statistic


def test_blas_threads_sets_and_restores_the_count(monkeypatch):
    import ctypes

    from worldmodel import blasthreads

    libs = blasthreads.openblas_libraries()
    if not libs:
        pytest.skip("no OpenBLAS found")

    def counts():
        out = []
        for lib, _, getter in libs:
            f = getattr(lib, getter)
            f.restype = ctypes.c_int
            out.append(int(f()))
        return out

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = counts()
    a = np.random.default_rng(sweep(5)).normal(size=(3000, 3))
    product = a.T @ a
    with blasthreads.blas_threads(1):
        assert counts() == [1] * len(libs)
        with blasthreads.blas_threads(1):
            assert counts() == [1] * len(libs)
        assert np.allclose(a.T @ a, product, rtol=1e-12)
    assert counts() == before
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")  # the user's choice wins
    with blasthreads.blas_threads(1):
        assert counts() == before


_DOCS = r"""
import json, sys
from worldmodel.scipydocs import AppendedDoc, quick_scipy_docstrings
ok = quick_scipy_docstrings()
import numpy as np
import scipy.linalg, scipy.ndimage, scipy.special, scipy.spatial
from scipy._lib import _array_api, _util
lab, n = scipy.ndimage.label(np.array([[1, 0, 1], [1, 0, 0]]))
w = scipy.linalg.eigh(np.array([[2.0, 1.0], [1.0, 2.0]]), np.eye(2), eigvals_only=True)
import scipy.stats
print(json.dumps({
    "ok": ok, "again": quick_scipy_docstrings(),
    "patched": _array_api.FunctionDoc is AppendedDoc and _util.FunctionDoc is AppendedDoc,
    "eigh_doc": scipy.linalg.eigh.__doc__, "label_doc": scipy.ndimage.label.__doc__,
    "erf": float(scipy.special.erf(0.5)), "labels": int(n), "eig": [float(v) for v in w],
    "stats": float(scipy.stats.norm.cdf(0.0)), "stats_doc": scipy.stats.ttest_ind.__doc__ or "",
}))
"""


def test_quick_scipy_docstrings_keeps_the_text_and_the_functions():
    out = subprocess.run([sys.executable, "-c", _DOCS], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["ok"] and r["again"] and r["patched"]
    # the docstring as SciPy wrote it, and the paragraphs SciPy's decorators append
    assert r["eigh_doc"].startswith("Solve a standard or generalized eigenvalue problem")
    assert "Examples" in r["eigh_doc"] and '"batch" dimensions' in r["eigh_doc"]
    assert "Label features in an array." in r["label_doc"] and "Array API" in r["label_doc"]
    assert r["erf"] == pytest.approx(0.5204998778130465, rel=1e-15)
    assert r["labels"] == 2 and r["eig"] == pytest.approx([1.0, 3.0], rel=1e-12)
    assert r["stats"] == 0.5 and "Parameters" in r["stats_doc"]  # scipy.stats keeps its own parser


def test_quick_scipy_docstrings_is_a_no_op_once_scipy_is_imported():
    import scipy.linalg  # noqa: F401  (the suite imported it already)
    from scipy._lib import _array_api

    from worldmodel.scipydocs import AppendedDoc, quick_scipy_docstrings

    assert quick_scipy_docstrings() is (_array_api.FunctionDoc is AppendedDoc)


def _old_circle_extent(uv, sectors=16):
    c = uv - uv.mean(axis=0)
    r = np.hypot(c[:, 0], c[:, 1])
    far = int(np.argmax(r))
    if r[far] == 0:
        return np.zeros(0, np.int64)
    ex = c[far] / r[far]
    ey = np.array([-ex[1], ex[0]])
    theta = np.mod(np.arctan2(c @ ey, c @ ex), 2 * np.pi)
    sector = np.minimum((theta * sectors / (2 * np.pi)).astype(np.int64), sectors - 1)
    order = np.lexsort((-r, sector))
    first = np.ones(len(order), bool)
    first[1:] = sector[order][1:] != sector[order][:-1]
    picked = order[first]
    return picked[r[picked] > 0].astype(np.int64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_circle_extent_is_that_of_the_old_code(seed):
    from worldmodel.fit.extent import circle_extent

    rng = np.random.default_rng(sweep(500 + seed))
    cases = [rng.normal(size=(3000, 2)),
             np.round(rng.normal(size=(2000, 2)) * 3),  # ties: equally far points in a sector
             rng.normal(size=(3, 2)), np.zeros((5, 2)),  # few and coincident points
             np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
             np.column_stack([np.linspace(0, 1, 50), np.zeros(50)])]  # collinear
    for uv in cases:
        for sectors in (3, 16, 64):
            assert np.array_equal(circle_extent(uv, sectors), _old_circle_extent(uv, sectors))


def test_cover_with_the_index_computed_beside_is_the_same():
    """The build computes the cover's neighbour index in a second thread while it segments:
    the cover must not depend on who computed it."""
    from worldmodel.cover import cover_points, spacing_index
    from worldmodel.primitives import Sphere

    rng = np.random.default_rng(sweep(600))
    pts = np.vstack([rng.normal([0, 0, 1], 0.05, (500, 3)), rng.normal([0.3, 0, 1], 0.01, (200, 3))])
    fitted = [Sphere(id=0, center=[0.0, 0.0, 1.0], radius=0.08, margin=0.002)]
    view = np.zeros(3)
    a = cover_points(pts, fitted, 1, view)
    b = cover_points(pts, fitted, 1, view, precomputed=spacing_index(pts, view))
    assert len(a.obstacles) == len(b.obstacles) > 0
    assert all(_same_box(x, y) for x, y in zip(a.obstacles, b.obstacles))
    assert np.array_equal(a.outliers, b.outliers) and np.array_equal(a.uncovered, b.uncovered)


def test_blas_threads_interleaved_blocks_restore_the_count(monkeypatch):
    """Two threads' blocks that overlap without nesting (a batch fitting two scans at once)
    leave the count as it was before the first."""
    import ctypes
    import threading

    from worldmodel import blasthreads

    libs = blasthreads.openblas_libraries()
    if not libs:
        pytest.skip("no OpenBLAS found")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)

    def counts():
        out = []
        for lib, _, getter in libs:
            f = getattr(lib, getter)
            f.restype = ctypes.c_int
            out.append(int(f()))
        return out

    before = counts()
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with blasthreads.blas_threads(1):
            a_in.set()
            b_in.wait(5)
        a_out.set()

    def b():
        a_in.wait(5)
        with blasthreads.blas_threads(1):
            b_in.set()
            a_out.wait(5)
            seen["after a left"] = counts()

    ta, tb = threading.Thread(target=a), threading.Thread(target=b)
    ta.start(), tb.start()
    ta.join(10), tb.join(10)
    assert seen["after a left"] == [1] * len(libs)  # b's block still runs with one thread
    assert counts() == before
