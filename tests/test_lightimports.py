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


def test_plan_process_skips_unused_imports_and_writes_the_same_path(tmp_path):
    # The README's mug plan (no --scan) in a fresh process: numba's kernels load without its
    # registry modules (numba.np.linalg is one), and so without the BLAS check that imports
    # scipy.linalg (0.15-0.2 s of a warm plan's CPU), and without parsing their bitcode (the
    # names their object code defines are the bitcode's); yaml and ompl.tools (sqlite3) are
    # not imported; and the path is the one a process without any of that (every import
    # and load as numba and OMPL make them) writes.
    from worldmodel.model import WorldModel
    from worldmodel.primitives import Box

    scene = tmp_path / "m.json"  # a box between start and goal: the plan goes round it
    WorldModel(primitives=[Box(id=0, rms=0.001, margin=0.002, center=[0.05, 0.07, 0.77], size=[0.05, 0.05, 0.05])]
               ).save(scene)
    code = """
import json, sys
{pre}
from worldmodel.cli import main
code = main(["--quiet", "plan", {scene!r}, "--robot", "sphere:0.02", "--start=-0.08,0.07,0.77",
             "--goal", "0.19,0.07,0.77", "-o", {out!r}])
out = {{"code": code, "skipped": [m for m in ("scipy.linalg", "numba.np.linalg", "yaml.reader", "sqlite3")
                                  if m not in sys.modules],
        "blas": "scipy.linalg.cython_blas" in sys.modules}}
{post}
print(json.dumps(out))
"""
    # every light import off: what the plan imported before worldmodel.lightimports
    off = """
import worldmodel.lightimports as li
li.defer_numpy_extras = li.defer_imports = lambda *a, **k: []
li.preload_cython_blas = li.light_kernel_loads = lambda: False
"""
    # the plan's own kernels: their object code defines what numba reads from their bitcode
    symbols = """
agree = symbols_agree()
out["kernels"] = len(agree)
out["symbols"] = all(agree)
"""
    light = _run(code.format(pre=_SYMBOLS, scene=str(scene), out=str(tmp_path / "p.json"), post=symbols))
    full = _run(code.format(pre=off, scene=str(scene), out=str(tmp_path / "q.json"), post=""))
    assert light == {"code": 0, "skipped": ["scipy.linalg", "numba.np.linalg", "yaml.reader", "sqlite3"],
                     "blas": False, "kernels": light["kernels"], "symbols": True}
    assert light["kernels"] >= 2  # the plan's kernels (the validity check and the shortcut at least)
    assert full == {"code": 0, "skipped": [], "blas": True}
    paths = [json.loads((tmp_path / name).read_text()) for name in ("p.json", "q.json")]
    assert paths[0]["states"] and len(paths[0]["states"]) > 2  # round the box, not straight
    for d in paths:
        d.pop("seconds")
    assert paths[0] == paths[1]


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


_KERNELS = '''
import numpy as np
from numba import njit


@njit(cache=True)
def _square(x):
    return x * x


@njit(cache=True)
def allocate(n):  # arrays: numba's runtime (NRT) allocates and frees
    a = np.empty(n)
    for i in range(n):
        a[i] = _square(float(n - i))
    return np.sort(a)


@njit(cache=True)
def hashes(values):  # a set and tuple hashes: the hash secret's symbols
    seen = set()
    for v in values:
        seen.add(v % 7)
    return len(seen), hash((1, 2, 3)) == hash((1, 2, 3)), hash(3.5)


@njit(cache=True)
def randoms(seed):  # numba's random state (a C helper)
    np.random.seed(seed)
    return np.random.random(3)
'''

# Light kernel loads (worldmodel.lightimports), recording every cached library loaded:
# symbols_agree() says for each whether the names its object code defines
# (elf_defined_symbols) are exactly those numba's own load reads from its bitcode (every
# defined function and global variable of the module).
_SYMBOLS = '''
from worldmodel.lightimports import defer_imports
defer_imports()  # as a plan does, before numba is imported
import llvmlite.binding as ll
from numba.core import codegen as _codegen
from worldmodel.lightimports import elf_defined_symbols, light_kernel_loads
assert light_kernel_loads()
_loaded = []
_light = _codegen.CPUCodeLibrary.__dict__["_unserialize"].__func__
def _capture(cls, codegen, state):
    _loaded.append(state)
    return _light(cls, codegen, state)
_codegen.CPUCodeLibrary._unserialize = classmethod(_capture)
def symbols_agree():
    agree = []
    for name, kind, (obj, bitcode) in _loaded:
        module = ll.parse_bitcode(bitcode)
        names = {g.name for group in (module.functions, module.global_variables) for g in group
                 if not g.is_declaration}
        agree.append(bool(names) and elf_defined_symbols(obj) == names)
    return agree
'''

_LOAD = '''
import json, sys
sys.path.insert(0, {folder!r})
{pre}
import numpy as np
import kernels as k
out = {{"allocate": k.allocate(5).tolist(), "hashes": list(k.hashes(np.arange(20))),
        "randoms": k.randoms(3).tolist()}}
out["hits"] = sum(sum(d.stats.cache_hits.values()) for d in (k.allocate, k.hashes, k.randoms))
out["registries"] = "numba.np.linalg" in sys.modules
{post}
print(json.dumps(out))
'''


def test_light_kernel_loads_give_the_cached_kernels_and_compiling_still_works(tmp_path):
    # Kernels compiled and cached by one process load in another without numba's registry
    # imports (numba.np.linalg is one), give the same values, bit for bit (NRT arrays, set
    # and tuple hashes, numba's random state), and a kernel compiled afterwards (a miss: the
    # compiler refreshes the target itself) works, typed containers and np.linalg included.
    import math
    import os

    (tmp_path / "kernels.py").write_text(_KERNELS)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def run(pre: str, post: str = "") -> dict:
        code = _LOAD.format(folder=str(tmp_path), pre=pre, post=post)
        done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    compiled = run("")
    assert compiled["hits"] == 0
    full = run("")  # numba's own cache load
    light = run(_SYMBOLS, post='''
from numba import njit, typed
@njit(cache=False)
def later(a):
    lst = typed.List()
    for v in np.cumsum(a):
        lst.append(v)
    return lst[-1], np.linalg.norm(a)
s, n = later(np.arange(4.0))
out["later"] = [float(s), float(n)]
out["registries_after"] = "numba.np.linalg" in sys.modules
out["symbols"] = symbols_agree()
@njit(cache=False)
def linked(n):  # links the cached library of allocate: its bitcode is parsed now
    return k.allocate(n)[-1] + 1.0
out["linked"] = float(linked(5))
''')
    assert full["hits"] == light["hits"] == 3
    assert full["registries"] and not light["registries"]
    for key in ("allocate", "hashes", "randoms"):
        assert light[key] == full[key] == compiled[key]
    assert light["later"] == [6.0, math.sqrt(14.0)] and light["registries_after"]
    # every loaded library's object code defines exactly the names numba reads from its bitcode
    assert light["symbols"] == [True, True, True]
    assert light["linked"] == 26.0


def test_deferred_plan_extras_work_when_used(tmp_path):
    # yaml and ompl.tools deferred: numba and OMPL import without them, numba still reads a
    # .numba_config.yaml through the placeholder (which imports yaml then), and ompl.tools
    # works on first use and becomes the real module.
    (tmp_path / ".numba_config.yaml").write_text("developer_mode: 1\n")
    code = f"""
import json, sys
sys.path.insert(0, {str(ROOT)!r})
from worldmodel.lightimports import defer_imports
deferred = defer_imports()
import numba, ompl
from ompl import base, geometric
before = {{m: type(sys.modules[m]).__name__ for m in ("yaml", "ompl.tools")}}
sqlite = "sqlite3" in sys.modules
from ompl import tools
bench = tools.Benchmark
print(json.dumps({{"deferred": deferred, "before": before, "sqlite": sqlite, "mode": int(numba.core.config.DEVELOPER_MODE),
                   "real": type(sys.modules["ompl.tools"]).__name__, "same": ompl.tools is sys.modules["ompl.tools"],
                   "yaml": hasattr(sys.modules["yaml"], "safe_load"), "again": defer_imports()}}))
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    # numba read the file (DEVELOPER_MODE 1, not its default 0) through the placeholder: yaml is real
    assert out == {"deferred": ["yaml", "ompl.tools"], "before": {"yaml": "module", "ompl.tools": "_Deferred"},
                   "sqlite": False, "mode": 1, "real": "module", "same": True, "yaml": True, "again": []}
