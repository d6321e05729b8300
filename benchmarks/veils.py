"""What the raw triangulation's veil test drops, judged against the simulated scenes' truth.

    python benchmarks/veils.py [corner bowl pipe_rack quadric_zoo] [--seed 0]

For each scene: triangulate the scan with the veil test (the default) and without it
(``veil_angle=0``, the length rule alone), and sort the triangles only the latter keeps by
their centroid's distance to the nearest true surface (the scene's built objects; rough
height fields have no distance and count as off-surface): more than 4 noise sigmas away
is a veil (a triangle spanning empty space), within it a surface seen more than
``VEIL_ANGLE_DEG`` off grazing. Also: how many triangles with an edge longer than 12 cm
each triangulation keeps. Prints a Markdown table.
"""

from __future__ import annotations

import argparse

import numpy as np


def measure(name: str, seed: int) -> dict:
    from fixtures.scenes import load_scene
    from worldmodel.mesh import triangulate_scan

    sim = load_scene(name, seed=seed)
    v, with_veils = triangulate_scan(sim.scan, veil_angle=0)
    _, without = triangulate_scan(sim.scan)
    dropped = with_veils[~_rows_in(with_veils, without)]
    c = v[dropped].mean(axis=1) if len(dropped) else np.zeros((0, 3))
    d = np.full(len(c), np.inf)
    for o in sim.objects:
        if hasattr(o, "distance"):
            d = np.minimum(d, np.abs(o.distance(c)))
    off = d > 4 * sim.noise_sigma

    def long(f):
        e = np.stack([np.linalg.norm(v[f[:, i]] - v[f[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
        return int(np.sum(e.max(axis=1) > 0.12))

    return {"scene": name, "triangles": int(len(with_veils)), "dropped": int(len(dropped)),
            "off_surface": int(off.sum()), "on_surface": int((~off).sum()),
            "long_before": long(with_veils), "long_after": long(without)}


def _rows_in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a),) bool: row of ``a`` (a triangle, as sorted corner indices) found in ``b``."""
    key = lambda f: np.sort(f, axis=1) @ np.array([1, 1 << 21, 1 << 42], dtype=np.int64)  # noqa: E731
    return np.isin(key(a), key(b))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["corner", "bowl", "pipe_rack", "quadric_zoo"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print("| scene | triangles without the veil test | dropped by it | off every true surface | "
          "on a surface | edge > 12 cm: without / with the test |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name in args.scenes:
        r = measure(name, args.seed)
        print(f"| {r['scene']} | {r['triangles']} | {r['dropped']} | {r['off_surface']} | {r['on_surface']} | "
              f"{r['long_before']} / {r['long_after']} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
