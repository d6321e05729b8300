"""SciPy's import-time docstring rewriting, made cheap for short commands.

SciPy (1.15 and later) decorates most public functions of ``scipy.linalg``,
``scipy.special`` and ``scipy.ndimage`` with ``xp_capabilities`` (and ``linalg``'s with
``_apply_over_batch``). Each decorator, *when the module is imported*, parses the
function's whole docstring with a numpydoc parser (``scipy._lib._docscrape.FunctionDoc``),
appends a paragraph (the array-API backend table, the batching note) and renders the
docstring again: about 300 parses, 0.3 s of CPU, a tenth of a warm ``worldmodel fit`` of
the mug scan, for text nobody reads in a command-line process. ``worldmodel fit`` needs
those packages (``scipy.spatial``'s k-d tree and Qhull import all three), not their
rewritten docstrings.

:func:`quick_scipy_docstrings` replaces the parser in those two decorators only (the
``FunctionDoc`` name in ``scipy._lib._array_api`` and ``scipy._lib._util``) with
:class:`AppendedDoc`, which appends the same paragraphs to the docstring as it is, without
parsing it. Nothing but docstrings changes: every function, signature and result is
SciPy's own. Other users of the parser (``scipy.stats`` rewrites its Parameters
sections) keep the real one. Where SciPy's layout is not the expected one the function
does nothing.
"""

from __future__ import annotations

import sys

__all__ = ["AppendedDoc", "quick_scipy_docstrings"]

#: The modules whose ``FunctionDoc`` is replaced: their decorators only append text.
_MODULES = ("scipy._lib._array_api", "scipy._lib._util")


class AppendedDoc:
    """A stand-in for ``FunctionDoc`` that appends sections' text without parsing.

    ``doc[section]`` is a list the caller appends lines to; ``str(doc)`` is a signature
    line (which the callers strip), the function's docstring as it is and each appended
    text after a blank line, in the order appended. A section read but left empty adds
    nothing (``_transition_to_rng`` looks for an ``rng`` parameter and, finding none,
    leaves the docstring alone).

    Examples
    --------
    >>> def f():
    ...     '''Do f.'''
    >>> doc = AppendedDoc(f)
    >>> doc["Notes"].append("A note.")
    >>> str(doc).split("\\n", 1)[1]
    'Do f.\\n\\nA note.'
    """

    def __init__(self, func, role: str = "func", doc=None, config=None) -> None:
        self._func = func
        self._doc = func.__doc__ if doc is None else doc
        self._sections: dict[str, list] = {}

    def __getitem__(self, key: str) -> list:
        return self._sections.setdefault(key, [])

    def __setitem__(self, key: str, value: list) -> None:
        self._sections[key] = value

    def __str__(self) -> str:
        parts = [(self._doc or "").strip("\n")]
        for lines in self._sections.values():
            parts.extend(str(line).strip("\n") for line in lines)
        name = getattr(self._func, "__name__", "")
        return f"{name}\n" + "\n\n".join(p for p in parts if p)


def quick_scipy_docstrings() -> bool:
    """Let SciPy's import-time docstring decorators append without parsing (module doc).

    Call it before ``scipy.linalg``, ``scipy.special``, ``scipy.ndimage`` or
    ``scipy.spatial`` is imported; it imports ``scipy._lib._array_api`` (which those
    import anyway). Returns True if the parser was replaced (or had been), False if those
    packages were imported already or SciPy's layout is unexpected (nothing changed).

    Examples
    --------
    >>> isinstance(quick_scipy_docstrings(), bool)
    True
    """
    if any(name in sys.modules for name in ("scipy.linalg", "scipy.special", "scipy.ndimage")):
        return all(getattr(sys.modules.get(m), "FunctionDoc", None) is AppendedDoc for m in _MODULES)
    try:
        import importlib

        modules = [importlib.import_module(m) for m in _MODULES]
    except ImportError:
        return False
    if not all(hasattr(m, "FunctionDoc") for m in modules):
        return False
    for m in modules:
        m.FunctionDoc = AppendedDoc
    return True
