"""The fast paths of segmentation and preprocessing give exactly what the plain
definitions give: sort-based set operations against NumPy's, duplicate groups against a
dictionary of rows (also when the one-key sort collides), the boundary band and the voxel
coverage count against brute force, region ids by size against np.unique's."""

from __future__ import annotations

import numpy as np
import pytest

from worldmodel import preprocess as pre
from worldmodel.fit.extent import _near_samples
from worldmodel.preprocess import find_duplicates
from worldmodel.scan import Scan
from worldmodel.segment.regions import relabel_by_size
from worldmodel.segment.topology import Topology
from worldmodel.sets import isin_sorted, unique_sorted


@pytest.mark.parametrize("seed", range(4))
def test_set_operations_match_numpy(seed):
    rng = np.random.default_rng(seed)
    for size, high in [(0, 5), (1, 5), (1000, 10), (5000, 10 ** 9)]:
        a = rng.integers(-high, high, size)
        b = rng.integers(-high, high, max(size // 3, 1))
        assert np.array_equal(unique_sorted(a), np.unique(a))
        u = unique_sorted(b)
        assert np.array_equal(isin_sorted(a, u), np.isin(a, b))
    assert not isin_sorted(np.arange(3), np.zeros(0, np.int64)).any()


def _reference_groups(p: np.ndarray) -> np.ndarray:
    first: dict[tuple, int] = {}
    return np.array([first.setdefault(tuple(row), i) for i, row in enumerate(p.tolist())])


@pytest.mark.parametrize("seed", range(3))
def test_exact_duplicates_match_a_dictionary_of_rows(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    base = np.round(rng.random((300, 3)), 2)  # rounding makes some rows repeat by chance
    p = np.concatenate([base, base[rng.integers(0, 300, 200)], [[0.0, -0.0, 1.0], [-0.0, 0.0, 1.0]]])
    p = p[rng.permutation(len(p))]
    want = _reference_groups(p + 0.0)
    assert np.array_equal(pre._exact_groups(p), want)
    # every row on one key: the lexicographic sort must decide instead
    monkeypatch.setattr(pre, "_row_keys", lambda q: np.zeros(len(q), np.uint64))
    assert np.array_equal(pre._exact_groups(p), want)
    d = find_duplicates(p, near=False)
    kept = np.unique(want)
    assert np.array_equal(d.kept, kept)
    assert np.array_equal(d.kept[d.representative], want)
    assert d.exact == d.count == len(p) - len(kept)


@pytest.mark.parametrize("seed", range(5))
def test_boundary_band_matches_a_full_query(seed):
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.01, 100.0)
    uv = rng.random((4000, 2)) * scale
    t = np.linspace(0, 2 * np.pi, 400)
    samples = scale * (0.5 + 0.45 * np.column_stack([np.cos(t), np.sin(t)]))
    radius = rng.uniform(0.002, 0.2) * scale
    d, _ = cKDTree(samples).query(uv, k=1, distance_upper_bound=radius)
    assert np.array_equal(_near_samples(uv, samples, radius), np.flatnonzero(d <= radius))


@pytest.mark.parametrize("seed", range(3))
def test_voxel_coverage_count_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    pts = rng.random((3000, 3)) * [1.0, 1.0, 0.05]
    topo = Topology.voxels(pts, 0.02)
    members = rng.choice(3000, 400, replace=False)
    others = np.arange(3000)
    lo = pts[members].min(axis=0) - 2 * 0.02
    vox = np.floor((pts - lo) / 0.02).astype(np.int64)
    shell = {tuple(v + np.array(o) - 1) for v in vox[members] for o in np.ndindex(3, 3, 3)}
    want = sum(tuple(v) in shell for v in vox[others])
    assert topo.near(members, others) == want
    assert Topology(Scan(points=pts), 0.02, 0).near(members, others) == want


def _reference_relabel(labels: np.ndarray, min_points: int) -> np.ndarray:
    out = np.full(len(labels), -1, np.int64)
    ok = labels >= 0
    uniq, inv, counts = np.unique(labels[ok], return_inverse=True, return_counts=True)
    order = np.lexsort((uniq, -counts))
    rank = np.empty(len(uniq), np.int64)
    rank[order] = np.arange(len(uniq))
    new = rank[inv.ravel()]
    new[counts[inv.ravel()] < min_points] = -1
    out[ok] = new
    return out


@pytest.mark.parametrize("seed", range(4))
def test_region_ids_by_size_match_the_unique_definition(seed):
    rng = np.random.default_rng(seed)
    labels = rng.integers(-1, 40, 2000) * rng.integers(1, 50)
    for min_points in (1, 30, 60):
        assert np.array_equal(relabel_by_size(labels, min_points), _reference_relabel(labels, min_points))
    assert np.all(relabel_by_size(np.full(5, -1), 1) == -1)


@pytest.mark.parametrize("seed", range(3))
def test_voxel_components_dense_and_sparse_number_alike(seed):
    from worldmodel.segment import topology as topo_mod

    rng = np.random.default_rng(seed)
    # a tilted plate with a cut through it and five specks off it: several components,
    # numbered by their first voxel in raster order
    uv = rng.random((1500, 2))
    uv = uv[(uv[:, 0] < 0.4) | (uv[:, 0] > 0.5)]
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    plate = np.column_stack([uv, 0.002 * rng.random(len(uv))])
    specks = np.column_stack([rng.random((5, 2)), np.full(5, 0.2)])  # five cells off the plate
    pts = np.vstack([plate, specks]) @ rot.T
    cell = 0.04
    dense = topo_mod._voxel_components(pts, cell)
    key3 = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64) + 1
    assert np.prod(key3.max(axis=0) + 2) <= 32 * len(pts)  # the dense image was labelled
    sparse = topo_mod._sparse_voxel_components(key3, key3.max(axis=0) + 2)
    assert np.array_equal(dense, sparse)
    assert dense.max() + 1 >= 3  # the cut and the specks separate
    # brute force: points in 26-adjacent voxels chain into one component
    from scipy.sparse.csgraph import connected_components

    adj = np.all(np.abs(key3[:, None, :] - key3[None, :, :]) <= 1, axis=2)
    n, comp = connected_components(adj, directed=False)  # numbered by their first point

    def by_first_point(lab):
        _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
        return np.argsort(np.argsort(first))[inv.ravel()]

    assert n == dense.max() + 1
    assert np.array_equal(by_first_point(comp), by_first_point(dense))
