"""worldmodel.lightimports: numba's BLAS check without importing scipy.linalg, changing nothing.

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
from worldmodel.lightimports import preload_cython_blas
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
from worldmodel.lightimports import preload_cython_blas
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
from worldmodel.lightimports import preload_cython_blas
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


def test_numpy_extras_deferred_until_used():
    # scipy's subpackages import without running numpy.f2py / testing / ma / polynomial;
    # the first use of each imports the real module, which then replaces the placeholder
    # everywhere (sys.modules, numpy's attribute) and gives numpy's own answers.
    out = _run("""
import json, sys
from worldmodel.lightimports import defer_numpy_extras
deferred = defer_numpy_extras()
import scipy.spatial, scipy.linalg, scipy.ndimage
ran = sorted(m for m in ("numpy.f2py.crackfortran", "numpy.testing._private.utils", "numpy.ma.core",
                         "numpy.polynomial.polynomial") if m in sys.modules)
import numpy as np
placeholder = sys.modules["numpy.testing"]
from numpy.testing import assert_array_equal
assert_array_equal(np.arange(3), [0, 1, 2])
failed = False
try:
    np.testing.assert_allclose(1.0, 1.1)
except AssertionError:
    failed = True
m = np.ma.masked_array([1.0, 2.0, 3.0], mask=[False, True, False])
import numpy.f2py.crackfortran  # a submodule of a deferred package
print(json.dumps({"deferred": deferred, "ran": ran, "failed": failed, "masked_sum": float(m.sum()),
                  "real": sys.modules["numpy.testing"] is np.testing and np.testing is not placeholder,
                  "forwards": placeholder.assert_allclose is np.testing.assert_allclose,
                  "f2py": hasattr(np.f2py, "run_main"), "again": defer_numpy_extras()}))
""")
    assert out == {"deferred": ["numpy.f2py", "numpy.testing", "numpy.ma", "numpy.polynomial"], "ran": [],
                   "failed": True, "masked_sum": 4.0, "real": True, "forwards": True, "f2py": True, "again": []}


def test_deferred_module_loads_once_under_threads():
    # Eight threads read a placeholder's attribute at once: each gets the real function and
    # the module body runs once (a second run would make a new function object).
    out = _run("""
import json, sys, threading
from worldmodel.lightimports import defer_numpy_extras
defer_numpy_extras(("numpy.polynomial",))
import numpy as np
placeholder = sys.modules["numpy.polynomial"]
got, barrier = [], threading.Barrier(8)
def read():
    barrier.wait()
    got.append(placeholder.Polynomial)
threads = [threading.Thread(target=read) for _ in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
print(json.dumps({"n": len(got), "same": len({id(g) for g in got}) == 1,
                  "real": got[0] is sys.modules["numpy.polynomial"].Polynomial,
                  "value": float(got[0]([1, 2])(3.0))}))
""")
    assert out == {"n": 8, "same": True, "real": True, "value": 7.0}


def test_fit_process_skips_numpy_extras(tmp_path):
    # A whole fit (segmentation, scipy.spatial hulls, cover) runs without numpy.f2py or
    # numpy.testing, and its model is the one a fit with them imported gives.
    import numpy as np

    u, v = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 30))
    np.save(tmp_path / "s.npy", np.dstack([u, v, 0.2 + 0.1 * u]))
    code = """
import json, sys
{pre}
from worldmodel.fitfile import FitOptions, fit_file
m = fit_file({scan!r}, {out!r}, FitOptions(no_raw_mesh=True))
print(json.dumps({{"f2py": "numpy.f2py.crackfortran" in sys.modules,
                   "testing": "numpy.testing._private.utils" in sys.modules}}))
"""
    lazy = _run(code.format(pre="", scan=str(tmp_path / "s.npy"), out=str(tmp_path / "a.json")))
    eager = _run(code.format(pre="import numpy.f2py, numpy.testing", scan=str(tmp_path / "s.npy"),
                             out=str(tmp_path / "b.json")))
    assert lazy == {"f2py": False, "testing": False} and eager == {"f2py": True, "testing": True}

    def timeless(d):  # timings (``seconds``, ``segmentation_seconds``) at any depth aside
        if isinstance(d, dict):
            return {k: timeless(v) for k, v in d.items() if "seconds" not in k}
        return [timeless(v) for v in d] if isinstance(d, list) else d

    def model(name):
        return timeless(json.loads((tmp_path / name).read_text()))

    assert model("a.json") == model("b.json")
