"""Optional dependencies: import them where they are used, and say which extra to install.

A module of an extra (``usd-core`` for USD export, ``dask[distributed]`` for batches) is
imported with :func:`optional_import`. When it is missing, the caller gets a stand-in
whose first use raises :class:`~worldmodel.errors.MissingExtraError` naming the extra, as
trimesh's ``ExceptionWrapper`` does: importing the module that needs it still works, and
only the feature that needs it fails, with one line the CLI prints (exit 2).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from .errors import MissingExtraError


class MissingModule:
    """Stands in for a module that could not be imported; any attribute access raises.

    Parameters
    ----------
    name : str
        The module that was asked for.
    extra : str
        The ``worldmodel`` extra that installs it.
    feature : str
        What needs it, for the message ("USD export").
    error : ImportError
        Why the import failed.
    """

    def __init__(self, name: str, extra: str, feature: str, error: ImportError) -> None:
        self._name, self._extra, self._feature, self._error = name, extra, feature, error

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        self.raise_error()

    def raise_error(self) -> None:
        """Raise the :class:`~worldmodel.errors.MissingExtraError` this stand-in stands for."""
        raise MissingExtraError(
            f"{self._feature} needs the module {self._name!r}, which is not installed "
            f"({self._error}); install it with: pip install 'worldmodel[{self._extra}]'") from self._error

    def __bool__(self) -> bool:
        return False


def optional_import(name: str, extra: str, feature: str) -> ModuleType | MissingModule:
    """Import ``name``, or return a :class:`MissingModule` that raises on first use.

    Parameters
    ----------
    name : str
        Dotted module name, e.g. ``"pxr.Usd"``.
    extra : str
        The extra of ``worldmodel`` that installs it, e.g. ``"export"``.
    feature : str
        What needs it, in a few words, for the message.

    Returns
    -------
    module or MissingModule
        The module; or a stand-in that is falsy and raises
        :class:`~worldmodel.errors.MissingExtraError` on any attribute access.

    Examples
    --------
    >>> math = optional_import("math", extra="none", feature="arithmetic")
    >>> math.sqrt(4.0)
    2.0
    >>> absent = optional_import("no_such_module_here", extra="export", feature="USD export")
    >>> bool(absent)
    False
    >>> absent.Stage
    Traceback (most recent call last):
    ...
    worldmodel.errors.MissingExtraError: USD export needs the module 'no_such_module_here', ...
    """
    try:
        # __import__, not importlib: it honours an import hook installed in builtins
        return __import__(name, fromlist=["__name__"])
    except ImportError as e:
        return MissingModule(name, extra, feature, e)


def require(name: str, extra: str, feature: str) -> ModuleType:
    """Import ``name`` now, or raise :class:`~worldmodel.errors.MissingExtraError` naming the extra.

    Parameters
    ----------
    name, extra, feature : str
        As for :func:`optional_import`.

    Returns
    -------
    module

    Examples
    --------
    >>> require("json", extra="none", feature="JSON").dumps([1])
    '[1]'
    """
    module = optional_import(name, extra, feature)
    if isinstance(module, MissingModule):
        module.raise_error()
    return module  # type: ignore[return-value]
