"""Extent growth against ground truth: how far should a plane's extent polygon be grown?

The outermost points of a surface sampled at spacing s lie between 0 and about s inside its
true edge. For rectangles sampled on a jittered grid (random size, random grid rotation and
phase, in-plane jitter 0 or 0.15 s, out-of-plane noise 2 mm) at spacings 1 cm and 3 cm, each extent
(``circle``, ``hull``) is fitted with ``fit_plane(..., grow=f)`` for growth factors f (in
boundary sampling spacings) and compared with the true rectangle: area ratio, the mean
gap (missing area per unit of true perimeter) and the Hausdorff distance between the
polygon's outline and the rectangle's. Per extent, the factor with the smallest mean gap (in
magnitude, averaged over spacings and grids) is chosen: it makes the extent reach the true
edge in expectation. Both a regular grid (as a scanner's rays) and a jittered one are used.

Usage: ``python benchmarks/extent_growth.py [OUT_DIR] [--trials N] [--seed S]`` (default
``out/benchmarks/extent_growth/``); writes ``extent_growth.json`` and ``extent_growth.png``
and prints a table (medians over trials).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from worldmodel.atomic import atomic_path, write_text
from worldmodel.fit import fit_plane
from worldmodel.primitives import orthonormal_frame

FACTORS = np.round(np.arange(0.0, 1.01, 0.1), 2)
SPACINGS = (0.01, 0.03)
EXTENTS = ("circle", "hull", "concave")
JITTERS = (0.0, 0.15)


def rectangle_scan(rng: np.random.Generator, spacing: float, size: tuple[float, float],
                   normal: np.ndarray, offset: float, jitter: float = 0.15,
                   noise: float = 0.002) -> np.ndarray:
    """(N, 3) points of the rectangle ``[0, a] x [0, b]`` in the plane's frame, sampled on a
    grid of ``spacing`` with random rotation and phase, jittered in-plane by ``jitter``
    spacings and out of plane by ``noise`` metres."""
    a, b = size
    ang = rng.uniform(0, np.pi / 2)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    half = 0.75 * np.hypot(a, b)
    g = np.arange(-half, half, spacing)
    gu, gv = np.meshgrid(g, g)
    uv = np.column_stack([gu.ravel(), gv.ravel()]) + rng.uniform(0, spacing, 2)
    uv = uv @ rot.T + [a / 2, b / 2] + rng.normal(scale=jitter * spacing, size=(gu.size, 2))
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] <= a) & (uv[:, 1] >= 0) & (uv[:, 1] <= b)]
    f = orthonormal_frame(normal)
    return uv @ f[:, :2].T + offset * f[:, 2] + rng.normal(scale=noise, size=(len(uv), 1)) * f[:, 2]


def outline(poly: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` along the closed polygon ``poly`` (K, 2)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    out = [a[i] + np.linspace(0, 1, max(2, int(np.ceil(np.linalg.norm(b[i] - a[i]) / step))),
                              endpoint=False)[:, None] * (b[i] - a[i]) for i in range(len(a))]
    return np.concatenate(out)


def hausdorff(p: np.ndarray, q: np.ndarray, step: float) -> float:
    """Hausdorff distance between the outlines of polygons ``p`` and ``q`` (K, 2)."""
    sp, sq = outline(p, step), outline(q, step)
    return float(max(cKDTree(sq).query(sp)[0].max(), cKDTree(sp).query(sq)[0].max()))


def area(p: np.ndarray) -> float:
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def compare(points: np.ndarray, size: tuple[float, float], normal: np.ndarray, spacing: float,
            extent: str, grow: float | None) -> tuple[float, float, float]:
    """(area ratio, mean gap / spacing, Hausdorff distance / spacing) of the fitted extent
    against the true rectangle; the mean gap is the area missing per unit of true perimeter
    (negative: the polygon overshoots)."""
    plane = fit_plane(points, extent=extent, grow=grow, viewpoint=normal * 10)
    f = orthonormal_frame(normal)
    uv = plane.polygon @ f[:, :2]
    if area(uv) < 0:
        uv = uv[::-1]
    a, b = size
    truth = np.array([[0, 0], [a, 0], [a, b], [0, b]], float)
    gap = (a * b - area(uv)) / (2 * (a + b)) / spacing
    return area(uv) / (a * b), gap, hausdorff(uv, truth, spacing / 20) / spacing


def run(trials: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    normal = np.array([0.0, 0.0, 1.0])
    results: dict = {}
    for jitter in JITTERS:
        for spacing in SPACINGS:
            for extent in EXTENTS:
                ratio = np.zeros((trials, len(FACTORS)))
                gap, haus = np.zeros_like(ratio), np.zeros_like(ratio)
                for t in range(trials):
                    size = (rng.uniform(0.4, 1.2), rng.uniform(0.3, 0.8))
                    pts = rectangle_scan(rng, spacing, size, normal, 1.0, jitter=jitter)
                    for k, fac in enumerate(FACTORS):
                        ratio[t, k], gap[t, k], haus[t, k] = compare(pts, size, normal, spacing,
                                                                     extent, float(fac) or None)
                results[f"{extent} s={spacing} j={jitter}"] = {
                    "extent": extent, "spacing": spacing, "jitter": jitter,
                    "factors": FACTORS.tolist(),
                    "area_ratio_median": np.median(ratio, axis=0).tolist(),
                    "mean_gap_over_spacing_median": np.median(gap, axis=0).tolist(),
                    "hausdorff_over_spacing_median": np.median(haus, axis=0).tolist(),
                    "hausdorff_over_spacing_p90": np.quantile(haus, 0.9, axis=0).tolist(),
                }
    return results


def choose(results: dict) -> dict:
    """Per extent, the factor whose mean gap, averaged in magnitude over the cases, is
    smallest (the extent reaches the true edge in expectation), with its numbers."""
    out = {}
    for extent in EXTENTS:
        rows = [r for r in results.values() if r["extent"] == extent]
        err = np.mean([np.abs(r["mean_gap_over_spacing_median"]) for r in rows], axis=0)
        k = int(np.argmin(err))
        out[extent] = {"factor": float(FACTORS[k]), "mean_abs_gap_over_spacing": float(err[k]),
                       "mean_abs_gap_ungrown": float(err[0]),
                       "hausdorff_over_spacing": float(np.mean([r["hausdorff_over_spacing_median"][k] for r in rows])),
                       "hausdorff_ungrown": float(np.mean([r["hausdorff_over_spacing_median"][0] for r in rows])),
                       "area_ratio": [r["area_ratio_median"][k] for r in rows]}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/benchmarks/extent_growth")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = run(args.trials, args.seed)
    best = choose(res)
    print(f"{'case':<32}" + "".join(f"{f:>7.1f}" for f in FACTORS))
    for key, r in res.items():
        print(f"{key + ' area':<32}" + "".join(f"{v:>7.3f}" for v in r["area_ratio_median"]))
        print(f"{key + ' gap/s':<32}" + "".join(f"{v:>7.2f}" for v in r["mean_gap_over_spacing_median"]))
        print(f"{key + ' H/s':<32}" + "".join(f"{v:>7.2f}" for v in r["hausdorff_over_spacing_median"]))
    for extent, b in best.items():
        print(f"{extent}: factor {b['factor']:.1f}: mean |gap| {b['mean_abs_gap_over_spacing']:.3f} s "
              f"(ungrown {b['mean_abs_gap_ungrown']:.3f} s), Hausdorff {b['hausdorff_over_spacing']:.2f} s "
              f"(ungrown {b['hausdorff_ungrown']:.2f} s), area ratios "
              + ", ".join(f"{v:.3f}" for v in b["area_ratio"]))
    write_text(out / "extent_growth.json", json.dumps({"trials": args.trials, "seed": args.seed,
                                                       "results": res, "chosen": best}, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for key, r in res.items():
        ax1.plot(r["factors"], r["mean_gap_over_spacing_median"], marker="o", label=key)
        ax2.plot(r["factors"], r["hausdorff_over_spacing_median"], marker="o", label=key)
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set(xlabel="growth (boundary spacings)", ylabel="mean gap to true edge / spacing")
    ax2.set(xlabel="growth (boundary spacings)", ylabel="Hausdorff to true edge / spacing")
    ax1.legend(fontsize=6)
    fig.tight_layout()
    with atomic_path(out / "extent_growth.png") as tmp:
        fig.savefig(tmp, format="png", dpi=100)


if __name__ == "__main__":
    main()
