"""Imports that a short command pays for and never uses, avoided without changing a result.

Two of them, each a fifth or so of a warm command's CPU time:

- **numba's BLAS check.** Numba's CPU target, when it initialises (the first compiled
  kernel a process loads), imports ``numba.np.arraymath``, which checks that BLAS is
  available by importing ``scipy.linalg.cython_blas``. Python imports a module's parent
  packages first, so that one line imports all of ``scipy.linalg``, with it scipy's
  array-API layer, and through that layer's clone of the numpy namespace ``numpy.f2py``,
  ``numpy.testing`` and ``numpy.ma``: about 0.15-0.2 s of CPU, a fifth of a warm
  ``worldmodel plan``, for a table of function pointers that the plan's kernels never call
  (they use no BLAS or LAPACK). :func:`preload_cython_blas` loads the extension module
  ``scipy.linalg.cython_blas`` (a Cython module of C function pointers that imports
  nothing) straight from its file under its own name, so numba's check finds it in
  :data:`sys.modules` and only the small top-level ``scipy`` package is imported. Numba
  gets the very module object it would have imported, and a later ``import scipy.linalg``
  (for example by ``scipy.spatial``) imports the real package as usual; a one-shot import
  hook then attaches the preloaded module to it as the ``cython_blas`` attribute, as a
  normal submodule import would have.
- **numpy's tool subpackages.** Any of ``scipy.linalg``, ``scipy.spatial`` or
  ``scipy.ndimage`` imports scipy's array-API layer, which clones the numpy namespace with
  ``hasattr(numpy, name)`` for every name numpy lists, and so imports numpy's lazily loaded
  ``numpy.f2py`` (the Fortran wrapper generator), ``numpy.testing``, ``numpy.ma`` and
  ``numpy.polynomial``: 0.1-0.15 s of CPU (0.2-0.3 s of wall time) of every ``worldmodel
  fit``, for modules a fit never calls. :func:`defer_numpy_extras` puts a placeholder
  module for each of them in :data:`sys.modules` (and as numpy's attribute); the first
  attribute anyone reads from a placeholder imports the real module (under a lock, so two
  threads import it once) and the placeholder forwards to it from then on.

And two that a warm ``worldmodel plan`` pays:

- **numba's registries on a cached kernel's load.** Before it loads a kernel from its disk
  cache, numba refreshes its CPU target: it imports every module that registers a typing
  or lowering implementation (about 60 of them: ``numba.np.arraymath``, ``linalg``,
  ``npdatetime``, the typed containers, the random generators ...) and installs their
  registries, 0.1-0.2 s of CPU, a sixth of a warm plan. A cached kernel needs none of it:
  its machine code is linked already, and only numba's runtime (NRT) and the hash secret's
  symbols must be known to LLVM before the code is loaded. :func:`light_kernel_loads`
  makes a cache load initialise just those; anything that compiles (a cache miss) still
  refreshes the whole target first, as numba's compiler always does.
- **a cached kernel's LLVM bitcode.** numba's cache keeps a kernel's machine code and,
  beside it, the kernel's LLVM module as bitcode, for linking it into kernels compiled
  later; loading parses that module (0.1-1 MB for a plan's kernels, 70-100 ms) only to list
  the symbols it defines. :func:`light_kernel_loads` reads that list from the machine
  code's own ELF symbol table instead (a millisecond; the same names: checked in the
  tests) and parses the bitcode only when something links against the kernel.
- **modules imported for an option nobody uses.** numba's configuration imports ``yaml``
  (for a ``.numba_config.yaml`` file, rarely there) and the ``ompl`` package imports its
  benchmark tools (``ompl.tools``, with ``sqlite3``): :func:`defer_imports` leaves the same
  kind of placeholder for them as for numpy's extras.

When anything is unusual (the module already imported, SciPy's, numpy's or numba's layout
not the expected one, a loading error) the functions do nothing and the imports happen as
before.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import threading
import types
from pathlib import Path

__all__ = ["defer_imports", "defer_numpy_extras", "elf_defined_symbols", "light_kernel_loads", "preload_cython_blas"]

#: numpy's lazily imported subpackages that scipy's namespace clone imports and nothing of
#: ours uses (``numpy.random``, ``linalg``, ``fft`` are needed anyway).
NUMPY_EXTRAS = ("numpy.f2py", "numpy.testing", "numpy.ma", "numpy.polynomial")
#: Modules a plan's imports pull in and it never uses: numba's configuration imports
#: ``yaml`` for a config file (read only if ``.numba_config.yaml`` exists: the placeholder
#: then imports the real module), ``ompl/__init__`` imports ``ompl.tools`` (benchmark logs).
PLAN_EXTRAS = ("yaml", "ompl.tools")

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


_load_lock = threading.RLock()


class _Deferred(types.ModuleType):
    """Placeholder of a module not imported yet: reading any attribute that the
    placeholder does not carry itself (its name, spec) imports the real module, which from
    then on is in :data:`sys.modules` and the parent's attribute, and forwards to it."""

    def __getattr__(self, attr: str):
        return getattr(_real(self), attr)

    def __dir__(self):
        return dir(_real(self))


def _real(placeholder: _Deferred) -> types.ModuleType:
    d = placeholder.__dict__
    with _load_lock:
        if "_deferred_real" not in d:
            name = d["__name__"]
            parent, _, child = name.rpartition(".")
            if sys.modules.get(name) is placeholder:
                del sys.modules[name]
            if getattr(sys.modules.get(parent), child, None) is placeholder:
                delattr(sys.modules[parent], child)
            try:
                d["_deferred_real"] = importlib.import_module(name)
            except BaseException:
                sys.modules.setdefault(name, placeholder)  # as it was: the next access retries
                raise
    return d["_deferred_real"]


def _install_placeholder(name: str, spec) -> _Deferred:
    """A :class:`_Deferred` for module ``name`` (found as ``spec``), put in ``sys.modules``."""
    placeholder = _Deferred(name)
    placeholder.__spec__ = spec
    placeholder.__file__ = spec.origin
    placeholder.__package__ = name if spec.submodule_search_locations is not None else name.rpartition(".")[0]
    sys.modules[name] = placeholder
    return placeholder


def defer_numpy_extras(names: tuple[str, ...] = NUMPY_EXTRAS) -> list[str]:
    """Let ``names`` (numpy subpackages) be imported when first used, not when listed.

    Call it before scipy's subpackages are imported. Returns the names deferred (those not
    imported yet and found). A deferred module behaves as the module itself for every
    attribute, ``from ... import`` and submodule import; only ``sys.modules[name]`` (and
    ``numpy.<name>``) is the placeholder until the first use.

    Examples
    --------
    >>> import sys
    >>> deferred = defer_numpy_extras(("numpy.polynomial",))
    >>> import numpy
    >>> numpy.polynomial.Polynomial([1, 2])(3.0)  # the first use imports it
    np.float64(7.0)
    >>> "numpy.polynomial.polynomial" in sys.modules
    True
    """
    import numpy

    done = []
    for name in names:
        parent, _, child = name.rpartition(".")
        if parent != "numpy" or name in sys.modules or child in numpy.__dict__:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            continue
        if spec is None:
            continue
        setattr(numpy, child, _install_placeholder(name, spec))
        done.append(name)
    return done


def defer_imports(names: tuple[str, ...] = PLAN_EXTRAS) -> list[str]:
    """Let ``names`` (any modules, top-level or submodules) be imported when first used.

    As :func:`defer_numpy_extras` for modules of any package: a placeholder goes into
    :data:`sys.modules` (and becomes the parent's attribute if the parent is imported), and
    the first attribute read from it imports the real module. A submodule whose parent
    package is not imported yet (``ompl.tools``) is found without running the parent's
    ``__init__``; when the parent then does ``from . import tools`` it gets the placeholder.
    Returns the names deferred (those not imported yet and found).

    Examples
    --------
    >>> import sys
    >>> deferred = defer_imports(("colorsys",))  # [] when something imported it already
    >>> import colorsys
    >>> colorsys.rgb_to_hsv(1.0, 0.0, 0.0)  # the first use imports the real module
    (0.0, 1.0, 1.0)
    >>> type(sys.modules["colorsys"]).__name__  # the real module from then on
    'module'
    """
    done = []
    for name in names:
        if name in sys.modules:
            continue
        parent, _, child = name.rpartition(".")
        try:
            if parent and parent not in sys.modules:
                # the parent's own finder, without importing (running) the parent package
                spec = None
                top = importlib.util.find_spec(parent)
                if top is not None and top.submodule_search_locations:
                    spec = importlib.machinery.PathFinder.find_spec(name, list(top.submodule_search_locations))
            else:
                spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            continue
        if spec is None:
            continue
        placeholder = _install_placeholder(name, spec)
        if parent and parent in sys.modules:
            setattr(sys.modules[parent], child, placeholder)
        done.append(name)
    return done


_light_loads: list[bool] = []


def light_kernel_loads() -> bool:
    """Load numba's cached kernels without refreshing (importing) all of numba's CPU target.

    numba's ``Cache.load_overload`` refreshes the target context before every cache load
    (the first one imports about 60 implementation modules); this replaces it, for the rest
    of the process, by what a cached kernel's machine code needs before LLVM links it: the
    runtime's (NRT) symbols and the hash secret's (``numba.cpython.hashing``). And a cached
    library's bitcode is parsed only when a kernel compiled later links against it (the
    names it defines come from its object code, :func:`elf_defined_symbols`). The loaded
    kernels are the same machine code; a cache miss compiles as before, and numba's
    compiler refreshes the whole target itself before compiling. Returns True once
    installed (also when it already was), False if numba's caching is not the expected
    one (nothing is changed then).

    Examples
    --------
    >>> light_kernel_loads()
    True
    >>> import numba, numpy as np
    >>> numba.njit(lambda a: a.sum() * 2.0)(np.arange(4.0))  # compiling still works
    12.0
    """
    if _light_loads:
        return True
    try:
        from numba.core import caching
        from numba.core.runtime import rtsys
    except ImportError:
        return False
    cache = getattr(caching, "Cache", None)
    if cache is None or not all(hasattr(cache, a) for a in
                                ("load_overload", "_load_overload", "_guard_against_spurious_io_errors")) \
            or not hasattr(rtsys, "initialize"):
        return False

    def load_overload(self, sig, target_context):
        # what numba's refresh gives a cached kernel: NRT's symbols (and its atomic
        # functions), and the symbols numba.cpython.hashing adds to LLVM when imported
        rtsys.initialize(target_context)
        import numba.cpython.hashing  # noqa: F401

        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)
        # None when the guard swallowed an I/O error: the kernel is compiled instead

    load_overload.__doc__ = cache.load_overload.__doc__
    cache.load_overload = load_overload
    _lazy_bitcode()
    _light_loads.append(True)
    return True


# ELF64 little-endian layouts (the System V ABI): section headers and symbol table entries.
_ELF_SECTION = [("name", "<u4"), ("type", "<u4"), ("flags", "<u8"), ("addr", "<u8"), ("offset", "<u8"),
                ("size", "<u8"), ("link", "<u4"), ("info", "<u4"), ("addralign", "<u8"), ("entsize", "<u8")]
_ELF_SYMBOL = [("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"), ("value", "<u8"),
               ("size", "<u8")]
_SHT_SYMTAB = 2
# STT_OBJECT, STT_FUNC, STT_COMMON, STT_TLS: the definitions an LLVM module's global
# variables and functions become (sections, files and untyped labels are not symbols of it)
_SYMBOL_TYPES = (1, 2, 5, 6)


def elf_defined_symbols(obj: bytes) -> set[str] | None:
    """Names of the functions and data an ELF64 little-endian object file defines, or None
    if ``obj`` is not one (or is malformed).

    For object code LLVM emitted from a module these are the module's defined functions and
    global variables: what numba's JIT engine records from the module's bitcode.

    Examples
    --------
    >>> elf_defined_symbols(b"not an object file") is None
    True
    """
    import numpy as np

    try:
        b = memoryview(obj)
        if bytes(b[:4]) != b"\x7fELF" or b[4] != 2 or b[5] != 1:  # ELF, 64-bit, little-endian
            return None
        shoff = int.from_bytes(b[0x28:0x30], "little")
        shentsize = int.from_bytes(b[0x3A:0x3C], "little")
        shnum = int.from_bytes(b[0x3C:0x3E], "little")
        section, symbol = np.dtype(_ELF_SECTION), np.dtype(_ELF_SYMBOL)
        if shentsize != section.itemsize or shnum == 0:
            return None
        sections = np.frombuffer(obj, section, shnum, shoff)
        names: set[str] = set()
        for table in sections[sections["type"] == _SHT_SYMTAB]:
            if int(table["entsize"]) != symbol.itemsize or int(table["link"]) >= shnum:
                return None
            entries = np.frombuffer(obj, symbol, int(table["size"]) // symbol.itemsize, int(table["offset"]))
            strings = sections[int(table["link"])]
            text = bytes(b[int(strings["offset"]): int(strings["offset"]) + int(strings["size"])])
            keep = (entries["shndx"] != 0) & np.isin(entries["info"] & 0xF, _SYMBOL_TYPES)
            for start in entries["name"][keep].tolist():
                name = text[start: text.index(b"\0", start)].decode()
                if name:
                    names.add(name)
        return names
    except (ValueError, IndexError, TypeError, UnicodeDecodeError):
        return None


def _lazy_bitcode() -> None:
    """Cached libraries load without parsing their bitcode until something links them."""
    try:
        import llvmlite.binding as ll
        from numba.core import codegen
    except ImportError:
        return
    library = getattr(codegen, "CPUCodeLibrary", None)
    original = getattr(library, "__dict__", {}).get("_unserialize")
    linking = getattr(library, "_get_module_for_linking", None)
    if not isinstance(original, classmethod) or linking is None:
        return
    unserialize = original.__func__

    def _unserialize(cls, codegen_, state):
        name, kind, data = state
        engine = getattr(codegen_, "_engine", None)
        symbols = elf_defined_symbols(data[0]) if kind == "object" else None
        if symbols is None or not isinstance(getattr(engine, "_defined_symbols", None), set):
            return unserialize(cls, codegen_, state)
        object_code, shared_bitcode = data
        # numba's own steps (CPUCodeLibrary._unserialize), the bitcode kept unparsed
        self = codegen_.create_library(name)
        assert isinstance(self, cls)
        self.enable_object_caching()
        self._set_compiled_object(object_code)
        self._pending_bitcode = shared_bitcode
        self._finalize_final_module()
        engine._defined_symbols |= symbols  # what numba reads from the parsed module
        return self

    def _get_module_for_linking(self):
        pending = self.__dict__.pop("_pending_bitcode", None)
        if pending is not None and self._shared_module is None:
            self._shared_module = ll.parse_bitcode(pending)
        return linking(self)

    library._unserialize = classmethod(_unserialize)
    library._get_module_for_linking = _get_module_for_linking
