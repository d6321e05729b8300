"""worldmodel.lightblas: numba's BLAS check without importing scipy.linalg, changing nothing.

Each case runs in a fresh interpreter (the preload only acts before scipy.linalg and numba's
target are loaded, which an in-process pytest has long done)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> dict:
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_numba_blas_works_and_scipy_linalg_stays_out():
    # A kernel that calls BLAS (np.dot on float vectors and a matrix product) compiles and
    # gives numpy's answer through the preloaded table, and numba never imported the package.
    out = _run("""
import json, sys
from worldmodel.lightblas import preload_cython_blas
pre = preload_cython_blas()
import numba, numpy as np
@numba.njit(cache=False)
def k(a, b, m):
    return np.dot(a, b), m @ a
rng = np.random.default_rng(3)
a, b, m = rng.normal(size=5), rng.normal(size=5), rng.normal(size=(4, 5))
d, v = k(a, b, m)
print(json.dumps({"pre": pre, "linalg": "scipy.linalg" in sys.modules,
                  "f2py": "numpy.f2py" in sys.modules,
                  "dot": abs(d - float(np.dot(a, b))) <= 1e-12 * (1 + abs(d)),
                  "mv": bool(np.allclose(v, m @ a, rtol=1e-12, atol=1e-12))}))
""")
    assert out == {"pre": True, "linalg": False, "f2py": False, "dot": True, "mv": True}


def test_later_scipy_linalg_import_is_whole():
    # After the preload the real package still imports, with the preloaded module as its
    # attribute (as a normal submodule import leaves it), and LAPACK, cython_lapack and
    # scipy.spatial work; the one-shot hook is gone from sys.meta_path.
    out = _run("""
import json, sys
from worldmodel.lightblas import preload_cython_blas
pre = preload_cython_blas()
blas = sys.modules["scipy.linalg.cython_blas"]
import scipy.linalg, scipy.spatial
import scipy.linalg.cython_lapack
import numpy as np
x = scipy.linalg.solve(np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([9.0, 8.0]))
hull = scipy.spatial.ConvexHull(np.eye(3).tolist() + [[0, 0, 0]])
from scipy.linalg import cython_blas
print(json.dumps({"pre": pre, "attr": scipy.linalg.cython_blas is blas, "from": cython_blas is blas,
                  "solve": [round(float(v), 12) for v in x], "hull": len(hull.simplices),
                  "lapack": hasattr(scipy.linalg.cython_lapack, "__pyx_capi__"),
                  "hooks": [type(f).__name__ for f in sys.meta_path].count("_AttachOnImport"),
                  "again": preload_cython_blas()}))
""")
    assert out == {"pre": True, "attr": True, "from": True, "solve": [2.0, 3.0], "hull": 4, "lapack": True,
                   "hooks": 0, "again": False}


def test_no_preload_once_scipy_linalg_is_imported():
    out = _run("""
import json, sys
import scipy.linalg
from worldmodel.lightblas import preload_cython_blas
print(json.dumps({"pre": preload_cython_blas(), "hooks": len(sys.meta_path)}))
""")
    base = _run("import json, sys, scipy.linalg; print(json.dumps({'hooks': len(sys.meta_path)}))")
    assert out == {"pre": False, "hooks": base["hooks"]}


def test_plan_process_does_not_import_scipy_linalg(tmp_path):
    # The README's mug plan (no --scan) in a fresh process: numba's kernels load without the
    # scipy.linalg package (0.15-0.2 s of a warm plan's CPU), and the path is written.
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Box

    scene = tmp_path / "m.json"  # a box between start and goal: the plan goes round it
    WorldModel(primitives=[Box(id=0, rms=0.001, margin=0.002, center=[0.05, 0.07, 0.77], size=[0.05, 0.05, 0.05])]
               ).save(scene)
    out = _run(f"""
import json, sys
from worldmodel.cli import main
code = main(["--quiet", "plan", {str(scene)!r}, "--robot", "sphere:0.02", "--start=-0.08,0.07,0.77",
             "--goal", "0.19,0.07,0.77", "-o", {str(tmp_path / 'p.json')!r}])
print(json.dumps({{"code": code, "linalg": "scipy.linalg" in sys.modules,
                   "blas": "scipy.linalg.cython_blas" in sys.modules}}))
""")
    assert out == {"code": 0, "linalg": False, "blas": True}
    assert json.loads((tmp_path / "p.json").read_text())["states"]
