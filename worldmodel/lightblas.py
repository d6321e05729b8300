"""SciPy's BLAS table for numba without importing ``scipy.linalg``.

Numba's CPU target, when it initialises (the first compiled kernel a process loads), imports
``numba.np.arraymath``, which checks that BLAS is available by importing
``scipy.linalg.cython_blas``. Python imports a module's parent packages first, so that one
line imports all of ``scipy.linalg``, with it scipy's array-API layer, and through that
layer's clone of the numpy namespace ``numpy.f2py``, ``numpy.testing`` and ``numpy.ma``:
about 0.15-0.2 s of CPU, a fifth of a warm ``worldmodel plan``, for a table of function
pointers that the plan's kernels never call (they use no BLAS or LAPACK).

:func:`preload_cython_blas` loads the extension module ``scipy.linalg.cython_blas`` (a
Cython module of C function pointers that imports nothing) straight from its file under its
own name, so numba's check finds it in :data:`sys.modules` and only the small top-level
``scipy`` package is imported. It changes no result: numba gets the very module object it
would have imported, and a later ``import scipy.linalg`` (for example by ``scipy.spatial``)
imports the real package as usual; a one-shot import hook then attaches the preloaded
module to it as the ``cython_blas`` attribute, as a normal submodule import would have.
When anything is unusual (``scipy.linalg`` already imported, the extension not found, a
loading error) the function does nothing and numba imports as before.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path

__all__ = ["preload_cython_blas"]

_PACKAGE = "scipy.linalg"
_NAME = "cython_blas"


class _AttachOnImport(importlib.abc.MetaPathFinder):
    """Finder that, when ``scipy.linalg`` is imported for real, sets the preloaded
    submodule as its attribute once the package has run, then removes itself."""

    def __init__(self, child: str, module) -> None:
        self.child, self.module = child, module

    def find_spec(self, name, path=None, target=None):
        if name != _PACKAGE:
            return None
        sys.meta_path.remove(self)  # one shot; the real finders locate the package
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = _AttachingLoader(spec.loader, self.child, self.module)
        return spec


class _AttachingLoader(importlib.abc.Loader):
    """The package's own loader, plus setting the preloaded child after it ran."""

    def __init__(self, loader, child: str, module) -> None:
        self.loader, self.child, self.module = loader, child, module

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module) -> None:
        self.loader.exec_module(module)
        if not hasattr(module, self.child):
            setattr(module, self.child, self.module)

    def __getattr__(self, name):  # get_code, get_source, is_package ... of the real loader
        return getattr(self.loader, name)


def preload_cython_blas() -> bool:
    """Load ``scipy.linalg.cython_blas`` without importing the ``scipy.linalg`` package.

    Call it before the first numba kernel of the process is loaded. Returns True if the
    module was preloaded, False if nothing was done (already imported, or SciPy's layout
    not the expected one: numba then imports the package itself, as without this call).

    Examples
    --------
    >>> import sys
    >>> preload_cython_blas() or "scipy.linalg.cython_blas" in sys.modules
    True
    """
    full = f"{_PACKAGE}.{_NAME}"
    if full in sys.modules or _PACKAGE in sys.modules:
        return False
    try:
        import scipy  # the top-level package: small (its subpackages load lazily)

        folder = Path(scipy.__file__).parent / "linalg"
        finder = importlib.machinery.FileFinder(
            str(folder), (importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES))
        spec = finder.find_spec(full)
        if spec is None or not isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
            return False
        module = importlib.util.module_from_spec(spec)
        sys.modules[full] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[full]
            raise
    except Exception:  # noqa: BLE001 - any surprise: leave the import to numba, as before
        return False
    sys.meta_path.insert(0, _AttachOnImport(_NAME, module))
    return True
