"""OpenBLAS's thread count for a stretch of work (the fit: one BLAS thread).

numpy and SciPy ship OpenBLAS builds that start one thread per core and, after every
threaded call, keep those threads spinning for a while in case another call follows. The
fit's BLAS calls are tall, thin products ((N, 3) points times 3 x 3 frames, 100 k rows at
most) that a second thread barely speeds up, between long stretches of other numpy work:
the spinning threads then burn a core that the fit's second thread (the raw mesh's triangle
count) or another process could use. A warm ``worldmodel fit`` of the mug scan took
0.5-0.8 s less CPU with one BLAS thread (2026-12-20, 2 cores), and gave the same models
(every primitive and point label of seven real scans identical): OpenBLAS splits a
product's rows and columns among threads, not its sums, so each entry is the same.

:func:`blas_threads` sets the count of every OpenBLAS loaded by the process (numpy's, and
SciPy's, which it loads if SciPy is installed and has not yet loaded it) for the duration
of a ``with`` block, through OpenBLAS's own ``openblas_set_num_threads`` (threadpoolctl
does the same). A user's ``OPENBLAS_NUM_THREADS`` (or ``OMP_NUM_THREADS``) is respected:
then nothing changes. Where no OpenBLAS is found (another BLAS, another platform) it does
nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["blas_threads", "openblas_libraries"]

#: The entry points of the OpenBLAS builds numpy and SciPy wheels ship (their symbols are
#: prefixed, 64-bit integer builds suffixed), and of a plain OpenBLAS.
_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads")
_lock = threading.Lock()


def _candidate_paths() -> list[str]:
    """Shared objects named like OpenBLAS: those the process has mapped, and those in the
    ``numpy.libs`` / ``scipy.libs`` folders of the installed wheels."""
    paths: list[str] = []
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                path = line.rsplit(None, 1)[-1] if "/" in line else ""
                if "openblas" in Path(path).name.lower() and ".so" in path:
                    paths.append(path)
    except OSError:
        pass
    import numpy

    site = Path(numpy.__file__).resolve().parent.parent
    for folder in ("numpy.libs", "scipy.libs"):
        paths.extend(sorted(glob.glob(str(site / folder / "*openblas*.so*"))))
    return list(dict.fromkeys(os.path.realpath(p) for p in paths))


_found: list | None = None


def openblas_libraries() -> list[tuple[ctypes.CDLL, str, str]]:
    """``(library, setter name, getter name)`` of every OpenBLAS found (module doc); looked
    up once per process (numpy's and SciPy's are found before they are used)."""
    global _found
    if _found is None:
        _found = _find_libraries()
    return _found


def _find_libraries() -> list[tuple[ctypes.CDLL, str, str]]:
    out = []
    for path in _candidate_paths():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for setter, getter in zip(_SETTERS, _GETTERS):
            if hasattr(lib, setter) and hasattr(lib, getter):
                out.append((lib, setter, getter))
                break
    return out


#: Blocks open (all threads): the first sets the count, the last restores what it found.
_depth = 0
_saved: list[int] = []


@contextmanager
def blas_threads(n: int = 1):
    """Run the block with ``n`` OpenBLAS threads, then restore each library's count.

    Nothing changes when ``OPENBLAS_NUM_THREADS`` or ``OMP_NUM_THREADS`` is set, or no
    OpenBLAS is found. Nested and concurrent blocks are safe: the outermost open block sets
    the count (later ones leave it), and when the last one closes, the counts found before
    the first are restored.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.arange(12.0).reshape(4, 3)
    >>> with blas_threads(1):
    ...     float((a @ a.T).trace())
    506.0
    """
    global _depth, _saved
    if os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS"):
        yield
        return
    with _lock:
        libs = openblas_libraries()
        if _depth == 0:
            _saved = [int(getattr(lib, getter)()) for lib, _, getter in libs]  # ints: ctypes' default restype
            for lib, setter, _ in libs:
                getattr(lib, setter)(ctypes.c_int(int(n)))
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for (lib, setter, _), count in zip(libs, _saved):
                    getattr(lib, setter)(ctypes.c_int(count))
