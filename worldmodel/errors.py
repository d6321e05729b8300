"""The package's error hierarchy.

Every error a user can cause subclasses :class:`WorldModelError` and ``ValueError``, so
callers may catch either. The CLI turns :class:`InputError` into the one-line message and
exit code 2 of the interface contract.
"""

from __future__ import annotations

import os


class WorldModelError(Exception):
    """Base class of every error raised on purpose by worldmodel."""


class InputError(WorldModelError, ValueError):
    """Bad input: a file that cannot be read, or arguments that make no sense.

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    path : str or os.PathLike, optional
        The file the problem is in; the message is prefixed with it.
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None) -> None:
        self.path = None if path is None else os.fspath(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class FitError(WorldModelError, ValueError):
    """A fit that cannot succeed on the given points (too few, degenerate)."""


class MissingExtraError(WorldModelError):
    """A feature whose optional dependency is not installed; the message names the extra
    that installs it (see :mod:`worldmodel.optional`). The CLI reports it and exits 2."""
